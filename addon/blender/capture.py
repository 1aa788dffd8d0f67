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

How the basis channels are made
-------------------------------
**Cycles** (exact, bounces included): one light group per basis temperature
(``starbow_T5900``...) holding the objects, lights and the world of that basis
(:mod:`.scene_analysis`), plus one for everything else.  Light groups sum to the noisy combined
pass exactly (measured: max |Σ − combined| = 5e-7 at values ≈ 9); with denoising on the denoised
``Combined`` differs from that sum, and the difference is given to the bases in proportion to
their share of each pixel (luminance-weighted), so ``Σ c_j = combined`` always holds.  The
relative size of what had to be redistributed is :attr:`RadianceMap.residual`.

**Eevee** (Blender 5.0 Eevee has no light-group passes: ``view_layer.lightgroups`` is ignored):
first-hit emission only.  Every emitting material gets a temporary AOV Output writing 1.0 into
the value AOV ``starbow_T<K>`` of its basis; the Emission pass is split between bases in
proportion to these masks (exact wherever one emitting material covers the pixel, since both are
filtered alike), a blackbody World's Environment pass goes to its basis, and the **default basis
is the remainder** ``combined − Σ others``.  What is lost: light that *bounced* (emitters and
lights illuminating other surfaces, reflections of emitters), light from lights (Eevee lights
are never seen directly) and volume emission all land in the default basis, so their Doppler
colour is computed as the default temperature's.  An Eevee map therefore has a channel per
emitting material's temperature, the World's, and the default; a temperature only lights have
gets none (a warning names those lights).

Everything the capture changes is restored in a ``finally`` block (camera, frame, resolution,
render and image settings, passes, light groups, AOVs, lightgroup assignments, temporary nodes);
the temporary camera and files are removed.

:func:`cached_capture` keeps captured maps next to the .blend and reuses them when nothing they
depend on has changed.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import time

import bpy
import mathutils
import numpy as np

from ..core import exr, sphere
from ..core.radiance_map import FORMAT_VERSION, STARBOW_VERSION, RadianceMap
from . import scene_analysis
from .scene_analysis import DEFAULT_TEMPERATURE, basis_name

__all__ = [
    "capture_radiance_map",
    "cached_capture",
    "cache_dir_for",
    "capture_key",
    "scene_state_fingerprint",
    "PANORAMA_ROTATION",
    "ENGINES",
]

#: Engines a capture can use.
ENGINES = ("CYCLES", "BLENDER_EEVEE")
METHODS = ("cube", "equirect")

#: World rotation of a Cycles equirectangular camera whose image is exactly a Starbow map
#: (the ``+X`` cube face's rotation: camera X, Y, Z = world −Y, +Z, −X).
PANORAMA_ROTATION = sphere.CUBE_FACES[0].rotation_matrix()

#: Cycles keeps its scene data (BVH, world importance map) between the face renders.  Only the
#: benchmark turns this off, to measure it.
USE_PERSISTENT_DATA = True

_PREFIX = "starbow_"
_CAMERA_NAME = "Starbow capture"


# --------------------------------------------------------------------------------------------
# Restoring what we change
# --------------------------------------------------------------------------------------------

class _Changes:
    """A stack of undo actions, run in reverse order by :meth:`restore`."""

    def __init__(self):
        self._undo = []

    def set(self, obj, attr, value):
        old = getattr(obj, attr)
        if old == value:
            return
        setattr(obj, attr, value)
        self._undo.append(lambda: setattr(obj, attr, old))

    def push(self, fn):
        self._undo.append(fn)

    def restore(self):
        errors = []
        while self._undo:
            fn = self._undo.pop()
            try:
                fn()
            except Exception as exc:  # keep restoring the rest
                errors.append(exc)
        if errors:
            raise RuntimeError(f"Starbow could not restore {len(errors)} scene setting(s): "
                               f"{errors[0]}")


def _save_image_settings(changes, settings):
    keep = {k: getattr(settings, k) for k in
            ("media_type", "file_format", "color_depth", "exr_codec", "color_mode")}

    def restore():
        for k in ("media_type", "file_format", "color_depth", "exr_codec", "color_mode"):
            try:
                setattr(settings, k, keep[k])
            except (TypeError, ValueError, AttributeError):
                pass

    changes.push(restore)
    settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format = "OPEN_EXR_MULTILAYER"
    settings.color_depth = "32"
    settings.exr_codec = "ZIP"
    settings.color_mode = "RGBA"


