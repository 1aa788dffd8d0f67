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
import os
import sys

import numpy as np

#: sample_scenes/, for scene_kit (imported in :func:`build`: this module loads without bpy).
_SCENES = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir,
                                        os.pardir, "sample_scenes"))
if _SCENES not in sys.path:
    sys.path.insert(0, _SCENES)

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


def _dot_material(kit):
    """Transparent + Emission(Blackbody(DOT_T)) of strength DOT_STRENGTH · |N·I|^DOT_POWER."""
    m = kit.emission_material(f"Dot {int(DOT_T)}K", DOT_T)
    nt = m.node_tree
    add = nt.nodes.new("ShaderNodeAddShader")
    tr = nt.nodes.new("ShaderNodeBsdfTransparent")
    geo = nt.nodes.new("ShaderNodeNewGeometry")
    n_dot_i = kit.math_node(nt, "DOT_PRODUCT", geo.outputs["Normal"], geo.outputs["Incoming"],
                            vector=True)
    strength = kit.math_node(nt, "MULTIPLY", kit.math_node(
        nt, "POWER", kit.math_node(nt, "ABSOLUTE", n_dot_i), DOT_POWER), DOT_STRENGTH)
    em = nt.nodes["Emission"]
    nt.links.new(strength, em.inputs["Strength"])
    nt.links.new(tr.outputs[0], add.inputs[0])
    nt.links.new(em.outputs[0], add.inputs[1])
    # Add Shader → Output (replaces Emission → Output)
    nt.links.new(add.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    return m


def build(resolution=(192, 128), samples=2, path=None):
    """Build the scene in a fresh file (factory settings); save it to ``path`` if given."""
    import bpy
    import scene_kit

    sc = scene_kit.fresh_scene(resolution=resolution, samples=samples, adaptive_sampling=False,
                               filter_width=0.01, view_transform="Standard",
                               factory_settings=True)
    # 5.2/5.3 default to AUTOMATIC, which at 2 samples leaves one 2 % outlier on a dot.
    sc.cycles.sampling_pattern = "TABULATED_SOBOL"
    sc.cycles.transparent_max_bounces = 8
    sc.world = _sky_world(bpy)
    mat = _dot_material(scene_kit)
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
    scene_kit.add_camera(rotation=CAMERA_EULER, lens=CAMERA_LENS, sensor_width=CAMERA_SENSOR,
                         clip=(0.1, 1000.0))  # sensor fit: AUTO
    if path:
        bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return sc


if __name__ == "__main__":
    res = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (192, 128)
    build(res, path=sys.argv[1])
    print("saved", sys.argv[1])
