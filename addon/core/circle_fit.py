# SPDX-License-Identifier: GPL-3.0-or-later
"""Measuring an outline on an image: threshold, boundary, circle and ellipse fits (pure numpy).

Used to check the Penrose–Terrell result (an aberrated sphere's outline stays a circle: the
aberration of light is conformal) on rendered images: :func:`outline_circle` finds the bright
blob at a seed pixel, its sub-pixel outline, and fits a circle (Kåsa's algebraic least squares)
and an ellipse (for the axis ratio).

References
----------
.. [1] I. Kåsa, "A circle fitting procedure and its error analysis", IEEE Transactions on
   Instrumentation and Measurement IM-25 (1976) 8–14.
.. [2] R. Penrose, "The apparent shape of a relativistically moving sphere", Proc. Cambridge
   Philos. Soc. 55 (1959) 137–139.

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
>>> cx, cy, r, res = fit_circle(3 + 2 * np.cos(t), -1 + 2 * np.sin(t))
>>> round(cx, 9), round(cy, 9), round(r, 9), float(np.abs(res).max()) < 1e-9
(3.0, -1.0, 2.0, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CircleFit:
    """A circle fitted to an outline, in pixels (x right, y down, pixel centres at +½).

    ``rms`` and ``max`` are the radial residuals of the outline points from the circle;
    ``axis_ratio`` is minor / major axis of the best-fitting ellipse through the same points
    (1 for a circle), a measure of roundness that does not depend on the size.
    """

    cx: float
    cy: float
    radius: float
    rms: float
    max: float
    points: int
    level: float
    axis_ratio: float


def _grow(region, allowed):
    """Flood-fill ``region`` (4-connected) within ``allowed``, to a fixed point."""
    while True:
        g = region.copy()
        g[1:] |= region[:-1]
        g[:-1] |= region[1:]
        g[:, 1:] |= region[:, :-1]
        g[:, :-1] |= region[:, 1:]
        g &= allowed
        if np.array_equal(g, region):
            return region
        region = g


def component(mask, seed):
    """The 4-connected component of ``mask`` holding ``seed`` (row, col), or the one nearest it."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        raise ValueError("nothing above the threshold")
    if not mask[seed]:
        rr, cc = np.nonzero(mask)
        i = int(np.argmin((rr - seed[0]) ** 2 + (cc - seed[1]) ** 2))
        seed = (rr[i], cc[i])
    start = np.zeros_like(mask)
    start[seed] = True
    return _grow(start, mask)


def fill_holes(mask):
    """``mask`` with every hole (background not connected to the image border) filled."""
    border = np.zeros_like(mask)
    border[0] = border[-1] = True
    border[:, 0] = border[:, -1] = True
    return ~_grow(~mask & border, ~mask)


def fit_circle(x, y):
    """Algebraic (Kåsa) least-squares circle through points: min Σ (x² + y² + Dx + Ey + F)².

    Returns
    -------
    (cx, cy, r, residuals)
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.size < 3:
        raise ValueError("a circle needs at least 3 points")
    a = np.stack([x, y, np.ones_like(x)], axis=1)
    (d, e, f), *_ = np.linalg.lstsq(a, -(x * x + y * y), rcond=None)
    cx, cy = float(-d / 2), float(-e / 2)
    r = math.sqrt(max(cx * cx + cy * cy - f, 0.0))
    return cx, cy, r, np.hypot(x - cx, y - cy) - r


def ellipse_axis_ratio(x, y):
    """Minor / major axis of the least-squares conic through the points (an ellipse; 1: circle).

    The conic a x² + b xy + c y² + d x + e y + f = 0 is the smallest singular vector of the
    design matrix of the centred, scaled points; its axes go as 1/√eigenvalues of [[a, b/2],
    [b/2, c]].
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    s = max(float(np.std(x)), float(np.std(y)), 1e-12)
    u, v = (x - x.mean()) / s, (y - y.mean()) / s
    a = np.stack([u * u, u * v, v * v, u, v, np.ones_like(u)], axis=1)
    c = np.linalg.svd(a, full_matrices=False)[2][-1]
    ev = np.linalg.eigvalsh(np.array([[c[0], c[1] / 2], [c[1] / 2, c[2]]]))
    if ev[0] * ev[1] <= 0:  # not an ellipse at all
        return 0.0
    return float(math.sqrt(min(abs(ev[0]), abs(ev[1])) / max(abs(ev[0]), abs(ev[1]))))