# --------------------------------------------------------------------------------------------
# Checks
# --------------------------------------------------------------------------------------------

def _check_arguments(scene, face_size, margin, engine, method, default_temperature, samples):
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


def _pick_view_layer(scene, view_layer):
    if isinstance(view_layer, str):
        vl = scene.view_layers.get(view_layer)
        if vl is None:
            raise ValueError(f"scene {scene.name!r} has no view layer {view_layer!r}")
        return vl
    if view_layer is not None:
        return view_layer
    ctx = getattr(bpy.context, "view_layer", None)
    if bpy.context.scene == scene and ctx is not None:
        return ctx
    return next((vl for vl in scene.view_layers if vl.use), scene.view_layers[0])


def _effective_samples(scene, engine, samples):
    if samples is not None:
        return int(samples)
    return int(scene.cycles.samples if engine == "CYCLES" else scene.eevee.taa_render_samples)


# --------------------------------------------------------------------------------------------
# The capture
# --------------------------------------------------------------------------------------------

def _observer_position(scene, frame):
    scene.frame_set(int(frame))
    return tuple(scene.camera.matrix_world.translation)


def _unique(names, wanted):
    name, k = wanted, 1
    while name in names:
        k += 1
        name = f"{wanted}_{k}"
    return name


def _setup_lightgroups(changes, scene, vl, plan, temps, default, warnings):
    """Cycles: one light group per basis (+ one for the rest); returns {T: pass name}."""
    existing = {lg.name for lg in vl.lightgroups}
    groups = {}
    for t in list(temps) + ([default] if default not in temps else []):
        name = _PREFIX + basis_name(t)
        if name not in existing:
            lg = vl.lightgroups.add(name=name)
            name = lg.name
            changes.push(lambda vl=vl, name=name: vl.lightgroups.remove(vl.lightgroups[name]))
        groups[t] = name
    skipped = []
    for ob in bpy.data.objects:
        t = plan.object_temperature(ob.name)
        group = groups[t if t is not None else default]
        if ob.library is not None or not ob.is_editable:
            if t is not None:
                skipped.append(ob.name)
            continue
        changes.set(ob, "lightgroup", group)
    if scene.world is not None:
        t = plan.world_temperature
        if scene.world.library is None:
            changes.set(scene.world, "lightgroup", groups[t if t is not None else default])
        elif t is not None:
            skipped.append(scene.world.name)
    if skipped:
        warnings.append(f"linked data cannot join a light group: {', '.join(skipped[:5])}"
                        f"{'...' if len(skipped) > 5 else ''}; its light is shared out "
                        "among the bases as part of the residual")
    return {t: f"Combined_{name}" for t, name in groups.items()}


def _setup_aovs(changes, scene, vl, plan, temps, warnings):
    """Eevee: emission masks per basis (value AOVs written by every emitting material)."""
    existing = {a.name for a in vl.aovs}
    aov_of = {}
    for t in sorted(set(plan.material_temperatures.values())):
        name = _unique(existing, _PREFIX + basis_name(t))
        existing.add(name)
        aov = vl.aovs.add()
        aov.name = name
        aov.type = "VALUE"
        name = aov.name
        # Look the AOV up again when removing it: adding AOVs may move the earlier ones.
        changes.push(lambda vl=vl, name=name: vl.aovs.remove(
            next(a for a in vl.aovs if a.name == name)))
        aov_of[t] = name
    skipped = []
    for mat_name, t in plan.material_temperatures.items():
        mat = bpy.data.materials.get(mat_name)
        if mat is None or mat.node_tree is None:
            continue
        if mat.library is not None:
            skipped.append(mat_name)
            continue
        tree = mat.node_tree
        node = tree.nodes.new("ShaderNodeOutputAOV")
        node.name = node.label = _PREFIX + "mask"
        node.aov_name = aov_of[t]
        node.inputs["Value"].default_value = 1.0
        changes.push(lambda tree=tree, node=node: tree.nodes.remove(node))
    if skipped:
        warnings.append(f"linked materials cannot be tagged for Eevee: {', '.join(skipped[:5])}; "
                        "their emission goes to the default basis")
    changes.set(vl, "use_pass_emit", True)
    changes.set(vl, "use_pass_environment", True)
    return aov_of


