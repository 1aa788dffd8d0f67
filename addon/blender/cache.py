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
import tempfile

import bpy

from ..core.files import atomic_write, map_file_name, map_file_prefix
from ..core.radiance_map import FORMAT_VERSION, STARBOW_VERSION, RadianceMap
from . import capture, compat, scene_analysis, scene_state
from .scene_analysis import DEFAULT_TEMPERATURE

__all__ = ["cached_capture", "cached", "capture_key", "scene_is_static", "may_move",
           "cache_dir_for",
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


def _file_sha256(path):
    """SHA-256 of a file, remembered while its size and modification time stay the same."""
    st = os.stat(path)
    memo = (path, st.st_size, st.st_mtime_ns)
    if memo not in _FILE_HASHES:
        _FILE_HASHES[memo] = _sha256(path)
    return _FILE_HASHES[memo]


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
      temporary file.  Blender writes a few uninitialised bytes, so the same state gives the same
      hash only within one Blender session; any change gives another hash.  (In the ``bpy``
      module and in background mode ``is_dirty`` means nothing: always True in 5.0, always
      False in 5.2 and 5.3; so this is the usual case there.)

    ``None`` when no snapshot can be saved (then :func:`cached_capture` does not cache).
    """
    path = bpy.data.filepath
    if path and bpy.data.is_saved and os.path.isfile(path) and (
            compat.file_matches_disk() or os.path.abspath(path) == _STATE["file_backed"]):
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


def may_move(ob):
    """Whether ``ob`` (not the scene camera) can be a moving object: a Starbow velocity set, or
    *Object Motion* (:mod:`.moving`): the map then depends on that velocity, which the state
    fingerprint leaves out with the other look settings (:func:`_movers_key` keys it)."""
    s = getattr(ob, "starbow", None)
    if s is None:
        return False
    return s.velocity_mode == "MOTION" or any(s.velocity) or s.speed != 0.0


def scene_is_static(scene):
    """True when provably nothing the capture sees changes from frame to frame, so one full map
    serves every frame (:func:`capture_key` then leaves the frame out).

    Conservative: False as soon as any data-block has an action, NLA track or driver — except
    keys on the scene camera's Starbow velocity settings (``starbow.velocity``, ``speed``, …,
    which change the lens, not the map) —, or the file uses something that changes with time
    without animation data: simulations and time-dependent modifiers, particle systems, scene-time
    or simulation nodes, image / movie sequences, volume sequences, Alembic / USD caches, rigid
    bodies, or Cycles' animated seed.
    """
    cam = scene.camera
    if getattr(scene, "rigidbody_world", None) is not None or len(bpy.data.particles) \
            or len(bpy.data.cache_files) or len(bpy.data.movieclips):
        return False
    if scene.render.engine == "CYCLES" and getattr(scene.cycles, "use_animated_seed", False):
        return False
    for idb in _ids():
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


def _movers_key(scene):
    """The Starbow velocity settings of the objects that may move (:func:`may_move`): the state
    fingerprint leaves every object's look settings out, but a mover's change the map."""
    out = []
    for ob in bpy.data.objects:
        if ob != scene.camera and may_move(ob):
            s = ob.starbow
            out.append([ob.name, s.velocity_mode, [round(float(b), 12) for b in s.velocity],
                        round(float(s.speed), 12), round(float(s.light_speed), 12)])
    return sorted(out)


def capture_key(scene, *, frame, face_size, margin, engine, samples, method,
                default_temperature, view_layer=None, state=None, extra=None):
    """The cache key (hex SHA-256) of a capture, and the JSON it hashes.

    It covers the scene state (:func:`scene_state_fingerprint`), the files the scene reads, the
    frame, the observer's position, the basis plan's temperatures, face size, margin, engine,
    sample count, method, default temperature, Starbow's version and map format, and Blender's
    version, and ``extra`` (JSON-able: whatever else a capture depends on, e.g. the adaptive
    capture's plan).  ``(None, None)`` when the state cannot be fingerprinted.
    """
    engine = capture.check_arguments(scene, face_size, margin, engine, method,
                                     default_temperature, samples)
    vl = scene_state.pick_view_layer(scene, view_layer)
    old_frame, old_sub = scene.frame_current, scene.frame_subframe
    try:
        observer = capture.observer_position(scene, frame)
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
    movers = _movers_key(scene)
    if movers:
        desc["movers"] = movers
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
                   cache_dir=None, progress=None):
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
                view_layer=view_layer)
    return cached(scene, args, cache_dir,
                  lambda: capture.capture_radiance_map(scene, progress=progress, **args))


#: The map file read last, kept while its file is unchanged: a shot whose frames share one
#: map (:mod:`.shot`) reads it from disk once, not once per frame.
_LAST = {}


def _file_state(path):
    st = os.stat(path)
    return path, st.st_size, st.st_mtime_ns, st.st_ino


def _load(path):
    """:meth:`RadianceMap.load`, or the map read last while its file is unchanged."""
    if _LAST.get("state") == _file_state(path):
        return _LAST["rmap"]
    return RadianceMap.load(path)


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
    if os.path.isfile(path):
        try:
            rmap = _load(path)
        except ValueError:
            rmap = None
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
    rmap = make()
    os.makedirs(folder, exist_ok=True)
    rmap.save(path, attributes={"starbow/extra/cache_key": key})
    rmap.info.setdefault("attributes", {})["starbow/extra/cache_key"] = key
    _remember(path, rmap)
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

