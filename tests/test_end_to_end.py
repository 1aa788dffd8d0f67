"""End to end through the real pipeline: Cycles capture → radiance map → compositor lens → EXR.

The scene (``tests/helpers/blackbody_sky.py``): the camera at the origin of a uniform 5 900 K
blackbody **World**, with 30 small, smooth 10 000 K dots at known directions (transparent plus
emission, so the sky shows through and each dot adds a radially symmetric bump that falls to zero
at its limb).  Cycles, 2 samples, no denoising, a 0.01 px pixel filter: every pixel is the value
at its centre.  192 × 128 output with a 96.7° horizontal field of view (0.67°/px at the centre),
face size 160 (a 640 × 320 map, 0.56°/px).

Everything is compared with the physics, not with the numpy lens:

* β = 0 reproduces the ordinary render of the same camera (PSNR);
* where each dot lands: the peak of its bump in the output (solved per pixel from the known sky
  and dot colours) against ``optics.rest_to_obs`` of its direction projected by the camera
  model; and the bump's centroid against the bump model evaluated at every pixel's rest-frame
  ray (a centroid is not the image of the centre where the map's scale varies across the dot);
* the colour of the uniform sky at every sky pixel against Planck(5900 K / D), D from
  ``optics.doppler_factor`` of the pixel's ray (u'v' from colour-science);
* its luminance against Y(Planck(T/D)) / Y(Planck(T)) (the searchlight);
* effects: 'geometry' is the plain aberrated sky, 'doppler' is 'all' × D⁵;
* public physics checks (docs/physics.md) 2 (the direction of motion is a fixed point), 4 (the D = 1 ring keeps the rest
  colour, at 51.19° for β = 0.9) and 8 (brightness and blueness rise monotonically toward the
  motion along an image line through it).

The velocities are not along any camera or world axis.  All renders are made once per module
(``sky`` fixture) and shared.  Run this file as a script (``.venv/bin/python
tests/test_end_to_end.py``) to print every measured number.
"""

import importlib.util
import math
import os
from pathlib import Path

import bpy
import numpy as np
import pytest

colour = pytest.importorskip("colour")

from starbow.addon.blender import camera_bridge, frame, pipeline  # noqa: E402
from starbow.addon.core import colorspaces, optics  # noqa: E402
from support.images import psnr, read_rgb  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("starbow_test_blackbody_sky",
                                               ROOT / "tests" / "helpers" / "blackbody_sky.py")
sky_scene = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sky_scene)

RESOLUTION = (192, 128)
FACE_SIZE = 160
SAMPLES = 2
SPACE = "Linear Rec.709"
LUMA = colorspaces.luminance_weights(SPACE)
BT709 = colour.RGB_COLOURSPACES["ITU-R BT.709"]  # linear; same primaries and D65 as Blender's
T_SKY, T_DOT = sky_scene.SKY_T, sky_scene.DOT_T
DOTS = sky_scene.dot_directions()
ALPHA = sky_scene.DOT_RADIUS
#: Pixels whose rest-frame ray is this far outside every dot are "sky" (the bilinear footprints
#: of the cube-face stitch and the map lookup are ~0.6° each).
SKY_MARGIN = math.radians(2.0)
#: Sky pixels darker than this fraction of the rest sky are left out of the colour checks: there
#: the linear-in-ln-D LUT interpolates a vanishing Wien tail (lut.py: judged at 1e-4 of the
#: rest luminance) and the image is black at any exposure that shows the rest.
FAINT = 1e-5


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _camera_frame():
    """World-space (forward, right, up) of the test camera (Blender's Euler XYZ)."""
    x, y, z = sky_scene.CAMERA_EULER
    cx, sx, cy, sy, cz, sz = (math.cos(x), math.sin(x), math.cos(y), math.sin(y), math.cos(z),
                              math.sin(z))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    r = rz @ ry @ rx
    return -r[:, 2], r[:, 0], r[:, 1]


FWD, RIGHT, UP = _camera_frame()

