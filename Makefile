PYTHON ?= python3

.PHONY: install test lint typecheck samples

install:
	$(PYTHON) -m pip install -e .

# Installs what the tests need (Python test extras; through npm the Khronos glTF validator and gltfpack, and
# three.js with puppeteer-core for the browser check, which also needs Debian's chromium), then runs them.
test:
	$(PYTHON) -m pip install -q -e '.[test]'
	npm install --prefix tests/gltf_validator --no-audit --no-fund --loglevel=error \
		|| echo "npm is missing: the glTF validator and gltfpack checks will be skipped"
	npm install --prefix tests/threejs --no-audit --no-fund --loglevel=error \
		|| echo "npm is missing: the three.js checks will be skipped"
	$(PYTHON) -m pytest

lint:
	ruff check voxelize_cli tests samples bench

# mypy on the package, with the settings in pyproject.toml ([tool.mypy])
typecheck:
	$(PYTHON) -m pip install -q -e '.[typecheck]'
	$(PYTHON) -m mypy

samples:
	$(PYTHON) samples/make_samples.py
