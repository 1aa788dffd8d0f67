"""The cache's view of the scene state and of the files it reads (addon/blender/cache.py): the
same state and the same files give the same key whatever ran before; a changed file gives
another key even when its size and modification time look the same.

Cycles renders run in this process (one emitter, 8 px faces, 1 sample).
"""

import hashlib
import os
import struct

import pytest

import bpy  # noqa: E402  (a missing bpy is an error, not a skip)

import support  # noqa: E402,F401  (sample_scenes/ on sys.path)
import scene_kit  # noqa: E402
from starbow.addon.blender import cache  # noqa: E402
from starbow.addon.core import blend_digest  # noqa: E402


def small_scene():
    """A 3000 K sphere in front of a still camera."""
    sc = scene_kit.fresh_scene(samples=1, factory_settings=True)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.8, location=(0.0, 3.0, 0.0), segments=8,
                                         ring_count=4)
    bpy.context.object.data.materials.append(scene_kit.emission_material("hot", 3000.0))
    scene_kit.add_camera()
    return sc


def through_c_frames(depth, call):
    """``call()`` with ``depth`` more C frames on the stack (``map`` calls back from C): the
    stack below the call holds other bytes, as after another test or another call path."""
    if depth == 0:
        return call()
    return list(map(lambda _: through_c_frames(depth - 1, call), [None]))[0]


def test_the_same_state_has_one_fingerprint_whatever_ran_before():
    """Blender 5.0 saves bytes of its stack in the snapshot (the tail of the file's colour-space
    name): the plain hash of one state changed with the call path, and a capture made after
    another test, or from another call, missed the cache.  The fingerprint ignores them."""
    sc = small_scene()
    prints = [through_c_frames(d, cache.scene_state_fingerprint) for d in range(5)]
    assert prints[0].startswith("session:")
    assert len(set(prints)) == 1, prints
    sc.frame_end += 1  # a real change still gives another fingerprint ...
    changed = cache.scene_state_fingerprint()
    sc.frame_end -= 1  # ... and undoing it the first one again
    assert changed != prints[0] and cache.scene_state_fingerprint() == prints[0]


def test_a_capture_from_another_call_path_reuses_the_map(tmp_path):
    sc = small_scene()
    kw = dict(face_size=8, cache_dir=str(tmp_path / "cache"))
    first = cache.cached_capture(sc, **kw)
    assert not first.info["cache"]["hit"]
    hits = [through_c_frames(d, lambda: cache.cached_capture(sc, **kw).info["cache"]["hit"])
            for d in range(4)]
    assert hits == [True] * 4


def _whole_second(path, seconds):
    """Give ``path`` a modification time in whole seconds, as FAT, HFS+, ext3 or an unpacked zip
    or tar archive keep (there a rewrite within the same second keeps the time)."""
    os.utime(path, ns=(seconds * 10**9, seconds * 10**9))


def test_a_map_is_not_reused_after_its_image_is_rewritten_within_the_second(tmp_path):
    """A texture rewritten with the same size in the same second of a coarse file clock:
    size and time stay the same, the cache key still changes (the file's hash is in it)."""
    sc = small_scene()
    tex = str(tmp_path / "sky.bmp")
    img = bpy.data.images.new("sky", 4, 4)
    img.filepath_raw, img.file_format = tex, "BMP"
    img.pixels = [1.0, 0.0, 0.0, 1.0] * 16
    img.save()
    w = bpy.data.worlds.new("sky")
    sc.world = w
    env = w.node_tree.nodes.new("ShaderNodeTexEnvironment")
    env.image = img
    w.node_tree.links.new(env.outputs["Color"], w.node_tree.nodes["Background"].inputs["Color"])
    t = os.stat(tex).st_mtime_ns // 10**9 - 10
    _whole_second(tex, t)
    kw = dict(face_size=8, cache_dir=str(tmp_path / "cache"))
    red = cache.cached_capture(sc, **kw)
    assert not red.info["cache"]["hit"]
    assert cache.cached_capture(sc, **kw).info["cache"]["hit"]
    size = os.path.getsize(tex)
    img.pixels = [0.0, 0.0, 1.0, 1.0] * 16  # blue, the same size on disk
    img.save()
    _whole_second(tex, t)
    assert os.path.getsize(tex) == size
    blue = cache.cached_capture(sc, **kw)
    assert not blue.info["cache"]["hit"]
    r, _, b = blue.combined.reshape(-1, 3).mean(axis=0)
    assert b > 10 * r  # the new file's colour, not the cached map's


