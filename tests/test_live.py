"""The live preview (``cam.starbow.live``) and Preview Range, in background bpy.

Background mode has no timers: the script drives :meth:`LiveSession.tick` and
:meth:`RangeJob.step` itself, one cube face per call, as the operators' timers do in the
interface, and hands :meth:`RangeJob.handle` a fake Esc event.  One fresh bpy in a subprocess
(:func:`support.run.run_script`); the sky scene with 16-px faces and 1 sample (Cycles).
"""

import shutil

import pytest

from support.run import run_script

LIVE = r'''
import starbow
from starbow.addon.blender import live as op_live
from starbow.addon.blender import compat
from starbow.addon.core.radiance_map import RadianceMap
starbow.register()
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
scene = bpy.context.scene
cam = scene.camera
exr_output(scene)
cam.starbow.live_face_size = 16
cam.starbow.live_samples = 1
cam.location = (0, 0, 0)
cam.keyframe_insert("location", frame=1)
cam.location = (0, 4, 0)
cam.keyframe_insert("location", frame=3)
scene.frame_set(1)
renders = []
bpy.app.handlers.render_pre.append(lambda sc, *a: renders.append(sc.camera.name))

def snapshot():
    r = scene.render
    ims = r.image_settings
    return dict(
        render={k: getattr(r, k) for k in (
            "engine", "resolution_x", "resolution_y", "resolution_percentage", "filepath",
            "use_compositing", "compositor_precision", "use_border", "film_transparent",
            "use_persistent_data", "use_overwrite", "use_file_extension")},
        image={k: getattr(ims, k) for k in ("media_type", "file_format", "color_depth",
                                            "exr_codec", "color_mode")},
        samples=[scene.cycles.samples, scene.eevee.taa_render_samples],
        camera=scene.camera.name, frame=scene.frame_current,
        group=[g.name for g in compat.compositor_groups(scene)],
        objects=sorted(o.name for o in bpy.data.objects),
        cameras=sorted(c.name for c in bpy.data.cameras),
        node_groups=sorted(g.name for g in bpy.data.node_groups),
        images=sorted(i.name for i in bpy.data.images if i.type != "RENDER_RESULT"),
        scene_keys=sorted(k for k in scene.keys() if k.startswith("starbow")),
        lightgroups=[lg.name for lg in bpy.context.view_layer.lightgroups],
        aovs=[a.name for a in bpy.context.view_layer.aovs],
        object_lightgroups=sorted((o.name, o.lightgroup) for o in bpy.data.objects),
        material_nodes=sorted((m.name, len(m.node_tree.nodes)) for m in bpy.data.materials
                              if m.node_tree))

def shown():
    tree = compat.compositor_group(scene)
    img = tree.nodes["Starbow Map"].image
    path = bpy.path.abspath(img.filepath)
    m = RadianceMap.load(path)
    return dict(path=path, observer=list(m.observer), frame=m.frame, face=m.face_size,
                cam=list(cam.matrix_world.translation), tree=tree.name,
                map_prop=tree["starbow_map"])

r = {}
before = snapshot()
r["before"] = before
cam.starbow.live = True
s = op_live.session_for(scene)
r["session"] = s is not None
r["between"] = []  # the scene stays the user's between two faces
renders.clear()
steps = []
for _ in range(6):
    steps.append(s.tick())
    snap = snapshot()
    changed = [k for k in ("image", "samples", "camera", "frame", "objects", "lightgroups",
                           "object_lightgroups", "material_nodes") if snap[k] != before[k]]
    # Showing the finished map turns the compositor on, in full precision (restored at off).
    changed += [k for k, v in snap["render"].items() if v != before["render"][k]
                and not (len(steps) == 6 and k in ("use_compositing", "compositor_precision"))]
    r["between"].append(changed)
r["first_steps"] = steps
r["first_renders"] = list(renders)
r["first"] = shown()
r["status"] = s.status

# A frame change: the camera is elsewhere at frame 2.
scene.frame_set(2)
renders.clear()
r["frame2_steps"] = live_steps(s)
r["frame2_renders"] = len(renders)
r["frame2"] = shown()

# A camera move (no frame change).
cam.location.x += 1.5
cam.keyframe_insert("location", frame=2)
bpy.context.view_layer.update()
r["moved_steps"] = live_steps(s)
r["moved"] = shown()

# The newest request wins: start frame 3, move the camera half-way through.
scene.frame_set(3)
r["old_steps"] = [s.tick(), s.tick()]
old_key = s.request.want.key
old_file = op_live.live_map_file(scene, 3, s.request.want.digest)
dropped = s.dropped
cam.location.z += 0.5
cam.keyframe_insert("location", frame=3)
bpy.context.view_layer.update()
r["new_steps"] = live_steps(s)
r["dropped"] = s.dropped - dropped
r["old_indexed"] = old_key in op_live._INDEX
r["old_file"] = os.path.exists(old_file)
r["newest"] = shown()

# Scrubbing back: frame 2's map again, no render.
scene.frame_set(2)
renders.clear()
r["back_steps"] = live_steps(s)
r["back_renders"] = len(renders)
r["back"] = shown()
# ... and the frame-change handler alone shows it (playback: no tick needed).
scene.frame_set(3)
r["handler_frame3"] = shown()["path"] == r["newest"]["path"]
scene.frame_set(2)
r["handler_frame2"] = shown()["path"] == r["back"]["path"]

# Editing the scene (not the camera) makes the cached maps stale.
box = bpy.data.objects["Cube"]
box.location.x += 0.5
bpy.context.view_layer.update()
renders.clear()
r["edited_steps"] = live_steps(s)
r["edited_renders"] = len(renders)
r["edited_path_differs"] = shown()["path"] != r["back"]["path"]

# Preview Range fills one map per frame; Esc keeps what was done.
scene.frame_start, scene.frame_end = 1, 3
n0 = len(op_live._INDEX)
job = op_live.RangeJob(scene, range(1, 4))
renders.clear()
cur = scene.frame_current
while not job.done:
    job.step()
r["range_made"], r["range_reused"] = job.made, job.reused
r["range_new_entries"] = len(op_live._INDEX) - n0
r["range_renders"] = len(renders)
r["range_frame_after"] = scene.frame_current == cur
r["range_maps"] = {}
for f in (1, 2, 3):
    want = op_live.want_at(scene, f)
    path, names = op_live._INDEX[want.key]
    m = RadianceMap.load(path)
    scene.frame_set(f)
    r["range_maps"][f] = [list(m.observer), list(cam.matrix_world.translation), m.frame]
scene.frame_set(cur)

class Event:
    def __init__(self, type, value="PRESS"):
        self.type, self.value, self.timer = type, value, None

cam.starbow.live_samples = 2  # new keys: nothing of this setting is cached yet
scene.frame_start, scene.frame_end = 1, 4
job = op_live.RangeJob(scene, range(1, 5))
res = []
while len(job.made) < 1:
    res.append(sorted(job.handle(bpy.context, Event("TIMER"))))
res.append(sorted(job.handle(bpy.context, Event("TIMER"))))  # one face of frame 2
partial = job.request.want
r["esc_running"] = res[-1]
r["esc_other_event"] = sorted(job.handle(bpy.context, Event("MOUSEMOVE", "NOTHING")))
r["esc"] = sorted(job.handle(bpy.context, Event("ESC")))
r["esc_made"] = job.made
r["esc_partial_indexed"] = partial.key in op_live._INDEX
r["esc_partial_file"] = os.path.exists(op_live.live_map_file(scene, partial.frame,
                                                             partial.digest))
r["esc_kept"] = [op_live.want_at(scene, f).key in op_live._INDEX for f in (1, 2, 3, 4)]
r["esc_range_free"] = op_live._STATE["range"] is None
r["esc_frame_after"] = scene.frame_current == cur
cam.starbow.live_samples = 1

# Live off: everything back.
live_files = sorted(n for n in os.listdir(os.path.dirname(r["first"]["path"]))
                    if n.startswith("live_"))
cam.starbow.live = False
r["session_after_off"] = op_live.session_for(scene) is not None
after = snapshot()
# The test itself moved the frame and keyed the camera: compare the rest.
r["changed_after_off"] = {k: [before[k], after[k]] for k in before
                          if k != "frame" and before[k] != after[k]}
r["live_files"] = len(live_files)

# Set Up first, then Live: Live re-points set-up's map image and gives it back.
scene.frame_set(1)
r["setup"] = sorted(bpy.ops.starbow.setup_compositor())
tree = compat.compositor_group(scene)
setup_img = tree.nodes["Starbow Map"].image.filepath
setup_state = snapshot()
cam.starbow.live = True
s = op_live.session_for(scene)
r["setup_live_steps"] = live_steps(s)
r["setup_live_tree_same"] = compat.compositor_group(scene) == tree
r["setup_live_img"] = tree.nodes["Starbow Map"].image.filepath != setup_img
cam.starbow.live = False
after = snapshot()
r["setup_after_off"] = [tree.nodes["Starbow Map"].image.filepath == setup_img,
                        "starbow_preview" in tree,
                        {k: [setup_state[k], after[k]] for k in setup_state
                         if setup_state[k] != after[k]}]

# Saving with Live on saves the scene without Live's tree.
scene.frame_set(1)
bpy.ops.starbow.remove_compositor()
cam.starbow.live = True
s = op_live.session_for(scene)
live_steps(s)
saved = os.path.join(os.path.dirname(sys.argv[1]), "saved_live.blend")
bpy.ops.wm.save_as_mainfile(filepath=saved, copy=True)
r["tree_after_save"] = compat.compositor_group(scene) is not None and \
    "starbow_compositor" in compat.compositor_group(scene)
cam.starbow.live = False
starbow.unregister()
report(**r)
'''

