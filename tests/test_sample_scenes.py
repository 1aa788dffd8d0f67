"""The sample scenes: each script builds, renders (tiny) through ``starbow render``, and shows what
it is meant to show.

* Penrose–Terrell: the outline of the sphere straight ahead, in the relativistic render at β = 0.9,
  is a circle (threshold, outline points, algebraic circle fit: residual well under a pixel at
  128 × 96), and it is the circle the optics predicts (the rest-frame outline cone carried
  through ``optics.rest_to_obs`` and the camera model).  As the independent reference, the same
  holds in the numpy lens (``core.remap``) on an analytic map, while a non-relativistic (classical)
  aberration of the same map gives a visibly non-circular outline: the test can fail.
* Fly-through: β per frame is the keyed ease 0 → 0.99 (two auto-clamped Bézier keys:
  0.99 · (3t² − 2t³)), monotone, never limited, never 1; the camera moves on every frame, in
  step with β (``MOTION`` mode agrees); the overlay prints on the frame's top band only.
* 360°: the equirectangular camera renders a 2:1 frame.
* Terrell (objects that move): each panel against the exact image of the moving cube and spheres
  (``support.moving_cube``, ``support.moving_sphere``: every pixel's ray meets the objects'
  worldlines): the objects sit where their light left them; the cube's outline and checker are
  where the exact image puts them, its trailing face shows at β = 0.9 (hidden at rest), its face
  centres are Planck(T/D); the abeam sphere stays a circle of the same size, its grid turned, its
  colour the transverse T/γ; riding along, the moving objects look exactly as at rest.

Everything Blender does runs in ``starbow`` subprocesses (a few seconds each, 2 cores).
"""

import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from starbow.addon.core import optics, remap, sphere
from starbow.addon.core.camera import CameraModel
from starbow.addon.core.circle_fit import local_max, outline_circle
from support import moving_cube as mc
from support import moving_sphere as ms
from support import run
from support.images import read_rgb
from support.references import planck_xyz, rgb_to_xyz, uv

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "sample_scenes"

BETA = 0.9
# The Penrose–Terrell test camera: 128 × 96, a 36 mm lens (53° across) aimed at the centre sphere.
PT_RES, PT_LENS, PT_FACE = (128, 96), 36.0, 384
FLY_RES = (320, 180)
# Blender's camera looking along +Y with +Z up (rotation_euler = (90°, 0, 0)).
LOOK_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def starbow(*args):
    """The command line, run from the repository root."""
    return run.starbow(*args, timeout=300, cwd=ROOT)


def ok(p):
    assert p.returncode == 0, (p.returncode, p.stderr[-3000:])
    return p


def read_png(path):
    import matplotlib.image as mpimg

    return mpimg.imread(str(path))[..., :3].astype(np.float64)