def _render_settings(changes, scene, engine, samples, res_x, res_y, path):
    r = scene.render
    changes.set(r, "engine", engine)
    changes.set(r, "resolution_x", res_x)
    changes.set(r, "resolution_y", res_y)
    changes.set(r, "resolution_percentage", 100)
    changes.set(r, "pixel_aspect_x", 1.0)
    changes.set(r, "pixel_aspect_y", 1.0)
    for attr in ("use_border", "film_transparent", "use_motion_blur", "use_compositing",
                 "use_sequencer", "use_multiview", "use_freestyle", "use_stamp",
                 "use_placeholder"):
        changes.set(r, attr, False)
    changes.set(r, "use_overwrite", True)
    changes.set(r, "use_file_extension", True)
    changes.set(r, "filepath", path)
    # RenderSettings.filepath is a fixed-size char array saved whole in the .blend: restoring a
    # shorter path leaves the rest of ours (a random temp name) after its NUL, which would make
    # every capture change the saved state.  Overwrite it with a constant first.
    longest = max(len(os.path.join(os.path.dirname(path), f"{name}.exr"))
                  for name in ["equirect"] + [f.name for f in sphere.CUBE_FACES])
    changes.push(lambda: setattr(r, "filepath", "-" * longest))
    _save_image_settings(changes, r.image_settings)
    if engine == "CYCLES":
        changes.set(r, "use_persistent_data", USE_PERSISTENT_DATA)
        if samples is not None:
            changes.set(scene.cycles, "samples", int(samples))
            changes.set(scene.cycles, "use_layer_samples", "IGNORE")
    elif samples is not None:
        changes.set(scene.eevee, "taa_render_samples", int(samples))


def _render(scene, vl, path):
    scene.render.filepath = path
    result = bpy.ops.render.render(write_still=True, scene=scene.name, layer=vl.name)
    if "FINISHED" not in result or not os.path.isfile(path):
        raise RuntimeError(f"Starbow: rendering {os.path.basename(path)} failed ({result})")


def _read_passes(path, vl, names):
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


def _luminance_share(parts):
    """Per-pixel weights (..., K) that sum to 1 where any part is non-zero."""
    w = np.stack([np.abs(p).mean(axis=-1) for p in parts], axis=-1)
    total = w.sum(axis=-1, keepdims=True)
    ok = total[..., 0] > 0
    w = np.where(ok[..., None], w / np.where(total > 0, total, 1.0), 0.0)
    return w, ok


def _close_cycles(combined, parts, temps, default):
    """Make the light-group parts add up to combined; returns (parts, relative residual)."""
    r = combined - sum(parts, np.zeros_like(combined))
    scale = float(np.abs(combined).max()) or 1.0
    residual = float(np.abs(r).max()) / scale
    w, ok = _luminance_share(parts)
    parts = [p + r * w[..., k:k + 1] for k, p in enumerate(parts)]
    if not ok.all():
        if default in temps:
            fb = temps.index(default)
        else:
            fb = int(np.argmax([float(np.abs(p).sum()) for p in parts]))
        parts[fb] = parts[fb] + np.where(ok[..., None], 0.0, r)
    return [p.astype(np.float32) for p in parts], residual


def _split_eevee(combined, emission, environment, masks, temps, default, world_t):
    """First-hit emission per basis from the mask AOVs; default basis = the remainder."""
    parts = {t: np.zeros_like(combined) for t in temps}
    if masks:
        ts = list(masks)
        m = np.stack([np.clip(masks[t][..., 0], 0.0, None) for t in ts], axis=-1)
        total = m.sum(axis=-1, keepdims=True)
        share = np.where(total > 1e-6, m / np.where(total > 1e-6, total, 1.0), 0.0)
        for k, t in enumerate(ts):
            if t != default:
                parts[t] += emission * share[..., k:k + 1]
    if world_t is not None and world_t != default:
        parts[world_t] += environment
    others = sum((parts[t] for t in temps if t != default), np.zeros_like(combined))
    parts[default] = combined - others
    return [parts[t].astype(np.float32) for t in temps]


