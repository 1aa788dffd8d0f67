"""Build the small test scenes used by the command-line tests.  argv: OUTPUT_DIR.

* ``sky.blend``: the camera inside an emissive blackbody sky sphere (5 900 K) with a
  procedural pattern, plus a 3 500 K emitter; Cycles, 32×24 px.
* ``nocam.blend``: the same without a camera.
* ``workbench.blend``: the sky scene set to the Workbench engine.
* ``ortho.blend``: the sky scene with an orthographic camera.
"""

import os
import sys

import bpy

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, os.pardir,
                                "sample_scenes"))
import scene_kit  # noqa: E402  (sample_scenes/scene_kit.py)

out = sys.argv[1]
os.makedirs(out, exist_ok=True)


def emission(name, temperature, strength, pattern=False):
    """Emission(Blackbody(T)); with ``pattern``, its strength a checker of 1 and 0."""
    if not pattern:
        return scene_kit.emission_material(name, temperature, strength=strength)
    mat = scene_kit.emission_material(name, temperature)
    nt = mat.node_tree
    tc = nt.nodes.new("ShaderNodeTexCoord")
    ck = nt.nodes.new("ShaderNodeTexChecker")
    ck.inputs["Scale"].default_value = 6.0
    ck.inputs["Color1"].default_value = (1, 1, 1, 1)
    ck.inputs["Color2"].default_value = (0.2, 0.2, 0.2, 1)
    nt.links.new(tc.outputs["Generated"], ck.inputs["Vector"])
    nt.links.new(scene_kit.math_node(nt, "MULTIPLY", ck.outputs["Fac"], strength),
                 nt.nodes["Emission"].inputs["Strength"])
    return mat


scene = scene_kit.fresh_scene(resolution=(32, 24), samples=4, view_transform="Standard",
                              world="W")
bpy.ops.mesh.primitive_uv_sphere_add(radius=20, segments=32, ring_count=16)
sky = bpy.context.active_object
sky.data.materials.append(emission("Sky 5900K", 5900.0, 1.0, pattern=True))
bpy.ops.mesh.primitive_cube_add(size=2, location=(0, 6, 0))
bpy.context.active_object.data.materials.append(emission("Box 3500K", 3500.0, 2.0))
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "nocam.blend"))

cd = scene_kit.add_camera().data  # looking along +Y
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "sky.blend"))
scene.render.engine = "BLENDER_WORKBENCH"
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "workbench.blend"))
scene.render.engine = "CYCLES"
cd.type = "ORTHO"
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "ortho.blend"))
print("made scenes in", out)