#: name → (β, what it exercises).  None is along a world or camera axis.
VELOCITIES = {
    # 0.5 toward the right edge of the view, 40° off the axis.
    "0.5 side": 0.5 * _unit(FWD + 0.75 * RIGHT + 0.25 * UP),
    # 0.9 straight at dot 21 (21.5° off the axis): fixed point, D = 1 ring in view, line check.
    "0.9 at dot 21": 0.9 * DOTS[21],
    # 0.99, 60° off the axis to the upper right: D from ~0.2 to ~9 across the view.
    "0.99 oblique": 0.99 * _unit(0.5 * FWD + 0.866 * _unit(0.8 * RIGHT + 0.6 * UP)),
    # 0.99 at a sky direction in view, 22° off the axis: the whole rest sky is squeezed in.
    "0.99 in view": 0.99 * _unit(FWD + 0.33 * RIGHT - 0.2 * UP),
    # 0.9 straight away from dot 13 (18° off the axis): a redshifted view, magnified 4.4×
    # around the antipode of the motion (a fixed point too), where dot 13 sits.
    "0.9 away from dot 13": -0.9 * DOTS[13],
}


# --------------------------------------------------------------------------------------------
# Images and colour
# --------------------------------------------------------------------------------------------

def luminance(rgb):
    return np.asarray(rgb) @ LUMA


def uv_prime(rgb):
    """CIE 1976 u'v' of linear Rec.709 RGB, by colour-science."""
    xyz = colour.RGB_to_XYZ(np.asarray(rgb, dtype=np.float64), BT709)
    return colour.xy_to_Luv_uv(colour.XYZ_to_xy(xyz))


def planck_rgb(t):
    return colorspaces.planck_rgb(t, SPACE)


# --------------------------------------------------------------------------------------------
# The camera model: pixel ↔ direction
# --------------------------------------------------------------------------------------------

def project(camera, d):
    """World directions (..., 3) → continuous pixel coordinates (col, row), top-left origin,
    pixel (i, j)'s centre at (j + 0.5, i + 0.5); NaN behind the camera."""
    c = np.asarray(d, dtype=np.float64) @ camera.rotation  # camera coordinates
    sx, sy, ox, oy = camera.plane_params()
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = c[..., 0] / -c[..., 2], c[..., 1] / -c[..., 2]
    col = (x - ox) / sx
    row = camera.height - (y - oy) / sy
    behind = c[..., 2] >= 0
    return np.where(behind, np.nan, col), np.where(behind, np.nan, row)


# --------------------------------------------------------------------------------------------
# The shared renders
# --------------------------------------------------------------------------------------------

class Sky:
    """The scene, its ordinary render, and the pipeline's frames (made on first use, kept)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.scene = sky_scene.build(RESOLUTION, samples=SAMPLES)
        self.cache = str(self.folder / "cache")
        self.frames = {}
        self.results = {}
        self.measures = {}
        self.scene.frame_set(1)  # evaluate matrix_world
        self.camera = camera_bridge.camera_model(self.scene)
        self.d_obs = self.camera.world_directions()
        h, w = self.camera.height, self.camera.width
        self.col, self.row = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        self.reference = self._ordinary_render()
        # The rest colours, from the ordinary render (independent of Starbow).
        cos0 = self.d_obs @ DOTS.T
        self.sky0 = cos0.max(axis=-1) < math.cos(ALPHA + SKY_MARGIN)
        self.c_sky = np.median(self.reference[self.sky0], axis=0)
        # The dot's peak colour: least squares of reference - sky = profile × c_dot.
        prof = sky_scene.dot_profile(cos0).sum(axis=-1)
        sel = prof > 0
        self.c_dot = (prof[sel, None] * (self.reference[sel] - self.c_sky)).sum(0) / \
            (prof[sel] ** 2).sum()
        self.profile_residual = float(np.max(np.abs(
            self.reference - self.c_sky - prof[..., None] * self.c_dot)) / luminance(self.c_dot))

    def _ordinary_render(self):
        sc = self.scene
        s = sc.render.image_settings
        s.media_type = "IMAGE"
        s.file_format = "OPEN_EXR"
        s.color_depth = "32"
        s.exr_codec = "ZIP"
        s.color_mode = "RGBA"
        path = self.folder / "ordinary.exr"
        sc.render.filepath = str(path)
        assert "FINISHED" in bpy.ops.render.render(write_still=True, scene=sc.name)
        return read_rgb(path)

    def frame(self, name, effects="all"):
        """The pipeline's EXR for ``VELOCITIES[name]`` (or 'rest' for β = 0), as (H, W, 3)."""
        key = (name, effects)
        if key not in self.frames:
            beta = (0.0, 0.0, 0.0) if name == "rest" else tuple(VELOCITIES[name].tolist())
            path = self.folder / f"{len(self.frames):02d}.exr"
            settings = pipeline.FrameSettings(velocity=beta, face_size=FACE_SIZE,
                                              samples=SAMPLES, effects=effects, exposure=0.0,
                                              cache_dir=self.cache)
            self.results[key] = pipeline.render_frame(self.scene, 1, str(path), settings)
            self.frames[key] = read_rgb(path)
        return self.frames[key]

    def beta(self, name):
        return np.zeros(3) if name == "rest" else VELOCITIES[name]