def load_scene_constants(name):
    """A sample script's module-level constants, without importing bpy (the scripts import it)."""
    import ast

    tree = ast.parse((SCENES / f"{name}.py").read_text(encoding="utf-8"))
    out = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 \
                and isinstance(node.targets[0], ast.Name):
            try:
                out[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    return out


PT = load_scene_constants("penrose_terrell")
FLY = load_scene_constants("flythrough")
TR = load_scene_constants("terrell")


def hero_centre():
    """The centre sphere's position: where the moving camera sees it at 90° to the motion."""
    t = math.acos(-PT["BETA"])  # cos θ_rest = (cos θ_obs − β)/(1 − β cos θ_obs) at θ_obs = 90°
    return np.array([PT["DISTANCE"] * math.cos(t) / math.sin(t), PT["DISTANCE"], 0.0])


def project(camera, d):
    """World directions (N, 3) → continuous pixel coordinates (x right, y down) of a
    perspective :class:`CameraModel` (the inverse of ``camera_directions``)."""
    c = np.asarray(d) @ camera.rotation  # world → camera axes
    sx, sy, ox, oy = camera.plane_params()
    xc, yc = c[:, 0] / -c[:, 2], c[:, 1] / -c[:, 2]
    return (xc - ox) / sx, camera.height - (yc - oy) / sy


def predicted_outline(camera, centre, radius, beta):
    """Where the optics puts the sphere's outline: its rest-frame tangent cone, aberrated."""
    u = centre / np.linalg.norm(centre)
    alpha = math.asin(radius / np.linalg.norm(centre))
    a = np.cross(u, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(u, a)
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)[:, None]
    rim = math.cos(alpha) * u + math.sin(alpha) * (np.cos(t) * a + np.sin(t) * b)
    return project(camera, optics.rest_to_obs(rim, beta))


def fit_points(x, y):
    from starbow.addon.core.circle_fit import fit_circle

    cx, cy, r, res = fit_circle(x, y)
    return cx, cy, r, float(np.abs(res).max())


# --------------------------------------------------------------------------------------------
# The numpy lens on an analytic map: the independent reference
# --------------------------------------------------------------------------------------------

def cap_map(centre, alpha, width=2048):
    """An equirectangular map of one bright cap (a sphere seen from the origin), antialiased."""
    h = width // 2
    d = sphere.equirect_directions(width, h)
    ang = np.arccos(np.clip(d @ (centre / np.linalg.norm(centre)), -1.0, 1.0))
    m = np.clip((alpha - ang) / (np.pi / h) + 0.5, 0.0, 1.0)
    return np.repeat(m[..., None], 3, axis=-1).astype(np.float32)


def test_numpy_lens_keeps_the_outline_a_circle():
    c = hero_centre()
    alpha = math.asin(PT["RADIUS"] / np.linalg.norm(c))
    emap = cap_map(c, alpha)
    beta = np.array([BETA, 0.0, 0.0])
    cam = CameraModel(width=PT_RES[0], height=PT_RES[1], lens=PT_LENS, rotation=LOOK_Y)
    img = remap.relativistic_image([emap], cam, beta, effects="geometry")[..., 0]
    fit = outline_circle(img, level=0.5)
    px, py = predicted_outline(cam, c, PT["RADIUS"], beta)
    pcx, pcy, pr, pmax = fit_points(px, py)
    # The optics' own outline is a circle (conformal aberration, and centred: no perspective
    # stretch to speak of), magnified ~D = γ = 2.29 from the rest-frame 4.2°.
    assert pmax < 0.02, pmax
    assert 18 < pr < 26, pr
    # The lens on the map draws that circle: round to a small fraction of a pixel, in place.
    assert fit.rms < 0.15 and fit.max < 0.4, fit
    assert abs(fit.cx - pcx) < 0.3 and abs(fit.cy - pcy) < 0.3 and abs(fit.radius - pr) < 0.3, \
        (fit, (pcx, pcy, pr))

    # Control: classical (non-relativistic) aberration, d_rest ∝ d_obs − β, is not conformal.
    # Aim at where it puts the sphere, and the same measurement finds no circle.
    u = c / np.linalg.norm(c)
    bu = float(beta @ u)
    d_cl = beta + (-bu + math.sqrt(bu * bu + 1 - beta @ beta)) * u  # d_obs with d_obs − β ∥ u
    phi = math.atan2(d_cl[1], d_cl[0])
    rz = np.array([[math.cos(phi - math.pi / 2), -math.sin(phi - math.pi / 2), 0.0],
                   [math.sin(phi - math.pi / 2), math.cos(phi - math.pi / 2), 0.0],
                   [0.0, 0.0, 1.0]])
    cam2 = CameraModel(width=PT_RES[0], height=PT_RES[1], lens=PT_LENS, rotation=rz @ LOOK_Y)
    d_obs = cam2.world_directions()
    d_rest = d_obs - beta
    d_rest /= np.linalg.norm(d_rest, axis=-1, keepdims=True)
    wrong = outline_circle(sphere.sample_equirect(emap, d_rest)[..., 0], level=0.5)
    print(f"numpy lens: {fit}\npredicted: centre ({pcx:.3f}, {pcy:.3f}), r {pr:.3f}"
          f"\nclassical aberration: {wrong}")
    assert wrong.rms > 4 * fit.rms and wrong.max > 0.7, (wrong, fit)
    assert fit.axis_ratio > 0.997 and wrong.axis_ratio < 0.97, (fit, wrong)


def test_outline_fit_on_known_shapes():
    """The measurement itself: a drawn disc is a circle to ≪ 1 px; an ellipse is not."""
    h, w = 96, 128
    sup = 8  # supersampled coverage: an antialiased edge
    ys, xs = np.mgrid[0:h * sup, 0:w * sup]
    ys, xs = (ys + 0.5) / sup, (xs + 0.5) / sup

    def shape(ax, ay):
        inside = ((xs - 61.3) / ax) ** 2 + ((ys - 47.8) / ay) ** 2 < 1.0
        return inside.reshape(h, sup, w, sup).mean(axis=(1, 3))

    disc = shape(22.0, 22.0)
    f = outline_circle(disc, level=0.5)  # the half-coverage crossing is the true edge
    assert f.rms < 0.08 and abs(f.radius - 22.0) < 0.05, f
    assert abs(f.cx - 61.3) < 0.05 and abs(f.cy - 47.8) < 0.05 and f.axis_ratio > 0.999, f
    px = outline_circle(disc, level=0.5, subpixel=False)  # boundary pixel centres: ±½ px steps
    assert px.rms < 0.35 and abs(px.radius - 21.5) < 0.2, px
    disc[40:44, :] *= 0.4  # a dim grid line across it is not an edge (a notch, at most)
    g = outline_circle(disc, level=0.25)
    assert g.rms < 0.2 and abs(g.radius - 22.25) < 0.2, g
    for ax, ay, ratio in ((23.0, 21.0, 21 / 23), (22.2, 21.8, 21.8 / 22.2)):
        e = outline_circle(shape(ax, ay), level=0.5)
        assert abs(e.axis_ratio - ratio) < 0.005, (e, ratio)
    assert outline_circle(shape(23.0, 21.0), level=0.5).rms > 0.5  # 9 % out of round
    with pytest.raises(ValueError, match="border"):
        outline_circle(shape(80.0, 80.0))


# --------------------------------------------------------------------------------------------
# The scripts, built and rendered through the command line
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def built(blender, tmp_path_factory):
    d = tmp_path_factory.mktemp("sample_scenes")
    jobs = {
        "penrose_terrell": ["--resolution", *PT_RES, "--samples", 8, "--lens", PT_LENS],
        "flythrough": ["--resolution", *FLY_RES, "--samples", 1],
        "vr360": ["--resolution", 64, 32, "--samples", 1],
    }
    out = {}
    for name, args in jobs.items():
        blend = d / f"{name}.blend"
        ok(starbow("python", SCENES / f"{name}.py", "--output", blend, *args))
        out[name] = blend
    out["dir"] = d
    return out


def test_each_script_builds(built):
    for name in ("penrose_terrell", "flythrough", "vr360"):
        head = built[name].read_bytes()[:12]
        assert head.startswith(b"BLENDER") or head.startswith(b"\x28\xb5\x2f\xfd") \
            or head.startswith(b"\x1f\x8b"), (name, head)


@pytest.mark.parametrize("effects, level, local", [
    ("geometry", 0.25, None),
    # The searchlight makes the disc ~4 × brighter on one side than the other: find its edge at
    # a fraction of the *local* brightness (else the dim side's edge is found further in).
    ("all", 0.3, 9),
])
def test_penrose_terrell_outline_is_a_circle(built, effects, level, local):
    out = built["dir"] / f"pt_{effects}.exr"
    p = ok(starbow("render", built["penrose_terrell"], "--output", out, "--effects", effects,
                   "--face-size", PT_FACE))
    assert "β = (0.9000, 0.0000, 0.0000)" in p.stderr
    img = read_rgb(out)
    assert img.shape == (PT_RES[1], PT_RES[0], 3)
    fit = outline_circle(img.max(axis=-1), level=level, local=local)
    cam = CameraModel(width=PT_RES[0], height=PT_RES[1], lens=PT_LENS, rotation=LOOK_Y)
    pcx, pcy, pr, _ = fit_points(*predicted_outline(cam, hero_centre(), PT["RADIUS"],
                                                    [BETA, 0.0, 0.0]))
    print(f"{effects}: fit {fit}; predicted centre ({pcx:.2f}, {pcy:.2f}), r {pr:.2f}")
    assert fit.rms <= 0.5 and fit.max <= 1.0 and fit.axis_ratio > 0.985, fit
    # ... and it is the circle the optics predicts (the 25 % level sits just outside the edge).
    assert math.hypot(fit.cx - pcx, fit.cy - pcy) < 1.0, (fit, pcx, pcy)
    assert -0.5 < fit.radius - pr < 1.5, (fit.radius, pr)


FLY_PROBE = textwrap.dedent("""
    import json, sys
    import bpy
    from bpy_extras import anim_utils
    from starbow.addon.blender import frame, moving, pipeline
    from starbow.addon.blender.props import evaluate_velocity

    blend, out_dir = sys.argv[1], sys.argv[2]
    bpy.ops.wm.open_mainfile(filepath=blend)
    sc = bpy.context.scene
    cam = sc.camera
    ad = cam.animation_data
    bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
    fc = bag.fcurves.find("starbow.speed")
    keys = [(k.co[0], k.co[1], k.interpolation, k.handle_left_type, k.handle_right_type)
            for k in fc.keyframe_points]
    rows = []
    for f in range(sc.frame_start, sc.frame_end + 1):
        sc.frame_set(f)
        cam.starbow.velocity_mode = "VIEW"
        v = evaluate_velocity(sc, cam, f)
        cam.starbow.velocity_mode = "MOTION"
        m = evaluate_velocity(sc, cam, f)
        cam.starbow.velocity_mode = "VIEW"
        rows.append(dict(frame=f, beta=list(v.beta), speed=v.speed, limited=v.limited,
                         motion=m.speed, y=cam.matrix_world.translation.y))
    ship = sc.objects["Ship"]
    movers = {}
    for f in (1, 13, 42, 73):
        found, lines = moving.moving_objects(sc, sc.view_layers[0], f)
        movers[f] = dict(movers=[(m.name, list(m.beta)) for m in found], warnings=lines,
                         y=ship.matrix_world.translation.y, cam_y=cam.matrix_world.translation.y)
    renders = {}
    for on in (False, True):
        path = f"{out_dir}/overlay_{int(on)}.png"
        pipeline.render_frame(sc, sc.frame_end, path,
                              pipeline.FrameSettings(face_size=32, overlay=on))
        renders[on] = path
    info = dict(fps=sc.render.fps / sc.render.fps_base, start=sc.frame_start, end=sc.frame_end,
                mode=cam.starbow.velocity_mode, overlay=cam.starbow.show_overlay,
                light_speed=cam.starbow.light_speed, keys=keys, rows=rows, movers=movers,
                ship_mode=ship.starbow.velocity_mode,
                font=sc.render.stamp_font_size, text=frame.overlay_text(
                    sc, sc.frame_end, evaluate_velocity(sc, cam, sc.frame_end)))
    json.dump(info, open(f"{out_dir}/probe.json", "w"))
""")


@pytest.fixture(scope="module")
def fly_probe(built):
    d = built["dir"]
    script = d / "fly_probe.py"
    script.write_text(FLY_PROBE, encoding="utf-8")
    ok(starbow("python", script, built["flythrough"], d))
    return json.loads((d / "probe.json").read_text(encoding="utf-8")), d


def test_flythrough_beta_follows_the_keys(fly_probe):
    info, _ = fly_probe
    assert info["mode"] == "VIEW" and info["overlay"] is True
    assert (info["start"], info["end"], info["fps"]) == (1, FLY["FRAME_END"], 24.0) == (1, 73, 24)
    (f0, b0, *t0), (f1, b1, *t1) = info["keys"]
    assert (f0, b0, f1) == (1.0, 0.0, 73.0) and abs(b1 - 0.99) < 1e-6
    assert t0 == t1 == ["BEZIER", "AUTO_CLAMPED", "AUTO_CLAMPED"]
    rows = info["rows"]
    speed = np.array([r["speed"] for r in rows])
    t = (np.array([r["frame"] for r in rows]) - 1) / 72.0
    # Two flat-handled Bézier keys: the ease 0.99 (3t² − 2t³), which cannot overshoot.
    assert np.allclose(speed, 0.99 * (3 * t ** 2 - 2 * t ** 3), atol=2e-4), speed
    assert speed[0] == 0.0 and abs(speed[-1] - 0.99) < 1e-6
    assert np.all(np.diff(speed) >= 0) and speed.max() < 0.99 + 1e-6 < 1.0
    assert not any(r["limited"] for r in rows)
    for r in rows:  # along the view, +Y
        assert abs(r["beta"][0]) < 1e-6 and abs(r["beta"][2]) < 1e-6 and r["beta"][1] >= 0
    # The camera moves on every frame (its own capture each time), in step with β:
    y = np.array([r["y"] for r in rows])
    assert np.all(np.diff(y[1:]) > 0) and 20 < y[-1] - y[0] < 30
    motion = np.array([r["motion"] for r in rows])
    assert np.abs(motion[1:] - speed[1:]).max() < 2e-3, np.abs(motion - speed).max()


def test_flythrough_ship_overtakes_at_its_keyed_speed(fly_probe):
    """The passing ship: ``MOTION`` mode, so its β is its keyed motion over the camera's speed of
    light, 0.6 along the tunnel on every frame; it starts behind the camera and is ahead of it
    from frame 13 on, and the camera (reaching β = 0.6 at frame 42) gains on it at the end."""
    info, _ = fly_probe
    assert info["ship_mode"] == "MOTION"
    for f, m in info["movers"].items():
        assert m["warnings"] == [], (f, m)
        ((name, beta),) = m["movers"]
        assert name == "Ship" and beta == pytest.approx([0.0, FLY["SHIP_BETA"], 0.0], abs=1e-4)
    gap = {int(f): m["y"] - m["cam_y"] for f, m in info["movers"].items()}
    assert gap[1] < 0 < gap[13] and 0 < gap[73] < gap[42]


def test_flythrough_overlay_prints_on_the_top_band(fly_probe):
    info, d = fly_probe
    assert info["text"].startswith("β = 0.9900   γ = 7.089   t = 3.00 s")
    off, on = read_png(d / "overlay_0.png"), read_png(d / "overlay_1.png")
    assert off.shape == on.shape == (FLY_RES[1], FLY_RES[0], 3)
    changed = np.abs(on - off).max(axis=-1) > 0.05
    band = FLY_RES[1] // 4  # one line of 8 px text (180 / 28 → the 8 px minimum) and its band
    rows = np.nonzero(changed.any(axis=1))[0]
    assert changed[:band].sum() > 300, changed.sum()  # the text and its black band
    assert rows.max() < band, rows.max()  # and nothing else moved
    assert np.abs(on[band:] - off[band:]).max() < 1e-6
    assert info["font"] == 12  # the stamp settings are put back after the frame


def test_flythrough_renders_as_an_animation(built):
    out = built["dir"] / "fly" / "frame_####.png"
    p = ok(starbow("render", built["flythrough"], "--frames", "72-73", "--output", out,
                   "--face-size", 32))
    for f in (72, 73):
        assert (built["dir"] / "fly" / f"frame_{f:04d}.png").is_file()
    assert "0.9900" in p.stderr and "γ = 7.0888" in p.stderr


def test_vr360_renders_an_equirectangular_frame(built):
    out = built["dir"] / "vr.png"
    p = ok(starbow("render", built["vr360"], "--output", out, "--face-size", 32))
    assert "β = (0.0000, 0.9000, 0.0000)" in p.stderr
    img = read_png(out)
    assert img.shape == (32, 64, 3)
    # The direction of motion (the image centre: the far end, blueshifted) is bright.
    assert img[12:20, 28:36].mean() > img.mean()


# --------------------------------------------------------------------------------------------
# Terrell: objects that move, against their exact image
# --------------------------------------------------------------------------------------------

TR_RES = (240, 135)
TR_JOB = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, sys.argv[2])
    import terrell
    from starbow.addon.blender import pipeline

    out, w, h = sys.argv[1], int(sys.argv[3]), int(sys.argv[4])
    sc = terrell.build(f"{out}/terrell.blend", resolution=(w, h), samples=2)
    sc.cycles.filter_width = 0.01  # every pixel its centre ray
    cam = sc.camera
    panels = {}
    for frame, _, _ in terrell.PANELS:
        path = f"{out}/panel_{frame}.exr"
        r = pipeline.render_frame(sc, frame, path, pipeline.FrameSettings(
            method="direct", effects="all", exposure=0.0))
        sc.frame_set(frame)
        state = {ob.name: {"location": list(ob.matrix_world.translation),
                           "rotation": [list(row) for row in ob.matrix_world.to_3x3()],
                           "velocity": list(ob.starbow.velocity)}
                 for ob in sc.objects if ob.type == "MESH"}
        panels[frame] = {"path": path, "beta": list(r.beta), "state": state,
                         "camera": [list(row) for row in cam.matrix_world.to_3x3()],
                         "location": list(cam.matrix_world.translation),
                         "warnings": list(r.warnings)}
    me = sc.objects[terrell.SPHERE].data
    uvs = me.uv_layers.active.data
    samples = [(list(me.vertices[loop.vertex_index].co), list(uvs[i].uv))
               for i, loop in enumerate(me.loops)][::5]
    json.dump({"panels": panels, "sphere_uv": samples, "lens": cam.data.lens},
              open(f"{out}/info.json", "w"))
