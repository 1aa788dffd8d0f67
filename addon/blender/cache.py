# SPDX-License-Identifier: GPL-3.0-or-later
"""The disk cache of radiance maps: keys, files, reuse.

A map is a function of the scene's state, the frame, the observer's position and the capture's
settings; :func:`capture_key` hashes all of them, and :func:`cached` stores maps under that key
next to the .blend (``//starbow_cache/<blend name>/frame_00012_<key>.exr``) and reuses them
while nothing they depend on has changed.  :func:`cached_capture` is the full capture through
the cache; the adaptive capture (:mod:`.adaptive`) goes through :func:`cached` with its plan in
the key.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
import time

import bpy

from ..core import blend_digest, cleanup
from ..core.errors import StarbowError, first_line, os_reason
from ..core.files import atomic_write, map_file_name, map_file_prefix
from ..core.moving import view_pixel_angle
from ..core.radiance_map import FORMAT_VERSION, STARBOW_VERSION, RadianceMap
from ..core.settings import check_writable_folder
from . import camera_bridge, capture, compat, moving, quiet, scene_analysis, scene_state
from .scene_analysis import DEFAULT_TEMPERATURE

__all__ = ["cached_capture", "cached", "capture_key", "scene_is_static", "cache_dir_for",
           "remember_state",
           "scene_state_fingerprint", "mark_file_backed", "LOOK_SETTINGS",
           "CACHE_ENTRIES_PER_FRAME"]

_FILE_HASHES = {}


def _sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: How long after its last change a file may change again without a new size or time: file
#: systems keep times to 2 s (FAT), 1 s (HFS+, ext3; zip and tar archives) or a clock tick.
_TIMESTAMP_SLACK_NS = 2 * 10**9


def _file_sha256(path):
    """SHA-256 of a file, remembered while its size, times and inode stay the same.

    A hash taken within :data:`_TIMESTAMP_SLACK_NS` of the file's last change is not
    remembered: a rewrite in the same timestamp tick keeps size and times (the next call hashes
    the file again).
    """
    st = os.stat(path)
    memo = (path, st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino)
    digest = _FILE_HASHES.get(memo)
    if digest is None:
        digest = _sha256(path)
        if time.time_ns() - max(st.st_mtime_ns, st.st_ctime_ns) > _TIMESTAMP_SLACK_NS:
            _FILE_HASHES[memo] = digest
    return digest


_STATE = {"file_backed": None}


def mark_file_backed(path):
    """Key the cache of the open file by its content hash, although bpy calls it modified.

    Called by the command line and the farm's workers after they open a .blend that nothing
    but Starbow touches: the ``bpy`` module reports every file as modified, but there the
    scene's content is the file's, so its hash keys the cache across sessions.  ``None``
    forgets it.
    """
    _STATE["file_backed"] = os.path.abspath(path) if path else None


def scene_state_fingerprint():
    """A hash of the open file's state.

    * A saved, unmodified file (:func:`.compat.file_matches_disk`, or the file the command line
      opened, :func:`mark_file_backed`): ``'file:'`` + the SHA-256 of the .blend on
      disk; valid across sessions.
    * Otherwise ``'session:'`` + the SHA-256 of a copy of the current state saved to a
      temporary file (:func:`..core.blend_digest.content_digest`: not the bytes Blender leaves
      to chance, the pointer identifiers and uninitialised bytes, so the same state gives the
      same hash whatever ran before).  Element order in new meshes can differ between Blender
      sessions, so the same scene built anew may hash differently in another session; any
      change gives another hash.  (In the
      ``bpy`` module and in background mode ``is_dirty`` means nothing: always True in 5.0,
      always False in 5.2 and 5.3; so this is the usual case there.)

    ``None`` when no snapshot can be saved (then :func:`cached_capture` does not cache).
    """
    path = bpy.data.filepath
    if path and bpy.data.is_saved and os.path.isfile(path) and (
            compat.file_matches_disk() or os.path.abspath(path) == _STATE["file_backed"]):
        return "file:" + _file_sha256(path)
    with cleanup.temporary_folder(prefix="starbow_state_") as d:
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
        return "session:" + blend_digest.content_digest(snap)


#: Camera settings that change how a map is looked at, not what it holds: a new β, exposure or
#: effect must reuse the cached map, so they are reset while the state is fingerprinted.
LOOK_SETTINGS = ("velocity_mode", "velocity", "speed", "light_speed", "motion_velocity",
                 "effects", "exposure", "method", "capture", "interpolation", "show_overlay",
                 "rgb_model")


def _neutralise_look_settings():
    saved = []
    for ob in bpy.data.objects:
        settings = getattr(ob, "starbow", None)
        if settings is None:
            continue
        for name in LOOK_SETTINGS:
            if not hasattr(settings, name):
                continue
            if not settings.is_property_set(name):
                continue  # already its default: left alone, so the state after is the state before
            value = getattr(settings, name)
            saved.append((settings, name, tuple(value) if hasattr(value, "__len__")
                          and not isinstance(value, str) else value))
            settings.property_unset(name)
    return saved


def _external_files():
    """(path, size, mtime) of the files the scene reads from disk (images, libraries, ...), and
    the file's SHA-256 where its time is in whole seconds (a file system or an unpacked archive
    that keeps no finer times: there a rewrite within the second keeps size and time)."""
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
                entry = [p, st.st_size, st.st_mtime_ns]
                if st.st_mtime_ns % 10**9 == 0 and os.path.isfile(p):
                    entry.append(_file_sha256(p))
                out.append(entry)
            except OSError:
                out.append([p, None, None])
    return sorted(out, key=lambda e: e[0])


#: The camera settings whose animation changes how a map is looked at, not what it holds.
_VELOCITY_PATHS = tuple(f"starbow.{n}" for n in ("velocity_mode", "velocity", "speed",
                                                  "light_speed", "motion_velocity"))
#: Modifiers whose result changes with the frame without any animation data.
_TIME_MODIFIERS = {"CLOTH", "SOFT_BODY", "FLUID", "DYNAMIC_PAINT", "OCEAN", "PARTICLE_SYSTEM",
                   "EXPLODE", "WAVE", "MESH_CACHE", "MESH_SEQUENCE_CACHE", "BUILD"}
_TIME_NODES = {"GeometryNodeInputSceneTime", "GeometryNodeSimulationInput",
               "GeometryNodeSimulationOutput", "GeometryNodeBake"}


def _ids():
    for name in dir(bpy.data):
        coll = getattr(bpy.data, name, None)
        if isinstance(coll, bpy.types.bpy_prop_collection) and name not in ("window_managers",
                                                                             "screens",
                                                                             "workspaces"):
            for idb in coll:
                if isinstance(idb, bpy.types.ID):
                    yield idb
                    nt = getattr(idb, "node_tree", None)  # embedded (materials, worlds, …)
                    if isinstance(nt, bpy.types.ID):
                        yield nt


def _fcurves(action):
    """Every F-curve of ``action`` (Blender 5's layered actions: layers › strips ›
    channel bags)."""
    for layer in getattr(action, "layers", ()):
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", ()):
                yield from bag.fcurves
    yield from getattr(action, "fcurves", ())  # legacy actions, where the API still has them


def scene_is_static(scene):
    """True when provably nothing the capture sees changes from frame to frame, so one full map
    serves every frame (:func:`capture_key` then leaves the frame out).

    Conservative: False as soon as any data-block has an action, NLA track or driver — except
    keys on the scene camera's Starbow velocity settings (``starbow.velocity``, ``speed``, …,
    which change the lens, not the map) and the compositor's node trees (a capture renders
    without the compositor; Set Up Relativistic Compositor drives the lens there) —, or the
    file uses something that changes with time without animation data: simulations and
    time-dependent modifiers, particle systems, scene-time or simulation nodes, image / movie
    sequences, movie clips, volume sequences, Alembic / USD caches, rigid bodies, or Cycles'
    animated seed; or any object other than the camera moves (``obj.starbow.velocity``,
    docs/physics.md "Objects that move": where it is seen depends on the time).
    ``tests/test_cache_static.py`` has a scene for each (``tests/test_moving_objects.py`` for
    the moving objects).
    """
    cam = scene.camera
    if (getattr(scene, "rigidbody_world", None) is not None
            or len(bpy.data.cache_files)  # Alembic / USD (Transform Cache constraints too)
            or len(bpy.data.movieclips)):  # motion tracking (Camera Solver, Follow Track)
        return False
    if scene.render.engine == "CYCLES" and getattr(scene.cycles, "use_animated_seed", False):
        return False
    for idb in _ids():
        if isinstance(idb, bpy.types.NodeTree) and idb.bl_idname == "CompositorNodeTree":
            continue  # never runs in a capture
        ad = getattr(idb, "animation_data", None)
        if ad is not None:
            if len(ad.drivers) or len(ad.nla_tracks):
                return False
            if ad.action is not None:
                if idb != cam or any(not fc.data_path.startswith(_VELOCITY_PATHS)
                                     for fc in _fcurves(ad.action)):
                    return False
        if isinstance(idb, bpy.types.Object):
            if any(m.type in _TIME_MODIFIERS for m in idb.modifiers):
                return False
            if idb != cam and _moves(idb):
                return False
        elif isinstance(idb, bpy.types.NodeTree):
            if any(n.bl_idname in _TIME_NODES for n in idb.nodes):
                return False
        elif isinstance(idb, bpy.types.Image):
            if idb.source in ("SEQUENCE", "MOVIE"):
                return False
        elif isinstance(idb, bpy.types.Volume):
            if getattr(idb, "is_sequence", False):
                return False
    return True


def _moves(ob):
    """Whether ``ob`` has a Starbow velocity of its own (a moving object)."""
    s = getattr(ob, "starbow", None)
    return s is not None and (s.velocity_mode == "MOTION" or any(s.velocity)
                              or (s.velocity_mode == "VIEW" and s.speed != 0.0))


def capture_key(scene, *, frame, face_size, margin, engine, samples, method,
                default_temperature, view_layer=None, state=None, extra=None,
                beta=(0.0, 0.0, 0.0), face_sizes=None):
    """The cache key (hex SHA-256) of a capture, and the JSON it hashes.

    It covers the scene state (:func:`scene_state_fingerprint`), the files the scene reads, the
    frame, the observer's position, the basis plan's temperatures, face size, margin, engine,
    sample count, method, default temperature, Starbow's version and map format, and Blender's
    version, and ``extra`` (JSON-able: whatever else a capture depends on, e.g. the adaptive
    capture's plan); with moving objects (:func:`.moving.moving_objects`) also every one's
    name and β and the pixel angle their refinement follows (``beta``: the observer's
    velocity, which sets it), and each face's size where the faces differ (``face_sizes``).
    ``(None, None)`` when the state cannot be fingerprinted.
    """
    engine = capture.check_arguments(scene, face_size, margin, engine, method,
                                     default_temperature, samples)
    sizes = capture.check_face_sizes(face_size, face_sizes, method)
    vl = scene_state.pick_view_layer(scene, view_layer)
    old_frame, old_sub = scene.frame_current, scene.frame_subframe
    try:
        observer = capture.observer_position(scene, frame)
        plan = scene_analysis.analyse_scene(scene, view_layer=vl,
                                            default_temperature=default_temperature,
                                            engine=engine)
        movers, _ = moving.moving_objects(scene, vl, frame)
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
        # A static scene's map is that of every frame: one capture serves a whole chunk.
        "frame": None if scene_is_static(scene) else int(frame),
        "observer": [round(x, 9) for x in observer],
        "face_size": int(face_size),
        "margin": int(margin) if method == "cube" else 0,
        "engine": engine,
        "samples": capture.effective_samples(scene, engine, samples),
        "device": scene.cycles.device if engine == "CYCLES" else "",
        "method": method,
        "temperatures": list(plan.temperatures),
        # Driven Blackbody temperatures add the Varying passes (capture.py, varying.py).
        "varying": sorted(plan.varying_materials),
        "default_temperature": plan.default_temperature,
        "starbow": STARBOW_VERSION,
        "format": FORMAT_VERSION,
        "blender": bpy.app.version_string,
    }
    if movers:  # (no key changes for a scene where nothing moves)
        desc["movers"] = [[m.name, [round(b, 9) for b in m.beta]] for m in movers]
        angle = view_pixel_angle(camera_bridge.camera_model(scene, scene.camera), beta)
        desc["motion_pixel_angle"] = float(f"{angle:.6g}")
    if sizes is not None and len(set(sizes)) > 1:  # (one size: the key of face_size alone)
        desc["face_sizes"] = list(sizes)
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
    return map_file_name("frame", frame, key, key_chars=24)


def _entry_prefix(frame):
    return map_file_prefix("frame", frame=frame)


#: Cached maps kept per frame (the most recently used ones).
CACHE_ENTRIES_PER_FRAME = 4


def _prune(folder, frame, keep):
    """Keep the newest ``CACHE_ENTRIES_PER_FRAME`` entries of ``frame`` (always ``keep``)."""
    prefix = _entry_prefix(frame)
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
                   cache_dir=None, progress=None, beta=(0.0, 0.0, 0.0), face_sizes=None):
    """:func:`.capture.capture_radiance_map`, reusing a map cached on disk when nothing changed.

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
                view_layer=view_layer, beta=tuple(float(b) for b in beta),
                face_sizes=None if face_sizes is None else tuple(face_sizes))
    return cached(scene, args, cache_dir,
                  lambda: capture.capture_radiance_map(scene, progress=progress, **args))


