# SPDX-License-Identifier: GPL-3.0-or-later
"""One shot's plan: the facts gathered from the scene once, the plan every frame then follows.

A shot is the frames one command renders (``starbow render --frames``, *Render Animation*, a
farm job, one frame).  :func:`plan_shot` evaluates what the pure planner
(:func:`..core.shot_plan.plan_shot`) needs, once, before the first frame:

* the engine and what was asked (:class:`~..core.settings.FrameSettings`, else the camera's
  Starbow settings: Method, Capture, Face Size, Samples);
* whether one map can serve every frame: nothing is animated but the camera's velocity
  (:func:`.cache.scene_is_static`: then the cache key leaves the frame out), the camera's
  world position is the same at every frame, and no object moves
  (:func:`.moving.moving_objects` at each frame);
* the output's size, each frame's automatic face size and what each cube face needs (from
  the frame's camera and β: a shared map has each face at the density the frames need).

The scene is left on the frame it was on.  The command line, the farm (once, before
submitting), the render operators, Set Up Relativistic Compositor and Bake call it;
:func:`.pipeline.render_frame` follows the plan it is given (or makes one for its frame).
"""

from __future__ import annotations

from dataclasses import replace

from ..core import shot_plan
from ..core.errors import StarbowError
from ..core.settings import FrameSettings
from . import cache, camera_bridge, capture, moving, scene_state
from .frame import capture_defaults, resolve_engine, resolve_velocity, starbow_settings

__all__ = ["plan_shot", "shot_facts", "asked"]

#: Observer positions closer than this (scene units) are the same position (as the cache key).
POSITION_DIGITS = 9


def asked(cam, settings):
    """``(method, capture, face_size)`` asked for: the settings', else the camera's.

    The face size is the settings', else the camera's Face Size (0: automatic) unless the
    capture is adaptive; a face size means a full capture.
    """
    s = starbow_settings(cam)
    method = settings.method or (str(s.method) if s is not None else "auto")
    face = settings.face_size
    capture = settings.capture
    if capture is None:
        capture = "full" if face else (str(s.capture) if s is not None else "auto")
    if face is None and capture != "adaptive" and s is not None and s.face_size > 0:
        face = int(s.face_size)
    return method, ("full" if face else capture), face


def shot_facts(scene, frames, settings=FrameSettings(), purpose="render"):
    """The :class:`~..core.shot_plan.ShotFacts` of rendering ``frames`` of ``scene``.

    Raises
    ------
    StarbowError
        No camera, an unsupported camera or engine (also the direct method without Cycles),
        a velocity above the limit.
    """
    frames = [int(f) for f in frames]
    if not frames:
        raise StarbowError("no frames to render")
    cam = camera_bridge.camera_object(scene)
    method, capture_asked, face = asked(cam, settings)
    direct = purpose == "render" and method == "direct"
    engine = resolve_engine(scene, replace(settings, method="direct" if direct else None))
    _, samples = capture_defaults(cam, settings)
    vl = scene_state.pick_view_layer(scene)
    old = (scene.frame_current, scene.frame_subframe)
    positions, auto_faces, needs, movers = set(), [], [], False
    width = height = None
    try:
        for f in frames:
            scene.frame_set(f)
            model = camera_bridge.camera_model(scene, cam)
            width, height = model.width, model.height
            positions.add(tuple(round(float(x), POSITION_DIGITS)
                                for x in cam.matrix_world.translation))
            beta = resolve_velocity(scene, cam, settings, f).beta
            auto_faces.append(shot_plan.auto_face_size(model, beta))
            needs.append(shot_plan.face_needs(model, beta))
            found, _ = moving.moving_objects(scene, vl, f)  # warnings: the capture's
            movers = movers or bool(found)
    finally:
        scene.frame_set(old[0], subframe=old[1])
    return shot_plan.ShotFacts(
        engine=engine, frames=tuple(frames), width=width, height=height,
        samples=capture.effective_samples(scene, engine, samples),
        method=method if purpose == "render" else "cubemap", capture=capture_asked,
        face_size=face, static=cache.scene_is_static(scene),
        camera_still=len(positions) == 1, movers=movers, auto_faces=tuple(auto_faces),
        face_needs=tuple(needs), purpose=purpose)


def plan_shot(scene, frames, settings=FrameSettings(), purpose="render"):
    """The :class:`~..core.shot_plan.ShotPlan` every frame of the shot follows.

    Parameters
    ----------
    scene : bpy.types.Scene
    frames : sequence of int
    settings : FrameSettings
        What the user asked for (None fields: the camera's Starbow settings).
    purpose : {'render', 'map'}
        ``'map'``: a radiance map is the point (Bake, Set Up Relativistic Compositor).

    Raises
    ------
    StarbowError
        As :func:`shot_facts`.
    """
    facts = shot_facts(scene, frames, settings, purpose)
    try:
        return shot_plan.plan_shot(facts)
    except ValueError as e:
        raise StarbowError(str(e)) from None
