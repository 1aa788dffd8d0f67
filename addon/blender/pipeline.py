# SPDX-License-Identifier: GPL-3.0-or-later
"""One relativistic frame, end to end: capture → radiance map → compositor lens → image file.

This is the thin Blender glue between the capture (:mod:`.capture`), the pure colour and
optics cores and the "Starbow Lens" node group (:mod:`starbow.node_groups.lens`).  The command
line, the operators and the Dask workers all call :func:`render_frame` / :func:`bake_frame`.

Every frame is independent and deterministic: it depends only on the .blend, the frame number
and the settings (Cycles' seed is fixed by the scene; the lens is pure arithmetic), so a farm
can split an animation by frame.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass, field, replace

import bpy
import numpy as np

from ..core import lut as lut_mod
from ..core import velocity as vel
from ..core.errors import StarbowError
from ..core.radiance_map import RadianceMap
from . import camera_bridge, capture
from .quiet import quiet_blender

ENGINE_IDS = {"cycles": "CYCLES", "eevee": "BLENDER_EEVEE"}
SUPPORTED_ENGINES = tuple(ENGINE_IDS.values())
OUTPUT_EXTS = (".png", ".exr")


@dataclass(frozen=True)
class FrameSettings:
    """What a frame is rendered with; ``None`` means "the camera's Starbow setting"."""

    velocity: tuple | None = None
    method: str = "cubemap"
    capture: str | None = None  # 'auto' | 'adaptive' | 'full'; None: see resolve_capture
    engine: str | None = None  # 'cycles' | 'eevee' | None (the scene's)
    face_size: int | None = None
    samples: int | None = None
    effects: str | None = None
    exposure: float | None = None
    interpolation: str | None = None
    capture_method: str = "cube"  # 'cube' | 'equirect' (Cycles)
    cache_dir: str | None = None
    overlay: bool | None = None


@dataclass
class FrameResult:
    frame: int
    beta: tuple
    gamma: float
    limited: bool
    output: str | None
    timings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    cache_hit: bool = False


def frame_path(pattern, frame):
    """Blender's frame-number convention: each run of ``#`` becomes the zero-padded frame."""
    if "#" not in pattern:
        return pattern
    import re

    return re.sub(r"#+", lambda m: f"{frame:0{len(m.group(0))}d}", pattern)


def _settings_of(cam):
    return getattr(cam, "starbow", None)


def resolve_engine(scene, settings):
    engine = ENGINE_IDS[settings.engine] if settings.engine else scene.render.engine
    if engine not in SUPPORTED_ENGINES:
        raise StarbowError(
            f"render engine {engine!r} is not supported: Starbow captures with Cycles or Eevee "
            "(--engine cycles|eevee)")
    return engine


#: Bounds of the automatic face size.
AUTO_FACE_MIN, AUTO_FACE_MAX = 64, 2048


def auto_face_size(camera, beta):
    """The cube-face size whose texels match the output's pixels at the view's centre.

    A 90° face of N pixels has texels of 90°/N; an output pixel at the view centre spans
    ``fov_x / W`` in the observer's frame, which is ``1/D`` times larger in the rest frame
    (the aberration map's local scale factor is D).  So N = W · (90°/fov_x) · D_centre,
    rounded up to 16 and kept in [64, 2048].  Larger faces do not help: forward at high β
    bilinear lookups then point-sample a squeezed sky and alias (``docs/speed_accuracy.json``:
    at β = 0.9 forward, face 1024 is 1.7–3.5× worse than 128–256 for a 320-px output).
    """
    from ..core import optics

    if camera.projection == "EQUIRECT":
        n_rest = camera.width / 4.0
        d_centre = 1.0
    else:
        sx, _, ox, _ = camera.plane_params()
        half = max(abs(ox), abs(camera.width * sx + ox))
        fov_x = 2.0 * math.atan(half)
        n_rest = camera.width * (math.pi / 2) / fov_x
        d_centre = float(optics.doppler_factor(camera.view_direction, beta))
    # A power of two: at most 2× the texels needed, and nearby velocities share one map.
    n = 2 ** math.ceil(math.log2(max(1.0, n_rest * min(1.0, d_centre))))
    return int(min(AUTO_FACE_MAX, max(AUTO_FACE_MIN, n)))


