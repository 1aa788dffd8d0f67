# SPDX-License-Identifier: GPL-3.0-or-later
"""CIE XYZ → scene-linear RGB for Blender 5.x's three working spaces.

Pure numpy; never imports bpy or colour-science.

What Blender applies is the OpenColorIO processor from the config's ``cie_xyz_d65_interchange``
role (``Linear CIE-XYZ D65``: the XYZ of the Blackbody and Wavelength nodes) to the working
space, so the config's scene reference cancels out.  The configs differ in how they get there
(``datafiles/colormanagement/config.ocio``):

- Blender 5.0 (OCIO 2.4): reference ``Linear CIE-XYZ E``; every linear space goes E → D65 by
  the Bradford matrix ``xyz_E_to_D65.spimtx``, then one matrix; ACEScg is OCIO's builtin
  ``UTILITY - ACES-AP1_to_CIE-XYZ-D65_BFD`` inverted.
- Blender 5.2 LTS and 5.3 (OCIO 2.5): reference ``ACES2065-1``; Rec.709 and Rec.2020 go
  through the builtin ``UTILITY - ACES-AP0_to_CIE-XYZ-D65_BFD`` and then the same matrices;
  ACEScg is the builtin ``ACEScg_to_ACES2065-1`` (AP1 → AP0, same ACES white).

Composed, the XYZ (D65) → RGB processors of the three versions agree to 1e-15, and these
matrices match them to 4.8e-8 for Rec.709 and Rec.2020 (the config prints 7 decimals) and to
3e-15 for ACEScg.  They are the same physical spaces:

- ``Linear Rec.709``: the ITU-R BT.709 / sRGB matrix from its primaries and D65
  (x, y) = (0.3127, 0.3290);
- ``Linear Rec.2020``: the ITU-R BT.2020 matrix from its primaries and the same D65;
- ``ACEScg``: AP1 primaries with the ACES white (0.32168, 0.33767), Bradford-adapted to D65.

Blender's XYZ is colorimetric CIE 1931 XYZ in which D65 has chromaticity (0.3127, 0.3290).
That is exactly what integrating a spectrum against the CMFs gives, so the matrices below
take CMF-integrated XYZ straight to Blender's scene-linear RGB.  The constants were generated
once with colour-science (``normalised_primary_matrix`` and
``matrix_chromatic_adaptation_VonKries(..., 'Bradford')``); ``tests/test_colorspaces.py``
re-derives them and checks them against the running Blender's own OCIO processors.
"""

from __future__ import annotations

import numpy as np

from . import spectra

__all__ = [
    "WORKING_SPACES",
    "DEFAULT_WORKING_SPACE",
    "xyz_to_rgb_matrix",
    "rgb_to_xyz_matrix",
    "luminance_weights",
    "xyz_to_rgb",
    "planck_rgb",
]

DEFAULT_WORKING_SPACE = "Linear Rec.709"

# XYZ (D65-adapted, colorimetric) → linear RGB, rows R, G, B.  Full float64 precision.
_XYZ_TO_RGB = {
    "Linear Rec.709": (
        (3.240969941904522, -1.537383177570094, -0.49861076029300344),
        (-0.9692436362808798, 1.8759675015077206, 0.04155505740717563),
        (0.05563007969699364, -0.20397695888897655, 1.0569715142428786),
    ),
    "Linear Rec.2020": (
        (1.7166511879712678, -0.35567078377639244, -0.2533662813736598),
        (-0.6666843518324888, 1.6164812366349386, 0.015768545813911117),
        (0.01763985744531079, -0.04277061325780853, 0.9421031212354739),
    ),
    "ACEScg": (
        (1.6605853264911825, -0.3152955608258708, -0.24150932760837668),
        (-0.6599260632241546, 1.6083914695660555, 0.01729859470544546),
        (0.00900256913783414, -0.0035668763903373315, 0.9136433127631042),
    ),
}

#: Blender 5.x's scene-linear working spaces, by ``bpy.data.colorspace.working_space`` name.
WORKING_SPACES = tuple(_XYZ_TO_RGB)


def _matrices(name: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        m = _XYZ_TO_RGB[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown working space {name!r}; supported: {', '.join(map(repr, WORKING_SPACES))}"
        ) from None
    return np.array(m, dtype=np.float64), np.linalg.inv(np.array(m, dtype=np.float64))


def xyz_to_rgb_matrix(name: str) -> np.ndarray:
    """Return the 3×3 matrix M with ``rgb = M @ xyz`` for a Blender working space.

    Parameters
    ----------
    name : str
        ``'Linear Rec.709'``, ``'Linear Rec.2020'`` or ``'ACEScg'`` (Blender's names).

    Returns
    -------
    numpy.ndarray
        Shape (3, 3), float64, a fresh copy.

    Raises
    ------
    ValueError
        For any other name; the message lists the supported ones.
    """
    return _matrices(name)[0]


def rgb_to_xyz_matrix(name: str) -> np.ndarray:
    """Return the inverse of :func:`xyz_to_rgb_matrix` (linear RGB → XYZ), shape (3, 3)."""
    return _matrices(name)[1]


def luminance_weights(name: str) -> np.ndarray:
    """Return the luminance weights w with :math:`Y = w \\cdot (R, G, B)` in a working space.

    The middle row of the RGB → XYZ matrix; for Linear Rec.709 this is
    (0.2126, 0.7152, 0.0722), Blender's ``luma``.
    """
    return _matrices(name)[1][1].copy()


def xyz_to_rgb(xyz, working_space: str = DEFAULT_WORKING_SPACE) -> np.ndarray:
    """Convert CIE XYZ to scene-linear RGB: :math:`\\mathrm{rgb} = M\\, \\mathrm{xyz}`.

    Parameters
    ----------
    xyz : array_like
        Shape (..., 3).  NaN propagates.
    working_space : str
        One of :data:`WORKING_SPACES`.

    Returns
    -------
    numpy.ndarray
        Shape (..., 3), float64.  Out-of-gamut colours have negative components (no clipping).

    Raises
    ------
    ValueError
        Unknown working space, or the last axis of ``xyz`` is not 3.
    """
    m = xyz_to_rgb_matrix(working_space)
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim == 0 or xyz.shape[-1] != 3:
        raise ValueError(f"xyz must have shape (..., 3), got {xyz.shape}")
    return xyz @ m.T


def planck_rgb(temperature_K, working_space: str = DEFAULT_WORKING_SPACE) -> np.ndarray:
    """Scene-linear RGB of a Planck spectrum, absolute scale: ``xyz_to_rgb(planck_xyz(T))``.

    Units as :func:`.spectra.planck_xyz` (W·sr⁻¹·m⁻², CMF-weighted).  By Planck closure
    (docs/physics.md, public physics check 6) ``planck_rgb(T / D)`` is the observed colour of a
    blackbody at rest temperature T seen with Doppler factor D, searchlight included.

    Parameters
    ----------
    temperature_K : array_like
        Any shape, finite and > 0.
    working_space : str
        One of :data:`WORKING_SPACES`.

    Returns
    -------
    numpy.ndarray
        Shape ``np.shape(temperature_K) + (3,)``.

    Raises
    ------
    ValueError
        Unknown working space; temperature ≤ 0, NaN or inf.
    """
    m = xyz_to_rgb_matrix(working_space)  # validate the name before integrating
    return spectra.planck_xyz(temperature_K) @ m.T
