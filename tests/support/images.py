"""Reading rendered images back, and comparing them (OpenEXR and numpy; no bpy).

The readers use OpenEXR directly, not Starbow's own :mod:`starbow.addon.core.exr` (which
``tests/test_exr.py`` checks against OpenEXR), so that a test reading a frame does not lean on
the code it tests.
"""

import math

import numpy as np
import OpenEXR


def _channels(path, names, dtype):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        ch = f.parts[0].channels
        return np.stack([np.asarray(ch[c].pixels, dtype=dtype) for c in names], axis=-1)


def read_rgb(path):
    """Linear RGB of an EXR's first part, float64, top row first, (H, W, 3)."""
    return _channels(path, "RGB", np.float64)


def read_rgba(path):
    """RGBA of an EXR's first part, float32, top row first, (H, W, 4)."""
    return _channels(path, "RGBA", np.float32)


def psnr(img, ref):
    """Peak signal-to-noise ratio of ``img`` against ``ref`` in dB, the peak being ``ref``'s
    largest value (inf where they are equal)."""
    mse = float(np.mean((np.asarray(img) - ref) ** 2))
    return math.inf if mse == 0 else 10.0 * math.log10(float(np.max(ref)) ** 2 / mse)
