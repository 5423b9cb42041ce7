"""Hostile input, round two (issue 14): each class of defect found by attacks the first round did not try,
with its siblings. Escapes and data loss first: the path policy judges the file actually opened."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import gltf_doc, png_bytes

from voxelize_cli import load
from voxelize_cli.errors import InputError
from voxelize_cli.io import read_model
from voxelize_cli.options import LoadOptions

TRI = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
SECRET = np.full((2, 2, 4), (255, 0, 255, 255), np.uint8)  # what must not reach an output: magenta


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "voxelize_cli", *args], capture_output=True, text=True, cwd=cwd)


def obj_naming(folder: Path, mtllib: str = "m.mtl", texture: str | None = None) -> Path:
    """An OBJ (one textured triangle) naming `mtllib`; when `texture` is given, m.mtl names it."""
    folder.mkdir(parents=True, exist_ok=True)
    if texture is not None:
        (folder / "m.mtl").write_text(f"newmtl skin\nKd 0.5 0.5 0.5\nmap_Kd {texture}\n")
    path = folder / "m.obj"
    path.write_text(f"mtllib {mtllib}\nusemtl skin\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    return path


@pytest.fixture
def outside(tmp_path) -> Path:
    """A folder beside the model's, with a texture, an MTL library and a buffer that must stay unread."""
    folder = tmp_path / "host"
    folder.mkdir()
    (folder / "secret.png").write_bytes(png_bytes(SECRET))
    (folder / "secret.mtl").write_text("newmtl skin\nKd 1 0 1\n")
    return folder


def skin(mesh):
    return next(m for m in mesh.materials if m.name == "skin")


# -------------------------------------------------- 1. the path policy judges the file actually opened

@pytest.mark.parametrize("written, link", [
    ("tex.png", "TEX.png"),          # the case-insensitive fallback
    ("sub/tex.png", "tex.png"),      # the bare-name fallback
    ("SUB/Tex.png", "sub/tex.png"),  # case-insensitive, component by component
])
def test_a_texture_fallback_that_leads_outside_is_refused(tmp_path, outside, written, link):
    path = obj_naming(tmp_path / "model", texture=written)
    (path.parent / link).parent.mkdir(exist_ok=True)
    (path.parent / link).symlink_to(outside / "secret.png")
    with pytest.warns(UserWarning, match=r"refused .*leads outside the model's folder.*--allow-external-paths"):
        model = read_model(path)
    assert skin(model.mesh).texture is None
    assert outside / "secret.png" not in [p.resolve() for p in model.companions]
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")  # allowed: read; only a file from another folder is said (issue 39)
        texture = skin(load(path, LoadOptions(allow_external_paths=True))).texture
    assert (texture == SECRET).all()
    stand_in = Path(written).parent != Path(link).parent and written.lower() != link.lower()
    assert [str(w.message) for w in said if "the file of that name beside the model" in str(w.message)] == (
        [f"texture {written!r} of material 'skin' was not found there; using {path.parent / link}, the file of that "
         "name beside the model"] if stand_in else [])


def test_a_fallback_inside_the_folder_is_still_found(tmp_path):
    # The fallbacks themselves stay: a texture named in the wrong case, or with a stale folder, is used.
    path = obj_naming(tmp_path / "model", texture="old\\folder\\TEX.PNG")
    (path.parent / "tex.png").write_bytes(png_bytes(SECRET))
    with pytest.warns(UserWarning, match=r"texture 'old\\\\folder\\\\TEX.PNG' of material 'skin' was not found there; "
                      r"using .*tex.png, the file of that name beside the model"):
        model = read_model(path)
    assert (skin(model.mesh).texture == SECRET).all()
    assert list(model.companions) == [path.parent / "m.mtl", path.parent / "tex.png"]


def test_an_mtl_library_fallback_that_leads_outside_is_refused_with_its_textures(tmp_path, outside):
    path = obj_naming(tmp_path / "model", mtllib="lib.mtl")
    (path.parent / "LIB.mtl").symlink_to(outside / "secret.mtl")
    with pytest.warns(UserWarning) as caught:
        mesh = load(path)
    messages = [str(w.message) for w in caught]
    assert any("refused 'lib.mtl': it leads outside" in m for m in messages)
    assert skin(mesh).base_color.tolist() == [1, 1, 1, 1]  # white, not the outside library's magenta


