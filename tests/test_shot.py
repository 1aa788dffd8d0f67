"""The shot's facts gathered from Blender (``addon/blender/shot.py``) and the plan the entry
points follow: which path each kind of shot takes, one face size for a range, a map reused.

The planner itself is pure and tested in ``tests/test_shot_plan.py``; here the scenes are real
(tiny: 32×24, one sample) and only the command-line tests render.
"""

import math
import shutil

import numpy as np
import pytest

import bpy
import scene_kit
from starbow.addon.blender import cache, capture, frame, pipeline, shot
from starbow.addon.core import shot_plan, sphere
from starbow.addon.core.errors import StarbowError
from starbow.addon.core.settings import FrameSettings
from support.run import starbow

FRAMES = (1, 2, 3, 4)


#: ``obj.starbow`` exists while these tests run (and not after): ``tests/conftest.py``.
pytestmark = pytest.mark.usefixtures("starbow_registered")


def still_scene(engine="CYCLES", frames=FRAMES):
    """An emitting box before a camera at rest whose β is keyed 0 → 0.9 along its view."""
    sc = scene_kit.fresh_scene(engine=engine, resolution=(32, 24), samples=1,
                               world="W", world_strength=0.5, factory_settings=True)
    bpy.ops.mesh.primitive_cube_add(size=2, location=(0, 6, 0))
    box = bpy.context.active_object
    box.name = "Box"
    box.data.materials.append(scene_kit.emission_material("Box 3500K", 3500.0, strength=2.0))
    cam = scene_kit.add_camera()  # looking along +Y
    cam.starbow.velocity_mode = "VIEW"
    for f, b in ((frames[0], 0.0), (frames[-1], 0.9)):
        cam.starbow.speed = b
        cam.keyframe_insert("starbow.speed", frame=f)
    sc.frame_start, sc.frame_end = frames[0], frames[-1]
    return sc, cam, box


def key(ob, path, frames_values):
    for f, v in frames_values:
        setattr(ob, path, v)
        ob.keyframe_insert(path, frame=f)


def test_a_still_camera_with_a_keyed_velocity_can_share_one_map():
    sc, cam, _ = still_scene()
    facts = shot.shot_facts(sc, FRAMES)
    assert (facts.static, facts.camera_still, facts.movers) == (True, True, False)
    assert facts.one_map
    assert facts.engine == "CYCLES" and (facts.width, facts.height) == (32, 24)
    # β rises, the view centre's D falls, and so does each frame's own face size
    assert list(facts.auto_faces) == sorted(facts.auto_faces, reverse=True)
    assert facts.auto_faces[0] > facts.auto_faces[-1]
    full = shot.plan_shot(sc, FRAMES, FrameSettings(capture="full"))
    # one map, each face at the largest need any frame has of it
    assert len(facts.face_needs) == len(FRAMES)
    assert full.shared_map and full.face_sizes == shot_plan.range_face_sizes(facts.face_needs)
    assert full.face_size == max(full.face_sizes) <= max(facts.auto_faces)
    assert sc.frame_current == 1  # the scene is left on its frame


def test_a_single_cycles_frame_and_a_few_still_frames_render_direct():
    sc, _, _ = still_scene()
    assert shot.plan_shot(sc, (3,)).method == "direct"
    # At 512 samples the map's faces (80 px ahead, 64 on the sides, 16 behind: 25 000 pixels)
    # cost more than four direct frames of 32×24 pixels; at one sample the direct method's
    # fixed cost per frame makes the one map cheaper.
    p = shot.plan_shot(sc, FRAMES, FrameSettings(samples=512))
    assert p.method == "direct" and p.engine == "CYCLES", p.reason
    q = shot.plan_shot(sc, FRAMES, FrameSettings(samples=1))
    assert q.shared_map and q.estimates["one map"] < q.estimates["direct"], q.reason


def test_a_moving_camera_cannot_share_a_map():
    sc, cam, _ = still_scene()
    key(cam, "location", ((1, (0.0, 0.0, 0.0)), (4, (0.0, 2.0, 0.0))))
    facts = shot.shot_facts(sc, FRAMES)
    assert not facts.camera_still and not facts.one_map
    p = shot.plan_shot(sc, FRAMES, FrameSettings(capture="full"))
    assert not p.shared_map and p.face_size is None and "camera moves" in p.reason
    assert shot.plan_shot(sc, FRAMES).method == "direct"


