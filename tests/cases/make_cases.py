"""Write the golden cases: every listed shared model (and the samples) under each mode, with what voxelize makes of it.

    python tests/cases/make_cases.py          # rewrites tests/cases/*.json from this tree

Each case (in the manner of black's tests/data/cases) names a model, the options, and the expected result:
the block and triangle counts, the histogram of block colours, and the SHA-256 of every file written, or
the one-line error. tests/test_golden_cases.py converts each again and compares. Run this only when a
change alters outputs on purpose, and say why in the commit.
"""

from __future__ import annotations

import collections
import hashlib
import json
import sys
import tempfile
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
MODELS = ROOT.parent / "shared" / "models"
RESOLUTION = 24

#: (label, output suffix, ConvertOptions fields): every mode on every model
MODES = [("surface", ".glb", {}), ("solid", ".glb", {"mode": "solid"}), ("shader", ".glb", {"mode": "shader"})]
#: and every mesher and format on the samples
FORMATS = [("culled", ".gltf", {"mesh": "culled"}), ("cubes", ".ply", {"mesh": "cubes"}),
           ("watertight", ".ply", {"watertight": True}), ("obj", ".obj", {}), ("vox", ".vox", {}),
           ("binvox", ".binvox", {}), ("npz", ".npz", {}), ("palette", ".glb", {"palette": 4}),
           ("dominant", ".glb", {"color_mode": "dominant"}), ("all-surfaces", ".glb", {"color_source": "all"}),
           ("3mf", ".3mf", {}), ("stl", ".stl", {}), ("watertight-glb", ".glb", {"watertight": True})]


#: The inputs, a fixed list: a model the user drops into samples/ (or voxelize's own output there, such as the
#: README's samples/globe.voxel.glb) is no golden case, and a model added to ../shared/models gets one only when
#: it is named here.
SHARED_MODELS = (
    "models/box_textured/glTF-Binary/BoxTextured.glb",
    "models/box_textured/glTF-Embedded/BoxTextured.gltf",
    "models/box_textured/glTF/BoxTextured.gltf",
    "models/box_vertex_colors/BoxVertexColors.gltf",
    "models/broken_glb_infinite_values/BoxWithInfinites.glb",
    "models/broken_glb_truncated/CesiumMilkTruck_truncated_in_bin_chunk.glb",
    "models/broken_glb_truncated/CesiumMilkTruck_truncated_in_json_chunk.glb",
    "models/broken_gltf_accessor_out_of_range/BoxTextured_accessor_out_of_range.gltf",
    "models/broken_gltf_accessor_out_of_range/BoxTextured_index_offset_out_of_range.gltf",
    "models/broken_gltf_index_out_of_range/AllIndicesOutOfRange.gltf",
    "models/broken_gltf_index_out_of_range/IndexOutOfRange.gltf",
    "models/broken_gltf_missing_bin/BoxTextured.gltf",
    "models/broken_obj_malformed/empty.obj",
    "models/broken_obj_malformed/malformed.obj",
    "models/broken_obj_malformed/malformed2.obj",
    "models/broken_obj_missing_texture/spot.obj",
    "models/cesium_milk_truck/CesiumMilkTruck.glb",
    "models/obj_concave_ngon/concave_polygon.obj",
    "models/obj_negative_indices/negative_indices.obj",
    "models/obj_vertex_colors/cube_with_vertexcolors.obj",
    "models/spider/spider.obj",
    "models/spot/spot.obj",
    "models/spot_quads/spot_quadrangulated.obj",
    "models/spot_quads/spot_quadrangulated_mtl.obj",
    "models/stanford_armadillo_remeshed/armadillo.obj",
    "models/stanford_bunny/stanford-bunny.obj",
    "models/stanford_dragon/dragon_vrip_binary.ply",
    "models/stanford_dragon/dragon_vrip_res4.ply",
    "models/suzanne/suzanne.obj",
    "models/texture_transform_test/TextureTransformTest.gltf",
    "models/utah_teapot/teapot.obj",
)
SAMPLES = (
    "samples/crate.obj",
    "samples/globe.glb",
)


def model_files() -> list[tuple[str, Path]]:
    """(name as the cases record it, path): the shared models ("models/...") where ../shared/models is here,
    then the samples ("samples/...")."""
    names = (SHARED_MODELS if MODELS.is_dir() else ()) + SAMPLES
    return [(name, resolve(name)) for name in names]


def resolve(name: str) -> Path:
    return MODELS / name[len("models/"):] if name.startswith("models/") else ROOT / name


def outcome(path: Path, suffix: str, options: dict) -> dict:
    """What voxelize makes of `path`: counts, colour histogram and file hashes, or the error."""
    from voxelize_cli import VoxelizeError, convert, load
    from voxelize_cli.api import ConvertOptions, voxelize

    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / ("out" + suffix)
        try:
            report = convert(path, out, resolution=RESOLUTION, **options)
        except VoxelizeError as err:
            return {"error": str(err).replace(str(path), "MODEL")}
        files = {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(Path(tmp).iterdir())}
    mesh, command = load(path), ConvertOptions(resolution=RESOLUTION, **options)
    blocks = voxelize(mesh, command.voxelize_options(mesh))
    if options.get("palette"):
        from voxelize_cli.api import apply_palette

        blocks, _ = apply_palette(blocks, command.palette_options())
    histogram = collections.Counter(bytes(c).hex() for c in blocks.colors.tolist())
    return {"blocks": report.blocks, "output_triangles": report.output_triangles,
            "colors": dict(sorted(histogram.items())), "files": files}


def cases() -> list[tuple[str, dict]]:
    """(file name, case) for every model and option set."""
    out = []
    for name, _ in model_files():
        sets = MODES + (FORMATS if name.startswith("samples/") else [])
        for label, suffix, options in sets:
            slug = name.replace("/", "__").replace(".", "_") + "__" + label
            out.append((slug + ".json", {"model": name, "suffix": suffix, "options": options}))
    return out


def main() -> None:
    for old in HERE.glob("*.json"):
        old.unlink()
    for file_name, case in cases():
        case["expected"] = outcome(resolve(case["model"]), case["suffix"], case["options"])
        (HERE / file_name).write_text(json.dumps(case, indent=1, sort_keys=True) + "\n")
        print(file_name, flush=True)


if __name__ == "__main__":
    sys.exit(main())
