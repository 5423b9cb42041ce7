"""Bytes of our glTF outputs beside gltfpack's re-encodings of the same files.

Run:  python bench/bench_gltf_size.py
      GLTFPACK=/path/to/gltfpack python bench/bench_gltf_size.py   # else `gltfpack` on PATH, if any

Rows (../shared/models): Spot and the milk truck at 128, the Stanford dragon at 256 and 1024. For each: our
GLB (the default layout: shared vertices, no normals, uint16-index primitives, colours as normalized
shorts), its bytes and bytes a triangle, then gltfpack's three outputs of that same file when gltfpack is
installed (npm package `gltfpack`): ``-noq`` (core glTF, its own vertex sharing, 8-bit colours), the
default (KHR_mesh_quantization) and ``-cc`` (EXT_meshopt_compression on top), and each file's ratio to ours.
Every file is read back by gltfpack, which must exit 0. Sizes are exact: the same numbers on every machine.
"""

from __future__ import annotations

import argparse
import os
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=len(ROWS), help="the first N rows only")
    args = parser.parse_args()
    gltfpack = os.environ.get("GLTFPACK") or shutil.which("gltfpack")
    from voxelize_cli import convert

    head = ["model", "resolution", "triangles", "ours (bytes)", "bytes a triangle"]
    if gltfpack:
        head += [f"{name} (x ours)" for name, _ in PACKED]
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    with tempfile.TemporaryDirectory() as tmp:
        for name, path, resolution in ROWS[:args.rows]:
            if not path.is_file():
                print(f"| {name} | {resolution} | (not here: {path}) |")
                continue
            ours = Path(tmp) / f"{path.stem}-{resolution}.glb"
            report = convert(path, ours, resolution=resolution)
            size = ours.stat().st_size
            cells = [name, str(resolution), f"{report.output_triangles:,}", f"{size:,}",
                     f"{size / report.output_triangles:.1f}"]
            if gltfpack:
                check = subprocess.run([gltfpack, "-i", str(ours), "-o", str(Path(tmp) / "check.glb")],
                                       capture_output=True, text=True)
                if check.returncode != 0:
                    raise SystemExit(f"gltfpack could not read our {ours.name}: {check.stderr.strip()}")
                for _, flags in PACKED:
                    packed = Path(tmp) / "packed.glb"
                    subprocess.run([gltfpack, "-i", str(ours), "-o", str(packed), *flags], check=True,
                                   capture_output=True)
                    cells.append(f"{packed.stat().st_size:,} ({packed.stat().st_size / size:.2f})")
            print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    sys.exit(main())
