"""The spectral RGB model (Jakob & Hanika 2019) wired into the compositor groups and the product.

Node level: the "Starbow Lens" and "Starbow Doppler" groups, built with the default basis's
spectral block (``rgb_basis``), are evaluated by Blender's CPU compositor (as in
``tests/test_lens_nodes.py``) and compared with :func:`starbow.addon.core.rgb_model.apply`
(the numpy model, itself tested against colour-science in ``tests/test_rgb_model.py``) on
random colours and Doppler factors, for both models and every effect.  Product level: the
camera property, the frame settings, the command line's ``--rgb-model`` and the fallback to
the tint model.  End to end: a tiny Cycles scene of coloured emitters rendered through the
command line, against an independent reference (colour-science's Jakob 2019 recovery, the
exact shift of the spectrum, the CIE 1931 CMFs).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
from dataclasses import replace
from pathlib import Path

import bpy
import numpy as np
import pytest

from starbow.addon.core import lut as lut_mod
from starbow.addon.core import optics, remap, rgb_model, settings
from starbow.addon.core.camera import CameraModel
from starbow.node_groups import doppler, images, lens
from support import HELPERS
from support.compositor_harness import Compositor, euler_matrix, make_maps, unit
from support.images import read_rgba
from support.run import gpu_compositor_probe, job, jobs_main, run_script, starbow
from support.run import python as run_python

ROOT = Path(__file__).resolve().parents[1]
T0 = 6504.0


@pytest.fixture(scope="module")
def table():
    return rgb_model.load_table("Linear Rec.709")


@pytest.fixture(scope="module")
def planck():
    """Three bases, the default one (6504 K) in the middle; 1500 K has a cross term."""
    return lut_mod.build_lut([1500.0, T0, 12000.0])


@pytest.fixture(scope="module")
def planck_cross():
    """A default basis *with* a cross term: a made-up flagged channel, so that the ρ_Y(D)
    cross part of the node graph is exercised (no real 6504 K basis is flagged)."""
    base = lut_mod.build_lut([T0])
    cross = np.array(base.cross, dtype=np.float64) + 0.05 * base.ratio[..., ::-1]  # smooth in D
    flagged = np.ones_like(base.flagged, dtype=bool)
    return replace(base, cross=cross, flagged=flagged)


def random_colours(h, w, seed=0):
    """Saturated, pastel, near-white, out-of-gamut (negative) and black pixels."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(0.0, 2.0, (h, w, 3)) * rng.uniform(0.0, 1.0, (h, w, 1)) ** 2
    sat = rng.uniform(0, 1, (h, w)) < 0.3
    c[sat, rng.integers(0, 3, sat.sum())] *= 20.0
    neg = rng.uniform(0, 1, (h, w)) < 0.1
    c[neg, 2] = -0.2
    c[0, 0] = 0.0
    return c.astype(np.float32)


def render_doppler(path, channels, camera, beta, planck, effects="all", exposure=0.0,
                   model="spectral", rgb_basis=None, table=None, device="CPU"):
    """Composite the Doppler group on per-pixel channels; (H, W, 4), top row first."""
    group = doppler.build_doppler_group(len(channels),
                                        cross_terms=list(planck.flagged.any(axis=1)),
                                        rgb_basis=rgb_basis)
    comp = Compositor(camera.width, camera.height, device)
    try:
        node = comp.node("CompositorNodeGroup")
        node.node_tree = group
        for j, c in enumerate(channels):
            comp.link(comp.image(images.new_float_image(f"Test Channel {j}", c)),
                      node.inputs[f"Basis {j}"])
        comp.link(comp.image(images.new_lut_image(planck, "Test LUT", pack=False)),
                  node.inputs["LUT"])
        if rgb_basis is not None:
            comp.link(comp.image(images.new_rgb_table_image(table, "Test RGB", pack=False)),
                      node.inputs["RGB Table"])
        doppler.set_doppler_inputs(node, doppler.doppler_inputs(
            camera, beta, planck, effects, exposure,
            rgb_table=table if rgb_basis is not None else None, rgb_model=model))
        return comp.render(path, node.outputs["Image"])
    finally:
        comp.close()


def render_lens_rgb(path, maps, camera, beta, planck, effects="all", exposure=0.0,
                    model="spectral", rgb_basis=None, table=None, output="Image", device="CPU"):
    group = lens.build_lens_group(len(maps), cross_terms=list(planck.flagged.any(axis=1)),
                                  rgb_basis=rgb_basis)
    comp = Compositor(camera.width, camera.height, device)
    try:
        node = comp.node("CompositorNodeGroup")
        node.node_tree = group
        for j, m in enumerate(maps):
            comp.link(comp.image(images.new_float_image(f"Test Map {j}", m)),
                      node.inputs[f"Basis {j}"])
        comp.link(comp.image(images.new_canvas_image(camera.width, camera.height, "Canvas")),
                  node.inputs["Canvas"])
        comp.link(comp.image(images.new_lut_image(planck, "Test LUT", pack=False)),
                  node.inputs["LUT"])
        if rgb_basis is not None:
            comp.link(comp.image(images.new_rgb_table_image(table, "Test RGB", pack=False)),
                      node.inputs["RGB Table"])
        lens.set_lens_inputs(node, lens.lens_inputs(
            camera, beta, planck, effects, exposure, "Bilinear",
            rgb_table=table if rgb_basis is not None else None, rgb_model=model))
        return comp.render(path, node.outputs[output])
    finally:
        comp.close()