@pytest.fixture(scope="module")
def sky(tmp_path_factory):
    return Sky(tmp_path_factory.mktemp("end_to_end"))


# --------------------------------------------------------------------------------------------
# What a frame should be
# --------------------------------------------------------------------------------------------

class Expected:
    """Per pixel of one velocity: D, the rest-frame ray, the dot bumps and the model colours."""

    def __init__(self, sky, beta):
        self.beta = np.asarray(beta, dtype=np.float64)
        self.c_sky, self.c_dot = sky.c_sky, sky.c_dot
        self.D = optics.doppler_factor(sky.d_obs, self.beta)
        self.d_rest = optics.obs_to_rest(sky.d_obs, self.beta)
        cos = self.d_rest @ DOTS.T  # (H, W, n_dots)
        self.nearest = cos.argmax(axis=-1)
        self.cos_nearest = cos.max(axis=-1)
        self.profile = sky_scene.dot_profile(self.cos_nearest)
        self.sky = self.cos_nearest < math.cos(ALPHA + SKY_MARGIN)
        # Planck closure: Planck(T) seen with factor D is Planck(T / D).
        self.planck_sky = planck_rgb(T_SKY / self.D)
        self.y_ratio = luminance(self.planck_sky) / luminance(planck_rgb(T_SKY))
        # The pipeline's model: c' = c ⊙ X(D)/X(1) (exact Planck integrals, no LUT).
        self.model_sky = sky.c_sky * self.planck_sky / planck_rgb(T_SKY)
        self.model_dot = sky.c_dot * planck_rgb(T_DOT / self.D) / planck_rgb(T_DOT)
        self.bright = self.sky & (self.y_ratio >= FAINT)

    def coverage(self, img, effects="all"):
        """The measured dot bump f: img = sky + f · dot, solved in luminance."""
        if effects == "geometry":  # no colour change: the rest colours
            sky_c, dot_c = self.c_sky, self.c_dot
        else:
            scale = self.D[..., None] ** 5 if effects == "doppler" else 1.0
            sky_c, dot_c = self.model_sky * scale, self.model_dot * scale
        return luminance(img - sky_c) / luminance(dot_c)


def expected(sky, name):
    return Expected(sky, sky.beta(name))


def _peak(f, mask):
    """Sub-pixel (col, row) of the maximum of ``f`` inside ``mask``: a least-squares quadratic
    surface through the top of the bump (f ≥ 0.85 of its maximum, at least the 3 × 3 block around
    the maximum pixel)."""
    g = np.where(mask, f, -np.inf)
    i, j = np.unravel_index(np.argmax(g), g.shape)
    top = mask & (f >= 0.85 * f[i, j])
    ii, jj = np.nonzero(top)
    if len(ii) < 9:
        ii, jj = np.meshgrid(np.arange(i - 1, i + 2), np.arange(j - 1, j + 2), indexing="ij")
        ii, jj = ii.ravel(), jj.ravel()
    x, y = jj - j, ii - i
    a = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=-1).astype(float)
    c = np.linalg.lstsq(a, f[ii, jj], rcond=None)[0]
    h = np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]])
    dx, dy = np.linalg.solve(h, -c[1:3])
    return np.array([j + 0.5 + dx, i + 0.5 + dy])


