"""Textured models, whole process: voxelize with its texture, without it (``--no-texture``), and obj2voxel.

Run:  python bench/bench_textured.py [--repeat 5] [--batch 100] [--dragon] [--voxelize PATH]
      OBJ2VOXEL=/path/to/obj2voxel python bench/bench_textured.py   # pairs each OBJ row with obj2voxel

obj2voxel is ``$OBJ2VOXEL``, else what ../shared/tools/peers/build.sh builds:
``${TMPDIR:-/tmp}/perf/peers/obj2voxel/build/obj2voxel``, run with its default of two threads (``-j`` unset).
``--dragon`` adds the untextured Stanford dragon as OBJ (exported as bench_obj.py does) at 256 and 1024.

Rows (../shared/models): Spot (5,856 triangles, one 1024 x 1024 PNG) and the spider (1,368 triangles, five
JPGs) at 128 and 512, bob where the shared models have it, Spot with its texture scaled to 4096 x 4096 (made
here), and the glTF models (the milk truck, box textured, the texture transform test; obj2voxel reads OBJ
only). Then a batch: --batch copies of Spot at 128, ``voxelize --jobs 2`` against ``xargs -P2 obj2voxel``.

Every run is a fresh process, timed from start to exit, with its peak memory and CPU seconds (wait4); the
commands take turns in each repeat (A B C A B C ...), so a load spike hits them alike; medians are shown.
obj2voxel runs from the model's folder (it resolves ``mtllib`` against the working directory and silently
drops the texture otherwise), as ``obj2voxel IN OUT.ply -r N`` (its default colour strategy).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_obj import MAKE_INPUTS, MODELS, cell, median, run_timed, warn_if_editable  # noqa: E402


def find_obj2voxel() -> str | None:
    """``$OBJ2VOXEL``, else the peers' build folder's obj2voxel if it is there."""
    given = os.environ.get("OBJ2VOXEL")
    if given:
        return given
    built = Path(os.environ.get("TMPDIR") or "/tmp") / "perf" / "peers" / "obj2voxel" / "build" / "obj2voxel"
    return str(built) if built.exists() else None


def spot_with_big_texture(folder: Path, size: int = 4096) -> Path:
    """A copy of Spot whose texture is scaled (bicubic) to size x size, made in a child process: Linux keeps a
    process's peak memory across exec, so a 4096 x 4096 image in this process would raise every child's."""
    source = MODELS / "spot"
    for name in ("spot.obj", "spot.mtl"):
        shutil.copy(source / name, folder / name)
    subprocess.run([sys.executable, "-c", "import sys; from PIL import Image; "
                    "Image.open(sys.argv[1]).resize((int(sys.argv[3]),) * 2, Image.BICUBIC).save(sys.argv[2])",
                    str(source / "spot_texture.png"), str(folder / "spot_texture.png"), str(size)], check=True)
    return folder / "spot.obj"


def ratio(a: float | None, b: float | None) -> str:
    return f"{a / b:.2f}x" if a and b else ""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--batch", type=int, default=100, help="copies of Spot in the batch row (0: no batch)")
    parser.add_argument("--timeout", type=float, default=600)
    parser.add_argument("--dragon", action="store_true", help="add the untextured dragon OBJ at 256 and 1024")
    parser.add_argument("--voxelize", help="the voxelize executable (default: this Python's)")
    parser.add_argument("--only", nargs="*", help="only the rows whose label and resolution (spot:512) are named")
    args = parser.parse_args()
    warn_if_editable()
    script = Path(sys.executable).parent / "voxelize"
    voxelize = args.voxelize or (str(script) if script.exists() else shutil.which("voxelize") or "voxelize")
    obj2voxel = find_obj2voxel()
    if not obj2voxel:
        print("no obj2voxel (set OBJ2VOXEL, or run ../shared/tools/peers/build.sh): voxelize alone\n", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        (tmp / "big").mkdir()
        rows = [("Spot", MODELS / "spot" / "spot.obj", 128), ("Spot", MODELS / "spot" / "spot.obj", 512),
                ("spider", MODELS / "spider" / "spider.obj", 128), ("spider", MODELS / "spider" / "spider.obj", 512),
                ("bob", MODELS / "bob" / "bob_tri.obj", 128), ("bob", MODELS / "bob" / "bob_tri.obj", 512)]
        if args.dragon and (MODELS / "stanford_dragon").exists():
            subprocess.run([sys.executable, "-c", MAKE_INPUTS, tmp, MODELS / "stanford_dragon" / "dragon_vrip_binary.ply"],
                           check=True)
            rows += [("dragon (untextured)", tmp / "dragon.obj", 256), ("dragon (untextured)", tmp / "dragon.obj", 1024)]
        rows = [r for r in rows if r[1].exists()]
        if (MODELS / "spot" / "spot_texture.png").exists():
            rows.append(("Spot, texture 4096 x 4096", spot_with_big_texture(tmp / "big"), 512))
        for name in ("cesium_milk_truck/CesiumMilkTruck.glb", "box_textured/glTF/BoxTextured.gltf",
                     "texture_transform_test/TextureTransformTest.gltf"):
            if (MODELS / name).exists():
                rows += [(Path(name).stem, MODELS / name, res) for res in (128, 512)]
        print("| model | resolution | voxelize | --no-texture | textured / untextured | obj2voxel | voxelize / obj2voxel |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        if args.only:
            rows = [r for r in rows if f"{r[0].split()[0].lower()}:{r[2]}" in args.only]
        for label, path, res in rows:
            out = str(tmp / "out.glb")
            commands = {"textured": [voxelize, str(path), "-o", out, "--resolution", str(res), "-q", "--force"]}
            commands["untextured"] = [*commands["textured"], "--no-texture"]
            if obj2voxel and path.suffix == ".obj":
                commands["obj2voxel"] = [obj2voxel, path.name, str(tmp / "peer.ply"), "-r", str(res)]
            runs: dict[str, list[dict]] = {name: [] for name in commands}
            for _ in range(args.repeat):
                for name, argv in commands.items():
                    cwd = path.parent if name == "obj2voxel" else None
                    runs[name].append(run_timed(argv, args.timeout, cwd=cwd))
            ours, plain = median(runs["textured"], "seconds"), median(runs["untextured"], "seconds")
            peer = median(runs.get("obj2voxel", []), "seconds")
            print(f"| {label} | {res} | {cell(runs['textured'])} | {cell(runs['untextured'])} | "
                  f"{ratio(ours, plain)} | {cell(runs['obj2voxel']) if 'obj2voxel' in runs else ''} | "
                  f"{ratio(ours, peer)} |", flush=True)
        if args.batch and (MODELS / "spot" / "spot.obj").exists():
            batch(tmp, voxelize, obj2voxel, args)


def batch(tmp: Path, voxelize: str, obj2voxel: str | None, args) -> None:
    """--batch copies of Spot (with its MTL and texture) in one folder, at 128: voxelize --jobs 2 against
    xargs -P2 obj2voxel, wall and CPU seconds."""
    folder = tmp / "batch"
    folder.mkdir()
    for name in ("spot.mtl", "spot_texture.png"):
        shutil.copy(MODELS / "spot" / name, folder / name)
    text = (MODELS / "spot" / "spot.obj").read_bytes()
    names = [f"spot{i:03d}.obj" for i in range(args.batch)]
    for name in names:
        (folder / name).write_bytes(text)
    commands = {"voxelize --jobs 2": [voxelize, str(folder), "--out-dir", str(tmp / "out"), "--resolution", "128",
                                      "--jobs", "2", "-q", "--force"]}
    if obj2voxel:
        listing = "\n".join(names)
        commands["xargs -P2 obj2voxel"] = ["sh", "-c", f"printf '%s\\n' '{listing}' | xargs -P2 -I{{}} "
                                           f"'{obj2voxel}' {{}} '{tmp}/{{}}.ply' -r 128"]
    runs: dict[str, list[dict]] = {name: [] for name in commands}
    for _ in range(args.repeat):
        for name, argv in commands.items():
            runs[name].append(run_timed(argv, args.timeout * 4, cwd=folder))
    print(f"\n{args.batch} copies of Spot at 128 (medians of {args.repeat}):\n")
    print("| command | wall | CPU | CPU a file |")
    print("| --- | --- | --- | --- |")
    for name, result in runs.items():
        wall, cpu = median(result, "seconds"), median(result, "cpu_seconds")
        if wall is None:
            print(f"| {name} | {result[0].get('error', 'n/a')} | | |")
            continue
        print(f"| {name} | {wall:.2f} s | {cpu:.2f} s | {cpu / args.batch:.3f} s |")
    if obj2voxel:
        ours, peer = (median(result, "seconds") for result in runs.values())
        print(f"\nvoxelize / obj2voxel: {ratio(ours, peer)}")


if __name__ == "__main__":
    sys.exit(main())
