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
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
OpenEXR = pytest.importorskip("OpenEXR")

from test_lens_nodes import Compositor, euler_matrix, make_maps, rel_error, unit  # noqa: E402

from starbow.addon.core import lut as lut_mod  # noqa: E402
from starbow.addon.core import optics, remap, rgb_model, settings  # noqa: E402
from starbow.addon.core.camera import CameraModel  # noqa: E402
from starbow.node_groups import doppler, images, lens  # noqa: E402

pytestmark = pytest.mark.blender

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
    from dataclasses import replace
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
                   model="spectral", rgb_basis=None, table=None):
    """Composite the Doppler group on per-pixel channels; (H, W, 4), top row first."""
    group = doppler.build_doppler_group(len(channels),
                                        cross_terms=list(planck.flagged.any(axis=1)),
                                        rgb_basis=rgb_basis)
    comp = Compositor(camera.width, camera.height)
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
                    model="spectral", rgb_basis=None, table=None, output="Image"):
    group = lens.build_lens_group(len(maps), cross_terms=list(planck.flagged.any(axis=1)),
                                  rgb_basis=rgb_basis)
    comp = Compositor(camera.width, camera.height)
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
#: (:func:`pixel_error`), over D from 0.02 to 45 (β = 0.999) and saturated colours whose
#: spectral term reaches 100× c (measured: at most 1.1e-4, at β = 0.999; 3e-5 at β ≤ 0.9).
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


def test_rgb_inputs(table, planck):
    v = lens.rgb_inputs(table, "tint")
    assert v["RGB Model"] == "Tint" and v["RGB D Nodes"] == 129 and v["RGB Chroma Nodes"] == 31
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