def capture_radiance_map(scene, *, frame=None, face_size, margin=1, engine=None, samples=None,
                         method="cube", default_temperature=DEFAULT_TEMPERATURE,
                         view_layer=None, progress=None):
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

    Returns
    -------
    RadianceMap
        ``info`` holds ``'timings'`` (seconds: setup, render, read, stitch, split, total),
        ``'warnings'``, ``'plan'`` (the :class:`.BasisPlan`) and ``'samples'``.

    Raises
    ------
    ValueError
        Bad arguments; no camera; equirect without Cycles; an engine other than Cycles/Eevee.
    RuntimeError
        A render failed.
    """
    engine = _check_arguments(scene, face_size, margin, engine, method, default_temperature,
                              samples)
    vl = _pick_view_layer(scene, view_layer)
    t_start = time.perf_counter()
    frame = int(scene.frame_current if frame is None else frame)
    n = int(face_size)
    m = int(margin) if method == "cube" else 0

    def configure(cam_data):
        if method == "cube":
            cam_data.type = "PERSP"
            cam_data.angle = 2.0 * math.atan((n + 2 * m) / n)
            return n + 2 * m, n + 2 * m
        cam_data.type = "PANO"
        cam_data.panorama_type = "EQUIRECTANGULAR"
        cam_data.latitude_min, cam_data.latitude_max = -math.pi / 2, math.pi / 2
        cam_data.longitude_min, cam_data.longitude_max = -math.pi, math.pi
        return 4 * n, 2 * n

    session = _Session(scene, vl, engine, frame, samples, default_temperature, configure,
                       t_start)
    timings = session.timings
    try:
        if method == "cube":
            faces = {}
            for k, face in enumerate(sphere.CUBE_FACES):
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
        combined, basis, residual = session.split(stack)
    finally:
        session.close()
    timings["total"] = time.perf_counter() - t_start
    return RadianceMap(temperatures=session.temps, basis=basis, combined=combined,
                       default_temperature=session.default, observer=session.observer,
                       face_size=n, frame=frame, engine=engine, method=method,
                       residual=residual,
                       info=dict(timings=timings, warnings=session.warnings, plan=session.plan,
                                 samples=_effective_samples(scene, engine, samples),
                                 margin=m))


class _Session:
    """One capture set-up: a temporary camera at the observer, render settings, passes.

    Made by :func:`capture_radiance_map` and the adaptive capture (:mod:`.adaptive`): after
    ``configure(cam_data)`` (which sets the camera's projection and returns the first render
    resolution) every change is recorded, and :meth:`close` undoes them all and removes the
    camera and the temporary files.  :meth:`render_view` renders one view into a
    ``(H, W, C)`` stack of :attr:`names` passes, :meth:`split` makes the basis channels of a
    (resampled) stack.
    """

    def __init__(self, scene, vl, engine, frame, samples, default_temperature, configure,
                 t_start=None):
        t_start = time.perf_counter() if t_start is None else t_start
        self.scene, self.vl, self.engine, self.frame = scene, vl, engine, int(frame)
        self.timings = dict(setup=0.0, render=0.0, read=0.0, stitch=0.0, split=0.0)
        self.changes = changes = _Changes()
        self.tmpdir = tempfile.mkdtemp(prefix="starbow_capture_")
        self.warnings = warnings = []
        self.cam_ob = self.cam_data = None
        self.aov_of = {}
        try:
            old_frame, old_sub = scene.frame_current, scene.frame_subframe
            changes.push(lambda: scene.frame_set(old_frame, subframe=old_sub))
            self.observer = _observer_position(scene, frame)
            plan = self.plan = scene_analysis.analyse_scene(
                scene, view_layer=vl, default_temperature=default_temperature, engine=engine)
            warnings += list(plan.warnings)
            default = self.default = plan.default_temperature
            if engine == "CYCLES":
                temps = list(plan.temperatures) or [default]
            else:
                # Eevee separates first-hit emission per material and the World's background;
                # the remainder (bounced light, all light from lights) is the default basis.
                temps = set(plan.material_temperatures.values()) | {default}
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

            res_x, res_y = configure(cam_data)
            _render_settings(changes, scene, engine, samples, res_x, res_y,
                             os.path.join(self.tmpdir, "face.exr"))
            changes.set(vl, "use_pass_combined", True)

            if engine == "CYCLES":
                lg_pass = _setup_lightgroups(changes, scene, vl, plan, temps, default, warnings)
                self.names = ["Combined"] + [lg_pass[t] for t in temps]
            else:
                self.aov_of = _setup_aovs(changes, scene, vl, plan, temps, warnings)
                self.names = ["Combined", "Emission", "Environment"] + list(self.aov_of.values())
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

        ``name``: the temporary file's name (at most 8 characters: see
        :func:`_render_settings`).
        """
        path = os.path.join(self.tmpdir, f"{name}.exr")
        mat = mathutils.Matrix.Translation(self.observer) @ mathutils.Matrix(
            np.asarray(rotation).tolist()).to_4x4()
        self.cam_ob.matrix_world = mat
        t0 = time.perf_counter()
        _render(self.scene, self.vl, path)
        t1 = time.perf_counter()
        img = _read_passes(path, self.vl, self.names)
        t2 = time.perf_counter()
        self.timings["render"] += t1 - t0
        self.timings["read"] += t2 - t1
        os.remove(path)
        return img

    def split(self, stack):
        """``(combined, basis, residual)`` of a pass stack (rendered or resampled)."""
        t0 = time.perf_counter()
        combined = stack[..., 0:3]
        temps = self.temps
        if self.engine == "CYCLES":
            parts = [stack[..., 3 + 3 * k:6 + 3 * k] for k in range(len(temps))]
            basis, residual = _close_cycles(combined, parts, temps, self.default)
        else:
            emission, environment = stack[..., 3:6], stack[..., 6:9]
            masks = {t: stack[..., 9 + k:10 + k] for k, t in enumerate(self.aov_of)}
            basis = _split_eevee(combined, emission, environment, masks, temps, self.default,
                                 self.plan.world_temperature)
            residual = 0.0  # the default basis is the remainder by definition
        self.timings["split"] = time.perf_counter() - t0
        return combined, basis, residual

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