def test_moving_objects_and_animation_mean_a_map_per_frame():
    sc, _, box = still_scene()
    box.starbow.velocity = (0.5, 0.0, 0.0)
    facts = shot.shot_facts(sc, FRAMES)
    assert facts.movers and not facts.one_map
    p = shot.plan_shot(sc, FRAMES)
    assert p.method == "direct" and "objects move" in p.reason
    sc, _, box = still_scene()
    key(box, "location", ((1, (0.0, 6.0, 0.0)), (4, (1.0, 6.0, 0.0))))
    facts = shot.shot_facts(sc, FRAMES)
    assert not facts.static and not facts.movers and not facts.one_map
    assert "animated" in shot.plan_shot(sc, FRAMES, FrameSettings(capture="full")).reason


def test_a_mover_changes_the_cache_key():
    sc, _, box = still_scene()
    args = dict(frame=1, face_size=16, margin=1, engine="CYCLES", samples=1, method="cube",
                default_temperature=6504.0)
    key_rest, _ = cache.capture_key(sc, **args)
    box.starbow.velocity = (0.5, 0.0, 0.0)
    key_a, text = cache.capture_key(sc, **args)
    box.starbow.velocity = (0.0, 0.5, 0.0)
    key_b, _ = cache.capture_key(sc, **args)
    assert len({key_rest, key_a, key_b}) == 3
    assert '"movers"' in text


def test_a_shared_map_renders_each_face_at_its_own_size(tmp_path):
    """The plan's per-face sizes reach the capture: each face is rendered at its own size and
    field of view and read at its own scale, so the map agrees with a map of uniform faces
    (identical where a face has the same size, close where it is coarser), and its cache key
    is its own."""
    sc, cam, _ = still_scene()
    bpy.ops.mesh.primitive_cube_add(size=2, location=(6, 0, 0))  # a second box on +X
    side = bpy.context.active_object
    side.data.materials.append(scene_kit.emission_material("Side 9000K", 9000.0, strength=3.0))
    plan = shot.plan_shot(sc, FRAMES, FrameSettings(capture="full"))
    sizes, n = plan.face_sizes, plan.face_size
    face = {f.name: k for k, f in enumerate(sphere.CUBE_FACES)}
    assert sizes[face["py"]] == n > sizes[face["px"]] > sizes[face["ny"]]  # ahead, side, behind
    each = capture.capture_radiance_map(sc, frame=1, face_size=n, face_sizes=sizes, samples=1)
    same = capture.capture_radiance_map(sc, frame=1, face_size=n, samples=1)
    assert each.info["face_sizes"] == sizes and same.info["face_sizes"] == (n,) * 6
    assert each.combined.shape == same.combined.shape == (2 * n, 4 * n, 3)
    d = sphere.equirect_directions(4 * n, 2 * n)
    a, b = each.combined[..., :3], same.combined[..., :3]
    ahead = (d[..., 1] > np.abs(d[..., 0]) + 0.05) & (d[..., 1] > np.abs(d[..., 2]) + 0.05)
    assert np.allclose(a[ahead], b[ahead], atol=1e-6)  # the same render of the +Y face
    on_side = (d[..., 0] > np.abs(d[..., 1]) + 0.05) & (d[..., 0] > np.abs(d[..., 2]) + 0.05)
    box = b[on_side].sum(axis=-1) > 2 * np.median(b[on_side].sum(axis=-1))  # the side box
    assert 50 < box.sum() and np.abs(a[on_side] - b[on_side]).mean() < \
        0.2 * np.abs(b[on_side] - np.median(b[on_side], axis=0)).mean()  # (edges: 0.11)
    args = dict(frame=1, face_size=n, margin=1, engine="CYCLES", samples=1, method="cube",
                default_temperature=6504.0)
    assert cache.capture_key(sc, **args)[0] != cache.capture_key(sc, face_sizes=sizes,
                                                                 **args)[0]
    assert cache.capture_key(sc, **args)[0] == cache.capture_key(sc, face_sizes=(n,) * 6,
                                                                 **args)[0]
    # the shot's frames capture their map by the plan: at its per-face sizes
    settings = FrameSettings(capture="full", samples=1, cache_dir=str(tmp_path))
    ctx = frame.frame_context(sc, 1, settings, plan)
    rmap, _ = pipeline.capture_map(ctx, settings)
    assert rmap.info["face_sizes"] == sizes and rmap.face_size == n
    with pytest.raises(ValueError, match="largest of face_sizes"):
        capture.capture_radiance_map(sc, frame=1, face_size=n + 8, face_sizes=sizes)
    with pytest.raises(ValueError, match="six integers"):
        capture.capture_radiance_map(sc, frame=1, face_size=n, face_sizes=sizes[:5])


