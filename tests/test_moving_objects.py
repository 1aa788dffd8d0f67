"""Objects that move, rendered through Blender, against the analytic reference.

A blackbody sphere passes a camera; the reference (``tests/support/moving_sphere.py``) finds,
per sub-pixel ray, where the ray meets the retarded, contracted sphere and the total Doppler
factor of the light there, with nothing of Starbow's own physics.  Each case places the sphere
so that its light now reaching the camera left it straight ahead, 6 units away (its centre
"now" is 6 β_e further on), so the image is centred while the object is far from there.
"""

import math

import numpy as np
import pytest

import bpy
import scene_kit
from starbow.addon.blender import moving, pipeline
from starbow.addon.core.errors import StarbowError
from support import moving_sphere as ms
from support.images import read_rgb
from support.references import planck_xyz, rgb_to_xyz, uv

W, H = 96, 64
LENS, SENSOR = 30.0, 36.0
T = 6000.0
R = 1.0
DIST = 6.0


@pytest.fixture(scope="module", autouse=True)
def starbow_registered():
    """``obj.starbow`` exists while these tests run (and not after: other modules register
    the property group themselves)."""
    from starbow.addon import registration

    fresh = not hasattr(bpy.types.Object, "starbow")
    if fresh:
        registration.register()
    yield
    if fresh:
        registration.unregister()


def camera_rotation_matrix(cam):
    return np.asarray(cam.matrix_world.to_3x3())


def sphere_scene(beta_e, samples=4):
    """Camera at the origin looking along +x; a 6000 K emitting UV sphere of radius 1 whose
    light reaching the camera now left it at (6, 0, 0); world black."""
    sc = scene_kit.fresh_scene(engine="CYCLES", samples=samples, resolution=(W, H),
                               adaptive_sampling=False, filter_width=0.01,
                               factory_settings=True)
    cam = scene_kit.add_camera(rotation=(math.pi / 2, 0.0, -math.pi / 2))
    cam.data.lens, cam.data.sensor_width = LENS, SENSOR
    cam.data.sensor_fit = "HORIZONTAL"
    cam.data.clip_end = 1000.0
    b = np.asarray(beta_e, float)
    centre = np.array([DIST, 0.0, 0.0]) + DIST * b  # τ = 6 for the retarded centre
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=R,
                                         location=tuple(centre))
    ob = bpy.context.active_object
    ob.name = "Ball"
    bpy.ops.object.shade_smooth()
    mat = bpy.data.materials.new("Ball hot")
    nt = mat.node_tree
    nt.nodes.clear()
    bb = nt.nodes.new("ShaderNodeBlackbody")
    bb.inputs["Temperature"].default_value = T
    em = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(bb.outputs[0], em.inputs["Color"])
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    ob.data.materials.append(mat)
    ob.starbow.velocity = tuple(float(x) for x in b)
    return sc, cam, ob, centre


def render(sc, tmp_path, name, method, beta_obs=(0.0, 0.0, 0.0), effects="all"):
    path = tmp_path / f"{name}_{method}.exr"
    kw = dict(velocity=tuple(beta_obs), effects=effects, exposure=0.0)
    if method == "direct":
        settings = pipeline.FrameSettings(method="direct", **kw)
    else:
        settings = pipeline.FrameSettings(method="cubemap", capture="full", face_size=256,
                                          cache_dir=str(tmp_path / "cache"), **kw)
    result = pipeline.render_frame(sc, 1, str(path), settings)
    return read_rgb(path), result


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


@pytest.mark.parametrize("method", ["direct", "cubemap"])
@pytest.mark.parametrize("case", list(CASES))
def test_a_moving_sphere_matches_the_analytic_reference(case, method, tmp_path,
                                                        rest_luminance):
    beta_e, beta_obs = CASES[case]
    sc, cam, ob, centre = sphere_scene(beta_e)
    img, result = render(sc, tmp_path, "ball", method, beta_obs)
    cover, dop = reference(cam, centre, beta_e, beta_obs)
    area = cover.sum()
    assert area > 150  # the sphere is well inside the view
    seen = seen_mask(img, cover, dop, rest_luminance)
    wrong = int((seen != (cover > 0.5)).sum())
    perimeter = int(outline(cover).sum())
    # direct: every pixel centre ray is the reference's (the mesh's facets may flip one or two);
    # the radiance map resamples, which moves the outline by a fraction of a pixel
    allowed = 2 if method == "direct" else 0.35 * perimeter
    assert wrong <= allowed, f"{case}: {wrong} pixels off the outline ({perimeter} on it)"
    # colour of the covered pixels: Planck(T / (D_obs D_e)), one exposure
    full = cover == 1.0
    xyz = rgb_to_xyz(img[full])
    ref = expected_xyz(dop[full], rest_luminance)
    duv = np.linalg.norm(uv(xyz) - uv(ref), axis=-1)
    dy = np.abs(xyz[..., 1] / ref[..., 1] - 1)
    assert np.nanmedian(duv) < 1e-3, f"{case}: median Δu'v' {np.nanmedian(duv):.4f}"
    assert np.median(dy) < 0.01, f"{case}: median luminance error {np.median(dy):.3f}"
    # each part of the geometry is needed: the render is far from the image without the
    # contraction and from the one without the light's travel time
    for part in ({"contraction": False}, {"delay": False}):
        c2, _ = reference(cam, centre, beta_e, beta_obs, **part)
        off = int((seen != (c2 > 0.5)).sum())
        assert off > 2 * wrong + 20, f"{case}: the render is {off} px from {part}"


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


def test_an_objects_velocity_is_part_of_the_map_cache_key():
    """A full capture's map holds the moving objects as the camera sees them (moved, with their
    ln D_e), so its cache key must change with an object's velocity.  It does not:
    ``cache._neutralise_look_settings`` resets the *look settings* (velocity, velocity mode,
    speed …) of every object's ``starbow`` settings before fingerprinting the state, which is
    right for the scene camera (they change how a map is looked at) but not for a moving object
    (found by the gallery's cost benchmark: a moving frame reused the at-rest map, and the full
    capture of the fly-through's moving ship rendered the ship at rest)."""
    from starbow.addon.blender import cache

    sc, cam, ob, centre = sphere_scene((0.0, 0.0, 0.0))

    def key():
        return cache.capture_key(sc, frame=1, face_size=32, margin=1, engine="CYCLES",
                                 samples=1, method="cube", default_temperature=6504.0)[0]

    rest = key()
    cam.starbow.velocity = (0.3, 0.0, 0.0)  # the camera's: how the map is looked at
    assert key() == rest
    ob.starbow.velocity = (0.0, 0.5, 0.0)  # the object's: what the map holds
    assert key() != rest