def test_a_symlinked_texture_beside_the_model_that_points_out_is_refused(tmp_path, outside):
    path = obj_naming(tmp_path / "model", texture="tex.png")
    (path.parent / "tex.png").symlink_to(outside / "secret.png")
    with pytest.warns(UserWarning, match="leads outside"):
        assert skin(load(path)).texture is None


def test_a_symlink_within_the_folder_is_followed(tmp_path):
    path = obj_naming(tmp_path / "model", texture="tex.png")
    (path.parent / "textures").mkdir()
    (path.parent / "textures" / "real.png").write_bytes(png_bytes(SECRET))
    (path.parent / "tex.png").symlink_to(path.parent / "textures" / "real.png")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert (skin(load(path)).texture == SECRET).all()


def gltf_with_buffer_file(folder: Path, uri: str) -> tuple[Path, bytes]:
    """A .gltf whose buffer is the file `uri`; returns the path and the buffer's bytes."""
    doc = gltf_doc(TRI, [0, 1, 2])
    blob = base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])
    doc["buffers"][0]["uri"] = uri
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "c.gltf"
    path.write_text(json.dumps(doc))
    return path, blob


def test_resolving_with_remembered_folders_is_resolving(tmp_path):
    from voxelize_cli.io.companions import resolved

    (tmp_path / "real" / "sub").mkdir(parents=True)
    (tmp_path / "real" / "a.png").write_bytes(b"x")
    (tmp_path / "real" / "sub" / "b.png").write_bytes(b"x")
    (tmp_path / "linked").symlink_to(tmp_path / "real")  # a folder link
    (tmp_path / "real" / "to_b.png").symlink_to(tmp_path / "real" / "sub" / "b.png")  # a file link
    (tmp_path / "real" / "loop.png").symlink_to(tmp_path / "real" / "loop.png")
    paths = [tmp_path / "real" / "a.png", tmp_path / "linked" / "a.png", tmp_path / "linked" / "to_b.png",
             tmp_path / "linked" / "sub" / ".." / "a.png", tmp_path / "linked" / "sub" / "..",
             tmp_path / "linked" / "missing.png", tmp_path / "gone" / "x.png", tmp_path / "linked" / ".",
             Path("relative.png"), tmp_path / "linked" / "sub" / "b.png"]
    folders: dict = {}
    for _ in range(2):  # the second time from the remembered folders
        for path in paths:
            assert resolved(path, folders) == path.resolve(), path
    def outcome(resolve):  # a symlink loop: whatever Path.resolve does (an error, or the path), the same
        try:
            return resolve(tmp_path / "real" / "loop.png")
        except (RuntimeError, OSError) as err:
            return type(err)

    assert outcome(lambda p: resolved(p, folders)) == outcome(Path.resolve)


def test_a_gltf_buffer_fallback_that_leads_outside_is_an_error(tmp_path, outside):
    path, blob = gltf_with_buffer_file(tmp_path / "model", "data.bin")
    (outside / "real.bin").write_bytes(blob)
    (path.parent / "DATA.bin").symlink_to(outside / "real.bin")
    with pytest.raises(InputError, match=r"buffer 0: refused 'data.bin': it leads outside the model's folder"):
        load(path)
    run = cli(str(path), "-o", str(tmp_path / "out.glb"))
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.count("\n") == 1 and "leads outside" in run.stderr
    assert not (tmp_path / "out.glb").exists()
    assert load(path, LoadOptions(allow_external_paths=True)).faces.shape == (1, 3)


def test_the_cli_output_holds_no_outside_colour(tmp_path, outside):
    path = obj_naming(tmp_path / "model", texture="tex.png")
    (path.parent / "TEX.PNG").symlink_to(outside / "secret.png")
    out = tmp_path / "out.npz"
    run = cli(str(path), "-o", str(out), "--resolution", "4")
    assert run.returncode == 0, run.stderr
    assert "leads outside" in run.stderr
    with np.load(out) as data:
        colors = data["colors"]
    assert not (colors[:, :3] == (255, 0, 255)).all(axis=1).any()


# -------------------------------------------------- 2. no side file of the output replaces an input

def test_a_gltf_output_whose_bin_is_the_inputs_buffer_is_refused(tmp_path):
    path, blob = gltf_with_buffer_file(tmp_path, "d.bin")
    (tmp_path / "d.bin").write_bytes(blob)
    run = cli(str(path), "-o", str(tmp_path / "d.gltf"))
    assert run.returncode == 1 and "Traceback" not in run.stderr and run.stderr.count("\n") == 1
    assert "d.bin would replace a file that the input reads" in run.stderr
    assert (tmp_path / "d.bin").read_bytes() == blob and not (tmp_path / "d.gltf").exists()
    assert not list(tmp_path.glob(".*.tmp"))