""")
SPHERES = (TR["SPHERE"], TR["RECEDING"])


@pytest.fixture(scope="module")
def terrell_renders(blender, tmp_path_factory):
    d = tmp_path_factory.mktemp("terrell")
    script = d / "terrell_job.py"
    script.write_text(TR_JOB, encoding="utf-8")
    ok(starbow("python", script, d, SCENES, *TR_RES))
    info = json.loads((d / "info.json").read_text(encoding="utf-8"))
    return {int(f): p for f, p in info["panels"].items()}, info


def terrell_reference(panel, lens):
    """The exact image of the panel's cube, spheres and lamps, per pixel centre: which object
    (0 cube, 1 abeam sphere, 2 receding sphere, 3 lamps, −1 none), the cube's face and checker
    cell, each sphere's hit point in its own axes, and the total Doppler factor D_obs·D_e."""
    w, h = TR_RES
    d_obs = ms.perspective_directions(w, h, np.array(panel["camera"]), 36.0, lens)[..., 0, :]
    d, d_obs_factor = ms.boost_direction(d_obs, panel["beta"])
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    x_c = np.broadcast_to(np.asarray(panel["location"]), d.shape)
    st = panel["state"]
    cube = st[TR["CUBE"]]
    rot = np.array(cube["rotation"])
    s_cube, face, local = mc.box_first_hit(x_c, d, cube["location"], TR["CUBE_HALF"],
                                           cube["velocity"], rot)
    depth = [s_cube]
    hits = {}
    for name in SPHERES:
        sp = st[name]
        s = ms.first_hit(x_c, d, sp["location"], TR["SPHERE_RADIUS"], sp["velocity"])
        depth.append(s)
        p, q = mc.to_rest_affine(x_c, d, sp["location"], sp["velocity"],
                                 np.array(sp["rotation"]))
        hits[name] = p + np.nan_to_num(s)[..., None] * q
    lamps = np.full(d.shape[:-1], np.nan)
    for k in range(TR["LAMP_COUNT"]):  # at rest
        x = TR["LAMP_X0"] + k * TR["LAMP_STEP"]
        s, _, _ = mc.box_first_hit(x_c, d, (x, TR["LAMP_Y"], TR["LAMP_Z"]),
                                   TR["LAMP_SIZE"] / 2, (0.0, 0.0, 0.0))
        lamps = np.fmin(lamps, s)
    depth.append(lamps)
    depth = np.stack(depth, -1)
    hit = np.isfinite(depth)
    obj = np.where(hit.any(-1), np.argmin(np.where(hit, depth, np.inf), -1), -1)
    d_e = np.ones(obj.shape)
    for k, name in enumerate((TR["CUBE"], *SPHERES)):
        d_e = np.where(obj == k, mc.emitter_doppler(d, st[name]["velocity"]), d_e)
    i, j = mc.checker_cells(face, local, TR["CUBE_HALF"], TR["CELLS"])
    on_cube = obj == 0
    return {"obj": obj, "face": np.where(on_cube, face, -1),
            "cell": (np.where(on_cube, i, -1), np.where(on_cube, j, -1)),
            "parity": np.where(on_cube, (i + j) % 2, -1), "sphere": hits,
            "D": d_obs_factor * d_e}