# --------------------------------------------------------------------------------------------
# Cache
# --------------------------------------------------------------------------------------------

_FILE_HASHES = {}


def _sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _file_sha256(path):
    """SHA-256 of a file, remembered while its size and modification time stay the same."""
    st = os.stat(path)
    memo = (path, st.st_size, st.st_mtime_ns)
    if memo not in _FILE_HASHES:
        _FILE_HASHES[memo] = _sha256(path)
    return _FILE_HASHES[memo]


#: Set by the command line after it opens a .blend that nothing but Starbow will touch (render,
#: bake, farm workers): the bpy module reports every file as modified, but there the scene's
#: content is the file's, so its hash keys the cache across sessions.
FILE_BACKED = [None]


def scene_state_fingerprint():
    """A hash of the open file's state.

    * A saved, unmodified file (``bpy.data.is_saved and not bpy.data.is_dirty``, or the file the
      command line opened, :data:`FILE_BACKED`): ``'file:'`` + the SHA-256 of the .blend on
      disk; valid across sessions.
    * Otherwise ``'session:'`` + the SHA-256 of a copy of the current state saved to a
      temporary file.  Blender writes a few uninitialised bytes, so the same state gives the same
      hash only within one Blender session; any change gives another hash.  (In the ``bpy``
      module and in background mode ``is_dirty`` is always True, so this is the usual case
      there.)

    ``None`` when no snapshot can be saved (then :func:`cached_capture` does not cache).
    """
    path = bpy.data.filepath
    if path and bpy.data.is_saved and os.path.isfile(path) and (
            not bpy.data.is_dirty or os.path.abspath(path) == FILE_BACKED[0]):
        return "file:" + _file_sha256(path)
    with tempfile.TemporaryDirectory(prefix="starbow_state_") as d:
        snap = os.path.join(d, "state.blend")
        saved = _neutralise_look_settings()
        try:
            bpy.ops.wm.save_as_mainfile(filepath=snap, copy=True, compress=False,
                                        relative_remap=False, check_existing=False)
        except RuntimeError:
            return None  # e.g. called where saving is not allowed: no caching
        finally:
            for settings, name, value in saved:
                setattr(settings, name, value)
        if not os.path.isfile(snap):
            return None
        return "session:" + _sha256(snap)


#: Camera settings that change how a map is looked at, not what it holds: a new β, exposure or
#: effect must reuse the cached map, so they are reset while the state is fingerprinted.
LOOK_SETTINGS = ("velocity_mode", "velocity", "speed", "light_speed", "motion_velocity",
                 "effects", "exposure", "method", "capture", "interpolation", "show_overlay")


