# SPDX-License-Identifier: GPL-3.0-or-later
"""One frame's settings resolved against the scene: engine, velocity, capture, camera, LUT.

:class:`~..core.settings.FrameSettings` says what the user asked for (``None``: the camera's
Starbow setting); this module reads the rest from the scene and the camera at the frame, once,
for every rendering method (:mod:`.pipeline`, :mod:`.adaptive`, :mod:`.direct`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..core import lut as lut_mod
from ..core import moving as core_moving
from ..core import optics
from ..core import rgb_model
from ..core import shot_plan
from ..core import velocity as vel
from ..core.errors import StarbowError
from ..core.settings import FrameSettings, check_engine, engine_id
from . import camera_bridge, compat, moving, scene_state
from .props import evaluate_velocity
from .scene_analysis import DEFAULT_TEMPERATURE

__all__ = ["FrameContext", "frame_context", "frame_settings", "check_scene_engine",
           "resolve_engine", "resolve_face_size", "resolve_velocity", "starbow_settings",
           "auto_face_size", "capture_defaults",
           "build_lut", "working_space", "black_frame_warning", "overlay_text",
           "RGBChoice", "resolve_rgb_model", "rgb_choice",
           "AUTO_FACE_MIN", "AUTO_FACE_MAX", "BLACK_RATIO"]


def starbow_settings(cam):
    """The camera's Starbow settings (``cam.starbow``), or None where the add-on is absent."""
    return getattr(cam, "starbow", None)


def frame_settings(cam, *, map_only=False):
    """The :class:`~..core.settings.FrameSettings` of the camera's Starbow settings.

    ``map_only``: for baking a radiance map (the radiance-map method with a full capture,
    whatever the camera's Method and Capture say).  Method and Capture ``'auto'`` leave the
    choice to the shot's plan (:mod:`.shot`).
    """
    s = starbow_settings(cam)
    if s is None:
        return FrameSettings()
    capture = "full" if map_only else s.capture
    return FrameSettings(
        method="cubemap" if map_only else s.method, capture=capture,
        face_size=(s.face_size or None) if capture != "adaptive" else None,
        samples=s.samples or None)


def check_scene_engine(scene):
    """Refuse the scene's render engine where Starbow cannot capture with it, in the
    interface's words (:func:`..core.settings.check_engine`)."""
    check_engine(scene.render.engine)


def resolve_engine(scene, settings):
    """Blender's engine id the frame renders with (``settings.engine``, else the scene's).

    Raises
    ------
    StarbowError
        An engine Starbow cannot render its ``settings.method`` with.
    """
    if settings.engine:
        return check_engine(engine_id(settings.engine), method=settings.method,
                            where=f"--engine {settings.engine}")
    engine = scene.render.engine
    return check_engine(engine, method=settings.method,
                        where=f"the scene's render engine {engine!r}")


def capture_defaults(cam, settings):
    """``(default_temperature, samples)`` of a capture: the overrides, else the camera's.

    ``samples`` is None for "the scene's own" (the camera's Samples 0 means that too).
    """
    s = starbow_settings(cam)
    default_t = float(s.default_temperature) if s is not None else DEFAULT_TEMPERATURE
    samples = settings.samples or (int(s.samples) if s is not None and s.samples > 0 else None)
    return default_t, samples


#: Bounds of the automatic face size (:mod:`..core.shot_plan`).
AUTO_FACE_MIN, AUTO_FACE_MAX = shot_plan.AUTO_FACE_MIN, shot_plan.AUTO_FACE_MAX
#: The cube-face size matched to the view (:func:`..core.shot_plan.auto_face_size`).
auto_face_size = shot_plan.auto_face_size


def resolve_face_size(scene, cam, settings, beta=(0.0, 0.0, 0.0)):
    """The full capture's face size: the override, else the camera's, else automatic."""
    if settings.face_size:
        return int(settings.face_size)
    s = starbow_settings(cam)
    if s is not None and s.face_size > 0:
        return int(s.face_size)
    return auto_face_size(camera_bridge.camera_model(scene, cam), beta)


