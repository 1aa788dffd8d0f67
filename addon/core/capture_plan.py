# SPDX-License-Identifier: GPL-3.0-or-later
r"""The adaptive capture plan: which rest-frame directions a view needs, at what density (numpy).

The full capture renders the whole rest-frame sky at one resolution.  The view, however, needs
only the rest-frame region its pixels look at, and there at a resolution that follows the local
scale factor of the aberration map (docs/how-it-works.md, "`--capture adaptive`"): aberration is
conformal with :math:`d\Omega_{obs} = D^2\, d\Omega_{rest}`, so a small angle :math:`\delta` in
the observer's frame spans :math:`\delta / D` in the rest frame S.  Forward (D < 1) the view
needs a large region coarsely, backward (D > 1) a small one finely.  This module plans the
renders that cover exactly that, with no bpy.

The observer map
----------------
The adaptive map is stored not in S but in the frame of an observer moving with the *map
velocity* :math:`\beta_c` (the frame's β): texel ``t`` stands for the direction
:math:`d_{map}(t)` in that frame and holds the rest-frame radiance along
:math:`d_{rest} = \mathrm{obs\_to\_rest}(d_{map}, \beta_c)`.  The lens ("Starbow Lens", panel
*Map*) looks an output pixel up as

.. math:: d_{obs} \xrightarrow{\ \beta\ } d_{rest} \xrightarrow{\ -\beta_c\ } d_{map}
          \xrightarrow{R_{map}^T} p \xrightarrow{\text{projection}} (a, b)
          \xrightarrow{\text{window}} (u, v) = (a\,s_u + o_u,\ b\,s_v + o_v),

so with :math:`\beta_c = \beta` it reads the map at exactly the output's own directions.  Two
projections (:class:`ObserverMap`):

* ``'PERSP'`` for perspective outputs: the output's own image plane (``p`` in camera axes,
  :math:`(a, b) = (p_x, p_y)/(-p_z)`), the output's pixel pitch, its pixel grid extended by a
  margin and padded to the 2:1 shape of a radiance map, so that **texel centres are output pixel
  centres** and the lens's bilinear lookup reads single texels: no second resampling.
* ``'EQUIRECT'`` for 360° outputs: Blender's equirectangular mapping (:mod:`.sphere`) in the
  camera's frame (map +X = the view direction, +Z = the camera's up), again the output's own
  grid when the output is 2:1.

With :math:`\beta_c = 0`, :math:`R_{map} = I`, EQUIRECT and the identity window the lens is the
full capture's lens, unchanged.

Density and tiles
-----------------
An output pixel of angular size :math:`\delta` (the square root of its solid angle:
:math:`\sqrt{s_x s_y}\cos^{3/2}\psi` at the angle :math:`\psi` off a perspective camera's axis;
:math:`\pi/H` for a 360° output) asks for rest-frame pixels no larger than
:math:`h = \delta / (k D)` with :math:`D = \gamma(1 - \beta\cdot d_{obs})` and the oversampling
factor ``k``.  Because :math:`d\Omega_{obs} = D^2 d\Omega_{rest}`, the rest-frame pixel count
this asks for is :math:`k^2 \sum \Omega_{pixel}/\delta^2`: the output's own pixel count
(perspective) for every β.  The plan gets close to it with perspective *tiles* rendered in S:

1. **cells.**  The needed texels are partitioned by a binary tree of cells.  Aberration keeps
   the azimuth :math:`\phi` about the direction of motion :math:`\hat u` and D depends only on
   the polar angle :math:`\theta` from it, so cells are cut on :math:`\ln h` (the density),
   :math:`\theta` or :math:`\phi` (about :math:`\hat u`; about the view axis at rest), whichever
   makes the two halves' tiles cheapest.  Refinement is best-first: the cell with the most to
   gain (its tile's pixels over its ideal count; a cell no single tile can serve first) is cut
   next, also where that does not pay at once (a cap about :math:`\hat u` only pays once the
   ring around it is cut into sectors), every partition met is remembered, and the cheapest
   one (pixels + ``tile_cost`` per render) that renders at most ``budget`` × the output's
   pixels is kept (:data:`PATIENCE`, ``max_tiles``).  Planning looks at a regular subsample of
   about :data:`PLANNING_TEXELS` texels.
2. **tiles** (:func:`fit_tile`).  A cell's tile is a perspective camera in S aimed at the
   centre of the bounding rectangle of the cell's rest-frame directions on its tangent plane,
   rolled to the smallest such rectangle, off-axis (lens shift) where the rectangle is not
   centred, with square pixels as large as the cell allows: a plane pixel :math:`\Delta t`
   spans :math:`\Delta t\cos^{3/2}\varphi` (√ solid angle) at :math:`\varphi` off the axis,
   and that must not exceed h at any texel.  The pixel centres bracket every texel
   (Blender's 4-pixel minimum per side).  Tiles reach at most :data:`MAX_TILE_ANGLE` off their
   axis (75° after the exact fit): near :math:`\hat u` a small observer region fans out over
   most of S, and those cells are cut on.  The kept partition's tiles are fitted again to all
   their texels (rims from the cells' boundaries).
3. **resampling** (:meth:`CapturePlan.assemble`).  Each texel is looked up in its own cell's
   tile by :func:`catmull_rom` (bicubic, clamped to the nearest four pixels): with tiles at
   about one pixel per output pixel a bilinear lookup would blur by a quarter pixel² and be
   less exact than the full capture forward, where its map is far finer than the view needs.

Measured (``benchmarks/bench_adaptive.py``; property test in ``tests/test_capture_plan.py``):
at most 2× the output's pixels for every |β| ≤ 0.999 and view direction from about 160 pixels
across; tiny outputs reach more forward at β = 0.999 (64 × 48: 2.3×, 32 × 24: 3.2×, with the
extra minified density: accuracy first), where each of up to some 250 tiles pays for its rim
and Blender's minimum size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from . import optics, sphere
from .camera import CameraModel

__all__ = [
    "MAX_TILE_ANGLE",
    "TILE_MARGIN",
    "ObserverMap",
    "Tile",
    "CapturePlan",
    "observer_map",
    "texel_pixel_angle",
    "plan_capture",
    "euler_xyz",
    "catmull_rom",
    "fit_tile",
    "default_tile_cost",
]

#: The largest angle (radians) between a tile's axis and a direction it must cover.  A
#: perspective tile oversamples its rim by ``1/cos`` of that angle per axis.
MAX_TILE_ANGLE = math.radians(60.0)
#: Extra pixels on every side of a tile beyond the pixel centres that bracket its texels.
TILE_MARGIN = 0
#: The largest cube face an adaptive plan may fall back to (the automatic face size's bound).
MAX_FACES_SIZE = 2048
#: Blender's smallest render resolution per side.
MIN_TILE_PIXELS = 4

_PROJECTIONS = ("PERSP", "EQUIRECT")


def euler_xyz(rotation):
    """Euler XYZ angles (radians) of a rotation matrix, Blender's convention ``Rz Ry Rx``.

    The numpy twin of :func:`starbow.node_groups.lens.rotation_to_euler_xyz` (which uses
    mathutils) for plain rotation matrices.
    """
    r = np.asarray(rotation, dtype=np.float64)
    sy = math.hypot(r[0, 0], r[1, 0])
    if sy > 1e-9:
        x = math.atan2(r[2, 1], r[2, 2])
        y = math.atan2(-r[2, 0], sy)
        z = math.atan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: y = ±90°
        x = math.atan2(-r[1, 2], r[1, 1])
        y = math.atan2(-r[2, 0], sy)
        z = 0.0
    return (x, y, z)


# --------------------------------------------------------------------------------------------
# The observer map
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ObserverMap:
    """Geometry of a radiance map stored in the frame of an observer moving with ``beta``.

    Parameters
    ----------
    projection : {'PERSP', 'EQUIRECT'}
    width, height : int
        Map size in texels (``width == 2 * height``, as every radiance map).
    rotation : numpy.ndarray
        3×3: the map frame's axes in world coordinates.  PERSP: camera axes (+X right, +Y up,
        looking along −Z); EQUIRECT: :mod:`.sphere`'s (+X at the map's centre, +Z up).
    beta : tuple of float
        The map velocity :math:`\\beta_c` (world frame).
    scale, offset : tuple of float
        The window: ``u = a * scale[0] + offset[0]``, ``v = b * scale[1] + offset[1]`` from the
        projection's coordinates ``(a, b)`` (PERSP: the image plane at z = −1; EQUIRECT:
        equirectangular ``(u, v)``).  Texel ``(row, col)`` (top row first) has its centre at
        ``u = (col + ½)/width``, ``v = 1 − (row + ½)/height``.
    needed : tuple of int
        ``(r0, r1, c0, c1)``: the texel rows and columns (top row first, half-open) that the
        view reads; the rest is padding, filled from the nearest needed texel.
    """

    projection: str
    width: int
    height: int
    rotation: np.ndarray
    beta: tuple
    scale: tuple = (1.0, 1.0)
    offset: tuple = (0.0, 0.0)
    needed: tuple = None

    def __post_init__(self):
        if self.projection not in _PROJECTIONS:
            raise ValueError(f"map projection must be one of {_PROJECTIONS}, "
                             f"got {self.projection!r}")
        w, h = int(self.width), int(self.height)
        if h < 1 or w != 2 * h:
            raise ValueError(f"a radiance map is H × 2H texels, got {w} × {h}")
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "height", h)
        r = np.asarray(self.rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r.T @ r, np.eye(3), atol=1e-6) \
                or np.linalg.det(r) < 0:
            raise ValueError("the map rotation must be a proper 3×3 rotation matrix")
        object.__setattr__(self, "rotation", r)
        b = optics.validate_beta(self.beta, name="map beta")
        if b.shape != (3,):
            raise ValueError("the map beta must be one 3-vector")
        object.__setattr__(self, "beta", tuple(float(x) for x in b))
        su, sv = (float(x) for x in self.scale)
        if not (su != 0 and sv != 0 and math.isfinite(su) and math.isfinite(sv)):
            raise ValueError(f"map window scale must be finite and non-zero, got {self.scale}")
        object.__setattr__(self, "scale", (su, sv))
        object.__setattr__(self, "offset", tuple(float(x) for x in self.offset))
        need = (0, h, 0, w) if self.needed is None else tuple(int(x) for x in self.needed)
        r0, r1, c0, c1 = need
        if not (0 <= r0 < r1 <= h and 0 <= c0 < c1 <= w):
            raise ValueError(f"needed texels {need} outside a {w} × {h} map")
        object.__setattr__(self, "needed", need)

    # -- texels ↔ directions ----------------------------------------------------------------
    def texel_coordinates(self, rows, cols):
        """Projection coordinates ``(a, b)`` of texel centres (top row first indices)."""
        u = (np.asarray(cols, dtype=np.float64) + 0.5) / self.width
        v = 1.0 - (np.asarray(rows, dtype=np.float64) + 0.5) / self.height
        return (u - self.offset[0]) / self.scale[0], (v - self.offset[1]) / self.scale[1]

    def texel_directions(self, rows, cols):
        """World directions (in the map velocity's frame) of texel centres, shape ``(..., 3)``."""
        a, b = self.texel_coordinates(rows, cols)
        a, b = np.broadcast_arrays(a, b)
        if self.projection == "PERSP":
            p = np.stack([a, b, -np.ones_like(a)], axis=-1)
            p /= np.linalg.norm(p, axis=-1, keepdims=True)
        else:
            p = sphere.equirect_uv_to_direction(np.stack([a, b], axis=-1))
        return p @ self.rotation.T

    def directions(self):
        """World directions of every texel centre, ``(height, width, 3)``, top row first."""
        rows, cols = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        return self.texel_directions(rows, cols)

    def uv(self, d_map):
        """Map UV ``(u, v)`` and validity of world directions in the map velocity's frame.

        The lens computes exactly this; a PERSP map has nothing behind its image plane
        (``valid`` False there: the lens masks it to black).
        """
        p = np.asarray(d_map, dtype=np.float64) @ self.rotation
        if self.projection == "PERSP":
            valid = p[..., 2] < 0
            depth = np.maximum(-p[..., 2], 1e-6)
            a, b = p[..., 0] / depth, p[..., 1] / depth
        else:
            valid = np.ones(p.shape[:-1], dtype=bool)
            uv = sphere.direction_to_equirect_uv(p)
            a, b = uv[..., 0], uv[..., 1]
        return a * self.scale[0] + self.offset[0], b * self.scale[1] + self.offset[1], valid

    def sample(self, image, d_obs, beta):
        """Numpy twin of the lens's map lookup: the map ``image`` seen along ``d_obs`` at ``beta``.

        ``d_rest = obs_to_rest(d_obs, beta)``, ``d_map = rest_to_obs(d_rest, map beta)``, then
        Map UV's bilinear lookup (Repeat × Extend) at :meth:`uv`; black where not ``valid``.
        """
        d_rest = optics.obs_to_rest(d_obs, beta)
        d_map = optics.rest_to_obs(d_rest, np.asarray(self.beta))
        u, v, valid = self.uv(d_map)
        img = np.asarray(image, dtype=np.float32)
        out = sphere.bilinear(img, u * self.width, (1.0 - v) * self.height, wrap_x=True)
        return np.where(valid[..., None], out, 0.0).astype(np.float32)

    def lens_values(self):
        """The lens's *Map* inputs (rotation as a matrix; the lens module turns it into Euler)."""
        return {
            "Map Projection": "Perspective" if self.projection == "PERSP" else "Equirectangular",
            "Map Rotation": self.rotation.copy(),
            "Map Beta": self.beta,
            "Map Scale": (self.scale[0], self.scale[1], 1.0),
            "Map Offset": (self.offset[0], self.offset[1], 0.0),
        }

    def describe(self):
        return {"projection": self.projection, "width": self.width, "height": self.height,
                "rotation": np.round(self.rotation, 12).tolist(), "beta": list(self.beta),
                "scale": list(self.scale), "offset": list(self.offset),
                "needed": list(self.needed)}


def _camera_rotation(camera):
    r = np.asarray(camera.rotation, dtype=np.float64)
    n = np.linalg.norm(r, axis=0)
    return r / n


def observer_map(camera, beta, *, margin=1):
    """The observer map of an output ``camera`` at velocity ``beta`` (map velocity = ``beta``).

    Perspective: the output's image plane and pixel pitch, ``margin`` texels added on every
    side (slack for a slightly different β, e.g. a viewport preview), then padded to 2:1 (the
    padding is filled from the nearest needed texel, not rendered); the
    output pixel ``(row, col)`` is texel ``(row + top, col + left)``.  360°: the camera's own
    equirectangular grid (``max(H, ⌈W/2⌉)`` rows).
    """
    b = optics.validate_beta(beta)
    if b.shape != (3,):
        raise ValueError("beta must be one 3-vector")
    margin = int(margin)
    if margin < 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    rot = _camera_rotation(camera)
    w, h = int(camera.width), int(camera.height)
    if camera.projection == "EQUIRECT":
        r_map = np.stack([-rot[:, 2], -rot[:, 0], rot[:, 1]], axis=1)
        hm = max(h, -(-w // 2))
        return ObserverMap("EQUIRECT", 2 * hm, hm, r_map, tuple(b))
    sx, sy, ox, oy = camera.plane_params()
    hm = max(h + 2 * margin, -(-(w + 2 * margin) // 2))
    wm = 2 * hm
    left = (wm - w) // 2
    bottom = (hm - h) // 2
    # Texel column c (from the left) and row rb (from the bottom) sit on the output pixel
    # (c - left, rb - bottom): x = (c + ½) sx + ox - left sx.
    oxm, oym = ox - left * sx, oy - bottom * sy
    scale = (1.0 / (sx * wm), 1.0 / (sy * hm))
    offset = (-oxm / (sx * wm), -oym / (sy * hm))
    top = hm - bottom - h  # rows above the image, top row first
    needed = (top - margin, top + h + margin, left - margin, left + w + margin)
    return ObserverMap("PERSP", wm, hm, rot, tuple(b), scale, offset, needed)


def texel_pixel_angle(camera, omap, rows, cols):
    """The output's local pixel size (radians) at texel centres: :math:`\\delta` of the density.

    Perspective: the square root of the output pixel's solid angle,
    :math:`\\sqrt{s_x s_y}\\cos^{3/2}\\psi`; 360°: the output's equatorial pixel,
    ``min(π/H, 2π/W)``.
    """
    if camera.projection == "EQUIRECT":
        d = min(math.pi / camera.height, 2 * math.pi / camera.width)
        return np.full(np.broadcast(np.asarray(rows), np.asarray(cols)).shape, d)
    sx, sy, _, _ = camera.plane_params()
    a, b = omap.texel_coordinates(rows, cols)
    cos_psi = 1.0 / np.sqrt(1.0 + a * a + b * b)
    return math.sqrt(sx * sy) * cos_psi ** 1.5


def _texel_solid_angle(omap, rows, cols):
    a, b = omap.texel_coordinates(rows, cols)
    su, sv = abs(omap.scale[0]), abs(omap.scale[1])
    da, db = 1.0 / (omap.width * su), 1.0 / (omap.height * sv)
    if omap.projection == "PERSP":
        return da * db / (1.0 + a * a + b * b) ** 1.5
    lat = (b - 0.5) * math.pi
    return (2 * math.pi * da) * (math.pi * db) * np.cos(lat)


# --------------------------------------------------------------------------------------------
# Tiles
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Tile:
    """One perspective render in the rest frame S.

    Parameters
    ----------
    rotation : numpy.ndarray
        3×3 world rotation of the tile camera (columns: camera +X, +Y, +Z; it looks along −Z).
    width, height : int
        Resolution in pixels.
    pixel : float
        Pixel size on the image plane at distance 1 (square pixels).
    center : tuple of float
        The image centre on that plane, ``(x, y)`` in camera axes (the lens shift).
    index : int
        Its position in the plan (the label of the map texels it fills).
    """

    rotation: np.ndarray
    width: int
    height: int
    pixel: float
    center: tuple
    index: int = -1

    @property
    def pixels(self):
        return self.width * self.height

    @property
    def plane_width(self):
        return self.width * self.pixel

    def blender_camera(self, sensor_width=36.0):
        """``dict(lens, sensor_width, sensor_fit, shift_x, shift_y)`` for a Blender camera."""
        pw = self.plane_width
        return {"lens": sensor_width / pw, "sensor_width": sensor_width,
                "sensor_fit": "HORIZONTAL", "shift_x": self.center[0] / pw,
                "shift_y": self.center[1] / pw}

    def camera_model(self):
        """The tile as a :class:`CameraModel`: what Blender renders with
        :meth:`blender_camera`."""
        c = self.blender_camera()
        return CameraModel(self.width, self.height, projection="PERSP", lens=c["lens"],
                           sensor_width=c["sensor_width"], sensor_height=c["sensor_width"],
                           sensor_fit="HORIZONTAL", shift_x=c["shift_x"],
                           shift_y=c["shift_y"], rotation=self.rotation)

    def pixel_coordinates(self, d_rest):
        """Continuous pixel coordinates ``(x, y)`` (x right from the left edge, y down from the
        top; pixel ``(row, col)`` has its centre at ``(col + ½, row + ½)``) and validity."""
        p = np.asarray(d_rest, dtype=np.float64) @ self.rotation
        valid = p[..., 2] < 0
        depth = np.maximum(-p[..., 2], 1e-300)
        x = (p[..., 0] / depth - self.center[0]) / self.pixel + 0.5 * self.width
        y = 0.5 * self.height - (p[..., 1] / depth - self.center[1]) / self.pixel
        return x, y, valid

    def sample(self, image, d_rest):
        """Look a rendered tile ``image`` ``(height, width, C)`` up along ``d_rest``
        (:func:`catmull_rom`)."""
        x, y, _ = self.pixel_coordinates(d_rest)
        return catmull_rom(image, x, y)

    def describe(self):
        return {"rotation": np.round(self.rotation, 12).tolist(), "width": self.width,
                "height": self.height, "pixel": float(self.pixel),
                "center": [float(c) for c in self.center]}


def _catmull_rom_weights(t):
    t2 = t * t
    t3 = t2 * t
    return (0.5 * (-t3 + 2.0 * t2 - t), 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
            0.5 * (-3.0 * t3 + 4.0 * t2 + t), 0.5 * (t3 - t2))


def catmull_rom(image, x, y):
    """Bicubic (Catmull-Rom) lookup of ``image`` ``(H, W, C)`` at pixel coordinates ``(x, y)``.

    ``x`` right, ``y`` down, pixel ``(row, col)`` centred at ``(col + ½, row + ½)``, as
    :func:`.sphere.bilinear`.  The image is extended by one pixel of linear extrapolation
    (so a lookup between the outermost pixel centres needs no margin), and the result is
    clamped to the range of the four nearest pixels: no ringing at edges, never negative
    where they are not.  Its error on smooth content is O(h⁴), against O(h²) and a blur of
    a quarter pixel² for bilinear, which is what lets the tiles get by at one pixel per
    output pixel.  Positions outside the pixel centres clamp to the edge.
    """
    img = np.asarray(image, dtype=np.float32)
    h, w = img.shape[:2]
    if h < 2 or w < 2:
        return sphere.bilinear(img, x, y, wrap_x=False)
    ext = np.empty((h + 2, w + 2) + img.shape[2:], dtype=np.float32)
    ext[1:-1, 1:-1] = img
    ext[0, 1:-1] = 2.0 * img[0] - img[1]
    ext[-1, 1:-1] = 2.0 * img[-1] - img[-2]
    ext[:, 0] = 2.0 * ext[:, 1] - ext[:, 2]
    ext[:, -1] = 2.0 * ext[:, -2] - ext[:, -3]
    xs = np.clip(np.asarray(x, dtype=np.float64) - 0.5, 0.0, w - 1.0)
    ys = np.clip(np.asarray(y, dtype=np.float64) - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(xs).astype(np.int64), w - 2)
    y0 = np.minimum(np.floor(ys).astype(np.int64), h - 2)
    wx = _catmull_rom_weights((xs - x0).astype(np.float32)[..., None])
    wy = _catmull_rom_weights((ys - y0).astype(np.float32)[..., None])
    out = 0.0
    lo = hi = None
    for j in range(4):
        row = 0.0
        for i in range(4):
            v = ext[y0 + j, x0 + i]  # ext index = pixel index + 1
            row = row + wx[i] * v
            if 1 <= i <= 2 and 1 <= j <= 2:
                lo = v if lo is None else np.minimum(lo, v)
                hi = v if hi is None else np.maximum(hi, v)
        out = out + wy[j] * row
    return np.clip(out, lo, hi).astype(np.float32)


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _orthonormal_basis(c):
    """Two unit vectors perpendicular to ``c`` (and to each other)."""
    a = (0.0, 0.0, 1.0) if abs(c[2]) < 0.9 else (1.0, 0.0, 0.0)
    e1 = _cross(a, c)
    e1 /= math.sqrt(e1 @ e1)
    return e1, _cross(c, e1)


_DIRECTIONS = np.linspace(0.0, np.pi, 24, endpoint=False)
_DIR_VECS = np.stack([np.cos(_DIRECTIONS), np.sin(_DIRECTIONS)])


def _extreme_points(x, y):
    """The points extreme along 24 directions: the bounding box at any roll is theirs (to
    within the hull's curvature between neighbouring directions, ~0.2 %)."""
    if x.size <= 200:
        return x, y
    proj = _DIR_VECS[0][:, None] * x
    proj += _DIR_VECS[1][:, None] * y  # (directions, points), rows contiguous
    keep = np.unique(np.concatenate([proj.argmin(axis=1), proj.argmax(axis=1)]))
    return x[keep], y[keep]


def _best_roll(x, y, pixel, hint=None):
    """The roll (radians) whose axis-aligned bounding box of the points (x, y) is smallest.

    A coarse search over [0°, 90°) in 7.5° steps (and the ``hint``), then 1° and 0.1° steps
    around the best, on the extreme points only.
    """
    x, y = _extreme_points(x, y)

    def best_of(rolls):
        cr, sr = np.cos(rolls)[:, None], np.sin(rolls)[:, None]
        xr = cr * x + sr * y
        yr = cr * y - sr * x
        # (max - min: np.ptp's own arithmetic, without its per-call overhead)
        area = (xr.max(axis=1) - xr.min(axis=1) + pixel) * \
            (yr.max(axis=1) - yr.min(axis=1) + pixel)
        return float(rolls[int(area.argmin())])

    coarse = np.radians(np.arange(0.0, 90.0, 7.5))
    if hint is not None:
        coarse = np.append(coarse, float(hint) % (math.pi / 2))
    best = best_of(coarse)
    for step in (math.radians(1.0), math.radians(0.1)):
        best = best_of(best + step * np.arange(-7, 8))
    return best


def fit_tile(d_rest, h, *, rim=None, cos_max=math.cos(MAX_TILE_ANGLE), pad=0.0, index=-1,
             hint_axis=None):
    """The smallest perspective tile covering rest directions ``d_rest`` at pixel sizes ``h``.

    The tile looks at the centre of their bounding rectangle on its tangent plane, is rolled
    to the smallest such rectangle, and its square pixels are as large as allowed: a pixel
    ``Δt`` on the plane spans ``Δt cos^{3/2}φ`` (the square root of its solid angle) at ``φ``
    off the axis, which must not exceed ``h`` anywhere.  Every direction lies between pixel
    centres (bilinear lookups never fall off the tile).

    Parameters
    ----------
    d_rest : numpy.ndarray
        ``(N, 3)`` unit rest-frame directions.
    h : numpy.ndarray
        ``(N,)`` largest pixel angle allowed at each.
    rim : numpy.ndarray, optional
        Indices of the directions that decide the bounding rectangle (the image of a region's
        boundary bounds the image of the region); default all.
    cos_max : float
        ``None`` is returned if some direction lies more than ``acos(cos_max)`` off the axis.
    pad : float
        Extra size on each side, on the tangent plane (the planner's subsample may miss the
        extremes by a little).
    index : int
    hint_axis : numpy.ndarray, optional
        Also try the roll that aligns the tile's x with the azimuth about this axis.
    """
    d = np.asarray(d_rest, dtype=np.float64)
    dr = d if rim is None else d[rim]
    c = dr.sum(axis=0)
    n = math.sqrt(c @ c)
    if n < 1e-9 * len(dr):
        return None
    c /= n
    h = np.asarray(h, dtype=np.float64)
    pixel = None
    for it in range(6):  # aim at the centre of the (rolled) bounding rectangle
        cos_phi = dr @ c
        if cos_phi.min() < cos_max:
            return None
        e1, e2 = _orthonormal_basis(c)
        x = (dr @ e1) / cos_phi
        y = (dr @ e2) / cos_phi
        if pixel is None:
            cos_all = cos_phi if rim is None else d @ c
            pixel = float(np.min(h / np.maximum(cos_all, 1e-9) ** 1.5))
        hint = None
        if hint_axis is not None:  # align x with the azimuthal direction about that axis
            t = _cross(hint_axis, c)
            if t @ t > 1e-18:
                hint = math.atan2(float(t @ e2), float(t @ e1))
        roll = _best_roll(x, y, pixel, hint)
        cr, sr = math.cos(roll), math.sin(roll)
        ex = cr * e1 + sr * e2
        ey = -sr * e1 + cr * e2
        xr = cr * x + sr * y
        yr = -sr * x + cr * y
        xm = 0.5 * float(xr.min() + xr.max())
        ym = 0.5 * float(yr.min() + yr.max())
        if xm * xm + ym * ym < (0.01 * pixel) ** 2 or it == 5:
            break
        c = c + xm * ex + ym * ey
        c /= math.sqrt(c @ c)
        pixel = None
    cos_all = cos_phi if rim is None else d @ c
    if cos_all.min() < cos_max:
        return None
    pixel = float(np.min(h / cos_all ** 1.5))

    def size(span):  # pixel centres bracket the span, TILE_MARGIN more on each side
        return max(MIN_TILE_PIXELS,
                   int(math.ceil((span + 2 * pad) / pixel + 1 + 2 * TILE_MARGIN - 1e-9)))

    nx, ny = size(float(np.ptp(xr))), size(float(np.ptp(yr)))
    center = (0.5 * float(xr.min() + xr.max()), 0.5 * float(yr.min() + yr.max()))
    return Tile(np.stack([ex, ey, -c], axis=1), nx, ny, pixel, center, int(index))


class _Texels:
    """The needed texels of a map with what the planner needs of each (flat arrays)."""

    def __init__(self, camera, omap, beta, oversample, axis, minified=1.0):
        r0, r1, c0, c1 = omap.needed
        rows, cols = np.meshgrid(np.arange(r0, r1), np.arange(c0, c1), indexing="ij")
        self.rows, self.cols = rows.ravel(), cols.ravel()
        d_map = omap.texel_directions(self.rows, self.cols)
        self.d_rest, dop = optics.observer_to_rest(d_map, beta)
        delta = texel_pixel_angle(camera, omap, self.rows, self.cols)
        # Where the sky is strongly minified extra density goes: ``minified`` × at D <= 1/16,
        # none at D >= 1/4 (in log D).  Only there is a full capture's map at face = width
        # finer than the output's own pixels by several times.
        self.minified_weight = np.clip(0.5 * np.log2(MINIFIED_FROM / dop), 0.0, 1.0)
        k = float(oversample) * (1.0 + (float(minified) - 1.0) * self.minified_weight)
        self.k = float(np.median(k))
        self.h = delta / (k * dop)
        # What an exact density would render per texel (the plan's lower bound).
        self.ideal = k * k * _texel_solid_angle(omap, self.rows, self.cols) / delta ** 2
        # Polar coordinates about the axis: D depends on theta only, and the aberration keeps
        # the azimuth phi.  The cells split ln h (the density), theta or phi.
        mu = np.clip(self.d_rest @ axis, -1.0, 1.0)
        theta = np.arccos(mu)
        e1, e2 = _orthonormal_basis(axis)
        view = omap.texel_directions((r0 + r1) // 2, (c0 + c1) // 2)
        ref = math.atan2(float(view @ e2), float(view @ e1))
        phi = np.arctan2(self.d_rest @ e2, self.d_rest @ e1) - ref
        self.phi = (phi + np.pi) % (2 * np.pi) - np.pi
        self.theta = theta
        self.log_h = np.log(self.h)
        self.coords = (self.log_h, self.theta, self.phi)
        self.axis = np.asarray(axis, dtype=np.float64)


class _Node:
    """A cell of the partition: texels (planning subsample) with their tile; split or not."""

    __slots__ = ("idx", "tile", "axis", "mid", "children")

    def __init__(self, idx, tile):
        self.idx = idx
        self.tile = tile
        self.axis = self.mid = None
        self.children = None


class _Planner:
    """Best-first binary partition of the needed texels into cells, one tile per cell.

    A cell is split on the density (``ln h``), the polar angle ``θ`` or the azimuth ``φ``
    about the plan's axis, whichever makes the two halves' tiles cheapest.  The cell with the
    most to gain (its tile's pixels over its ideal pixel count; a cell no single tile can
    serve first) is split next, even where that does not pay at once (a cap about the axis is
    only worth cutting out once the ring around it is cut into sectors); every partition met
    is remembered and the cheapest is kept.
    """

    def __init__(self, texels, sample, tile_cost, cos_max, min_texels, max_tiles, stride=1):
        self.tx = texels
        self.stride = int(stride)
        self.weight = texels.rows.size / max(1, sample.size)  # texels per planning texel
        self.tile_cost = float(tile_cost)
        self.cos_max = cos_max
        self.min_texels = min_texels
        self.max_tiles = int(max_tiles)
        self.fits = 0
        self.root = _Node(sample, self.fit(sample))

    def fit(self, idx, exact=False):
        self.fits += 1
        if exact:
            return fit_tile(self.tx.d_rest[idx], self.tx.h[idx], cos_max=self.cos_max,
                            hint_axis=self.tx.axis)
        # A subsample of stride s misses a cell's rim by up to s - 1 texels, each about k h
        # across in S.
        pad = (self.stride - 1) * self.tx.k * float(np.median(self.tx.h[idx]))
        return fit_tile(self.tx.d_rest[idx], self.tx.h[idx], cos_max=self.cos_max, pad=pad,
                        hint_axis=self.tx.axis)

    def ideal(self, idx):
        return float(self.tx.ideal[idx].sum()) * self.weight

    def cost(self, tile):
        return math.inf if tile is None else tile.pixels + self.tile_cost

    def gain(self, node):
        """What splitting the cell could save at most (inf: it has no tile)."""
        if node.children == ():
            return -math.inf
        if node.tile is None:
            return math.inf
        if node.idx.size * self.weight <= self.min_texels:
            return -math.inf
        return node.tile.pixels - self.ideal(node.idx)

    def split(self, node):
        """Split a cell in place (the best of the three axes); False if it cannot be."""
        idx = node.idx
        options = []
        for axis in (0, 1, 2):
            v = self.tx.coords[axis][idx]
            lo, hi = float(v.min()), float(v.max())
            if hi - lo < 1e-12:
                continue
            mid = 0.5 * (lo + hi)
            left = v < mid
            a, b = idx[left], idx[~left]
            ta, tb = self.fit(a), self.fit(b)
            options.append((self.cost(ta) + self.cost(tb), axis, mid, a, b, ta, tb))
        if not options:
            return False
        finite = [o for o in options if math.isfinite(o[0])]
        if finite:
            best = min(finite, key=lambda o: o[0])
        else:  # the halves are still too wide: halve the longer side, in angle
            def extent(o):
                if o[1] == 1:
                    return float(np.ptp(self.tx.theta[idx]))
                if o[1] == 2:
                    return float(np.ptp(self.tx.phi[idx])) * \
                        float(np.max(np.sin(self.tx.theta[idx])))
                return -1.0
            best = max(options, key=extent)
        _, node.axis, node.mid, a, b, ta, tb = best
        node.children = (_Node(a, ta), _Node(b, tb))
        return True

    def solve(self, budget_pixels):
        """Refine best-first; returns every partition met, ``(cost, pixels, leaves)``.

        Cells are split while one could gain more than ``tile_cost`` (and there are fewer
        than ``max_tiles``); if no partition met renders at most ``budget_pixels``, splitting
        goes on while any cell could gain at all.
        """
        leaves = [self.root]
        root = self.root.tile
        history = [(self.cost(root), root.pixels if root else math.inf, (self.root,))]
        threshold = self.tile_cost
        best = (history[0][0], history[0][1])
        stale = 0  # splits since the cheapest (or, over budget, the smallest) partition
        while len(leaves) < self.max_tiles and stale < PATIENCE:
            gains = [self.gain(n) for n in leaves]
            k = int(np.argmax(gains))
            if gains[k] <= threshold:
                if threshold > 0 and min(h[1] for h in history) > budget_pixels:
                    threshold = 0.0  # over budget: pixels matter more than render calls now
                    continue
                break
            node = leaves[k]
            if not self.split(node):
                if node.tile is None:
                    raise RuntimeError("Starbow: a map texel spans too much of the rest-frame "
                                       "sky for a perspective tile")
                node.children = ()  # cannot be split: never try again
                continue
            leaves[k:k + 1] = list(node.children)
            if any(n.tile is None for n in leaves):
                continue
            total = sum(self.cost(n.tile) for n in leaves)
            pixels = sum(n.tile.pixels for n in leaves)
            history.append((total, pixels, tuple(leaves)))
            over = best[1] > budget_pixels
            if total < best[0] or (over and pixels < best[1]):
                best = (min(total, best[0]), min(pixels, best[1]))
                stale = 0
            else:
                stale += 1
        return history


def _rim(labels):
    """Texels with a 4-neighbour of another label (or none): the rims of the cells."""
    rim = np.zeros(labels.shape, dtype=bool)
    rim[0, :] = rim[-1, :] = rim[:, 0] = rim[:, -1] = True
    dv = labels[1:, :] != labels[:-1, :]
    rim[1:, :] |= dv
    rim[:-1, :] |= dv
    dh = labels[:, 1:] != labels[:, :-1]
    rim[:, 1:] |= dh
    rim[:, :-1] |= dh
    return rim


def _assign(node, idx, tx, leaves, out):
    """Send texels ``idx`` down the tree to the cells in ``leaves``: appends (node, idx)."""
    if node in leaves or not node.children:
        if idx.size:
            out.append((node, idx))
        return
    v = tx.coords[node.axis][idx]
    left = v < node.mid
    _assign(node.children[0], idx[left], tx, leaves, out)
    _assign(node.children[1], idx[~left], tx, leaves, out)


def _refine(planner, idx):
    """Exact tiles for texels ``idx`` whose planned cell turned out too wide: split on."""
    tile = planner.fit(idx, exact=True)
    if tile is not None:
        return [(tile, idx)]
    node = _Node(idx, None)
    if idx.size < 2 or not planner.split(node):
        raise RuntimeError("Starbow: a map texel spans too much of the rest-frame sky for a "
                           "perspective tile")
    return [t for child in node.children for t in _refine(planner, child.idx)]


# --------------------------------------------------------------------------------------------
# The plan
# --------------------------------------------------------------------------------------------

@dataclass(eq=False)
class CapturePlan:
    """The adaptive capture of one view: the observer map and the tiles that fill it.

    Attributes
    ----------
    camera : CameraModel
        The output camera.
    beta : tuple of float
        The frame's velocity (also the map velocity).
    map : ObserverMap
    tiles : tuple of Tile
    labels : numpy.ndarray
        ``(map.height, map.width)`` int32: the tile each needed texel is filled from, −1 for
        padding.
    oversample : float
    info : dict
        Planning details: ``tile_cost``, ``fits`` (tiles tried), ``ideal_pixels`` (what an
        exact density would render), ``axis``.
    """

    camera: CameraModel
    beta: tuple
    map: ObserverMap
    tiles: tuple
    labels: np.ndarray
    oversample: float
    info: dict = field(default_factory=dict)

    @property
    def output_pixels(self):
        return int(self.camera.width) * int(self.camera.height)

    @property
    def rendered_pixels(self):
        return int(sum(t.pixels for t in self.tiles))

    @property
    def pixel_ratio(self):
        """Rendered capture pixels per output pixel."""
        return self.rendered_pixels / self.output_pixels

    def describe(self):
        """A JSON-able description (what the cache key covers)."""
        return {"map": self.map.describe(), "tiles": [t.describe() for t in self.tiles],
                "oversample": self.oversample}

    def tile_texels(self, i):
        """``(rows, cols, d_rest)`` of the map texels tile ``i`` fills."""
        rows, cols = np.nonzero(self.labels == i)
        d_map = self.map.texel_directions(rows, cols)
        return rows, cols, optics.obs_to_rest(d_map, np.asarray(self.map.beta))

    def assemble(self, images):
        """Resample rendered tiles into the observer map.

        Parameters
        ----------
        images : sequence of numpy.ndarray
            One ``(tile.height, tile.width, C)`` render per tile (top row first), in
            :attr:`tiles` order.

        Returns
        -------
        numpy.ndarray
            ``(map.height, map.width, C)`` float32: each needed texel from its tile
            (:func:`catmull_rom`), the padding from the nearest needed texel.
        """
        if len(images) != len(self.tiles):
            raise ValueError(f"{len(self.tiles)} tiles but {len(images)} images")
        chans = {np.asarray(im).shape[-1] for im in images}
        if len(chans) != 1:
            raise ValueError("all tile images must have the same channels")
        out = np.zeros((self.map.height, self.map.width, chans.pop()), dtype=np.float32)
        for i, (tile, img) in enumerate(zip(self.tiles, images)):
            img = np.asarray(img, dtype=np.float32)
            if img.shape[:2] != (tile.height, tile.width):
                raise ValueError(f"tile {i}: image {img.shape[:2]} is not the tile's "
                                 f"{(tile.height, tile.width)}")
            rows, cols, d_rest = self.tile_texels(i)
            out[rows, cols] = tile.sample(img, d_rest)
        r0, r1, c0, c1 = self.map.needed
        ri = np.clip(np.arange(self.map.height), r0, r1 - 1)
        ci = np.clip(np.arange(self.map.width), c0, c1 - 1)
        return out[ri][:, ci]


def default_tile_cost(output_pixels):
    """Per-render overhead, in pixels, that the planner trades against rendered pixels."""
    return float(max(256.0, 0.002 * output_pixels))


#: The most extra density ``minified_oversample='auto'`` gives the minified sky, and the D
#: below which it starts (reaching it at D = MINIFIED_FROM / 4).
MAX_MINIFIED_OVERSAMPLE = 1.5
MINIFIED_FROM = 0.25

#: Splits the planner tries past the best partition found before it gives up.
PATIENCE = 24

#: Texels the planner looks at (a regular subsample of the needed texels); the chosen tiles
#: are then fitted to all their texels.
PLANNING_TEXELS = 24000


def _plan_axis(camera, b):
    s = float(np.linalg.norm(b))
    if s > 0:
        return b / s
    return np.asarray(camera.view_direction, dtype=np.float64) / \
        np.linalg.norm(camera.view_direction)


def _exact_tiles(planner, leaves, omap, axis, max_angle):
    """The tiles of a partition, fitted to all the texels of their cells, and the labels.

    The cells were planned on a subsample; their bounding rectangles come from the cells'
    rims.  The subsample may miss a few far texels: up to 75° off the axis is still a sane
    tile; a cell reaching further is split on.
    """
    tx = planner.tx
    cells = []
    _assign(planner.root, np.arange(tx.rows.size), tx, set(leaves), cells)
    planner.cos_max = math.cos(max(max_angle, math.radians(75.0)))
    labels = np.full((omap.height, omap.width), -1, dtype=np.int32)
    for i, (_, idx) in enumerate(cells):
        labels[tx.rows[idx], tx.cols[idx]] = i
    rim = _rim(labels)[tx.rows, tx.cols]
    parts = []
    for _, idx in cells:
        tile = fit_tile(tx.d_rest[idx], tx.h[idx], rim=np.flatnonzero(rim[idx]),
                        cos_max=planner.cos_max, hint_axis=axis)
        parts += [(tile, idx)] if tile is not None else _refine(planner, idx)
    tiles = []
    for i, (tile, idx) in enumerate(parts):
        labels[tx.rows[idx], tx.cols[idx]] = i
        tiles.append(replace(tile, index=i))
    planner.cos_max = math.cos(max_angle)
    return tuple(tiles), labels


def plan_capture(camera, beta, *, oversample=1.0, margin=1, budget=2.0, tile_cost=None,
                 max_angle=MAX_TILE_ANGLE, min_texels=16, max_tiles=256,
                 minified_oversample="auto"):
    """Plan the adaptive capture of ``camera``'s view at velocity ``beta``.

    Parameters
    ----------
    camera : CameraModel
        The output camera (resolution, projection, lens, orientation).
    beta : array_like
        Velocity over c, world frame, ``|beta| < 1``.
    oversample : float
        ``k``: rest-frame pixels per output pixel and axis (1: the output's own density).
    margin : int
        Texels of slack around a perspective output's frame (:func:`observer_map`).
    budget : float
        The partition kept is the cheapest (pixels + ``tile_cost`` per tile) of those that
        render at most ``budget`` × the output's pixels (else the one rendering fewest).
    tile_cost : float, optional
        Per-render overhead in pixels (default :func:`default_tile_cost`).
    max_angle : float
        :data:`MAX_TILE_ANGLE`.
    min_texels : int
        Cells of at most this many texels are not split further.
    max_tiles : int
        The refinement stops at this many cells.
    minified_oversample : float or 'auto'
        Extra density where the sky is strongly minified: × this at D ≤ 1/16, rising from 1 at
        D = :data:`MINIFIED_FROM` (in log D).  'auto': :data:`MAX_MINIFIED_OVERSAMPLE`, else
        halfway to it, where that plan fits the budget; else the first if it renders at most
        10 % more than the budget or the plain plan; else 1.

    Returns
    -------
    CapturePlan
    """
    b = optics.validate_beta(beta)
    if b.shape != (3,):
        raise ValueError("beta must be one 3-vector")
    oversample = float(oversample)
    if not (oversample > 0 and math.isfinite(oversample)):
        raise ValueError(f"oversample must be positive, got {oversample}")
    if not (0 < max_angle < math.pi / 2):
        raise ValueError("max_angle must be between 0 and 90°")
    if minified_oversample != "auto":
        minified_oversample = float(minified_oversample)
        if not (minified_oversample >= 1 and math.isfinite(minified_oversample)):
            raise ValueError(f"minified_oversample must be 'auto' or >= 1, "
                             f"got {minified_oversample}")
    omap = observer_map(camera, b, margin=margin)
    axis = _plan_axis(camera, b)
    out_px = camera.width * camera.height
    cost = default_tile_cost(out_px) if tile_cost is None else float(tile_cost)
    args = (camera, b, omap, axis, oversample, budget, cost, max_angle, min_texels, max_tiles)
    if minified_oversample != "auto":
        return _plan(*args, minified_oversample)
    plan, tx = _plan(*args, 1.0, texels=True)
    # Extra density for the minified part of the view (forward): there the map's one texel per
    # output pixel interpolates a sky squeezed to the output's own resolution, and the full
    # capture's far finer map would otherwise be the more accurate one.  A plan made for it
    # often still fits the budget (the planner finds another partition), so it is tried at
    # once.
    cost_px = np.array([t.pixels for t in plan.tiles], dtype=np.float64)
    lab = plan.labels[tx.rows, tx.cols]
    w_tile = np.bincount(lab, weights=tx.minified_weight, minlength=len(plan.tiles)) / \
        np.maximum(np.bincount(lab, minlength=len(plan.tiles)), 1)
    f_low = float((cost_px * w_tile).sum() / cost_px.sum())
    if f_low < 0.05:
        return plan
    fits = budget * out_px
    first = None
    for k_f in (MAX_MINIFIED_OVERSAMPLE, 0.5 * (1.0 + MAX_MINIFIED_OVERSAMPLE)):
        boosted = _plan(*args, k_f)
        if boosted.rendered_pixels <= fits:
            return boosted
        first = first or boosted
    # Neither fits: accuracy first (a tolerance; the budget is an aim) where it costs at most
    # 10 % more than the budget or the plain plan, whichever is larger (tiny outputs).
    return first if first.rendered_pixels <= 1.1 * max(fits, plan.rendered_pixels) else plan


def _plan(camera, b, omap, axis, oversample, budget, cost, max_angle, min_texels, max_tiles,
          minified, texels=False):
    tx = _Texels(camera, omap, b, oversample, axis, minified)
    n = tx.rows.size
    r0, r1, c0, c1 = omap.needed
    stride = max(1, int(math.ceil(math.sqrt(n / PLANNING_TEXELS))))
    grid = ((tx.rows - r0) % stride == 0) & ((tx.cols - c0) % stride == 0)
    # ... and always the rim of the needed rectangle (where the bounding boxes are decided).
    grid |= (tx.rows == r0) | (tx.rows == r1 - 1) | (tx.cols == c0) | (tx.cols == c1 - 1)
    sample = np.flatnonzero(grid)
    out_px = camera.width * camera.height
    planner = _Planner(tx, sample, cost, math.cos(max_angle), min_texels, max_tiles, stride)
    history = planner.solve(budget * out_px)
    planner.stride = 1
    # The partition's exact tiles may come out a little larger than planned: if they break
    # the budget, the next cheapest partition planned to a tighter one is tried.
    best = None
    for tighter in (1.0, 0.95, 0.9, 0.85, 0.8, 0.7):
        fits = [h for h in history if h[1] <= tighter * budget * out_px]
        chosen = min(fits, key=lambda h: h[0]) if fits else min(history, key=lambda h: h[1])
        if best is not None and chosen[2] is best[3]:
            continue
        tiles, labels = _exact_tiles(planner, chosen[2], omap, axis, max_angle)
        pixels = sum(t.pixels for t in tiles)
        if best is None or pixels < best[0]:
            best = (pixels, tiles, labels, chosen[2])
        if pixels <= budget * out_px or not fits:
            break
    _, tiles, labels, _ = best
    plan = CapturePlan(camera, tuple(float(x) for x in b), omap, tuple(tiles), labels,
                       oversample,
                       info={"tile_cost": cost, "fits": planner.fits,
                             "ideal_pixels": float(tx.ideal.sum()),
                             "axis": tuple(float(x) for x in axis),
                             "partitions_tried": len(history),
                             "minified_oversample": float(minified)})
    return (plan, tx) if texels else plan
