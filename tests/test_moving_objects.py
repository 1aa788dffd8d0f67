"""Objects that move, rendered through Blender, against the analytic reference.

A blackbody sphere passes a camera; the reference (``tests/support/moving_sphere.py``) finds,
per sub-pixel ray, where the ray meets the retarded, contracted sphere and the total Doppler
factor of the light there, with nothing of Starbow's own physics.  Each case places the sphere
so that its light now reaching the camera left it straight ahead, 6 units away (its centre
"now" is 6 β_e further on), so the image is centred while the object is far from there.
"""

import json
import math

import bpy
import numpy as np
import pytest

import support  # noqa: F401  (puts sample_scenes/ on sys.path, also run as a script)
import scene_kit  # noqa: E402  (sample_scenes/scene_kit.py)
from starbow.addon.blender import moving, pipeline  # noqa: E402
from starbow.addon.core import moving as physics  # noqa: E402
from starbow.addon.core.errors import StarbowError  # noqa: E402
from support import moving_sphere as ms  # noqa: E402
from support.images import read_rgb  # noqa: E402
from support.references import planck_xyz, rgb_to_xyz, uv  # noqa: E402
from support.moving_scenes import (DIST, H, LENS, R, SENSOR, T, W,  # noqa: E402,F401
                                   camera_rotation_matrix, render, sphere_scene)
from support.run import eevee_job, jobs_main  # noqa: E402

#: ``obj.starbow`` exists while these tests run (and not after): ``tests/conftest.py``.
pytestmark = pytest.mark.usefixtures("starbow_registered")


def reference(cam, centre, beta_e, beta_obs, contraction=True, delay=True):
    dirs = ms.perspective_directions(W, H, camera_rotation_matrix(cam), SENSOR, LENS,
                                     supersample=1)
    b = np.asarray(beta_e, float)
    c = np.asarray(centre, float)
    if not delay:  # where the sphere is "now", as if light were instantaneous
        b_shape = b if contraction else np.zeros(3)
        return _static_image(dirs, c, b_shape, beta_obs, b)
    if not contraction:
        return _uncontracted(dirs, c, b, beta_obs)
    return ms.sphere_image(dirs, (0, 0, 0), c, R, b, beta_obs)


