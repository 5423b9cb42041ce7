"""Run by Blender (tests/test_gltf_encodings.py): import a glTF file the way a user would and say where Blender
puts every face corner and what colour it gives it.

    blender -b --factory-startup -P tests/blender_vertices.py -- FILE

Prints `PROBE {"faces": .., "materials": [..], "corners": [..], "colors": [..]}`: the faces, each material's
base colour, and the (world position, colour attribute value) of every face corner, each list sorted (an
order-free description of the mesh).
"""
import json
import sys

import bpy
import numpy

if not hasattr(numpy, "bool"):  # Blender 3.4's glTF importer on numpy 1.24
    numpy.bool = bool

path = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
out = {"faces": 0, "materials": [], "corners": [], "colors": []}
for material in bpy.data.materials:
    node = material.node_tree.nodes.get("Principled BSDF") if material.node_tree else None
    value = node.inputs["Base Color"].default_value if node else material.diffuse_color
    out["materials"].append([round(float(c), 6) for c in value])
for obj in bpy.data.objects:
    if obj.type != "MESH":
        continue
    mesh = obj.data
    world = obj.matrix_world
    out["faces"] += len(mesh.polygons)
    attrs = getattr(mesh, "color_attributes", None) or mesh.vertex_colors
    colors = attrs[0] if len(attrs) else None
    per_corner = colors is not None and getattr(colors, "domain", "CORNER") == "CORNER"
    for polygon in mesh.polygons:
        for loop in polygon.loop_indices:
            vertex = mesh.loops[loop].vertex_index
            out["corners"].append([float(c) for c in world @ mesh.vertices[vertex].co])
            if colors is not None:
                value = colors.data[loop if per_corner else vertex].color
                out["colors"].append([round(float(c), 6) for c in value])
out["corners"].sort()
out["colors"].sort()
out["materials"].sort()
print("PROBE", json.dumps(out))
