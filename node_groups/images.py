# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender images for the compositor groups' image inputs: radiance maps, canvas, Doppler LUT.

:func:`new_float_image` turns a numpy array (top row first, as everywhere in Starbow's cores)
into a float Non-Color ``bpy.types.Image`` (Blender's pixels run bottom-up);
:func:`new_canvas_image` makes the blank image whose size sets a lens's output size;
:func:`new_lut_image` and :func:`new_planck_table_image` store a
:class:`~starbow.addon.core.lut.DopplerLUT` and a :class:`~starbow.addon.core.vartemp.PlanckTable`
with their rows packed four values to a texel (:func:`pack_rows`), as
:class:`.subgroups.PackedRows` reads them; :func:`new_rgb_table_image`
stores the spectral RGB model's :class:`~starbow.addon.core.rgb_model.RGBTable` as the tile atlas
:func:`.terms.rgb_spectral_term` reads (:func:`rgb_table_atlas`).
"""

from __future__ import annotations

import bpy
import numpy as np

__all__ = [
    "float_pixels",
    "set_float_pixels",
    "new_float_image",
    "new_canvas_image",
    "lut_layout",
    "PLANCK_LAYOUT",
    "pack_rows",
    "new_table_image",
    "new_lut_image",
    "lut_rows",
    "new_planck_table_image",
    "planck_table_rows",
    "rgb_table_atlas",
    "new_rgb_table_image",
]


def float_pixels(array, out=None):
    """``array`` (``(H, W)`` or ``(H, W, C)``, C = 1, 3 or 4, top row first) as the flat RGBA
    float32 pixels of a Blender image (bottom row first; one channel copied to R, G and B;
    alpha 1 unless given), written into ``out`` where that is a float32 array of the right
    size (a buffer kept from frame to frame: no new memory), else into a new one.

    Raises
    ------
    ValueError
        ``array`` has another shape.
    """
    a = np.asarray(array)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[-1] not in (1, 3, 4):
        raise ValueError(f"image array must be (H, W, 1|3|4), got shape {a.shape}")
    h, w, c = a.shape
    if out is None or out.dtype != np.float32 or out.size != h * w * 4:
        out = np.empty(h * w * 4, dtype=np.float32)
    rgba = out.reshape(h, w, 4)
    flipped = a[::-1]
    if c == 1:
        rgba[..., :3] = flipped
    else:
        rgba[..., :c] = flipped
    if c != 4:
        rgba[..., 3] = 1.0
    return out


def set_float_pixels(img, array, staging=None):
    """Overwrite the pixels of the float image ``img`` (of ``array``'s size) with ``array``
    (:func:`float_pixels`); returns the flat buffer used (pass it back as ``staging`` next
    time).  The compositor reads the new pixels on its next evaluation."""
    flat = float_pixels(array, staging)
    if tuple(img.size) != (np.shape(array)[1], np.shape(array)[0]):
        raise ValueError(f"image {img.name!r} is {tuple(img.size)}, the array "
                         f"{np.shape(array)[:2][::-1]}")
    img.pixels.foreach_set(flat)
    return flat


def new_float_image(name, array, *, pack=False):
    """A float ``bpy.types.Image`` (Non-Color) holding ``array`` (``(H, W, C)``, top row first).

    Parameters
    ----------
    name : str
        Name of the new image (Blender appends ``.001``… if it is taken).
    array : array_like
        ``(H, W)`` or ``(H, W, C)`` with ``C`` = 1, 3 or 4, top row first; one channel is
        copied to R, G and B, and alpha defaults to 1.  Blender stores pixels bottom-up: the
        rows are flipped here (:func:`float_pixels`: one copy).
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
    flat = float_pixels(array)
    a = np.shape(array)
    h, w = a[0], a[1]
    img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img.colorspace_settings.name = "Non-Color"
    img.pixels.foreach_set(flat)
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


def lut_layout(n_rows):
    """The packing of a :class:`~starbow.addon.core.lut.DopplerLUT` image (:func:`pack_rows`):
    every row of :meth:`DopplerLUT.to_image_rows` (ratios, then cross terms) with its three
    colour channels, in order."""
    return tuple((r, 3) for r in range(int(n_rows)))


#: The packing of a :class:`~starbow.addon.core.vartemp.PlanckTable` image: x̂ (row 0), then
#: ℓ = ln Y (row 2; one channel), then the flag m (row 1), so that x̂ and ℓ, which the
#: varying-temperature term reads at both temperatures, share one texel.
PLANCK_LAYOUT = ((0, 3), (2, 1), (1, 3))


def pack_rows(rows, layout):
    """Pack table rows into as few RGBA image rows as their channels fill.

    The channels the ``layout`` names (``(row, channels)`` pairs: the first ``channels`` of
    ``rows[row]``) are laid end to end per texel column, four to an image row: channel ``k``
    of that sequence is channel ``k % 4`` of image row ``k // 4``; channels left over are 0.
    A group then reads four table values with one Map UV where it read three (or one):
    :class:`.subgroups.PackedRows`.

    Parameters
    ----------
    rows : array_like
        ``(R, size, C)`` table rows (Blender's bottom-up order), C ≥ the channels used.
    layout : sequence of (int, int)

    Returns
    -------
    numpy.ndarray
        ``(ceil(Σ channels / 4), size, 4)`` float32, row 0 at the bottom.

    Examples
    --------
    >>> rows = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4)
    >>> p = pack_rows(rows, ((0, 3), (1, 3)))
    >>> p.shape
    (2, 3, 4)
    >>> p[:, 0].tolist()  # column 0: row 0's r, g, b, then row 1's r | g, b and two zeros
    [[0.0, 1.0, 2.0, 12.0], [13.0, 14.0, 0.0, 0.0]]
    """
    rows = np.asarray(rows, dtype=np.float32)
    total = sum(int(ch) for _, ch in layout)
    if rows.ndim != 3 or total < 1:
        raise ValueError(f"rows must be (rows, size, channels) and the layout non-empty, got "
                         f"{rows.shape} and {layout}")
    flat = np.zeros((rows.shape[1], -(-total // 4) * 4), dtype=np.float32)
    k = 0
    for r, ch in layout:
        flat[:, k:k + ch] = rows[r, :, :ch]
        k += ch
    return np.ascontiguousarray(flat.reshape(rows.shape[1], -1, 4).transpose(1, 0, 2))


def new_table_image(name, rows, layout, *, pack=False):
    """A float image of table rows packed by :func:`pack_rows` (alpha is data: the image's
    alpha mode is *Channel Packed*)."""
    rows = np.asarray(rows, dtype=np.float32)
    if rows.ndim != 3 or rows.shape[-1] != 4 or rows.shape[1] < 2:
        raise ValueError(f"table image rows must be (rows, size >= 2, 4), got {rows.shape}")
    img = new_float_image(name, pack_rows(rows, layout)[::-1])
    img.alpha_mode = "CHANNEL_PACKED"
    if pack:
        img.pack()
    return img


def new_lut_image(lut, name="Starbow LUT", *, pack=True):
    """The LUT as a float image for the groups' ``LUT`` input: the rows of
    :meth:`DopplerLUT.to_image_rows` (already in Blender's bottom-up order) packed by
    :func:`pack_rows` with :func:`lut_layout` (four values per texel).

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
    return new_table_image(name, rows, lut_layout(len(rows)), pack=pack)


def lut_rows(lut):
    """The pixels of :func:`new_lut_image`'s image, ``(rows, size, 4)``, bottom row first."""
    rows = np.asarray(lut.to_image_rows(), dtype=np.float32)
    return pack_rows(rows, lut_layout(len(rows)))


def new_planck_table_image(table, name="Starbow Planck Table", *, pack=False):
    """The per-pixel temperature table (:class:`~starbow.addon.core.vartemp.PlanckTable`)
    as a float image for the *Varying Temperature* panel's ``Planck Table`` input: the rows
    of :meth:`PlanckTable.to_image_rows` packed by :data:`PLANCK_LAYOUT`."""
    return new_table_image(name, table.to_image_rows(), PLANCK_LAYOUT, pack=pack)


def planck_table_rows(table):
    """The pixels of :func:`new_planck_table_image`'s image, bottom row first."""
    return pack_rows(table.to_image_rows(), PLANCK_LAYOUT)


def rgb_table_atlas(table, columns=None):
    r"""The RGB table :math:`\Delta(k_r, k_g, D)` as a tile atlas, in Blender's pixel order.

    Node ``m`` of the D axis is the tile in tile column ``m % columns`` and tile row
    ``m // columns`` (from the bottom); each tile is ``n + 2`` texels square (``n`` =
    ``table.n_chroma``): texel ``(1 + i, 1 + j)`` of the tile (column, row from its
    bottom-left) holds ``table.delta[m, i, j]`` (:math:`k_r = i/(n-1)`, :math:`k_g = j/(n-1)`),
    and a one-texel border repeats the tile's edge.  A bilinear sample at the texel centres
    ``x + 1½`` with :math:`x = k_r (n - 1) \in [0, n - 1]` is then the table's bilinear
    interpolation (:meth:`RGBTable.lookup`), and rounding past a tile's edge only reads the
    edge again, never the neighbouring tile.

    Parameters
    ----------
    table : RGBTable
    columns : int, optional
        Tiles per atlas row (default ``ceil(sqrt(n_d))``, a near-square image); the node graph
        reads it back as ``floor(W / (n + 2))``.

    Returns
    -------
    numpy.ndarray
        ``(rows·(n + 2), columns·(n + 2), 4)`` float32, row 0 at the bottom (``image.pixels``
        order), alpha 1; unused tiles are 0.

    Raises
    ------
    ValueError
        The table's ``delta`` is not ``(n_d, n, n, 3)``.

    Examples
    --------
    >>> from starbow.addon.core import rgb_model
    >>> t = rgb_model.load_table("Linear Rec.709")
    >>> a = rgb_table_atlas(t)
    >>> a.shape  # 65 D nodes of 43 x 43: 9 x 8 tiles of 45 x 45 texels
    (360, 405, 4)
    >>> s, m, i, j = t.n_chroma + 2, 50, 4, 9
    >>> bool(np.array_equal(a[(m // 9) * s + 1 + j, (m % 9) * s + 1 + i, :3],
    ...                     t.delta[m, i, j]))
    True
    """
    delta = np.asarray(table.delta, dtype=np.float32)
    if delta.ndim != 4 or delta.shape[1] != delta.shape[2] or delta.shape[3] != 3 \
            or delta.shape[1] < 2:
        raise ValueError(f"RGB table must be (n_d, n, n, 3), got {delta.shape}")
    n_d, n = delta.shape[0], delta.shape[1]
    cols = int(columns) if columns else int(np.ceil(np.sqrt(n_d)))
    rows = -(-n_d // cols)
    s = n + 2
    atlas = np.zeros((rows * s, cols * s, 4), dtype=np.float32)
    atlas[..., 3] = 1.0
    for m in range(n_d):
        ty, tx = divmod(m, cols)
        # tile[row j, column i] = delta[m, i, j], its edges repeated
        tile = np.pad(delta[m].transpose(1, 0, 2), ((1, 1), (1, 1), (0, 0)), mode="edge")
        atlas[ty * s:(ty + 1) * s, tx * s:(tx + 1) * s, :3] = tile
    return atlas


def new_rgb_table_image(table, name="Starbow RGB Table", *, pack=True):
    """The RGB table as a float image for the groups' ``RGB Table`` input
    (:func:`rgb_table_atlas`).

    Parameters
    ----------
    table : RGBTable
    name : str
        Name of the new image.
    pack : bool
        Pack it into the .blend (a saved compositor set-up needs it); temporary renders pass
        ``False``.

    Returns
    -------
    bpy.types.Image
    """
    return new_float_image(name, rgb_table_atlas(table)[::-1], pack=pack)