def _static_image(dirs, centre, shape_beta, beta_obs, beta_e):
    # the sphere frozen at its frame-time position (contracted by shape_beta), with the light
    # shifted as if it came from there
    d_rest, d_obs = ms.boost_direction(dirs, beta_obs)
    d_rest /= np.linalg.norm(d_rest, axis=-1, keepdims=True)
    s = ms.first_hit(np.zeros_like(d_rest), d_rest, centre, R, np.zeros(3)) if not any(
        shape_beta) else _frozen_hit(d_rest, centre, shape_beta)
    hit = np.isfinite(s)
    total = d_obs * ms.gamma(beta_e) * (1 + d_rest @ beta_e)
    cover = hit.mean(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        lm = np.where(hit, np.log(total), 0).sum(-1) / hit.sum(-1)
    return cover, np.where(cover > 0, np.exp(lm), np.nan)


def _frozen_hit(d, centre, beta):
    g = ms.gamma(beta)
    u = np.asarray(beta) / np.linalg.norm(beta)
    p = -np.asarray(centre)
    k = g * g - 1
    a2 = (d * d).sum(-1) + k * (d @ u) ** 2
    a1 = 2 * ((d @ p) + k * (p @ u) * (d @ u))
    a0 = p @ p + k * (p @ u) ** 2 - R * R
    disc = a1 * a1 - 4 * a2 * a0
    s = (-a1 - np.sqrt(np.where(disc >= 0, disc, 0))) / (2 * a2)
    return np.where((disc >= 0) & (s > 0), s, np.nan)


def _uncontracted(dirs, centre, beta_e, beta_obs):
    # retarded but with the rest shape: a sphere of radius R moving rigidly in S
    d_rest, d_obs = ms.boost_direction(dirs, beta_obs)
    d_rest /= np.linalg.norm(d_rest, axis=-1, keepdims=True)
    p, q = -centre, d_rest + beta_e
    a2 = (q * q).sum(-1)
    a1 = 2 * (q @ p)
    a0 = p @ p - R * R
    disc = a1 * a1 - 4 * a2 * a0
    s = (-a1 - np.sqrt(np.where(disc >= 0, disc, 0))) / (2 * a2)
    hit = (disc >= 0) & (s > 0)
    total = d_obs * ms.gamma(beta_e) * (1 + d_rest @ beta_e)
    cover = hit.mean(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        lm = np.where(hit, np.log(total), 0).sum(-1) / hit.sum(-1)
    return cover, np.where(cover > 0, np.exp(lm), np.nan)


def expected_xyz(doppler, y_rest):
    """XYZ of the sphere's light at total Doppler factor D: Planck(T/D), its rest luminance
    ``y_rest`` scaled by Y(T/D)/Y(T) (the searchlight law, brightness included)."""
    ref = planck_xyz(T / doppler)
    return ref * (y_rest / planck_xyz(T)[1])


def seen_mask(img, cover, doppler, y_rest):
    """Pixels the render shows covered: brighter than half of what a covered pixel has at the
    reference's D there (elsewhere: than half of the median covered pixel)."""
    y = rgb_to_xyz(img)[..., 1]
    y_full = expected_xyz(np.nan_to_num(doppler, nan=1.0), y_rest)[..., 1]
    y_full = np.where(cover > 0, y_full, np.median(y_full[cover > 0]))
    return y > 0.5 * y_full


def coverage_estimate(img, cover, doppler, y_rest):
    """The render's coverage of each pixel: its luminance over a covered pixel's at the
    reference's D there (outside the reference: at the median covered D), clipped to [0, 1]."""
    y = rgb_to_xyz(img)[..., 1]
    y_full = expected_xyz(np.nan_to_num(doppler, nan=1.0), y_rest)[..., 1]
    y_full = np.where(cover > 0, y_full, np.median(y_full[cover > 0]))
    return np.clip(y / y_full, 0.0, 1.0)


def centroid(w):
    rows, cols = np.indices(w.shape)
    return np.array([(rows * w).sum(), (cols * w).sum()]) / w.sum()


def outline(cover):
    """Pixels of the reference's outline (covered, with an uncovered 4-neighbour)."""
    c = np.pad(cover > 0.5, 1)
    inner = c[1:-1, 1:-1]
    return inner & ~(c[:-2, 1:-1] & c[2:, 1:-1] & c[1:-1, :-2] & c[1:-1, 2:])


@pytest.fixture(scope="module")
def rest_luminance(tmp_path_factory):
    """The sphere's luminance at rest (no motion at all), from the ordinary render."""
    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0))
    img, _ = render(sc, tmp_path_factory.mktemp("rest"), "rest", "direct")
    y = rgb_to_xyz(img)[..., 1]
    return float(np.median(y[y > 0.5 * y.max()]))


CASES = {  # name: (beta_e, beta_obs)
    "abeam 0.5": ((0.0, 0.5, 0.0), (0.0, 0.0, 0.0)),
    "abeam 0.9": ((0.0, 0.9, 0.0), (0.0, 0.0, 0.0)),
    "approaching obliquely 0.7": ((-0.6, 0.35, 0.1), (0.0, 0.0, 0.0)),
    "camera moving too": ((0.0, 0.8, 0.0), (0.5, 0.0, 0.0)),
}


