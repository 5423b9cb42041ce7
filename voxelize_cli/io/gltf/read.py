"""glTF 2.0 reader (.gltf with external or data-URI resources, and .glb), Khronos glTF 2.0 spec."""

from __future__ import annotations

import urllib.parse
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ...data import Material, SourceMesh
from ...errors import LimitError, MissingResourceError, ParseError, VoxelizeWarning
from ..companions import ModelFiles
from ..registry import register_reader
from ..textures import decode_texture_bytes
from .document import Document, checked_index, checked_number, checked_numbers, checked_object, parse_glb, parse_json
from .extensions import refuse_unsupported
from .pose import default_weights, morphed, skin_matrices, skinned
from .primitive import PrimitiveSource

_WRAP = {10497: "repeat", 33071: "clamp", 33648: "mirror"}
_MAX_NODE_DEPTH = 256


# JSON values are checked where they are read: a value of the wrong type is a corrupt file, one line.


def _node_matrix(node: dict) -> np.ndarray:
    """(4, 4) local transform of a node: its matrix, or T * R * S."""
    try:
        return _node_matrix_unchecked(node)
    except (TypeError, ValueError):  # numbers that are not numbers: lists of dicts, strings, ...
        raise ParseError("a node transform holds something other than numbers; the file is corrupt") from None


def _node_matrix_unchecked(node: dict) -> np.ndarray:
    if "matrix" in node:
        m = np.asarray(node["matrix"], dtype=np.float64)
        if m.shape != (16,):
            raise ParseError("a node matrix does not have 16 numbers")
        return m.reshape(4, 4).T  # glTF stores column-major
    t = np.asarray(node.get("translation", [0, 0, 0]), dtype=np.float64)
    x, y, z, w = np.asarray(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
    s = np.asarray(node.get("scale", [1, 1, 1]), dtype=np.float64)
    if t.shape != (3,) or s.shape != (3,):
        raise ParseError("a node translation or scale does not have 3 numbers")
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3] = r * s
    m[:3, 3] = t
    return m


def _texture_transform(info: dict) -> tuple[np.ndarray, int]:
    """(3, 3) KHR_texture_transform matrix of a textureInfo, and the texCoord set it reads."""
    ext = checked_object(info.get("extensions", {}), "a textureInfo's extensions").get("KHR_texture_transform")
    tex_coord = checked_index(info.get("texCoord", 0), "a textureInfo's texCoord")
    if not isinstance(ext, dict):
        return np.eye(3), tex_coord
    ox, oy = checked_numbers(ext.get("offset", [0.0, 0.0]), 2, "KHR_texture_transform.offset")
    rot = checked_number(ext.get("rotation", 0.0), "KHR_texture_transform.rotation")
    sx, sy = checked_numbers(ext.get("scale", [1.0, 1.0]), 2, "KHR_texture_transform.scale")
    c, s = np.cos(rot), np.sin(rot)
    translation = np.array([[1, 0, ox], [0, 1, oy], [0, 0, 1]], dtype=np.float64)
    # u' = cos u + sin v, v' = -sin u + cos v: the turn that Blender, three.js and the Khronos sample
    # TextureTransformTest agree on (the extension's GLSL listing has it the other way, KhronosGroup/glTF#1563)
    rotation = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]], dtype=np.float64)
    scale = np.diag([sx, sy, 1.0])
    return translation @ rotation @ scale, checked_index(ext.get("texCoord", tex_coord), "KHR_texture_transform.texCoord")


