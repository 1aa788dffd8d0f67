"""A fly-through: the camera accelerates down the seed's tunnel from rest to β = 0.99 in 3 s.

The tunnel is :mod:`tunnel`'s (3 500 K and 10 000 K rings on 5 900 K checker walls, a 10 000 K
grid at the far end).  The camera uses the ``VIEW`` velocity mode: ``cam.starbow.speed`` is β
along its view (+Y), keyed 0 at frame 1 and 0.99 at frame 73 (3 s at 24 fps).  Both keys are
Bézier with *auto-clamped* handles: at a key that is a minimum or maximum of the curve the
handles are flat, so the two-key curve is an ease-in/ease-out whose Bézier control values are
(0, 0, 0.99, 0.99): it rises monotonically and can never overshoot 0.99 (and the property's hard
limit of ±0.9999 would clamp it anyway).

The camera also *moves*, so every frame is captured from its own position: its y is keyed on
every frame to y₀ + c ∫ β dt with the "speed of light" of this animation c = ``LIGHT_SPEED``
scene units per second (also stored as ``cam.starbow.light_speed``, so switching the velocity
mode to ``MOTION`` gives the same β to about 10⁻³).  The camera covers about
24 of the tunnel's 40 units.  The overlay (``show_overlay``) prints β, γ and the time on every
frame.

A ship passes it: a 9 000 K glowing hull with a 3 500 K engine ring (``SHIP``), keyed to fly down
the tunnel at ``SHIP_BETA`` = 0.6 (its y keyed linearly, 9.6 units/s, from 2 units behind the
camera), in the ``MOTION`` velocity mode: Starbow takes its β from its own animation over the
camera's speed of light.  It overtakes the camera while the camera is still slow.

What to look at: as β rises the view widens (the rest-frame sky is squeezed forward: at β = 0.99
the light of the walls at 90° arrives from 8° off the axis), the far end shrinks, turns blue and
brightens (D = γ (1 − β) = 0.071 forward at 0.99: 10 000 K is seen as 140 000 K, D⁻⁴ = 4 × 10⁴),
while the walls beside the camera redden and fade.  The ship overtakes the camera
at frame 13, then pulls away, orange and dimmer (its light leaves it backward: D = D_obs·D_e = 1.7
at frame 17); it regains its own colour when the camera reaches its speed (β = 0.6, frame 42:
D = 1) and turns blue as the camera gains on it, shrinking into the centre.

Build it and render the animation with::

    .venv/bin/starbow python sample_scenes/flythrough.py --output out/flythrough.blend
    .venv/bin/starbow render out/flythrough.blend --frames 1-73 \\
        --output out/flythrough/frame_####.png
"""

import math
import os
import sys

import bmesh
import bpy
from bpy_extras import anim_utils

if (_HERE := os.path.dirname(os.path.abspath(__file__))) not in sys.path:
    sys.path.insert(0, _HERE)  # for scene_kit and tunnel, also when imported in a package (demo)
import scene_kit  # noqa: E402
import tunnel  # noqa: E402

FPS = 24
FRAME_START = 1
FRAME_END = 73  # 3 s at 24 fps
BETA_END = 0.99
LIGHT_SPEED = 16.0  # scene units per second: the "c" that ties the camera's motion to β
Y_START = 0.5
SHIP = "Ship"
SHIP_BETA = 0.6  # the ship's velocity along +Y, over c
SHIP_START = (0.9, -1.5, -0.9)  # where it is at frame 1 (behind the camera, off the axis)
SHIP_HULL_T = 9000.0
SHIP_ENGINE_T = 3500.0
SHIP_STRENGTH = 4.0  # bright: it is mostly seen redshifted, and the searchlight dims it


def _fcurve(obj, data_path, index=0):
    """The F-curve animating ``obj.<data_path>[index]`` (Blender 5 layered actions)."""
    ad = obj.animation_data
    bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
    return bag.fcurves.find(data_path, index=index)


def key_speed(cam, beta_end=BETA_END, frame_start=FRAME_START, frame_end=FRAME_END):
    """Key ``cam.starbow.speed``: 0 at ``frame_start``, ``beta_end`` at ``frame_end``."""
    s = cam.starbow
    s.velocity_mode = "VIEW"
    for frame, value in ((frame_start, 0.0), (frame_end, beta_end)):
        s.speed = value
        cam.keyframe_insert("starbow.speed", frame=frame)
    fc = _fcurve(cam, "starbow.speed")
    for k in fc.keyframe_points:
        k.interpolation = "BEZIER"
        k.handle_left_type = k.handle_right_type = "AUTO_CLAMPED"
    fc.extrapolation = "CONSTANT"
    fc.update()
    return fc