#: Float32 node graph against the float64 model, relative to the pixel's scale
#: (:func:`pixel_error`), over D from 0.044 to 11 (β = 0.999) and random colours, saturated
#: (up to 40), black and out of gamut (measured: 1.1e-4 at β = 0.999, 7e-5 at β = 0.9, 2e-5
#: with the tint model).
TOL = 2e-4


def pixel_error(got, ref, tint=None):
    """Max error relative to the pixel's scale: its largest component, or the largest of the
    tint model's (``tint``) where that is larger (floor: 1e-6 of the image's largest).

    The spectral model adds a term to the tint model's; where the two nearly cancel (a
    saturated green redshifted to D = 2.8 keeps 1e-7 of its brightness), float32 rounding of
    either term is the error that remains, so it is judged against the terms' size, not the
    (near-black) result's.
    """
    ref = np.asarray(ref, dtype=np.float64)
    scale = np.max(np.abs(ref), axis=-1, keepdims=True)
    if tint is not None:
        scale = np.maximum(scale, np.max(np.abs(tint), axis=-1, keepdims=True))
    floor = 1e-6 * float(scale.max())
    return float(np.max(np.abs(got - ref) / np.maximum(scale, floor)))


def doppler_reference(channels, d, planck, j, model, effects, exposure, table):
    """Σ_k basis k's term (rgb_model.apply for the default basis j, the LUT for the others)."""
    out = 0.0
    for k, c in enumerate(channels):
        if k == j:
            out = out + rgb_model.apply(c, d, planck, j, model, effects, table)
        else:
            one = lut_mod.DopplerLUT.apply  # the LUT's own term of basis k alone
            cs = np.zeros((planck.n_basis,) + c.shape)
            cs[k] = c
            out = out + one(planck, cs, d, effects)
    return out * 2.0 ** exposure


# --------------------------------------------------------------------------------------------
# The atlas and the inputs
# --------------------------------------------------------------------------------------------


def test_atlas_layout_and_border(table):
    a = images.rgb_table_atlas(table)
    n, s = table.n_chroma, table.n_chroma + 2
    cols = a.shape[1] // s
    assert cols * s == a.shape[1] and np.all(a[..., 3] == 1.0)
    for m in (0, 1, table.center_index, table.n_d - 1):
        ty, tx = divmod(m, cols)
        tile = a[ty * s:(ty + 1) * s, tx * s:(tx + 1) * s, :3]
        np.testing.assert_array_equal(tile[1:-1, 1:-1], table.delta[m].transpose(1, 0, 2))
        np.testing.assert_array_equal(tile[0, 1:-1], table.delta[m, :, 0])  # bottom border
        np.testing.assert_array_equal(tile[1:-1, -1], table.delta[m, n - 1, :])  # right
    assert np.all(a[..., :3][table.center_index // cols * s:][:s, :][
        :, table.center_index % cols * s:][:, :s] == 0.0)


def test_atlas_docstring_example_runs():
    import doctest

    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(images) if t.examples]
    assert any(t.name.endswith("rgb_table_atlas") for t in tests)
    for t in tests:
        runner.run(t)
    assert runner.failures == 0


def test_rgb_inputs(table, planck):
    v = lens.rgb_inputs(table, "tint")
    assert v["RGB Model"] == "Tint" and v["RGB D Nodes"] == table.n_d == table.delta.shape[0]
    assert v["RGB Chroma Nodes"] == table.n_chroma == table.delta.shape[1]
    np.testing.assert_allclose(v["RGB Rest White"], table.rest_white)
    assert lens.rgb_inputs(table)["RGB Model"] == "Spectral"  # the default model
    with pytest.raises(ValueError, match="rgb model"):
        lens.rgb_inputs(table, "rainbow")
    rec2020 = lut_mod.build_lut([T0], working_space="Linear Rec.2020")
    cam = CameraModel(8, 8)
    with pytest.raises(ValueError, match="RGB table is for"):
        lens.lens_inputs(cam, (0, 0, 0), rec2020, rgb_table=table)


def test_settings_models_are_the_cores():
    assert settings.RGB_MODELS == rgb_model.MODELS
    assert tuple(lens.RGB_MODEL_ITEMS) == rgb_model.MODELS