def interior(mask):
    """``mask`` without its border pixels (those with a 4-neighbour outside it)."""
    p = np.pad(mask, 1)
    return mask & p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]


_T_GRID = np.geomspace(1000.0, 40000.0, 6000)
_UV_GRID = uv(planck_xyz(_T_GRID))


def planck_temperature(xyz):
    """The temperature of the Planck spectrum nearest the colour ``xyz`` in u'v' (0.07 % steps)."""
    return float(_T_GRID[np.argmin(np.linalg.norm(_UV_GRID - uv(np.asarray(xyz, float)),
                                                  axis=-1))])


@pytest.fixture(scope="module")
def terrell_refs(terrell_renders):
    panels, info = terrell_renders
    return {f: terrell_reference(p, info["lens"]) for f, p in panels.items()}


def test_terrell_places_each_object_where_its_light_left_it(terrell_renders):
    """The contract: an object's location at a frame is its state at that frame's time.  With the
    camera at rest, the light its origin sends now from ``seen`` left it ``τ = |seen|`` ago,
    so it is ``τ β`` further on; riding along, it is at its rest-frame offset contracted by 1/γ."""
    panels, _ = terrell_renders
    seen = {TR["CUBE"]: TR["CUBE_SEEN"], TR["SPHERE"]: TR["SPHERE_SEEN"],
            TR["RECEDING"]: TR["RECEDING_SEEN"]}
    assert [(f, b, c) for f, b, c in TR["PANELS"]] == [(1, 0.0, 0.0), (2, 0.5, 0.0),
                                                      (3, 0.9, 0.0), (4, 0.9, 0.9)]
    for frame, beta, cam_beta in TR["PANELS"]:
        p = panels[frame]
        assert p["location"] == [0.0, 0.0, 0.0]
        assert p["beta"] == pytest.approx([cam_beta, 0.0, 0.0], abs=1e-6)
        assert not p["warnings"], p["warnings"]
        for name, where in seen.items():
            st = p["state"][name]
            assert st["velocity"] == pytest.approx([beta, 0.0, 0.0], abs=1e-6)
            loc, s = np.array(st["location"]), np.array(where)
            if cam_beta:
                g = 1 / math.sqrt(1 - beta * beta)
                assert loc == pytest.approx([s[0] / g, s[1], s[2]], abs=1e-5), name
            else:  # |loc − β τ| = τ at τ = |seen|: the light-cone condition
                tau = np.linalg.norm(s)
                assert loc - np.array([beta * tau, 0, 0]) == pytest.approx(s, abs=1e-5), name


