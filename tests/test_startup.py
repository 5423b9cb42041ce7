"""Start-up and stages: --help and --version without numpy, a conversion imports only what it uses, voxel
formats skip meshing, and the names --help offers are exactly the registries' names."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

from voxelize_cli import choices, convert

PROBE = r"""
import json, sys
from voxelize_cli.cli import main
try:
    main(sys.argv[1:])
finally:
    heavy = ("numpy", "PIL", "pygltflib", "trimesh", "scipy", "moderngl", "mapbox_earcut", "manifold3d")
    sys.stderr.write("\nMODULES " + json.dumps(sorted(m for m in heavy if m in sys.modules)) + "\n")
"""


def imported(*args: str, cwd=None) -> list[str]:
    """Which heavy modules a `voxelize ...` run in a fresh interpreter imported."""
    done = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd)
    line = [ln for ln in done.stderr.splitlines() if ln.startswith("MODULES ")][-1]
    return json.loads(line[len("MODULES "):])


@pytest.mark.parametrize("args", [["--version"], ["--help"], ["preview", "--help"]])
def test_help_and_version_import_no_numpy(args):
    assert imported(*args) == []


def test_an_untextured_conversion_imports_only_numpy(tmp_path):
    (tmp_path / "t.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert imported("t.obj", "-o", "t.glb", "-q", cwd=tmp_path) == ["numpy"]
    assert (tmp_path / "t.glb").read_bytes()[:4] == b"glTF"


def test_a_textured_conversion_adds_only_pillow(tmp_path):
    assert imported(str(ROOT / "samples" / "crate.obj"), "-o", str(tmp_path / "c.glb"), "-q",
                    "--resolution", "8") == ["PIL", "numpy"]


def test_voxel_formats_skip_meshing(tmp_path):
    for suffix in (".vox", ".binvox", ".npz"):
        stages = []
        convert(ROOT / "samples" / "crate.obj", tmp_path / ("c" + suffix), resolution=8, on_stage=stages.append)
        assert stages == ["reading", "voxelizing", "writing"]
    stages = []
    convert(ROOT / "samples" / "crate.obj", tmp_path / "c.glb", resolution=8, on_stage=stages.append)
    assert stages == ["reading", "voxelizing", "meshing", "writing"]


def test_the_offered_names_are_the_registered_ones():
    from voxelize_cli.io import reader_extensions, writer_names
    from voxelize_cli.meshing import MESHERS
    from voxelize_cli.preview import VIEWS
    from voxelize_cli.voxelizers import DEFAULT_MODE, VOXELIZERS

    assert choices.MODES == tuple(VOXELIZERS) and choices.DEFAULT_MODE == DEFAULT_MODE == "surface"
    assert choices.MESHERS == tuple(MESHERS)
    assert choices.OUTPUT_FORMATS == tuple(writer_names())
    assert choices.INPUT_EXTENSIONS == tuple(reader_extensions())
    assert choices.VIEWS == tuple(VIEWS)
    assert (*choices.GRID_MODES, "shader") == choices.MODES  # GridOptions takes the first two, ShaderOptions the last


def test_textured_colours_do_not_depend_on_the_threads(monkeypatch):
    from voxelize_cli import load, voxelize
    from voxelize_cli.api import ConvertOptions

    mesh = load(ROOT / "samples" / "globe.glb")
    results = []
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("VOXELIZE_THREADS", threads)
        results.append(voxelize(mesh, ConvertOptions(resolution=48).voxelize_options(mesh)))
    assert len(results[0]) > 3 * 2000  # enough textured pieces for three threads
    for other in results[1:]:
        np.testing.assert_array_equal(other.cells, results[0].cells)
        np.testing.assert_array_equal(other.colors, results[0].colors)


BLAS_PROBE = r"""
import os, sys
from voxelize_cli.cli import main
main(["--version"])
import numpy  # what a conversion imports after main has started
print("BLAS", os.environ.get("OPENBLAS_NUM_THREADS"), len(os.listdir("/proc/self/task")) if os.path.isdir("/proc/self/task") else -1,
      os.environ.get("OMP_NUM_THREADS"))