def test_an_obj_output_whose_mtl_is_the_inputs_library_is_refused(tmp_path):
    folder = tmp_path / "m"
    path = obj_naming(folder, mtllib="out.mtl")
    (folder / "out.mtl").write_text("newmtl skin\nKd 1 0 0\n")
    before = (folder / "out.mtl").read_bytes()
    run = cli(str(path), "-o", str(folder / "out.obj"))
    assert run.returncode == 1 and "out.mtl would replace" in run.stderr
    assert (folder / "out.mtl").read_bytes() == before and not (folder / "out.obj").exists()


def test_an_output_may_not_create_a_companion_the_input_looks_for(tmp_path):
    # m.obj names out.mtl, which is missing: writing out.obj (and so out.mtl) would make the next read of
    # m.obj take our output as its material library.
    path = obj_naming(tmp_path, mtllib="out.mtl")
    run = cli(str(path), "-o", str(tmp_path / "out.obj"))
    assert run.returncode == 1 and "out.mtl would replace" in run.stderr
    assert not (tmp_path / "out.mtl").exists()


def test_a_hard_link_to_a_texture_is_the_same_file(tmp_path):
    path = obj_naming(tmp_path / "m", texture="tex.png")
    (path.parent / "tex.png").write_bytes(png_bytes(SECRET))
    run = cli(str(path), "-o", str(tmp_path / "m" / "x.glb"), "--preview", str(tmp_path / "m" / "tex.png"))
    assert run.returncode == 1 and "tex.png would replace" in run.stderr
    assert (path.parent / "tex.png").read_bytes() == png_bytes(SECRET)
    (tmp_path / "m" / "alias.png").hardlink_to(path.parent / "tex.png")
    run = cli(str(path), "-o", str(tmp_path / "m" / "x.glb"), "--preview", str(tmp_path / "m" / "alias.png"))
    assert run.returncode == 1 and "alias.png would replace" in run.stderr
    assert not (tmp_path / "m" / "x.glb").exists()


def test_unrelated_outputs_are_still_written(tmp_path):
    path, blob = gltf_with_buffer_file(tmp_path, "d.bin")
    (tmp_path / "d.bin").write_bytes(blob)
    run = cli(str(path), "-o", str(tmp_path / "e.gltf"))
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "e.bin").exists() and (tmp_path / "d.bin").read_bytes() == blob


# -------------------------------------------------- 11. temp files a killed writer left are removed