def key_motion(cam, speed_curve, *, light_speed=LIGHT_SPEED, y_start=Y_START,
               frame_start=FRAME_START, frame_end=FRAME_END, fps=FPS, substeps=8):
    """Key the camera's y on every frame so that dy/dt = β(t)·c (trapezoidal rule, sub-frames)."""
    y = y_start
    ys = {frame_start: y}
    for f in range(frame_start, frame_end):
        h = 1.0 / substeps
        b = [speed_curve.evaluate(f + i * h) for i in range(substeps + 1)]
        y += light_speed / fps * h * (sum(b) - 0.5 * (b[0] + b[-1]))
        ys[f + 1] = y
    for f, y in ys.items():
        cam.location.y = y
        cam.keyframe_insert("location", index=1, frame=f)
    fc = _fcurve(cam, "location", index=1)
    for k in fc.keyframe_points:
        k.interpolation = "LINEAR"
    fc.extrapolation = "LINEAR"  # keeps coasting after the last frame (MOTION mode's derivative)
    fc.update()
    cam.starbow.light_speed = light_speed
    return ys


def build_ship(name=SHIP, length=2.0, radius=0.3, nose=0.6, segments=24):
    """A small ship pointing along +Y: a cylindrical hull with a conical nose (9 000 K) and an
    engine ring at its tail (3 500 K), one mesh with two material slots."""
    bm = bmesh.new()
    ring = []
    for k, y in enumerate((-length / 2, -length / 2 + 0.12, length / 2)):
        ring.append([bm.verts.new((radius * math.cos(a), y, radius * math.sin(a)))
                     for a in (2 * math.pi * i / segments for i in range(segments))])
    tip = bm.verts.new((0.0, length / 2 + nose, 0.0))
    tail = bm.verts.new((0.0, -length / 2, 0.0))
    faces = []
    for r0, r1, slot in ((ring[0], ring[1], 1), (ring[1], ring[2], 0)):
        for i in range(segments):
            j = (i + 1) % segments
            faces.append((bm.faces.new((r0[i], r0[j], r1[j], r1[i])), slot))
    for i in range(segments):
        j = (i + 1) % segments
        faces.append((bm.faces.new((ring[2][i], ring[2][j], tip)), 0))
        faces.append((bm.faces.new((ring[0][j], ring[0][i], tail)), 1))
    for f, slot in faces:
        f.material_index = slot
    bmesh.ops.recalc_face_normals(bm, faces=bm.faces[:])
    me = bpy.data.meshes.new(name)
    bm.to_mesh(me)
    bm.free()
    for t in (SHIP_HULL_T, SHIP_ENGINE_T):
        me.materials.append(scene_kit.emission_material(f"{name} {t:.0f}K", t,
                                                        strength=SHIP_STRENGTH))
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def key_ship(ship, *, beta=SHIP_BETA, start=SHIP_START, light_speed=LIGHT_SPEED,
             frame_start=FRAME_START, frame_end=FRAME_END, fps=FPS):
    """Key the ship's y linearly (``beta`` × ``light_speed`` units per second from ``start``,
    extrapolated) and let Starbow take its velocity from that motion (``MOTION`` mode)."""
    ship.location = start
    for f in (frame_start, frame_end):
        ship.location.y = start[1] + beta * light_speed * (f - frame_start) / fps
        ship.keyframe_insert("location", index=1, frame=f)
    fc = _fcurve(ship, "location", index=1)
    for k in fc.keyframe_points:
        k.interpolation = "LINEAR"
    fc.extrapolation = "LINEAR"
    fc.update()
    ship.starbow.velocity_mode = "MOTION"


def build(path=None, *, resolution=(480, 270), samples=8, beta_end=BETA_END, overlay=True,
          ship=True):
    """Build the fly-through in a fresh file; save it to ``path`` when given (``ship``: with
    the passing ship)."""
    scene = tunnel.build(None, resolution=resolution, samples=samples, beta=0.0)
    scene.name = "Fly-through"
    scene.render.fps = FPS
    scene.render.fps_base = 1.0
    scene.frame_start = FRAME_START
    scene.frame_end = FRAME_END
    cam = scene.camera
    cam.location = (0.0, Y_START, 0.0)
    if hasattr(cam, "starbow"):
        cam.starbow.velocity = (0.0, 0.0, 0.0)
        curve = key_speed(cam, beta_end)
        key_motion(cam, curve)
        cam.starbow.show_overlay = overlay
        if ship:
            key_ship(build_ship())
    scene.frame_set(FRAME_START)
    scene_kit.save(path)
    return scene


def main(argv=None):
    p = scene_kit.scene_parser(__doc__)
    p.add_argument("--beta-end", type=float, default=BETA_END, help="β reached at the end")
    p.add_argument("--no-overlay", action="store_true", help="no β/γ/time text on the frames")
    p.add_argument("--no-ship", action="store_true", help="without the passing ship")
    a = p.parse_args(argv)
    build(a.output, resolution=tuple(a.resolution), samples=a.samples, beta_end=a.beta_end,
          overlay=not a.no_overlay, ship=not a.no_ship)
    print(f"saved {a.output}")


if __name__ == "__main__":
    main(sys.argv[1:])
