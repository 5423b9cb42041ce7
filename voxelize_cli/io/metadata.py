"""What voxelize recorded inside an output it wrote (options fingerprint, companion files).

Read without decoding the mesh: the GLB's JSON chunk, the .gltf JSON, the PLY header, the OBJ's
first lines, or the .npz's ``metadata`` array. (.vox and .binvox have no room for it: their
outputs are always rebuilt.)
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

_PLY_TAG = "comment voxelize-metadata "
OBJ_TAG = "# voxelize-metadata "


def read_metadata(path: Path) -> dict | None:
    """The metadata dict of a GLB, glTF or PLY that voxelize wrote, or None (other files, unreadable)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(20)
            suffix = path.suffix.lower()
            if suffix == ".glb" and len(head) == 20 and head[:4] == b"glTF":
                length, kind = struct.unpack("<I4s", head[12:20])
                if kind != b"JSON" or length > 1 << 26:
                    return None
                doc = json.loads(fh.read(length))
            elif suffix == ".gltf":
                fh.seek(0)
                doc = json.loads(fh.read(1 << 26))
            elif suffix == ".ply" and head.startswith(b"ply"):
                fh.seek(0)
                header = fh.read(1 << 16).split(b"end_header", 1)[0].decode("ascii", "replace")
                for line in header.splitlines():
                    if line.startswith(_PLY_TAG):
                        found = json.loads(line[len(_PLY_TAG):])
                        return found if isinstance(found, dict) else None
                return None
            elif suffix == ".obj":
                fh.seek(0)
                for line in fh.read(1 << 16).decode("utf-8", "replace").splitlines()[:8]:
                    if line.startswith(OBJ_TAG):
                        found = json.loads(line[len(OBJ_TAG):])
                        return found if isinstance(found, dict) else None
                return None
            elif suffix == ".npz":
                import numpy as np

                with np.load(path, allow_pickle=False) as data:
                    found = json.loads(str(data["metadata"])) if "metadata" in data.files else None
                return found if isinstance(found, dict) else None
            else:
                return None
    except (OSError, ValueError, UnicodeDecodeError, KeyError):
        return None
    extras = doc.get("asset", {}).get("extras") if isinstance(doc, dict) else None
    return extras if isinstance(extras, dict) else None