class _MaterialTable:
    """glTF materials turned into ours, with images decoded once each."""

    def __init__(self, gltf: Document):
        self.gltf = gltf
        self.options = gltf.files.options
        self.materials: list[Material] = [Material(name="", base_color=np.ones(4))]  # 0: glTF's default material
        self.by_index: dict[int, int] = {}
        self.uv_info: dict[int, tuple[np.ndarray, int]] = {}
        self.images: dict[int, np.ndarray | None] = {}

    def lookup(self, index: int | None) -> tuple[int, np.ndarray, int]:
        """(our material index, uv transform (3, 3), texCoord set) for glTF material `index`."""
        if index is None:
            return 0, np.eye(3), 0
        if checked_index(index, "a primitive's material") not in self.by_index:
            self.by_index[index] = len(self.materials)
            material, transform = self._convert(index)
            self.materials.append(material)
            self.uv_info[index] = transform
        return self.by_index[index], *self.uv_info[index]

    def _convert(self, index: int) -> tuple[Material, tuple[np.ndarray, int]]:
        mat = self.gltf.get("materials", index)
        name = str(mat.get("name", f"material {index}"))
        pbr = checked_object(mat.get("pbrMetallicRoughness", {}), f"material {name!r}'s pbrMetallicRoughness")
        factor = checked_numbers(pbr.get("baseColorFactor", [1, 1, 1, 1]), 4, f"material {name!r}'s baseColorFactor")
        info = pbr.get("baseColorTexture")
        if not isinstance(info, dict) or not self.options.texture:
            return Material(name=name, base_color=factor), (np.eye(3), 0)
        texture = self.gltf.get("textures", info.get("index"))
        sampler = self.gltf.get("samplers", texture["sampler"]) if "sampler" in texture else {}
        wrap_u, wrap_v = (_WRAP.get(mode, "repeat") if type(mode) is int else "repeat"
                          for mode in (sampler.get("wrapS", 10497), sampler.get("wrapT", 10497)))
        wrap = (wrap_u, wrap_v)
        source = texture.get("source")
        for ext in checked_object(texture.get("extensions", {}), f"texture {info.get('index')}'s extensions").values():
            # EXT_texture_webp and the like
            if isinstance(ext, dict) and "source" in ext:
                source = ext["source"] if source is None else source
        texels, where = self._image(source, name)
        return (Material(name=name, base_color=factor, texture=texels, wrap=wrap, texture_path=where),
                _texture_transform(info))

    def _image(self, index, material: str) -> tuple[np.ndarray | None, str]:
        image = self.gltf.get("images", index)
        where = str(image.get("uri", f"image {index} (embedded)"))
        if where.startswith("data:"):
            where = f"image {index} (data URI)"
        if index not in self.images:
            try:
                if "bufferView" in image:
                    data, start, length, _ = self.gltf.view_bytes(image["bufferView"])
                    raw = data[start: start + length]
                else:
                    raw = self.gltf.resource(str(image.get("uri", "")), "image")
            except (MissingResourceError, ParseError, OSError) as err:
                warnings.warn(f"texture not found for material {material!r}: {where} ({err}); "
                              "using the material colour instead", VoxelizeWarning, stacklevel=2)
                self.images[index] = None
            else:
                self.images[index] = decode_texture_bytes(raw, material, where, self.options.max_texture_pixels)
        return self.images[index], where


def read_gltf(path: Path, files: ModelFiles) -> SourceMesh:
    """Read every triangle primitive of the default scene as a viewer draws it at rest: node transforms,
    morph targets at their default weights and skins applied."""
    data = files.read_model()
    if data[:4] == b"glTF":
        doc, bin_chunk = parse_glb(data)
    elif path.suffix.lower() == ".glb":
        raise ParseError("not a GLB file (wrong magic bytes); check the file or its extension")
    else:
        doc, bin_chunk = parse_json(data), None
    refuse_unsupported(doc)
    gltf = Document(files, doc, bin_chunk)
    table = _MaterialTable(gltf)
    instances, world_of = _scene_meshes(gltf, files.options.max_triangles)
    parts: list[dict] = []
    for matrix, mesh_index, node_index in instances:
        mesh, node = gltf.get("meshes", mesh_index), gltf.get("nodes", node_index)
        weights = default_weights(gltf, node, mesh, mesh_index)
        skin = skin_matrices(gltf, node["skin"], world_of) if "skin" in node else None
        for prim in _list(mesh, "primitives", f"mesh {mesh_index}"):
            part = _read_primitive(gltf, prim, _Placement(matrix, weights, skin), table)
            if part is not None:
                parts.append(part)
    return _merge(parts, tuple(table.materials))