def test_a_killed_writers_temp_file_is_removed_by_the_next_write(tmp_path):
    import os
    import signal
    import time

    from voxelize_cli.io.atomic import _host

    path, blob = gltf_with_buffer_file(tmp_path / "in", "d.bin")
    (path.parent / "d.bin").write_bytes(blob)
    out = tmp_path / "out"
    out.mkdir()
    # A real writer, killed (SIGKILL) while its temp file exists: a child that makes one the way the writer
    # does and then waits to be killed.
    child = subprocess.Popen([sys.executable, "-c", (
        "import sys, tempfile, time; from voxelize_cli.io import atomic\n"
        f"tempfile.mkstemp(prefix=atomic._temp_prefix('x.glb'), suffix='.tmp', dir={str(out)!r})\n"
        "print('made', flush=True); time.sleep(60)")], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "made"
    child.send_signal(signal.SIGKILL)
    child.wait()
    killed = list(out.glob(".x.glb.*.tmp"))
    assert len(killed) == 1
    live = out / f".x.glb.{_host()}.{os.getpid()}.abcdefgh.tmp"  # a writer that still runs: this process
    live.write_bytes(b"")
    foreign = out / ".x.glb.otherhost.1234.abcdefgh.tmp"  # another machine's, 2 days old
    foreign.write_bytes(b"")
    os.utime(foreign, (time.time() - 2 * 86400,) * 2)
    recent_foreign = out / ".x.glb.otherhost.1235.abcdefgh.tmp"
    recent_foreign.write_bytes(b"")
    run = cli(str(path), "-o", str(out / "x.glb"))
    assert run.returncode == 0, run.stderr
    assert not killed[0].exists() and not foreign.exists()
    assert live.exists() and recent_foreign.exists()


# -------------------------------------------------- 3. an output is up to date only for the same content

def test_another_input_into_the_same_output_is_converted(tmp_path):
    (tmp_path / "a.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "b.obj").write_text("v 0 0 0\nv 3 0 0\nv 0 3 0\nv 0 0 3\nf 1 2 3\nf 1 3 4\n")
    out = tmp_path / "out.npz"
    assert cli(str(tmp_path / "a.obj"), "-o", str(out), "--block-size", "1").returncode == 0
    with np.load(out) as data:
        a_cells = len(data["coords"])
    run = cli(str(tmp_path / "b.obj"), "-o", str(out), "--block-size", "1")
    assert run.returncode == 0 and "skipped" not in run.stderr
    with np.load(out) as data:
        assert len(data["coords"]) > a_cells
    run = cli(str(tmp_path / "b.obj"), "-o", str(out), "--block-size", "1")
    assert "up to date" in run.stderr  # the same input again: skipped


def test_a_changed_input_with_its_old_time_restored_is_converted(tmp_path):
    import os

    path = tmp_path / "m.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    out = tmp_path / "m.glb"
    assert cli(str(path), "-o", str(out), "--block-size", "0.5").returncode == 0
    stat = path.stat()
    path.write_text("v 0 0 0\nv 2 0 0\nv 0 2 0\nf 1 2 3\n")  # same size, other content
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))  # what cp -p, tar and rsync -a do
    assert path.stat().st_size == stat.st_size
    run = cli(str(path), "-o", str(out), "--block-size", "0.5")
    assert run.returncode == 0 and "up to date" not in run.stderr
    import hashlib

    from voxelize_cli.io.registry import read_metadata

    assert read_metadata(out)["input"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


# -------------------------------------------------- 4. instancing is counted before it is built

def shared_children_gltf(depth: int, leaf_children: int = 2) -> dict:
    """Node i has children [i+1] * leaf_children; the last node holds the one-triangle mesh: 2^depth instances."""
    doc = gltf_doc(TRI, [0, 1, 2])
    doc["nodes"] = [{"children": [i + 1] * leaf_children} for i in range(depth)] + [{"mesh": 0}]
    doc["scenes"] = [{"nodes": [0]}]
    doc["scene"] = 0
    return doc


def cpu_seconds_of(args: list[str]) -> tuple[subprocess.CompletedProcess, float]:
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    run = cli(*args)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return run, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def test_a_scene_of_2_to_the_40_instances_is_refused_at_once(tmp_path):
    path = tmp_path / "bomb.gltf"
    path.write_text(json.dumps(shared_children_gltf(40)))
    assert path.stat().st_size < 3000
    run, cpu = cpu_seconds_of([str(path), "-o", str(tmp_path / "o.glb")])
    assert run.returncode == 1 and run.stderr.count("\n") == 1, run.stderr
    assert "1,099,511,627,776 triangles" in run.stderr and "--max-triangles" in run.stderr
    assert str(path) in run.stderr
    assert cpu < 10  # about 0.3 s: the count needs no walk (10 s: a loaded machine's margin)


def test_instances_of_empty_nodes_are_counted_too(tmp_path):
    doc = shared_children_gltf(40)
    doc["nodes"][-1] = {}  # no mesh anywhere: nothing to build, but 2^40 nodes to walk
    doc["nodes"].append({"mesh": 0})
    doc["scenes"][0]["nodes"] = [0, len(doc["nodes"]) - 1]
    path = tmp_path / "walk.gltf"
    path.write_text(json.dumps(doc))
    run, cpu = cpu_seconds_of([str(path), "-o", str(tmp_path / "o.glb")])
    assert run.returncode == 1 and "node instances" in run.stderr and cpu < 10


def test_shared_children_within_the_limit_are_all_built(tmp_path):
    # 2^4 = 16 instances of one triangle, each under the same (identity) transform: 16 triangles read.
    path = tmp_path / "ok.gltf"
    path.write_text(json.dumps(shared_children_gltf(4)))
    assert load(path).faces.shape == (16, 3)
    with pytest.raises(Exception, match="16 triangles .*more than --max-triangles 15"):
        load(path, LoadOptions(max_triangles=15))


def test_a_node_cycle_is_still_a_parse_error(tmp_path):
    doc = shared_children_gltf(3)
    doc["nodes"][3]["children"] = [1]
    path = tmp_path / "cycle.gltf"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="cycle"):
        load(path)


# -------------------------------------------------- 5. the surface pass's work is bounded by length too