def check_sphere(case, method, img, cam, centre, y_rest, geometry=None):
    """The outline and colours of a rendered moving sphere against the reference; returns the
    figures (pixels off the outline, on it, median Δu'v', median luminance error).

    ``geometry``: for a radiance-map method, the same frame rendered with the effects
    *Geometry* (no colour change: every covered pixel has the rest luminance), whose outline
    is measured by coverage."""
    beta_e, beta_obs = CASES[case]
    cover, dop = reference(cam, centre, beta_e, beta_obs)
    area = cover.sum()
    assert area > 150  # the sphere is well inside the view
    seen = seen_mask(img, cover, dop, y_rest)
    wrong = int((seen != (cover > 0.5)).sum())
    perimeter = int(outline(cover).sum())
    if method == "direct":
        # every pixel centre ray is the reference's (the mesh's facets may flip one or two)
        assert wrong <= 2, f"{case}: {wrong} pixels off the outline ({perimeter} on it)"
    else:
        # a radiance map resamples, which softens the outline by about a pixel: its
        # coverage (the geometry render's luminance over the rest luminance) keeps the area
        # and the centre
        est = np.clip(rgb_to_xyz(geometry)[..., 1] / y_rest, 0.0, 1.0)
        area_err = abs(est.sum() / area - 1)
        shift = np.hypot(*(centroid(est) - centroid(cover)))
        assert area_err < 0.04, f"{case}: area off by {area_err:.3f}"
        assert shift < 0.25, f"{case}: centre off by {shift:.2f} px"
        assert wrong <= 0.5 * perimeter, f"{case}: {wrong} pixels off ({perimeter} on it)"
    # colour of the covered pixels: Planck(T / (D_obs D_e)), one exposure
    full = cover == 1.0
    xyz = rgb_to_xyz(img[full])
    ref = expected_xyz(dop[full], y_rest)
    duv = float(np.nanmedian(np.linalg.norm(uv(xyz) - uv(ref), axis=-1)))
    dy = float(np.median(np.abs(xyz[..., 1] / ref[..., 1] - 1)))
    assert duv < 1e-3, f"{case}: median Δu'v' {duv:.4f}"
    assert dy < 0.01, f"{case}: median luminance error {dy:.3f}"
    # each part of the geometry is needed: the render is far from the image without the
    # contraction and from the one without the light's travel time
    for part in ({"contraction": False}, {"delay": False}):
        c2, _ = reference(cam, centre, beta_e, beta_obs, **part)
        off = int((seen != (c2 > 0.5)).sum())
        assert off > 2 * wrong + 20, f"{case}: the render is {off} px from {part}"
    return dict(wrong=wrong, perimeter=perimeter, duv=duv, dy=dy)


@pytest.mark.parametrize("method", ["direct", "cubemap"])
@pytest.mark.parametrize("case", list(CASES))
def test_a_moving_sphere_matches_the_analytic_reference(case, method, tmp_path,
                                                        rest_luminance):
    beta_e, beta_obs = CASES[case]
    sc, cam, ob, centre = sphere_scene(beta_e)
    img, result = render(sc, tmp_path, "ball", method, beta_obs)
    geometry = None
    if method != "direct":  # from the same (cached) map
        geometry, again = render(sc, tmp_path, "ball_geometry", method, beta_obs, "geometry")
        assert again.cache_hit
    check_sphere(case, method, img, cam, centre, rest_luminance, geometry)


@pytest.mark.parametrize("case", ["abeam 0.9", "camera moving too"])
def test_the_adaptive_capture_shows_moving_objects(case, tmp_path, rest_luminance):
    beta_e, beta_obs = CASES[case]
    sc, cam, ob, centre = sphere_scene(beta_e)
    img, result = render(sc, tmp_path, "ball", "adaptive", beta_obs)
    geometry, again = render(sc, tmp_path, "ball_geometry", "adaptive", beta_obs, "geometry")
    assert again.cache_hit
    check_sphere(case, "adaptive", img, cam, centre, rest_luminance, geometry)


def _eevee_job(out_dir):
    """Subprocess body: the sphere with Eevee (full capture), two cases; figures or failures
    into ``out.json``."""
    from pathlib import Path  # only the subprocess writes files by path here

    from starbow.addon import registration

    registration.register()
    out = Path(out_dir)
    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0), engine="BLENDER_EEVEE")
    img, _ = render(sc, out, "rest", "cubemap")
    y = rgb_to_xyz(img)[..., 1]
    y_rest = float(np.median(y[y > 0.5 * y.max()]))
    report = {}
    for case in ("abeam 0.9", "approaching obliquely 0.7"):
        beta_e, beta_obs = CASES[case]
        sc, cam, ob, centre = sphere_scene(beta_e, engine="BLENDER_EEVEE")
        img, _ = render(sc, out, case.replace(" ", "_"), "cubemap", beta_obs)
        geometry, _ = render(sc, out, case.replace(" ", "_") + "_geometry", "cubemap",
                             beta_obs, "geometry")
        try:
            report[case] = check_sphere(case, "cubemap", img, cam, centre, y_rest, geometry)
        except AssertionError as exc:
            report[case] = {"failure": str(exc)}
    (out / "out.json").write_text(json.dumps(report))


@pytest.mark.eevee
def test_eevee_shows_moving_objects(tmp_path):
    eevee_job(__file__, "eevee", tmp_path)
    report = json.loads((tmp_path / "out.json").read_text())
    failures = [r["failure"] for r in report.values() if "failure" in r]
    assert not failures, failures
    assert len(report) == 2


