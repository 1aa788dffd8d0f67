"""The adaptive capture plan (pure numpy): observer map, tiles, density, pixel budget, resampling.

The renders are emulated in numpy: a tile "renders" an analytic sky at its pixel centres (its
:class:`CameraModel`, which ``tests/test_adaptive.py`` checks against Blender's own renders),
so the whole adaptive chain (plan → tiles → map → lens lookup) is compared here with the full
capture (six cube faces → equirectangular map → lens) against the exact answer.
"""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from starbow.addon.core import capture_plan as cp
from starbow.addon.core import optics, remap, sphere
from starbow.addon.core.camera import CameraModel
from support.sky import (MOTION, SKY_CURVATURE, VIEWS, filtered_views, look_at, rms,
                         sky)

# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def rotation_from_quaternion(q):
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def render_tiles(plan, field=sky):
    return [field(t.camera_model().world_directions()) for t in plan.tiles]


def adaptive_view(camera, beta, field=sky, **kw):
    plan = cp.plan_capture(camera, beta, **kw)
    img = plan.assemble(render_tiles(plan, field))
    return plan.map.sample(img, camera.world_directions(), beta), plan


def full_view(camera, beta, n, field=sky):
    faces = {f.name: field(sphere.face_directions(f, n, 1)) for f in sphere.CUBE_FACES}
    emap = sphere.stitch_cube_to_equirect(faces, n, 1)
    return remap.relativistic_image([emap], camera, beta, effects="geometry")


def truth(camera, beta, field=sky):
    return field(optics.obs_to_rest(camera.world_directions(), beta))


# --------------------------------------------------------------------------------------------
# The observer map
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kw", [dict(width=96, height=64, lens=35.0),
                                dict(width=64, height=96, lens=50.0, shift_x=0.1,
                                     shift_y=-0.05, sensor_fit="VERTICAL"),
                                dict(width=80, height=60, lens=24.0, pixel_aspect_y=1.25),
                                dict(width=96, height=48, projection="EQUIRECT")])
def test_map_texels_are_the_output_pixels(kw):
    """With map β = β the lens reads texel centres: the output's own pixel grid."""
    cam = CameraModel(rotation=rotation_from_quaternion([0.3, -0.2, 0.8, 0.1]), **kw)
    beta = 0.9 * np.array([0.6, 0.0, 0.8])
    m = cp.observer_map(cam, beta)
    assert m.width == 2 * m.height
    d_out = cam.world_directions()
    r0, r1, c0, c1 = m.needed
    if m.projection == "PERSP":
        top, left = r0 + 1, c0 + 1  # margin 1
        rows, cols = np.meshgrid(np.arange(cam.height) + top, np.arange(cam.width) + left,
                                 indexing="ij")
    else:
        rows, cols = np.meshgrid(np.arange(cam.height), np.arange(cam.width), indexing="ij")
    np.testing.assert_allclose(m.texel_directions(rows, cols), d_out, atol=1e-12)
    u, v, valid = m.uv(d_out)
    assert valid.all()
    np.testing.assert_allclose(u * m.width - 0.5, cols, atol=1e-8)
    np.testing.assert_allclose((1 - v) * m.height - 0.5, rows, atol=1e-8)
    # so the lookup returns the texels themselves
    img = np.random.default_rng(0).random((m.height, m.width, 3)).astype(np.float32)
    np.testing.assert_allclose(m.sample(img, d_out, beta), img[rows, cols], atol=1e-5)


def test_map_behind_a_perspective_map_is_masked():
    cam = CameraModel(32, 24, lens=50.0)
    m = cp.observer_map(cam, (0, 0, 0))
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    _, _, valid = m.uv(d)
    assert valid.tolist() == [False, True]
    out = m.sample(np.ones((m.height, m.width, 3), np.float32), d, (0, 0, 0))
    assert out[0].tolist() == [0, 0, 0] and out[1].tolist() == [1, 1, 1]


