"""Bytes of our glTF outputs in each mode beside gltfpack's re-encodings of the same model.

Run:  python bench/bench_gltf_size.py
      GLTFPACK="node tests/gltf_validator/node_modules/gltfpack/cli.js" python bench/bench_gltf_size.py
      (else `gltfpack` on PATH, if any)

Rows (../shared/models): Spot and the milk truck at 128, the Stanford dragon at 256 and 1024. For each: our GLB
in the three modes, bytes and bytes a triangle: the default (core glTF: shared vertices, no normals, uint16-index
primitives, colours as normalized shorts), ``--quantize`` (KHR_mesh_quantization: positions as lattice integers)
and ``--compress`` (EXT_meshopt_compression on top). Then, when gltfpack is installed (npm package `gltfpack`),
its three outputs of our default file, each beside our mode of the same kind, as ours / gltfpack's: ``-noq``
(core glTF, its own vertex sharing, 8-bit colours) against our default, its default (KHR_mesh_quantization)
against ``--quantize``, and ``-cc`` (EXT_meshopt_compression on top) against ``--compress``. gltfpack must read
every file of ours back (exit 0). Sizes are exact: the same numbers on every machine.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

MODELS = Path(__file__).resolve().parent.parent.parent / "shared" / "models"
ROWS = [("spot", MODELS / "spot" / "spot.obj", 128),
        ("milk truck", MODELS / "cesium_milk_truck" / "CesiumMilkTruck.glb", 128),
        ("dragon", MODELS / "stanford_dragon" / "dragon_vrip_binary.ply", 256),
        ("dragon", MODELS / "stanford_dragon" / "dragon_vrip_binary.ply", 1024)]
PACKED = [("gltfpack -noq", ["-noq"]), ("gltfpack", []), ("gltfpack -cc", ["-cc"])]


MODES = [("default", {}), ("--quantize", {"quantize": True}), ("--compress", {"compress": True})]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=len(ROWS), help="the first N rows only")
    args = parser.parse_args()
    gltfpack = shlex.split(os.environ["GLTFPACK"]) if os.environ.get("GLTFPACK") else (
        [shutil.which("gltfpack")] if shutil.which("gltfpack") else None)
    from voxelize_cli import convert

    head = ["model", "resolution", "triangles", *(f"{mode} (bytes, a triangle)" for mode, _ in MODES)]
    if gltfpack:
        head += [f"{name} (ours / it)" for name, _ in PACKED]
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    with tempfile.TemporaryDirectory() as tmp:
        for name, path, resolution in ROWS[:args.rows]:
            if not path.is_file():
                print(f"| {name} | {resolution} | (not here: {path}) |")
                continue
            sizes = []
            for mode, options in MODES:
                ours = Path(tmp) / f"{path.stem}-{resolution}-{len(sizes)}.glb"
                report = convert(path, ours, resolution=resolution, **options)
                sizes.append(ours.stat().st_size)
                if gltfpack:
                    check = subprocess.run([*gltfpack, "-i", str(ours), "-o", str(Path(tmp) / "check.glb")],
                                           capture_output=True, text=True)
                    if check.returncode != 0:
                        raise SystemExit(f"gltfpack could not read our {mode} {ours.name}: {check.stderr.strip()}")
            triangles = report.output_triangles
            cells = [name, str(resolution), f"{triangles:,}", *(f"{n:,} ({n / triangles:.1f})" for n in sizes)]
            if gltfpack:
                default = Path(tmp) / f"{path.stem}-{resolution}-0.glb"
                for (_, flags), ours_size in zip(PACKED, sizes):
                    packed = Path(tmp) / "packed.glb"
                    subprocess.run([*gltfpack, "-i", str(default), "-o", str(packed), *flags], check=True,
                                   capture_output=True)
                    cells.append(f"{packed.stat().st_size:,} ({ours_size / packed.stat().st_size:.2f})")
            print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    sys.exit(main())