def sliver_obj(path: Path, count: int, lift: float) -> Path:
    """`count` slivers along the unit cube's diagonal, their third corner `lift` off the line (0: collinear)."""
    rng = np.random.default_rng(0)
    lines, faces = [], []
    for i in range(count):
        o = rng.random(3) * 0.01
        lines += [f"v {o[0]} {o[1]} {o[2]}", f"v {1 + o[0]} {1 + o[1]} {1 + o[2]}",
                  f"v {0.5 + o[0]} {0.5 + o[1]} {0.5 + o[2] + lift}"]
        faces.append(f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}")
    path.write_text("\n".join(lines + faces) + "\n")
    return path


@pytest.mark.parametrize("case", ["collinear triangle, --block-size 1e-4", "1,000 collinear slivers at 1024",
                                  "1,000 thin slivers at 1024", "2,000-corner collinear polygon"])
def test_degenerate_geometry_finishes(tmp_path, case):
    if case.startswith("collinear triangle"):
        path = tmp_path / "one.obj"
        path.write_text("v 0 0 0\nv 0.5 0.5 0.5\nv 1 1 1\nf 1 2 3\n")
        args = ["--block-size", "1e-4"]
    elif case.startswith("2,000"):
        t = np.linspace(0, 1, 2000)
        path = tmp_path / "polygon.obj"
        path.write_text("".join(f"v {a} {2 * a} {3 * a}\n" for a in t) + "f " + " ".join(map(str, range(1, 2001))) + "\n")
        args = []
    else:
        path = sliver_obj(tmp_path / "slivers.obj", 1000, 0.0 if "collinear" in case else 1e-3)
        args = ["--resolution", "1024"]
    run, cpu = cpu_seconds_of([str(path), "-o", str(tmp_path / "o.npz"), *args])
    assert run.returncode == 0, run.stderr
    assert cpu < 30  # each about 1 s of CPU here (it never finished before)


def test_the_up_front_estimate_counts_length(tmp_path):
    # 1,000 collinear slivers have no area; at --block-size 1e-6 each is 1.7 M cells long: refused at once,
    # by the estimate (about 5e9 blocks of work), not after the pass.
    path = sliver_obj(tmp_path / "slivers.obj", 1000, 0.0)
    run, cpu = cpu_seconds_of([str(path), "-o", str(tmp_path / "o.npz"), "--block-size", "1e-6"])
    assert run.returncode == 1 and "about" in run.stderr and "--max-blocks" in run.stderr, run.stderr
    assert str(path) in run.stderr and cpu < 10


# -------------------------------------------------- 6. solid mode budgets bytes and refuses up front

def test_two_tiny_coloured_triangles_far_apart_in_solid_mode_are_refused_at_once(tmp_path):
    path = tmp_path / "two.obj"
    path.write_text("v 0 0 0 1 0 0\nv 0.001 0 0 1 0 0\nv 0 0.001 0 1 0 0\nv 1 1 1 0 1 0\nv 0.999 1 1 0 1 0\n"
                    "v 1 0.999 1 0 1 0\nf 1 2 3\nf 4 5 6\n")
    assert path.stat().st_size < 250
    run, cpu = cpu_seconds_of([str(path), "--mode", "solid", "--resolution", "1000", "-o", str(tmp_path / "o.glb")])
    # 1003^3 cells x 20 bytes: 18.8 GiB (it was an internal MemoryError after asking for 6-15 GiB)
    assert run.returncode == 1 and run.stderr.count("\n") == 1, run.stderr
    assert "needs about 18.8 GiB" in run.stderr and str(path) in run.stderr and "--block-size" in run.stderr
    assert cpu < 10 and not (tmp_path / "o.glb").exists()


# -------------------------------------------------- 7. nothing a reader opens bypasses the path policy

