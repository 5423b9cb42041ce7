"""Which glTF extensions the reader implements, and the refusal of a file that needs any other (glTF 2.0 spec
3.12: a loader must not load a file whose ``extensionsRequired`` names an extension it does not support, nor a
file whose ``asset.minVersion`` is newer than it knows).

An extension is on the list when a file that uses it converts as a viewer shows it: either the reader does what
it says (`DECODED`), or what it says does not touch the geometry or the base colour, which is all a conversion
takes from a file (`NO_GEOMETRY_OR_COLOUR`: lights, the shading of metals, glass and cloth, metadata).
"""

from __future__ import annotations

import json
import re

from ...errors import ParseError

#: what the reader does itself
DECODED = frozenset({
    "KHR_texture_transform",  # the uv transform of a base colour texture
    "KHR_mesh_quantization",  # integer and normalized attribute types
    "EXT_meshopt_compression", "KHR_meshopt_compression",  # compressed buffer views (meshoptimizer's decoder)
    "KHR_draco_mesh_compression",  # compressed primitives (DracoPy's decoder, when installed)
    "EXT_texture_webp",  # a WebP image as a texture's source (Pillow decodes it)
    "KHR_materials_variants",  # the default material is the one a viewer shows first, and the one read
})

#: what changes neither where the surface is nor its base colour
NO_GEOMETRY_OR_COLOUR = frozenset({
    "KHR_lights_punctual", "EXT_lights_image_based",
    "KHR_materials_emissive_strength", "KHR_materials_ior", "KHR_materials_specular", "KHR_materials_clearcoat",
    "KHR_materials_sheen", "KHR_materials_transmission", "KHR_materials_volume", "KHR_materials_iridescence",
    "KHR_materials_anisotropy", "KHR_materials_dispersion", "KHR_materials_diffuse_transmission",
    "KHR_materials_unlit",  # drawn without light: the base colour, which is what a block gets anyway
    "KHR_animation_pointer",  # animations: the file is converted at rest, as every other animation is
    "KHR_xmp", "KHR_xmp_json_ld",
})

IMPLEMENTED = DECODED | NO_GEOMETRY_OR_COLOUR

#: the newest glTF version the reader knows (``asset.minVersion`` may not be above it)
KNOWN_VERSION = (2, 0)


def refuse_unsupported(doc: dict) -> None:
    """ParseError, in one line naming what is missing, for a document that requires an extension outside
    `IMPLEMENTED` or a glTF version above `KNOWN_VERSION`."""
    required = doc.get("extensionsRequired", [])
    if not isinstance(required, list) or not all(isinstance(name, str) for name in required):
        raise ParseError(f"extensionsRequired is {json.dumps(required)[:40]}, not an array of names; the file is corrupt")
    missing = sorted(set(required) - IMPLEMENTED)
    if missing:
        names = ", ".join(missing)
        raise ParseError(f"it requires the glTF extension{'s' if len(missing) > 1 else ''} {names}, which voxelize "
                         "does not implement; export the model without it")
    asset = doc.get("asset", {})
    least = asset.get("minVersion") if isinstance(asset, dict) else None
    if least is not None:
        match = re.fullmatch(r"(\d+)\.(\d+)", least) if isinstance(least, str) else None
        if match is None:
            raise ParseError(f"asset.minVersion is {json.dumps(least)[:40]}, not a version such as \"2.0\"; "
                             "the file is corrupt")
        if (int(match[1]), int(match[2])) > KNOWN_VERSION:
            raise ParseError(f"it needs glTF {least} (asset.minVersion), newer than the glTF 2.0 voxelize reads; "
                             "export it as glTF 2.0")
