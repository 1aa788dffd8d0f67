# SPDX-License-Identifier: GPL-3.0-or-later
"""Capture the radiance map: what reaches the scene camera's position, split per Planck basis.

:func:`capture_radiance_map` renders, from the scene camera's world position at one frame,

* ``method='cube'`` (Cycles and Eevee): six world-aligned 90° cube faces (a temporary camera at
  the observer's position, fov ``2 atan((N + 2m)/N)``, square ``N + 2m`` pixels, the scene
  camera's clip range), stitched into a ``4N × 2N`` equirectangular map by
  :func:`.sphere.stitch_cube_to_equirect`;
* ``method='equirect'`` (Cycles only): one ``4N × 2N`` panoramic render
  (``type='PANO'``, ``panorama_type='EQUIRECTANGULAR'``), the camera rotated so that Cycles'
  panorama is exactly :mod:`.sphere`'s convention: the rotation of the ``+X`` cube face,
  camera axes (X, Y, Z) = world (−Y, +Z, −X), Euler XYZ (90°, 0°, −90°),

with the scene's own engine settings (samples, denoising, light paths, ...).  Faces go through
multilayer EXR files (float, ZIP) in a temporary folder, read back by :func:`.exr.read_exr`.

The basis channels
------------------
Each view's passes are those the basis separation (:mod:`.basis_split`) needs: in Cycles the
``Combined`` pass of one light group per basis (and, for materials mixing bases, one render per
basis, :class:`.basis_split.BasisRenders`), in Eevee the Emission and Environment passes and one
mask AOV per basis (:class:`.basis_split.EeveeBasisRenders` adds the renders that split the
mixed materials' emission); :meth:`CaptureSession.split` turns the (stitched or resampled)
stack into the basis channels.  How each engine separates them, how exactly, and what Eevee
loses is explained in :mod:`.basis_split`.  Driven Blackbody temperatures (:mod:`.varying`)
add one render per view in Cycles, for the varying emitters' light seen directly.

Everything the capture changes is restored in a ``finally`` block (camera, frame, resolution,
render and image settings, passes, light groups, AOVs, lightgroup assignments, temporary nodes,
temporary per-basis parts and switched-off emission);
the temporary camera and files are removed.

:class:`CaptureSession` is the public machinery under every capture (the full one here, the
adaptive tiles of :mod:`.adaptive`, the direct method's OSL camera in :mod:`.direct`): one
temporary camera at the observer, the render settings, the basis passes, and one
:class:`.scene_state.Changes` stack that undoes it all.  The disk cache of maps is
:mod:`.cache`.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import time

import bpy
import mathutils
import numpy as np

from ..core import cleanup, colorspaces, exr, frame_files, sphere
from ..core.moving import view_pixel_angle
from ..core.radiance_map import RadianceMap
from ..core.settings import SUPPORTED_ENGINES as ENGINES
from . import camera_bridge, compat, moving, scene_analysis, scene_state, varying
from .basis_split import (EeveeBasisRenders, close_light_groups, eevee_mixed, separate_varying,
                          setup_aovs, setup_lightgroups, split_eevee)
from .quiet import quiet_blender
from .scene_analysis import DEFAULT_TEMPERATURE, VARYING, basis_name

__all__ = [
    "capture_radiance_map",
    "capture_steps",
    "CaptureSession",
    "check_arguments",
    "check_face_sizes",
    "effective_samples",
    "observer_position",
    "render_still",
    "read_passes",
    "PANORAMA_ROTATION",
    "ENGINES",
]

METHODS = ("cube", "equirect")

#: World rotation of a Cycles equirectangular camera whose image is exactly a Starbow map
#: (the ``+X`` cube face's rotation: camera X, Y, Z = world −Y, +Z, −X).
PANORAMA_ROTATION = sphere.CUBE_FACES[0].rotation_matrix()

#: Cycles keeps its scene data (BVH, world importance map) between the face renders.  Only the
#: benchmark turns this off, to measure it.
USE_PERSISTENT_DATA = True

_CAMERA_NAME = "Starbow capture"
#: The longest temporary file name of a view (:meth:`CaptureSession.render_view`).
NAME_MAX = 8
#: Pixels added around the moving objects' box for the holdout render (the pixel filter's
#: reach, and one the border's own edge is not trusted with).
MOTION_BORDER_PAD = 3


# --------------------------------------------------------------------------------------------
# Checks
# --------------------------------------------------------------------------------------------

def check_arguments(scene, face_size, margin, engine, method, default_temperature, samples):
    """Check a capture's arguments; returns the engine (``engine`` or the scene's).

    Raises
    ------
    ValueError
        One line naming the bad argument.
    """
    if scene is None:
        raise ValueError("no scene to capture")
    if scene.camera is None:
        raise ValueError(f"scene {scene.name!r} has no camera: set scene.camera to the "
                         "observer's camera")
    if not isinstance(face_size, (int, np.integer)) or face_size < 2:
        raise ValueError(f"face_size must be an integer >= 2, got {face_size!r}")
    if not isinstance(margin, (int, np.integer)) or margin < 0:
        raise ValueError(f"margin must be a non-negative integer, got {margin!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method == "cube" and margin < 1:
        raise ValueError("the cube capture needs margin >= 1 (seamless stitching)")
    engine = engine or scene.render.engine
    if engine not in ENGINES:
        raise ValueError(f"Starbow captures with {' or '.join(ENGINES)}, not {engine!r}")
    if method == "equirect" and engine != "CYCLES":
        raise ValueError("method='equirect' needs Cycles (Eevee has no panoramic camera)")
    if samples is not None and (not isinstance(samples, (int, np.integer)) or samples < 1):
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    if not (isinstance(default_temperature, (int, float)) and math.isfinite(default_temperature)
            and default_temperature > 0):
        raise ValueError(f"default_temperature must be a positive number of kelvin, got "
                         f"{default_temperature!r}")
    return engine


def check_face_sizes(face_size, face_sizes, method):
    """Check a capture's per-face sizes (None: every face at ``face_size``); returns them as
    a tuple of six ints, or None.

    Raises
    ------
    ValueError
        Not six integers ≥ 2 whose largest is ``face_size``, or not a cube capture.
    """
    if face_sizes is None:
        return None
    try:
        sizes = tuple(int(f) for f in face_sizes)
        ok = len(sizes) == len(sphere.CUBE_FACES) and all(
            f == g and f >= 2 for f, g in zip(sizes, face_sizes))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"face_sizes must be six integers >= 2 (one per cube face), got "
                         f"{face_sizes!r}")
    if method != "cube":
        raise ValueError("per-face sizes need the cube capture (method='cube')")
    if max(sizes) != face_size:
        raise ValueError(f"face_size must be the largest of face_sizes ({max(sizes)}), got "
                         f"{face_size}")
    return sizes


def effective_samples(scene, engine, samples):
    """The samples a capture renders with: ``samples``, else the scene's for ``engine``."""
    if samples is not None:
        return int(samples)
    return int(scene.cycles.samples if engine == "CYCLES" else scene.eevee.taa_render_samples)


