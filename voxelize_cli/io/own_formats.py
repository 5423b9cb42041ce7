"""Reading back two of voxelize's own outputs for ``voxelize preview``: MagicaVoxel .vox (its models placed by the
scene graph's translations and rotations, as `voxel_write.write_vox` writes them; the palette of the RGBA chunk)
and 3MF (the core specification's mesh objects, their build items' transforms and base-material colours, as
`threemf.write_3mf` writes them). Each becomes a `SourceMesh` coloured per triangle."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..colors import srgb_to_linear
from ..data import Material, SourceMesh
from ..errors import LimitError, ParseError

#: a .vox file holds at most this many voxels a model (256^3), and a 3MF part at most this many bytes unpacked
MAX_VOX_MODEL_VOXELS = 256 ** 3
MAX_3MF_MODEL_BYTES = 4 << 30

def colored_mesh(vertices: np.ndarray, faces: np.ndarray, rgba: np.ndarray, colour_of_face: np.ndarray) -> SourceMesh:
    """A `SourceMesh` whose faces take their colour from `rgba` ((c, 4) sRGB bytes), one material a colour."""
    linear = srgb_to_linear(rgba[:, :3].astype(np.float64) / 255.0)
    materials = tuple(Material(name=f"#{r:02x}{g:02x}{b:02x}", base_color=np.r_[lin, a / 255.0])
                      for (r, g, b, a), lin in zip(rgba.tolist(), linear))
    return SourceMesh(vertices=vertices, faces=faces, uv=None, vertex_colors=None,
                      face_material=colour_of_face.astype(np.int32),
                      materials=materials or (Material(name="", base_color=np.ones(4)),))


# ---------------------------------------------------------------- .vox


def _chunks(data: bytes, start: int, end: int):
    """(tag, content, children start, children end) of each chunk in data[start:end]."""
    at = start
    while at + 12 <= end:
        tag, size, kids = data[at:at + 4], *struct.unpack_from("<ii", data, at + 4)
        if size < 0 or kids < 0 or at + 12 + size + kids > end:
            raise ParseError(f"a .vox chunk {tag!r} runs past the end of the file; the file is truncated")
        yield tag, data[at + 12:at + 12 + size], at + 12 + size, at + 12 + size + kids
        at += 12 + size + kids


def _vox_dict(content: bytes, at: int) -> tuple[dict[str, str], int]:
    count = struct.unpack_from("<i", content, at)[0]
    at += 4
    out = {}
    for _ in range(max(count, 0)):
        parts = []
        for _ in range(2):
            size = struct.unpack_from("<i", content, at)[0]
            parts.append(content[at + 4:at + 4 + size].decode("utf-8", "replace"))
            at += 4 + size
        out[parts[0]] = parts[1]
    return out, at


def _rotation(code: int) -> np.ndarray:
    """MagicaVoxel's packed rotation byte: bits 0-1 and 2-3 the columns of rows 0 and 1's non-zero entries, bits
    4-6 the signs of rows 0-2."""
    first, second = code & 3, (code >> 2) & 3
    third = ({0, 1, 2} - {first, second}).pop() if first != second and max(first, second) < 3 else 2
    matrix = np.zeros((3, 3), np.int64)
    for row, column in enumerate((first, second, third)):
        matrix[row, min(column, 2)] = -1 if code >> (4 + row) & 1 else 1
    return matrix


def read_vox(path: Path) -> SourceMesh:
    """The voxels of a .vox file as unit cubes in y-up axes (the writer's (x, y, z) -> (x, -z, y) undone),
    every model where the scene graph places it."""
    data = Path(path).read_bytes()
    if data[:4] != b"VOX " or len(data) < 20 or data[8:12] != b"MAIN":
        raise ParseError("not a MagicaVoxel .vox file (no 'VOX ' header and MAIN chunk)")
    try:
        models, palette, nodes = [], None, {}
        _, main_size, main_kids = struct.unpack_from("<4sii", data, 8)
        size = None
        for tag, content, _, _ in _chunks(data, 20 + main_size, min(len(data), 20 + main_size + main_kids)):
            if tag == b"SIZE":
                size = np.array(struct.unpack_from("<iii", content), np.int64)
            elif tag == b"XYZI":
                count = struct.unpack_from("<i", content)[0]
                if not 0 <= count <= MAX_VOX_MODEL_VOXELS or 4 + 4 * count > len(content) or size is None:
                    raise ParseError("a .vox model's voxel count does not fit its chunk; the file is corrupt")
                models.append((size, np.frombuffer(content, np.uint8, 4 * count, 4).reshape(-1, 4)))
            elif tag == b"RGBA":
                palette = np.frombuffer(content, np.uint8, 1024).reshape(256, 4)
            elif tag in (b"nTRN", b"nGRP", b"nSHP"):
                node_id = struct.unpack_from("<i", content)[0]
                _, at = _vox_dict(content, 4)
                if tag == b"nTRN":
                    child, _, _, frames = struct.unpack_from("<iiii", content, at)
                    frame, _ = _vox_dict(content, at + 16) if frames > 0 else ({}, at)
                    nodes[node_id] = ("t", [child], frame)
                elif tag == b"nGRP":
                    count = struct.unpack_from("<i", content, at)[0]
                    nodes[node_id] = ("g", list(struct.unpack_from(f"<{count}i", content, at + 4)), {})
                else:
                    nodes[node_id] = ("s", [struct.unpack_from("<i", content, at + 4)[0]], {})
    except struct.error:
        raise ParseError("a .vox chunk is shorter than its fields; the file is truncated") from None
    if palette is None:
        raise ParseError("the .vox file has no RGBA palette chunk (MagicaVoxel's default palette is not read); "
                         "save it from MagicaVoxel again")
    try:
        placed = _placements(nodes, len(models))
    except (ValueError, KeyError, IndexError):
        raise ParseError("a .vox transform frame is not numbers; the file is corrupt") from None
    cells, colours = [], []
    for model, (offset, rotation) in placed:
        if not 0 <= model < len(models):
            raise ParseError(f"the .vox scene names model {model}, which the file does not hold; the file is corrupt")
        size, voxels = models[model]
        local = voxels[:, :3].astype(np.int64) - size // 2  # a model is placed by its centre
        cells.append(local @ rotation.T + offset)
        colours.append(voxels[:, 3])
    if not cells:
        cells, colours = [np.zeros((0, 3), np.int64)], [np.zeros(0, np.uint8)]
    z_up, index = np.concatenate(cells), np.concatenate(colours).astype(np.int64)
    y_up = np.column_stack([z_up[:, 0], z_up[:, 2], -z_up[:, 1]])  # the writer's (x, y, z) -> (x, -z, y) undone
    rgba = np.roll(palette, 1, axis=0)  # file entry i is palette index i + 1
    return blocks_mesh(y_up, rgba[index])


def blocks_mesh(cells: np.ndarray, rgba: np.ndarray) -> SourceMesh:
    """Unit blocks at (k, 3) int64 `cells` with (k, 4) uint8 sRGB colours, as their greedy mesh (the faces
    between a block and an empty cell: what a viewer sees of them), one material a colour."""
    from ..api import build_mesh
    from ..data import QuadMesh, VoxelGrid

    if len(cells) == 0:
        return colored_mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 4), np.uint8), np.zeros(0))
    cells, first = np.unique(cells, axis=0, return_index=True)  # one block a cell (x, y, z order): the first's
    quads = build_mesh(VoxelGrid(cells=cells, colors=np.ascontiguousarray(rgba[first]), block_size=1.0))
    assert isinstance(quads, QuadMesh)  # the greedy mesher's
    corners = np.arange(quads.quad_count)[:, None] * 4
    faces = np.concatenate([corners + [0, 1, 2], corners + [0, 2, 3]], axis=1).reshape(-1, 3)
    palette, colour_of_quad = np.unique(quads.quad_colors, axis=0, return_inverse=True)
    return colored_mesh(quads.world_positions(), faces, palette, np.repeat(colour_of_quad.reshape(-1), 2))


def _placements(nodes: dict, model_count: int) -> list[tuple[int, tuple[np.ndarray, np.ndarray]]]:
    """(model, (translation (3,), rotation (3, 3))) of every shape the scene graph from node 0 reaches (every
    model at the origin when the file has no graph)."""
    if 0 not in nodes:
        return [(m, (np.zeros(3, np.int64), np.eye(3, dtype=np.int64))) for m in range(model_count)]
    out = []
    stack = [(0, np.zeros(3, np.int64), np.eye(3, dtype=np.int64), 0)]
    while stack:
        node_id, offset, rotation, depth = stack.pop()
        if node_id not in nodes or depth > 64:
            raise ParseError("the .vox scene graph names a node it does not hold, or loops; the file is corrupt")
        kind, children, frame = nodes[node_id]
        if kind == "t":
            shift = np.array([int(v) for v in frame.get("_t", "0 0 0").split()][:3] + [0] * 3, np.int64)[:3]
            turn = _rotation(int(frame["_r"])) if "_r" in frame else np.eye(3, dtype=np.int64)
            offset, rotation = offset + rotation @ shift, rotation @ turn
        if kind == "s":
            out.append((children[0], (offset, rotation)))
            continue
        stack.extend((child, offset, rotation, depth + 1) for child in reversed(children))
    return out


# ---------------------------------------------------------------- 3MF

_CORE = "{http://schemas.microsoft.com/3dmanufacturing/core/2015/02}"


def _transform(text: str | None) -> np.ndarray:
    """(4, 4) of a 3MF transform attribute (12 numbers, row vectors: the last three the translation)."""
    if not text:
        return np.eye(4)
    try:
        values = np.array(text.split(), np.float64)
    except ValueError:
        values = np.zeros(0)
    if values.shape != (12,):
        raise ParseError("a 3MF transform does not have 12 numbers; the file is corrupt")
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = values[:9].reshape(3, 3).T, values[9:]
    return matrix


def read_3mf(path: Path, max_triangles: int) -> SourceMesh:
    """The mesh objects of a 3MF's build items (their transforms applied), each triangle coloured by its base
    material (``pid``/``p1``, else its object's ``pid``/``pindex``; white without one)."""
    import xml.etree.ElementTree as ElementTree
    import zipfile

    from .threemf import MODEL_PATH

    try:
        with zipfile.ZipFile(path) as archive:
            if archive.getinfo(MODEL_PATH).file_size > MAX_3MF_MODEL_BYTES:
                raise LimitError(f"its model part unpacks to more than {MAX_3MF_MODEL_BYTES >> 30} GiB")
            root = ElementTree.fromstring(archive.read(MODEL_PATH))
    except (zipfile.BadZipFile, KeyError, ElementTree.ParseError) as err:
        raise ParseError(f"not a 3MF package with a {MODEL_PATH} part ({err.__class__.__name__})") from None
    colours: dict[str, list[tuple[int, int, int, int]]] = {}
    for group in root.iter(f"{_CORE}basematerials"):
        colours[group.get("id", "")] = [_hex_colour(base.get("displaycolor", "#FFFFFFFF"))
                                        for base in group.iter(f"{_CORE}base")]
    palette: list[tuple[int, int, int, int]] = [(255, 255, 255, 255)]  # 0: no material
    first_of: dict[tuple[str | None, str | None], int] = {}  # (group, index) -> palette entry
    objects = {obj.get("id"): obj for obj in root.iter(f"{_CORE}object")}
    vertices, faces, colour_of_face, total, triangles_seen = [], [], [], 0, 0
    for item in root.iter(f"{_CORE}item"):
        obj = objects.get(item.get("objectid"))
        mesh = obj.find(f"{_CORE}mesh") if obj is not None else None
        if obj is None or mesh is None:
            raise ParseError(f"build item {item.get('objectid')!r} is not a mesh object (components are not read)")
        try:
            points = np.array([[float(v.get(k, "nan")) for k in "xyz"] for v in mesh.iter(f"{_CORE}vertex")],
                              np.float64).reshape(-1, 3)
            rows = [(t.get("v1"), t.get("v2"), t.get("v3"), t.get("pid", obj.get("pid")),
                     t.get("p1", obj.get("pindex"))) for t in mesh.iter(f"{_CORE}triangle")]
            triangles_seen += len(rows)
            if triangles_seen > max_triangles:
                raise LimitError(f"the 3MF has more than --max-triangles {max_triangles:,} triangles")
            corners = np.array([[int(str(a)), int(str(b)), int(str(c))] for a, b, c, _, _ in rows],
                               np.int64).reshape(-1, 3)
        except ValueError:
            raise ParseError("a 3MF vertex or triangle holds something other than numbers; the file is corrupt") from None
        if len(corners) and (corners.min() < 0 or corners.max() >= len(points)):
            raise ParseError("a 3MF triangle names a vertex its object does not have; the file is corrupt")
        which = []
        for *_, material_group, material_index in rows:
            key = (material_group, material_index)
            if key not in first_of:
                found = colours.get(material_group or "", [])
                at = int(material_index) if material_index is not None and material_index.isdigit() else -1
                first_of[key] = len(palette) if 0 <= at < len(found) else 0
                if first_of[key]:
                    palette.append(found[at])
            which.append(first_of[key])
        matrix = _transform(item.get("transform"))
        vertices.append(points @ matrix[:3, :3].T + matrix[:3, 3])
        faces.append(corners + total)
        colour_of_face.append(np.array(which, np.int64))
        total += len(points)
    if not vertices:
        return colored_mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.array(palette, np.uint8), np.zeros(0))
    return colored_mesh(np.concatenate(vertices), np.concatenate(faces), np.array(palette, np.uint8),
                        np.concatenate(colour_of_face))


def _hex_colour(text: str) -> tuple[int, int, int, int]:
    digits = text.lstrip("#")
    if len(digits) not in (6, 8) or any(c not in "0123456789abcdefABCDEF" for c in digits):
        raise ParseError(f"a 3MF displaycolor {text[:20]!r} is not #RRGGBB or #RRGGBBAA; the file is corrupt")
    r, g, b = (int(digits[i:i + 2], 16) for i in (0, 2, 4))
    return r, g, b, int(digits[6:8], 16) if len(digits) == 8 else 255