#: The map file read last, kept while its file is unchanged: a shot whose frames share one
#: map (:mod:`.shot`) reads it from disk once, not once per frame.
_LAST = {}


def _file_state(path):
    st = os.stat(path)
    return path, st.st_size, st.st_mtime_ns, st.st_ino


def _load(path):
    """:func:`_load_entry`, or the map read last while its file is unchanged."""
    try:
        if _LAST.get("state") == _file_state(path):
            return _LAST["rmap"], None
    except OSError:
        pass
    return _load_entry(path)


def _remember(path, rmap):
    try:
        _LAST.update(state=_file_state(path), rmap=rmap)
    except OSError:
        _LAST.clear()


def cached(scene, args, cache_dir, make, valid=None):
    """The map keyed by :func:`capture_key` of ``args`` from ``cache_dir``, else ``make()``'s,
    stored there (and checked by ``valid(rmap)`` when read back, if given).

    Parameters
    ----------
    scene : bpy.types.Scene
    args : dict
        :func:`capture_key`'s keyword arguments (``frame`` included).
    cache_dir : str or None
        Default :func:`cache_dir_for`.
    make : callable
        ``make() -> RadianceMap``: the capture, run on a miss.
    valid : callable, optional
        ``valid(rmap) -> bool``: whether a stored map fits (e.g. its size).

    Returns
    -------
    RadianceMap
        ``info['cache']``: ``{'hit': bool, 'path': str, 'key': str, ...}``.
    """
    key, text = capture_key(scene, **args)
    frame = None if key is None else json.loads(text)["frame"]  # None: every frame's map
    if key is None:  # the state cannot be fingerprinted: no caching
        rmap = make()
        rmap.info["cache"] = {"hit": False, "path": None, "key": None}
        return rmap
    folder = cache_dir or cache_dir_for(scene)
    path = os.path.join(folder, _entry_name(frame, key))
    unreadable = None
    if os.path.isfile(path):
        rmap, unreadable = _load(path)
        stored = rmap.info["attributes"].get("starbow/extra/cache_key") if rmap else None
        if rmap is not None and (stored == key or _ALIASES.get(path) == key) \
                and (valid is None or valid(rmap)):
            try:
                os.utime(path)  # most recently used
            except OSError:
                pass
            _remember(path, rmap)
            rmap.info["cache"] = {"hit": True, "path": path, "key": key, "args": args,
                                  "folder": folder}
            return rmap
    _LAST.clear()  # not held while another map is made
    check_writable_folder(folder, CACHE_WHAT)  # before the capture renders, not after
    rmap = make()
    if unreadable:
        rmap.info.setdefault("warnings", []).append(unreadable)
    try:
        os.makedirs(folder, exist_ok=True)
        rmap.save(path, attributes={"starbow/extra/cache_key": key})
        rmap.info.setdefault("attributes", {})["starbow/extra/cache_key"] = key
        _remember(path, rmap)
        keep = {os.path.basename(path)}
        # The capture itself may leave traces in the saved state (Blender creates its
        # 'Render Result' image on the first render): file the map under the state after it
        # too.
        key_after, _ = capture_key(scene, **args)
        if key_after is not None and key_after != key:
            after = os.path.join(folder, _entry_name(frame, key_after))
            rmap.save(after, attributes={"starbow/extra/cache_key": key_after})
            keep.add(os.path.basename(after))
    except OSError as e:
        raise StarbowError(f"cannot write {CACHE_WHAT} to {folder} ({os_reason(e)})") from None
    _prune(folder, frame, keep)
    rmap.info["cache"] = {"hit": False, "path": path, "key": key, "args": args,
                          "folder": folder}
    return rmap


