"""Build the small test scenes used by the command-line tests.  argv: OUTPUT_DIR.

* ``sky.blend``: the camera inside an emissive blackbody sky sphere (5 900 K) with a
  procedural pattern, plus a 3 500 K emitter; Cycles, 32×24 px.
* ``nocam.blend``: the same without a camera.
* ``workbench.blend``: the sky scene set to the Workbench engine.
* ``ortho.blend``: the sky scene with an orthographic camera.
"""

import math
import os
import sys

import bpy

out = sys.argv[1]
os.makedirs(out, exist_ok=True)


def emission(name, temperature, strength, pattern=False):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    o = nt.nodes.new("ShaderNodeOutputMaterial")
    e = nt.nodes.new("ShaderNodeEmission")
    b = nt.nodes.new("ShaderNodeBlackbody")
    b.inputs["Temperature"].default_value = temperature
    nt.links.new(b.outputs[0], e.inputs["Color"])
    if pattern:
        tc = nt.nodes.new("ShaderNodeTexCoord")
        ck = nt.nodes.new("ShaderNodeTexChecker")
        ck.inputs["Scale"].default_value = 6.0
        ck.inputs["Color1"].default_value = (1, 1, 1, 1)
        ck.inputs["Color2"].default_value = (0.2, 0.2, 0.2, 1)
        m = nt.nodes.new("ShaderNodeMath")
        m.operation = "MULTIPLY"
        m.inputs[1].default_value = strength
        nt.links.new(tc.outputs["Generated"], ck.inputs["Vector"])
        nt.links.new(ck.outputs["Fac"], m.inputs[0])
        nt.links.new(m.outputs[0], e.inputs["Strength"])
    else:
        e.inputs["Strength"].default_value = strength
    nt.links.new(e.outputs[0], o.inputs["Surface"])
    return mat


bpy.ops.wm.read_homefile(use_empty=True)
scene = bpy.context.scene
scene.render.engine = "CYCLES"
scene.cycles.samples = 4
scene.cycles.use_denoising = False
scene.render.resolution_x, scene.render.resolution_y = 32, 24
scene.render.resolution_percentage = 100
scene.view_settings.view_transform = "Standard"
w = bpy.data.worlds.new("W")
w.use_nodes = True
w.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
scene.world = w
bpy.ops.mesh.primitive_uv_sphere_add(radius=20, segments=32, ring_count=16)
sky = bpy.context.active_object
sky.data.materials.append(emission("Sky 5900K", 5900.0, 1.0, pattern=True))
bpy.ops.mesh.primitive_cube_add(size=2, location=(0, 6, 0))
bpy.context.active_object.data.materials.append(emission("Box 3500K", 3500.0, 2.0))
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "nocam.blend"))

cd = bpy.data.cameras.new("Camera")
cam = bpy.data.objects.new("Camera", cd)
cam.rotation_euler = (math.pi / 2, 0, 0)
scene.collection.objects.link(cam)
scene.camera = cam
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "sky.blend"))
scene.render.engine = "BLENDER_WORKBENCH"
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "workbench.blend"))
scene.render.engine = "CYCLES"
cd.type = "ORTHO"
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "ortho.blend"))
print("made scenes in", out)