def test_the_transverse_shift_and_the_rest_frame_trap(tmp_path, rest_luminance):
    """Seen perpendicular to its motion in S, a 6000 K sphere at β = 0.9 is 6000/γ = 2615 K.

    The trap of a renderer that feeds the Doppler factor the photon's direction in the object's
    rest frame instead of S gives the inverse shift there (6000·γ K = 13 765 K): the render
    is far from that."""
    sc, cam, ob, centre = sphere_scene((0.0, 0.9, 0.0))
    img, _ = render(sc, tmp_path, "ball", "direct")
    g = 1 / math.sqrt(1 - 0.81)
    c = img[H // 2 - 2:H // 2 + 2, W // 2 - 2:W // 2 + 2].reshape(-1, 3).mean(0)
    got = uv(rgb_to_xyz(c))
    right, trap = uv(planck_xyz(T / g)), uv(planck_xyz(T * g))
    assert np.linalg.norm(got - right) < 1.5e-3
    assert np.linalg.norm(got - trap) > 20 * np.linalg.norm(got - right)


def test_at_rest_renders_exactly_as_before(tmp_path):
    """β_e = 0 changes nothing: the render is bit-identical to the same scene without any
    Starbow motion set-up (the property never set)."""
    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0))
    a, ra = render(sc, tmp_path, "a", "direct", (0.3, 0.0, 0.0))
    ob.starbow.velocity = (0.0, 0.0, 0.0)
    assert not moving.moving_objects(sc, sc.view_layers[0])[0]
    b, rb = render(sc, tmp_path, "b", "direct", (0.3, 0.0, 0.0))
    assert np.array_equal(a, b)


def test_a_keyframed_object_velocity_drives_frames(tmp_path):
    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0))
    ob.starbow.velocity = (0.0, 0.0, 0.0)
    ob.keyframe_insert("starbow.velocity", frame=1)
    ob.starbow.velocity = (0.0, 0.8, 0.0)
    ob.keyframe_insert("starbow.velocity", frame=3)
    vl = sc.view_layers[0]
    assert moving.moving_objects(sc, vl, 1)[0] == []
    (m,), warnings = moving.moving_objects(sc, vl, 3)
    assert m.name == "Ball" and m.beta == pytest.approx((0.0, 0.8, 0.0), abs=1e-6)
    assert warnings == []


def test_an_object_faster_than_the_limit_is_one_line(tmp_path):
    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0))
    ob.starbow.velocity = (0.8, 0.8, 0.0)
    with pytest.raises(StarbowError, match=r"^'Ball': \|velocity\| = 1.131 is above the limit"):
        render(sc, tmp_path, "fast", "direct")
    assert not any(tmp_path.glob("fast*"))


def test_the_cache_key_holds_every_objects_velocity():
    from starbow.addon.blender import cache

    sc, cam, ob, centre = sphere_scene((0.0, 0.5, 0.0))
    args = dict(frame=1, face_size=16, margin=1, engine="CYCLES", samples=1, method="cube",
                default_temperature=6504.0)
    k1, text = cache.capture_key(sc, **args)
    assert '"movers": [["Ball"' in text
    assert cache.capture_key(sc, **args)[0] == k1
    ob.starbow.velocity = (0.0, 0.6, 0.0)
    k2, _ = cache.capture_key(sc, **args)
    assert k2 != k1
    # the observer's velocity sets the refinement's pixel angle, with moving objects only
    assert cache.capture_key(sc, **args, beta=(0.0, 0.0, -0.9))[0] != k2
    ob.starbow.velocity = (0.0, 0.0, 0.0)
    k3, text3 = cache.capture_key(sc, **args)
    assert "movers" not in text3
    assert cache.capture_key(sc, **args, beta=(0.0, 0.0, -0.9))[0] == k3


def test_a_scene_with_a_moving_object_is_not_static():
    from starbow.addon.blender import cache

    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0))
    assert cache.scene_is_static(sc)
    ob.starbow.velocity = (0.0, 0.3, 0.0)
    assert not cache.scene_is_static(sc)
    ob.starbow.velocity = (0.0, 0.0, 0.0)
    ob.starbow.velocity_mode = "MOTION"
    assert not cache.scene_is_static(sc)


if __name__ == "__main__":
    jobs_main({"eevee": _eevee_job})


