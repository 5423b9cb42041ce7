"""Image-space colour fidelity: the source model and its blocks seen by the same orthographic cameras.

Run:  python bench/fidelity.py [--resolution 48] [--points 4000000] [--pixels-per-block 4]

For each model, six unlit orthographic views along the axes (+x, -x, +y, -y, +z, -z): the source is drawn
as area-uniform surface points (nearest point per pixel wins), the blocks as cubes (nearest block per
pixel). Pixels that both cover, away from the silhouette (the source's coverage eroded by one block),
are compared: mean and 95th percentile of the OKLab difference x 100. Each model runs with
``--color-source all`` (every surface in a block) and ``visible`` (the default: what is seen from outside).

The source's colours come from our own loader and surface sampler (`block_colors.surface_colors`), so
this measures the voxelization, not the loading; the texture-transform sample's loading is checked
against hand-computed texels in tests/test_gltf_read.py. Models: the shared textured models (skipped
when ../shared/models is absent) and two layered models built here (a red cap over a yellow neck, a red
label shell around a blue body).
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np
from scipy import ndimage

from voxelize_cli import GridOptions, load, voxelize
from voxelize_cli.colors import linear_to_rgba_bytes
from voxelize_cli.data import Material, SourceMesh
from voxelize_cli.palette import oklab
from voxelize_cli.voxelizers.block_colors import surface_colors

MODELS = Path(__file__).resolve().parent.parent.parent / "shared" / "models"
SHARED = ["spot/spot.obj", "cesium_milk_truck/CesiumMilkTruck.glb", "box_textured/glTF-Binary/BoxTextured.glb",
          "texture_transform_test/TextureTransformTest.gltf", "spider/spider.obj"]
VIEWS = [(axis, sign) for axis in range(3) for sign in (1, -1)]


def boxes(parts) -> SourceMesh:
    """Closed axis-aligned boxes [(lo, hi, sRGB bytes), ...], one material each."""
    import trimesh

    vertices, faces, material, materials = [], [], [], []
    for i, (lo, hi, rgb) in enumerate(parts):
        box = trimesh.creation.box(bounds=(lo, hi))
        faces.append(box.faces + sum(len(v) for v in vertices))
        vertices.append(box.vertices)
        material += [i] * len(box.faces)
        materials.append(Material(f"m{i}", np.r_[(np.array(rgb) / 255.0) ** 2.2, 1.0]))
    return SourceMesh(vertices=np.concatenate(vertices), faces=np.concatenate(faces).astype(np.int64), uv=None,
                      vertex_colors=None, face_material=np.array(material, np.int32), materials=tuple(materials))


def layered_models() -> dict[str, SourceMesh]:
    red, yellow, blue = (220, 30, 30), (240, 200, 40), (40, 60, 200)
    bottle = boxes([((-1, -1, 0), (1, 1, 8), yellow), ((-1.03, -1.03, 5), (1.03, 1.03, 8.03), red)])
    label = boxes([((-2, -2, 0), (2, 2, 6), blue), ((-2.03, -2.03, 1.5), (2.03, 2.03, 4.5), red)])
    return {"layered: cap over neck": bottle, "layered: label over body": label}


def source_samples(mesh: SourceMesh, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) area-uniform points on the surface and their (n, 3) sRGB bytes."""
    rng = np.random.default_rng(seed)
    tri = mesh.triangles
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    points, colours = [], []
    for start in range(0, n, 1 << 20):
        m = min(1 << 20, n - start)
        face = rng.choice(len(tri), m, p=area / area.sum())
        r = np.sqrt(rng.random(m))
        t = rng.random(m)
        bary = np.column_stack([1 - r, r * (1 - t), r * t])
        points.append(np.einsum("qk,qkj->qj", bary, tri[face]))
        colours.append(linear_to_rgba_bytes(surface_colors(mesh, face, bary))[:, :3])
    return np.concatenate(points), np.concatenate(colours)


def render(uv: np.ndarray, depth: np.ndarray, rgb: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(h, w, 3) int16 image: at each pixel the colour of the nearest (largest depth) item, -1 where none.
    uv: (n, 2) int64 pixel indices (items outside the image are dropped)."""
    h, w = shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    flat = uv[inside, 1] * w + uv[inside, 0]
    order = np.lexsort((-depth[inside], flat))
    flat, first = flat[order], rgb[inside][order]
    keep = np.r_[True, flat[1:] != flat[:-1]]
    image = np.full((h * w, 3), -1, np.int16)
    image[flat[keep]] = first[keep]
    return image.reshape(h, w, 3)


def views(mesh: SourceMesh, resolution: int, points: int, ppb: int, color_source: str, samples=None):
    """OKLab differences x 100 of the compared pixels of all six views."""
    extent = float((mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)).max())
    s = extent / resolution
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = voxelize(mesh, GridOptions(block_size=s, color_source=color_source))
    cells, colours = grid.cells, grid.colors[:, :3]
    sample_points, sample_rgb = samples if samples is not None else source_samples(mesh, points)
    lo = cells.min(axis=0) - 0.5  # the image frame: the blocks' box, in grid units, ppb pixels a block
    size = cells.max(axis=0) - cells.min(axis=0) + 1
    within = (np.arange(ppb * ppb) // ppb, np.arange(ppb * ppb) % ppb)
    differences = []
    for axis, sign in VIEWS:
        u, w = (axis + 1) % 3, (axis + 2) % 3
        shape = (int(size[w]) * ppb, int(size[u]) * ppb)
        grid_points = sample_points / s
        source = render(np.floor((grid_points[:, [u, w]] - lo[[u, w]]) * ppb).astype(np.int64),
                        sign * grid_points[:, axis], sample_rgb, shape)
        corner = ((cells[:, [u, w]] - cells.min(axis=0)[[u, w]]) * ppb).astype(np.int64)
        block_px = (corner[:, None, :] + np.stack(within, axis=1)[None]).reshape(-1, 2)
        blocks = render(block_px, np.repeat(sign * cells[:, axis].astype(np.float64), ppb * ppb),
                        np.repeat(colours, ppb * ppb, axis=0), shape)
        covered = ndimage.binary_erosion(source[..., 0] >= 0, iterations=ppb) & (blocks[..., 0] >= 0)
        a = oklab(source[covered].astype(np.uint8))
        b = oklab(blocks[covered].astype(np.uint8))
        differences.append(100 * np.linalg.norm(a - b, axis=1))
    return np.concatenate(differences)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=48)
    parser.add_argument("--points", type=int, default=4_000_000, help="source surface samples per model")
    parser.add_argument("--pixels-per-block", type=int, default=4)
    args = parser.parse_args()
    models = layered_models()
    for name in SHARED:
        if (MODELS / name).exists():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                models[name] = load(MODELS / name)
    print(f"resolution {args.resolution}, {args.points:,} source points, {args.pixels_per_block} px a block; "
          "OKLab difference x 100 over the pixels both cover, away from silhouettes\n")
    print("| model | pixels | all: mean | all: p95 | visible: mean | visible: p95 |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for name, mesh in models.items():
        samples = source_samples(mesh, args.points)
        row = []
        for source in ("all", "visible"):
            d = views(mesh, args.resolution, args.points, args.pixels_per_block, source, samples)
            row += [f"{d.mean():.2f}", f"{np.percentile(d, 95):.2f}"]
        print(f"| {name} | {len(d):,} | " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