def dot_positions(sky, exp, f, min_pixels=12, border=2):
    """Per dot fully in view: index → dict of positions (col, row) in pixels.

    * ``peak``: the measured maximum of the bump f (:func:`_peak`).  The bump's maximum is its
      rest-frame centre, so this is directly comparable with
    * ``projected``: ``optics.rest_to_obs`` of the dot's direction through the camera model.
    * ``centroid``: Σ f·(col, row) / Σ f over the pixels nearest that dot (in the rest frame);
      it differs from the projected centre by the map's non-uniform scale across the dot
      (perspective and aberration), up to ~1.5 px for the 4.4× magnified dot, so it is compared
      with
    * ``sampled``: the same centroid of the bump model evaluated at every pixel's rest-frame ray.

    Dots with fewer than ``min_pixels`` pixels inside their limb (minified below ~2 px radius)
    or touching the image border are skipped.
    """
    cam = sky.camera
    h, w = cam.height, cam.width
    pc, pr = project(cam, optics.rest_to_obs(DOTS, exp.beta))
    inner = np.zeros((h, w), bool)
    inner[border:h - border, border:w - border] = True
    out = {}
    for k in range(len(DOTS)):
        mine = (exp.nearest == k) & (exp.cos_nearest > math.cos(ALPHA + SKY_MARGIN))
        support = mine & (exp.profile > 0)
        if not np.isfinite(pc[k]) or support.sum() < min_pixels or (support & ~inner).any():
            continue
        wgt = np.where(mine, f, 0.0)
        pw = np.where(mine, exp.profile, 0.0)
        out[k] = {
            "peak": _peak(f, support),
            "projected": np.array([pc[k], pr[k]]),
            "centroid": np.array([(wgt * sky.col).sum(), (wgt * sky.row).sum()]) / wgt.sum(),
            "sampled": np.array([(pw * sky.col).sum(), (pw * sky.row).sum()]) / pw.sum(),
            "pixels": int(support.sum()),
        }
    return out


def _dist(a, b):
    return float(np.linalg.norm(a - b))


# --------------------------------------------------------------------------------------------
# Measurements (shared by the tests and the report)
# --------------------------------------------------------------------------------------------

def measure(sky, name, effects="all"):
    """Every number the tests assert on, for one frame (memoised)."""
    key = (name, effects)
    if key in sky.measures:
        return sky.measures[key]
    img = sky.frame(name, effects)
    exp = expected(sky, name)
    m = {"speed": float(np.linalg.norm(exp.beta)),
         "D range": (float(exp.D.min()), float(exp.D.max()))}
    f = exp.coverage(img, effects)
    pos = dot_positions(sky, exp, f)
    m["dots"] = len(pos)
    m["peak vs projected px (max)"] = max(_dist(p["peak"], p["projected"]) for p in pos.values())
    m["centroid vs projected px (max)"] = max(_dist(p["centroid"], p["projected"])
                                              for p in pos.values())
    m["centroid vs sampled px (max)"] = max(_dist(p["centroid"], p["sampled"])
                                            for p in pos.values())
    m["bump error (max |f - profile|)"] = float(np.max(np.abs(f - exp.profile)))
    if effects == "all":
        b = exp.bright
        uv = uv_prime(img[b])
        uv_planck = uv_prime(exp.planck_sky[b])
        uv_model = uv_prime(exp.model_sky[b])
        m["sky pixels"] = int(b.sum())
        m["du'v' vs Planck(T/D) (max)"] = float(np.max(np.linalg.norm(uv - uv_planck, axis=-1)))
        m["du'v' vs model (max)"] = float(np.max(np.linalg.norm(uv - uv_model, axis=-1)))
        m["du'v' model vs Planck (max)"] = float(np.max(np.linalg.norm(uv_model - uv_planck,
                                                                       axis=-1)))
        ratio = luminance(img[b]) / luminance(sky.c_sky)
        m["Y ratio rel. error vs Planck (max)"] = float(np.max(np.abs(
            ratio / exp.y_ratio[b] - 1)))
        m["Y ratio rel. error vs model (max)"] = float(np.max(np.abs(
            luminance(img[b]) / luminance(exp.model_sky[b]) - 1)))
        bright = exp.y_ratio[b] >= 1e-3
        m["Y ratio rel. error vs Planck, Y >= 1e-3 (max)"] = float(np.max(np.abs(
            ratio[bright] / exp.y_ratio[b][bright] - 1))) if bright.any() else 0.0
        m["Y ratio range"] = (float(exp.y_ratio[b].min()), float(exp.y_ratio[b].max()))
    sky.measures[key] = m
    return m


# --------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------

