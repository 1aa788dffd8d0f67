"""The cache's view of the scene state and of the files it reads (addon/blender/cache.py): the
same state and the same files give the same key whatever ran before; a changed file gives
another key even when its size and modification time look the same.

Cycles renders run in this process (one emitter, 8 px faces, 1 sample).
"""

import os

import pytest

bpy = pytest.importorskip("bpy")

import conftest  # noqa: E402,F401  (sample_scenes/ on sys.path)
import scene_kit  # noqa: E402
from starbow.addon.blender import cache  # noqa: E402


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