def test_full_capture_map_is_the_identity_of_the_lens():
    """A full capture's map in ObserverMap terms: the lens's defaults, and sample() is the
    numpy lens."""
    m = cp.ObserverMap("EQUIRECT", 64, 32, np.eye(3), (0.0, 0.0, 0.0))
    v = m.lens_values()
    assert v["Map Projection"] == "Equirectangular" and v["Map Beta"] == (0.0, 0.0, 0.0)
    assert v["Map Scale"] == (1.0, 1.0, 1.0) and v["Map Offset"] == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(v["Map Rotation"], np.eye(3))
    img = sky(sphere.equirect_directions(64, 32)).astype(np.float32)
    cam = CameraModel(48, 32, lens=30.0, rotation=look_at((0.2, 1.0, 0.3)))
    beta = (0.0, 0.6, 0.2)
    ref = remap.relativistic_image([img], cam, beta, effects="geometry")
    np.testing.assert_allclose(m.sample(img, cam.world_directions(), beta), ref, atol=2e-6)


def test_euler_xyz_is_blenders():
    for q in ([1, 0, 0, 0], [0.3, -0.2, 0.8, 0.1], [0.5, 0.5, 0.5, 0.5], [0.7, 0, 0.7, 0]):
        r = rotation_from_quaternion(q)
        x, y, z = cp.euler_xyz(r)
        cx, sx, cy, sy, cz, sz = (math.cos(x), math.sin(x), math.cos(y), math.sin(y),
                                  math.cos(z), math.sin(z))
        rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        np.testing.assert_allclose(rz @ ry @ rx, r, atol=1e-9)


