"""Peak memory of each stage of a surface conversion, in one process: where a model's peak comes from.

Run:  python bench/stage_memory.py MODEL RESOLUTION
      python bench/stage_memory.py ../shared/models/spot/spot.obj 512

The stages of `voxelize_surface` run one after another: the surface pass (`surface_pieces`, its pieces clipped
and shaded), the outside flood (`exposed_faces`), the visible pieces (`visible_pieces`) and the average colours
(`block_colors`). Before each stage the process's peak RSS is reset to its current RSS (5 written to
/proc/self/clear_refs, Linux), so each line gives the memory held when the stage starts, the stage's own peak,
and what it holds when done. The whole process's peak (bench_textured, pair_builds) is the largest stage peak;
threads and the allocator make it vary by a few MiB from run to run, so run it a few times, each in a process of
its own (a second conversion in the same process starts from what the allocator kept of the first).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _status(field: str) -> float:
    """A /proc/self/status field in MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {field} in /proc/self/status")


def _stage(name: str, work, *arguments):
    """work(*arguments) with the peak reset first; prints (held before, peak, held after) in MiB; its result."""
    Path("/proc/self/clear_refs").write_text("5")
    before = _status("VmRSS")
    result = work(*arguments)
    print(f"  {name:8} {before:6.0f} -> peak {_status('VmHWM'):6.0f} -> {_status('VmRSS'):6.0f} MiB", flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("resolution", type=int)
    args = parser.parse_args()

    from voxelize_cli import load
    from voxelize_cli.options import GridOptions
    from voxelize_cli.voxelizers.block_colors import block_colors, shade_table
    from voxelize_cli.voxelizers.surface import surface_pieces
    from voxelize_cli.voxelizers.visibility import exposed_faces, visible_pieces

    mesh = load(args.model)
    extent = float((mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)).max())
    options = GridOptions(block_size=extent / args.resolution)
    print(f"{args.model} at {args.resolution}: read, holding {_status('VmRSS'):.0f} MiB")
    pieces, cells = _stage("pieces", surface_pieces, mesh, float(options.block_size), shade_table(mesh, options))
    exposed = _stage("exposed", exposed_faces, cells)
    visible = _stage("visible", visible_pieces, pieces, cells, exposed)
    del exposed  # as voxelize_surface lets it go
    _stage("colours", block_colors, mesh, pieces, len(cells), options, visible)


if __name__ == "__main__":
    main()