def test_a_ply_through_trimesh_opens_no_texture_file(tmp_path):
    import os

    # Quads and a TextureFile comment: the general (trimesh) reader, which would open the comment's file.
    (tmp_path / "tex.png").mkdir()  # not even a file...
    os.mkfifo(tmp_path / "fifo.png")  # ...and a FIFO, which blocked the run forever
    for name in ("fifo.png", "tex.png", "/etc/hostname"):
        path = tmp_path / "m.ply"
        path.write_text(f"ply\nformat ascii 1.0\ncomment TextureFile {name}\nelement vertex 4\nproperty float x\n"
                        "property float y\nproperty float z\nproperty float s\nproperty float t\nelement face 1\n"
                        "property list uchar int vertex_indices\nend_header\n0 0 0 0 0\n1 0 0 1 0\n1 1 0 1 1\n"
                        "0 1 0 0 1\n4 0 1 2 3\n")
        run = subprocess.run([sys.executable, "-m", "voxelize_cli", str(path), "-o", str(tmp_path / "o.glb"),
                              "--force"], capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        assert load(path).faces.shape == (2, 3)


# -------------------------------------------------- 12. glTF values of the wrong JSON type: one line, not a bug

WRONG_TYPES = [1, -1, 2.5, True, None, "x", [], [1], {}, {"a": 1}, 10**20, -(10**20)]


def typed_gltf() -> dict:
    """A glTF using most fields the reader reads: a textured, vertex-coloured primitive with a sampler, a
    KHR_texture_transform, a node hierarchy with transforms, and a sparse accessor."""
    from conftest import textured_material

    material, extra = textured_material({"texCoord": 0, "extensions": {"KHR_texture_transform": {
        "offset": [0, 0], "rotation": 0.1, "scale": [1, 1], "texCoord": 0}}}, wrap=33071)
    doc = gltf_doc(TRI, [0, 1, 2], uv=[[0, 0], [1, 0], [0, 1]], colors=[[1, 0, 0, 1]] * 3, material=material,
                   nodes=[{"mesh": 0, "children": [1], "translation": [0, 0, 0]},
                          {"mesh": 0, "scale": [1, 1, 1], "rotation": [0, 0, 0, 1]}], extra=extra)
    doc["accessors"][0]["sparse"] = {"count": 1, "indices": {"bufferView": 1, "componentType": 5125, "byteOffset": 0},
                                     "values": {"bufferView": 0, "byteOffset": 0}}
    return doc


def json_paths(value, prefix=()):
    """Every path into a JSON document (the first three items of each array)."""
    yield prefix
    items = value.items() if isinstance(value, dict) else enumerate(value[:3]) if isinstance(value, list) else ()
    for key, child in items:
        yield from json_paths(child, (*prefix, key))


def test_every_field_of_the_wrong_type_is_a_one_line_error(tmp_path):
    import copy

    from voxelize_cli.api import convert
    from voxelize_cli.errors import VoxelizeError

    doc = typed_gltf()
    path = tmp_path / "t.gltf"
    assert load(write_json(path, doc)).faces.shape == (2, 3)  # the document itself is fine
    cases = bugs = 0
    for where in list(json_paths(doc))[1:]:
        for wrong in WRONG_TYPES:
            changed = copy.deepcopy(doc)
            parent = changed
            for key in where[:-1]:
                parent = parent[key]
            parent[where[-1]] = wrong
            write_json(path, changed)
            cases += 1
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    convert(path, tmp_path / "o.glb", resolution=4)
                except VoxelizeError:
                    pass
                except Exception as err:  # noqa: BLE001 - the point: any other exception is a bug
                    bugs += 1
                    print(where, wrong, type(err).__name__, err)
    assert cases > 1000 and bugs == 0


def write_json(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc))
    return path


# -------------------------------------------------- 13-15. extreme numbers and models far from the origin

UTM_CUBE = "".join(f"v {500000 + x} {5000000 + y} {100 + z}\n" for z in (0, 1) for y in (0, 1) for x in (0, 1)) + (
    "f 1 4 2\nf 1 3 4\nf 5 6 8\nf 5 8 7\nf 1 2 6\nf 1 6 5\nf 2 4 8\nf 2 8 6\nf 4 3 7\nf 4 7 8\nf 3 1 5\nf 3 5 7\n")


@pytest.mark.parametrize("suffix", [".glb", ".ply", ".obj"])
def test_a_cube_at_utm_coordinates_keeps_its_shape(tmp_path, suffix):
    import trimesh

    path = tmp_path / "utm.obj"
    path.write_text(UTM_CUBE)
    out = tmp_path / ("o" + suffix)
    run = cli(str(path), "-o", str(out), "--resolution", "8")
    assert run.returncode == 0, run.stderr
    mesh = trimesh.load(out, force="mesh", process=False)
    # blocks of 1/8 from the cube's corner cells: the shell spans the cube grown by half a block, exactly, with
    # no sliver (float32 of the absolute coordinates made 82% of the triangles zero-area)
    np.testing.assert_array_equal(mesh.bounds, [[499999.9375, 4999999.9375, 99.9375], [500001.0625, 5000001.0625,
                                                                                      101.0625]])
    assert mesh.area_faces.min() > 0.01
    # a one-block shell: outside 6 x 1.125^2 plus inside 6 x 0.875^2
    assert mesh.area == pytest.approx(6 * 1.125**2 + 6 * 0.875**2)
    if suffix == ".glb":
        from conftest import assert_valid_gltf

        assert_valid_gltf(out)