def test_bad_input():
    cam = CameraModel(32, 24)
    with pytest.raises(ValueError):
        cp.plan_capture(cam, (1.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        cp.plan_capture(cam, (0.1, 0.0))
    with pytest.raises(ValueError):
        cp.plan_capture(cam, (0.1, 0.0, 0.0), oversample=0.0)
    with pytest.raises(ValueError):
        cp.plan_capture(cam, (0.1, 0.0, 0.0), max_angle=2.0)
    with pytest.raises(ValueError):
        cp.observer_map(cam, (0.0, 0.0, 0.0), margin=-1)
    with pytest.raises(ValueError):
        cp.ObserverMap("FISHEYE", 8, 4, np.eye(3), (0, 0, 0))
    with pytest.raises(ValueError):
        cp.ObserverMap("EQUIRECT", 8, 5, np.eye(3), (0, 0, 0))
    with pytest.raises(ValueError):
        cp.ObserverMap("EQUIRECT", 8, 4, np.diag([1.0, 1.0, -1.0]), (0, 0, 0))
    plan = cp.plan_capture(cam, (0.5, 0.0, 0.0))
    with pytest.raises(ValueError):
        plan.assemble([])
    with pytest.raises(ValueError):
        plan.assemble([np.zeros((3, 3, 3))] * len(plan.tiles))


# --------------------------------------------------------------------------------------------
# Tiles
# --------------------------------------------------------------------------------------------


def _check_plan(plan, camera, beta):
    """Every needed texel belongs to one tile that brackets it and is fine enough there."""
    m = plan.map
    r0, r1, c0, c1 = m.needed
    labels = plan.labels
    assert labels.shape == (m.height, m.width)
    inside = np.zeros_like(labels, dtype=bool)
    inside[r0:r1, c0:c1] = True
    assert (labels[inside] >= 0).all() and (labels[~inside] == -1).all()
    assert sorted(set(labels[inside].tolist())) == list(range(len(plan.tiles)))
    for i, tile in enumerate(plan.tiles):
        assert tile.index == i and tile.width >= cp.MIN_TILE_PIXELS
        assert tile.height >= cp.MIN_TILE_PIXELS
        rows, cols, d_rest = plan.tile_texels(i)
        x, y, valid = tile.pixel_coordinates(d_rest)
        assert valid.all()
        # bilinear/cubic lookups never fall off the tile (pixel centres bracket the texels)
        assert x.min() >= 0.5 - 1e-6 and x.max() <= tile.width - 0.5 + 1e-6
        assert y.min() >= 0.5 - 1e-6 and y.max() <= tile.height - 0.5 + 1e-6
        # the density: the tile's pixel (√ solid angle) at each texel is no larger than the
        # rest-frame size of the output's pixel there, δ / (k D)
        d_obs = m.texel_directions(rows, cols)
        need = cp.texel_pixel_angle(camera, m, rows, cols) / (
            plan.oversample * optics.doppler_factor(d_obs, beta))
        cos_phi = -(d_rest @ tile.rotation[:, 2])
        have = tile.pixel * cos_phi ** 1.5
        assert (have <= need * (1 + 1e-9)).all(), (i, float((have / need).max()))
        # the tile's own camera model is the one its pixel coordinates assume
        cm = tile.camera_model()
        dd = cm.world_directions()
        xc, yc, _ = tile.pixel_coordinates(dd)
        cc, rr = np.meshgrid(np.arange(tile.width) + 0.5, np.arange(tile.height) + 0.5)
        np.testing.assert_allclose(xc, cc, atol=1e-6)
        np.testing.assert_allclose(yc, rr, atol=1e-6)
    json.dumps(plan.describe())  # JSON-able (the cache key)


@pytest.mark.parametrize("speed", [0.0, 0.6, 0.9, 0.99, 0.999])
@pytest.mark.parametrize("view", list(VIEWS))
def test_plan_covers_the_view_at_its_density(speed, view):
    cam = CameraModel(96, 64, lens=35.0, rotation=look_at(VIEWS[view]))
    beta = speed * MOTION
    plan = cp.plan_capture(cam, beta)
    _check_plan(plan, cam, beta)
    # Tiny outputs pay for each tile's rim and Blender's 4-pixel minimum (forward at
    # β = 0.999 some 200 tiles); from ~160 pixels across the budget is 2 (the property below).
    assert plan.pixel_ratio <= 2.15


def test_plan_for_a_360_output_covers_the_sphere():
    cam = CameraModel(64, 32, projection="EQUIRECT", rotation=look_at((0.3, -1.0, 0.4)))
    beta = 0.99 * np.array([0.0, 0.6, 0.8])
    plan = cp.plan_capture(cam, beta)
    _check_plan(plan, cam, beta)
    assert plan.map.needed == (0, 32, 0, 64) and plan.pixel_ratio <= 2.0


def test_rest_frame_plan_is_the_output_camera():
    """β = 0, a normal lens: one tile, the output's own view (plus the map margin)."""
    cam = CameraModel(96, 64, lens=50.0, rotation=look_at((0.2, 0.9, -0.3)))
    plan = cp.plan_capture(cam, (0.0, 0.0, 0.0))
    assert len(plan.tiles) == 1
    t = plan.tiles[0]
    np.testing.assert_allclose(-t.rotation[:, 2], cam.view_direction, atol=1e-6)
    assert t.pixel == pytest.approx(cam.plane_params()[0], rel=1e-6)
    assert plan.rendered_pixels <= (96 + 3) * (64 + 3)


def test_backward_needs_a_small_fine_region_and_forward_a_large_coarse_one():
    cam_b = CameraModel(96, 64, lens=50.0, rotation=look_at((-1.0, 0.0, 0.0)))
    cam_f = CameraModel(96, 64, lens=50.0, rotation=look_at((1.0, 0.0, 0.0)))
    back = cp.plan_capture(cam_b, 0.99 * MOTION)
    fwd = cp.plan_capture(cam_f, 0.99 * MOTION)
    fov = 2 * math.atan(18 / 50)
    d = optics.doppler_factor(-MOTION, 0.99 * MOTION)  # γ(1 + β) = 14.1
    t = back.tiles[0]
    assert len(back.tiles) == 1
    # the tile spans ~fov / D and its pixels are ~D times smaller than the output's
    assert 2 * math.atan(t.plane_width / 2) == pytest.approx(fov / d, rel=0.15)
    assert t.pixel == pytest.approx(cam_b.plane_params()[0] / d, rel=0.15)
    # forward the tiles fan out over most of the rest-frame sky (up to 155° off the motion)
    dirs = np.concatenate([t.camera_model().world_directions().reshape(-1, 3)
                           for t in fwd.tiles])
    assert np.degrees(np.arccos(np.clip(dirs @ MOTION, -1, 1))).max() > 140
    # ... coarsely: at the centre D = 1/14.1, less the extra density given to the minified sky
    k = fwd.info["minified_oversample"]
    assert k == cp.MAX_MINIFIED_OVERSAMPLE  # it fits the budget here
    assert max(t.pixel for t in fwd.tiles) > 10 / k * cam_f.plane_params()[0]
    plain = cp.plan_capture(cam_f, 0.99 * MOTION, minified_oversample=1.0)
    assert max(t.pixel for t in plain.tiles) > 10 * cam_f.plane_params()[0]


def test_plans_are_deterministic():
    cam = CameraModel(80, 60, lens=28.0, rotation=look_at((0.5, 0.5, 0.2)))
    a = cp.plan_capture(cam, (0.9, 0.1, 0.0))
    b = cp.plan_capture(cam, (0.9, 0.1, 0.0))
    assert json.dumps(a.describe()) == json.dumps(b.describe())
    np.testing.assert_array_equal(a.labels, b.labels)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(speed=st.sampled_from([0.0, 0.3, 0.6, 0.9, 0.99, 0.999]) | st.floats(0.0, 0.999),
       direction=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
           lambda v: sum(x * x for x in v) > 1e-2),
       quat=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
           lambda v: sum(x * x for x in v) > 1e-2),
       camera=st.sampled_from([dict(width=320, height=180, lens=50.0),
                               dict(width=240, height=135, lens=18.0),
                               dict(width=180, height=320, lens=35.0),
                               dict(width=256, height=128, projection="EQUIRECT"),
                               dict(width=200, height=150, lens=135.0, shift_x=0.15)]))