# --------------------------------------------------------------------------------------------
# The capture
# --------------------------------------------------------------------------------------------

def observer_position(scene, frame):
    """The scene camera's world position at ``frame`` (the scene is left at that frame)."""
    scene.frame_set(int(frame))
    return tuple(scene.camera.matrix_world.translation)


def render_still(scene, vl, path):
    """Render ``scene``'s view layer ``vl`` into the file ``path`` (its render settings'
    format); RuntimeError when Blender does not finish or writes nothing."""
    scene.render.filepath = path
    with quiet_blender(stderr=True):  # Eevee's headless OpenGL start-up noise (quiet.py)
        result = bpy.ops.render.render(write_still=True, scene=scene.name, layer=vl.name)
    if "FINISHED" not in result or not os.path.isfile(path):
        raise RuntimeError(f"Starbow: rendering {os.path.basename(path)} failed ({result})")


def read_passes(path, vl, names):
    """The passes ``names`` of view layer ``vl`` from a multilayer EXR, stacked on the last axis
    (RGB, or one channel for value passes); RuntimeError when one is missing."""
    channels, _ = exr.read_exr(path)
    passes = exr.group_passes(channels)
    prefix = vl.name + "."
    out = []
    for name in names:
        arr = passes.get(prefix + name)
        if arr is None:
            have = sorted(p[len(prefix):] for p in passes if p.startswith(prefix))
            raise RuntimeError(f"Starbow: the render has no pass {name!r} (has {have})")
        out.append(arr[..., :3] if arr.shape[-1] >= 3 else arr[..., :1])
    return np.concatenate(out, axis=-1)