def resolve_velocity(scene, cam, settings, frame):
    """The frame's world-frame β: the override (checked by FrameSettings), else the camera's
    (animated) settings, else rest."""
    if settings.velocity is not None:
        s = math.sqrt(sum(b * b for b in settings.velocity))
        return vel.Velocity(tuple(settings.velocity), 1 / math.sqrt((1 - s) * (1 + s)), False)
    if starbow_settings(cam) is None:
        return vel.Velocity((0.0, 0.0, 0.0), 1.0, False)
    return evaluate_velocity(scene, cam, frame)


def _effective(settings, cam, name, default):
    value = getattr(settings, name)
    if value is not None:
        return value
    s = starbow_settings(cam)
    return getattr(s, name) if s is not None else default


def overlay_text(scene, frame, v):
    """The β, γ and time printed on a frame (the camera's *Overlay*)."""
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
    rgb_model: str = rgb_model.DEFAULT_MODEL  # 'tint' | 'spectral' (asked for; rgb_choice)
    movers: tuple = ()  # the objects that move at this frame (:func:`.moving.moving_objects`)
    engine: str = "CYCLES"  # Blender's engine id the frame renders with
    samples: int | None = None  # render samples asked for (None: the scene's)
    default_temperature: float = DEFAULT_TEMPERATURE  # of the default basis
    plan: object = None  # the shot's ShotPlan (:func:`.shot.plan_shot`), when it has one


def frame_context(scene, frame, settings, plan=None):
    """Evaluate the frame's camera, velocity and look settings (overrides, else the camera's).

    ``plan`` (:func:`.shot.plan_shot`) gives the engine; without one it is resolved here.
    The scene is left at ``frame``.
    """
    engine = plan.engine if plan is not None else resolve_engine(scene, settings)
    scene.frame_set(frame)
    cam = camera_bridge.camera_object(scene)
    model = camera_bridge.camera_model(scene, cam)
    v = resolve_velocity(scene, cam, settings, frame)
    overlay = settings.overlay
    if overlay is None:
        overlay = bool(getattr(starbow_settings(cam), "show_overlay", False))
    # checked here, before anything renders; the capture reports the warnings
    movers, _ = moving.moving_objects(scene, scene_state.pick_view_layer(scene), frame)
    default_t, samples = capture_defaults(cam, settings)
    return FrameContext(
        scene=scene, frame=frame, camera_object=cam, camera=model, velocity=v,
        effects=_effective(settings, cam, "effects", "all"),
        exposure=float(_effective(settings, cam, "exposure", 0.0)),
        interpolation=_effective(settings, cam, "interpolation", "Bicubic"),
        overlay=overlay_text(scene, frame, v) if overlay else None,
        rgb_model=resolve_rgb_model(cam, settings), movers=tuple(movers), engine=engine,
        samples=samples, default_temperature=default_t, plan=plan)


def resolve_rgb_model(cam, settings):
    """The RGB model asked for: ``settings.rgb_model``, else the camera's, else
    :data:`..core.rgb_model.DEFAULT_MODEL`."""
    return str(_effective(settings, cam, "rgb_model", rgb_model.DEFAULT_MODEL))


@dataclass(frozen=True)
class RGBChoice:
    """How a frame's default-basis (RGB) content is coloured (:func:`rgb_choice`).

    Attributes
    ----------
    model : str
        The model in effect, ``'tint'`` or ``'spectral'``.
    basis : int or None
        Index of the default basis the spectral term applies to (None: none; the groups are
        built without the *RGB Content* panel).
    table : RGBTable or None
        The spectral model's table (with ``basis``).
    warning : str or None
        Why the spectral model fell back to the tint model, one line.
    """

    model: str
    basis: int | None = None
    table: object = None
    warning: str | None = None


