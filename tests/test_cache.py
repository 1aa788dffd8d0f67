"""The capture cache (addon/blender/cache.py): maps reused and invalidated, the key's fields, the
scene-state fingerprint, entries that are not trusted.

Tiny Cycles captures (8-10 px faces, 1-2 samples) in this process; the fingerprint of a
registered camera in a fresh bpy subprocess (:func:`support.run.run_script`).
"""

import os
import shutil

import bpy
import numpy as np

from starbow.addon.blender import cache, capture, compat
from support.run import run_script
from support.scenes import emitters_scene


def test_cache_reuses_and_invalidates(tmp_path):
    sc = emitters_scene(samples=2, light=False)
    blend = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    sc = bpy.context.scene
    assert cache.cache_dir_for(sc) == str(tmp_path / "starbow_cache" / "shot")
    kw = dict(face_size=8)

    first = cache.cached_capture(sc, **kw)
    assert not first.info["cache"]["hit"]
    assert os.path.dirname(first.info["cache"]["path"]) == str(tmp_path / "starbow_cache" / "shot")
    again = cache.cached_capture(sc, **kw)
    assert again.info["cache"]["hit"]
    np.testing.assert_array_equal(again.combined, first.combined)
    assert again.temperatures == first.temperatures and again.observer == first.observer
    assert again.info["warnings"] == first.info["warnings"]
    assert cache.cached_capture(sc, **kw).info["cache"]["hit"]

    def miss(**over):
        return not cache.cached_capture(sc, **{**kw, **over}).info["cache"]["hit"]

    assert miss(face_size=10)
    assert miss(samples=1)
    assert miss(default_temperature=5000.0)
    assert miss(method="equirect")
    assert miss(frame=2)
    bpy.data.materials["hot"].node_tree.nodes["Blackbody"].inputs[0].default_value = 3500.0
    assert miss()
    assert cache.cached_capture(sc, **kw).temperatures == (3500.0, 6504.0, 9000.0)
    sc.camera.location.x = 0.25  # the observer moved
    assert miss()
    sc.objects["floor"].location.z = -2.0  # the scene changed
    assert miss()
    assert not miss()
    # Nothing half-written is left; entries per frame are bounded.
    folder = tmp_path / "starbow_cache" / "shot"
    names = os.listdir(folder)
    assert all(n.endswith(".exr") and n.startswith("frame_") for n in names)
    assert sum(n.startswith("frame_00001_") for n in names) <= cache.CACHE_ENTRIES_PER_FRAME
    # A corrupt entry is recaptured, not trusted.
    hit = cache.cached_capture(sc, **kw)
    with open(hit.info["cache"]["path"], "wb") as f:
        f.write(b"not an exr")
    redo = cache.cached_capture(sc, **kw)
    assert not redo.info["cache"]["hit"]
    np.testing.assert_allclose(redo.combined, hit.combined, rtol=0, atol=0)


def test_cache_key_of_a_saved_unmodified_file_is_its_content_hash(tmp_path, monkeypatch):
    import hashlib

    sc = emitters_scene(samples=1, light=False)
    blend = tmp_path / "clean.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    # In the bpy module is_dirty means nothing (5.0: always True, 5.2/5.3: always False,
    # measured), so the file is keyed by a snapshot of its state ...
    assert not compat.file_matches_disk()
    assert cache.scene_state_fingerprint().startswith("session:")
    assert cache.scene_state_fingerprint() == cache.scene_state_fingerprint()
    # ... and a clean one (as in Blender's UI right after saving) by the file's content.
    monkeypatch.setattr(compat, "file_matches_disk", lambda: True)
    state = cache.scene_state_fingerprint()
    assert state == "file:" + hashlib.sha256(blend.read_bytes()).hexdigest()


