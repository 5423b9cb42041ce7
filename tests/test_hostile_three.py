"""Hostile input, round three (issue 30): around the files rather than inside them. Special files as outputs,
closed standard streams, names that are not plain text, names at the file system's limit, and usage errors that
are usage errors. Each class has its example cases here; the rules are the README's."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from conftest import ROOT

CRATE = ROOT / "samples" / "crate.obj"


def crate_in(folder: Path, stem: str = "crate") -> Path:
    """The crate sample (OBJ, MTL, PNG) in `folder`, its OBJ named `stem`.obj."""
    folder.mkdir(parents=True, exist_ok=True)
    for suffix in ("mtl", "png"):
        shutil.copy(ROOT / "samples" / f"crate.{suffix}", folder / f"crate.{suffix}")
    target = folder / (stem + ".obj")
    shutil.copy(CRATE, target)
    return target


def run(*args, cwd=None, shell_tail: str = "", timeout: float = 120) -> subprocess.CompletedProcess:
    """voxelize in a subprocess; `shell_tail` (such as ``2>&-``) runs it through the shell with that added."""
    argv = [sys.executable, "-m", "voxelize_cli", *map(str, args)]
    if shell_tail:
        import shlex

        return subprocess.run(" ".join(map(shlex.quote, argv)) + " " + shell_tail, shell=True, cwd=cwd,
                              capture_output=True, timeout=timeout)
    return subprocess.run(argv, cwd=cwd, capture_output=True, timeout=timeout)


def one_line(stderr: bytes) -> str:
    lines = [line for line in stderr.decode("utf-8", "replace").splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in lines[0], stderr
    return lines[0]


# --- special files: never replaced, never read by the up-to-date check ---------------------------------------

def test_a_fifo_output_gets_the_bytes_and_stays_a_fifo(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for extra in ([], ["--force"]):  # the up-to-date check must not open it (it would block)
        got: list[bytes] = []
        reader = threading.Thread(target=lambda into=got: into.append(fifo.read_bytes()))
        reader.start()
        done = run(CRATE, "--resolution", "4", "--format", "glb", "-o", fifo, *extra, timeout=60)
        reader.join(60)
        assert done.returncode == 0, done.stderr
        assert stat.S_ISFIFO(os.stat(fifo).st_mode)
        assert got and got[0][:4] == b"glTF" and int.from_bytes(got[0][8:12], "little") == len(got[0])


def test_a_several_file_format_into_a_fifo_is_refused_in_one_line(tmp_path):
    fifo = tmp_path / "pipe.gltf"
    os.mkfifo(fifo)
    done = run(CRATE, "--resolution", "4", "-o", fifo, timeout=60)  # refused before converting: a usage error
    assert done.returncode == 2 and "is a stream (a pipe, a device" in one_line(done.stderr)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and not (tmp_path / "pipe.bin").exists()


# --- closed standard streams: the work is done, what cannot be printed is dropped ------------------------------

@pytest.mark.parametrize("tail", ["2>&-", ">&-", ">&- 2>&-", "<&-", "--report - >&-"])
def test_closed_streams_do_not_stop_the_conversion(tmp_path, tail):
    src = crate_in(tmp_path)
    done = run(src, "--resolution", "4", shell_tail=tail)
    assert done.returncode == 0 and b"Traceback" not in done.stderr, done.stderr
    assert (tmp_path / "crate.voxel.glb").read_bytes()[:4] == b"glTF"


# --- names are data ------------------------------------------------------------------------------------------

def test_control_characters_in_names_are_escaped_wherever_printed(tmp_path):
    name = "evil\x1b[2Jname\nx\r"
    src = crate_in(tmp_path, name)
    done = run(src, "--resolution", "4")
    assert done.returncode == 0, done.stderr
    err = done.stderr.decode()
    assert "\x1b" not in err and "\r" not in err and err.count("\n") == 1, err  # one line, nothing raw
    assert "evil\\x1b[2Jname\\nx\\r" in err
    broken = tmp_path / (name + "b.obj")
    broken.write_text("v 0 0 0\nf 1 2 9\n")
    done = run(broken, "--resolution", "4")
    assert done.returncode == 1 and "\\x1b" in one_line(done.stderr) and "\x1b" not in done.stderr.decode()


def test_the_report_is_valid_utf8_for_names_that_are_not(tmp_path):
    # a Latin-1 name (bytes that are not UTF-8): its bytes as \xNN text, the report strict UTF-8 JSON
    name = os.fsdecode(b"caf\xe9")
    src = crate_in(tmp_path, name)
    done = run(src, "--resolution", "4", "--report", tmp_path / "r.json")
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "r.json").read_bytes().decode("utf-8", "strict"))
    assert report["files"][0]["input"].endswith("caf\\xe9.obj")
    assert report["files"][0]["output"].endswith("caf\\xe9.voxel.glb")


# --- names at the file system's limit ------------------------------------------------------------------------

def test_a_legal_long_output_name_is_written_and_an_over_long_one_is_one_line(tmp_path):
    src = crate_in(tmp_path)
    long_name = "a" * 251 + ".glb"  # 255 bytes: legal; its temp file's name must fit too
    done = run(src, "--resolution", "4", "-o", tmp_path / long_name)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / long_name).read_bytes()[:4] == b"glTF"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["crate.obj", "crate.mtl", "crate.png", long_name])
    over = crate_in(tmp_path / "over", "b" * 251)  # a 255-byte input: its output would be 261 bytes
    done = run(over, "--resolution", "4")
    line = one_line(done.stderr)
    assert done.returncode == 1 and "261 bytes" in line and "255" in line and "internal error" not in line


# --- a usage error is a usage error --------------------------------------------------------------------------

@pytest.mark.parametrize("args", [["-o", "x.3mf", "--mode", "shader"], ["-o", "x.stl", "--mesh", "greedy"],
                                  ["--format", "3mf", "--mesh", "cubes"], ["-o", "x.3mf", "--watertight", "--mode", "shader"]])
def test_a_printing_format_with_what_it_cannot_hold_exits_2(tmp_path, args):
    done = run(CRATE, "--resolution", "4", *args, cwd=tmp_path)
    line = one_line(done.stderr)
    assert done.returncode == 2 and ("closed, printable" in line or "one block per cell" in line), line
    assert not any(tmp_path.iterdir())


# --- a scheduler address that is not a Dask scheduler ------------------------------------------------------------

@pytest.mark.parametrize("speaks", ["nothing", "http"])
def test_a_server_that_is_not_a_dask_scheduler_fails_within_a_bounded_time(monkeypatch, speaks):
    # a port that accepts TCP and never speaks Dask (or answers as a web server): ClusterError within the
    # bound (shortened here; 30 s by default), not minutes
    import socket
    import time

    pytest.importorskip("distributed")
    if "asan" in os.environ.get("LD_PRELOAD", ""):  # distributed asks for an exabyte, which ASan aborts on
        pytest.skip("no compiled code of ours here; under AddressSanitizer distributed's own allocation aborts")
    from voxelize_cli import cluster
    from voxelize_cli.cluster import ClusterError

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held = []

    def serve():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            held.append(conn)
            if speaks == "http":
                conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nok")

    threading.Thread(target=serve, daemon=True).start()
    monkeypatch.setattr(cluster, "ANSWER_SECONDS", 3.0)
    started = time.monotonic()
    try:
        with pytest.raises(ClusterError) as caught:
            cluster.connect(f"tcp://127.0.0.1:{server.getsockname()[1]}", timeout=2.0, quiet=True)
    finally:
        server.close()
        for conn in held:
            conn.close()
    assert time.monotonic() - started < 3 * 3.0 + 5
    assert "127.0.0.1" in str(caught.value) and "\n" not in str(caught.value)


# --- the compiled readers and what they are given --------------------------------------------------------------

def test_a_byte_order_mark_hides_no_statement(tmp_path):
    # a UTF-8 BOM before the first line of an OBJ (it hid the first vertex) and of an MTL (its first newmtl)
    from voxelize_cli.io import load

    (tmp_path / "m.mtl").write_bytes(b"\xef\xbb\xbfnewmtl red\nKd 1 0 0\n")
    (tmp_path / "m.obj").write_bytes(b"\xef\xbb\xbfv 5 6 7\nv 0 0 0\nv 1 0 0\nmtllib m.mtl\nusemtl red\nf 1 2 3\n")
    mesh = load(tmp_path / "m.obj")
    assert mesh.vertices.tolist() == [[5, 6, 7], [0, 0, 0], [1, 0, 0]]
    face = mesh.materials[mesh.face_material[0]]
    assert face.name == "red" and list(face.base_color[:3]) == [1, 0, 0]


def test_a_texture_index_before_the_first_is_an_error_whatever_it_resolves_to(tmp_path):
    # relative -2 with one vt resolves to -1, which was the parser's "none" mark: now a range error as -3 is
    from voxelize_cli import _parsers

    for rel in (-2, -3):
        error = _parsers.parse_obj(f"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/{rel} 2/1 3/1\n".encode(), 16, 1)[0]
        assert error is not None and error[0] == "range" and error[2] == "texture coordinate", (rel, error)
    # in a later chunk of a parse on several threads too (its relative indices are rebased when merged)
    head = "".join(f"v {i} 0 0\nvt 0 0\n" for i in range(3000)).encode()
    tail = "".join("f 1/1 2/1 3/1\n" for _ in range(3000)).encode() + b"f 1/-3001 2/1 3/1\n"
    error = _parsers.parse_obj(head + tail, 16, 2, 1 << 12)[0]
    assert error is not None and error[0] == "range", error


def test_the_parallel_obj_parse_frees_every_chunk(tmp_path):
    # every chunk's columns (py_parse_obj freed only the first's): 40 parses on two threads lost 18 MB before
    import ctypes

    from voxelize_cli import _parsers

    class MallInfo(ctypes.Structure):
        _fields_ = [(n, ctypes.c_size_t) for n in
                    "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()]

    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallinfo2.restype = MallInfo
    except (OSError, AttributeError):
        pytest.skip("glibc's mallinfo2 is not here")

    def allocated() -> int:
        info = libc.mallinfo2()
        return info.uordblks + info.hblkhd

    if allocated() == 0:
        pytest.skip("malloc is not glibc's (a sanitizer's)")
    data = ("".join(f"v {i} {i % 7} {i % 11}\nvt 0.{i % 9} 0.5\n" for i in range(6000)) +
            "".join(f"f {i + 1}/{i + 1} {i + 2}/{i + 2} {i + 3}/{i + 3}\n" for i in range(5990))).encode()
    for _ in range(3):
        _parsers.parse_obj(data, 16, 2, 1 << 12)
    before = allocated()
    for _ in range(40):
        _parsers.parse_obj(data, 16, 2, 1 << 12)
    assert allocated() - before < 1 << 20


def test_library_and_texture_names_that_are_not_utf8_are_found(tmp_path):
    # mtllib and map_Kd name files by their bytes: Latin-1 names (not UTF-8) are found as the disk has them
    from PIL import Image

    from voxelize_cli.io import load

    mtl, png = b"mat\xe9.mtl", b"tex\xe9.png"
    Image.new("RGB", (2, 2), (10, 200, 30)).save(os.path.join(os.fsencode(tmp_path), png), format="PNG")  # Pillow 10

    with open(os.path.join(os.fsencode(tmp_path), mtl), "wb") as fh:
        fh.write(b"newmtl t\nKd 1 1 1\nmap_Kd " + png + b"\n")
    (tmp_path / "m.obj").write_bytes(b"mtllib " + mtl + b"\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\n"
                                     b"usemtl t\nf 1/1 2/2 3/3\n")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "not found" warning
        mesh = load(tmp_path / "m.obj")
    assert mesh.materials[mesh.face_material[0]].texture is not None


@pytest.mark.parametrize("header, words", [
    ("element vertex 9223372036854775000\nproperty float x\nproperty float y\nproperty float z\nelement face 1\n"
     "property list uchar int vertex_indices\n", "truncated or corrupt"),
    ("element vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 3\n"
     "property list uchar int vertex_indices\n", "truncated or corrupt"),
    ("element vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\n"
     "property list uchar float vertex_indices\n", "float"),
])
def test_ascii_ply_headers_that_lie_are_one_line(tmp_path, header, words):
    path = tmp_path / "m.ply"
    path.write_text("ply\nformat ascii 1.0\n" + header + "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    done = run(path, "--resolution", "4")
    line = one_line(done.stderr)
    assert done.returncode == 1 and words in line and "internal error" not in line, line


def test_a_ply_face_index_past_its_type_is_an_error_not_a_wrap(tmp_path):
    path = tmp_path / "m.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                    "element face 1\nproperty list uchar uint vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
                    "3 0 1 4294967298\n")  # 2^32 + 2 wrapped to 2
    done = run(path, "--resolution", "4")
    assert done.returncode == 1 and "4294967298" in one_line(done.stderr)


def test_a_watertight_model_beyond_float64_volumes_is_certified(tmp_path):
    # 10^300-unit blocks: the volume in model units is past float64 (OverflowError); certified in the frame
    path = tmp_path / "huge.obj"
    path.write_text("v 0 0 0\nv 1e300 0 0\nv 0 1e300 0\nv 0 0 1e300\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    done = run(path, "--resolution", "4", "--watertight", "--report", tmp_path / "r.json")
    assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / "r.json").read_text())["files"][0]["manifold"] is True


# --- nothing overwritten that the user did not name: the report, and the plan's own files ----------------------

@pytest.mark.parametrize("target", ["b.obj", "crate.voxel.glb", "crate.mtl", "crate.png", "b.voxel.glb"])
def test_the_report_may_not_replace_an_input_what_one_reads_or_an_output(tmp_path, target):
    src = crate_in(tmp_path)
    shutil.copy(src, tmp_path / "b.obj")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    done = run(src, tmp_path / "b.obj", "--resolution", "4", "--report", tmp_path / target)
    line = one_line(done.stderr)
    assert done.returncode == 2 and "--report" in line and target in line, line
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # nothing written, nothing replaced


def test_an_earlier_report_is_replaced(tmp_path):
    src = crate_in(tmp_path)
    for _ in range(2):
        done = run(src, "--resolution", "4", "--report", tmp_path / "r.json", "--force")
        assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / "r.json").read_text())["files"][0]["status"] == "converted"


def test_an_output_or_side_file_that_is_an_input_is_refused_before_anything_is_written(tmp_path):
    # --format gltf writes a.voxel.gltf and a.voxel.bin; --format obj a.voxel.obj, .mtl and _palette.png: an
    # input named like one of them (given by name: a walk skips *.voxel.* files) is refused, nothing written
    src = crate_in(tmp_path, "a")
    shutil.copy(src, tmp_path / "a.voxel.obj")
    done = run(src, tmp_path / "a.voxel.obj", "--resolution", "4", "--format", "obj")
    line = one_line(done.stderr)
    assert done.returncode == 2 and "a.voxel.obj" in line and "input of this batch" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.obj", "a.voxel.obj", "crate.mtl", "crate.png"]


@pytest.mark.parametrize("layout", ["same", "parent"])
def test_an_out_dir_that_holds_the_input_folder_converts_its_models(tmp_path, layout):
    # `two --out-dir two` and `src --out-dir .` found "no model files" (everything lay inside --out-dir);
    # voxelize's own outputs are still left out, so a second run converts nothing new
    src = crate_in(tmp_path / "src" / "sub")
    cwd, args = (tmp_path / "src", ["sub", "--out-dir", "sub"]) if layout == "same" else (tmp_path, ["src", "--out-dir", "."])
    for expect in ("98 blocks", "up to date"):
        done = run(*args, "--resolution", "4", cwd=cwd)
        assert done.returncode == 0 and expect in done.stderr.decode(), done.stderr
    out = src.parent / "crate.voxel.glb" if layout == "same" else tmp_path / "sub" / "crate.voxel.glb"
    assert out.read_bytes()[:4] == b"glTF"


# --- limits from the OS ----------------------------------------------------------------------------------------

def test_a_low_open_file_limit_means_fewer_workers_not_an_internal_error(tmp_path):
    # RLIMIT_NOFILE 12 with -j 2 on a batch: an internal error and nothing converted before; now one process,
    # said in one warning, and every file converted
    import resource

    for i in range(10):
        crate_in(tmp_path, f"c{i}")

    def low_limit():
        resource.setrlimit(resource.RLIMIT_NOFILE, (12, 12))

    done = subprocess.run([sys.executable, "-m", "voxelize_cli", str(tmp_path), "--resolution", "4", "-j", "2"],
                          capture_output=True, text=True, preexec_fn=low_limit, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "10 converted" in done.stderr and "open-file limit (12" in done.stderr and "internal error" not in done.stderr
    assert len(list(tmp_path.glob("*.voxel.glb"))) == 10


# --- printing: certify what the file means ---------------------------------------------------------------------

def edges_by_position(path: Path) -> tuple[int, int]:
    """(edges used by other than two triangles, vertices) of an STL, its corners welded by position."""
    import numpy as np

    data = path.read_bytes()
    count = int.from_bytes(data[80:84], "little")
    facets = np.frombuffer(data, np.dtype([("n", "<f4", 3), ("c", "<f4", (3, 3)), ("a", "<u2")]), count, 84)
    unique, inverse = np.unique(facets["c"].reshape(-1, 3), axis=0, return_inverse=True)
    triangles = inverse.reshape(-1, 3)
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    _, uses = np.unique(edges, axis=0, return_counts=True)
    return int((uses != 2).sum()), len(unique)


def test_blocks_that_share_only_an_edge_are_apart_in_the_stl(tmp_path):
    # two blocks meeting along one edge: by index the watertight mesh keeps them apart; by position (all an STL
    # has) the edge had four triangles. Each block's copy of the edge now sits 1e-4 of a block inside its block
    import numpy as np

    from voxelize_cli import save
    from voxelize_cli.data import VoxelGrid
    from voxelize_cli.meshing import WATERTIGHT

    grid = VoxelGrid(cells=np.array([[0, 0, 0], [1, 1, 0]], np.int64), colors=np.full((2, 4), 200, np.uint8),
                     block_size=2.0)
    save(WATERTIGHT(grid), tmp_path / "two.stl")
    bad, vertices = edges_by_position(tmp_path / "two.stl")
    assert bad == 0 and vertices == 16  # 8 corners a cube, the 2 + 2 on the shared edge apart by position


def test_an_stl_of_blocks_too_small_for_float32_is_refused_not_written_empty(tmp_path):
    # three 0.01 blocks 10^6 units out: float32 steps there are 0.0625, every triangle had zero area, and the
    # report said manifold
    path = tmp_path / "far.obj"
    path.write_text("v 1000000 1000000 1000000\nv 1000000.03 1000000 1000000\nv 1000000 1000000.03 1000000\n"
                    "v 1000000 1000000 1000000.03\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    done = run(path, "--block-size", "0.01", "-o", tmp_path / "far.stl")
    line = one_line(done.stderr)
    assert done.returncode == 1 and "float32" in line and ".3mf" in line, line
    assert not (tmp_path / "far.stl").exists()
    assert run(path, "--block-size", "0.01", "-o", tmp_path / "far.3mf").returncode == 0  # 3MF holds them


@pytest.mark.parametrize("args", [["--preview", "crate.voxel.glb"], ["--preview", "crate.obj"],
                                  ["--preview", "p.png", "--report", "p.png"]])
def test_the_preview_may_not_replace_the_output_or_the_input_nor_the_report_the_preview(tmp_path, args):
    # siblings of the report's class: the picture replaced the mesh it shows, and the report the picture
    src = crate_in(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    done = run(src, "--resolution", "4", *args, cwd=tmp_path)
    line = one_line(done.stderr)
    assert done.returncode == 2 and ("--preview" in line or "--report" in line), line
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_side_file_of_one_job_may_not_replace_what_another_reads(tmp_path):
    # --format obj: a.obj writes a.voxel.mtl, which b.obj names as its own library: refused before anything
    # is written (b came out white with -j 1, its library replaced by a's palette)
    a = crate_in(tmp_path, "a")
    (tmp_path / "b.obj").write_text(a.read_text().replace("crate.mtl", "a.voxel.mtl"))
    shutil.copy(tmp_path / "crate.mtl", tmp_path / "a.voxel.mtl")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    done = run(a, tmp_path / "b.obj", "--resolution", "4", "--format", "obj", "-j", "1")
    line = one_line(done.stderr)
    assert done.returncode == 2 and "a.voxel.mtl" in line and "b.obj reads" in line, line
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    assert run(a, tmp_path / "b.obj", "--resolution", "4", "-j", "1").returncode == 0  # GLB writes no .mtl
