"""A compositor-only scene to evaluate node groups, and synthetic maps (imports bpy).

:class:`Compositor` builds a compositor tree on the current scene with no Render Layers node,
so ``render()`` skips the scene render and only evaluates the compositor; it feeds float
Non-Color images and reads the composite back from a 32-bit OpenEXR written by
``render(write_still=True)`` (in bpy 5.0 neither the Viewer image nor the Render Result have
readable pixels after a background render).  :func:`render_lens` composites the Starbow Lens
group for a camera.  :func:`make_maps` / :func:`smooth_field` are maps with structure in every
direction; :func:`euler_matrix` is Blender's Euler XYZ written out independently.

Used by ``tests/test_lens_nodes.py``, ``test_rgb_wiring.py``, ``test_adaptive.py`` and
``test_varying_temperature.py``.
"""

import math

import bpy
import numpy as np

from starbow.addon.blender import compat
from starbow.addon.core import sphere
from starbow.node_groups import images, lens

from .images import read_rgba


def smooth_field(d, k=0.0):
    """A smooth RGB function of direction with structure everywhere (no symmetry)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([1 + 0.5 * np.sin(3 * x + 2 * y + k), 1 + 0.5 * np.cos(2 * y - 3 * z + k),
                     1 + 0.4 * x * z + 0.3 * y + 0.1 * k], axis=-1)


def make_maps(n, width=128, height=64):
    """``n`` equirectangular float32 maps (H, W, 3) of :func:`smooth_field`, each its own."""
    d = sphere.equirect_directions(width, height)
    return [(smooth_field(d, k) * (1.0 - 0.25 * k)).astype(np.float32) for k in range(n)]


def euler_matrix(x, y, z):
    """Blender's Euler XYZ as a matrix, written out independently: Rz(z) Ry(y) Rx(x)."""
    cx, sx, cy, sy, cz, sz = math.cos(x), math.sin(x), math.cos(y), math.sin(y), math.cos(z), \
        math.sin(z)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


class Compositor:
    """A fresh compositor tree on the current scene; images made through it are removed."""

    def __init__(self, width, height, device="CPU"):
        self.scene = bpy.context.scene
        old = bpy.data.node_groups.get("Starbow Test Compositor")
        if old is not None:
            bpy.data.node_groups.remove(old)
        self.tree = bpy.data.node_groups.new("Starbow Test Compositor", "CompositorNodeTree")
        self.tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        self.out = self.tree.nodes.new("NodeGroupOutput")
        if compat.has_compositor_stack():  # 5.3: the tree alone, whatever effects a test left
            effects = self.scene.compositor_effects
            while len(effects):
                effects.remove(effects[0])
        compat.set_compositor_group(self.scene, self.tree)
        r = self.scene.render
        r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100
        r.pixel_aspect_x = r.pixel_aspect_y = 1.0
        r.use_compositing = True
        r.compositor_device = device
        s = r.image_settings
        s.media_type = "IMAGE"
        s.file_format = "OPEN_EXR"
        s.color_depth = "32"
        s.exr_codec = "ZIP"
        s.color_mode = "RGBA"
        self.images = []

    def image(self, img):
        self.images.append(img)
        n = self.tree.nodes.new("CompositorNodeImage")
        n.image = img
        return n.outputs["Image"]

    def node(self, idname):
        return self.tree.nodes.new(idname)

    def link(self, a, b):
        return self.tree.links.new(a, b)

    def render(self, path, socket):
        self.link(socket, self.out.inputs[0])
        self.scene.render.filepath = str(path)
        assert "FINISHED" in bpy.ops.render.render(write_still=True)
        return read_rgba(path)

    def close(self):
        for img in self.images:
            bpy.data.images.remove(img)
        bpy.data.node_groups.remove(self.tree)


def render_lens(path, maps, camera, beta, lut=None, effects="all", exposure=0.0,
                interpolation="Bilinear", output="Image", device="CPU", cross_terms=True,
                group=None):
    """Composite the lens for ``camera`` and return the output (H, W, 4), top row first."""
    group = group or lens.build_lens_group(len(maps), cross_terms=cross_terms)
    comp = Compositor(camera.width, camera.height, device)
    try:
        node = comp.node("CompositorNodeGroup")
        node.node_tree = group
        for j, m in enumerate(maps):
            comp.link(comp.image(images.new_float_image(f"Test Map {j}", m)),
                      node.inputs[f"Basis {j}"])
        comp.link(comp.image(images.new_canvas_image(camera.width, camera.height, "Test Canvas")),
                  node.inputs["Canvas"])
        if lut is not None:
            comp.link(comp.image(images.new_lut_image(lut, "Test LUT", pack=False)),
                      node.inputs["LUT"])
        lens.set_lens_inputs(node, lens.lens_inputs(camera, beta, lut, effects, exposure,
                                                    interpolation))
        return comp.render(path, node.outputs[output])
    finally:
        comp.close()


def rel_error(got, ref):
    """Max error relative to the reference, with a floor of 1e-6 of its largest value."""
    ref = np.asarray(ref, dtype=np.float64)
    floor = 1e-6 * np.max(np.abs(ref))
    return float(np.max(np.abs(got - ref) / np.maximum(np.abs(ref), floor)))


def unit(v):
    """``v`` scaled to length 1, float64."""
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)