def test_group_interface_has_the_rgb_panel_only_when_asked():
    plain = doppler.build_doppler_group(2, name="Starbow Test Plain")
    rgb = doppler.build_doppler_group(2, name="Starbow Test RGB", rgb_basis=1)
    names = lambda t: {i.name for i in t.interface.items_tree}  # noqa: E731
    assert "RGB Model" not in names(plain)
    assert {"RGB Model", "RGB Table", "RGB Rest White", "RGB Warp", "RGB t max",
            "RGB D Nodes", "RGB Chroma Nodes"} <= names(rgb)
    assert rgb.interface.items_tree["RGB Model"].default_value == "Spectral"
    # the defaults are the shipped table's (a group used without lens_inputs still works)
    table = rgb_model.load_table("Linear Rec.709")
    v = lens.rgb_inputs(table)
    for key in ("RGB Rest White", "RGB Warp", "RGB t max", "RGB D Nodes", "RGB Chroma Nodes"):
        np.testing.assert_allclose(rgb.interface.items_tree[key].default_value, v[key],
                                   rtol=1e-6, err_msg=key)
    with pytest.raises(ValueError, match="basis index"):
        doppler.build_doppler_group(2, name="Starbow Test Bad", rgb_basis=2)
    for t in (plain, rgb):
        bpy.data.node_groups.remove(t)


# --------------------------------------------------------------------------------------------
# The groups against rgb_model.apply
# --------------------------------------------------------------------------------------------

DOPPLER_CASES = [
    # id, beta, effects, exposure, model
    ("all-0.9", ("right", 0.9), "all", 0.0, "spectral"),
    ("doppler-0.6", ("view", -0.6), "doppler", 1.0, "spectral"),
    ("geometry", ("view", 0.5), "geometry", 0.0, "spectral"),
    ("tint-all", ("right", 0.9), "all", -0.5, "tint"),
    ("tint-doppler", ("view", 0.6), "doppler", 0.0, "tint"),
    ("extreme-0.999", ("view", 0.999), "all", 0.0, "spectral"),
]


def _beta(spec, rot):
    axis = {"right": rot[:, 0], "view": -rot[:, 2]}[spec[0]]
    return spec[1] * axis


@pytest.mark.parametrize("case", DOPPLER_CASES, ids=[c[0] for c in DOPPLER_CASES])
def test_doppler_group_matches_rgb_model(tmp_path, table, planck, case):
    _, beta_spec, effects, exposure, model = case
    rot = euler_matrix(1.3, 0.1, 0.5)
    camera = CameraModel(48, 32, lens=12.0, rotation=rot)
    beta = _beta(beta_spec, rot)
    chans = [random_colours(32, 48, k) for k in range(3)]
    got = render_doppler(tmp_path / "d.exr", chans, camera, beta, planck, effects, exposure,
                         model, rgb_basis=1, table=table)
    d = optics.doppler_factor(camera.world_directions(), beta)
    c64 = [c.astype(np.float64) for c in chans]
    ref = doppler_reference(c64, d, planck, 1, model, effects, exposure, table)
    tint = doppler_reference(c64, d, planck, 1, "tint", effects, exposure, table)
    assert np.all(np.isfinite(got))
    err = pixel_error(got[..., :3], ref, tint)
    assert err < TOL, f"max relative error {err:.3g}"
    if model == "spectral" and effects != "geometry":  # the spectral term is really there
        assert pixel_error(tint, ref, tint) > 1e-2


def test_doppler_group_cross_part_of_the_white_ratio(tmp_path, table, planck_cross):
    rot = euler_matrix(1.5, 0.0, 0.2)
    camera = CameraModel(40, 24, lens=12.0, rotation=rot)
    beta = 0.8 * rot[:, 0]
    chans = [random_colours(24, 40, 7)]
    got = render_doppler(tmp_path / "c.exr", chans, camera, beta, planck_cross, "all", 0.0,
                         "spectral", rgb_basis=0, table=table)
    d = optics.doppler_factor(camera.world_directions(), beta)
    c64 = [chans[0].astype(np.float64)]
    ref = doppler_reference(c64, d, planck_cross, 0, "spectral", "all", 0.0, table)
    tint = doppler_reference(c64, d, planck_cross, 0, "tint", "all", 0.0, table)
    assert pixel_error(got[..., :3], ref, tint) < TOL


@pytest.mark.parametrize("effects,model", [("all", "spectral"), ("doppler", "spectral"),
                                           ("all", "tint"), ("geometry", "spectral")])
def test_lens_group_matches_rgb_model(tmp_path, table, planck, effects, model):
    rot = euler_matrix(1.2, 0.2, -0.4)
    camera = CameraModel(48, 32, lens=14.0, rotation=rot)
    beta = 0.8 * unit(rot[:, 0] - 0.5 * rot[:, 2])
    rng = np.random.default_rng(3)
    maps = make_maps(3)
    maps[1] = (maps[1] * rng.uniform(0.0, 1.0, (1, 1, 3)) ** 3 * 4).astype(np.float32)
    got = render_lens_rgb(tmp_path / "l.exr", maps, camera, beta, planck, effects, 0.5, model,
                          rgb_basis=1, table=table)
    # The sampled default-basis colours and D, from the numpy lens.
    c1 = remap.relativistic_image([maps[1]], camera, beta, effects="geometry")
    d = optics.doppler_factor(camera.world_directions(), beta)
    tint = remap.relativistic_image(maps, camera, beta, planck, effects, 0.5)
    ref = tint + 2.0 ** 0.5 * (rgb_model.apply(c1, d, planck, 1, model, effects, table)
                               - rgb_model.apply(c1, d, planck, 1, "tint", effects, table))
    err = pixel_error(got[..., :3], ref, tint)
    assert err < TOL, f"max relative error {err:.3g}"