def test_terrell_images_match_the_exact_ones(terrell_renders, terrell_refs):
    """Every pixel centre shows the object the exact image shows there (but for a few on the
    outlines: flat faces, within ¼ px of the curved image), and on the cube the checker cell
    of the exact image: hot (12 000 K) or cool (5 000 K) as the colour says."""
    panels, _ = terrell_renders
    for frame, p in panels.items():
        img = read_rgb(p["path"])
        ref = terrell_refs[frame]
        obj = ref["obj"]
        lit = rgb_to_xyz(img)[..., 1] > 1e-6  # a black world: nothing else emits
        moving = (obj >= 0) & (obj <= 2)
        seen = lit & (obj != 3)  # the lamps may be too dim to see (riding along)
        wrong = int((seen != moving).sum())
        perimeter = int((moving & ~interior(moving)).sum())
        assert wrong <= 0.05 * perimeter, (frame, wrong, perimeter)
        cube = interior(obj == 0)
        u_img = uv(rgb_to_xyz(img[cube]))
        dist = [np.linalg.norm(u_img - uv(planck_xyz(t / ref["D"][cube])), axis=-1)
                for t in (TR["CUBE_HOT"], TR["CUBE_COOL"])]
        hot = dist[0] < dist[1]
        agree = hot == (ref["parity"][cube] == 0)
        assert agree.mean() > 0.97, (frame, agree.mean())
        assert np.median(np.minimum(*dist)) < 1e-3, frame