def _motion_capture(sc, pixel_angle=1e-3):
    from starbow.addon.blender import scene_state

    vl = sc.view_layers[0]
    movers, warnings = moving.moving_objects(sc, vl, 1)
    changes = scene_state.Changes()
    mc = moving.MotionCapture(changes, sc, vl, movers, (0.0, 0.0, 0.0), pixel_angle, warnings)
    return mc, changes, warnings


def test_what_cannot_be_moved_is_named():
    sc, cam, ob, centre = sphere_scene((0.0, 0.5, 0.0))
    meta = bpy.data.objects.new("Blob", bpy.data.metaballs.new("Blob"))
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    coll = bpy.data.collections.new("Fleet")
    ship = bpy.data.objects.new("Ship", bpy.data.meshes.new("Ship"))
    coll.objects.link(ship)
    holder = bpy.data.objects.new("Fleet Holder", None)
    holder.instance_type, holder.instance_collection = "COLLECTION", coll
    for o in (meta, lamp, holder):
        sc.collection.objects.link(o)
        o.starbow.velocity = (0.0, 0.3, 0.0)
    mc, changes, warnings = _motion_capture(sc)
    try:
        assert mc.moved == ["Ball"]
        text = " | ".join(warnings)
        assert "'Blob': a meta object takes no geometry modifier" in text
        assert "'Lamp': lights are not moved" in text
        assert "'Fleet Holder': an instancer holds no geometry of its own" in text
        assert all("shown where it is at the frame's time" in w for w in warnings)
    finally:
        changes.restore()
    assert [m.name for m in ob.modifiers] == []


def test_an_instanced_moving_object_is_named():
    sc, cam, ob, centre = sphere_scene((0.0, 0.5, 0.0))
    coll = bpy.data.collections.new("Balls")
    sc.collection.children.link(coll)
    sc.collection.objects.unlink(ob)
    coll.objects.link(ob)
    holder = bpy.data.objects.new("Copy", None)
    holder.instance_type, holder.instance_collection = "COLLECTION", coll
    sc.collection.objects.link(holder)
    mc, changes, warnings = _motion_capture(sc)
    try:
        assert mc.moved == []
        assert any("'Ball': it is instanced" in w for w in warnings), warnings
    finally:
        changes.restore()


def test_text_and_curves_are_moved_and_everything_is_restored():
    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0))
    text = bpy.data.objects.new("Word", bpy.data.curves.new("Word", "FONT"))
    text.data.body = "Hi"
    text.location = (6.0, 3.6, 0.0)
    curve = bpy.data.curves.new("Rail", "CURVE")
    curve.bevel_depth = 0.05
    spline = curve.splines.new("POLY")
    spline.points.add(1)
    spline.points[0].co, spline.points[1].co = (0, 0, 0, 1), (1, 0, 0, 1)
    rail = bpy.data.objects.new("Rail", curve)
    rail.location = (6.0, 3.6, -1.0)
    for o in (text, rail):
        sc.collection.objects.link(o)
        o.starbow.velocity = (0.0, 0.6, 0.0)
    dg = sc.view_layers[0].depsgraph

    def points(o):
        dg.update()
        e = o.evaluated_get(dg)
        m = e.to_mesh()
        pts = np.array([tuple(e.matrix_world @ v.co) for v in m.vertices])
        e.to_mesh_clear()
        return pts

    def box(o):
        pts = points(o)
        return tuple(pts.min(0)), tuple(pts.max(0)), len(pts)

    before = {o.name: box(o) for o in (text, rail)}
    rest = {o.name: points(o) for o in (text, rail)}
    keys = set(text.keys())
    mc, changes, warnings = _motion_capture(sc)
    try:
        assert sorted(mc.moved) == ["Rail", "Word"]
        for o in (text, rail):
            # where the camera sees its vertices (the subdivision only adds points on its
            # faces): the bounding box of the rest vertices, mapped
            seen = physics.seen_positions(rest[o.name], tuple(o.matrix_world.translation),
                                              (0.0, 0.6, 0.0), (0.0, 0.0, 0.0))
            lo, hi, _ = box(o)
            assert np.abs(np.array(lo) - seen.min(0)).max() < 0.02, o.name
            assert np.abs(np.array(hi) - seen.max(0)).max() < 0.02, o.name
            assert np.abs(np.array(lo) - before[o.name][0]).max() > 2.0  # far from "now"
    finally:
        changes.restore()
    assert {o.name: box(o) for o in (text, rail)} == before
    assert set(text.keys()) == keys
    assert not any(n.name.startswith("Starbow Motion") for n in bpy.data.node_groups)