def test_the_capture_sees_the_world_and_the_dots_as_two_bases(sky):
    """The World's Blackbody is a basis of its own; the dots are the bump model assumed here."""
    assert frame.working_space() == SPACE
    sky.frame("rest")
    entries = sorted(Path(sky.cache).glob("frame_*.exr"), key=os.path.getmtime)
    assert entries, "render_frame cached no map"
    rmap = pipeline.load_map(str(entries[-1]))
    assert sorted(rmap.temperatures) == [T_SKY, T_DOT]
    j = list(rmap.temperatures).index(T_SKY)
    # The World's basis is the whole uniform sky (the dots are transparent): one colour, the
    # colour of the ordinary render.
    world = np.asarray(rmap.basis[j][..., :3], dtype=np.float64)
    assert np.ptp(world, axis=(0, 1)).max() <= 1e-6 * world.max()
    np.testing.assert_allclose(world[0, 0], sky.c_sky, rtol=1e-6)
    # The ordinary render is sky + bump × c_dot to 1 % of the dot's peak.
    assert sky.profile_residual < 0.01, sky.profile_residual


def test_rest_reproduces_the_ordinary_render(sky):
    """Check 1 end to end: β = 0 through capture, map and lens is the camera's own render.

    Measured 54.4 dB (face size 160 for a 0.67°/px view; the error is the two bilinear
    resamplings, cube face → map → view, of the dots' bumps)."""
    img = sky.frame("rest")
    assert psnr(img, sky.reference) >= 48.0
    # The uniform sky is the rest colour to float rounding (D ≡ 1: the LUT is the identity).
    px = img[sky.sky0]
    np.testing.assert_allclose(px, np.broadcast_to(sky.c_sky, px.shape), rtol=2e-6)


@pytest.mark.parametrize("name", list(VELOCITIES))
def test_dots_land_where_aberration_puts_them(sky, name):
    """The peak of every dot in view is at the camera projection of rest_to_obs(its direction).

    Measured ≤ 0.15 px (peak; ≤ 0.06 px of it is the peak fit's own bias on the magnified dot)
    and ≤ 0.083 px (centroid vs the bump sampled at the pixels' rest rays) for all five
    velocities; the centroid itself is up to 1.53 px from the projected centre (the 4.4×
    magnified dot), which is geometry, not error."""
    m = measure(sky, name)
    assert m["dots"] >= (1 if name == "0.9 away from dot 13" else 2), m
    assert m["peak vs projected px (max)"] <= 0.4, m
    assert m["centroid vs sampled px (max)"] <= 0.25, m
    assert m["bump error (max |f - profile|)"] <= 0.1, m


@pytest.mark.parametrize("name", list(VELOCITIES))
def test_sky_colour_is_planck_at_t_over_d(sky, name):
    """Chromaticity and searchlight brightness of the uniform 5 900 K sky at every sky pixel.

    Tolerance.  The rest sky is Blender's Blackbody node, not Planck (2.2e-5 u'v' off at
    5 900 K), and the LUT scales that colour by X(D)/X(1), so the output is
    ``model = c_rest ⊙ X(D)/X(1)``; its distance from Planck(T/D) is computed exactly here
    (``du'v' model vs Planck``).  What the pipeline adds is its distance from the model: the
    LUT's interpolation (linear in ln D, ΔE2000 < 0.1 by design), the float32 compositor and the
    EXR.  Measured ≤ 1.8e-5 (the faintest, reddest pixels at Y/Y_rest ~ 1e-5); allowed 6e-5.
    Then |out − Planck| ≤ |model − Planck| + |out − model| (triangle inequality).  Brightness:
    measured ≤ 6.5e-4 relative (≤ 3e-4 where Y/Y_rest ≥ 1e-3); allowed 0.3 %.
    """
    m = measure(sky, name)
    assert m["sky pixels"] > 3000, m
    assert m["du'v' vs model (max)"] <= 6e-5, m
    assert m["du'v' vs Planck(T/D) (max)"] <= m["du'v' model vs Planck (max)"] + 6e-5, m
    assert m["Y ratio rel. error vs model (max)"] <= 3e-3, m
    assert m["Y ratio rel. error vs Planck (max)"] <= 3e-3, m


