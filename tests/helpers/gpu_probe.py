"""Can Blender's GPU compositor device render here?  Run as ``python gpu_probe.py OUTDIR``.

Renders one small compositor tree (an image-coordinate gradient through ``sin`` and ``exp``)
on the CPU and on the GPU device and prints ``GPU USABLE`` when both renders finished with the
same picture (to 1e-4).  It imports nothing of Starbow, so a Starbow failure can never make the
tests that use it skip: they skip only when this probe says the capability is absent.
"""

import os
import sys

import bpy
import numpy as np


def render(scene, tree, device, path):
    scene.render.compositor_device = device
    scene.render.filepath = path
    if "FINISHED" not in bpy.ops.render.render(write_still=True):
        return None
    img = bpy.data.images.load(path)
    px = np.array(img.pixels[:], dtype=np.float32)
    bpy.data.images.remove(img)
    return px


def main(out):
    scene = bpy.context.scene
    tree = bpy.data.node_groups.new("probe", "CompositorNodeTree")
    tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    if hasattr(scene, "compositing_node_group"):
        scene.compositing_node_group = tree
    else:
        scene.use_nodes = True
        tree = scene.node_tree
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = 16, 8, 100
    r.use_compositing = True
    s = r.image_settings
    if hasattr(s, "media_type"):
        s.media_type = "IMAGE"
    s.file_format = "OPEN_EXR"
    s.color_depth = "32"
    nodes = tree.nodes
    coords = nodes.new("CompositorNodeImageCoordinates")
    sep = nodes.new("CompositorNodeSeparateColor")
    m1 = nodes.new("ShaderNodeMath")
    m1.operation = "SINE"
    m2 = nodes.new("ShaderNodeMath")
    m2.operation = "EXPONENT"
    comb = nodes.new("CompositorNodeCombineColor")
    outn = nodes.new("NodeGroupOutput")
    tree.links.new(coords.outputs[0], sep.inputs[0])
    tree.links.new(sep.outputs[0], m1.inputs[0])
    tree.links.new(m1.outputs[0], m2.inputs[0])
    for k in range(3):
        tree.links.new(m2.outputs[0], comb.inputs[k])
    tree.links.new(comb.outputs[0], outn.inputs[0])
    cpu = render(scene, tree, "CPU", os.path.join(out, "probe_cpu.exr"))
    gpu = render(scene, tree, "GPU", os.path.join(out, "probe_gpu.exr"))
    if cpu is None or gpu is None:
        print("GPU UNUSABLE: a render failed")
    elif np.abs(cpu - gpu).max() > 1e-4:
        print("GPU UNUSABLE: the two devices disagree on a sine")
    else:
        print("GPU USABLE")


main(sys.argv[1])
