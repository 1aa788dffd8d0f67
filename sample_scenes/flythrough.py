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

What to look at: as β rises the view widens (the rest-frame sky is squeezed forward: at β = 0.99
the light of the walls at 90° arrives from 8° off the axis), the far end shrinks, turns blue and
brightens (D = γ (1 − β) = 0.071 forward at 0.99: 10 000 K is seen as 140 000 K, D⁻⁴ = 4 × 10⁴),
while the walls beside the camera redden and fade.

Build it and render the animation with::

    .venv/bin/starbow python sample_scenes/flythrough.py --output out/flythrough.blend
    .venv/bin/starbow render out/flythrough.blend --frames 1-73 \\
        --output out/flythrough/frame_####.png
"""

import os
import sys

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


def build(path=None, *, resolution=(480, 270), samples=8, beta_end=BETA_END, overlay=True):
    """Build the fly-through in a fresh file; save it to ``path`` when given."""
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
    scene.frame_set(FRAME_START)
    scene_kit.save(path)
    return scene


def main(argv=None):
    p = scene_kit.scene_parser(__doc__)
    p.add_argument("--beta-end", type=float, default=BETA_END, help="β reached at the end")
    p.add_argument("--no-overlay", action="store_true", help="no β/γ/time text on the frames")
    a = p.parse_args(argv)
    build(a.output, resolution=tuple(a.resolution), samples=a.samples, beta_end=a.beta_end,
          overlay=not a.no_overlay)
    print(f"saved {a.output}")


if __name__ == "__main__":
    main(sys.argv[1:])