def _neutralise_look_settings():
    saved = []
    for ob in bpy.data.objects:
        settings = getattr(ob, "starbow", None)
        if settings is None:
            continue
        for name in LOOK_SETTINGS:
            if not hasattr(settings, name):
                continue
            value = getattr(settings, name)
            saved.append((settings, name, tuple(value) if hasattr(value, "__len__")
                          and not isinstance(value, str) else value))
            settings.property_unset(name)
    return saved


def _external_files():
    """(path, size, mtime) of the files the scene reads from disk (images, libraries, ...)."""
    out = []
    for coll in (bpy.data.images, bpy.data.libraries, bpy.data.volumes, bpy.data.cache_files,
                 bpy.data.movieclips):
        for idb in coll:
            fp = getattr(idb, "filepath", "")
            if not fp or getattr(idb, "packed_file", None) is not None:
                continue
            lib = getattr(idb, "library", None)
            p = bpy.path.abspath(fp, library=lib)
            try:
                st = os.stat(p)
                out.append([p, st.st_size, st.st_mtime_ns])
            except OSError:
                out.append([p, None, None])
    return sorted(out, key=lambda e: e[0])


def capture_key(scene, *, frame, face_size, margin, engine, samples, method,
                default_temperature, view_layer=None, state=None, extra=None):
    """The cache key (hex SHA-256) of a capture, and the JSON it hashes.

    It covers the scene state (:func:`scene_state_fingerprint`), the files the scene reads, the
    frame, the observer's position, the basis plan's temperatures, face size, margin, engine,
    sample count, method, default temperature, Starbow's version and map format, and Blender's
    version, and ``extra`` (JSON-able: whatever else a capture depends on, e.g. the adaptive
    capture's plan).  ``(None, None)`` when the state cannot be fingerprinted.
    """
    engine = _check_arguments(scene, face_size, margin, engine, method, default_temperature,
                              samples)
    vl = _pick_view_layer(scene, view_layer)
    old_frame, old_sub = scene.frame_current, scene.frame_subframe
    try:
        observer = _observer_position(scene, frame)
        plan = scene_analysis.analyse_scene(scene, view_layer=vl,
                                            default_temperature=default_temperature,
                                            engine=engine)
    finally:
        scene.frame_set(old_frame, subframe=old_sub)
    # The state is read after the frame round trip, which may itself touch runtime data once.
    state = scene_state_fingerprint() if state is None else state
    if state is None:
        return None, None
    desc = {
        "state": state,
        "external": _external_files(),
        "scene": scene.name,
        "view_layer": vl.name,
        "frame": int(frame),
        "observer": [round(x, 9) for x in observer],
        "face_size": int(face_size),
        "margin": int(margin) if method == "cube" else 0,
        "engine": engine,
        "samples": _effective_samples(scene, engine, samples),
        "device": scene.cycles.device if engine == "CYCLES" else "",
        "method": method,
        "temperatures": list(plan.temperatures),
        "default_temperature": plan.default_temperature,
        "starbow": STARBOW_VERSION,
        "format": FORMAT_VERSION,
        "blender": bpy.app.version_string,
    }
    if extra is not None:
        desc["extra"] = extra
    text = json.dumps(desc, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest(), text


def cache_dir_for(scene=None):
    """``//starbow_cache/<blend name>/`` next to a saved .blend, else a folder in the temp dir."""
    path = bpy.data.filepath
    if path:
        stem = os.path.splitext(os.path.basename(path))[0]
        return os.path.join(os.path.dirname(os.path.abspath(path)), "starbow_cache", stem)
    return os.path.join(tempfile.gettempdir(), "starbow_cache", "untitled")


def _entry_name(frame, key):
    return f"frame_{int(frame):05d}_{key[:24]}.exr"


#: Cached maps kept per frame (the most recently used ones).
CACHE_ENTRIES_PER_FRAME = 4


def _prune(folder, frame, keep):
    """Keep the newest ``CACHE_ENTRIES_PER_FRAME`` entries of ``frame`` (always ``keep``)."""
    prefix = f"frame_{int(frame):05d}_"
    entries = []
    for name in os.listdir(folder):
        if name.startswith(prefix) and name.endswith(".exr") and name not in keep:
            try:
                entries.append((os.path.getmtime(os.path.join(folder, name)), name))
            except OSError:
                pass
    entries.sort(reverse=True)
    for _, name in entries[max(0, CACHE_ENTRIES_PER_FRAME - len(keep)):]:
        try:
            os.remove(os.path.join(folder, name))
        except OSError:
            pass


#: Cache files filed by :func:`remember_state` under another state's key (this session only).
_ALIASES = {}


def cached_capture(scene, *, frame=None, face_size, margin=1, engine=None, samples=None,
                   method="cube", default_temperature=DEFAULT_TEMPERATURE, view_layer=None,
                   cache_dir=None, progress=None):
    """:func:`capture_radiance_map`, reusing a map cached on disk when nothing changed.

    Maps are kept per frame in ``cache_dir`` (default :func:`cache_dir_for`), one file per
    frame and key (``frame_00012_<key>.exr``, the full key in the attribute
    ``starbow/extra/cache_key``), the :data:`CACHE_ENTRIES_PER_FRAME` most recently used ones
    per frame.  Writes are atomic (temporary name, then :func:`os.replace`).  A saved,
    unmodified .blend is keyed by its file's hash and reused across sessions; a modified or
    unsaved one by a snapshot of its state, reused within the session only
    (:func:`scene_state_fingerprint`).

    Returns
    -------
    RadianceMap
        ``info['cache']``: ``{'hit': bool, 'path': str, 'key': str}``.
    """
    frame = int(scene.frame_current if frame is None else frame)
    args = dict(frame=frame, face_size=face_size, margin=margin, engine=engine,
                samples=samples, method=method, default_temperature=default_temperature,
                view_layer=view_layer)
    return _cached(scene, args, cache_dir,
                   lambda: capture_radiance_map(scene, progress=progress, **args))


def _cached(scene, args, cache_dir, make, valid=None):
    """The cache of :func:`cached_capture`: ``make()`` unless a map keyed by
    :func:`capture_key` of ``args`` is on disk (and passes ``valid(rmap)``)."""
    frame = args["frame"]
    key, _ = capture_key(scene, **args)
    if key is None:  # the state cannot be fingerprinted: no caching
        rmap = make()
        rmap.info["cache"] = {"hit": False, "path": None, "key": None}
        return rmap
    folder = cache_dir or cache_dir_for(scene)
    path = os.path.join(folder, _entry_name(frame, key))
    if os.path.isfile(path):
        try:
            rmap = RadianceMap.load(path)
        except ValueError:
            rmap = None
        stored = rmap.info["attributes"].get("starbow/extra/cache_key") if rmap else None
        if rmap is not None and (stored == key or _ALIASES.get(path) == key) \
                and (valid is None or valid(rmap)):
            try:
                os.utime(path)  # most recently used
            except OSError:
                pass
            rmap.info["cache"] = {"hit": True, "path": path, "key": key, "args": args,
                                  "folder": folder}
            return rmap
    rmap = make()
    os.makedirs(folder, exist_ok=True)
    rmap.save(path, attributes={"starbow/extra/cache_key": key})
    keep = {os.path.basename(path)}
    # The capture itself may leave traces in the saved state (Blender creates its
    # 'Render Result' image on the first render): file the map under the state after it too.
    key_after, _ = capture_key(scene, **args)
    if key_after is not None and key_after != key:
        after = os.path.join(folder, _entry_name(frame, key_after))
        rmap.save(after, attributes={"starbow/extra/cache_key": key_after})
        keep.add(os.path.basename(after))
    _prune(folder, frame, keep)
    rmap.info["cache"] = {"hit": False, "path": path, "key": key, "args": args,
                          "folder": folder}
    return rmap


def remember_state(scene, rmap):
    """File a cached map under the scene's current state too (a hard link or copy, no re-encode).

    Rendering a frame can leave traces in an unsaved file's state (Blender creates its
    'Render Result' image on the first render); calling this after the frame lets the next
    frame with the same capture settings hit the cache.
    """
    info = rmap.info.get("cache") or {}
    if not info.get("path") or not os.path.isfile(info["path"]):
        return
    key, _ = capture_key(scene, **info["args"])
    if key is None or key == info["key"]:
        return
    dest = os.path.join(info["folder"], _entry_name(info["args"]["frame"], key))
    if os.path.exists(dest):
        return
    try:
        tmp = dest + ".tmp"
        shutil.copyfile(info["path"], tmp)
        os.replace(tmp, dest)
    except OSError:
        return  # a cache is an optimisation: never fail a frame over it
    # The copy carries the old key in its header: record the new one beside it.
    rmap.info["cache"]["aliases"] = rmap.info["cache"].get("aliases", []) + [dest]
    _ALIASES[dest] = key

