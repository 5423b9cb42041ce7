"""Run by Blender (tests/test_printing.py): import a watertight output the way a user would and count the edges
Blender sees as non-manifold.

    blender -b --factory-startup -P tests/blender_manifold.py -- FILE [merge]

`merge`: the glTF importer's "Merge Vertices" option. Prints `PROBE {"non_manifold_edges": .., "verts": ..,
"materials": .., "colors": [..]}`.
"""
import json
import sys

import bmesh
import bpy
import numpy

if not hasattr(numpy, "bool"):  # Blender 3.4's glTF importer on numpy 1.24
    numpy.bool = bool

args = sys.argv[sys.argv.index("--") + 1:]
path, merge = args[0], args[1:] == ["merge"]
bpy.ops.wm.read_factory_settings(use_empty=True)
if path.endswith(".glb"):
    bpy.ops.import_scene.gltf(filepath=path, merge_vertices=merge)
elif path.endswith(".ply"):
    bpy.ops.import_mesh.ply(filepath=path)
elif path.endswith(".obj"):
    bpy.ops.import_scene.obj(filepath=path)
elif path.endswith(".stl"):
    bpy.ops.import_mesh.stl(filepath=path)
out = {"non_manifold_edges": 0, "verts": 0, "materials": len(bpy.data.materials), "colors": []}
for obj in bpy.data.objects:
    if obj.type != "MESH":
        continue
    bm = bmesh.new()
    bm.from_mesh(obj.data)
    out["non_manifold_edges"] += sum(1 for e in bm.edges if not e.is_manifold)
    out["verts"] += len(bm.verts)
    out["colors"] += [a.name for a in obj.data.color_attributes]
print("PROBE", json.dumps(out))