@pytest.mark.parametrize("group", ["lens", "doppler"])
def test_rest_is_the_tint_output_bit_for_bit(tmp_path, table, planck, group):
    """β = 0: D = 1, the table's centre tile is exactly 0: the spectral output is the tint
    output and the plain group's (no RGB block) bit for bit."""
    camera = CameraModel(40, 24, lens=20.0, rotation=euler_matrix(1.0, 0.3, -2.0))
    out = {}
    for key, basis, model in (("plain", None, "spectral"), ("tint", 1, "tint"),
                              ("spectral", 1, "spectral")):
        if group == "lens":
            out[key] = render_lens_rgb(tmp_path / f"{key}.exr", make_maps(3), camera,
                                       (0, 0, 0), planck, model=model, rgb_basis=basis,
                                       table=table)
        else:
            out[key] = render_doppler(tmp_path / f"{key}.exr",
                                      [random_colours(24, 40, k) for k in range(3)], camera,
                                      (0, 0, 0), planck, model=model, rgb_basis=basis,
                                      table=table)
    np.testing.assert_array_equal(out["spectral"], out["tint"])
    np.testing.assert_array_equal(out["tint"], out["plain"])


def _gpu_job(out):
    """Subprocess body: both groups' spectral block on both compositor devices, and the
    references, saved."""
    table = rgb_model.load_table("Linear Rec.709")
    planck = lut_mod.build_lut([1500.0, T0, 12000.0])
    rot = euler_matrix(1.3, 0.1, 0.5)
    cam = CameraModel(48, 32, lens=12.0, rotation=rot)
    beta = 0.9 * rot[:, 0]
    chans = [random_colours(32, 48, k) for k in range(3)]
    maps = make_maps(3)
    for dev in ("CPU", "GPU"):
        np.save(f"{out}/doppler_{dev}.npy", render_doppler(
            f"{out}/d_{dev}.exr", chans, cam, beta, planck, rgb_basis=1, table=table,
            device=dev))
        np.save(f"{out}/lens_{dev}.npy", render_lens_rgb(
            f"{out}/l_{dev}.exr", maps, cam, beta, planck, rgb_basis=1, table=table,
            device=dev))
    d = optics.doppler_factor(cam.world_directions(), beta)
    c64 = [c.astype(np.float64) for c in chans]
    np.save(f"{out}/doppler_ref.npy", doppler_reference(c64, d, planck, 1, "spectral", "all",
                                                         0.0, table))
    np.save(f"{out}/doppler_tint.npy", doppler_reference(c64, d, planck, 1, "tint", "all",
                                                          0.0, table))
    print("DONE")


def test_cpu_and_gpu_compositor_devices_agree(tmp_path):
    """The spectral block on the GPU compositor device gives the CPU's image (and the
    reference).  Where Blender runs the GPU device on the CPU (Mesa's llvmpipe here), this
    checks the GPU code path's nodes and texel conventions, not a GPU's texture filtering."""
    gpu_compositor_probe(tmp_path)
    p = job(__file__, "gpu", tmp_path, timeout=600, cwd=str(ROOT))
    assert p.returncode == 0 and "DONE" in p.stdout, (p.stderr or p.stdout)[-2000:]
    ref = np.load(tmp_path / "doppler_ref.npy")
    tint = np.load(tmp_path / "doppler_tint.npy")
    for name in ("doppler", "lens"):
        cpu = np.load(tmp_path / f"{name}_CPU.npy")[..., :3]
        gpu = np.load(tmp_path / f"{name}_GPU.npy")[..., :3]
        assert np.all(np.isfinite(gpu))
        assert pixel_error(gpu, cpu) < TOL, name
    gpu = np.load(tmp_path / "doppler_GPU.npy")[..., :3]
    assert pixel_error(gpu, ref, tint) < TOL


# --------------------------------------------------------------------------------------------
# Resolving the model: the fallback to tint, with one warning line
# --------------------------------------------------------------------------------------------


def test_rgb_choice_and_its_fallbacks():
    from starbow.addon.blender import frame
    from starbow.addon.core.errors import StarbowError

    temps = [3000.0, T0]
    ok = frame.rgb_choice("spectral", temps, T0, "Linear Rec.709")
    assert (ok.model, ok.basis, ok.warning) == ("spectral", 1, None)
    assert ok.table is rgb_model.load_table("Linear Rec.709")
    tint = frame.rgb_choice("tint", temps, T0, "Linear Rec.709")
    assert (tint.model, tint.basis, tint.table, tint.warning) == ("tint", None, None, None)
    # No default basis in the frame: no RGB content, nothing to say.
    none = frame.rgb_choice("spectral", [3000.0], T0, "Linear Rec.709")
    assert none.table is None and none.warning is None
    # Another default temperature than the table's: tint, with the reason.
    hot = frame.rgb_choice("spectral", [5000.0], 5000.0, "Linear Rec.709")
    assert hot.model == "tint" and hot.table is None
    assert "6504 K" in hot.warning and "5000 K" in hot.warning and "\n" not in hot.warning
    for space in [s for s in ("Linear Rec.2020", "ACEScg") if s not in rgb_model.SHIPPED_SPACES]:
        w = frame.rgb_choice("spectral", temps, T0, space)
        assert w.model == "tint" and w.table is None and space in w.warning
    with pytest.raises(StarbowError, match="RGB model"):
        frame.rgb_choice("rainbow", temps, T0)


