"""3MF (core specification, colours as base materials), a printable format: it takes the watertight mesh
(`registry.WriterFormat.watertight`), which `meshing.certify` has certified manifold.

One mesh object with shared vertices, each triangle's colour a base material of one `basematerials`
group (the core specification's own colours, which readers without the materials extension read too),
the model's unit on the root (millimetre by default: a block of --block-size 2 is 2 mm), coordinates to
the nanometre (in microns: to the picometre), written in compiled code on all threads (`_parsers.format_rows`,
whose "%.Nt" is the decimal that numpy's rounding gives, trimmed). The archive is
deterministic (fixed member times and order). The voxelize metadata is a namespaced model metadata entry.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from .. import __version__, _parsers
from ..choices import DEFAULT_UNIT
from ..data import CubeMesh
from ..errors import FormatLimitError
from ..threads import worker_threads
from .registry import register_writer, world_positions

_CONTENT_TYPES = """<?xml version="1.0" encoding="UTF-8"?>
<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">
<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>
<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>
</Types>
"""
_RELS = """<?xml version="1.0" encoding="UTF-8"?>
<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">
<Relationship Target="/3D/3dmodel.model" Id="rel0" Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>
</Relationships>
"""
MODEL_PATH = "3D/3dmodel.model"
_METADATA_NAME = "voxelize:metadata"
_NAMESPACE = "https://github.com/voxelize/voxelize/3mf"




def _model_xml(mesh: CubeMesh, metadata: dict | None, unit: str) -> bytes:
    positions = world_positions(mesh)
    rgba = np.ascontiguousarray(mesh.triangle_colors(), np.uint8)
    keys, material = np.unique(rgba.view(np.uint32).reshape(-1), return_inverse=True)
    palette = keys.view(np.uint8).reshape(-1, 4)
    out = io.StringIO()
    out.write('<?xml version="1.0" encoding="UTF-8"?>\n')
    out.write(f'<model unit="{unit}" xml:lang="en-US" xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"'
              f' xmlns:voxelize="{_NAMESPACE}">\n')
    out.write(f'<metadata name="Application">voxelize {__version__}</metadata>\n')
    if metadata:
        text = _xml_escape(json.dumps(metadata, sort_keys=True, separators=(",", ":")))
        out.write(f'<metadata name="{_METADATA_NAME}" preserve="1">{text}</metadata>\n')
    out.write('<resources>\n<basematerials id="1">\n')
    out.write("".join(f'<base name="#{r:02X}{g:02X}{b:02X}{a:02X}" displaycolor="#{r:02X}{g:02X}{b:02X}{a:02X}"/>\n'
                      for r, g, b, a in palette.tolist()))
    out.write('</basematerials>\n<object id="2" type="model" pid="1" pindex="0">\n<mesh>\n<vertices>\n')
    head = out.getvalue().encode("utf-8")
    places = 6 if unit == "micron" else 9
    threads = worker_threads()
    try:  # nanometre decimals (positions are multiples of half a block), trimmed
        vertices = _parsers.format_rows(np.ascontiguousarray(positions, np.float64),
                                        f'<vertex x="%.{places}t" y="%.{places}t" z="%.{places}t"/>', threads)
    except ValueError:
        raise FormatLimitError("the model's coordinates are too large for 3MF at this block size; scale the model "
                               "down or use a larger --block-size") from None
    rows = np.column_stack([mesh.indices.astype(np.int64), material.reshape(-1).astype(np.int64)])
    triangles = _parsers.format_rows(rows, '<triangle v1="%d" v2="%d" v3="%d" pid="1" p1="%d"/>', threads)
    tail = b'</triangles>\n</mesh>\n</object>\n</resources>\n<build>\n<item objectid="2"/>\n</build>\n</model>\n'
    return b"".join([head, vertices, b"</vertices>\n<triangles>\n", triangles, tail])


def _xml_escape(text: str) -> str:
    """`text` as XML character data or an attribute value (xml.sax.saxutils would import urllib and http)."""
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def write_3mf(mesh: CubeMesh, name: str, metadata: dict | None = None, unit: str = DEFAULT_UNIT) -> dict[str, bytes]:
    """Encode the watertight `mesh` as a 3MF package (a zip of three parts)."""
    import zipfile  # here, not at start-up: most runs write no 3MF

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for member, data in (("[Content_Types].xml", _CONTENT_TYPES.encode("utf-8")), ("_rels/.rels", _RELS.encode("utf-8")),
                             (MODEL_PATH, _model_xml(mesh, metadata, unit))):
            info = zipfile.ZipInfo(member, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, data, compresslevel=6)
    return {name: buffer.getvalue()}


def read_3mf_metadata(path: Path) -> dict | None:
    """The voxelize metadata entry that `write_3mf` put in the model part."""
    import xml.etree.ElementTree as ElementTree
    import zipfile

    with zipfile.ZipFile(path) as archive:
        root = ElementTree.fromstring(archive.read(MODEL_PATH))
    for entry in root.iter("{http://schemas.microsoft.com/3dmanufacturing/core/2015/02}metadata"):
        if entry.get("name") == _METADATA_NAME:
            return json.loads(entry.text or "")
    return None


register_writer("3mf", ".3mf", write_3mf, takes=(CubeMesh,), read_metadata=read_3mf_metadata, watertight=True,
                options=("unit",))