def _primitive_triangles(gltf: Document, prim) -> int:
    """How many triangles a primitive holds, from its accessors' counts (nothing decoded)."""
    if not isinstance(prim, dict):
        raise ParseError("a mesh primitive is not a JSON object; the file is corrupt")
    attrs = checked_object(prim.get("attributes", {}), "a primitive's attributes")
    if "POSITION" not in attrs:
        return 0
    count = gltf.count(prim["indices"] if "indices" in prim else attrs["POSITION"])
    mode = prim.get("mode", 4)
    if mode == 4:
        return count // 3
    return max(count - 2, 0) if mode in (5, 6) else 0


def _list(obj: dict, key: str, what: str) -> list:
    """`obj[key]` (default []), which must be a JSON array."""
    value = obj.get(key, [])
    if not isinstance(value, list):
        raise ParseError(f"{what}'s {key!r} is not an array; the file is corrupt")
    return value


def _scene_roots(gltf: Document) -> list:
    """The root nodes of the default scene (or, with no scene, every node that is nobody's child)."""
    doc = gltf.doc
    nodes = _list(doc, "nodes", "the file")
    if doc.get("scenes"):
        roots = _list(gltf.get("scenes", doc.get("scene", 0)), "nodes", "the scene")
        return [checked_index(root, "a scene's node") for root in roots]
    children = {c for i in range(len(nodes)) for c in _children(gltf, i)}
    return [i for i in range(len(nodes)) if i not in children]


def _children(gltf: Document, index) -> list[int]:
    """Node `index`'s children: a JSON array of node indices."""
    children = _list(gltf.get("nodes", index), "children", f"node {index}")
    if not all(type(c) is int for c in children):
        raise ParseError(f"node {index}'s children are not all node indices; the file is corrupt")
    return children


def _instance_counts(gltf: Document, roots: list) -> dict[int, int]:
    """How many times each node reachable from `roots` is instanced (nodes that share children multiply:
    a few dozen can mean 2^40), counted over the node graph without walking the instances.

    Raises ParseError for a cycle.
    """
    children: dict[int, list[int]] = {}  # of every node reachable from the roots
    stack = list(roots)
    while stack:
        index = stack.pop()
        if index not in children:
            children[index] = _children(gltf, index)
            stack.extend(children[index])
    indegree = dict.fromkeys(children, 0)
    for kids in children.values():
        for child in kids:
            indegree[child] += 1
    order: list[int] = []  # parents before children (Kahn's algorithm)
    ready = [i for i in children if indegree[i] == 0]
    while ready:
        index = ready.pop()
        order.append(index)
        for child in children[index]:
            indegree[child] -= 1
            if indegree[child] == 0:
                ready.append(child)
    if len(order) != len(children):
        raise ParseError("the node hierarchy has a cycle or is too deep; the file is corrupt")
    counts = dict.fromkeys(children, 0)
    for root in roots:
        counts[root] += 1
    for index in order:
        for child in children[index]:
            counts[child] += counts[index]  # Python integers: no overflow at 2^40 or 2^4000
    return counts


