"""Independent references: colour-science's colour matching and matrices, Planck's law and the
aberration written out (numpy and colour-science; no bpy, and nothing of Starbow).

What the colour tests compare Starbow's output with: ``tests/test_colorspaces.py`` and
``tests/test_lut.py`` (:func:`xyz_to_rgb_reference`), the spectral tests
(``tests/test_spectral_separation.py``, ``tests/test_varying_temperature.py``,
``tests/test_vartemp.py``: :func:`planck_xyz`, :func:`rest_direction_and_d`,
:func:`check_pixels`).
"""

import math

import colour
import numpy as np

#: Blender/OCIO's D65 (CIE 15: 0.31271, 0.32902 differs).
D65 = np.array([0.3127, 0.3290])
BT709 = colour.RGB_COLOURSPACES["ITU-R BT.709"]
#: The tolerances of :func:`check_pixels`: median Δu'v' and median relative luminance error.
UV_TOL, Y_TOL = 0.004, 0.03


def xyz_to_rgb_reference(name):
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


_CMF = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(
    colour.SpectralShape(360, 830, 1))
_LAM = _CMF.wavelengths * 1e-9
_H, _C, _K = 6.62607015e-34, 2.99792458e8, 1.380649e-23


def planck_xyz(t):
    """CIE XYZ of Planck's spectral radiance at temperatures ``t`` (any shape), 1 nm sums."""
    t = np.asarray(t, dtype=np.float64)[..., None]
    with np.errstate(over="ignore"):
        b = 2 * _H * _C ** 2 / _LAM ** 5 / np.expm1(_H * _C / (_LAM * _K * t))
    return b @ _CMF.values


def uv(xyz):
    """CIE 1976 u'v' of XYZ (..., 3)."""
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    d = x + 15 * y + 3 * z
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.stack([4 * x / d, 9 * y / d], axis=-1)


def rgb_to_xyz(rgb):
    """CIE XYZ of linear Rec.709 RGB, by colour-science (Blender's primaries and D65)."""
    return colour.RGB_to_XYZ(np.asarray(rgb, dtype=np.float64), BT709)


def rest_direction_and_d(d_obs, beta):
    """Aberration and Doppler factor, written out (docs/physics.md, "The physics model"): photons travel along
    n = −d; n_rest = [n⊥/γ + (n·û + β) û] / (1 + β n·û); D = γ (1 − β·d_obs)."""
    beta = np.asarray(beta, dtype=np.float64)
    b = np.linalg.norm(beta)
    if b == 0:
        return d_obs, np.ones(d_obs.shape[:-1])
    u = beta / b
    g = 1 / math.sqrt(1 - b * b)
    n = -d_obs
    nu = n @ u
    perp = n - nu[..., None] * u
    n_rest = (perp / g + (nu + b)[..., None] * u) / (1 + b * nu)[..., None]
    return -n_rest, g * (1 - d_obs @ beta)


def check_pixels(img, sel, xyz_ref, what):
    """Median Δu'v' and relative luminance error over ``sel`` against reference XYZ."""
    xyz = rgb_to_xyz(img[sel])
    ref = xyz_ref[sel] if xyz_ref.shape[:-1] == sel.shape else xyz_ref
    duv = np.linalg.norm(uv(xyz) - uv(ref), axis=-1)
    dy = np.abs(xyz[..., 1] / ref[..., 1] - 1)
    med_uv, med_y = float(np.nanmedian(duv)), float(np.nanmedian(dy))
    assert med_uv < UV_TOL, f"{what}: median Δu'v' {med_uv:.4f}"
    assert med_y < Y_TOL, f"{what}: median luminance error {med_y:.3f}"
    return med_uv, med_y
