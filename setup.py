"""Builds the compiled modules (voxelize_cli._kernels, voxelize_cli._meshing, voxelize_cli._parsers); the rest is in pyproject.toml."""

import glob

from setuptools import Extension, setup

# No fast-math and no fused multiply-add: the same results on every machine.
FLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math"]

setup(
    ext_modules=[
        # _kernels.c includes its per-job parts (_kernels_*.c, _kernels_geometry.h): one unit, inlined as one file was
        Extension("voxelize_cli._kernels", sources=["voxelize_cli/_kernels.c"],
                  depends=["voxelize_cli/_common.h", *sorted(glob.glob("voxelize_cli/_kernels_*.[ch]"))],
                  extra_compile_args=FLAGS),
        Extension("voxelize_cli._meshing", sources=["voxelize_cli/_meshing.c"], depends=["voxelize_cli/_common.h"],
                  extra_compile_args=FLAGS),
        # _parsers.c likewise includes _parsers_*.c and _parsers_text.h
        Extension("voxelize_cli._parsers", sources=["voxelize_cli/_parsers.c"],
                  depends=["voxelize_cli/_common.h", *sorted(glob.glob("voxelize_cli/_parsers_*.[ch]"))],
                  extra_compile_args=FLAGS),
    ]
)