def _scene_meshes(gltf: Document, max_triangles: int) -> tuple[list[tuple[np.ndarray, int, int]], dict[int, np.ndarray]]:
    """(world matrix (4, 4), mesh index, node index) of each mesh instance of the default scene, and the world
    matrix of each of its nodes.

    The instances are counted first: a scene of more than `max_triangles` triangles over all instances,
    or of more node instances than that, is refused before any is built.
    """
    roots = _scene_roots(gltf)
    counts = _instance_counts(gltf, roots)
    triangles, per_mesh = 0, {}
    for index, count in counts.items():
        node = gltf.get("nodes", index)
        if count and "mesh" in node:
            mesh_index = checked_index(node["mesh"], f"node {index}'s mesh")
            if mesh_index not in per_mesh:
                mesh = gltf.get("meshes", mesh_index)
                per_mesh[mesh_index] = sum(_primitive_triangles(gltf, prim)
                                           for prim in _list(mesh, "primitives", f"mesh {mesh_index}"))
            triangles += count * per_mesh[mesh_index]
    node_instances = sum(counts.values())
    if triangles > max_triangles or node_instances > max_triangles:
        what = f"{triangles:,} triangles" if triangles > max_triangles else f"{node_instances:,} node instances"
        raise LimitError(f"the scene has {what} (counting every instance of nodes that share children), "
                         f"more than --max-triangles {max_triangles:,}; raise it if the machine has the memory")
    instances: list[tuple[np.ndarray, int, int]] = []
    world_of: dict[int, np.ndarray] = {}  # each node's world matrix where the walk first meets it (a skin's joints)
    stack = [(i, np.eye(4), 0) for i in reversed(roots)]
    while stack:
        index, parent, depth = stack.pop()
        if depth > _MAX_NODE_DEPTH:
            raise ParseError("the node hierarchy has a cycle or is too deep; the file is corrupt")
        node = gltf.get("nodes", index)
        world = parent @ _node_matrix(node)
        world_of.setdefault(index, world)
        if "mesh" in node:
            instances.append((world, node["mesh"], index))
        for child in reversed(_children(gltf, index)):
            stack.append((child, world, depth + 1))
    return instances, world_of


class _Placement(NamedTuple):
    """Where a mesh instance's vertices go: its node's world matrix (4, 4), its morph weights (targets,) or
    None, and its skin's joint matrices (joints, 4, 4) or None (then the node's matrix is not used)."""

    matrix: np.ndarray
    weights: np.ndarray | None
    skin: np.ndarray | None


def _read_primitive(gltf: Document, prim: dict, placement: _Placement, table: _MaterialTable) -> dict | None:
    """A primitive's part of the mesh (`_primitive_triangles` has checked it is a JSON object), or None."""
    source = PrimitiveSource(gltf, prim)
    attrs = source.attrs
    if "POSITION" not in attrs:
        return None
    local = morphed(gltf, prim, "POSITION", source.read("POSITION"), placement.weights)
    if local.shape[1] != 3:
        raise ParseError(f"POSITION must be VEC3, not {local.shape[1]} components; the file is corrupt")
    faces = source.faces(len(local))
    if faces is None:
        warnings.warn(f"a primitive of mode {prim.get('mode')} (points or lines) has no surface and was skipped",
                      VoxelizeWarning, stacklevel=2)
        return None
    if placement.skin is not None and "JOINTS_0" in attrs:  # the skin places it; the node's transform does not
        positions, mirrored = skinned(source.read, attrs, local, placement.skin)
        flip = mirrored[faces[:, 0]] if len(faces) else np.zeros(0, bool)
    else:
        matrix = placement.matrix
        positions = local @ matrix[:3, :3].T + matrix[:3, 3]
        flip = np.full(len(faces), np.linalg.det(matrix[:3, :3]) < 0)
    faces = np.where(flip[:, None], faces[:, ::-1], faces)  # a mirroring transform turns the winding inside out
    material, uv_matrix, tex_coord = table.lookup(prim.get("material"))
    uv = None
    if f"TEXCOORD_{tex_coord}" in attrs:
        raw = morphed(gltf, prim, f"TEXCOORD_{tex_coord}", source.read(f"TEXCOORD_{tex_coord}"), placement.weights)
        if raw.shape[1] != 2:
            raise ParseError(f"TEXCOORD_{tex_coord} must be VEC2, not {raw.shape[1]} components; the file is corrupt")
        uv = raw @ uv_matrix[:2, :2].T + uv_matrix[:2, 2]
    elif table.materials[material].texture is not None:
        warnings.warn(f"material {table.materials[material].name!r} has a texture but its primitive has no "
                      f"TEXCOORD_{tex_coord}; using the material colour", VoxelizeWarning, stacklevel=2)
    colors = None
    if "COLOR_0" in attrs:
        colors = source.read("COLOR_0")
        if colors.shape[1] not in (3, 4):
            raise ParseError(f"COLOR_0 must be VEC3 or VEC4, not {colors.shape[1]} components; the file is corrupt")
        colors = morphed(gltf, prim, "COLOR_0", colors, placement.weights)
        if colors.shape[1] == 3:
            colors = np.concatenate([colors, np.ones((len(colors), 1))], axis=1)
    if any(a is not None and len(a) != len(local) for a in (uv, colors)):
        raise ParseError("a primitive's attributes have different counts; the file is corrupt")
    return {"positions": positions, "faces": faces, "uv": uv, "colors": colors, "material": material,
            "untextured": uv is None}