# --------------------------------------------------------------------------------------------
# End to end: the command line on coloured emitters, against colour-science
# --------------------------------------------------------------------------------------------


def _have_scipy() -> bool:
    try:  # colour-science leaves a stand-in "scipy" (no __spec__) where SciPy is missing
        return importlib.util.find_spec("scipy.optimize") is not None
    except (ImportError, ValueError):
        return False


#: Reflectance-like colours (max q = c/u of 0.5, the table's fitting brightness) of the four
#: sky quadrants (tests/helpers/make_rgb_scene.py).
QUADRANT_COLOURS = [(0.5, 0.1, 0.05), (0.1, 0.5, 0.2), (0.08, 0.15, 0.5), (0.5, 0.4, 0.08)]
#: β along the view axis: D from 0.72 (ahead) to 1.39 (behind).
E2E_BETA = (0.0, 0.32, 0.0)
#: Stated tolerances of the product against colour-science's recovery + exact shift, ΔE2000
#: relative to a white reflector at the same D, 0.72 ≤ D ≤ 1.39, the reference's ρ constant
#: beyond 360-830 nm as the tables'.  Measured (colour-science 0.4.7, cubemap and direct alike,
#: 43 x 43 x 65 tables): median 0.37, worst 2.2 (with the quadratic extrapolation before
#: issue #14's fix, against the same quadratic reference: 0.37 and 5.1; the worst is the
#: table's own interpolation error between fits near the gamut edge, tests/test_rgb_model.py,
#: not the wiring: the node output equals rgb_model.apply to 1e-4).  The tint model: median 22.
E2E_MEDIAN, E2E_MAX = 1.0, 5.0


@pytest.fixture(scope="module")
def rgb_scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("rgb_scene")
    run_python(os.path.join(HELPERS, "make_rgb_scene.py"), d / "rgb_sky.blend",
               json.dumps(QUADRANT_COLOURS))
    return d / "rgb_sky.blend"


@pytest.fixture(scope="module")
def e2e_renders(rgb_scene, tmp_path_factory):
    """Cubemap (full capture, 32-px faces) and direct renders under both models, and rest."""
    d = tmp_path_factory.mktemp("rgb_renders")
    out = {}
    for method in ("cubemap", "direct"):
        for model, beta in (("tint", E2E_BETA), ("spectral", E2E_BETA),
                            ("spectral", (0.0, 0.0, 0.0)), ("tint", (0.0, 0.0, 0.0))):
            key = (method, model, beta == E2E_BETA)
            path = d / f"{method}_{model}_{int(key[2])}.exr"
            extra = ("--capture", "full", "--face-size", "32") if method == "cubemap" else ()
            p = starbow("render", rgb_scene, "--output", path, "--velocity", *beta,
                            "--method", method, "--rgb-model", model, *extra)
            assert p.returncode == 0, p.stderr[-2000:]
            assert "warning" not in p.stderr, p.stderr
            out[key] = read_rgba(path)[..., :3].astype(np.float64)
    return out


def _e2e_geometry():
    """Each pixel's D, its quadrant (the rest direction's signs of x and z) and whether it is
    clear of the quadrant edges (6°, two map texels at 32-px faces)."""
    cam = CameraModel(64, 32, projection="EQUIRECT", rotation=euler_matrix(math.pi / 2, 0, 0))
    d_obs = cam.world_directions()
    d = optics.doppler_factor(d_obs, E2E_BETA)
    rest = optics.aberrate(d_obs, E2E_BETA)
    quadrant = (rest[..., 0] > 0).astype(int) + 2 * (rest[..., 2] > 0).astype(int)
    m = math.sin(math.radians(6.0))
    clear = (np.abs(rest[..., 0]) > m) & (np.abs(rest[..., 2]) > m)
    return d, quadrant, clear