def rgb_choice(model, temperatures, default_temperature, space=None):
    """Resolve the RGB model of a frame against its bases and the file's working space.

    The spectral model needs a shipped table for the working space
    (:data:`..core.rgb_model.SHIPPED_SPACES`) and the default temperature at the table's
    illuminant (6504 K).  Without them it falls back to the tint model with one warning line
    (never an error: the frame renders as before the spectral model existed).  A frame
    without a default basis (every light has its own temperature) has no RGB content: nothing
    to do, no warning.

    Parameters
    ----------
    model : {'spectral', 'tint'}
    temperatures : sequence of float
        The frame's basis temperatures, in channel order.
    default_temperature : float
        The temperature of the default basis (K).
    space : str, optional
        The working space (default: the file's).

    Returns
    -------
    RGBChoice
    """
    if model not in rgb_model.MODELS:
        raise StarbowError(f"RGB model must be one of {', '.join(rgb_model.MODELS)}, "
                           f"got {model!r}")
    if model == "tint":
        return RGBChoice("tint")
    temps = [float(round(float(t))) for t in temperatures]
    t0 = float(round(float(default_temperature)))
    if t0 not in temps:
        return RGBChoice("spectral")
    space = space or working_space()
    try:
        table = rgb_model.load_table(space)
    except ValueError:
        return RGBChoice("tint", warning=(
            f"the spectral RGB model has no table for the working space {space!r} (shipped: "
            f"{', '.join(rgb_model.SHIPPED_SPACES)}): RGB content uses the tint model"))
    if abs(t0 - table.temperature) > 0.5:
        return RGBChoice("tint", warning=(
            f"the spectral RGB model needs the default temperature {table.temperature:g} K "
            f"(its table's illuminant), this one is {t0:g} K: RGB content uses the tint "
            "model"))
    return RGBChoice("spectral", temps.index(t0), table)


#: The file's scene-linear working space.
working_space = compat.working_space


#: LUTs already built, by bases, working space and reach (:func:`build_lut`; a few at most).
_LUTS = {}


def build_lut(temperatures, log_doppler=None, size=None):
    """The Doppler–searchlight LUT of the bases ``temperatures`` in the file's working space.

    With ``log_doppler`` (a map's or render's ``(…, 2)`` moving-object channel: ln D_e ×
    coverage, coverage; :mod:`.moving`) its ln D range reaches the product of the observer's
    factor and the largest of those D_e, at the usual node density
    (:func:`..core.moving.lut_reach`).  A LUT depends on nothing else, so one built before for
    the same bases, working space and reach is returned again (the frames of a range share it).

    ``size`` (None: the usual table, :data:`..core.lut.DEFAULT_SIZE` nodes over the observer's
    range) sets that node count instead, for measuring what the table's size costs and gives
    (``benchmarks/speed_accuracy.py``); the reach for moving objects keeps its density.  Such a
    table is built afresh every time (kept by nothing), so that its build time is measured.
    """
    nodes = lut_mod.DEFAULT_SIZE if size is None else size
    reach = {} if size is None else dict(size=nodes)
    if log_doppler is not None:
        ld = np.asarray(log_doppler)
        cover = ld[..., 1]
        ok = cover > 1e-4
        top = float(np.max(np.abs(ld[..., 0][ok] / cover[ok]))) if ok.any() else 0.0
        speed = min(vel.BETA_LIMIT, math.tanh(top))  # the boost with that rapidity
        beta_max, n = core_moving.lut_reach(speed, base_size=nodes)
        reach = dict(beta_max=beta_max, size=n)
    space = working_space()
    key = (tuple(float(t) for t in temperatures), space, tuple(sorted(reach.items())))
    lut = _LUTS.get(key) if size is None else None
    if lut is None:
        try:
            lut = lut_mod.build_lut(temperatures, working_space=space, **reach)
        except ValueError as e:
            raise StarbowError(str(e)) from None
        if size is None:
            if len(_LUTS) >= 4:
                _LUTS.clear()
            _LUTS[key] = lut
    return lut


#: Below this every basis is darker than float32 can lift back by any exposure (2^-24 of rest).
BLACK_RATIO = 2.0 ** -24


def black_frame_warning(ctx, lut):
    """A warning when the view is black at any exposure (physically: every temperature is
    redshifted out of the visible band, e.g. 5 900 K seen backward at β ≥ 0.999), or None.

    Evaluated on a coarse grid of the frame's rays, so it costs a few milliseconds.
    """
    if ctx.effects == "geometry" or not any(ctx.velocity.beta):
        return None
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