def test_object_motion_takes_beta_from_the_animation():
    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0))
    sc.render.fps, sc.render.fps_base = 24, 1.0
    cam.starbow.light_speed = 48.0  # scene units per second
    ob.starbow.velocity_mode = "MOTION"
    ob.location = (6.0, 0.0, 0.0)
    ob.keyframe_insert("location", frame=1)
    ob.location = (6.0, 24.0, 0.0)  # 24 units in 24 frames: 24 units/s, β = 0.5
    ob.keyframe_insert("location", frame=25)
    for fc in compat_fcurves(ob):
        for k in fc.keyframe_points:
            k.interpolation = "LINEAR"
    (m,), warnings = moving.moving_objects(sc, sc.view_layers[0], 10)
    assert m.beta == pytest.approx((0.0, 0.5, 0.0), abs=1e-6)
    assert warnings == []


def compat_fcurves(ob):
    from bpy_extras import anim_utils

    ad = ob.animation_data
    return anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot).fcurves


def test_the_command_line_refuses_an_object_above_the_limit_in_one_line(tmp_path):
    from support.run import starbow

    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0))
    ob.starbow.velocity = (0.0, 0.9, 0.9)
    blend = tmp_path / "fast.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    out = tmp_path / "out" / "frame.png"
    p = starbow("render", blend, "--output", out, "--method", "direct")
    assert p.returncode == 2, p.stderr
    lines = [line for line in p.stderr.splitlines() if line.strip()]
    assert lines[-1] == ("starbow: error: 'Ball': |velocity| = 1.273 is above the limit 0.9999"), \
        p.stderr
    assert "Traceback" not in p.stderr
    assert not out.exists() and not any(tmp_path.glob("out/*"))


def test_the_compositor_set_up_shows_moving_objects(tmp_path):
    """Set Up Relativistic Compositor's driven tree (the map file's MotionLogD pass) gives the
    frame the command line renders."""
    def f12(scene, path):  # the scene's own compositor, no Starbow Python
        ims = scene.render.image_settings
        ims.media_type, ims.file_format, ims.color_depth = "IMAGE", "OPEN_EXR", "32"
        assert "FINISHED" in bpy.ops.render.render(scene=scene.name)
        bpy.data.images["Render Result"].save_render(filepath=str(path), scene=scene)
        return read_rgb(path)

    sc, cam, ob, centre = sphere_scene((0.0, 0.9, 0.0))
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "setup.blend"))
    cam.starbow.face_size = 128
    cam.starbow.velocity = (0.3, 0.0, 0.0)
    assert bpy.ops.starbow.setup_compositor() == {"FINISHED"}
    preview = f12(sc, tmp_path / "f12.exr")
    frame, _ = render(sc, tmp_path, "frame", "cubemap-128", (0.3, 0.0, 0.0))
    assert frame.max() > 0.01
    assert np.abs(preview - frame).max() / frame.max() < 1e-4
    assert bpy.ops.starbow.remove_compositor() == {"FINISHED"}


LIVE_MOVING = r'''
import starbow
from starbow.addon.blender import compat
from starbow.addon.blender import live as op_live
from starbow.addon.core.radiance_map import RadianceMap
from support import moving_scenes as t
starbow.register()
sc, cam, ob, centre = t.sphere_scene((0.0, 0.0, 0.0))
ob.starbow.velocity = (0.0, 0.2, 0.0)
ob.keyframe_insert("starbow.velocity", frame=1)
ob.starbow.velocity = (0.0, 0.8, 0.0)
ob.keyframe_insert("starbow.velocity", frame=3)
cam.starbow.live_face_size = 32
cam.starbow.live_samples = 1
sc.frame_set(1)
r = {}

def shown():
    tree = compat.compositor_group(sc)
    node = tree.nodes["Starbow Lens"]
    m = RadianceMap.load(bpy.path.abspath(tree.nodes["Starbow Map"].image.filepath))
    lnd = m.log_doppler[..., 0] / np.maximum(m.log_doppler[..., 1], 1e-4)
    return dict(moving=node.inputs["Motion Log D"].is_linked, top=float(np.abs(lnd).max()),
                path=tree.nodes["Starbow Map"].image.filepath)

cam.starbow.live = True
s = op_live.session_for(sc)
r["frame1"] = live_steps(s)
r["shown1"] = shown()
sc.frame_set(3)
r["frame3"] = live_steps(s)
r["shown3"] = shown()
tree = compat.compositor_group(sc)
tree.nodes["Starbow Lens"]["probe"] = 1  # gone if the compositor is built again
r["passes"] = sorted(o.name for o in tree.nodes["Starbow Map"].outputs if o.is_linked)
sc.frame_set(1)
r["back"] = live_steps(s)
tree = compat.compositor_group(sc)
r["back_kept_tree"] = "probe" in tree.nodes["Starbow Lens"]
r["back_path"] = tree.nodes["Starbow Map"].image.filepath
r["path1"] = r["shown1"]["path"]
cam.starbow.live = False
report(**r)
'''