def test_geometry_only_is_the_plain_aberrated_sky(sky):
    name = "0.99 oblique"
    img = sky.frame(name, "geometry")
    exp = expected(sky, name)
    px = img[exp.sky]  # no colour change anywhere on the sky
    np.testing.assert_allclose(px, np.broadcast_to(sky.c_sky, px.shape), rtol=2e-6)
    m = measure(sky, name, "geometry")
    assert m["peak vs projected px (max)"] <= 0.4, m
    # The same dots as with all effects, pixel for pixel.
    f_geo = exp.coverage(img, "geometry")
    f_all = exp.coverage(sky.frame(name, "all"))
    assert np.max(np.abs(f_geo - f_all)) <= 0.01


def test_doppler_only_is_all_times_d5(sky):
    """'doppler' (no searchlight) is 'all' × D⁵ per pixel, D from the camera ray."""
    name = "0.99 oblique"
    exp = expected(sky, name)
    all_, dop = sky.frame(name, "all"), sky.frame(name, "doppler")
    ok = np.abs(luminance(all_)) > 1e-30
    err = np.abs(luminance(dop[ok]) / luminance(all_[ok]) / exp.D[ok] ** 5 - 1)
    assert err.max() <= 2e-4, err.max()  # measured 3.3e-5
    assert measure(sky, name, "doppler")["peak vs projected px (max)"] <= 0.4


def test_direction_of_motion_and_its_antipode_are_fixed_points(sky):
    """Check 2: the dot straight ahead (or straight behind) stays where it is at rest; there
    D = γ(1 − β) = 0.2294 (γ(1 + β) = 4.359) and the other dots crowd toward (away from) it.
    Measured: 0.06 px (the forward dot, minified to a 1.4 px radius: 7 pixels) and 0.03 px."""
    rest = expected(sky, "rest")
    at_rest = dot_positions(sky, rest, rest.coverage(sky.frame("rest")))
    for name, k, sign in (("0.9 at dot 21", 21, 1), ("0.9 away from dot 13", 13, -1)):
        exp = expected(sky, name)
        moving = dot_positions(sky, exp, exp.coverage(sky.frame(name)), min_pixels=5)
        assert k in at_rest and k in moving
        assert _dist(moving[k]["peak"], at_rest[k]["peak"]) <= 0.3
        g = float(optics.gamma(exp.beta))
        d = float(optics.doppler_factor(DOTS[k], exp.beta))
        assert d == pytest.approx(g * (1 - sign * 0.9), rel=1e-12)
        for q in set(at_rest) & set(moving) - {k}:
            closer = (_dist(moving[q]["peak"], moving[k]["peak"])
                      < _dist(at_rest[q]["peak"], at_rest[k]["peak"]))
            assert closer == (sign > 0), (name, q)


def _crossings(values, mask):
    """Per image row: the sub-pixel column where ``values`` changes sign (once) between two
    masked neighbours."""
    out = {}
    for i in range(values.shape[0]):
        v, ok = values[i], mask[i, :-1] & mask[i, 1:]
        j = np.flatnonzero(ok & (np.sign(v[:-1]) != np.sign(v[1:])))
        if len(j) == 1:
            j = int(j[0])
            out[i] = j + 0.5 + v[j] / (v[j] - v[j + 1])
    return out


def ring_measure(sky, img, exp):
    """Rows where the measured brightness ratio and the predicted D cross 1, compared."""
    measured = _crossings(np.log(luminance(img) / luminance(sky.c_sky)), exp.sky)
    predicted = _crossings(np.log(exp.D), exp.sky)
    rows = sorted(set(measured) & set(predicted))
    u = _unit(exp.beta)
    err, angles, duv = [], [], []
    for i in rows:
        err.append(abs(measured[i] - predicted[i]))
        c = measured[i] - 0.5
        j = int(math.floor(c))
        t = c - j
        d = _unit((1 - t) * sky.d_obs[i, j] + t * sky.d_obs[i, j + 1])
        angles.append(math.degrees(math.acos(float(d @ u))))
        rgb = (1 - t) * img[i, j] + t * img[i, j + 1]
        duv.append(float(np.linalg.norm(uv_prime(rgb) - uv_prime(sky.c_sky))))
    return {"rows": len(rows), "crossing error px (max)": max(err, default=math.inf),
            "ring angle deg (mean)": float(np.mean(angles)) if angles else math.nan,
            "ring angle deg (spread)": float(np.ptp(angles)) if angles else math.nan,
            "du'v' at the ring (max)": max(duv, default=math.inf)}


