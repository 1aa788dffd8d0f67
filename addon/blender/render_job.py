# SPDX-License-Identifier: GPL-3.0-or-later
"""The frames of one Render Relativistic Image / Animation (:mod:`..ui.op_render`), one whole
frame per step, all following one plan (:func:`.shot.plan_shot`: method, capture, face size,
decided before the first frame), each through :func:`.pipeline.render_frame` (direct render,
or capture or cached map → compositor lens → file) into the scene's output path, ``scene.render.filepath`` with Blender's
numbering (``####`` → the frame; no ``#``: four digits appended).  Starbow writes PNG, or
OpenEXR (float) when the scene's file format is OpenEXR.  Blender's Output Properties ›
Output: Overwrite off keeps complete frames, Placeholders claims each frame first
(:func:`..core.frame_files.plan_frame`).
"""

from __future__ import annotations

import os

import bpy

from ..core.errors import StarbowError
from ..core.frame_files import clean_stale_temporaries, plan_frame
from ..core.settings import check_output
from . import camera_bridge, pipeline, shot
from .frame import check_scene_engine, frame_settings

__all__ = ["RenderJob", "Cancelled", "output_path"]


class Cancelled(BaseException):
    """Raised inside a frame's render by :meth:`RenderJob.cancel` (a BaseException, so that no
    ``except Exception`` on the way turns it into an error)."""


#: Image extensions Blender may append that Starbow replaces by its own (.png / .exr).
_IMAGE_EXTS = (".png", ".exr", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".tga", ".webp",
               ".hdr", ".jp2", ".j2c", ".cin", ".dpx", ".rgb", ".sgi")


def output_path(scene, frame):
    """The file of ``frame``: ``scene.render.frame_path`` with ``.exr`` for the OpenEXR formats,
    else ``.png``; an absolute path."""
    path = bpy.path.abspath(scene.render.frame_path(frame=int(frame)))
    want = ".exr" if scene.render.image_settings.file_format.startswith("OPEN_EXR") else ".png"
    root, ext = os.path.splitext(path)
    if ext.lower() in _IMAGE_EXTS:
        path = root
    return os.path.abspath(path + want)


class RenderJob:
    """The frames of one render, one unit of work (a whole frame) per :meth:`step`.

    Checks what can be checked before the first frame (camera, engine, settings, output
    folder); :meth:`finish` puts the scene back on the frame it was on.  :meth:`cancel` stops
    it: between frames no further frame is rendered; called while a frame renders (from its
    progress, a handler, another thread), the frame is dropped at its next step (the next
    capture render, or before its composite is written): nothing more is written, its
    placeholder and temporaries are removed, the frames written before are kept.
    """

    def __init__(self, scene, frames, progress=None):
        self.scene = scene
        self.frames = list(frames)
        if not self.frames:
            raise StarbowError("the scene's frame range is empty")
        cam = camera_bridge.camera_object(scene)
        camera_bridge.camera_model(scene, cam)
        check_scene_engine(scene)
        self.settings = frame_settings(cam)
        # One plan for the frames (method, capture, face size), decided before the first.
        self.plan = shot.plan_shot(scene, self.frames, self.settings)
        self.outputs = [output_path(scene, f) for f in self.frames]
        if len(set(self.outputs)) < len(self.outputs):
            raise StarbowError(f"the output path {scene.render.filepath!r} gives every frame "
                               "the same file: add #### for the frame number")
        check_output(self.outputs[0], exts=(".png", ".exr"))
        # Blender's Output Properties › Output: Overwrite off keeps complete frames (and those
        # another machine has a placeholder on), Placeholders claims each frame first.
        self.skip_existing = not scene.render.use_overwrite
        self.placeholders = bool(scene.render.use_placeholder)
        self.skipped = []
        for folder in sorted({os.path.dirname(p) for p in self.outputs}):
            clean_stale_temporaries(folder)
        self.progress = progress
        self.index = 0
        self.results = []
        self.warnings = list(self.plan.warnings)
        if progress is not None and getattr(progress, "line", None) is not None:
            progress.line.note(self.plan.describe())  # the progress line, outside the UI
        self._frame = (scene.frame_current, scene.frame_subframe)
        self._finished = False
        self.cancelled = False

    @property
    def total(self):
        return len(self.frames)

    @property
    def done(self):
        return self.cancelled or self.index >= len(self.frames)

    def cancel(self):
        """Stop the job (class docstring); the frames written so far stay."""
        self.cancelled = True

    def _step_progress(self, fraction, message):
        if self.cancelled:
            raise Cancelled()
        if self.progress is not None:
            self.progress(fraction, message)

    def step(self):
        """Render the next frame; returns its :class:`~..core.settings.FrameResult`, or None
        when the frame is skipped (its file is complete, or another process claimed it) or the
        job is cancelled (:meth:`cancel`)."""
        if self.done:
            return None
        f, path = self.frames[self.index], self.outputs[self.index]
        action, claim = plan_frame(path, skip_existing=self.skip_existing,
                                   placeholders=self.placeholders)
        if action == "skip":
            self.index += 1
            self.skipped.append(f)
            if self.progress is not None:
                self.progress.step_done(f"frame {f}: skipped, {claim} ({path})")
            return None
        try:
            res = pipeline.render_frame(self.scene, f, path, self.settings,
                                        progress=self._step_progress, plan=self.plan)
        except Cancelled:
            return None  # nothing written for this frame (the file is renamed last)
        finally:
            if claim is not None:
                claim.release()
        self.index += 1
        self.results.append(res)
        self.warnings += [w for w in res.warnings if w not in self.warnings]
        if self.progress is not None:
            self.progress.step_done(res.message())
        return res

    def finish(self):
        """Back to the frame the scene was on (once)."""
        if not self._finished:
            self._finished = True
            try:
                self.scene.frame_set(self._frame[0], subframe=self._frame[1])
            except ReferenceError:  # the scene is gone (a file was loaded)
                pass