def test_a_saved_file_rewritten_within_the_second_is_hashed_again(tmp_path, monkeypatch):
    """A saved, unmodified .blend is keyed by its content hash, remembered per file: saved
    again with the same size and time (a coarse file clock), it is hashed again."""
    from starbow.addon.blender import compat

    sc = small_scene()
    blend = str(tmp_path / "shot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend, compress=False)
    sc = bpy.context.scene
    t = os.stat(blend).st_mtime_ns // 10**9 - 10
    _whole_second(blend, t)
    monkeypatch.setattr(compat, "file_matches_disk", lambda: True)  # as in Blender's UI
    first = cache.scene_state_fingerprint()
    assert first == "file:" + hashlib.sha256(open(blend, "rb").read()).hexdigest()
    size = os.path.getsize(blend)
    sc.frame_end += 1
    bpy.ops.wm.save_as_mainfile(filepath=blend, compress=False)
    _whole_second(blend, t)
    assert os.path.getsize(blend) == size
    again = cache.scene_state_fingerprint()
    assert again == "file:" + hashlib.sha256(open(blend, "rb").read()).hexdigest() != first


# --------------------------------------------------------------------------------------------
# The snapshot's digest (addon/core/blend_digest.py) against the identifiers Blender picks
# --------------------------------------------------------------------------------------------

BHEAD = struct.Struct("<4siQqq")  # code, SDNA index, address, length, count


def _sections(data):
    """The blocks of a Blender 5 .blend, ``(code, address, start, end)``, grouped by
    data-block: each one's own block and the DATA blocks after it."""
    out, pos = [], 17
    while True:
        code, _, old, length, _ = BHEAD.unpack_from(data, pos)
        if code != b"DATA" or not out:
            out.append([])
        out[-1].append((code, old, pos, pos + BHEAD.size + length))
        pos += BHEAD.size + length
        if code == b"ENDB":
            return out


def _renumber(data, section, old, new):
    """``data`` with the address ``old`` written as ``new`` throughout ``section`` (its block's
    header and every pointer in the section's blocks)."""
    out = bytearray(data)
    for _, addr, start, end in section:
        if addr == old:
            struct.pack_into("<Q", out, start + 8, new)
        for at in range(start + BHEAD.size, end - 7, 8):
            if struct.unpack_from("<Q", out, at)[0] == old:
                struct.pack_into("<Q", out, at, new)
    return bytes(out)


def test_the_digest_resolves_pointers_as_blender_reads_them(tmp_path):
    """Blender 5 writes a stable identifier for each address, but a freed temporary can hand
    its identifier to data of the next data-block (measured: a camera's properties took those
    of a Geometry Nodes modifier, one snapshot in three, as the heap happened to be), so one
    state gave several snapshots.  The digest hashes what each pointer points to: identifiers
    renumbered within a data-block, even to another data-block's, leave it unchanged; a changed
    value does not."""
    sc = small_scene()
    bpy.context.object.modifiers.new("wave", "WAVE")
    snap = str(tmp_path / "state.blend")
    bpy.ops.wm.save_as_mainfile(filepath=snap, copy=True, compress=False)
    data = open(snap, "rb").read()
    sections = _sections(data)
    obj = next(s for s in sections if s[0][0] == b"OB\0\0" and len(s) > 1)
    local = obj[1][1]  # the address of the object's first data (its modifier)
    other = next(b[1] for s in sections if s is not obj for b in s[1:] if b[1])
    digest = blend_digest.content_digest(snap)
    for new in (other, 0x123456789ABCDEF0):  # another data-block's identifier; a new one
        path = tmp_path / f"renumbered_{new:x}.blend"
        path.write_bytes(_renumber(data, obj, local, new))
        assert path.read_bytes() != data
        assert blend_digest.content_digest(str(path)) == digest
    # A value, not an identifier: the wave's height.
    wave = bpy.context.object.modifiers["wave"]
    wave.height += 0.5
    bpy.ops.wm.save_as_mainfile(filepath=snap, copy=True, compress=False)
    assert blend_digest.content_digest(snap) != digest
