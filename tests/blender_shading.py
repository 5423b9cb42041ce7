"""Run by Blender (tests/test_engines.py): import a glTF file the way a user would and say how Blender shades it.

    blender -b --factory-startup -P tests/blender_shading.py -- FILE

Prints `PROBE {"polygons": .., "smooth": .., "off_face_normal": .., "verts": ..}`: the polygons, those shaded
smooth, and the polygon corners whose normal is not their face's (0 and 0: every face renders flat).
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
out = {"polygons": 0, "smooth": 0, "off_face_normal": 0, "verts": 0}
for obj in bpy.data.objects:
    if obj.type != "MESH":
        continue
    mesh = obj.data
    if hasattr(mesh, "calc_normals_split"):  # Blender < 4.1; later ones keep corner normals up to date
        mesh.calc_normals_split()
    corner = mesh.corner_normals if hasattr(mesh, "corner_normals") else None
    out["polygons"] += len(mesh.polygons)
    out["verts"] += len(mesh.vertices)
    for polygon in mesh.polygons:
        out["smooth"] += polygon.use_smooth
        for loop in polygon.loop_indices:
            normal = corner[loop].vector if corner is not None else mesh.loops[loop].normal
            out["off_face_normal"] += (normal - polygon.normal).length > 1e-4
print("PROBE", json.dumps(out))
