"""Tests for starbow.addon.core.colorspaces: Blender 5.0 working-space matrices, planck_rgb."""

from __future__ import annotations

import pathlib
import re

import colour
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from starbow.addon.core import colorspaces, spectra

D65 = np.array([0.3127, 0.3290])  # Blender/OCIO's D65 (CIE 15: 0.31271, 0.32902 differs)


def _colour_reference(name: str) -> np.ndarray:
    """XYZ (D65) → RGB derived independently with colour-science, same adaptation as OCIO."""
    if name == "Linear Rec.709":
        prim, white, cat = colour.RGB_COLOURSPACES["sRGB"].primaries, D65, None
    elif name == "Linear Rec.2020":
        prim, white, cat = colour.RGB_COLOURSPACES["ITU-R BT.2020"].primaries, D65, None
    elif name == "ACEScg":
        cs = colour.RGB_COLOURSPACES["ACEScg"]
        prim, white, cat = cs.primaries, cs.whitepoint, "Bradford"
    npm = colour.normalised_primary_matrix(prim, white)  # RGB → XYZ(white)
    if cat:
        npm = (
            colour.adaptation.matrix_chromatic_adaptation_VonKries(
                colour.xy_to_XYZ(white), colour.xy_to_XYZ(D65), cat
            )
            @ npm
        )
    return np.linalg.inv(npm)