def capture_radiance_map(scene, *, frame=None, face_size, margin=1, engine=None, samples=None,
                         method="cube", default_temperature=DEFAULT_TEMPERATURE,
                         view_layer=None, progress=None, beta=(0.0, 0.0, 0.0),
                         face_sizes=None):
    """Render the radiance map seen from the scene camera's position at ``frame``.

    Parameters
    ----------
    scene : bpy.types.Scene
    frame : int, optional
        Scene frame; default the current frame (which is restored afterwards either way).
    face_size : int
        Cube face size ``N``; the map is ``4N × 2N`` (``method='equirect'`` renders that size).
    margin : int, default 1
        Extra pixels per face side (``method='cube'``); ≥ 1.
    engine : {'CYCLES', 'BLENDER_EEVEE'}, optional
        Default: the scene's engine.
    samples : int, optional
        Render samples; default: the scene's.
    method : {'cube', 'equirect'}
    default_temperature : float
        Basis of everything without a Planck temperature, K.
    view_layer : bpy.types.ViewLayer or str, optional
        Default: the context's view layer (if ``scene`` is the context scene), else the first
        used one.
    progress : callable, optional
        ``progress(fraction, message)`` after each render.
    beta : sequence of float
        The observer's velocity the map is for; it only sets how finely moving objects are
        refined (:func:`.moving.view_pixel_angle`).
    face_sizes : sequence of int, optional
        Each cube face's own size, in :data:`..core.sphere.CUBE_FACES` order (a shot's map at
        the density its frames need on each face, :func:`..core.shot_plan.range_face_sizes`);
        ``face_size`` must be their largest, the map's.  Default: every face ``face_size``.

    Returns
    -------
    RadianceMap
        ``info`` holds ``'face_sizes'`` (each face's size), ``'timings'`` (seconds: setup,
        render, read, stitch, split, total), ``'warnings'``, ``'plan'`` (the :class:`.BasisPlan`) and ``'samples'``.

    Raises
    ------
    ValueError
        Bad arguments; no camera; equirect without Cycles; an engine other than Cycles/Eevee.
    RuntimeError
        A render failed.
    """
    engine = check_arguments(scene, face_size, margin, engine, method, default_temperature,
                              samples)
    sizes = check_face_sizes(face_size, face_sizes, method)
    vl = scene_state.pick_view_layer(scene, view_layer)
    t_start = time.perf_counter()
    frame = int(scene.frame_current if frame is None else frame)
    n = int(face_size)
    m = int(margin) if method == "cube" else 0
    sizes = sizes or (n,) * len(sphere.CUBE_FACES)

    def face_view(cam_data, nf):
        """A cube face of ``nf`` pixels and its margins: the camera's angle, the render's size."""
        cam_data.angle = 2.0 * math.atan((nf + 2 * m) / nf)
        return nf + 2 * m, nf + 2 * m

    def configure(session):
        cam_data = session.cam_data
        if method == "cube":
            cam_data.type = "PERSP"
            return face_view(cam_data, n)
        cam_data.type = "PANO"
        cam_data.panorama_type = "EQUIRECTANGULAR"
        cam_data.latitude_min, cam_data.latitude_max = -math.pi / 2, math.pi / 2
        cam_data.longitude_min, cam_data.longitude_max = -math.pi, math.pi
        return 4 * n, 2 * n

    session = CaptureSession(scene, vl, engine, frame, samples, default_temperature, configure,
                             t_start, beta=beta)
    timings = session.timings
    try:
        if method == "cube":
            faces = {}
            current = n
            for k, face in enumerate(sphere.CUBE_FACES):
                nf = sizes[k]
                if nf != current:  # this face at its own density, set only where the size
                    # changes (Eevee reallocates its buffers)
                    session.set_resolution(*face_view(session.cam_data, nf))
                    current = nf
                faces[face.name] = session.render_view(face.rotation_matrix(), face.name)
                if progress is not None:
                    progress((k + 1) / 6.0, f"capture {k + 1}/6 cube faces")
            t0 = time.perf_counter()
            stack = sphere.stitch_cube_to_equirect(faces, n, m)
            timings["stitch"] = time.perf_counter() - t0
        else:
            stack = session.render_view(PANORAMA_ROTATION, "equirect")
            if progress is not None:
                progress(1.0, "capture 1/1 panorama")
        combined, basis, residual = session.split(stack, keep_varying=True)
    finally:
        session.close()
    timings["total"] = time.perf_counter() - t_start
    return RadianceMap(temperatures=session.temps, basis=basis, combined=combined,
                       varying=session.varying_result,
                       log_doppler=session.log_doppler_result,
                       moving=session.moving_result,
                       default_temperature=session.default, observer=session.observer,
                       face_size=n, frame=frame, engine=engine, method=method,
                       residual=residual,
                       info=dict(timings=timings, warnings=session.warnings, plan=session.plan,
                                 face_sizes=sizes if method == "cube" else None,
                                 samples=effective_samples(scene, engine, samples),
                                 margin=m))


_STATE = {"cleaned": False}  # the stale capture folders were looked for in this process


