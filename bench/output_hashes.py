"""Hash every output of every shared model under many option sets: a before/after identity check.

    python bench/output_hashes.py > after.txt                       # this tree
    PYTHONPATH=/path/to/old/checkout python bench/output_hashes.py > before.txt
    diff before.txt after.txt                                       # no lines: byte-identical outputs

Each line: model, options, status, then the SHA-256 of each file written (or the one-line error).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import tempfile
import warnings
from pathlib import Path

MODELS = Path(__file__).resolve().parent.parent.parent / "shared" / "models"

#: (label, output suffix, ConvertOptions fields)
OPTION_SETS = [
    ("default", ".glb", {}),
    ("res128", ".glb", {"resolution": 128}),
    ("solid", ".glb", {"mode": "solid"}),
    ("shader", ".glb", {"mode": "shader"}),
    ("shader-nodiscard", ".ply", {"mode": "shader", "discard": False}),
    ("culled", ".glb", {"mesh": "culled"}),
    ("cubes", ".gltf", {"mesh": "cubes"}),
    ("watertight", ".ply", {"watertight": True}),
    ("watertight-glb", ".glb", {"watertight": True}),
    ("dominant", ".glb", {"color_mode": "dominant"}),
    ("no-texture", ".glb", {"texture": False, "diffuse_color": "#ff8800"}),
    ("palette", ".glb", {"palette": 8}),
    ("ply", ".ply", {}),
    ("obj", ".obj", {}),
    ("vox", ".vox", {}),
    ("binvox", ".binvox", {}),
    ("npz", ".npz", {}),
]


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=Path, default=MODELS)
    parser.add_argument("--resolution", type=int, default=32)
    args = parser.parse_args()
    from voxelize_cli import VoxelizeError, convert

    inputs = sorted(p for p in args.models.rglob("*") if p.suffix.lower() in (".obj", ".gltf", ".glb", ".ply", ".stl"))
    warnings.simplefilter("ignore")
    for model in inputs:
        for label, suffix, fields in OPTION_SETS:
            options = {"resolution": args.resolution, **fields}
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / ("out" + suffix)
                try:
                    report = convert(model, out, **options)
                    files = sorted(Path(tmp).iterdir())
                    line = f"ok {report.blocks} " + " ".join(f"{f.name}:{digest(f)}" for f in files)
                except VoxelizeError as err:
                    line = "error " + str(err).replace(str(model), "MODEL")
            print(f"{model.relative_to(args.models)}\t{label}\t{line}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