RELOAD = r'''
def registered_live():
    import starbow  # after the check without it: with Starbow the property is still there
    starbow.register()
    return bpy.context.scene.camera.starbow.live

bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
scene = bpy.context.scene
report(groups=[g.name for g in bpy.data.node_groups],
       compositor=[g.name for g in __import__("starbow.addon.blender.compat",
                                              fromlist=["x"]).compositor_groups(scene)],
       traceback=False, live=registered_live())
'''


@pytest.fixture(scope="module")
def live(scenes, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("live")
    shutil.copy(scenes / "sky.blend", tmp / "sky.blend")
    r, p = run_script(tmp, "live", LIVE, tmp / "sky.blend")
    return r, p, tmp


def close(a, b, tol=1e-5):
    return all(abs(x - y) <= tol for x, y in zip(a, b))


def test_live_captures_face_by_face_from_the_camera(live):
    r = live[0]
    assert r["session"]
    assert r["first_steps"] == ["face"] * 5 + ["done"]  # one cube face per tick
    assert len(r["first_renders"]) == 6
    # Between two faces the scene is the user's: camera, frame, render settings, light groups.
    assert r["between"] == [[]] * 6
    assert r["first"]["face"] == 16 and r["first"]["frame"] == 1
    assert close(r["first"]["observer"], r["first"]["cam"])
    assert r["first"]["path"] == r["first"]["map_prop"]
    assert "live_" in r["first"]["path"]
    assert "1 sample" in r["status"] and "16-px" in r["status"]


def test_frame_changes_and_camera_moves_recapture(live):
    r = live[0]
    for name in ("frame2", "moved", "newest"):
        m = r[name]
        assert close(m["observer"], m["cam"]), name
    assert r["frame2_steps"][-1] == "done" and r["frame2_renders"] == 6
    assert r["frame2"]["frame"] == 2
    assert not close(r["frame2"]["observer"], r["first"]["observer"])
    assert r["moved_steps"] == ["face"] * 5 + ["done"]
    assert r["moved"]["observer"][0] == pytest.approx(r["frame2"]["observer"][0] + 1.5,
                                                      abs=1e-5)
    assert r["moved"]["path"] != r["frame2"]["path"]


def test_a_newer_request_cancels_an_older_one(live):
    r = live[0]
    assert r["old_steps"] == ["face", "face"]
    assert r["dropped"] == 1
    assert r["new_steps"] == ["face"] * 5 + ["done"]  # all six faces of the new position
    assert not r["old_indexed"] and not r["old_file"]  # the old map was never finished
    assert r["newest"]["frame"] == 3


def test_scrubbing_back_reuses_the_cached_map(live):
    r = live[0]
    assert r["back_steps"] == ["cached"]
    assert r["back_renders"] == 0
    assert r["back"]["path"] == r["moved"]["path"]
    assert r["handler_frame3"] and r["handler_frame2"]  # frame changes alone switch maps
    # An edit of the scene (another object moved) is not served from the stale cache.
    assert r["edited_steps"][-1] == "done" and r["edited_renders"] == 6
    assert r["edited_path_differs"]


def test_preview_range_fills_one_map_per_frame(live):
    r = live[0]
    assert sorted(r["range_made"] + r["range_reused"]) == [1, 2, 3]
    assert r["range_new_entries"] == len(r["range_made"])
    assert r["range_renders"] == 6 * len(r["range_made"])
    assert r["range_frame_after"]
    for f, (observer, cam, frame) in r["range_maps"].items():
        assert close(observer, cam), f
        assert frame == int(f)


def test_preview_range_esc_keeps_what_was_done(live):
    r = live[0]
    assert r["esc_running"] == ["RUNNING_MODAL"]
    assert r["esc_other_event"] == ["PASS_THROUGH"]
    assert r["esc"] == ["CANCELLED"]
    assert r["esc_made"] == [1]
    assert r["esc_kept"] == [True, False, False, False]
    assert not r["esc_partial_indexed"] and not r["esc_partial_file"]
    assert r["esc_range_free"] and r["esc_frame_after"]


def test_live_off_restores_every_setting(live):
    r = live[0]
    assert not r["session_after_off"]
    assert r["changed_after_off"] == {}
    assert r["live_files"] >= 5
    assert r["setup"] == ["FINISHED"]
    assert r["setup_live_steps"][-1] in ("done", "cached")
    assert r["setup_live_tree_same"] and r["setup_live_img"]
    assert r["setup_after_off"] == [True, False, {}]


def test_saved_with_live_on_opens_without_starbow(live, tmp_path):
    r, p, tmp = live
    assert r["tree_after_save"]  # Live shows its tree again after saving
    assert "Traceback" not in p.stderr
    got, p2 = run_script(tmp_path, "reload", RELOAD, tmp / "saved_live.blend")
    assert not [g for g in got["groups"] if g.startswith("Starbow")]
    assert got["compositor"] == r["before"]["group"]
    assert got["live"] is True  # only the property says Live was on
    assert "Traceback" not in p2.stderr