def resolve_face_size(scene, cam, settings, beta=(0.0, 0.0, 0.0)):
    if settings.face_size:
        return int(settings.face_size)
    s = _settings_of(cam)
    if s is not None and s.face_size > 0:
        return int(s.face_size)
    return auto_face_size(camera_bridge.camera_model(scene, cam), beta)


def resolve_capture(cam, settings, engine="CYCLES"):
    """The frame's capture, ``'adaptive'`` or ``'full'``.

    The setting's own, else ``'full'`` when a face size is given (only a full capture has
    faces), else the camera's Starbow Capture (default ``'auto'``).  ``'auto'`` is full with
    a face size or with Eevee, whose per-render overhead (seconds per call through a software
    GL) makes the adaptive tiles 1.8-3.4× slower than six faces (README); else adaptive.
    """
    choice = settings.capture
    if not choice:
        if settings.face_size:
            return "full"
        s = _settings_of(cam)
        choice = str(s.capture) if s is not None else "auto"
    if choice == "auto":
        return "adaptive" if engine == "CYCLES" and not settings.face_size else "full"
    return choice


def resolve_velocity(scene, cam, settings, frame):
    """The frame's world-frame β: the override, else the camera's (animated) settings."""
    if settings.velocity is not None:
        from ..core import optics

        try:
            b = optics.validate_beta(settings.velocity, name="velocity")
        except ValueError as e:
            raise StarbowError(str(e)) from None
        s = float(np.linalg.norm(b))
        if s > vel.BETA_LIMIT:
            raise StarbowError(f"|velocity| = {s!r} is above the supported {vel.BETA_LIMIT}: "
                               "the Doppler–searchlight table ends there")
        return vel.Velocity(tuple(b.tolist()), 1 / math.sqrt((1 - s) * (1 + s)), False)
    if _settings_of(cam) is None:
        return vel.Velocity((0.0, 0.0, 0.0), 1.0, False)
    from .props import evaluate_velocity

    return evaluate_velocity(scene, cam, frame)


def _effective(settings, cam, name, default):
    value = getattr(settings, name)
    if value is not None:
        return value
    s = _settings_of(cam)
    return getattr(s, name) if s is not None else default


def check_method(settings):
    """Refuse methods this version cannot run (see :func:`..cli.check_method`)."""
    from ..cli import check_method as _check

    _check(settings.method, settings.capture, settings.face_size)