@pytest.mark.parametrize("name", colorspaces.WORKING_SPACES)
def test_matrices_match_colour_science(name):
    np.testing.assert_allclose(
        colorspaces.xyz_to_rgb_matrix(name), _colour_reference(name), rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(
        colorspaces.rgb_to_xyz_matrix(name) @ colorspaces.xyz_to_rgb_matrix(name),
        np.eye(3),
        atol=1e-14,
    )


def test_working_space_names_are_blenders():
    assert colorspaces.WORKING_SPACES == ("Linear Rec.709", "Linear Rec.2020", "ACEScg")
    assert colorspaces.DEFAULT_WORKING_SPACE == "Linear Rec.709"


@pytest.mark.parametrize("name", colorspaces.WORKING_SPACES)
def test_d65_white_is_rgb_one(name):
    # Blender's XYZ is D65-adapted: D65 white (Y = 1) maps to RGB (1, 1, 1) in every space
    # (for ACEScg through the Bradford adaptation of the ACES white).
    rgb = colorspaces.xyz_to_rgb(colour.xy_to_XYZ(D65), name)
    np.testing.assert_allclose(rgb, [1.0, 1.0, 1.0], atol=1e-12)
    assert colorspaces.luminance_weights(name).sum() == pytest.approx(1.0, abs=1e-12)


def test_luminance_weights_rec709_are_blenders_luma():
    np.testing.assert_allclose(
        colorspaces.luminance_weights("Linear Rec.709"), [0.2126, 0.7152, 0.0722], atol=5e-5
    )


def test_acescg_matches_ocio_builtin_ap1_to_xyz_d65_bfd():
    # OCIO's "UTILITY - ACES-AP1_to_CIE-XYZ-D65_BFD" as printed by OCIO (6 decimals).
    ocio = np.array(
        [
            [0.652238, 0.128237, 0.169983],
            [0.267672, 0.674340, 0.057988],
            [-0.005382, 0.001369, 1.093071],
        ]
    )
    np.testing.assert_allclose(colorspaces.rgb_to_xyz_matrix("ACEScg"), ocio, atol=1e-6)


# --- against Blender's own config.ocio (skipped if the bpy wheel has no datafiles) ---------------
def _blender_config() -> pathlib.Path | None:
    try:
        import importlib.util

        spec = importlib.util.find_spec("bpy")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        hits = sorted(pathlib.Path(root).glob("*/datafiles/colormanagement/config.ocio"))
        if hits:
            return hits[-1]
    return None


CONFIG = _blender_config()
needs_config = pytest.mark.skipif(CONFIG is None, reason="Blender's config.ocio not found")


def _config_matrix(text: str, name: str) -> np.ndarray:
    block = text.split(f"name: {name}\n", 1)[1].split("!<ColorSpace>", 1)[0]
    m = re.search(r"MatrixTransform> \{matrix: \[([^\]]*)\]", block)
    nums = [float(v) for v in m.group(1).split(",")]
    return np.array(nums).reshape(4, 4)[:3, :3]


@needs_config
@pytest.mark.parametrize("name", ["Linear Rec.709", "Linear Rec.2020"])
def test_matrices_match_blender_config(name):
    text = CONFIG.read_text(encoding="utf-8")
    block = text.split(f"name: {name}\n", 1)[1].split("!<ColorSpace>", 1)[0]
    # Both go through Blender's D65 XYZ first, then one matrix printed to 7 decimals.
    assert "{src: Linear CIE-XYZ E, dst: Linear CIE-XYZ D65}" in block
    np.testing.assert_allclose(
        colorspaces.xyz_to_rgb_matrix(name), _config_matrix(text, name), rtol=0, atol=6e-8
    )


@needs_config
def test_acescg_definition_in_blender_config():
    text = CONFIG.read_text(encoding="utf-8")
    block = text.split("name: ACEScg\n", 1)[1].split("!<ColorSpace>", 1)[0]
    assert "{src: Linear CIE-XYZ E, dst: Linear CIE-XYZ D65}" in block
    assert 'UTILITY - ACES-AP1_to_CIE-XYZ-D65_BFD", direction: inverse' in block


@needs_config
def test_blender_scene_reference_e_to_d65_is_bradford():
    # The scene reference is XYZ-E; Linear CIE-XYZ D65 is reached by xyz_E_to_D65.spimtx, which
    # is Bradford E → D65.  Every linear space goes E → D65 first, so the E white cancels and
    # CMF-integrated (D65-colorimetric) XYZ goes straight through our matrices.
    text = CONFIG.read_text(encoding="utf-8")
    assert "reference: Linear CIE-XYZ E" in text
    assert "cie_xyz_d65_interchange: Linear CIE-XYZ D65" in text
    spimtx = (CONFIG.parent / "luts" / "xyz_E_to_D65.spimtx").read_text().split()
    m = np.array([float(v) for v in spimtx]).reshape(3, 4)[:, :3]
    # Bradford to the ASTM E308 D65 white (0.95047, 1, 1.08883), i.e. xy (0.312727, 0.329023):
    # it cancels out of every E -> D65 -> RGB chain, so its white does not matter to us.
    bradford = colour.adaptation.matrix_chromatic_adaptation_VonKries(
        np.ones(3), np.array([0.95047, 1.0, 1.08883]), "Bradford"
    )
    np.testing.assert_allclose(m, bradford, atol=1e-8)


# --- API ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["sRGB", "linear rec.709", "Rec.709", "", None, 3])
def test_unknown_space_raises_with_supported_names(bad):
    for f in (colorspaces.xyz_to_rgb_matrix, colorspaces.rgb_to_xyz_matrix,
              colorspaces.luminance_weights):
        with pytest.raises(ValueError, match="Linear Rec.709.*Linear Rec.2020.*ACEScg"):
            f(bad)
    with pytest.raises(ValueError, match="supported"):
        colorspaces.xyz_to_rgb([0.3, 0.3, 0.3], bad)
    with pytest.raises(ValueError, match="supported"):
        colorspaces.planck_rgb(5000.0, bad)


def test_matrix_is_a_fresh_copy():
    m = colorspaces.xyz_to_rgb_matrix("ACEScg")
    m[:] = 0
    assert colorspaces.xyz_to_rgb_matrix("ACEScg")[0, 0] == pytest.approx(1.6605853264911825)


def test_xyz_to_rgb_shapes_and_nan():
    xyz = np.random.default_rng(1).random((2, 4, 5, 3))
    rgb = colorspaces.xyz_to_rgb(xyz, "Linear Rec.2020")
    assert rgb.shape == (2, 4, 5, 3)
    np.testing.assert_allclose(
        rgb[1, 2, 3], colorspaces.xyz_to_rgb_matrix("Linear Rec.2020") @ xyz[1, 2, 3], rtol=1e-15
    )
    assert colorspaces.xyz_to_rgb([0.2, 0.3, 0.4]).shape == (3,)
    out = colorspaces.xyz_to_rgb([np.nan, 0.3, 0.4])
    assert np.all(np.isnan(out))  # every RGB channel mixes X
    for bad in (1.0, [1.0, 2.0], np.zeros((3, 2))):
        with pytest.raises(ValueError, match="shape"):
            colorspaces.xyz_to_rgb(bad)


def test_planck_rgb_is_matrix_times_planck_xyz():
    t = np.array([[1000.0, 4000.0], [6500.0, 40000.0]])
    for name in colorspaces.WORKING_SPACES:
        got = colorspaces.planck_rgb(t, name)
        assert got.shape == (2, 2, 3)
        np.testing.assert_allclose(
            got, spectra.planck_xyz(t) @ colorspaces.xyz_to_rgb_matrix(name).T, rtol=1e-15
        )
    assert colorspaces.planck_rgb(5000.0).shape == (3,)
    with pytest.raises(ValueError, match="temperature"):
        colorspaces.planck_rgb([5000.0, np.nan])


# --- against colour-science's blackbody colorimetry ----------------------------------------------
_SHAPE = colour.SpectralShape(360, 830, 1)
_CMFS = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(_SHAPE)


def _colour_xy(t: float) -> np.ndarray:
    # Same constants as ours (colour's default c2 = 0.014388 is ITS-90's rounded value).
    sd = colour.sd_blackbody(t, _SHAPE, c1=np.pi * spectra.C1L, c2=spectra.C2)
    xyz = colour.sd_to_XYZ(sd, _CMFS, method="Integration")
    return colour.XYZ_to_xy(xyz)


@settings(max_examples=60, deadline=None)
@given(t=st.floats(1000.0, 40000.0))
def test_planck_chromaticity_matches_colour_sd_blackbody(t):
    xyz = spectra.planck_xyz(t)
    np.testing.assert_allclose(xyz[:2] / xyz.sum(), _colour_xy(t), atol=1e-12)


@pytest.mark.parametrize("name", colorspaces.WORKING_SPACES)
@pytest.mark.parametrize("t", [1000.0, 1900.0, 2856.0, 6504.0, 40000.0])
def test_planck_rgb_matches_colour_science(name, t):
    # Relative RGB (Y = 1) vs colour-science's blackbody → XYZ → RGB with the same matrix.
    xy = _colour_xy(t)
    xyz = colour.xy_to_XYZ(xy)
    ref = _colour_reference(name) @ xyz
    got = colorspaces.planck_rgb(t, name)
    got = got / (colorspaces.luminance_weights(name) @ got)
    np.testing.assert_allclose(got, ref, atol=1e-10)


def test_planck_chromaticity_known_values():
    # CIE: the Planckian locus at 2856 K (illuminant A) is (0.44757, 0.40745); at 6504 K the
    # blackbody (not D65) is near (0.3135, 0.3236).
    xyz = spectra.planck_xyz(np.array([2856.0, 6504.0]))
    xy = xyz[:, :2] / xyz.sum(1, keepdims=True)
    np.testing.assert_allclose(xy[0], [0.44757, 0.40745], atol=5e-5)
    np.testing.assert_allclose(xy[1], [0.3135, 0.3236], atol=2e-4)