def test_d1_ring_keeps_the_rest_colour(sky):
    """Check 4: where the brightness is the rest brightness, D = 1 (51.19° from the motion at
    β = 0.9) and the colour is the rest colour.  Measured: 0.002 px, 51.186°, Δu'v' 1.4e-5."""
    name = "0.9 at dot 21"
    m = ring_measure(sky, sky.frame(name), expected(sky, name))
    assert m["rows"] >= 60, m
    assert m["crossing error px (max)"] <= 0.05, m
    assert abs(m["ring angle deg (mean)"] - 51.19) <= 0.02, m
    assert m["du'v' at the ring (max)"] <= 5e-5, m


def _blueness(rgb):
    return rgb[..., 2] / rgb[..., 0]


@pytest.mark.parametrize("name", ["0.9 at dot 21", "0.99 in view"])
def test_brightness_and_blueness_rise_toward_the_motion(sky, name):
    """Check 8 (no rainbow ring): along the image row and column through the motion's image,
    on both sides, brightness and B/R rise at every step toward it (sky pixels)."""
    img = sky.frame(name)
    exp = expected(sky, name)
    pc, pr = project(sky.camera, _unit(exp.beta))
    assert 0 <= pc < sky.camera.width and 0 <= pr < sky.camera.height
    i, j = int(pr), int(pc)
    checked = 0
    for rgb, dop, ok in ((img[i], exp.D[i], exp.sky[i]), (img[:, j], exp.D[:, j], exp.sky[:, j])):
        k0 = int(np.argmin(dop))
        for seg in (slice(0, k0 + 1), slice(None, k0 - 1 if k0 else None, -1)):
            y, b, o = luminance(rgb[seg]), _blueness(rgb[seg]), ok[seg]
            pair = o[:-1] & o[1:]
            assert np.all(np.diff(y)[pair] > 0), (name, "brightness")
            assert np.all(np.diff(b)[pair] > 0), (name, "blueness")
            checked += int(pair.sum())
    assert checked >= 150, checked


def test_a_second_velocity_reuses_the_cached_capture(sky):
    sky.frame("rest")
    sky.frame("0.5 side")
    # Whichever of the two this module rendered later (its tests run in any order) reused it.
    later = max([("rest", "all"), ("0.5 side", "all")], key=list(sky.frames).index)
    assert sky.results[later].cache_hit


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------

def report(folder):
    import time

    t0 = time.perf_counter()
    s = Sky(folder)
    print(f"built + ordinary render: {time.perf_counter() - t0:.2f} s; "
          f"dot profile residual {s.profile_residual:.2e}")
    print(f"PSNR at rest: {psnr(s.frame('rest'), s.reference):.2f} dB")
    for t, c in ((T_SKY, s.c_sky), (T_DOT, s.c_dot)):
        du = float(np.linalg.norm(uv_prime(c) - uv_prime(planck_rgb(t))))
        print(f"Blender Blackbody {t:.0f} K vs Planck: du'v' = {du:.2e}")
    for name in VELOCITIES:
        t = time.perf_counter()
        m = measure(s, name)
        print(f"--- {name} [{time.perf_counter() - t:.2f} s]")
        for k, v in m.items():
            print(f"    {k}: {v}")
    for eff in ("geometry", "doppler"):
        m = measure(s, "0.99 oblique", eff)
        print(f"--- 0.99 oblique, {eff}: " + ", ".join(
            f"{k} {v:.3f}" for k, v in m.items() if "px" in k))
    exp = expected(s, "0.99 oblique")
    all_, dop = s.frame("0.99 oblique"), s.frame("0.99 oblique", "doppler")
    ok = np.abs(luminance(all_)) > 1e-30
    err = np.abs(luminance(dop[ok]) / luminance(all_[ok]) / exp.D[ok] ** 5 - 1)
    print(f"doppler/all vs D^5: max rel err {err.max():.2e}")
    print("ring:", ring_measure(s, s.frame("0.9 at dot 21"), expected(s, "0.9 at dot 21")))
    for key, r in s.results.items():
        print(key, {k: round(v, 3) for k, v in r.timings.items()}, "cache hit", r.cache_hit)
    print(f"total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        report(d)