def test_terrell_cube_shows_its_trailing_face_at_0_9(terrell_renders, terrell_refs):
    """At rest the camera sees the cube's front (−Y) and, by perspective, its right side (+X);
    at β = 0.5 only its front; at β = 0.9 its trailing face (−X), which faces away from the
    camera, fills about half of its image: and the render shows that face's checker there."""
    panels, _ = terrell_renders
    faces = {f: np.bincount(r["face"][r["face"] >= 0], minlength=6)
             for f, r in terrell_refs.items()}
    assert faces[1][0] == 0 and faces[1][1] > 0.1 * faces[1][2]
    assert faces[2][0] == faces[2][1] == 0
    assert faces[3][0] > 0.4 * faces[3].sum() and faces[3][1] == 0
    ref = terrell_refs[3]
    img = read_rgb(panels[3]["path"])
    trailing = interior(ref["face"] == 0)
    y = rgb_to_xyz(img)[..., 1]
    assert trailing.sum() > 200 and (y[trailing] > 1e-6).all()
    u_img = uv(rgb_to_xyz(img[trailing]))
    dist = [np.linalg.norm(u_img - uv(planck_xyz(t / ref["D"][trailing])), axis=-1)
            for t in (TR["CUBE_HOT"], TR["CUBE_COOL"])]
    parity = ref["parity"][trailing]
    assert ((dist[0] < dist[1]) == (parity == 0)).mean() > 0.97
    assert (parity == 0).sum() > 50 and (parity == 1).sum() > 50  # both cells of its checker