def bake_frame(scene, frame, settings=FrameSettings(), progress=None, beta=None):
    """Capture (or reuse from the cache) the radiance map of ``frame``.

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
    s = _settings_of(cam)
    default_t = s.default_temperature if s is not None else 6504.0
    samples = settings.samples or (s.samples if s is not None and s.samples > 0 else None)
    try:
        with quiet_blender():
            rmap = capture.cached_capture(
                scene, frame=frame, face_size=n, engine=engine, samples=samples,
                method=settings.capture_method, default_temperature=float(default_t),
                cache_dir=settings.cache_dir, progress=progress)
    except ValueError as e:
        raise StarbowError(str(e)) from None
    except RuntimeError as e:
        raise StarbowError(f"the capture render failed: {e}") from None
    except OSError as e:
        raise StarbowError(f"cannot write the radiance-map cache: {e}") from None
    return rmap


class _Compositor:
    """A temporary compositor set-up on ``scene`` running the lens; removed by :meth:`close`."""

    def __init__(self, scene, rmap, lut, interpolation):
        from ...node_groups import lens

        self.scene = scene
        self.lens = lens
        self.images = []
        # Everything this creates is removed again by close(), so that a frame leaves no trace
        # in the file's state (which keys the radiance-map cache of unsaved files).
        self._groups_before = set(bpy.data.node_groups.keys())
        w, h = camera_bridge.render_size(scene)
        names = [f"T{int(round(t))}" for t in rmap.temperatures]
        self.group = lens.build_lens_group(len(names), basis_names=names,
                                           cross_terms=list(lut.flagged.any(axis=1)))
        tree = bpy.data.node_groups.new("Starbow Frame", "CompositorNodeTree")
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        self.tree = tree
        node = tree.nodes.new("CompositorNodeGroup")
        node.node_tree = self.group
        self.node = node
        for name, m in zip(names, rmap.basis):
            img = lens.new_float_image(f"Starbow Map {name}", m)
            self.images.append(img)
            src = tree.nodes.new("CompositorNodeImage")
            src.image = img
            tree.links.new(src.outputs[0], node.inputs[name])
        canvas = lens.new_canvas_image(w, h, "Starbow Canvas")
        self.images.append(canvas)
        src = tree.nodes.new("CompositorNodeImage")
        src.image = canvas
        tree.links.new(src.outputs[0], node.inputs["Canvas"])
        lut_img = lens.new_lut_image(lut, "Starbow LUT", pack=False)
        self.images.append(lut_img)
        src = tree.nodes.new("CompositorNodeImage")
        src.image = lut_img
        tree.links.new(src.outputs[0], node.inputs["LUT"])
        out = tree.nodes.new("NodeGroupOutput")
        tree.links.new(node.outputs["Image"], out.inputs[0])
        self.interpolation = interpolation

    def render(self, camera, beta, lut, effects, exposure, output, overlay_text=None,
               extra_inputs=None):
        """Evaluate the lens for one frame and write ``output`` atomically."""
        lens = self.lens
        values = lens.lens_inputs(camera, beta, lut, effects, exposure,
                                  interpolation=self.interpolation)
        values.update(extra_inputs or {})
        lens.set_lens_inputs(self.node, values)
        return write_composite(self.scene, self.tree, output, overlay_text)

    def close(self):
        for img in self.images:
            bpy.data.images.remove(img)
        for name in set(bpy.data.node_groups.keys()) - self._groups_before:
            group = bpy.data.node_groups.get(name)
            if group is not None:
                bpy.data.node_groups.remove(group)


def write_composite(scene, tree, output, overlay_text=None):
    """Render ``tree`` as ``scene``'s (compositor-only) node group into ``output``, atomically.

    PNG goes through the scene's view transform; EXR is scene-linear float.  Returns timings.
    """
    r = scene.render
    saved = dict(group=scene.compositing_node_group, use_compositing=r.use_compositing,
                 use_sequencer=r.use_sequencer, use_stamp=r.use_stamp,
                 use_stamp_note=r.use_stamp_note, note=r.stamp_note_text)
    ims = r.image_settings
    saved_ims = {k: getattr(ims, k) for k in ("media_type", "file_format", "color_depth",
                                              "color_mode", "exr_codec")}
    ext = os.path.splitext(output)[1].lower()
    folder = os.path.dirname(os.path.abspath(output))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".starbow-", suffix=ext, dir=folder)
    os.close(fd)
    try:
        scene.compositing_node_group = tree
        r.use_compositing = True
        r.use_sequencer = False
        if overlay_text:
            r.use_stamp = True
            r.use_stamp_note = True
            r.stamp_note_text = overlay_text
            # Legible on bright frames and at video sizes: white text on an opaque black band
            # (a translucent band over bright tunnel walls came out light grey), the font scaled
            # with the frame height (Blender's default: 12 px, 80 % grey on a 25 % black band).
            _, h = camera_bridge.render_size(scene)
            for k, v in (("stamp_font_size", max(8, round(h / 28))),
                         ("stamp_foreground", (1.0, 1.0, 1.0, 1.0)),
                         ("stamp_background", (0.0, 0.0, 0.0, 1.0))):
                saved.setdefault(k, tuple(getattr(r, k)) if k != "stamp_font_size"
                                 else getattr(r, k))
                setattr(r, k, v)
            for k in ("date", "time", "render_time", "frame", "frame_range", "memory",
                      "hostname", "camera", "lens", "scene", "marker", "filename",
                      "sequencer_strip"):
                if hasattr(r, f"use_stamp_{k}"):
                    saved.setdefault(f"use_stamp_{k}", getattr(r, f"use_stamp_{k}"))
                    setattr(r, f"use_stamp_{k}", False)
        ims.media_type = "IMAGE"
        if ext == ".exr":
            ims.file_format = "OPEN_EXR"
            ims.color_depth = "32"
            ims.exr_codec = "ZIP"
            ims.color_mode = "RGBA"
        else:
            ims.file_format = "PNG"
            ims.color_depth = "8"
            ims.color_mode = "RGB"
        t0 = time.perf_counter()
        with quiet_blender():
            res = bpy.ops.render.render(scene=scene.name)
        t1 = time.perf_counter()
        if "FINISHED" not in res:
            raise StarbowError("the compositor did not finish")
        result = bpy.data.images["Render Result"]
        with quiet_blender():
            result.save_render(filepath=tmp, scene=scene)
        if not os.path.getsize(tmp):
            raise StarbowError(f"Blender wrote an empty file for {output}")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 is for the temporary only
        os.replace(tmp, output)
        return {"composite": t1 - t0, "write": time.perf_counter() - t1}
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
        scene.compositing_node_group = saved.pop("group")
        r.use_compositing = saved.pop("use_compositing")
        r.use_sequencer = saved.pop("use_sequencer")
        r.stamp_note_text = saved.pop("note")
        for k, v in saved.items():
            setattr(r, k, v)
        for k, v in saved_ims.items():
            try:
                setattr(ims, k, v)
            except (TypeError, ValueError):
                pass


def overlay_text(scene, frame, v):
    fps = scene.render.fps / scene.render.fps_base
    return (f"β = {v.speed:.4f}   γ = {v.gamma:.3f}   t = {(frame - scene.frame_start) / fps:.2f} s"
            f"   frame {frame}")


@dataclass
class FrameContext:
    """Everything a rendering method needs to know about one frame."""

    scene: object
    frame: int
    camera_object: object
    camera: object  # CameraModel
    velocity: vel.Velocity
    effects: str
    exposure: float
    interpolation: str
    overlay: str | None  # the text to print on the frame, if any


def frame_context(scene, frame, settings):
    """Evaluate the frame's camera, velocity and look settings (overrides, else the camera's)."""
    scene.frame_set(frame)
    cam = camera_bridge.camera_object(scene)
    model = camera_bridge.camera_model(scene, cam)
    v = resolve_velocity(scene, cam, settings, frame)
    overlay = settings.overlay
    if overlay is None:
        overlay = bool(getattr(_settings_of(cam), "show_overlay", False))
    return FrameContext(
        scene=scene, frame=frame, camera_object=cam, camera=model, velocity=v,
        effects=_effective(settings, cam, "effects", "all"),
        exposure=float(_effective(settings, cam, "exposure", 0.0)),
        interpolation=_effective(settings, cam, "interpolation", "Bicubic"),
        overlay=overlay_text(scene, frame, v) if overlay else None)


def build_lut(temperatures):
    try:
        return lut_mod.build_lut(temperatures, working_space=working_space())
    except ValueError as e:
        raise StarbowError(str(e)) from None


#: Below this every basis is darker than float32 can lift back by any exposure (2^-24 of rest).
BLACK_RATIO = 2.0 ** -24


def black_frame_warning(ctx, lut):
    """A warning when the view is black at any exposure (physically: every temperature is
    redshifted out of the visible band, e.g. 5 900 K seen backward at β ≥ 0.999), or None.

    Evaluated on a coarse grid of the frame's rays, so it costs a few milliseconds.
    """
    if ctx.effects == "geometry" or not any(ctx.velocity.beta):
        return None
    from ..core import optics

    cam = ctx.camera
    # The same view on a grid of at most 32 columns (not the full frame's rays, every frame).
    w = min(cam.width, 32)
    coarse = replace(cam, width=w, height=max(1, round(cam.height * w / cam.width)))
    dop = optics.doppler_factor(coarse.world_directions(), ctx.velocity.beta)
    best = max(float(np.max(np.abs(lut.lookup(dop, j)))) for j in range(lut.n_basis))
    if ctx.effects == "doppler":
        best *= float(np.max(dop)) ** 5
    if best < BLACK_RATIO:
        return (f"frame {ctx.frame}: the view is black at any exposure: at D = "
                f"{float(np.min(dop)):.3g}…{float(np.max(dop)):.3g} every basis temperature is "
                "redshifted out of the visible band (this is the physics, not a failure)")
    return None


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
    check_method(settings)
    ext = os.path.splitext(output)[1].lower()
    if ext not in OUTPUT_EXTS:
        raise StarbowError(f"output must end in .png or .exr, got {output!r}")
    t0 = time.perf_counter()
    ctx = frame_context(scene, frame, settings)
    if settings.method == "direct":
        from . import direct

        result = direct.render(ctx, output, settings, progress)
    else:
        result = _render_cubemap(ctx, output, settings, progress)
    if ctx.velocity.limited:
        result.warnings.append(f"frame {frame}: the keyed velocity reaches c; limited to "
                               f"|β| = {vel.BETA_LIMIT}")
    result.timings["total"] = time.perf_counter() - t0
    return result


def _render_cubemap(ctx, output, settings, progress):
    """The texture-based method: radiance map (full or adaptive capture) → compositor lens."""
    if progress:
        progress(0.0, f"frame {ctx.frame}: capture")
    t0 = time.perf_counter()
    extra_inputs = {}
    engine = resolve_engine(ctx.scene, settings)
    if resolve_capture(ctx.camera_object, settings, engine) == "adaptive":
        from . import adaptive

        rmap, extra_inputs = adaptive.capture(ctx, settings, progress)
    else:
        rmap = bake_frame(ctx.scene, ctx.frame, settings, progress=progress,
                          beta=ctx.velocity.beta)
    t1 = time.perf_counter()
    lut = build_lut(rmap.temperatures)
    t2 = time.perf_counter()
    if progress:
        progress(0.9, f"frame {ctx.frame}: composite")
    comp = _Compositor(ctx.scene, rmap, lut, ctx.interpolation)
    t3 = time.perf_counter()
    try:
        times = comp.render(ctx.camera, ctx.velocity.beta, lut, ctx.effects, ctx.exposure, output,
                            overlay_text=ctx.overlay, extra_inputs=extra_inputs)
    finally:
        comp.close()
    capture.remember_state(ctx.scene, rmap)
    timings = {"capture": t1 - t0, "lut": t2 - t1, "compositor_setup": t3 - t2, **times}
    warnings = list(rmap.info.get("warnings", []))
    black = black_frame_warning(ctx, lut)
    if black:
        warnings.append(black)
    return FrameResult(ctx.frame, ctx.velocity.beta, ctx.velocity.gamma, ctx.velocity.limited,
                       output, timings, warnings, bool(rmap.info.get("cache", {}).get("hit")))


def working_space():
    """The file's scene-linear working space (Blender 5.0: ``bpy.data.colorspace``)."""
    cs = getattr(bpy.data, "colorspace", None)
    return getattr(cs, "working_space", "Linear Rec.709") if cs is not None else "Linear Rec.709"


def load_map(path):
    """Load a baked radiance map, or raise StarbowError."""
    try:
        return RadianceMap.load(path)
    except (OSError, ValueError) as e:
        raise StarbowError(str(e)) from None


__all__ = ["FrameSettings", "FrameResult", "render_frame", "bake_frame", "frame_path",
           "working_space", "load_map", "frame_context", "black_frame_warning"]
