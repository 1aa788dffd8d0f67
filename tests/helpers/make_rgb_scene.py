"""Build the spectral RGB model's end-to-end scene.  argv: OUTPUT.blend [COLOURS_JSON [T]].

``rgb_sky.blend``: an equirectangular camera (64 × 32, looking along +Y, +Z up) inside an
emissive sky sphere whose RGB colour (no temperature: default-basis content) is constant on each
of the four quadrants sign(x) × sign(z) of the world.  A velocity along ±Y leaves the quadrant
planes x = 0 and z = 0 where they are (aberration moves directions within planes containing
β), so every pixel's rest colour is the colour of its own quadrant.  Cycles, 1 sample, a
near-zero pixel filter; black world.  COLOURS_JSON: four linear Rec.709 colours, in the order
(x < 0, z < 0), (x > 0, z < 0), (x < 0, z > 0), (x > 0, z > 0).  T: the camera's Starbow
default temperature (registers the add-on to set it).
"""

import json
import os
import sys

import bpy

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, os.pardir,
                                "sample_scenes"))
import scene_kit  # noqa: E402  (sample_scenes/scene_kit.py)

out = sys.argv[1]
colours = json.loads(sys.argv[2]) if len(sys.argv) > 2 else [
    (0.5, 0.1, 0.05), (0.1, 0.5, 0.2), (0.08, 0.15, 0.5), (0.5, 0.4, 0.08)]

scene = scene_kit.fresh_scene(resolution=(64, 32), samples=1, filter_width=0.01,
                              view_transform="Standard", world="W", adaptive_sampling=False)
mat = bpy.data.materials.new("Quadrants")
nt = mat.node_tree
nt.nodes.clear()
geo = nt.nodes.new("ShaderNodeNewGeometry")
sep = nt.nodes.new("ShaderNodeSeparateXYZ")
nt.links.new(geo.outputs["Position"], sep.inputs[0])


def step(axis):
    m = nt.nodes.new("ShaderNodeMath")
    m.operation = "GREATER_THAN"
    nt.links.new(sep.outputs[axis], m.inputs[0])
    m.inputs[1].default_value = 0.0
    return m.outputs[0]


def mix(fac, a, b):
    n = nt.nodes.new("ShaderNodeMix")
    n.data_type = "RGBA"
    nt.links.new(fac, n.inputs["Factor"])
    for sock, v in ((n.inputs[6], a), (n.inputs[7], b)):  # A, B of the RGBA mode
        if isinstance(v, bpy.types.NodeSocket):
            nt.links.new(v, sock)
        else:
            sock.default_value = (*v, 1.0)
    return n.outputs[2]  # Result (RGBA)


fx, fz = step("X"), step("Z")
colour = mix(fz, mix(fx, colours[0], colours[1]), mix(fx, colours[2], colours[3]))
em = nt.nodes.new("ShaderNodeEmission")
em.inputs["Strength"].default_value = 1.0
nt.links.new(colour, em.inputs["Color"])
outn = nt.nodes.new("ShaderNodeOutputMaterial")
nt.links.new(em.outputs["Emission"], outn.inputs["Surface"])

bpy.ops.mesh.primitive_uv_sphere_add(radius=20, segments=48, ring_count=24)
sky = bpy.context.active_object
sky.data.materials.append(mat)
cam = scene_kit.add_camera()
cam.data.type, cam.data.panorama_type = "PANO", "EQUIRECTANGULAR"
if len(sys.argv) > 3:
    import starbow

    starbow.register()
    cam.starbow.default_temperature = float(sys.argv[3])
bpy.ops.wm.save_as_mainfile(filepath=out)
print("made", out)