def test_terrell_face_centres_are_planck_of_t_over_d(terrell_renders, terrell_refs):
    """The hot centre cell of each face the camera sees: the colour of Planck(12 000 K / D) with
    D = D_obs·D_e of the exact image there (to 0.5 %); at β = 0.9 the trailing face is seen
    at 9 460 K, the front at 7 200 K; riding along, at rest, 12 000 K."""
    panels, _ = terrell_renders
    seen = {}
    for frame, p in panels.items():
        img = read_rgb(p["path"])
        ref = terrell_refs[frame]
        i, j = ref["cell"]
        for face in np.unique(ref["face"][ref["face"] >= 0]):
            sel = interior((ref["face"] == face) & (i == 1) & (j == 1))
            if sel.sum() < 10:
                continue
            t = planck_temperature(rgb_to_xyz(img[sel]).mean(axis=0))
            want = TR["CUBE_HOT"] / float(np.median(ref["D"][sel]))
            assert abs(t / want - 1) < 0.005, (frame, int(face), t, want)
            seen[frame, int(face)] = t
    assert {(1, 1), (1, 2), (2, 2), (3, 0), (3, 2), (4, 2)} <= set(seen), sorted(seen)
    assert seen[2, 2] > 12500 and 9000 < seen[3, 0] < 10000 and 6900 < seen[3, 2] < 7500
    assert abs(seen[4, 2] / 12000 - 1) < 0.005


def _sphere_uv_convention(info):
    """``(sign, u0)`` with the sphere's u = sign·longitude/2π + u0 (mod 1), from its mesh."""
    co = np.array([c for c, _ in info["sphere_uv"]])
    u = np.array([t[0] for _, t in info["sphere_uv"]])
    lon = np.arctan2(co[:, 1], co[:, 0])
    keep = np.abs(co[:, 2]) < 0.95 * TR["SPHERE_RADIUS"]
    for sign in (1.0, -1.0):
        z = np.exp(2j * np.pi * (u[keep] - sign * lon[keep] / (2 * math.pi)))
        if abs(z.mean()) > 0.999:  # the same offset everywhere (the seam's loops included)
            return sign, float(np.angle(z.mean()) / (2 * math.pi))
    raise AssertionError("the sphere's u is not its longitude")


