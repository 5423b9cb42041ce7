"""Preview benchmark: render about a million triangles at 800x800 headless (llvmpipe without a GPU).

Run:  python bench/bench_preview.py [--triangles 1000000] [--size 800x800] [--repeat 3]

Builds a cube mesh of random coloured blocks in a ball (12 triangles each, so hidden faces cost
too, as in a real unculled mesh), then times in fresh processes, median of --repeat: creating the
OpenGL context and rendering the mesh to an image (upload, draw, read back), and encoding the PNG.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
from voxelize_cli.meshing.cubes import mesh_cubes
from voxelize_cli.preview import PreviewOptions, batches_of_blocks, png_bytes, render
from voxelize_cli.data import VoxelGrid
data = np.load(sys.argv[1])
w, h = (int(v) for v in sys.argv[2].split("x"))
blocks = VoxelGrid(cells=data["cells"], colors=data["colors"], block_size=1.0)
mesh = mesh_cubes(blocks)
start = time.perf_counter()
image = render(batches_of_blocks(mesh), PreviewOptions(size=(w, h)))
rendered = time.perf_counter()
png = png_bytes(image)
done = time.perf_counter()
import moderngl
ctx = moderngl.create_standalone_context(backend="egl")
print(json.dumps({"render": rendered - start, "png": done - rendered, "triangles": len(mesh.indices),
                  "renderer": ctx.info["GL_RENDERER"]}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--triangles", type=int, default=1_000_000)
    parser.add_argument("--size", default="800x800")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    import numpy as np

    rng = np.random.default_rng(0)
    blocks = args.triangles // 12
    radius = int(np.ceil((blocks * 3 / (4 * np.pi)) ** (1 / 3))) + 2
    grid = np.stack(np.meshgrid(*[np.arange(-radius, radius + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
    grid = grid[np.argsort(np.linalg.norm(grid, axis=1), kind="stable")][:blocks]
    colors = np.column_stack([rng.integers(0, 256, (blocks, 3)), np.full(blocks, 255)]).astype(np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "blocks.npz"
        np.savez(path, cells=grid[np.lexsort(grid.T[::-1])], colors=colors)
        runs = []
        for _ in range(args.repeat):
            done = subprocess.run([sys.executable, "-c", CHILD, str(path), args.size], capture_output=True, text=True)
            if done.returncode != 0:
                sys.exit(done.stderr.strip().splitlines()[-1])
            runs.append(json.loads(done.stdout.strip().splitlines()[-1]))
    best = sorted(runs, key=lambda r: r["render"])[len(runs) // 2]
    print("| triangles | size | render (context, upload, draw, read back) | PNG | renderer |")
    print("| --- | --- | --- | --- | --- |")
    print(f"| {best['triangles']:,} | {args.size} | {best['render']:.2f} s | {best['png']:.2f} s | {best['renderer']} |")


if __name__ == "__main__":
    main()