"""


@pytest.mark.parametrize("preset, expected", [(None, "1"), ("2", "2")])
def test_the_command_keeps_openblas_to_one_thread_unless_told(preset, expected):
    # OpenBLAS's threads cost a conversion 30 ms of start-up and a busy core; a user's own setting is kept
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = env["OMP_NUM_THREADS"] = preset
    done = subprocess.run([sys.executable, "-c", BLAS_PROBE], capture_output=True, text=True, timeout=120, env=env)
    line = [ln for ln in done.stdout.splitlines() if ln.startswith("BLAS ")][-1].split()
    assert line[1] == expected and line[3] == expected  # OpenMP runtimes likewise
    if preset is None and line[2] != "-1":
        assert line[2] == "1"  # no thread besides the main one


HUGE_PAGE_PROBE = r"""
import os
from voxelize_cli.cli import main
main(["--version"])
import numpy as np
a = np.ones(64 << 20, np.uint8)  # numpy asks for huge pages on arrays of 4 MB or more, unless told not to
middle = a.ctypes.data + a.size // 2  # madvise splits the mapping at its 2 MB-aligned part
huge, inside = 0, False
for line in open("/proc/self/smaps"):
    if "-" in line.split()[0]:
        lo, hi = (int(x, 16) for x in line.split()[0].split("-"))
        inside = lo <= middle < hi
    elif inside and line.startswith("AnonHugePages:"):
        huge = int(line.split()[1])
print("HUGE", os.environ.get("NUMPY_MADVISE_HUGEPAGE"), huge)
"""


MMAP_PROBE = r"""
import ctypes, sys
if sys.argv[1] == "command":
    from voxelize_cli.cli import main
    main(["--version"])
libc = ctypes.CDLL(None)
class Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                    "fsmblks", "uordblks", "fordblks", "keepcost")]
libc.mallinfo2.restype = Mallinfo2
big = bytearray(8 << 20)
del big  # a mapped block freed: glibc's own threshold rises to its 8 MiB
before = libc.mallinfo2().hblks
block = bytearray(2 << 20)
print("MAPPED", libc.mallinfo2().hblks - before)  # 1: the 2 MiB block has a mapping of its own
"""


@pytest.mark.parametrize("run, preset, mapped", [("plain", None, "0"), ("command", None, "1"),
                                                 ("command", "4194304", "0")])
def test_the_command_maps_blocks_of_a_mebibyte_on_their_own_unless_told(run, preset, mapped):
    # glibc raises its mmap threshold as big blocks are freed, and what worker threads freed then stayed in
    # their arenas: the dragon at 1024 peaked at 676 MiB on 16 threads, 462 on one. The command fixes the
    # threshold at 1 MiB (a user's own MALLOC_MMAP_THRESHOLD_ wins); without it a 2 MiB block comes from a heap
    import ctypes
    import os

    if not hasattr(ctypes.CDLL(None), "mallinfo2"):
        pytest.skip("not glibc 2.33 or newer")
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_MMAP_THRESHOLD_" and k != "GLIBC_TUNABLES"}
    if preset is not None:
        env["MALLOC_MMAP_THRESHOLD_"] = preset
    done = subprocess.run([sys.executable, "-c", MMAP_PROBE, run], capture_output=True, text=True, timeout=120, env=env)
    assert [ln for ln in done.stdout.splitlines() if ln.startswith("MAPPED ")] == [f"MAPPED {mapped}"], done.stderr


@pytest.mark.parametrize("preset", [None, "1"])
def test_the_command_asks_for_no_huge_pages_unless_told(preset):
    # where the kernel compacts memory for them (defrag=madvise, a VM that hands memory back to its host), a
    # fresh 300 MB took 3-4 s to touch in huge pages against 0.15 s in 4 KB pages; a user's own setting is kept
    import os

    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    if preset is not None:
        env["NUMPY_MADVISE_HUGEPAGE"] = preset
    done = subprocess.run([sys.executable, "-c", HUGE_PAGE_PROBE], capture_output=True, text=True, timeout=120, env=env)
    line = [ln for ln in done.stdout.splitlines() if ln.startswith("HUGE ")][-1].split()
    assert line[1] == (preset or "0")
    thp = Path("/sys/kernel/mm/transparent_hugepage/enabled")
    if preset is None and thp.exists() and "[madvise]" in thp.read_text():
        assert line[2] == "0"  # huge pages come only when asked for here, and nothing asked


def test_python_dash_m_runs_the_command(tmp_path):
    done = subprocess.run([sys.executable, "-m", "voxelize_cli", "--version"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and done.stdout.startswith("voxelize, version ")
    (tmp_path / "t.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    done = subprocess.run([sys.executable, "-m", "voxelize_cli", "t.obj", "--resolution", "4", "-q"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "t.voxel.glb").read_bytes()[:4] == b"glTF"
    missing = subprocess.run([sys.executable, "-m", "voxelize_cli", "nope.obj"], cwd=tmp_path, capture_output=True,
                             text=True, timeout=120)
    assert missing.returncode != 0 and "nope.obj" in missing.stderr and "Traceback" not in missing.stderr