class CaptureSession:
    """One capture set-up: a temporary camera at the observer, render settings, passes.

    Made by :func:`capture_radiance_map`, the adaptive capture (:mod:`.adaptive`) and the
    direct method (:mod:`.direct`): ``configure(session)`` sets up :attr:`cam_data` (the
    projection; it may record more changes in :attr:`changes`) and returns the first render
    resolution; every change is recorded, and :meth:`close` undoes them all and removes the
    camera and the temporary files.  :meth:`render_view` renders one view into a
    ``(H, W, C)`` stack of :attr:`names` passes, :meth:`split` makes the basis channels of a
    (resampled) stack.
    """

    def __init__(self, scene, vl, engine, frame, samples, default_temperature, configure,
                 t_start=None, beta=(0.0, 0.0, 0.0)):
        t_start = time.perf_counter() if t_start is None else t_start
        self.scene, self.vl, self.engine, self.frame = scene, vl, engine, int(frame)
        self.timings = dict(setup=0.0, render=0.0, read=0.0, stitch=0.0, split=0.0)
        self.changes = changes = scene_state.Changes()
        if not _STATE["cleaned"]:  # once per process: what killed captures left
            _STATE["cleaned"] = True
            frame_files.clean_stale_capture_folders(tempfile.gettempdir())
        self.tmpdir = tempfile.mkdtemp(prefix=frame_files.capture_folder_prefix())
        self._tracked = cleanup.track(self.tmpdir)  # removed if the process is stopped
        self.warnings = warnings = []
        self.cam_ob = self.cam_data = None
        self.aov_of = {}
        self.basis_renders = None
        self.eevee_renders = None  # EeveeBasisRenders when an Eevee material mixes bases
        self.varying = None  # VaryingCapture when some Blackbody temperature is driven
        self.varying_result = None  # (direct colour, Y·lnT) after split(keep_varying=True)
        self.motion = None  # MotionCapture when some object moves (:mod:`.moving`)
        self.log_doppler_result = None  # (H, W, 2) moving objects' ln D_e·mask, mask (split)
        self.moving_result = None  # {basis temperature: the moving objects' part}, split()
        try:
            old_frame, old_sub = scene.frame_current, scene.frame_subframe
            changes.push(lambda: scene.frame_set(old_frame, subframe=old_sub))
            self.observer = observer_position(scene, frame)
            plan = self.plan = scene_analysis.analyse_scene(
                scene, view_layer=vl, default_temperature=default_temperature, engine=engine)
            warnings += list(plan.warnings)
            movers, lines = moving.moving_objects(scene, vl, frame)
            warnings += lines
            pixel_angle = view_pixel_angle(camera_bridge.camera_model(scene, scene.camera),
                                           beta) if movers else None
            default = self.default = plan.default_temperature
            if engine == "CYCLES":
                temps = list(plan.constant_temperatures) or [default]
            else:
                # Eevee separates first-hit emission per material and the World's background;
                # the remainder (bounced light, all light from lights) is the default basis.
                mixed = eevee_mixed(plan, warnings)
                temps = (set(plan.material_temperatures.values()) | {default}
                         | {t for split in mixed.values() for t in split}) - {VARYING}
                if plan.world_temperature is not None:
                    temps.add(plan.world_temperature)
                temps = sorted(temps)
                lamps = [e for e in plan.emitters if e.kind == "LIGHT" and e.has_temperature]
                if lamps:
                    names = ", ".join(f"{e.name!r} ({basis_name(e.temperature)})"
                                      for e in lamps[:5])
                    warnings.append(f"Eevee has no light groups: the light of {names}"
                                    f"{'...' if len(lamps) > 5 else ''} lands in the default "
                                    f"basis {basis_name(default)}")
            self.temps = temps
            self.pass_temps = list(temps)  # the light groups' (Cycles) order of the passes

            src_cam = scene.camera.data if scene.camera.type == "CAMERA" else None
            cam_data = self.cam_data = bpy.data.cameras.new(_CAMERA_NAME)
            cam_ob = self.cam_ob = bpy.data.objects.new(_CAMERA_NAME, cam_data)
            scene.collection.objects.link(cam_ob)
            if src_cam is not None:
                cam_data.clip_start, cam_data.clip_end = src_cam.clip_start, src_cam.clip_end
            cam_data.sensor_fit = "AUTO"
            changes.set(scene, "camera", cam_ob)
            for marker in scene.timeline_markers:
                if marker.camera is not None:
                    changes.set(marker, "camera", None)

            res_x, res_y = configure(self)
            scene_state.render_settings(
                changes, scene, engine, samples, res_x, res_y,
                os.path.join(self.tmpdir, "face.exr"),
                longest_path=len(os.path.join(self.tmpdir, "x" * NAME_MAX + ".exr")),
                persistent_data=USE_PERSISTENT_DATA)
            changes.set(vl, "use_pass_combined", True)
            if movers:  # before the basis split: its temporary parts copy the moved geometry
                self.motion = moving.MotionCapture(changes, scene, vl, movers, self.observer,
                                                   pixel_angle, warnings)

            if engine == "CYCLES":
                lg_pass, self.basis_renders = setup_lightgroups(changes, scene, vl, plan,
                                                                temps, default, warnings)
                self.names = ["Combined"] + [lg_pass[t] for t in temps]
                if plan.has_varying:
                    groups = {t: name[len("Combined_"):] for t, name in lg_pass.items()}
                    bins = separate_varying(changes, scene, vl, plan, groups, warnings)
                    self.varying = varying.VaryingCapture(changes, vl, plan, engine, warnings)
                    self.varying.bins = bins
                    # Their bounced light: the unbinned group, then one group per bin.
                    self.varying.group_passes = [lg_pass[VARYING]] + [
                        f"Combined_{name}" for name, _, _ in bins]
                    self.names += self.varying.group_passes
            else:
                self.aov_of = setup_aovs(changes, scene, vl, plan, temps, warnings, mixed)
                if mixed:
                    self.eevee_renders = EeveeBasisRenders(changes, mixed)
                self.names = ["Combined", "Emission", "Environment"] + list(self.aov_of.values())
                if plan.has_varying:
                    self.varying = varying.VaryingCapture(changes, vl, plan, engine, warnings)
                    self.names += self.varying.aov_names
        except BaseException:
            self.close()
            raise
        self.timings["setup"] = time.perf_counter() - t_start

    def set_resolution(self, res_x, res_y):
        """The next renders' resolution (the first one's is restored by :meth:`close`)."""
        r = self.scene.render
        r.resolution_x, r.resolution_y = int(res_x), int(res_y)

    def render_view(self, rotation, name):
        """Render the camera at the observer with world ``rotation``; returns the pass stack.

        ``name``: the temporary file's name (at most :data:`NAME_MAX` characters: see
        :func:`.scene_state.render_settings`).
        """
        if len(name) > NAME_MAX:
            raise ValueError(f"view name {name!r} is longer than {NAME_MAX} characters")
        path = os.path.join(self.tmpdir, f"{name}.exr")
        mat = mathutils.Matrix.Translation(self.observer) @ mathutils.Matrix(
            np.asarray(rotation).tolist()).to_4x4()
        self.cam_ob.matrix_world = mat
        renders = self.basis_renders
        count = 1 if renders is None else renders.count
        names = self.names + (renders.names if count > 1 else [])
        img = log_d = None
        for r in range(count):
            if count > 1:
                renders.apply(r)
            if r == 0 and self.motion is not None:
                part = self._render_passes(path, names + self.motion.aov_names)
                part, log_d = part[..., :-2], part[..., -2:].copy()
                static = self._render_static(path, part[..., :3 * self.rgb_passes],
                                             log_d[..., 1])
            else:
                part = self._render_passes(path, names)
            if img is None:
                img = part[..., :3 * len(self.names)].copy()
            if count > 1:
                renders.add(img, part, r, self.temps)
        if count > 1:
            renders.apply(None)
        if self.eevee_renders is not None:
            img = self._render_eevee_mixed(path, img)
        if self.varying is not None and self.engine == "CYCLES":
            img = self._render_varying_direct(path, img)
        if log_d is not None:  # the last channels, whatever the passes before them
            img = np.concatenate([img, static, log_d], axis=-1)
        return img

    @property
    def rgb_passes(self):
        """How many of :attr:`names` (first) are colour passes: all of Cycles' (Combined and
        the light groups), Eevee's Combined, Emission and Environment (its masks are values)."""
        return len(self.names) if self.engine == "CYCLES" else 3

    def _render_static(self, path, full, cover):
        """The view's colour passes without the moving objects seen directly: rendered again
        with them as holdouts, only inside the box around what they cover (``cover``, their
        coverage AOV; a border render, whose pixels equal the full render's sample for sample
        where no moving object is seen), the rest taken from ``full``."""
        static = full.copy()
        rows, cols = np.nonzero(cover > 1e-6)
        if not len(rows):
            return static
        h, w = cover.shape
        pad = MOTION_BORDER_PAD
        r0, r1 = max(0, rows.min() - pad), min(h, rows.max() + pad + 1)
        c0, c1 = max(0, cols.min() - pad), min(w, cols.max() + pad + 1)
        r = self.scene.render
        with scene_state.Changes() as changes:
            for ob in self.motion.holdout_objects():
                changes.set(ob, "is_holdout", True)
            changes.set(r, "use_border", True)
            changes.set(r, "use_crop_to_border", False)
            # Blender's border counts from the bottom-left, in fractions of the image
            for key, value in (("border_min_x", c0 / w), ("border_max_x", c1 / w),
                               ("border_min_y", (h - r1) / h), ("border_max_y", (h - r0) / h)):
                changes.set(r, key, value)
            part = self._render_passes(path, self.names[:self.rgb_passes], "motion_render")
        # the border's own edge pixels are trusted no more than the full render's
        inner = (slice(r0 + 1, r1 - 1), slice(c0 + 1, c1 - 1))
        static[inner] = part[inner]
        return static

    def _render_passes(self, path, names, extra_timing=None):
        """Render the view into ``path``, read its passes ``names`` (:func:`read_passes`) and
        remove the file; the render and read times are added to :attr:`timings` (the render
        time also to ``extra_timing``, when given)."""
        t0 = time.perf_counter()
        render_still(self.scene, self.vl, path)
        t1 = time.perf_counter()
        part = read_passes(path, self.vl, names)
        self.timings["render"] += t1 - t0
        if extra_timing is not None:
            self.timings[extra_timing] = self.timings.get(extra_timing, 0.0) + t1 - t0
        self.timings["read"] += time.perf_counter() - t1
        os.remove(path)
        return part

    def _render_eevee_mixed(self, path, img):
        """The extra renders of an Eevee view with materials mixing bases
        (:class:`EeveeBasisRenders`): the Emission pass becomes the other materials' emission
        and the mixed materials' emission per basis is appended to ``img``."""
        renders = self.eevee_renders
        extra = []
        try:
            for state in renders.states:
                renders.apply(state)
                extra.append(self._render_passes(path, ["Emission"], "mixed_render"))
        finally:
            renders.apply(None)
        off, parts = renders.emission(img[..., 3:6], extra)
        img[..., 3:6] = off
        return np.concatenate([img] + parts, axis=-1)

    def _render_varying_direct(self, path, img):
        """The extra render of a view with driven Blackbody temperatures (:mod:`.varying`):
        appends the varying emitters' light seen directly and its ``Y·lnT`` to ``img`` and
        adds that light to ``Combined``."""
        var = self.varying
        var.apply("direct")
        try:
            part = self._render_passes(path, var.group_passes + var.aov_names,
                                       "varying_render")
        finally:
            var.apply("bounce")
        n = len(var.group_passes)
        direct = sum(part[..., 3 * k:3 * k + 3] for k in range(n))
        weighted = var.weighted_log_t(direct, part[..., 3 * n:3 * n + 1],
                                      part[..., 3 * n + 1:3 * n + 2], self.luminance)
        img[..., 0:3] += direct
        return np.concatenate([img, direct, weighted], axis=-1)

    @property
    def luminance(self):
        """The working space's luminance weights."""
        return colorspaces.luminance_weights(compat.working_space())

    def split(self, stack, keep_varying=False):
        """``(combined, basis, residual)`` of a pass stack (rendered or resampled).

        With driven Blackbody temperatures (:mod:`.varying`) the bounced light of the varying
        emitters joins the basis channels (:func:`.varying.place_bounce`, which may add one to
        :attr:`temps`), and their light seen directly is :attr:`varying_result`
        ``(colour, Y·lnT)`` when ``keep_varying``, else it joins that basis too (a warning
        says so).  Call it once per session.
        """
        t0 = time.perf_counter()
        static = None
        if self.motion is not None:
            self.log_doppler_result = np.ascontiguousarray(stack[..., -2:], dtype=np.float32)
            n = 3 * self.rgb_passes
            full, static = stack[..., :n], stack[..., -2 - n:-2]
            stack = stack[..., :-2 - n]
        combined = stack[..., 0:3]
        temps = self.temps
        var = self.varying
        direct = weighted = None
        if self.engine == "CYCLES":
            parts = [stack[..., 3 + 3 * k:6 + 3 * k] for k in range(len(temps))]
            if var is None:
                basis, residual = close_light_groups(combined, parts, temps, self.default)
            else:
                o = 3 + 3 * len(temps)
                n = len(var.group_passes)
                bounce = [stack[..., o + 3 * k:o + 3 * k + 3] for k in range(n)]
                direct = stack[..., o + 3 * n:o + 3 * n + 3]
                w = self.luminance
                y_before = direct @ w
                basis, residual = close_light_groups(combined, parts + bounce + [direct],
                                                     list(temps) + [None] * (n + 1),
                                                     self.default)
                direct, bounce, basis = basis[-1], basis[len(temps):-1], basis[:len(temps)]
                ok = np.abs(y_before) > 1e-30
                lt = np.where(ok, stack[..., o + 3 * n + 3] / np.where(ok, y_before, 1.0), 0.0)
                weighted = ((direct @ w) * lt)[..., None].astype(np.float32)
        else:
            emission, environment = stack[..., 3:6], stack[..., 6:9]
            masks = {t: stack[..., 9 + k:10 + k] for k, t in enumerate(self.aov_of)}
            split_temps = list(temps) + ([VARYING] if var is not None else [])
            mixed = None
            if self.eevee_renders is not None:
                mt = self.eevee_renders.temps
                o = stack.shape[-1] - 3 * len(mt)
                mixed = {t: stack[..., o + 3 * k:o + 3 * k + 3] for k, t in enumerate(mt)}
            basis = split_eevee(combined, emission, environment, masks, split_temps,
                                self.default, self.plan.world_temperature, mixed)
            residual = 0.0  # the default basis is the remainder by definition
            if var is not None:
                direct, basis = basis[-1], basis[:-1]
                o = 9 + len(self.aov_of)
                weighted = var.weighted_log_t(direct, stack[..., o:o + 1],
                                              stack[..., o + 1:o + 2], self.luminance)
                bounce = []
        if var is not None:
            basis = self._place_varying(combined, basis, bounce, direct, weighted,
                                        keep_varying)
        if static is not None:
            basis = self._split_motion(full, static, basis)
        self.timings["split"] = time.perf_counter() - t0
        return combined, basis, residual

    def _split_motion(self, full, static, basis):
        """Each basis's light from the moving objects seen directly, out of ``basis`` into
        :attr:`moving_result` (``{temperature: part}``; the bases keep the rest).

        ``full`` and ``static`` are the views' colour passes with and without the moving
        objects seen directly (:meth:`_render_static`).  A basis takes the moving share of its
        own pass, channel by channel: its light group's in Cycles (Combined's for a basis the
        split added), in Eevee the Emission pass's for the emitters' bases, the Environment's
        for the World's; the default basis (Eevee's remainder) what the moving share of
        Combined leaves.
        """
        def share(k):
            f, s = full[..., 3 * k:3 * k + 3], static[..., 3 * k:3 * k + 3]
            ok = np.abs(f) > 1e-12
            return np.where(ok, np.clip((f - s) / np.where(ok, f, 1.0), 0.0, 1.0), 0.0)

        moving = {}
        temps = list(self.temps)
        if self.engine == "CYCLES":
            for j, t in enumerate(temps):
                k = 1 + self.pass_temps.index(t) if t in self.pass_temps else 0
                moving[t] = basis[j] * share(k)
        else:
            world = self.plan.world_temperature
            for j, t in enumerate(temps):
                if t != self.default:
                    moving[t] = basis[j] * share(2 if t == world else 1)
            if self.default in temps:
                j = temps.index(self.default)
                rest = full[..., 0:3] * share(0) - sum(moving.values(), np.zeros_like(basis[j]))
                moving[self.default] = np.clip(rest, np.minimum(basis[j], 0.0),
                                               np.maximum(basis[j], 0.0))
        out = []
        for j, t in enumerate(temps):
            out.append((basis[j] - moving[t]).astype(np.float32))
        peak = max(float(np.abs(b).max()) for b in basis) or 1.0
        self.moving_result = {t: m.astype(np.float32) for t, m in moving.items()
                              if float(np.abs(m).max()) > 1e-7 * peak}
        return out

    def _place_varying(self, combined, basis, bounce, direct, weighted, keep_varying):
        """Bounced light (the unbinned group, then the bins) to bases; the direct light kept
        (``keep_varying``) or added to the overall mean temperature's basis."""
        w = self.luminance
        var = self.varying
        t_eff, t_range = varying.bounce_temperature(direct, weighted, w, self.default)
        total_y = float(np.abs(combined @ w).max()) or 1.0
        ranges = [None] + [(lo, hi) for _, lo, hi in getattr(var, "bins", [])]
        placed = []
        temps = self.temps
        for light, rng in zip(bounce, ranges):
            t_b = t_eff if rng is None else varying.bin_temperature(direct, weighted, w, *rng)
            placed.append((t_b, rng, light))
            temps, basis = varying.place_bounce(temps, basis, light, t_b, total_y, w)
        if self.engine == "CYCLES":
            line = var.bounce_warning(placed, direct, weighted, w, t_range)
            if line:
                self.warnings.append(line)
        if keep_varying:
            self.varying_result = (direct.astype(np.float32), weighted.astype(np.float32))
        else:
            temps, basis = varying.place_bounce(temps, basis, direct, t_eff, total_y, w)
            if float(np.abs(direct @ w).max()) > 1e-7 * total_y:
                names = ", ".join(repr(n) for n in var.objects[:5])
                self.warnings.append(f"{names}: driven Blackbody temperature; this capture "
                                     f"keeps no per-pixel temperature: all of their light is "
                                     f"shifted as {basis_name(t_eff)}")
        # No more bases than the scene needs: a basis that only existed for want of any other
        # (the default, when every emitter is a varying one) goes when it holds nothing.
        keep = [k for k, b in enumerate(basis) if np.any(b)] or [0]
        if len(keep) < len(basis):
            temps, basis = [temps[k] for k in keep], [basis[k] for k in keep]
        self.temps = temps
        return [b.astype(np.float32) for b in basis]

    def close(self):
        """Undo every change, remove the temporary camera and files."""
        try:
            self.changes.restore()
        finally:
            if self.cam_ob is not None:
                bpy.data.objects.remove(self.cam_ob)
                self.cam_ob = None
            if self.cam_data is not None:
                bpy.data.cameras.remove(self.cam_data)
                self.cam_data = None
            shutil.rmtree(self.tmpdir, ignore_errors=True)
            cleanup.untrack(self._tracked)