#: What the cache's messages call it (:func:`..core.settings.check_writable_folder`).
CACHE_WHAT = "the radiance-map cache"


def _load_entry(path):
    """``(rmap, None)``, or ``(None, warning)`` for a cached map that cannot be read.

    The OpenEXR library's C core reports a damaged file on stderr
    (``EXR_ERR_BAD_CHUNK_LEADER …``) besides the error Starbow reads: those raw lines are
    dropped, and the one warning says which map is recaptured and why.
    """
    problem = None
    with quiet.captured_output((2,)) as said:
        try:
            rmap = RadianceMap.load(path)
        except OSError as e:
            rmap, problem = None, os_reason(e)
        except ValueError as e:
            rmap, problem = None, first_line(e)
            if problem.startswith(path):
                problem = problem[len(path):].lstrip(": ")
    if problem is None:
        if said():  # nothing to do with a damaged file: passed on as it came
            sys.stderr.write(said())
        return rmap, None
    return None, f"the cached map {path} is unreadable ({problem}): captured again"


def remember_state(scene, rmap):
    """File a cached map under the scene's current state too (a hard link or copy, no re-encode).

    Rendering a frame can leave traces in an unsaved file's state (Blender creates its
    'Render Result' image on the first render); calling this after the frame lets the next
    frame with the same capture settings hit the cache.
    """
    info = rmap.info.get("cache") or {}
    if not info.get("path") or not os.path.isfile(info["path"]):
        return
    key, text = capture_key(scene, **info["args"])
    if key is None or key == info["key"]:
        return
    dest = os.path.join(info["folder"], _entry_name(json.loads(text)["frame"], key))
    if os.path.exists(dest):
        return
    try:
        atomic_write(dest, lambda tmp: shutil.copyfile(info["path"], tmp))
    except OSError:
        return  # a cache is an optimisation: never fail a frame over it
    # The copy carries the old key in its header: record the new one beside it.
    rmap.info["cache"]["aliases"] = rmap.info["cache"].get("aliases", []) + [dest]
    _ALIASES[dest] = key