def test_eevee_keeps_a_map_shared_over_a_still_camera():
    sc, _, _ = still_scene(engine="BLENDER_EEVEE")
    p = shot.plan_shot(sc, FRAMES)
    assert (p.engine, p.method, p.capture, p.shared_map) == (
        "BLENDER_EEVEE", "cubemap", "full", True)
    with pytest.raises(StarbowError, match="needs Cycles"):
        shot.plan_shot(sc, FRAMES, FrameSettings(method="direct"))


def test_what_is_asked_and_the_cameras_settings():
    sc, cam, _ = still_scene()
    assert shot.plan_shot(sc, FRAMES, FrameSettings(face_size=32)).face_size == 32
    cam.starbow.face_size = 64  # the camera's Face Size means a full capture
    p = shot.plan_shot(sc, FRAMES)
    assert (p.capture, p.face_size, p.shared_map) == ("full", 64, True)
    assert shot.plan_shot(sc, FRAMES, FrameSettings(capture="adaptive")).capture == "adaptive"
    cam.starbow.face_size = 0
    cam.starbow.method = "cubemap"
    assert shot.plan_shot(sc, (1,)).capture == "adaptive"
    assert shot.plan_shot(sc, (1,), FrameSettings(method="direct")).method == "direct"
    assert shot.plan_shot(sc, (1,), purpose="map").capture == "full"


def test_the_method_property_defaults_to_automatic_and_keeps_old_files():
    from starbow.addon.blender import props

    rna = props.StarbowCameraSettings.bl_rna.properties["method"]
    assert rna.default == "auto"
    numbers = {item.identifier: item.value for item in rna.enum_items}
    assert numbers == {"auto": 2, "cubemap": 0, "direct": 1}  # stored values of older files


# --------------------------------------------------------------------------------------------
# The command line follows the plan
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def keyed_blend(tmp_path_factory):
    """The still scene saved: the camera at rest, β keyed 0 → 0.9 over frames 1-3."""
    path = tmp_path_factory.mktemp("shot") / "keyed.blend"
    still_scene(frames=(1, 2, 3))
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def plan_line(stderr):
    lines = [ln for ln in stderr.splitlines() if "plan: " in ln]
    assert len(lines) == 1, stderr
    return lines[0]


def test_capture_full_reuses_its_map_over_a_velocity_animation(keyed_blend, tmp_path):
    blend = tmp_path / "scene" / keyed_blend.name  # a cache of its own: other tests' maps of
    blend.parent.mkdir()  # the shared file would be counted below (random order)
    shutil.copy2(keyed_blend, blend)
    p = starbow("render", blend, "--output", tmp_path / "f_####.png", "--frames", "1-3",
                "--capture", "full", "--samples", "1")
    assert p.returncode == 0, p.stderr
    assert "one full map" in plan_line(p.stderr)
    done = [ln for ln in p.stderr.splitlines() if "→" in ln]
    assert len(done) == 3 and not any("cached map" in ln for ln in done[:1]), done
    assert all("cached map" in ln for ln in done[1:]), done  # one capture for the range
    maps = list((blend.parent / "starbow_cache").rglob("frame_*.exr"))
    assert len(maps) == 1, maps


def test_the_default_names_its_choice(keyed_blend, tmp_path):
    p = starbow("render", keyed_blend, "--output", tmp_path / "o.png", "--samples", "1")
    assert p.returncode == 0, p.stderr
    assert "plan: direct method (Cycles, one frame" in plan_line(p.stderr)
    p = starbow("render", keyed_blend, "--output", tmp_path / "o_####.png", "--frames", "1-2",
                "--capture", "full", "--face-size", "2048", "--samples", "1", "--method",
                "direct")
    assert p.returncode == 0, p.stderr
    assert "as asked: --method direct" in plan_line(p.stderr)


def test_a_dear_face_size_is_named_in_a_warning(keyed_blend, tmp_path):
    p = starbow("render", keyed_blend, "--output", tmp_path / "o.png", "--face-size", "256",
                "--samples", "1")
    assert p.returncode == 0, p.stderr
    warnings = [ln for ln in p.stderr.splitlines() if ln.startswith("starbow: warning: ")]
    assert any("256-px cube faces" in ln and "a render of the 32×24 view" in ln
               and "--method direct" in ln for ln in warnings), p.stderr