def _colour_science_reference(d, quadrant):
    """Observed linear BT.709 RGB of each pixel and a white reflector's XYZ at its D.

    Independent of Starbow: colour-science's Jakob 2019 fit of the quadrant's reflectance
    q = c/u (scaled to max 0.5, the convention of tools/gen_rgb_tables.py) under its Planck
    law at T0 (5-nm fit grid, as the generator), the exact shift L_obs(λ) = ρ(λ/D) B(λ, T0/D)
    at 1 nm with ρ constant beyond its 360-830 nm range (colour-science's default 'Constant'
    extrapolator, as the tables), its CIE 1931 CMFs and BT.709 matrix; the illuminant at unit
    luminance at rest.
    """
    import warnings

    import colour
    from colour.recovery.jakob2019 import find_coefficients_Jakob2019

    bt709 = colour.RGB_COLOURSPACES["ITU-R BT.709"]
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(
        colour.SpectralShape(360, 830, 1))
    wl, cmf = cmfs.wavelengths, cmfs.values
    b0 = colour.colorimetry.planck_law(wl * 1e-9, T0)
    y_b = b0 @ cmf[:, 1]
    u = bt709.matrix_XYZ_to_RGB @ (b0 @ cmf / y_b)
    shape5 = colour.SpectralShape(360, 830, 5)
    cmfs5 = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(shape5)
    ill = colour.sd_blackbody(T0, shape5)
    fits = []
    for c in QUADRANT_COLOURS:
        q = np.asarray(c) / u
        scale = q.max() / 0.5
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            coef, _ = find_coefficients_Jakob2019(bt709.matrix_RGB_to_XYZ @ (q / scale * u),
                                                  cmfs5, ill)
        sd = colour.recovery.sd_Jakob2019(coef, cmfs.shape)
        sd.extrapolator_kwargs = {"method": "Constant", "left": None, "right": None}
        fits.append((sd, scale))
    rgb = np.zeros(d.shape + (3,))
    white = np.zeros(d.shape + (3,))
    for idx in np.ndindex(d.shape):
        sd, scale = fits[quadrant[idx]]
        rho = sd[wl / d[idx]]  # colour-science's spectrum at λ/D, constant outside its range
        b = colour.colorimetry.planck_law(wl * 1e-9, T0 / d[idx])  # = D⁻⁵ B(λ/D, T0)
        rgb[idx] = scale * bt709.matrix_XYZ_to_RGB @ ((rho * b) @ cmf / y_b)
        white[idx] = b @ cmf / y_b
    return rgb, white


def _delta_e_rel_white(rgb_test, rgb_ref, white_xyz):
    import colour

    m = colour.RGB_COLOURSPACES["ITU-R BT.709"].matrix_RGB_to_XYZ
    s = 1.0 / white_xyz[..., 1:2]
    xy_n = colour.XYZ_to_xy(white_xyz)
    lab = [colour.XYZ_to_Lab((x @ m.T) * s, xy_n) for x in (rgb_test, rgb_ref)]
    return colour.delta_E(lab[0], lab[1], method="CIE 2000")


@pytest.mark.skipif(importlib.util.find_spec("colour") is None or not _have_scipy(),
                    reason="the reference needs colour-science and SciPy")
@pytest.mark.parametrize("method", ["cubemap", "direct"])
def test_end_to_end_against_colour_science(e2e_renders, method):
    d, quadrant, clear = _e2e_geometry()
    assert d.min() < 0.73 and d.max() > 1.38 and clear.sum() > 1000
    ref, white = _colour_science_reference(d, quadrant)
    spectral = e2e_renders[(method, "spectral", True)]
    tint = e2e_renders[(method, "tint", True)]
    de = _delta_e_rel_white(spectral, ref, white)[clear]
    de_tint = _delta_e_rel_white(tint, ref, white)[clear]
    msg = f"spectral ΔE2000 median {np.median(de):.3g} max {de.max():.3g}; " \
          f"tint median {np.median(de_tint):.3g}"
    assert np.median(de) < E2E_MEDIAN and de.max() < E2E_MAX, msg
    assert np.median(de_tint) > 10 * E2E_MEDIAN, msg  # the test tells the models apart


@pytest.mark.parametrize("method", ["cubemap", "direct"])
def test_cli_models_tint_is_the_old_output_and_spectral_moves_hues(e2e_renders, method):
    d, quadrant, clear = _e2e_geometry()
    tint = e2e_renders[(method, "tint", True)]
    spectral = e2e_renders[(method, "spectral", True)]
    # tint: the Planck basis's LUT on the rest colour, as before the spectral model existed
    c = np.asarray(QUADRANT_COLOURS)[quadrant]
    old = lut_mod.build_lut([T0]).apply(c[None], d)
    # direct: measured 4e-6; cubemap: 2e-3 (the cube faces → equirect map → lens resampling
    # blends in up to 0.2 % of a neighbouring quadrant near the map's seam)
    assert pixel_error(tint[clear], old[clear]) < (1e-4 if method == "direct" else 5e-3)
    # rest: both models are the plain render, bit for bit
    np.testing.assert_array_equal(e2e_renders[(method, "spectral", False)],
                                  e2e_renders[(method, "tint", False)])
    # spectral: red ahead (D < 0.85) turns toward yellow (more green per red than tint), blue
    # behind (D > 1.2) toward cyan (more green per blue).
    red = clear & (quadrant == 0) & (d < 0.85)
    blue = clear & (quadrant == 2) & (d > 1.2)
    assert red.sum() > 20 and blue.sum() > 20
    g_r = lambda im, sel: im[sel][:, 1] / im[sel][:, 0]  # noqa: E731
    g_b = lambda im, sel: im[sel][:, 1] / im[sel][:, 2]  # noqa: E731
    assert np.all(g_r(spectral, red) > 1.2 * g_r(tint, red))
    assert np.all(g_b(spectral, blue) > 1.2 * g_b(tint, blue))