class ObserverMoved(RuntimeError):
    """The camera moved between the faces of one :func:`capture_steps` capture."""


def capture_steps(scene, *, frame=None, face_size, margin=1, engine=None, samples=None,
                  default_temperature=DEFAULT_TEMPERATURE, view_layer=None):
    """The cube capture of :func:`capture_radiance_map`, one face per step (a generator).

    Every ``next()`` renders one cube face: the first five yield the number of faces done
    (1…5), the sixth ends the generator with the :class:`RadianceMap` as its return value
    (``StopIteration.value``), the same map :func:`capture_radiance_map` with
    ``method='cube'`` gives.  Each face runs in a
    :class:`CaptureSession` of its own, closed before the generator yields: between steps the
    scene is exactly the user's (its camera, frame and render settings), so an interface can
    run one step per timer tick and stay responsive, and dropping the generator (``close()``,
    or just forgetting it) leaves nothing behind.

    Raises
    ------
    ValueError
        Bad arguments (as :func:`capture_radiance_map`), raised by the first ``next()``.
    ObserverMoved
        The scene camera's position at ``frame`` changed between two faces.
    RuntimeError
        A render failed.
    """
    engine = check_arguments(scene, face_size, margin, engine, "cube", default_temperature,
                             samples)
    vl = scene_state.pick_view_layer(scene, view_layer)
    t_start = time.perf_counter()
    frame = int(scene.frame_current if frame is None else frame)
    n, m = int(face_size), int(margin)

    def configure(session):
        session.cam_data.type = "PERSP"
        session.cam_data.angle = 2.0 * math.atan((n + 2 * m) / n)
        return n + 2 * m, n + 2 * m

    faces, timings, observer = {}, None, None
    result = None
    for k, face in enumerate(sphere.CUBE_FACES):
        session = CaptureSession(scene, vl, engine, frame, samples, default_temperature,
                                 configure)
        try:
            if observer is None:
                observer = session.observer
                timings = dict(session.timings)
            elif tuple(session.observer) != tuple(observer):
                raise ObserverMoved(f"the camera moved during the capture of frame {frame}")
            else:
                timings["setup"] += session.timings["setup"]
            faces[face.name] = session.render_view(face.rotation_matrix(), face.name)
            for key in ("render", "read"):
                timings[key] += session.timings[key]
            if k == len(sphere.CUBE_FACES) - 1:
                t0 = time.perf_counter()
                stack = sphere.stitch_cube_to_equirect(faces, n, m)
                timings["stitch"] = time.perf_counter() - t0
                combined, basis, residual = session.split(stack, keep_varying=True)
                timings["split"] = session.timings["split"]
                result = (session.temps, session.default, session.warnings, session.plan,
                          session.varying_result, session.log_doppler_result,
                          session.moving_result)
        finally:
            session.close()
        if result is None:
            yield k + 1
    temps, default, warnings, plan, varying_result, log_doppler, moving_parts = result
    timings["total"] = time.perf_counter() - t_start
    return RadianceMap(temperatures=temps, basis=basis, combined=combined,
                       varying=varying_result, log_doppler=log_doppler, moving=moving_parts,
                       default_temperature=default, observer=observer, face_size=n,
                       frame=frame, engine=engine, method="cube", residual=residual,
                       info=dict(timings=timings, warnings=warnings, plan=plan,
                                 samples=effective_samples(scene, engine, samples), margin=m))
