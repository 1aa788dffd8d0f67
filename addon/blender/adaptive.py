# SPDX-License-Identifier: GPL-3.0-or-later
"""The adaptive capture (``--capture adaptive``): render only what the view needs.

:func:`.core.capture_plan.plan_capture` works out, from the output camera and β, which rest-frame
directions the view needs and at what density (the aberration map's local scale factor D), and
covers them with perspective tiles in the rest frame, each at the resolution its part of the
view needs.  This module renders those tiles with the capture's own machinery
(:class:`.capture.CaptureSession`: the temporary camera at the observer, the scene's engine and
samples, one light group per basis in Cycles or the emission AOVs in Eevee, everything restored
afterwards), resamples them into the plan's observer map (:meth:`CapturePlan.assemble`),
splits the basis channels exactly as the full capture does, and caches the map like the full
capture (:func:`.cache.cached`; the key covers the plan).

The map is stored in the frame of an observer moving with the frame's β, on the output's own
pixel grid, so the lens reads it at texel centres: the lens's *Map* inputs
(:func:`starbow.node_groups.lens.map_inputs`) say so, and its interpolation is Bilinear (exact
at texel centres; Blender's compositor "Bicubic" is a smoothing B-spline).

Each tile is one render call; every tile is a Blender perspective camera (``sensor_fit``
HORIZONTAL, ``lens = 36 mm / plane width``, lens shift for the off-axis part), so the capture
works with Cycles and Eevee alike.  The planner weighs every call by the engine's overhead
(:func:`tile_cost`); where six cube faces at the plan's finest density cost less than its
tiles (Eevee, whose calls cost seconds each, and views needing many tiles), the frame is
captured as those faces instead (:func:`faces_alternative`): a full map, as fine as the tiles.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from ...node_groups import lens
from ..core import capture_plan
from ..core.errors import StarbowError, os_reason
from ..core.radiance_map import RadianceMap
from . import cache, capture, scene_state
from .quiet import quiet_blender
from .scene_analysis import DEFAULT_TEMPERATURE

__all__ = ["plan_frame", "capture_frame", "capture_adaptive_map", "cached_adaptive_capture",
           "plan_key",
           "tile_cost", "faces_alternative", "EEVEE_TILE_COST"]

#: Map UV interpolation for adaptive maps: Bilinear reads texel centres exactly.
INTERPOLATION = "Bilinear"

#: Eevee's overhead per render call, in rendered pixels (the planner's ``tile_cost``).
#: Measured on this project's CPU machines (Mesa llvmpipe): a render costs ≈ 2.6 s at 4
#: samples and ≈ 8.5 s at 16 whatever its size, against ≈ 175 000 pixels/s at 16 samples, so
#: a render call is worth ≈ 10⁶ pixels; a GPU lowers both, and the call still dominates.
#: Cycles' per-call overhead is small (a 16-pixel tile: 0.01 s), and it gets
#: :func:`.core.capture_plan.default_tile_cost`.
EEVEE_TILE_COST = 1.0e6


def tile_cost(engine, output_pixels):
    """The planner's per-render overhead, in pixels, for ``engine`` (a ``scene.render.engine``)."""
    if engine == "BLENDER_EEVEE":
        return EEVEE_TILE_COST
    return capture_plan.default_tile_cost(output_pixels)


def faces_alternative(plan, cost):
    """Six cube faces that sample every part of ``plan``'s view at least as finely as its
    tiles, when they cost less: ``(face_size, cost)``, or ``None`` when the tiles are cheaper.

    The cost of a capture is its rendered pixels plus ``cost`` per render call, the planner's
    own measure (:func:`.core.capture_plan.plan_capture`).  A face of N pixels spans a plane
    of width 2, so its pixels are 2/N at the centre (finer toward its edges); N = ⌈2 / the
    finest tile pixel⌉ meets the plan's finest density everywhere.  Where each render call
    is expensive (Eevee) and the view needs many tiles, six faces are the faster capture.
    """
    if not plan.tiles:
        return None
    n = int(np.ceil(2.0 / min(t.pixel for t in plan.tiles)))
    if n > capture_plan.MAX_FACES_SIZE:
        return None
    faces = 6 * (n + 2) ** 2 + 6 * cost
    tiles = plan.rendered_pixels + len(plan.tiles) * cost
    return (n, faces) if faces < tiles else None