FINGERPRINT = """
import starbow
from starbow.addon.blender import cache
starbow.register()
s = bpy.context.scene.camera.starbow
# A camera in use (Blender 5.0 saves a float setting's first change even once it is unset).
s.exposure, s.effects, s.rgb_model, s.velocity = 0.5, "all", "spectral", (0.0, 0.1, 0.0)
f0 = cache.scene_state_fingerprint()
same = cache.scene_state_fingerprint() == f0
s.exposure, s.effects, s.rgb_model, s.velocity = 1.5, "doppler", "tint", (0.0, 0.3, 0.0)
looked = cache.scene_state_fingerprint()
s.default_temperature = 5000.0
report(same=[same, looked == f0], changed=cache.scene_state_fingerprint() != f0)
"""


def test_cache_fingerprint_ignores_how_the_map_is_looked_at(tmp_path):
    """The same state gives the same fingerprint from the session's first call on; a new β,
    exposure, effect or RGB model reuses the map (cache.LOOK_SETTINGS); what the map holds
    (the default temperature of RGB content) does not."""
    r, _ = run_script(tmp_path, "fingerprint", FINGERPRINT)
    assert r == {"same": [True, True], "changed": True}


class _BpyWithVersion:
    """``bpy`` as the cache module sees it, but another Blender's version string."""

    def __init__(self, version):
        self.app = type("App", (), {"__getattr__": lambda _, n: getattr(bpy.app, n),
                                    "version_string": version})()

    def __getattr__(self, name):
        return getattr(bpy, name)