def _merge(parts: list[dict], materials: tuple[Material, ...]) -> SourceMesh:
    """Concatenate primitives into one mesh."""
    if not parts:
        return SourceMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), None, None, np.zeros(0, np.int32), materials)
    offsets = np.cumsum([0] + [len(p["positions"]) for p in parts[:-1]])
    any_uv = any(p["uv"] is not None for p in parts)
    any_color = any(p["colors"] is not None for p in parts)
    # A primitive whose textured material it cannot sample (no UVs) uses the material without texture.
    mats = list(materials)
    untextured_copy: dict[int, int] = {}
    face_material = []
    for p in parts:
        m = p["material"]
        if p["untextured"] and mats[m].texture is not None:
            if m not in untextured_copy:
                untextured_copy[m] = len(mats)
                mats.append(Material(name=mats[m].name, base_color=mats[m].base_color))
            m = untextured_copy[m]
        face_material.append(np.full(len(p["faces"]), m, np.int32))
    return SourceMesh(
        vertices=np.concatenate([p["positions"] for p in parts]),
        faces=np.concatenate([p["faces"] + o for p, o in zip(parts, offsets)]),
        uv=np.concatenate([p["uv"] if p["uv"] is not None else np.zeros((len(p["positions"]), 2)) for p in parts])
        if any_uv else None,
        vertex_colors=np.concatenate([p["colors"] if p["colors"] is not None else np.ones((len(p["positions"]), 4))
                                      for p in parts]) if any_color else None,
        face_material=np.concatenate(face_material),
        materials=tuple(mats),
    )


def companion_files(path: Path, data: bytes, files: ModelFiles) -> list[Path]:
    """The files that reading the glTF (or GLB) `data` opens, found as `Document.resource` finds them: every
    buffer's and (when textures are read) every image's URI that is not a data URI. A file that does not
    parse names none (its reader says why)."""
    try:
        doc = parse_glb(data)[0] if data[:4] == b"glTF" else parse_json(data)
    except ParseError:
        return []
    kinds = ("buffers", "images") if files.options.texture else ("buffers",)
    found: list[Path] = []
    for kind in kinds:
        items = doc.get(kind, []) if isinstance(doc, dict) else []
        for item in items if isinstance(items, list) else []:
            uri = item.get("uri") if isinstance(item, dict) else None
            if isinstance(uri, str) and not uri.startswith("data:"):
                reference = urllib.parse.unquote(uri)
                companion = files.find(reference) if kind == "buffers" else files.locate_texture(reference)[0]
                if companion is not None and companion not in found:
                    found.append(companion)
    return found


register_reader("gltf", (".gltf", ".glb"), read_gltf, companion_files)