def plan_key(plan):
    """The part of the cache key that the plan decides (JSON-able)."""
    desc = plan.describe()
    desc["labels"] = hashlib.sha256(np.ascontiguousarray(plan.labels).tobytes()).hexdigest()
    return {"capture": "adaptive", "plan": desc}


def capture_adaptive_map(scene, plan, *, frame=None, engine=None, samples=None,
                         default_temperature=DEFAULT_TEMPERATURE, view_layer=None,
                         progress=None):
    """Render the tiles of ``plan`` from the scene camera's position and assemble the map.

    Parameters
    ----------
    scene : bpy.types.Scene
    plan : CapturePlan
        From :func:`.core.capture_plan.plan_capture` for the scene camera's view at ``frame``.
    frame, engine, samples, default_temperature, view_layer, progress
        As :func:`.capture.capture_radiance_map`.

    Returns
    -------
    RadianceMap
        ``method='adaptive'``; ``info['capture_plan']`` is ``plan``, ``info['timings']`` has
        ``setup``, ``render``, ``read``, ``stitch`` (the resampling), ``split`` and ``total``,
        ``info['rendered_pixels']`` and ``info['pixel_ratio']``.

    Raises
    ------
    ValueError
        Bad arguments (as the full capture).
    RuntimeError
        A render failed.
    """
    engine = capture.check_arguments(scene, 2, 1, engine, "cube", default_temperature,
                                      samples)
    vl = scene_state.pick_view_layer(scene, view_layer)
    t_start = time.perf_counter()
    frame = int(scene.frame_current if frame is None else frame)
    tiles = plan.tiles
    if not tiles:
        raise ValueError("the adaptive plan has no tiles")

    def configure(session):
        cam_data = session.cam_data
        cam_data.type = "PERSP"
        cam_data.sensor_fit = "HORIZONTAL"
        return tiles[0].width, tiles[0].height

    session = capture.CaptureSession(scene, vl, engine, frame, samples, default_temperature,
                                     configure, t_start, beta=plan.beta)
    timings = session.timings
    try:
        cam = session.cam_data
        images = []
        for i, tile in enumerate(tiles):
            c = tile.blender_camera()
            cam.sensor_fit = c["sensor_fit"]
            cam.sensor_width = c["sensor_width"]
            cam.lens = c["lens"]
            cam.shift_x, cam.shift_y = c["shift_x"], c["shift_y"]
            session.set_resolution(tile.width, tile.height)
            images.append(session.render_view(tile.rotation, f"t{i:04d}"))
            if progress is not None:
                progress((i + 1) / len(tiles), f"capture {i + 1}/{len(tiles)} tiles")
        t0 = time.perf_counter()
        stack = plan.assemble(images)
        del images
        timings["stitch"] = time.perf_counter() - t0
        combined, basis, residual = session.split(stack, keep_varying=True)
    finally:
        session.close()
    timings["total"] = time.perf_counter() - t_start
    return RadianceMap(temperatures=session.temps, basis=basis, combined=combined,
                       varying=session.varying_result,
                       log_doppler=session.log_doppler_result,
                       moving=session.moving_result,
                       default_temperature=session.default, observer=session.observer,
                       face_size=max(1, plan.map.height // 2), frame=frame, engine=engine,
                       method="adaptive", residual=residual,
                       info=dict(timings=timings, warnings=session.warnings, plan=session.plan,
                                 samples=capture.effective_samples(scene, engine, samples),
                                 capture_plan=plan, rendered_pixels=plan.rendered_pixels,
                                 pixel_ratio=plan.pixel_ratio, tiles=len(tiles)))


def cached_adaptive_capture(scene, plan, *, frame=None, engine=None, samples=None,
                            default_temperature=DEFAULT_TEMPERATURE, view_layer=None,
                            cache_dir=None, progress=None):
    """:func:`capture_adaptive_map`, reusing a map cached on disk when nothing changed.

    The cache is the full capture's (:func:`.cache.cached`: same folder, same rules);
    the key adds the plan (:func:`plan_key`), so a new β or view direction is a new map.
    """
    frame = int(scene.frame_current if frame is None else frame)
    engine = capture.check_arguments(scene, 2, 1, engine, "cube", default_temperature,
                                      samples)
    args = dict(frame=frame, face_size=max(2, plan.map.height // 2), margin=1, engine=engine,
                samples=samples, method="cube", default_temperature=default_temperature,
                view_layer=view_layer, extra=plan_key(plan),
                beta=tuple(float(b) for b in plan.beta))

    def make():
        return capture_adaptive_map(scene, plan, frame=frame, engine=engine, samples=samples,
                                    default_temperature=default_temperature,
                                    view_layer=view_layer, progress=progress)

    def valid(rmap):
        return rmap.method == "adaptive" and rmap.combined.shape[:2] == \
            (plan.map.height, plan.map.width)

    rmap = cache.cached(scene, args, cache_dir, make, valid)
    rmap.info["capture_plan"] = plan
    rmap.info.setdefault("rendered_pixels", plan.rendered_pixels)
    rmap.info.setdefault("pixel_ratio", plan.pixel_ratio)
    return rmap


def plan_frame(ctx, engine):
    """Plan the adaptive capture of one frame with the engine's per-call cost.

    Returns
    -------
    tuple
        ``(plan, faces)``: the :class:`~..core.capture_plan.CapturePlan`, and the face size of
        six cube faces at the plan's finest density where those are cheaper than its tiles
        (:func:`faces_alternative`), else None.

    Raises
    ------
    StarbowError
        The view cannot be planned.
    """
    cost = tile_cost(engine, ctx.camera.width * ctx.camera.height)
    try:
        plan = capture_plan.plan_capture(ctx.camera, ctx.velocity.beta, tile_cost=cost)
    except (ValueError, RuntimeError) as e:
        raise StarbowError(f"cannot plan the adaptive capture: {e}") from None
    faces = faces_alternative(plan, cost)
    return plan, (None if faces is None else faces[0])


def capture_frame(ctx, settings, plan, progress=None):
    """The pipeline's adaptive capture of one frame along ``plan`` (:func:`plan_frame`).

    Returns
    -------
    tuple
        ``(rmap, extra_lens_inputs)``: the map and the lens inputs that say how to read it
        (the *Map* panel and Bilinear interpolation).
    """
    scene = ctx.scene
    engine, default_t, samples = ctx.engine, ctx.default_temperature, ctx.samples
    if progress:
        n = len(plan.tiles)
        progress(0.0, f"frame {ctx.frame}: adaptive capture, {n} tile{'s' * (n != 1)}, "
                      f"{plan.pixel_ratio:.2f}× the output's pixels")
    try:
        with quiet_blender():
            rmap = cached_adaptive_capture(
                scene, plan, frame=ctx.frame, engine=engine, samples=samples,
                default_temperature=default_t, cache_dir=settings.cache_dir,
                progress=progress)
    except ValueError as e:
        raise StarbowError(str(e)) from None
    except RuntimeError as e:
        raise StarbowError(f"the capture render failed: {e}") from None
    except OSError as e:
        raise StarbowError(f"cannot write the radiance-map cache ({os_reason(e)})") from None
    extra = lens.map_inputs(plan.map)
    extra["Interpolation"] = INTERPOLATION
    return rmap, extra
