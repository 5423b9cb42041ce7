"""The OBJ + MTL reader: polygons, indices, materials, texture paths, vertex colours, bad lines."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import write_png

from voxelize_cli import load
from voxelize_cli.errors import InputError, ParseError, VoxelizeWarning
from voxelize_cli.io.mtl import parse_map_statement


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def areas(mesh):
    t = mesh.triangles
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)


def test_concave_quad_is_split_through_its_reflex_corner(tmp_path):
    # The dart (0,0) (2,1) (0,2) (0.5,1) has area 1.5 (shoelace); splitting along 1-3 would overlap.
    path = write(tmp_path, "q.obj", "v 0 0 0\nv 2 1 0\nv 0 2 0\nv 0.5 1 0\nf 1 2 3 4\n")
    mesh = load(path)
    assert len(mesh.faces) == 2
    np.testing.assert_allclose(areas(mesh).sum(), 1.5)
    t = mesh.triangles
    normals = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert (normals[:, 2] > 0).all()  # both keep the quad's counter-clockwise winding


def test_concave_ngon_from_the_shared_models_keeps_its_area(models):
    mesh = load(models / "obj_concave_ngon" / "concave_polygon.obj")
    assert len(mesh.faces) == 64  # one 66-gon
    # its area by the shoelace formula in its own plane (x = 0)
    lines = (models / "obj_concave_ngon" / "concave_polygon.obj").read_text().splitlines()
    verts = np.array([[float(x) for x in ln.split()[1:4]] for ln in lines if ln.startswith("v ")])
    face = [int(tok.split("/")[0]) - 1 for ln in lines if ln.startswith("f ") for tok in ln.split()[1:]]
    y, z = verts[face, 1], verts[face, 2]
    shoelace = 0.5 * abs(np.dot(y, np.roll(z, -1)) - np.dot(z, np.roll(y, -1)))
    np.testing.assert_allclose(areas(mesh).sum(), shoelace, rtol=1e-9)


def test_negative_indices(models):
    mesh = load(models / "obj_negative_indices" / "negative_indices.obj")
    assert len(mesh.faces) == 12
    used = mesh.vertices[mesh.faces]
    np.testing.assert_allclose(used.min(axis=(0, 1)), [-1, -1, -1])
    np.testing.assert_allclose(used.max(axis=(0, 1)), [1, 1, 1])
    np.testing.assert_allclose(areas(mesh).sum(), 24.0)  # a 2 x 2 x 2 cube


def test_negative_indices_are_relative_to_the_line(tmp_path):
    path = write(tmp_path, "n.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 5 5 5\nf -4 -3 -2\n")
    mesh = load(path)
    np.testing.assert_allclose(mesh.triangles[0], mesh.triangles[1])


def test_vertex_colours(models):
    mesh = load(models / "obj_vertex_colors" / "cube_with_vertexcolors.obj")
    assert mesh.vertex_colors is not None and len(mesh.faces) == 12
    # first vertex 'v 0 0 0 0.48627 0.43137 0.47059' is sRGB (124, 110, 120) in bytes
    first = np.flatnonzero((mesh.vertices == 0).all(axis=1))[0]
    from voxelize_cli.colors import linear_to_rgba_bytes
    assert linear_to_rgba_bytes(mesh.vertex_colors[first]).tolist() == [124, 110, 120, 255]


def test_several_materials_with_kd(tmp_path):
    write(tmp_path, "m.mtl", "newmtl red\nKd 1 0 0\nnewmtl blue\nKd 0 0 1\n")
    path = write(tmp_path, "m.obj", "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
                 "usemtl red\nf 1 2 3\nusemtl blue\nf 2 4 3\nusemtl red\nf 1 2 4\n")
    mesh = load(path)
    names = [mesh.materials[i].name for i in mesh.face_material]
    assert names == ["red", "blue", "red"]
    assert mesh.materials[mesh.face_material[1]].base_color.tolist() == [0, 0, 1, 1]


def test_map_kd_options_backslashes_and_case(tmp_path):
    (tmp_path / "Tex").mkdir()
    write_png(tmp_path / "Tex" / "crate.png")
    write(tmp_path, "m.mtl", "newmtl m\nmap_Kd -s 1 1 1 -o 0.5 0 0 -bm 1 -clamp on .\\tex\\CRATE.PNG\n")
    path = write(tmp_path, "m.obj", "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0.25 0.75\nusemtl m\nf 1/1 2/1 3/1\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error", VoxelizeWarning)
        mesh = load(path)
    mat = mesh.materials[mesh.face_material[0]]
    assert mat.texture is not None and mat.texture.shape == (2, 2, 4)
    assert mat.wrap == ("clamp", "clamp")
    np.testing.assert_allclose(mesh.uv[mesh.faces[0]], [[0.75, 0.25]] * 3)  # -o 0.5 moves u; v flipped


def test_map_statement_parsing():
    assert parse_map_statement(["-s", "2", "2", "-clamp", "on", "my", "file.png"]) == (
        {"-s": ["2", "2"], "-clamp": ["on"]}, "my file.png")
    assert parse_map_statement(["-o", "1", "file.png"]) == ({"-o": ["1"]}, "file.png")
    assert parse_map_statement(["plain.jpg"]) == ({}, "plain.jpg")


def test_missing_texture_warns_with_material_and_path(tmp_path):
    write(tmp_path, "m.mtl", "newmtl wood\nKd 0.5 0.25 0\nmap_Kd nowhere.png\n")
    path = write(tmp_path, "m.obj", "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl wood\nf 1/1 2/1 3/1\n")
    with pytest.warns(VoxelizeWarning, match=r"'wood'.*nowhere\.png.*material colour"):
        mesh = load(path)
    assert mesh.materials[mesh.face_material[0]].base_color.tolist() == [0.5, 0.25, 0, 1]


@pytest.mark.parametrize("threads", [1, 2, 5])
def test_textures_decode_on_threads_and_warn_in_material_order(tmp_path, threads):
    # four materials in use: a good PNG, a missing one, a corrupt one and another good one (decoded at once on
    # `threads`); the warnings come material by material, and each texture holds its own texels
    from voxelize_cli.threads import run_threads

    first = np.arange(16, dtype=np.uint8).reshape(2, 2, 4) * 16
    second = 255 - first
    write_png(tmp_path / "a.png", first)
    write_png(tmp_path / "d.png", second)
    (tmp_path / "c.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    write(tmp_path, "m.mtl", "".join(f"newmtl {m}\nmap_Kd {m}.png\n" for m in "abcd"))
    faces = "".join(f"usemtl {m}\nf 1/1 2/1 3/1\n" for m in "abcd")
    path = write(tmp_path, "m.obj", "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl ghost\nf 1/1 2/1 3/1\n" + faces)
    with run_threads(threads), warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        mesh = load(path)
    said = [str(w.message) for w in record if issubclass(w.category, VoxelizeWarning)]
    assert len(said) == 3 and "'ghost'" in said[0] and "b.png" in said[1] and "'c'" in said[2], said
    textures = {m.name: m.texture for m in mesh.materials}
    assert textures["a"].tolist() == first.tolist() and textures["d"].tolist() == second.tolist()
    assert textures["b"] is None and textures["c"] is None


def test_missing_mtllib_and_undefined_material_warn(tmp_path):
    path = write(tmp_path, "m.obj", "mtllib gone.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl ghost\nf 1 2 3\n")
    with pytest.warns(VoxelizeWarning) as record:
        load(path)
    text = " ".join(str(w.message) for w in record)
    assert "gone.mtl" in text and "'ghost'" in text


@pytest.mark.parametrize("body, line, words", [
    ("v 0 0 0\nv 1 0 x\nv 0 1 0\nf 1 2 3\n", 2, "cannot read the numbers"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", 4, "vertex 9"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", 4, "index 0"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3/a\n", 4, "corner"),
    ("v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", 1, "2 numbers"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/5 3/1\n", 5, "texture coordinate 5"),
])
def test_malformed_lines_name_the_line(tmp_path, body, line, words):
    path = write(tmp_path, "bad.obj", body)
    with pytest.raises(ParseError) as err:
        load(path)
    assert err.value.line == line and words in err.value.message
    assert err.value.one_line().startswith(f"{path}:{line}: ")


def test_empty_obj_is_an_error(tmp_path):
    with pytest.raises(InputError, match="no triangles"):
        load(write(tmp_path, "e.obj", "# nothing\n"))


def test_non_finite_coordinates_are_an_error(tmp_path):
    with pytest.raises(ParseError, match="non-finite"):
        load(write(tmp_path, "n.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n"))
