"""Tests for starbow.addon.core.colorspaces: Blender 5.x working-space matrices, planck_rgb."""

from __future__ import annotations

import pathlib

import colour
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from starbow.addon.core import colorspaces, spectra
from support.references import D65  # Blender/OCIO's D65 (CIE 15: 0.31271, 0.32902 differs)
from support.references import xyz_to_rgb_reference


@pytest.mark.parametrize("name", colorspaces.WORKING_SPACES)
def test_matrices_match_colour_science(name):
    np.testing.assert_allclose(
        colorspaces.xyz_to_rgb_matrix(name), xyz_to_rgb_reference(name), rtol=0, atol=1e-12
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


# --- against the running Blender's own OpenColorIO config (skipped without the bpy wheel) -------
# What Blender uses is the OCIO processor from its ``cie_xyz_d65_interchange`` role (the XYZ of
# the Blackbody and Wavelength nodes) to the working space; the config's scene reference drops
# out of it.  Blender 5.0's config (OCIO 2.4) had the reference ``Linear CIE-XYZ E`` and reached
# each space through ``xyz_E_to_D65.spimtx``; 5.2's and 5.3's (OCIO 2.5) have ``ACES2065-1``,
# reach Rec.709/Rec.2020 through ``UTILITY - ACES-AP0_to_CIE-XYZ-D65_BFD`` and define ACEScg
# by ``ACEScg_to_ACES2065-1``.  The processors are the same to 1e-15 in all three, so one set
# of matrices serves every supported Blender; these tests ask the bundled PyOpenColorIO.
def _blender_ocio():
    """(PyOpenColorIO, the config) of the installed bpy wheel, or None."""
    import importlib.util
    import sys

    try:
        spec = importlib.util.find_spec("bpy")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        versions = sorted(pathlib.Path(root).glob("[0-9]*.[0-9]*"))
        if not versions:
            continue
        config = versions[-1] / "datafiles" / "colormanagement" / "config.ocio"
        site = sorted(versions[-1].glob("python/lib/python3*/site-packages"))
        if not config.is_file() or not site:
            continue
        if str(site[-1]) not in sys.path:
            sys.path.append(str(site[-1]))
        try:
            import PyOpenColorIO as ocio
        except ImportError:
            return None
        return ocio, ocio.Config.CreateFromFile(str(config))
    return None


OCIO = _blender_ocio()
needs_ocio = pytest.mark.skipif(OCIO is None, reason="bpy's OpenColorIO config not found")


def _processor_matrix(src: str, dst: str) -> np.ndarray:
    """The 3 × 3 matrix of Blender's OCIO processor ``src`` → ``dst``, composed in float64.

    OCIO expands builtin, file (.spimtx) and colour-space transforms into matrix ops; anything
    else (a LUT, a curve) would make the space non-linear, and fails here.
    """
    ocio, config = OCIO
    group = config.getProcessor(src, dst).createGroupTransform()
    m = np.eye(4)
    for t in group:
        assert isinstance(t, ocio.MatrixTransform), f"{src} -> {dst}: {type(t).__name__}"
        step = np.array(t.getMatrix(), dtype=np.float64).reshape(4, 4)
        assert np.array_equal(step[3], [0, 0, 0, 1]) and not any(t.getOffset())
        if t.getDirection() == ocio.TRANSFORM_DIR_INVERSE:
            step = np.linalg.inv(step)
        m = step @ m
    return m[:3, :3]


@needs_ocio
@pytest.mark.parametrize("name", colorspaces.WORKING_SPACES)
def test_matrices_match_the_running_blenders_ocio_processor(name):
    ocio, config = OCIO
    assert config.getColorSpace(name) is not None, f"Blender's config has no {name!r}"
    got = _processor_matrix("cie_xyz_d65_interchange", name)
    # Rec.709 and Rec.2020 are matrices printed to 7 decimals in the config (hence 6e-8);
    # ACEScg comes from OCIO's builtins, in full double precision.
    atol = 1e-12 if name == "ACEScg" else 6e-8
    np.testing.assert_allclose(colorspaces.xyz_to_rgb_matrix(name), got, rtol=0, atol=atol)
    # ... and OCIO's float32 CPU path, which Blender runs, agrees to float32 precision.
    cpu = config.getProcessor("cie_xyz_d65_interchange", name).getDefaultCPUProcessor()
    cols = np.array([cpu.applyRGB(list(e)) for e in np.eye(3)]).T
    np.testing.assert_allclose(cols, got, rtol=0, atol=1e-6)


@needs_ocio
def test_blenders_cie_xyz_role_is_d65_adapted():
    # D65 white (Y = 1) through Blender's own processor is RGB (1, 1, 1) in every space: its XYZ
    # is the colorimetric, D65-adapted one that CMF integration gives.
    ocio, config = OCIO
    assert config.getRoleColorSpace("cie_xyz_d65_interchange") == "Linear CIE-XYZ D65"
    assert config.getRoleColorSpace("scene_linear") == colorspaces.DEFAULT_WORKING_SPACE
    white = colour.xy_to_XYZ(D65)
    for name in colorspaces.WORKING_SPACES:
        np.testing.assert_allclose(_processor_matrix("cie_xyz_d65_interchange", name) @ white,
                                   [1.0, 1.0, 1.0], atol=1e-6)


@needs_ocio
def test_blenders_luma_is_rec709_luminance():
    _, config = OCIO
    np.testing.assert_allclose(config.getDefaultLumaCoefs(),
                               colorspaces.luminance_weights("Linear Rec.709"), atol=5e-5)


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
    ref = xyz_to_rgb_reference(name) @ xyz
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
