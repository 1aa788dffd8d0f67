# SPDX-License-Identifier: GPL-3.0-or-later
"""One relativistic frame, end to end: capture → radiance map → compositor lens → image file.

This is the thin Blender glue between the capture (:mod:`.capture`, :mod:`.adaptive`, cached
by :mod:`.cache`), the direct method (:mod:`.direct`) and the compositor (:mod:`.compositor`).
The command line, the operators and the Dask workers all call :func:`render_frame` /
:func:`bake_frame` with one :class:`~..core.settings.FrameSettings`.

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
from . import adaptive, cache, camera_bridge, direct, frame
from .compositor import lens_compositor
from .frame import (black_frame_warning, capture_defaults, check_scene_engine, frame_context,
                    frame_settings, resolve_capture, resolve_engine, resolve_face_size,
                    resolve_velocity)
from .quiet import quiet_blender

__all__ = ["FrameSettings", "FrameResult", "render_frame", "bake_frame", "bake_current_frame",
           "describe_map", "capture_map", "load_map"]


def bake_frame(scene, frame, settings=FrameSettings(), progress=None, beta=None):
    """Capture (or reuse from the cache) the full radiance map of ``frame``.

    ``beta`` (the frame's velocity) only chooses the automatic face size; without it the
    camera's velocity at the frame is used.

    Returns
    -------
    RadianceMap
    """
    cam = camera_bridge.camera_object(scene)
    engine = resolve_engine(scene, settings)
    if beta is None:
        beta = resolve_velocity(scene, cam, settings, frame).beta
    n = resolve_face_size(scene, cam, settings, beta)
    default_t, samples = capture_defaults(cam, settings)
    try:
        with quiet_blender():
            rmap = cache.cached_capture(
                scene, frame=frame, face_size=n, engine=engine, samples=samples,
                method=settings.capture_method, default_temperature=default_t,
                cache_dir=settings.cache_dir, progress=progress, beta=beta)
    except ValueError as e:
        raise StarbowError(str(e)) from None
    except RuntimeError as e:
        raise StarbowError(f"the capture render failed: {e}") from None
    except OSError as e:
        raise StarbowError(f"cannot write the radiance-map cache ({os_reason(e)})") from None
    return rmap


def bake_current_frame(scene, progress=None):
    """Bake (or reuse from the cache) the radiance map of the scene's current frame with the
    camera's settings (Bake Radiance Map, Set Up Relativistic Compositor)."""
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


def render_frame(scene, frame, output, settings=FrameSettings(), progress=None):
    """Render the moving camera's view of ``frame`` into ``output`` (.png or .exr).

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
    resolve_engine(scene, settings)  # before anything is evaluated or rendered
    ctx = frame_context(scene, frame, settings)
    if settings.method == "direct":
        result = direct.render(ctx, output, settings, progress)
    else:
        result = _render_cubemap(ctx, output, settings, progress)
    if ctx.velocity.warning:  # a keyed velocity limited (core.velocity.settle)
        result.warnings.append(f"frame {frame}: {ctx.velocity.warning}")
    result.timings["total"] = time.perf_counter() - t0
    return result


def capture_map(ctx, settings, progress=None):
    """The radiance map of the frame ``ctx`` by the capture ``settings`` resolve to.

    Adaptive (:mod:`.adaptive`; as six cube faces where the engine's per-call cost makes those
    cheaper than the tiles) or full (:func:`bake_frame`), from the cache where possible.

    Returns
    -------
    tuple
        ``(rmap, extra_lens_inputs)``: the map and the lens inputs that say how to read it
        (none for a full map).
    """
    engine = resolve_engine(ctx.scene, settings)
    if resolve_capture(ctx.camera_object, settings, engine) != "adaptive":
        return bake_frame(ctx.scene, ctx.frame, settings, progress=progress,
                          beta=ctx.velocity.beta), {}
    plan, faces = adaptive.plan_frame(ctx, engine)
    if faces is None:
        return adaptive.capture_frame(ctx, settings, plan, progress)
    # Fewer, larger renders are quicker here: the faces at the plan's finest density.
    if progress:
        progress(0.0, f"frame {ctx.frame}: adaptive capture as six {faces}-px faces "
                      f"(cheaper than {len(plan.tiles)} tiles with this engine)")
    rmap = bake_frame(ctx.scene, ctx.frame, replace(settings, face_size=faces, capture="full"),
                      progress=progress, beta=ctx.velocity.beta)
    rmap.info["adaptive_choice"] = {"faces": faces, "tiles_planned": len(plan.tiles)}
    return rmap, {}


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
    comp = lens_compositor(ctx.scene, rmap, lut, rgb=rgb)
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
