# SPDX-License-Identifier: GPL-3.0-or-later
"""Radiance-map geometry: equirectangular maps, cube faces, stitching and sampling.

Conventions
-----------
* Directions are world-aligned unit 3-vectors (Blender's world: +Z up).
* The equirectangular map uses Blender's own environment-texture mapping, so a Starbow radiance
  map can be used as a World texture as it is:
  ``u = 0.5 - atan2(y, x) / (2 pi)``, ``v = 0.5 + asin(z) / pi`` (``u`` to the right, ``v`` up;
  +X at the centre, +Y at ``u = 0.25``, the zenith at the top edge).
* Arrays hold images **top row first** (as EXR files store them), shape ``(H, W, C)``; pixel
  centres sit at ``u = (col + 0.5) / W`` and ``v = 1 - (row + 0.5) / H``.
* Cube faces are perspective renders from the observer's position with a square field of view of
  ``2 atan(tan_half)``; ``tan_half = (N + 2 m) / N`` for an ``N``-pixel face with an ``m``-pixel
  margin, so that bilinear stitching never reads past a face's edge (no seams).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "CubeFace",
    "CUBE_FACES",
    "equirect_directions",
    "direction_to_equirect_uv",
    "equirect_uv_to_direction",
    "sample_equirect",
    "face_directions",
    "stitch_cube_to_equirect",
]


@dataclass(frozen=True)
class CubeFace:
    """One world-aligned cube face: the camera looks along ``forward`` with ``up`` up.

    ``right = forward x up``; the camera's world rotation matrix has columns
    ``(right, up, -forward)`` (Blender cameras look along their local -Z).
    """

    name: str
    forward: tuple
    up: tuple

    @property
    def right(self):
        return tuple(np.cross(self.forward, self.up).tolist())

    def rotation_matrix(self):
        """World rotation of a Blender camera looking along this face (3×3, columns r, u, -f)."""
        f = np.asarray(self.forward, float)
        u = np.asarray(self.up, float)
        r = np.cross(f, u)
        return np.stack([r, u, -f], axis=1)


CUBE_FACES = (
    CubeFace("px", (1, 0, 0), (0, 0, 1)),
    CubeFace("nx", (-1, 0, 0), (0, 0, 1)),
    CubeFace("py", (0, 1, 0), (0, 0, 1)),
    CubeFace("ny", (0, -1, 0), (0, 0, 1)),
    CubeFace("pz", (0, 0, 1), (0, -1, 0)),
    CubeFace("nz", (0, 0, -1), (0, 1, 0)),
)


def direction_to_equirect_uv(d):
    """Map unit directions ``(..., 3)`` to equirectangular ``(u, v)`` in ``[0, 1]``, shape (..., 2)."""
    d = np.asarray(d, dtype=np.float64)
    u = 0.5 - np.arctan2(d[..., 1], d[..., 0]) / (2 * np.pi)
    v = 0.5 + np.arcsin(np.clip(d[..., 2], -1.0, 1.0)) / np.pi
    return np.stack([u, v], axis=-1)


def equirect_uv_to_direction(uv):
    """Inverse of :func:`direction_to_equirect_uv`; ``uv`` shape ``(..., 2)`` → ``(..., 3)``."""
    uv = np.asarray(uv, dtype=np.float64)
    phi = (0.5 - uv[..., 0]) * 2 * np.pi
    lat = (uv[..., 1] - 0.5) * np.pi
    c = np.cos(lat)
    return np.stack([c * np.cos(phi), c * np.sin(phi), np.sin(lat)], axis=-1)


def equirect_directions(width, height):
    """Unit directions at the pixel centres of a ``height × width`` map (top row first)."""
    u = (np.arange(width) + 0.5) / width
    v = 1.0 - (np.arange(height) + 0.5) / height
    uu, vv = np.meshgrid(u, v)
    return equirect_uv_to_direction(np.stack([uu, vv], axis=-1))


def bilinear(img, x, y, wrap_x):
    """Bilinear sample of ``img (H, W, C)`` at continuous pixel coordinates (x right, y down).

    Pixel ``(row, col)`` has its centre at ``(col + 0.5, row + 0.5)``.  ``x`` wraps around when
    ``wrap_x``; otherwise both axes clamp to the edge pixels.
    """
    h, w = img.shape[:2]
    x = x - 0.5
    y = np.clip(y - 0.5, 0.0, h - 1.0)
    x0 = np.floor(x)
    y0 = np.floor(y)
    # Weights in the image's precision: float32 maps get float32 arithmetic (half the memory).
    wdtype = img.dtype if img.dtype in (np.float32, np.float64) else np.float64
    fx = (x - x0)[..., None].astype(wdtype, copy=False)
    fy = (y - y0)[..., None].astype(wdtype, copy=False)
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    x1 = x0 + 1
    y1 = np.minimum(y0 + 1, h - 1)
    if wrap_x:
        x0 %= w
        x1 %= w
    else:
        x0 = np.clip(x0, 0, w - 1)
        x1 = np.clip(x1, 0, w - 1)
        fx = np.clip(fx, 0.0, 1.0)
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bot * fy


def sample_equirect(img, d):
    """Bilinearly sample an equirectangular map ``(H, W, C)`` along world directions ``(..., 3)``.

    ``u`` wraps around (the -X seam is continuous); ``v`` clamps at the poles.  This is the
    numpy twin of the compositor's Map UV lookup (Bilinear, Extension X = Repeat,
    Extension Y = Extend).
    """
    img = np.asarray(img)
    h, w = img.shape[:2]
    uv = direction_to_equirect_uv(d)
    return bilinear(img, uv[..., 0] * w, (1.0 - uv[..., 1]) * h, wrap_x=True)


def face_directions(face, size, margin=0):
    """World directions at the pixel centres of one cube face render (top row first).

    Parameters
    ----------
    face : CubeFace
    size : int
        Inner face size ``N`` in pixels (the part covering exactly 90°).
    margin : int
        Extra pixels rendered on every side; the render is ``N + 2*margin`` square.
    """
    n = size + 2 * margin
    t = (np.arange(n) + 0.5) / n * 2.0 - 1.0  # -1..1 across the whole render
    t = t * (n / size)  # tangent coordinates; |t| <= 1 is the inner 90° face
    xs, ys = np.meshgrid(t, -t)
    f = np.asarray(face.forward, float)
    u = np.asarray(face.up, float)
    r = np.cross(f, u)
    d = xs[..., None] * r + ys[..., None] * u + f
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def stitch_cube_to_equirect(faces, size, margin, width=None, height=None, directions=None):
    """Resample six cube-face renders into a world-aligned equirectangular map.

    Each map pixel takes its value from the face whose axis is nearest its direction
    (the direction's largest component), by bilinear interpolation inside that face's render.
    Because every face render extends ``margin >= 1`` pixels past the face's 90° edge, the four
    texels a sample needs always exist in the same face, so seams are continuous up to the
    difference between two renders of the same direction.

    Parameters
    ----------
    faces : dict[str, numpy.ndarray]
        Face name (see :data:`CUBE_FACES`) → image ``(N_f+2m, N_f+2m, C)``, top row first.
        The faces may differ in size (``N_f``: each face at the density a shot needs there,
        :func:`.shot_plan.face_needs`); each is read at its own.
    size, margin : int
        The map's face size ``N`` (the largest ``N_f``) and the margin ``m`` every face was
        rendered with.
    width, height : int, optional
        Map size; default ``4N × 2N`` (the equator keeps the finest face's angular
        resolution).
    directions : numpy.ndarray, optional
        Sample these world directions ``(..., 3)`` instead of a full map's pixel centres.

    Returns
    -------
    numpy.ndarray
        ``(height, width, C)`` float32 (or ``directions.shape[:-1] + (C,)``).
    """
    if margin < 1:
        raise ValueError("stitching needs faces rendered with a margin of at least 1 pixel")
    first = next(iter(faces.values()))
    if directions is None:
        # Band by band, so that memory stays O(band) rather than a float64 direction grid and
        # float64 temporaries of the whole map (7680×3840 maps would need several GB).
        width = width or 4 * size
        height = height or 2 * size
        out = np.zeros((height, width, first.shape[-1]), dtype=np.float32)
        band = max(1, (1 << 20) // width)
        u = (np.arange(width) + 0.5) / width
        for r0 in range(0, height, band):
            rows = np.arange(r0, min(height, r0 + band))
            v = 1.0 - (rows + 0.5) / height
            uu, vv = np.meshgrid(u, v)
            d = equirect_uv_to_direction(np.stack([uu, vv], axis=-1))
            out[r0:r0 + len(rows)] = stitch_cube_to_equirect(faces, size, margin, directions=d)
        return out
    d = np.asarray(directions, dtype=np.float64)
    out = np.zeros(d.shape[:-1] + (first.shape[-1],), dtype=np.float32)
    axis = np.argmax(np.abs(d), axis=-1)
    for face in CUBE_FACES:
        f = np.asarray(face.forward, float)
        k = int(np.flatnonzero(f)[0])
        sel = (axis == k) & (np.sign(d[..., k]) == f[k])
        if not np.any(sel):
            continue
        ds = d[sel]
        depth = ds @ f
        r = np.cross(f, face.up)
        x = (ds @ r) / depth  # tangent coordinates in [-1, 1]
        y = (ds @ np.asarray(face.up, float)) / depth
        img = np.asarray(faces[face.name], np.float32)
        n = img.shape[0]  # this face's render: its inner size + 2 margins
        scale = (n - 2 * margin) / 2.0
        px = x * scale + n / 2.0
        py = -y * scale + n / 2.0
        out[sel] = bilinear(img, px, py, wrap_x=False)
    return out
