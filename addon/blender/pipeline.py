# SPDX-License-Identifier: GPL-3.0-or-later
"""One relativistic frame, end to end: capture → radiance map → compositor lens → image file.

This is the thin Blender glue between the capture (:mod:`.capture`, :mod:`.adaptive`, cached
by :mod:`.cache`), the direct method (:mod:`.direct`) and the compositor (:mod:`.compositor`).
The command line, the operators and the Dask workers all call :func:`render_frame` /
:func:`bake_frame` with one :class:`~..core.settings.FrameSettings` and the shot's plan
(:func:`.shot.plan_shot`: method, capture and face size, decided once per shot).

Every frame is independent and deterministic: it depends only on the .blend, the frame number
and the settings (Cycles' seed is fixed by the scene; the lens is pure arithmetic), so a farm
can split an animation by frame.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

from ...node_groups import lens
from ..core.errors import StarbowError, os_reason
from ..core.radiance_map import RadianceMap
from ..core.settings import OUTPUT_EXTS, FrameResult, FrameSettings
from . import adaptive, cache, camera_bridge, direct, frame, shot
from .compositor import lens_compositor
from .frame import (black_frame_warning, capture_defaults, check_scene_engine, frame_context,
                    frame_settings, resolve_engine, resolve_face_size, resolve_velocity)
from .quiet import quiet_blender

__all__ = ["FrameSettings", "FrameResult", "render_frame", "bake_frame", "bake_current_frame",
           "describe_map", "capture_map", "prepare_shot", "load_map"]


def bake_frame(scene, frame, settings=FrameSettings(), progress=None, beta=None,
               face_size=None):
    """Capture (or reuse from the cache) the full radiance map of ``frame``.

    ``face_size`` (a shot's plan, :mod:`.shot`) else the settings' or the camera's, else
    automatic for ``beta`` (the frame's velocity; without it the camera's at the frame).

    Returns
    -------
    RadianceMap
    """
    cam = camera_bridge.camera_object(scene)
    engine = resolve_engine(scene, replace(settings, method=None))
    if beta is None:
        beta = resolve_velocity(scene, cam, settings, frame).beta
    if face_size is None:
        face_size = resolve_face_size(scene, cam, settings, beta)
    default_t, samples = capture_defaults(cam, settings)
    return _capture_full(scene, frame, face_size, engine, samples, default_t, settings,
                         progress, beta)


def _capture_full(scene, frame_number, face_size, engine, samples, default_t, settings,
                  progress, beta, face_sizes=None):
    """The full map of ``frame_number`` from the cache, else captured (``beta``: the
    observer's velocity, which sets the moving objects' refinement, :func:`.cache.capture_key`;
    ``face_sizes``: each face's own, a shot's plan's)."""
    try:
        with quiet_blender():
            rmap = cache.cached_capture(
                scene, frame=frame_number, face_size=int(face_size), engine=engine,
                samples=samples, method=settings.capture_method,
                default_temperature=default_t, cache_dir=settings.cache_dir,
                progress=progress, beta=beta, face_sizes=face_sizes)
    except ValueError as e:
        raise StarbowError(str(e)) from None
    except RuntimeError as e:
        raise StarbowError(f"the capture render failed: {e}") from None
    except OSError as e:
        raise StarbowError(f"cannot write the radiance-map cache ({os_reason(e)})") from None
    return rmap


def bake_current_frame(scene, progress=None):
    """Bake (or reuse from the cache) the radiance map of the scene's current frame with the
    camera's settings (Bake Radiance Map, Set Up Relativistic Compositor): always a full map,
    whatever the camera's Method says (those keep maps)."""
    cam = camera_bridge.camera_object(scene)
    settings = frame_settings(cam, map_only=True)
    check_scene_engine(scene)
    return bake_frame(scene, scene.frame_current, settings, progress=progress)


def describe_map(rmap):
    """One line on a baked map: frame, size, bases, whether it came from the cache, its file."""
    info = rmap.info.get("cache", {})
    bases = ", ".join(f"{t:.0f} K" for t in rmap.temperatures)
    where = info.get("path") or "not cached"
    return (f"frame {rmap.frame}: {rmap.width}×{rmap.height} radiance map, bases {bases}"
            f"{' (cached)' if info.get('hit') else ''} → {where}")


def render_frame(scene, frame, output, settings=FrameSettings(), progress=None, plan=None):
    """Render the moving camera's view of ``frame`` into ``output`` (.png or .exr).

    ``plan`` is the shot's (:func:`.shot.plan_shot`, decided once for all its frames: method,
    capture, face size, one map for every frame); without one the frame is planned alone.

    Returns
    -------
    FrameResult

    Raises
    ------
    StarbowError
        Bad settings, no camera, unsupported engine or camera, or a failed render.  Nothing is
        written then.
    """
    ext = os.path.splitext(output)[1].lower()
    if ext not in OUTPUT_EXTS:
        raise StarbowError(f"output must end in .png or .exr, got {output!r}")
    t0 = time.perf_counter()
    if plan is None:  # before anything is rendered: the engine, camera and velocities checked
        plan = shot.plan_shot(scene, [frame], settings)
    ctx = frame_context(scene, frame, settings, plan)
    if plan.method == "direct":
        result = direct.render(ctx, output, settings, progress)
    else:
        result = _render_cubemap(ctx, output, settings, progress)
    if ctx.velocity.warning:  # a keyed velocity limited (core.velocity.settle)
        result.warnings.append(f"frame {frame}: {ctx.velocity.warning}")
    result.timings["total"] = time.perf_counter() - t0
    return result


def capture_map(ctx, settings, progress=None):
    """The radiance map of the frame ``ctx`` by its shot's plan (``ctx.plan``; without one,
    the frame's own plan with the radiance-map method).

    Adaptive (:mod:`.adaptive`; as six cube faces where the engine's per-call cost makes those
    cheaper than the tiles) or full (the plan's face size, else the frame's automatic one),
    from the cache where possible.

    Returns
    -------
    tuple
        ``(rmap, extra_lens_inputs)``: the map and the lens inputs that say how to read it
        (none for a full map).
    """
    plan = ctx.plan
    if plan is None or plan.method != "cubemap":
        plan = shot.plan_shot(ctx.scene, [ctx.frame], replace(settings, method="cubemap"))
    if plan.capture != "adaptive":
        n = plan.face_size or frame.auto_face_size(ctx.camera, ctx.velocity.beta)
        # A shared map at each face's density (cube capture only: a panorama has no faces).
        each = plan.face_sizes if settings.capture_method == "cube" else None
        return _capture_full(ctx.scene, ctx.frame, n, ctx.engine, ctx.samples,
                             ctx.default_temperature, settings, progress,
                             ctx.velocity.beta, each), {}
    plan_a, faces = adaptive.plan_frame(ctx, ctx.engine)
    if faces is None:
        return adaptive.capture_frame(ctx, settings, plan_a, progress)
    # Fewer, larger renders are quicker here: the faces at the plan's finest density.
    if progress:
        progress(0.0, f"frame {ctx.frame}: adaptive capture as six {faces}-px faces "
                      f"(cheaper than {len(plan_a.tiles)} tiles with this engine)")
    rmap = _capture_full(ctx.scene, ctx.frame, faces, ctx.engine, ctx.samples,
                         ctx.default_temperature, settings, progress, ctx.velocity.beta)
    rmap.info["adaptive_choice"] = {"faces": faces, "tiles_planned": len(plan_a.tiles)}
    return rmap, {}


def prepare_shot(scene, plan, settings=FrameSettings(), progress=None):
    """Capture, into the cache, the map every frame of ``plan`` shares (its first frame's):
    a farm does it once before sending the frames, so that no two workers capture it.

    Returns
    -------
    RadianceMap or None
        None where the plan shares no map.
    """
    if not plan.shared_map:
        return None
    ctx = frame_context(scene, plan.frames[0], settings, plan)
    return capture_map(ctx, settings, progress)[0]


def _render_cubemap(ctx, output, settings, progress):
    """The texture-based method: radiance map (full or adaptive capture) → compositor lens."""
    if progress:
        progress(0.0, f"frame {ctx.frame}: capture")
    t0 = time.perf_counter()
    rmap, extra_inputs = capture_map(ctx, settings, progress)
    t1 = time.perf_counter()
    lut = frame.build_lut(rmap.temperatures, rmap.log_doppler)
    rgb = frame.rgb_choice(ctx.rgb_model, rmap.temperatures, rmap.default_temperature)
    t2 = time.perf_counter()
    if progress:
        progress(0.9, f"frame {ctx.frame}: composite")
    comp = lens_compositor(ctx.scene, rmap, lut, rgb=rgb, reuse=True)
    t3 = time.perf_counter()
    try:
        values = lens.lens_inputs(ctx.camera, ctx.velocity.beta, lut, ctx.effects,
                                  ctx.exposure, interpolation=ctx.interpolation,
                                  rgb_table=rgb.table, rgb_model=rgb.model)
        times = comp.render(ctx.scene, {**values, **extra_inputs}, output, ctx.overlay)
    finally:
        comp.remove()
    cache.remember_state(ctx.scene, rmap)
    timings = {"capture": t1 - t0, "lut": t2 - t1, "compositor_setup": t3 - t2, **times}
    warnings = list(rmap.info.get("warnings", []))
    if rgb.warning:
        warnings.append(f"frame {ctx.frame}: {rgb.warning}")
    black = black_frame_warning(ctx, lut)
    if black:
        warnings.append(black)
    return FrameResult(ctx.frame, ctx.velocity.beta, ctx.velocity.gamma, ctx.velocity.limited,
                       output, timings, warnings, bool(rmap.info.get("cache", {}).get("hit")))


def load_map(path):
    """Load a baked radiance map, or raise StarbowError."""
    try:
        return RadianceMap.load(path)
    except (OSError, ValueError) as e:
        raise StarbowError(str(e)) from None