def test_live_follows_a_moving_object(tmp_path):
    """Live's maps are keyed by the moving objects' β: a frame with another velocity is
    captured again, scrubbing back reuses the first map (in the same compositor), and the
    preview reads ln D_e."""
    from pathlib import Path

    from support.run import run_script

    tests = str(Path(__file__).resolve().parent)  # the script imports this module's scene
    r, _ = run_script(tmp_path, "live_moving",
                      f"import sys\nsys.path.insert(0, {tests!r})\n" + LIVE_MOVING)
    assert r["frame1"][-1] == "done" and r["frame3"][-1] == "done"
    assert r["back"] == ["cached"]
    assert r["shown1"]["moving"] and r["shown3"]["moving"]
    # Scrubbing back only points the map node at frame 1's map: the moving parts' passes
    # (M<kelvin>) are among the passes Live expects, so the compositor is not built again.
    assert any(p.startswith("M") and p != "MotionLogD" for p in r["passes"]), r["passes"]
    assert r["back_kept_tree"]
    assert r["back_path"] == r["path1"] != r["shown3"]["path"]
    # ln D_e seen: at most ln(γ(1 + β)) = artanh β of each frame's β
    assert 0 < r["shown1"]["top"] <= math.atanh(0.2) + 1e-3
    assert math.atanh(0.2) + 0.1 < r["shown3"]["top"] <= math.atanh(0.8) + 1e-3


def test_edges_against_a_bright_backdrop_keep_the_backdrop_at_rest(tmp_path, rest_luminance):
    """A moving object's edge pixels hold some of the static background: only the moving part
    is shifted (the capture renders the object as a holdout around it and splits each basis),
    so the backdrop around the sphere keeps its rest brightness.  Against the analytic image
    box-filtered over each pixel (Cycles' Box filter of 1 px, 256 samples)."""
    sc, cam, ob, centre = sphere_scene((0.0, 0.9, 0.0), samples=256)
    sc.cycles.pixel_filter_type = "BOX"
    sc.cycles.filter_width = 1.0
    bpy.ops.mesh.primitive_plane_add(size=60.0, location=(14.0, 0.0, 0.0),
                                     rotation=(0.0, math.pi / 2, 0.0))
    wall = bpy.context.active_object
    wall.data.materials.append(ob.data.materials[0])  # the same 6000 K emission, at rest
    img, _ = render(sc, tmp_path, "backdrop", "direct")
    # the reference: 8 × 8 sub-pixel rays, each the sphere's light at its D or the backdrop's
    dirs = ms.perspective_directions(W, H, camera_rotation_matrix(cam), SENSOR, LENS,
                                     supersample=8)
    s = ms.first_hit(np.zeros_like(dirs), dirs, centre, R, (0.0, 0.9, 0.0))
    hit = np.isfinite(s)
    d = ms.gamma((0.0, 0.9, 0.0)) * (1 + dirs @ np.array([0.0, 0.9, 0.0]))
    y_sphere = expected_xyz(d, rest_luminance)[..., 1]
    ref = np.where(hit, y_sphere, rest_luminance).mean(-1)
    cover = hit.mean(-1)
    edge = (cover > 0.05) & (cover < 0.95)
    y = rgb_to_xyz(img)[..., 1]
    rel = np.abs(y / ref - 1)
    assert edge.sum() > 30
    assert np.median(rel[edge]) < 0.05, f"edge pixels off by {np.median(rel[edge]):.3f}"
    # the backdrop where the sphere is not seen is the rest render's, the sphere's inside its
    # shifted light
    far = cover == 0
    assert np.median(np.abs(y[far] / rest_luminance - 1)) < 0.01
    inside = cover == 1
    assert np.median(rel[inside]) < 0.01