def test_cli_bad_rgb_model_is_one_line(rgb_scene, tmp_path):
    p = starbow("render", rgb_scene, "--output", tmp_path / "o.exr", "--rgb-model", "hue")
    assert p.returncode == 2
    lines = [line for line in p.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("starbow: error: ") and "--rgb-model" in \
        lines[0], p.stderr
    assert not (tmp_path / "o.exr").exists()


def test_cli_falls_back_to_tint_with_one_warning(tmp_path):
    """A default temperature other than the table's 6504 K: the spectral model cannot apply;
    the frame renders with the tint model and says why in one line."""
    blend = tmp_path / "warm.blend"
    run_python(os.path.join(HELPERS, "make_rgb_scene.py"), blend, json.dumps(QUADRANT_COLOURS),
               "5000")
    out = {}
    for model in ("spectral", "tint"):
        p = starbow("render", blend, "--output", tmp_path / f"{model}.exr", "--velocity",
                        *E2E_BETA, "--method", "direct", "--rgb-model", model)
        assert p.returncode == 0, p.stderr[-2000:]
        warnings = [line for line in p.stderr.splitlines() if "warning" in line]
        if model == "spectral":
            assert len(warnings) == 1, p.stderr
            assert warnings[0].startswith("starbow: warning: frame 1: the spectral RGB model "
                                          "needs the default temperature 6504 K"), warnings
            assert "5000 K" in warnings[0] and "tint" in warnings[0]
        else:
            assert warnings == [], p.stderr
        out[model] = read_rgba(tmp_path / f"{model}.exr")
    np.testing.assert_array_equal(out["spectral"], out["tint"])
    assert out["tint"][..., :3].max() > 0.01  # not a black image


# --------------------------------------------------------------------------------------------
# The camera setting, the panel row and the Set Up Compositor operator
# --------------------------------------------------------------------------------------------

UI = '''
import starbow
from starbow.addon.blender import pipeline
from starbow.addon.core import rgb_model
from starbow.addon.ui import op_setup_compositor as osc
from starbow.addon.ui import panel

blend, out = sys.argv[1], sys.argv[2]
starbow.register()
bpy.ops.wm.open_mainfile(filepath=blend)
scene = bpy.context.scene
exr_output(scene)
cam = scene.camera
s = cam.starbow
s.capture, s.face_size, s.samples = "full", 32, 1
s.velocity_mode, s.velocity = "WORLD", (0.0, 0.32, 0.0)
r = {"default": s.rgb_model, "items": [i.identifier for i in
                                       s.bl_rna.properties["rgb_model"].enum_items]}

class Layout:
    """Records the properties the panel draws and whether their row is active."""
    def __init__(self, log, active=True):
        self.log, self.active = log, active
    def __getattr__(self, name):
        return lambda *a, **k: None
    def _child(self, **k):
        return Layout(self.log, self.active)
    box = row = column = _child
    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)
    def prop(self, data, name, **k):
        self.log.append([name, bool(self.active)])

class PanelContext:
    def __init__(self):
        self.scene, self.object, self.camera = scene, cam, cam.data

def draw():
    log = []
    stub = type("PanelStub", (), {})()
    stub.layout = Layout(log)
    panel.STARBOW_PT_camera.draw(stub, PanelContext())
    return [p for p in log if p[0] == "rgb_model"]

class Op:
    viewport = False
    def __init__(self):
        self.reports = []
    def report(self, kind, message):
        self.reports.append([sorted(kind)[0], message])

def setup():
    op = Op()
    res = osc.STARBOW_OT_setup_compositor.execute(op, bpy.context)
    tree = scene.compositing_node_group
    node = tree.nodes["Starbow Lens"]
    img = tree.nodes.get("Starbow RGB Table")
    return dict(result=sorted(res), reports=op.reports, tree_model=tree["starbow_rgb_model"],
                menu=node.inputs["RGB Model"].default_value if "RGB Model" in node.inputs
                else None,
                table_packed=img is not None and img.image.packed_file is not None)

r["panel_spectral"] = draw()
try:
    s.rgb_model = "hue"
    r["bad"] = "accepted"
except TypeError as e:
    r["bad"] = str(e).splitlines()[0]

r["setup_spectral"] = setup()
f12_spectral = f12(scene, os.path.join(out, "f12_spectral.exr"))
fs = dict(face_size=32, samples=1, capture="full")
pipeline.render_frame(scene, 1, os.path.join(out, "cam.exr"), pipeline.FrameSettings(**fs))
cam_spectral = read_rgb(os.path.join(out, "cam.exr"))
pipeline.render_frame(scene, 1, os.path.join(out, "over.exr"),
                      pipeline.FrameSettings(rgb_model="tint", **fs))
override_tint = read_rgb(os.path.join(out, "over.exr"))
r["f12_vs_pipeline_spectral"] = float(np.abs(f12_spectral - cam_spectral).max()
                                      / cam_spectral.max())

s.rgb_model = "tint"
r["setup_tint"] = setup()
f12_tint = f12(scene, os.path.join(out, "f12_tint.exr"))
pipeline.render_frame(scene, 1, os.path.join(out, "cam_tint.exr"), pipeline.FrameSettings(**fs))
cam_tint = read_rgb(os.path.join(out, "cam_tint.exr"))
r["override_is_camera_tint"] = bool(np.array_equal(override_tint, cam_tint))
r["f12_vs_pipeline_tint"] = float(np.abs(f12_tint - cam_tint).max() / cam_tint.max())
r["spectral_vs_tint"] = float(np.abs(cam_spectral - cam_tint).max() / cam_tint.max())

s.rgb_model = "spectral"
s.default_temperature = 5000.0
r["panel_warm"] = draw()
r["setup_warm"] = setup()
report(**r)
'''


def test_camera_setting_panel_and_setup_compositor(rgb_scene, tmp_path):
    shutil.copy(rgb_scene, tmp_path / "rgb_sky.blend")
    out = tmp_path / "out"
    out.mkdir()
    r, p = run_script(tmp_path, "rgb_ui", UI, tmp_path / "rgb_sky.blend", out, timeout=600)
    assert r["default"] == rgb_model.DEFAULT_MODEL == "spectral"
    assert set(r["items"]) == set(rgb_model.MODELS) and len(r["items"]) == 2
    assert r["panel_spectral"] == [["rgb_model", True]]
    assert "hue" in r["bad"] and r["bad"] != "accepted"
    sp = r["setup_spectral"]
    assert sp["result"] == ["FINISHED"] and sp["menu"] == "Spectral" and sp["table_packed"]
    assert sp["tree_model"] == "spectral" and not [m for m in sp["reports"]
                                                   if m[0] == "WARNING" and "RGB" in m[1]]
    assert r["f12_vs_pipeline_spectral"] < 1e-5  # F12 from the set-up is the command line's
    tint = r["setup_tint"]
    assert tint["menu"] is None and not tint["table_packed"] and tint["tree_model"] == "tint"
    assert r["f12_vs_pipeline_tint"] < 1e-5
    assert r["override_is_camera_tint"]  # FrameSettings.rgb_model overrides the camera's
    assert r["spectral_vs_tint"] > 0.05
    # 5000 K: the row is greyed out and set-up falls back to tint with one warning
    assert r["panel_warm"] == [["rgb_model", False]]
    warm = r["setup_warm"]
    assert warm["result"] == ["FINISHED"] and warm["menu"] is None
    rgb_warnings = [m for m in warm["reports"] if "spectral RGB model" in m[1]]
    assert len(rgb_warnings) == 1 and rgb_warnings[0][0] == "WARNING", warm["reports"]
    assert "6504 K" in rgb_warnings[0][1] and "\\n" not in rgb_warnings[0][1]
    assert "Traceback" not in p.stderr


LIVE = r'''
import starbow
from starbow.addon.blender import compat
from starbow.addon.blender import live as op_live
starbow.register()
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
scene = bpy.context.scene
exr_output(scene)
cam = scene.camera
cam.starbow.live_face_size, cam.starbow.live_samples = 16, 1
renders = []
bpy.app.handlers.render_pre.append(lambda sc, *a: renders.append(sc.camera.name))

def state():
    tree = compat.compositor_group(scene)
    node = tree.nodes["Starbow Lens"]
    return dict(model=tree.get("starbow_rgb_model"), table="Starbow RGB Table" in tree.nodes,
                menu=node.inputs["RGB Model"].default_value if "RGB Model" in node.inputs
                else None)

r = {}
cam.starbow.live = True
s = op_live.session_for(scene)
steps = [s.tick() for _ in range(8)]
r["steps"] = steps
r["spectral"] = state()
n = len(renders)
cam.starbow.rgb_model = "tint"
r["tint_step"] = s.tick()
r["tint"] = state()
cam.starbow.rgb_model = "spectral"
r["back_step"] = s.tick()
r["back"] = state()
r["renders_after_capture"] = len(renders) - n
cam.starbow.live = False
report(**r)
'''


def test_live_preview_follows_the_rgb_model(rgb_scene, tmp_path):
    shutil.copy(rgb_scene, tmp_path / "rgb_sky.blend")
    r, p = run_script(tmp_path, "rgb_live", LIVE, tmp_path / "rgb_sky.blend", timeout=600)
    assert "done" in r["steps"], r["steps"]
    assert r["spectral"] == {"model": "spectral", "table": True, "menu": "Spectral"}
    assert r["tint_step"] == "cached" and r["back_step"] == "cached"
    assert r["tint"] == {"model": "tint", "table": False, "menu": None}
    assert r["back"] == r["spectral"]
    assert r["renders_after_capture"] == 0  # rebuilt from the same map, nothing captured
    assert "Traceback" not in p.stderr


if __name__ == "__main__":
    jobs_main({"gpu": _gpu_job})
