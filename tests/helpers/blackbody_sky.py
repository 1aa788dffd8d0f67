"""A blackbody sky with direction markers, for the end-to-end tests (``tests/test_end_to_end.py``).

The camera sits at the origin inside

* an emissive **World**: Background(Blackbody(:data:`SKY_T`)), strength 1 — uniform in every
  direction, so every pixel of the sky basis is the same colour and Cycles has no noise on it;
* :data:`DOTS`: small spheres at distance :data:`DOT_DISTANCE` in known directions (a Fibonacci
  set), each **transparent plus emission** at :data:`DOT_T` with strength
  ``DOT_STRENGTH · |N·I|^DOT_POWER``: the sky shows through, and the dot adds a smooth, radially
  symmetric bump that falls to zero at its limb (no hard edge to alias, no occlusion).  The
  bump is ``(1 - (a/α)²)^(DOT_POWER/2)`` of the angular distance ``a`` from its centre, twice
  (the ray meets the sphere's front and back), α = :data:`DOT_RADIUS` the sphere's angular
  radius.

Cycles, tiny pixel filter (values sharp at pixel centres), no denoising, no adaptive sampling.
Use :func:`build` from a process that imports ``bpy``; run as a script
(``python tests/helpers/blackbody_sky.py OUT.blend [W H]``) to save the scene for a look.
"""

import math
import sys

import numpy as np

SKY_T = 5900.0
DOT_T = 10000.0
DOT_STRENGTH = 4.0
DOT_POWER = 4.0
DOT_DISTANCE = 10.0
#: Angular radius of every dot (radians).
DOT_RADIUS = math.radians(4.0)
N_DOTS = 30
#: Camera: Euler XYZ (radians) — looking roughly along +Y, tilted, rolled and turned so that
#: no image axis is a world axis.
CAMERA_EULER = (math.radians(78.0), math.radians(9.0), math.radians(-33.0))
CAMERA_LENS = 16.0  # mm, 36 mm sensor: 96.7° horizontal field of view
CAMERA_SENSOR = 36.0


def dot_directions(n=N_DOTS):
    """Unit directions of the dots: a Fibonacci sphere (golden-angle spiral), shape (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def dot_profile(cos_angle):
    """The rest-frame bump of a dot, relative to its centre, from cos(angle to its centre)."""
    ca = np.asarray(cos_angle, dtype=np.float64)
    s2 = np.clip(1.0 - ca * ca, 0.0, None) / math.sin(DOT_RADIUS) ** 2
    inside = (ca > math.cos(DOT_RADIUS))
    return np.where(inside, np.clip(1.0 - s2, 0.0, None) ** (DOT_POWER / 2), 0.0)


def _sky_world(bpy):
    w = bpy.data.worlds.new("Blackbody sky")
    nt = w.node_tree
    bg = nt.nodes["Background"]
    bb = nt.nodes.new("ShaderNodeBlackbody")
    bb.inputs["Temperature"].default_value = SKY_T
    nt.links.new(bb.outputs["Color"], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = 1.0
    return w


def _dot_material(bpy):
    m = bpy.data.materials.new(f"Dot {int(DOT_T)}K")
    nt = m.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    add = nt.nodes.new("ShaderNodeAddShader")
    tr = nt.nodes.new("ShaderNodeBsdfTransparent")
    em = nt.nodes.new("ShaderNodeEmission")
    bb = nt.nodes.new("ShaderNodeBlackbody")
    bb.inputs["Temperature"].default_value = DOT_T
    geo = nt.nodes.new("ShaderNodeNewGeometry")
    dot = nt.nodes.new("ShaderNodeVectorMath")
    dot.operation = "DOT_PRODUCT"
    ab = nt.nodes.new("ShaderNodeMath")
    ab.operation = "ABSOLUTE"
    pw = nt.nodes.new("ShaderNodeMath")
    pw.operation = "POWER"
    pw.inputs[1].default_value = DOT_POWER
    k = nt.nodes.new("ShaderNodeMath")
    k.operation = "MULTIPLY"
    k.inputs[1].default_value = DOT_STRENGTH
    nt.links.new(geo.outputs["Normal"], dot.inputs[0])
    nt.links.new(geo.outputs["Incoming"], dot.inputs[1])
    nt.links.new(dot.outputs["Value"], ab.inputs[0])
    nt.links.new(ab.outputs[0], pw.inputs[0])
    nt.links.new(pw.outputs[0], k.inputs[0])
    nt.links.new(k.outputs[0], em.inputs["Strength"])
    nt.links.new(bb.outputs["Color"], em.inputs["Color"])
    nt.links.new(tr.outputs[0], add.inputs[0])
    nt.links.new(em.outputs[0], add.inputs[1])
    nt.links.new(add.outputs[0], out.inputs["Surface"])
    return m


def build(resolution=(192, 128), samples=2, path=None):
    """Build the scene in a fresh file (factory settings); save it to ``path`` if given."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = samples
    sc.cycles.use_denoising = False
    sc.cycles.use_adaptive_sampling = False
    sc.cycles.filter_width = 0.01
    sc.cycles.transparent_max_bounces = 8
    sc.render.resolution_x, sc.render.resolution_y = resolution
    sc.render.resolution_percentage = 100
    sc.view_settings.view_transform = "Standard"
    sc.world = _sky_world(bpy)
    mat = _dot_material(bpy)
    # Mesh radius so that the polygon silhouette's mean radius subtends DOT_RADIUS.
    r = DOT_DISTANCE * math.sin(DOT_RADIUS)
    segs, rings = 48, 24
    bpy.ops.mesh.primitive_uv_sphere_add(radius=r, segments=segs, ring_count=rings)
    proto = bpy.context.object
    proto.data.materials.append(mat)
    proto.data.shade_smooth()
    for i, d in enumerate(dot_directions()):
        ob = proto if i == 0 else proto.copy()
        if i:
            sc.collection.objects.link(ob)
        ob.name = f"Dot {i:02d}"
        ob.location = tuple(float(c) * DOT_DISTANCE for c in d)
    cd = bpy.data.cameras.new("Camera")
    cd.lens = CAMERA_LENS
    cd.sensor_width = CAMERA_SENSOR
    cd.sensor_fit = "AUTO"
    cd.clip_start = 0.1
    cd.clip_end = 1000.0
    cam = bpy.data.objects.new("Camera", cd)
    cam.rotation_euler = CAMERA_EULER
    sc.collection.objects.link(cam)
    sc.camera = cam
    if path:
        bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return sc


if __name__ == "__main__":
    res = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (192, 128)
    build(res, path=sys.argv[1])
    print("saved", sys.argv[1])
