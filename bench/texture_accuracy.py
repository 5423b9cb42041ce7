"""Block colours against a dense reference: every piece sampled 1/64 of a block apart, area-weighted, with the
visibility the command applies (surface mode, average colours, --color-source visible).

Run:  python bench/texture_accuracy.py [--resolution 48] [--spacing 0.015625] [MODEL ...]

Default models (../shared/models): Spot, the spider, bob where it is there, the milk truck, box textured and
the texture transform test. For each: the blocks, and the error of voxelize's colours against the reference
(the largest channel difference of a block, in sRGB bytes): p99 and the worst block.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_obj import MODELS  # noqa: E402

DEFAULT_MODELS = ["spot/spot.obj", "spider/spider.obj", "bob/bob_tri.obj", "cesium_milk_truck/CesiumMilkTruck.glb",
                  "box_textured/glTF/BoxTextured.gltf", "texture_transform_test/TextureTransformTest.gltf"]
CHUNK = 2_000  # pieces sampled at once (a piece may have thousands of samples)


def reference_colors(mesh, pieces, k: int, visible: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """(covered (k,) bool, (covered, 4) uint8 sRGB): the visible pieces sampled `spacing` apart by
    `color_kernels.piece_samples`, coloured by `surface_colors` (bilinear, linear light), area-weighted per block."""
    from voxelize_cli.colors import linear_to_rgba_bytes
    from voxelize_cli.voxelizers import color_kernels
    from voxelize_cli.voxelizers.block_colors import surface_colors

    chosen = np.flatnonzero(visible)
    sums, total = np.zeros((k, 4)), np.zeros(k)
    for start in range(0, len(chosen), CHUNK):
        part = chosen[start:start + CHUNK]
        which, bary, weight = color_kernels.piece_samples(pieces.points, pieces.faces, pieces.tri[part], pieces.block[part],
                                                    pieces.cells, spacing)
        color = surface_colors(mesh, pieces.tri[part][which], bary)
        block = pieces.block[part][which]
        total += np.bincount(block, weights=weight, minlength=k)
        for c in range(4):
            sums[:, c] += np.bincount(block, weights=weight * color[:, c], minlength=k)
    covered = total > 0
    return covered, linear_to_rgba_bytes(sums[covered] / total[covered, None])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", default=DEFAULT_MODELS, help="paths under ../shared/models")
    parser.add_argument("--resolution", type=int, default=48)
    parser.add_argument("--spacing", type=float, default=1 / 64, help="the reference's sample spacing, in blocks")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    from voxelize_cli import load
    from voxelize_cli.api import ConvertOptions
    from voxelize_cli.voxelizers import surface
    from voxelize_cli.voxelizers.block_colors import block_colors
    from voxelize_cli.voxelizers.visibility import exposed_faces, visible_pieces

    print(f"| model | blocks | p99 error | worst block | (resolution {args.resolution}, reference every "
          f"{args.spacing:g} block) |")
    print("| --- | --- | --- | --- | --- |")
    for name in args.models:
        path = MODELS / name
        if not path.exists():
            continue
        mesh = load(path)
        options = ConvertOptions(resolution=args.resolution).voxelize_options(mesh)
        pieces, cells = surface.surface_pieces(mesh, options.block_size)
        visible = visible_pieces(pieces, cells, exposed_faces(cells))
        ours = block_colors(mesh, pieces, len(cells), options, visible)
        covered, want = reference_colors(mesh, pieces, len(cells), visible, args.spacing)
        error = np.abs(ours[covered].astype(int) - want.astype(int)).max(axis=1)
        print(f"| {name} | {len(cells):,} | {np.percentile(error, 99):.1f} | {error.max()} | |", flush=True)


if __name__ == "__main__":
    sys.exit(main())