@pytest.mark.parametrize("corner", ["1e308", "1e-310", "3.3e38", "1e-30"])
def test_extreme_sizes_convert_or_say_why(tmp_path, corner):
    path = tmp_path / "m.obj"
    path.write_text(f"v 0 0 0\nv {corner} 0 0\nv 0 {corner} 0\nf 1 2 3\n")
    for suffix in (".glb", ".ply", ".obj", ".npz", ".vox", ".binvox"):
        run = cli(str(path), "-o", str(tmp_path / ("o" + suffix)))
        assert run.returncode == 0 and "internal error" not in run.stderr, (suffix, run.stderr)
    from conftest import assert_valid_gltf

    assert_valid_gltf(tmp_path / "o.glb")
    blocks = np.load(tmp_path / "o.npz")["coords"]
    assert np.ptp(blocks, axis=0).max() in (63, 64)  # the default 64 along the longest side


def test_a_model_of_infinite_extent_does_not_blame_the_block_size(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("v -1e308 0 0\nv 1e308 0 0\nv 0 1e308 0\nf 1 2 3\n")
    run = cli(str(path), "-o", str(tmp_path / "o.glb"))
    assert run.returncode == 1 and run.stderr.count("\n") == 1
    assert "spans more than 64-bit floats hold" in run.stderr and "give --block-size" in run.stderr
    assert "must be a positive number" not in run.stderr and str(path) in run.stderr
    assert cli(str(path), "-o", str(tmp_path / "o.glb"), "--block-size", "1e306").returncode == 0


def test_a_limit_error_names_the_file(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    run = cli(str(path), "-o", str(tmp_path / "o.glb"), "--block-size", "1e-9")
    assert run.returncode == 1 and run.stderr.startswith(f"voxelize: error: {path}: ") and "--max-blocks" in run.stderr


# -------------------------------------------------- 8-10. processes and batches

def slow_models(folder: Path, count: int) -> list[Path]:
    """`count` distinct OBJ spheres of 81,920 triangles: about half a second each at --resolution 200."""
    import trimesh

    folder.mkdir(parents=True, exist_ok=True)
    sphere = trimesh.creation.icosphere(subdivisions=6)
    paths = []
    for i in range(count):
        path = folder / f"s{i}.obj"
        path.write_text(trimesh.exchange.obj.export_obj(trimesh.Trimesh(sphere.vertices * (1 + i / 10), sphere.faces),
                                                        include_normals=False, include_texture=False))
        paths.append(path)
    return paths


def children_of(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] not in "ZX"
    except OSError:
        return False


def start_batch(tmp_path: Path, jobs: int, count: int = 6) -> tuple[subprocess.Popen, Path]:
    import time

    slow_models(tmp_path / "in", count)
    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "voxelize_cli", str(tmp_path / "in"), "--out-dir", str(out),
                                "--resolution", "200", "-j", str(jobs), "--report", str(tmp_path / "report.json")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(out.glob("*.glb")) and time.monotonic() < deadline:  # one file done: the batch is under way
        time.sleep(0.05)
    assert list(out.glob("*.glb")), "the batch did not start"
    return process, out


@pytest.mark.parametrize("how, code, word", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")])
def test_an_interrupted_batch_stops_its_workers_reports_and_leaves_no_temp_file(tmp_path, how, code, word):
    import signal
    import time

    process, out = start_batch(tmp_path, jobs=2)
    workers = children_of(process.pid)
    process.send_signal(getattr(signal, how))  # to the parent only, as timeout(1) and docker stop do
    _, err = process.communicate(timeout=60)
    assert process.returncode == code, err
    assert err.strip().splitlines()[-1] == f"voxelize: {word}" and "Traceback" not in err
    deadline = time.monotonic() + 30
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert workers and not any(alive(w) for w in workers)
    assert not list(out.glob(".*.tmp"))
    files = json.loads((tmp_path / "report.json").read_text())["files"]
    statuses = [f["status"] for f in files]
    assert "not run" in statuses and "skipped" not in statuses and "0 skipped (up to date)" in err
    assert all(Path(f["output"]).exists() for f in files if f["status"] == "converted")
    # (a file written just as the signal came may be reported "not run"; a rerun finds it up to date)


def test_sigterm_between_two_lock_acquisitions_of_the_pool_still_stops_the_batch(tmp_path):
    # CI once saw a batch hang for good after SIGTERM: the handler raised while the parent's main thread was
    # between two futures' lock acquisitions in concurrent.futures.wait, the pool's manager thread then blocked
    # on the lock left held, and the shutdown waited for it forever. Here the signal arrives exactly there
    # (deterministically: wait's lock-taking sends it); the batch must still stop, with its one line and 143.
    slow_models(tmp_path / "in", 4)
    code = ("import signal, sys\n"
            "import concurrent.futures._base as base\n"
            "def take_locks(self):\n"
            "    for n, future in enumerate(self.futures):\n"
            "        future._condition.acquire()\n"
            "        if n == 0 and not getattr(base, 'sent', False):\n"
            "            base.sent = True\n"
            "            signal.raise_signal(signal.SIGTERM)\n"
            "base._AcquireFutures.__enter__ = take_locks\n"
            "from voxelize_cli.entry import main\n"
            f"sys.exit(main([{str(tmp_path / 'in')!r}, '--out-dir', {str(tmp_path / 'out')!r}, '--resolution', "
            "'200', '-j', '2']))\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert run.returncode == 143, run.stderr
    assert run.stderr.strip().splitlines()[-1] == "voxelize: terminated" and "Traceback" not in run.stderr
    assert not list((tmp_path / "out").glob(".*.tmp"))


def test_workers_exit_when_the_parent_is_killed(tmp_path):
    import signal
    import time

    process, _ = start_batch(tmp_path, jobs=2)
    workers = children_of(process.pid)
    assert workers
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    deadline = time.monotonic() + 30  # they were alive a minute or more before
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(w) for w in workers)


@pytest.mark.parametrize("jobs", [1, 2])
def test_an_internal_error_fails_one_file_and_the_batch_goes_on(tmp_path, capsys, monkeypatch, jobs):
    # A bug in voxelize (any exception but a VoxelizeError) while converting one file: that file fails with
    # an "internal error" reason, the others are converted, and the report is written.
    from voxelize_cli import batch
    from voxelize_cli.cli import main

    real = batch.convert

    def convert(path, *args, **kwargs):
        if Path(path).name == "b.obj":
            raise ZeroDivisionError("a bug")
        return real(path, *args, **kwargs)

    monkeypatch.setattr(batch, "convert", convert)  # forked workers inherit it
    for name in "abc":
        (tmp_path / "in").mkdir(exist_ok=True)
        (tmp_path / "in" / f"{name}.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    code = main([str(tmp_path / "in"), "--out-dir", str(tmp_path / "out"), "--resolution", "4", "-j", str(jobs),
                 "--report", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert code == 1
    files = {Path(f["input"]).name: f for f in json.loads((tmp_path / "r.json").read_text())["files"]}
    assert files["a.obj"]["status"] == files["c.obj"]["status"] == "converted"
    assert files["b.obj"]["status"] == "failed" and "internal error: ZeroDivisionError: a bug" in files["b.obj"]["error"]
    assert "2 converted, 0 skipped (up to date), 1 failed" in err


def test_ctrl_c_while_the_cli_is_still_importing_is_one_line(tmp_path):
    # The interrupt lands inside `from .cli import main` (click's import raises it here, deterministically).
    code = ("import sys\n"
            "class Interrupt:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'click':\n"
            "            raise KeyboardInterrupt\n"
            "sys.meta_path.insert(0, Interrupt())\n"
            "from voxelize_cli.entry import main\n"
            "sys.exit(main(['--version']))\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 130 and run.stderr == "voxelize: interrupted\n"


def test_a_symlink_loop_in_a_folder_is_skipped_with_a_warning(tmp_path):
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "ok.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "in" / "loop.obj").symlink_to(tmp_path / "in" / "loop.obj")
    run = cli(str(tmp_path / "in"), "--out-dir", str(tmp_path / "out"), "--resolution", "4")
    assert run.returncode == 0, run.stderr
    assert "voxelize: warning: " in run.stderr and "loop.obj: a symlink loop" in run.stderr
    assert "internal error" not in run.stderr and (tmp_path / "out" / "ok.voxel.glb").exists()