def test_cache_key_covers_each_field_on_its_own(tmp_path, monkeypatch):
    """With the scene state held fixed, each field the key claims to cover changes it alone:
    the frame, the observer's position, the sample count, the files the scene reads, and
    Starbow's and Blender's versions (a new version never trusts an old map)."""
    sc = emitters_scene(samples=2, light=False)
    tex = tmp_path / "tex.png"
    img = bpy.data.images.new("external", 4, 4)
    img.filepath_raw, img.file_format = str(tex), "PNG"
    img.save()
    base = dict(frame=1, face_size=8, margin=1, engine=None, samples=None, method="cube",
                default_temperature=6504.0, state="held fixed")

    def key(**over):
        return cache.capture_key(sc, **{**base, **over})[0]

    k0 = key()
    assert key() == k0
    assert capture.observer_position(sc, 1) == capture.observer_position(sc, 2)  # a still camera
    # Nothing is animated: one map serves every frame (cache.scene_is_static) ...
    assert cache.scene_is_static(sc) and key(frame=2) == k0
    # ... but once something other than the camera is, the frame is part of the key.
    ob = next(o for o in sc.objects if o.type != "CAMERA")
    ob.keyframe_insert("location", frame=1)
    ob.location.z += 1.0
    ob.keyframe_insert("location", frame=2)
    assert not cache.scene_is_static(sc)
    k0 = key()
    assert key(frame=2) != k0
    assert key(samples=1) != key(samples=3) != k0
    sc.camera.location.x += 0.25  # the observer moved
    bpy.context.view_layer.update()
    assert key() != k0
    sc.camera.location.x -= 0.25
    bpy.context.view_layer.update()
    assert key() == k0
    st = os.stat(tex)
    os.utime(tex, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # the file on disk changed
    k1 = key()
    assert k1 != k0
    with open(tex, "ab") as f:
        f.write(b"\0")
    assert key() not in (k0, k1)
    k2 = key()
    monkeypatch.setattr(cache, "STARBOW_VERSION", "99.0.0")
    assert key() != k2
    monkeypatch.undo()
    assert key() == k2
    monkeypatch.setattr(cache, "bpy", _BpyWithVersion("99.9.9"))
    assert key() != k2


def test_cache_trusts_the_full_key_not_the_file_name(tmp_path):
    """An entry whose file name is right but whose stored full key is another capture's (as a
    collision of the name's 24 hex digits would give) is recaptured, not trusted."""
    sc = emitters_scene(samples=1, light=False)
    folder = str(tmp_path / "cache")
    eight = cache.cached_capture(sc, face_size=8, cache_dir=folder)
    before = set(os.listdir(folder))
    ten = cache.cached_capture(sc, face_size=10, cache_dir=folder)
    assert cache.cached_capture(sc, face_size=10, cache_dir=folder).info["cache"]["hit"]
    # The impostor, under every name the face-10 map was filed as (a capture that changed the
    # saved state files it under the state after it too, cache.cached).
    entries = set(os.listdir(folder)) - before
    assert os.path.basename(ten.info["cache"]["path"]) in entries
    for name in entries:
        shutil.copy(eight.info["cache"]["path"], os.path.join(folder, name))
    got = cache.cached_capture(sc, face_size=10, cache_dir=folder)
    assert not got.info["cache"]["hit"]
    assert got.face_size == 10


def test_cache_misses_after_an_external_file_changes(tmp_path):
    """End to end: a map captured while the scene read one version of a file is not reused
    once the file changed on disk."""
    sc = emitters_scene(samples=1, light=False)
    tex = tmp_path / "tex.png"
    img = bpy.data.images.new("external", 4, 4)
    img.filepath_raw, img.file_format = str(tex), "PNG"
    img.save()
    kw = dict(face_size=8, cache_dir=str(tmp_path / "cache"))
    assert not cache.cached_capture(sc, **kw).info["cache"]["hit"]
    assert cache.cached_capture(sc, **kw).info["cache"]["hit"]
    st = os.stat(tex)
    os.utime(tex, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert not cache.cached_capture(sc, **kw).info["cache"]["hit"]


def test_an_unwritable_cache_is_refused_before_the_capture_renders(scenes, tmp_path):
    from support.run import starbow

    blend = tmp_path / "sky.blend"
    shutil.copy(scenes / "sky.blend", blend)
    (tmp_path / "starbow_cache").write_text("a file where the cache folder goes")
    for args in (["--face-size", "16"], ["--capture", "adaptive"]):  # full, and adaptive
        p = starbow("render", blend, "--output", tmp_path / "out" / "o.png", "--samples", "1",
                    *args)
        assert p.returncode == 2, p.stderr
        lines = [line for line in p.stderr.splitlines() if line.strip()]
        # One line, the output's style, and before anything rendered (no progress line).
        assert lines == [f"starbow: error: cannot write the radiance-map cache to "
                         f"{tmp_path}/starbow_cache/sky: {tmp_path}/starbow_cache is not a "
                         "folder"], lines
        assert not (tmp_path / "out").exists()
    # The default plans a direct render of one Cycles frame, which needs no map: it renders.
    p = starbow("render", blend, "--output", tmp_path / "out" / "o.png", "--samples", "1")
    assert p.returncode == 0, p.stderr
    assert "plan: direct method" in p.stderr and (tmp_path / "out" / "o.png").is_file()
    assert (tmp_path / "starbow_cache").is_file()


def test_a_corrupt_cached_map_is_recaptured_and_said_once(scenes, tmp_path):
    from support.images import read_rgb
    from support.run import starbow

    blend = tmp_path / "sky.blend"
    shutil.copy(scenes / "sky.blend", blend)
    args = ["--face-size", "16", "--samples", "1", "--capture", "full"]
    p = starbow("render", blend, "--output", tmp_path / "a.exr", *args)
    assert p.returncode == 0, p.stderr
    entries = list((tmp_path / "starbow_cache" / "sky").glob("*.exr"))
    assert entries
    for entry in entries:  # damaged chunks: OpenEXR's C core complains on stderr
        data = bytearray(entry.read_bytes())
        data[len(data) // 2:len(data) // 2 + 64] = b"\xab" * 64
        entry.write_bytes(bytes(data))
    p = starbow("render", blend, "--output", tmp_path / "b.exr", *args)
    assert p.returncode == 0, p.stderr
    said = [line for line in p.stderr.splitlines() if "cached map" in line]
    assert len(said) == 1 and said[0].startswith("starbow: warning: the cached map "), p.stderr
    assert "is unreadable (truncated or corrupt OpenEXR file" in said[0]
    assert said[0].endswith("): captured again"), said
    assert "EXR_ERR" not in p.stderr and "Traceback" not in p.stderr, p.stderr
    np.testing.assert_array_equal(read_rgb(tmp_path / "b.exr"), read_rgb(tmp_path / "a.exr"))
