"""Wavefront MTL material libraries: Kd, d/Tr and map_Kd (with its options)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import VoxelizeWarning
from .text import utf8_bytes

# map_* options and how many arguments each takes (a range for the -o/-s/-t vectors).
_MAP_OPTIONS = {
    "-blendu": (1, 1), "-blendv": (1, 1), "-bm": (1, 1), "-boost": (1, 1), "-cc": (1, 1),
    "-clamp": (1, 1), "-imfchan": (1, 1), "-mm": (2, 2), "-texres": (1, 1), "-type": (1, 1),
    "-o": (1, 3), "-s": (1, 3), "-t": (1, 3),
}


@dataclass
class MtlMaterial:
    """One `newmtl` entry.

    Attributes
    ----------
    kd : (r, g, b)
        Diffuse colour, taken as linear (as Blender and obj2gltf read it).
    opacity : float
        From `d` (or 1 - `Tr`).
    map_kd : str or None
        The texture file name as written.
    uv_offset, uv_scale : (u, v)
        From the map's `-o` and `-s` options.
    clamp : bool
        The map's `-clamp on`.
    folder : Path
        Folder of the MTL file, where texture paths are relative to.
    """

    name: str
    folder: Path
    kd: tuple[float, float, float] = (1.0, 1.0, 1.0)
    opacity: float = 1.0
    map_kd: str | None = None
    uv_offset: tuple[float, float] = (0.0, 0.0)
    uv_scale: tuple[float, float] = (1.0, 1.0)
    clamp: bool = False
    warnings: list[str] = field(default_factory=list)


def _floats(tokens: list[str]) -> list[float] | None:
    try:
        return [float(t) for t in tokens]
    except ValueError:
        return None


def parse_map_statement(tokens: list[str]) -> tuple[dict[str, list[str]], str]:
    """Split the tokens after ``map_Kd`` into options and the file name (which may contain spaces)."""
    options: dict[str, list[str]] = {}
    i = 0
    while i < len(tokens) and tokens[i].lower() in _MAP_OPTIONS:
        name = tokens[i].lower()
        lo, hi = _MAP_OPTIONS[name]
        args: list[str] = []
        i += 1
        while len(args) < hi and i < len(tokens) - 1 and (len(args) < lo or _floats([tokens[i]]) is not None):
            args.append(tokens[i])
            i += 1
        options[name] = args
    return options, " ".join(tokens[i:])


def read_mtl(path: Path, data: bytes) -> dict[str, MtlMaterial]:
    """Parse the MTL file `path`, which holds `data`; unknown statements are ignored, bad numbers warn."""
    materials: dict[str, MtlMaterial] = {}
    current: MtlMaterial | None = None
    # a byte order mark is not a statement (it hid the first newmtl); file names keep the bytes they have
    # on disk (surrogate escapes), names of materials read as OBJ's usemtl reads them
    text = utf8_bytes(data, f"MTL file {path.name}").decode("utf-8-sig", errors="surrogateescape")
    for lineno, raw in enumerate(text.splitlines(), 1):
        parts = raw.split("#", 1)[0].split() if not raw.lstrip().lower().startswith("map_") else raw.split()
        if not parts:
            continue
        key = parts[0].lower()
        if key == "newmtl":
            name = " ".join(parts[1:]).encode("utf-8", "surrogateescape").decode("utf-8", "replace")
            current = MtlMaterial(name=name, folder=path.parent)
            materials[current.name] = current
        elif current is None:
            continue
        elif key == "kd":
            vals = _floats(parts[1:4])
            if vals and len(vals) in (1, 3):
                current.kd = tuple(vals * 3 if len(vals) == 1 else vals)  # type: ignore[assignment]
            else:
                warnings.warn(f"{path.name} line {lineno}: cannot read Kd {' '.join(parts[1:])!r}; using white", VoxelizeWarning, stacklevel=2)
        elif key in ("d", "tr"):
            vals = _floats(parts[-1:])
            if vals:
                current.opacity = vals[0] if key == "d" else 1.0 - vals[0]
        elif key == "map_kd":
            options, name = parse_map_statement(parts[1:])
            current.map_kd = name or None
            if "-o" in options and (o := _floats(options["-o"])):
                current.uv_offset = (o[0], o[1] if len(o) > 1 else 0.0)
            if "-s" in options and (s := _floats(options["-s"])):
                current.uv_scale = (s[0], s[1] if len(s) > 1 else 1.0)
            current.clamp = options.get("-clamp", ["off"])[0].lower() == "on"
    return materials
