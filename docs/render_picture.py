"""Render voxelize outputs side by side for the README (Blender, Cycles on the CPU).

Usage:
    blender -b --factory-startup -P docs/render_picture.py -- OUT.png A.glb [B.glb ...]
"""
import math
import sys

import bpy
import numpy

if not hasattr(numpy, "bool"):  # Blender 3.4 glTF importer on numpy >= 1.24
    numpy.bool = bool

args = sys.argv[sys.argv.index("--") + 1:]
out, inputs = args[0], args[1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
for i, path in enumerate(inputs):
    before = set(bpy.data.objects)
    bpy.ops.import_scene.gltf(filepath=path)
    for obj in set(bpy.data.objects) - before:
        if obj.parent is None:
            obj.location.x += 3.0 * i
camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
scene.collection.objects.link(camera)
span = 3.0 * (len(inputs) - 1)
camera.location = (span / 2 + 4.2, -6.5, 4.0)
camera.rotation_euler = (math.radians(62), 0, math.radians(33))
camera.data.lens = 30 if len(inputs) > 1 else 45
scene.camera = camera
sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
sun.data.energy = 3.0
sun.rotation_euler = (math.radians(40), math.radians(10), math.radians(30))
scene.collection.objects.link(sun)
world = bpy.data.worlds.new("world")
world.use_nodes = True
world.node_tree.nodes["Background"].inputs[0].default_value = (0.9, 0.92, 0.95, 1)
world.node_tree.nodes["Background"].inputs[1].default_value = 0.6
scene.world = world
scene.render.engine = "CYCLES"
scene.cycles.samples = 24
scene.cycles.device = "CPU"
scene.cycles.use_denoising = False
scene.cycles.samples = 48
scene.render.resolution_x, scene.render.resolution_y = (900, 400) if len(inputs) > 1 else (500, 400)
scene.render.filepath = out
bpy.ops.render.render(write_still=True)
