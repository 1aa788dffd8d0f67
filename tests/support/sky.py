"""The analytic sky of the capture tests: detail in every direction, known exactly (numpy).

:func:`sky` is the colour of a world as a function of the view direction; the world shader of
:func:`support.scenes.field_world_scene` computes the same in Blender, so the exact answer of
every capture and frame of it is known here.  :func:`filtered_render` emulates what a render of
it holds behind Cycles' pixel filter, :func:`filtered_views` the reference, full and adaptive
views of a moving observer (``tests/test_capture_plan.py``, ``benchmarks/bench_adaptive.py``).
"""

import math

import numpy as np

from starbow.addon.core import capture_plan as cp
from starbow.addon.core import optics, remap, sphere
from starbow.addon.core.camera import CameraModel

#: The direction of motion of the capture tests, and the views they aim the camera along.
MOTION = np.array([1.0, 0.0, 0.0])
VIEWS = {"forward": (1.0, 0.0, 0.0), "sideways": (0.0, 1.0, 0.0),
         "backward": (-1.0, 0.0, 0.0), "pole": (0.0, 0.0, 1.0),
         "edge": (math.cos(0.33), math.sin(0.33), 0.0)}


def look_at(forward, up=(0.0, 0.0, 1.0)):
    """The rotation (camera axes in world axes, columns) of a camera looking along ``forward``
    with ``up`` (or +x where ``forward`` is nearly along ``up``) upward."""
    f = np.asarray(forward, dtype=np.float64)
    f = f / np.linalg.norm(f)
    if abs(f @ np.asarray(up, dtype=np.float64)) > 0.99:
        up = (1.0, 0.0, 0.0)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    return np.stack([r, np.cross(r, f), -f], axis=1)


def sky(d):
    """Detail in every direction: the world field's colour along ``d`` (..., 3)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([1 + 0.5 * np.sin(7 * x + 5 * y), 1 + 0.5 * np.cos(6 * y - 7 * z),
                     1 + 0.4 * np.sin(5 * z + 4 * x)], axis=-1)


#: A bound on the sky's second derivative along any great circle (|∇f| + |Hessian| of
#: 0.5 sin(k·d) with |k| ≤ √74): bilinear interpolation on a grid of spacing h is within
#: h² · SKY_CURVATURE / 8 of it per axis.
SKY_CURVATURE = 0.5 * math.sqrt(74) + 0.5 * 74


def rms(a, b):
    """Root-mean-square difference of two images, in float64."""
    return float(np.sqrt(np.mean((np.asarray(a, np.float64) - b) ** 2)))


def bh_offsets(width=1.5, n=4):
    """Sub-pixel offsets and weights of Cycles' Blackman–Harris pixel filter (``width`` px)."""
    t = (np.arange(n) + 0.5) / n
    w = (0.35875 - 0.48829 * np.cos(2 * np.pi * t) + 0.14128 * np.cos(4 * np.pi * t)
         - 0.01168 * np.cos(6 * np.pi * t))
    return (t - 0.5) * width, w / w.sum()


def filtered_render(camera, field=sky, to_rest=None):
    """``field`` seen through ``camera`` with Cycles' default pixel filter (Blackman–Harris,
    1.5 px, 4 × 4 sub-samples per pixel): what a render's pixel holds; ``to_rest``: the
    moving observer's view at that β (the direct method's answer, the accuracy reference)."""
    sx, sy, ox, oy = camera.plane_params()
    offs, wts = bh_offsets()
    px = np.arange(camera.width) + 0.5
    py = np.arange(camera.height)[::-1] + 0.5
    rot = np.asarray(camera.rotation, dtype=np.float64)
    acc = 0.0
    for oi, wi in zip(offs, wts):
        for oj, wj in zip(offs, wts):
            xx, yy = np.meshgrid((px + oi) * sx + ox, (py + oj) * sy + oy)
            d = np.stack([xx, yy, -np.ones_like(xx)], axis=-1)
            d = (d / np.linalg.norm(d, axis=-1, keepdims=True)) @ rot.T
            if to_rest is not None:
                d = optics.obs_to_rest(d, to_rest)
            acc = acc + wi * wj * field(d)
    return acc


def filtered_views(camera, beta, n, field=sky, **kw):
    """Reference, full (face ``n``) and adaptive views, every render filtered as Cycles does."""
    beta = np.asarray(beta, dtype=np.float64)
    ref = filtered_render(camera, field, beta)
    s = 2.0 / n
    faces = {f.name: filtered_render(CameraModel(n + 2, n + 2, lens=36.0 / ((n + 2) * s),
                                                 sensor_fit="HORIZONTAL",
                                                 rotation=f.rotation_matrix()), field)
             for f in sphere.CUBE_FACES}
    full = remap.relativistic_image([sphere.stitch_cube_to_equirect(faces, n, 1)], camera,
                                    beta, effects="geometry")
    plan = cp.plan_capture(camera, beta, **kw)
    tiles = [filtered_render(t.camera_model(), field) for t in plan.tiles]
    adaptive = plan.map.sample(plan.assemble(tiles), camera.world_directions(), beta)
    return ref, full, adaptive, plan


MOTION = np.array([1.0, 0.0, 0.0])
VIEWS = {"forward": (1.0, 0.0, 0.0), "sideways": (0.0, 1.0, 0.0),
         "backward": (-1.0, 0.0, 0.0), "pole": (0.0, 0.0, 1.0),
         "edge": (math.cos(0.33), math.sin(0.33), 0.0)}