def test_pixel_budget_property(speed, direction, quat, camera):
    """At most 2× the output's pixels for every |β| ≤ 0.999 and view direction."""
    d = np.asarray(direction) / np.linalg.norm(direction)
    cam = CameraModel(rotation=rotation_from_quaternion(quat), **camera)
    plan = cp.plan_capture(cam, speed * d)
    assert plan.pixel_ratio <= 2.0, (plan.pixel_ratio, len(plan.tiles))


# --------------------------------------------------------------------------------------------
# Resampling
# --------------------------------------------------------------------------------------------


def test_catmull_rom():
    rng = np.random.default_rng(3)
    img = rng.random((9, 11, 2)).astype(np.float32)
    xc, yc = np.meshgrid(np.arange(11) + 0.5, np.arange(9) + 0.5)
    np.testing.assert_array_equal(cp.catmull_rom(img, xc, yc), img)  # interpolating
    x, y = rng.uniform(0.5, 10.5, 500), rng.uniform(0.5, 8.5, 500)
    out = cp.catmull_rom(img, x, y)
    # never outside the four nearest pixels (no ringing, no negative radiance)
    x0 = np.clip(np.floor(x - 0.5).astype(int), 0, 9)
    y0 = np.clip(np.floor(y - 0.5).astype(int), 0, 7)
    near = np.stack([img[y0, x0], img[y0, x0 + 1], img[y0 + 1, x0], img[y0 + 1, x0 + 1]])
    assert (out >= near.min(axis=0) - 1e-6).all() and (out <= near.max(axis=0) + 1e-6).all()
    # linear functions are exact everywhere, also between the outermost pixel centres
    lin = (0.3 * xc + 0.7 * yc + 1.0)[..., None].astype(np.float32)
    np.testing.assert_allclose(cp.catmull_rom(lin, x, y)[..., 0], 0.3 * x + 0.7 * y + 1.0,
                               atol=1e-5)
    # smooth content: far more accurate than bilinear
    f = lambda x, y: np.sin(0.9 * x) * np.cos(0.7 * y)  # noqa: E731
    smooth = f(xc, yc)[..., None].astype(np.float32)
    xi, yi = rng.uniform(2, 9, 400), rng.uniform(2, 7, 400)
    e_cubic = np.abs(cp.catmull_rom(smooth, xi, yi)[..., 0] - f(xi, yi)).max()
    e_lin = np.abs(sphere.bilinear(smooth, xi, yi, False)[..., 0] - f(xi, yi)).max()
    assert e_cubic < 0.3 * e_lin


