# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender images for the compositor groups' image inputs: radiance maps, canvas, Doppler LUT.

:func:`new_float_image` turns a numpy array (top row first, as everywhere in Starbow's cores)
into a float Non-Color ``bpy.types.Image`` (Blender's pixels run bottom-up);
:func:`new_canvas_image` makes the blank image whose size sets a lens's output size;
:func:`new_lut_image` stores a :class:`~starbow.addon.core.lut.DopplerLUT` in the row layout the
"Starbow LUT Row" group (:func:`.subgroups.build_lut_row_group`) reads.
"""

from __future__ import annotations

import bpy
import numpy as np

__all__ = [
    "new_float_image",
    "new_canvas_image",
    "new_lut_image",
]


def new_float_image(name, array, *, pack=False):
    """A float ``bpy.types.Image`` (Non-Color) holding ``array`` (``(H, W, C)``, top row first).

    Parameters
    ----------
    name : str
        Name of the new image (Blender appends ``.001``… if it is taken).
    array : array_like
        ``(H, W)`` or ``(H, W, C)`` with ``C`` = 1, 3 or 4, top row first; one channel is
        copied to R, G and B, and alpha defaults to 1.  Blender stores pixels bottom-up: the
        rows are flipped here.
    pack : bool
        Pack the image into the .blend (as a lossless float OpenEXR).

    Returns
    -------
    bpy.types.Image

    Raises
    ------
    ValueError
        ``array`` has another shape.
    """
    a = np.asarray(array, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[-1] not in (1, 3, 4):
        raise ValueError(f"image array must be (H, W, 1|3|4), got shape {a.shape}")
    h, w, c = a.shape
    rgba = np.ones((h, w, 4), dtype=np.float32)
    if c == 1:
        rgba[..., :3] = a
    else:
        rgba[..., :c] = a
    img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img.colorspace_settings.name = "Non-Color"
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1]).ravel())
    if pack:
        img.pack()
    return img


def new_canvas_image(width, height, name="Starbow Canvas"):
    """A blank generated image of the output size (it stores no pixels in the .blend).

    Parameters
    ----------
    width, height : int
        The output (render) resolution: a lens group's output has its canvas's size.
    name : str
        Name of the new image.

    Returns
    -------
    bpy.types.Image
    """
    img = bpy.data.images.new(name, int(width), int(height), alpha=False, float_buffer=False)
    img.colorspace_settings.name = "Non-Color"
    return img


def new_lut_image(lut, name="Starbow LUT", *, pack=True):
    """The LUT as a float image for the lens's ``LUT`` input (:meth:`DopplerLUT.to_image_rows`).

    ``to_image_rows`` is already in Blender's bottom-up row order: row ``r`` of it is image
    row ``r`` from the bottom, the row :func:`.subgroups.build_lut_row_group` samples for
    ``Row = r``.

    Parameters
    ----------
    lut : DopplerLUT
    name : str
        Name of the new image.
    pack : bool
        Pack the image into the .blend (a lossless float OpenEXR), as a saved compositor
        setup needs; renders that remove the image afterwards pass ``False``.

    Returns
    -------
    bpy.types.Image

    Raises
    ------
    ValueError
        The LUT's image rows are not ``(rows, size >= 2, 4)``.
    """
    rows = np.asarray(lut.to_image_rows(), dtype=np.float32)
    if rows.ndim != 3 or rows.shape[-1] != 4 or rows.shape[1] < 2:
        raise ValueError(f"LUT image rows must be (rows, size >= 2, 4), got {rows.shape}")
    return new_float_image(name, rows[::-1], pack=pack)