def _edge_points(gray, region, level, subpixel):
    """Outline points of ``region``: boundary pixel centres, or the threshold crossings between
    each boundary pixel and its outside 4-neighbours (linear interpolation: sub-pixel)."""
    if not subpixel:
        p = np.pad(region, 1)
        inner = (p[1:-1, 1:-1] & p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:])
        rr, cc = np.nonzero(region & ~inner)
        return cc + 0.5, rr + 0.5
    xs, ys = [], []
    for axis in (0, 1):
        lo = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
        hi = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
        for a, b, sign in ((lo, hi, 1.0), (hi, lo, -1.0)):  # a inside, b outside
            edge = region[a] & ~region[b]
            rr, cc = np.nonzero(edge)
            vin, vout = gray[a][rr, cc], gray[b][rr, cc]
            t = np.clip((vin - level) / np.maximum(vin - vout, 1e-12), 0.0, 1.0)
            off = 0 if sign > 0 else 1  # index of the inside pixel in the full image
            r0 = rr + (off if axis == 0 else 0)
            c0 = cc + (off if axis == 1 else 0)
            ys.append(r0 + 0.5 + (sign * t if axis == 0 else 0.0))
            xs.append(c0 + 0.5 + (sign * t if axis == 1 else 0.0))
    return np.concatenate(xs), np.concatenate(ys)


def local_max(gray, size):
    """The maximum of ``gray`` over a ``size`` × ``size`` window around each pixel."""
    r = size // 2
    p = np.pad(gray, r, mode="constant")
    return np.lib.stride_tricks.sliding_window_view(p, (2 * r + 1, 2 * r + 1)).max(axis=(-2, -1))


def outline_circle(gray, *, level=0.25, seed=None, subpixel=True, local=None):
    """Fit a circle to the outline of the bright blob at ``seed`` (default: the image centre).

    The blob is the connected region above ``level`` × its 90th-percentile brightness (found
    first at 2 % of the image maximum), holes filled (a dim grid line inside is not an edge).
    Its outline is either the boundary pixels' centres or, with ``subpixel``, where the
    brightness crosses the level between a boundary pixel and its outside neighbour.

    With ``local`` (a window size in pixels), the brightness is first divided by its maximum
    over that window, so the level is a fraction of the blob's *local* brightness: for a blob
    that is much brighter on one side (the searchlight), whose edge would otherwise be found
    further in on its dim side.

    Parameters
    ----------
    gray : numpy.ndarray
        ``(H, W)`` brightness, black background (e.g. the max of R, G, B).

    Returns
    -------
    CircleFit
    """
    gray = np.asarray(gray, dtype=np.float64)
    if gray.ndim != 2:
        raise ValueError(f"expected a 2-D brightness image, got shape {gray.shape}")
    h, w = gray.shape
    seed = seed or (h // 2, w // 2)
    r0, c0 = seed
    near = float(gray[max(0, r0 - 5):r0 + 6, max(0, c0 - 5):c0 + 6].max())
    rough = component(gray > 0.02 * (near if near > 0 else gray.max()), seed)
    if local:
        size = int(local)
        peak = local_max(gray, size)
        near_blob = local_max(rough.astype(np.float64), 2 * size + 1) > 0
        gray = np.where(near_blob & (peak > 0), gray / np.where(peak > 0, peak, 1.0), 0.0)
    thr = level * float(np.percentile(gray[rough], 90))
    region = fill_holes(component(gray > thr, seed))
    if region[0].any() or region[-1].any() or region[:, 0].any() or region[:, -1].any():
        raise ValueError("the blob touches the image border: its outline is incomplete")
    x, y = _edge_points(gray, region, thr, subpixel)
    cx, cy, r, res = fit_circle(x, y)
    return CircleFit(float(cx), float(cy), float(r), float(np.sqrt(np.mean(res ** 2))),
                     float(np.abs(res).max()), int(x.size), thr, ellipse_axis_ratio(x, y))


