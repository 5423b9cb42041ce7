"""OBJ and MTL files saved as UTF-16 ("Unicode" in Windows tools) read as their UTF-8 originals; UTF-16 without
a byte order mark is refused in one line."""

from __future__ import annotations

import codecs
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT

from voxelize_cli import load
from voxelize_cli.errors import ParseError

SAMPLE = ROOT / "samples"


def crate_copy(tmp_path, obj_encoding: str | None, mtl_encoding: str | None, bom: bool = True):
    """The sample crate (OBJ, MTL, PNG) in tmp_path, the OBJ and MTL re-encoded (None: as they are)."""
    for name, encoding in (("crate.obj", obj_encoding), ("crate.mtl", mtl_encoding)):
        text = (SAMPLE / name).read_text(encoding="utf-8")
        data = text.encode("utf-8") if encoding is None else text.encode(encoding)
        if encoding is not None and bom:
            data = (codecs.BOM_UTF16_LE if encoding == "utf-16-le" else codecs.BOM_UTF16_BE) + data
        (tmp_path / name).write_bytes(data)
    shutil.copy(SAMPLE / "crate.png", tmp_path / "crate.png")
    return tmp_path / "crate.obj"


@pytest.mark.parametrize("obj_encoding, mtl_encoding", [("utf-16-le", None), ("utf-16-be", "utf-16-be"),
                                                        (None, "utf-16-le")])
def test_utf16_with_a_byte_order_mark_reads_as_utf8(tmp_path, obj_encoding, mtl_encoding):
    original = load(SAMPLE / "crate.obj")
    copy = load(crate_copy(tmp_path, obj_encoding, mtl_encoding))
    assert len(copy.faces) == len(original.faces) > 0
    np.testing.assert_array_equal(copy.vertices[copy.faces], original.vertices[original.faces])
    np.testing.assert_array_equal(copy.uv, original.uv)
    # the texture came through the MTL: the same texels
    assert original.materials[-1].texture is not None
    np.testing.assert_array_equal(copy.materials[-1].texture, original.materials[-1].texture)


def test_utf16_without_a_byte_order_mark_is_one_line(tmp_path):
    path = crate_copy(tmp_path, "utf-16-le", None, bom=False)
    with pytest.raises(ParseError, match="looks like UTF-16 LE text without a byte order mark"):
        load(path)
    done = subprocess.run([sys.executable, "-m", "voxelize_cli", str(path), "-o", str(tmp_path / "x.glb")],
                          capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1 and len(lines) == 1 and "crate.obj" in lines[0] and "UTF-8" in lines[0], done.stderr


def test_utf16_that_does_not_decode_names_the_byte(tmp_path):
    path = tmp_path / "bad.obj"
    path.write_bytes(codecs.BOM_UTF16_LE + "v 0 0 0\n".encode("utf-16-le") + b"\x00\xdc")  # a lone low surrogate
    with pytest.raises(ParseError, match="UTF-16-LE .* byte 18 is not"):
        load(path)