@pytest.mark.parametrize("speed", [0.0, 0.6, 0.9, 0.99])
@pytest.mark.parametrize("view", ["forward", "sideways", "backward", "pole"])
def test_adaptive_and_full_agree_within_the_resampling_error(speed, view):
    """Emulated renders of a sky with detail everywhere: adaptive and full agree within the
    resampling error, and adaptive is the more accurate one except forward at β ≥ 0.99, where
    the full capture's map is far finer than the output can show."""
    w, h = 64, 48
    cam = CameraModel(w, h, lens=35.0, rotation=look_at(VIEWS[view]))
    beta = speed * MOTION
    exact = truth(cam, beta)
    a, plan = adaptive_view(cam, beta)
    f = full_view(cam, beta, w)
    # Full: two bilinear steps on a grid of ≤ 2/N (the face centre) in S.
    bound_full = 2 * 2 * (2.0 / w) ** 2 * SKY_CURVATURE / 8
    # Adaptive: one cubic step on the tiles; bounded by a bilinear one at their pixel size.
    h_rest = max(t.pixel for t in plan.tiles)
    bound_adaptive = 2 * h_rest ** 2 * SKY_CURVATURE / 8
    assert np.abs(f - exact).max() <= bound_full
    assert np.abs(a - exact).max() <= bound_adaptive
    assert np.abs(a - f).max() <= bound_full + bound_adaptive
    if not (view == "forward" and speed >= 0.99):
        assert rms(a, exact) <= rms(f, exact)


@pytest.mark.parametrize("size, speed, view", [
    ((200, 150), 0.9, "forward"), ((200, 150), 0.99, "forward"), ((200, 150), 0.999, "forward"),
    ((200, 150), 0.999, "edge"), ((160, 120), 0.999, "forward"), ((64, 48), 0.99, "forward"),
    ((64, 48), 0.999, "forward")])
def test_adaptive_is_no_less_accurate_than_full_with_filtered_renders(size, speed, view):
    """Against the filtered reference (what the direct method renders: the moving observer's
    own pixel filter), adaptive is at least as accurate as full at face = output width, also
    forward at β = 0.999.  From 160 pixels across within 2× the pixels; smaller outputs spend
    a little more (their tiles' rims), accuracy first."""
    w, h = size
    cam = CameraModel(w, h, lens=35.0, rotation=look_at(VIEWS[view]))
    ref, full, adaptive, plan = filtered_views(cam, speed * MOTION, w)
    assert plan.pixel_ratio <= (2.0 if w >= 160 else 2.3)
    assert rms(adaptive, ref) <= rms(full, ref), (rms(adaptive, ref), rms(full, ref))


def test_filtered_face_emulation_is_the_face_grid():
    """The emulated filtered face renders sit on the full capture's face grid."""
    n = 16
    face = sphere.CUBE_FACES[0]
    cm = CameraModel(n + 2, n + 2, lens=36.0 / ((n + 2) * 2.0 / n), sensor_fit="HORIZONTAL",
                     rotation=face.rotation_matrix())
    np.testing.assert_allclose(cm.world_directions(), sphere.face_directions(face, n, 1),
                               atol=1e-12)