def grid_lines(local, hit, convention):
    """Where the exact image puts the grid's lines (``penrose_terrell.grid_material``: 12
    meridians, 6 parallels, 0.07 of a cell each side)."""
    sign, u0 = convention
    n = local / np.maximum(np.linalg.norm(local, axis=-1, keepdims=True), 1e-12)
    u = sign * np.arctan2(n[..., 1], n[..., 0]) / (2 * math.pi) + u0
    v = np.arccos(np.clip(n[..., 2], -1.0, 1.0)) / math.pi

    def on(c, k):
        return np.abs((c * k + 0.5) % 1.0 - 0.5) < 0.07

    return hit & (on(u, 12) | on(v, 6))


def test_terrell_abeam_sphere_stays_round_turns_and_shows_the_transverse_shift(
        terrell_renders, terrell_refs):
    """The sphere straight ahead: its outline is a circle at every speed, the circle of the exact
    image (the same as at rest, to a fraction of a pixel), while its grid shows it turned: the
    render's grid lines are where the exact image of the moving sphere has them, not where the
    sphere at rest has them.  Its light leaves at right angles to its motion: T/γ."""
    panels, info = terrell_renders
    convention = _sphere_uv_convention(info)
    fits, lines = {}, {}
    for frame in (1, 2, 3):
        img = read_rgb(panels[frame]["path"])
        y = rgb_to_xyz(img)[..., 1]
        fit = outline_circle(y, level=0.3, local=9)
        ref = terrell_refs[frame]
        mine = ref["obj"] == 1
        rfit = outline_circle(mine.astype(float), level=0.5, subpixel=False)
        assert fit.rms < 0.4 and fit.axis_ratio > 0.99, (frame, fit)
        assert math.hypot(fit.cx - rfit.cx, fit.cy - rfit.cy) < 0.4, (frame, fit, rfit)
        assert abs(fit.radius - rfit.radius) < 0.6, (frame, fit, rfit)
        fits[frame] = fit
        inside = interior(mine)
        rel = y / np.maximum(local_max(y, 5), 1e-12)
        lines[frame] = (inside, inside & (rel < 0.7),
                        grid_lines(ref["sphere"][TR["SPHERE"]], mine, convention))
        # the centre column's colour: light leaving at right angles to the motion, D = γ
        g = 1 / math.sqrt(1 - TR["PANELS"][frame - 1][1] ** 2)
        h, w = y.shape
        column = np.zeros_like(inside)
        column[:, w // 2 - 1:w // 2 + 1] = True
        near_line = ~interior(~lines[frame][2])
        sel = column & interior(inside) & ~near_line
        assert sel.sum() >= 10, sel.sum()
        t = planck_temperature(rgb_to_xyz(img[sel]).mean(axis=0))
        assert abs(t / (TR["SPHERE_T"] / g) - 1) < 0.005, (frame, t, TR["SPHERE_T"] / g)
    assert abs(fits[3].radius - fits[1].radius) < 0.5
    inside, got, moving = lines[3]
    _, _, resting = lines[1]
    agree = (got == moving)[inside].mean()
    agree_rest = (got == resting)[inside].mean()
    # measured (5.3.1): 99 % where the turned sphere has its lines, 66 % for the sphere at rest
    assert agree > 0.95 and agree > agree_rest + 0.2, (agree, agree_rest)
    inside, got, moving = lines[1]
    assert (got == moving)[inside].mean() > 0.95


def test_terrell_riding_along_looks_as_at_rest(terrell_renders, terrell_refs):
    """Frame 4: the camera moves with the objects.  Their image is that of frame 1, colours and
    brightness included (D_obs·D_e = 1), while the lamps at rest in the world are not."""
    panels, _ = terrell_renders
    a, d = read_rgb(panels[1]["path"]), read_rgb(panels[4]["path"])
    obj = terrell_refs[1]["obj"]
    assert np.array_equal(obj[(obj >= 0) & (obj <= 2)], terrell_refs[4]["obj"][(obj >= 0)
                                                                              & (obj <= 2)])
    objects = interior((obj >= 0) & (obj <= 2))
    rel = np.abs(d[objects] - a[objects]).max(-1) / a[objects].max(-1)
    assert np.quantile(rel, 0.99) < 1e-3, np.quantile(rel, [0.5, 0.99, 1.0])  # 7.6e-5
    ref4 = terrell_refs[4]
    lamps1, lamps4 = obj == 3, ref4["obj"] == 3
    assert lamps1.sum() > 100 and lamps4.sum() > 100
    assert (lamps1 != lamps4).sum() > 0.5 * lamps1.sum()  # moved: crowded toward the motion
    assert ref4["D"][lamps4].max() > 2.0 > 1.1 > ref4["D"][lamps4].min()
