"""Builds the one compiled module, voxelize_cli._kernels; everything else is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "voxelize_cli._kernels",
            sources=["voxelize_cli/_kernels.c"],
            # No fast-math and no fused multiply-add: the same results on every machine.
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c99"],
        )
    ]
)
