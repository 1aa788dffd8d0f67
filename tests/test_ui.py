"""The artists' workflow in Blender: operators, the relativistic compositor and its drivers,
reload safety with and without the extension, and keyframed velocity through the command line.

Each Blender session runs in a subprocess (a fresh bpy, like a new Blender): the scripts below
(:func:`support.run.run_script`, after its PRELUDE) print one ``REPORT {json}`` line that the
tests check.  Scenes are tiny (32×24 output, 16 px
cube faces, 1 sample, Cycles).
"""

import math
import re
import shutil

import numpy as np
import pytest

from support.images import read_rgb
from support.run import gpu_compositor_probe, run_script, starbow


# ---------------------------------------------------------------------------------------------
# Registration
# ---------------------------------------------------------------------------------------------

REGISTER = '''
import starbow
OPS = ("setup_compositor", "remove_compositor", "bake", "render_image", "render_animation")

def state():
    return dict(props=hasattr(bpy.types.Object, "starbow"),
                panel=hasattr(bpy.types, "STARBOW_PT_camera"),
                ops=[hasattr(bpy.types, f"STARBOW_OT_{o}") for o in OPS])

r = {}
starbow.register(); r["first"] = state()
starbow.unregister(); r["unregistered"] = state()
starbow.register(); r["again"] = state()
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
r["poll"] = {o: getattr(bpy.ops.starbow, o).poll() for o in OPS}
r["motion_velocity"] = list(bpy.context.scene.camera.starbow.motion_velocity)
starbow.unregister(); r["end"] = state()
report(**r)
'''


def test_register_unregister_register(scenes, tmp_path):
    r, p = run_script(tmp_path, "register", REGISTER, scenes / "sky.blend")
    for key in ("first", "again"):
        assert r[key] == {"props": True, "panel": True, "ops": [True] * 5}, key
    for key in ("unregistered", "end"):
        assert r[key] == {"props": False, "panel": False, "ops": [False] * 5}, key
    assert all(r["poll"].values()), r["poll"]
    assert r["motion_velocity"] == [0.0, 0.0, 0.0]
    assert "Traceback" not in p.stderr


# ---------------------------------------------------------------------------------------------
# Error paths: one line, CANCELLED, nothing written
# ---------------------------------------------------------------------------------------------

ERRORS = '''
import starbow
starbow.register()
d = sys.argv[1]
out = sys.argv[2]
r = {}
bpy.ops.wm.open_mainfile(filepath=os.path.join(d, "nocam.blend"))
bpy.context.scene.render.filepath = os.path.join(out, "f_####")
for op in ("setup_compositor", "bake", "render_image", "render_animation"):
    r["nocam_" + op] = op_error(getattr(bpy.ops.starbow, op))
r["nothing_to_remove"] = op_error(bpy.ops.starbow.remove_compositor)
bpy.ops.wm.open_mainfile(filepath=os.path.join(d, "ortho.blend"))
bpy.context.scene.render.filepath = os.path.join(out, "f_####")
r["ortho"] = op_error(bpy.ops.starbow.setup_compositor)
bpy.ops.wm.open_mainfile(filepath=os.path.join(d, "workbench.blend"))
bpy.context.scene.render.filepath = os.path.join(out, "f_####")
r["workbench"] = op_error(bpy.ops.starbow.render_animation)
bpy.ops.wm.open_mainfile(filepath=os.path.join(d, "sky.blend"))
scene = bpy.context.scene
scene.render.filepath = os.path.join(out, "f_####")
blocker = os.path.join(out, "blocker")
open(blocker, "w").close()
scene.render.filepath = os.path.join(blocker, "f_####")
r["unwritable"] = op_error(bpy.ops.starbow.render_image)
os.remove(blocker)
report(**r)
'''


def test_errors_report_one_line_and_cancel(scenes, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    r, p = run_script(tmp_path, "errors", ERRORS, scenes, out)
    expect = {"nocam_setup_compositor": "no camera", "nocam_bake": "no camera",
              "nocam_render_image": "no camera", "nocam_render_animation": "no camera",
              "nothing_to_remove": "no Starbow Compositor", "ortho": "orthographic",
              "workbench": "Render Engine",
              "unwritable": "cannot write"}
    for key, pattern in expect.items():
        msg, result = r[key]
        assert result == "raised", (key, msg)  # bpy.ops raises on an ERROR report + CANCELLED
        lines = [l for l in msg.splitlines() if l.strip()]
        assert len(lines) == 1 and lines[0].startswith("Error: "), (key, msg)
        assert pattern in lines[0], (key, msg)
        assert "Traceback" not in msg and "internal error" not in msg, (key, msg)
    assert "Traceback" not in p.stderr
    assert [f.name for f in out.rglob("*")] == [], "an error path wrote files"


# ---------------------------------------------------------------------------------------------
# The panel's |β|/γ line and limit warning; Bake's success path; the limited-velocity warning
# ---------------------------------------------------------------------------------------------

PANEL_BAKE = '''
import starbow
from starbow.addon.blender import cache
from starbow.addon.core.radiance_map import RadianceMap
from starbow.addon.ui import panel

blend, out = sys.argv[1], sys.argv[2]
starbow.register()
bpy.ops.wm.open_mainfile(filepath=blend)
scene = bpy.context.scene
exr_output(scene)
cam = scene.camera
s = cam.starbow
s.face_size, s.samples = 16, 1
r = {}

class Layout:
    """Records the labels the panel draws; everything else it calls does nothing."""
    def __init__(self, log):
        self.log = log
    def __getattr__(self, name):
        return lambda *a, **k: None
    def box(self, **k):
        return self
    def row(self, **k):
        return self
    def column(self, **k):
        return self
    def label(self, text="", icon="NONE", **k):
        self.log.append([text, icon])

class PanelContext:
    def __init__(self):
        self.scene, self.object, self.camera = scene, cam, cam.data

def draw():
    log = []
    stub = type("PanelStub", (), {})()
    stub.layout = Layout(log)
    panel.STARBOW_PT_camera.draw(stub, PanelContext())
    return log

s.velocity_mode = "WORLD"
s.velocity = (0.0, 0.6, 0.0)
r["panel_06"] = draw()
s.velocity = (0.9, 0.9, 0.0)  # each component allowed, |β| = 1.27, set directly: refused
r["panel_refused"] = draw()
cam.keyframe_insert("starbow.velocity", frame=1)  # keyed: limited radially, with a warning
r["panel_limited"] = draw()
cam.animation_data_clear()

# Bake: a map of the current frame in //starbow_cache/, then the same map again.
s.velocity = (0.0, 0.5, 0.0)
print("BAKE 1", flush=True)
r["bake"] = sorted(bpy.ops.starbow.bake())
print("BAKE 2", flush=True)
r["bake_again"] = sorted(bpy.ops.starbow.bake())
print("BAKE END", flush=True)
folder = cache.cache_dir_for(scene)
r["cache_folder"] = folder
maps = sorted(f for f in os.listdir(folder) if f.endswith(".exr"))
r["maps"] = maps
m = RadianceMap.load(os.path.join(folder, maps[0]))
r["map"] = [m.frame, m.face_size, list(m.temperatures)]

# A render whose velocity was set above the limit is refused (nothing written); one whose
# keyed velocity had to be limited says so.
s.velocity = (0.9, 0.9, 0.0)
scene.render.filepath = os.path.join(out, "lim_####")
print("RENDER REFUSED", flush=True)
r["render_refused"] = op_error(bpy.ops.starbow.render_image)
r["files_refused"] = sorted(os.listdir(out))
cam.keyframe_insert("starbow.velocity", frame=1)
print("RENDER LIMITED", flush=True)
r["render_limited"] = sorted(bpy.ops.starbow.render_image())
print("RENDER END", flush=True)
r["files"] = sorted(os.listdir(out))
report(**r)
'''


def test_panel_bake_and_the_limited_velocity_warning(scenes, tmp_path):
    shutil.copy(scenes / "sky.blend", tmp_path / "sky.blend")
    out = tmp_path / "out"
    out.mkdir()
    r, p = run_script(tmp_path, "panel", PANEL_BAKE, tmp_path / "sky.blend", out)
    text = p.stdout + p.stderr
    # The panel: |β| and γ for the current frame, and the warning only when limited.
    assert ["|β| = 0.600000   γ = 1.2500", "NONE"] in r["panel_06"]
    assert not any("Limited" in t for t, _ in r["panel_06"])
    # Set directly above the limit: the one message, no |β| line; keyed: limited, and said.
    refused = "'Camera': |velocity| = 1.273 is above the limit 0.9999"
    assert [refused, "ERROR"] in r["panel_refused"], r["panel_refused"]
    assert not any(t.startswith("|β|") for t, _ in r["panel_refused"])
    g = 1 / math.sqrt((1 - 0.9999) * (1 + 0.9999))
    assert [f"|β| = 0.999900   γ = {g:.4f}", "NONE"] in r["panel_limited"]
    assert ["At this frame the keyed velocity reaches c; limited to |β| = 0.9999",
            "ERROR"] in r["panel_limited"]
    # Bake: the map of frame 1 at the panel's face size, cached next to the .blend; the
    # second bake reuses it.
    assert r["bake"] == ["FINISHED"] and r["bake_again"] == ["FINISHED"]
    assert r["cache_folder"] == str(tmp_path / "starbow_cache" / "sky")
    # The sky scene has no animation: its map is filed for every frame (cache.scene_is_static).
    assert r["maps"] and all(n.startswith("frame_static_") for n in r["maps"])
    frame_no, face, temps = r["map"]
    assert frame_no == 1 and face == 16 and 5900.0 in temps
    first = text[text.index("BAKE 1"):text.index("BAKE 2")]
    second = text[text.index("BAKE 2"):text.index("BAKE END")]
    assert "Baked frame 1:" in first and "(cached)" not in first, first
    assert "Baked frame 1:" in second and "(cached)" in second, second
    # The renders: refused with the one message and no file; written with the warning that
    # the keyed velocity was limited.
    assert [m.strip() for m in r["render_refused"]] == [f"Error: {refused}", "raised"]
    assert r["files_refused"] == []
    assert r["render_limited"] == ["FINISHED"] and r["files"] == ["lim_0001.exr"]
    rendered = text[text.index("RENDER LIMITED"):text.index("RENDER END")]
    assert "frame 1: 'Camera': the keyed velocity reaches c; limited to |β| = 0.9999" \
        in rendered, rendered


# ---------------------------------------------------------------------------------------------
# One session: set-up, drivers, preview without re-rendering, the render operators, save
# ---------------------------------------------------------------------------------------------

SESSION = '''
import starbow
from starbow.addon.blender import camera_bridge, pipeline, props
from starbow.addon.ui import op_render
from starbow.addon.blender import compositor_setup as osc
from starbow.node_groups import lens

blend, out = sys.argv[1], sys.argv[2]
starbow.register()
bpy.ops.wm.open_mainfile(filepath=blend)
scene = bpy.context.scene
cam = scene.camera
scene.frame_start, scene.frame_end = 1, 3
exr_output(scene)
s = cam.starbow
s.face_size, s.samples = 16, 1
mine = bpy.data.node_groups.new("My Compositor", "CompositorNodeTree")
scene.compositing_node_group = mine  # the artist's own compositor: set-up must keep it
s.velocity = (0.0, 0.0, 0.0)
cam.keyframe_insert("starbow.velocity", frame=1)
s.velocity = (0.3, 0.6, 0.0)
cam.keyframe_insert("starbow.velocity", frame=3)
fc_x = osc._channelbag(cam).fcurves.find("starbow.velocity", index=0)
for k in fc_x.keyframe_points:
    k.interpolation = "LINEAR"  # x linear, y Bezier (the default)
scene.frame_set(1)
r = {}
renders = []
bpy.app.handlers.render_pre.append(lambda sc, *a: renders.append(sc.camera.name))

r["setup"] = sorted(bpy.ops.starbow.setup_compositor())
r["capture_renders_in_setup"] = len(renders)
tree = scene.compositing_node_group
node = tree.nodes["Starbow Lens"]
mapnode = tree.nodes["Starbow Map"]
r["tree"] = tree.name
r["precision"] = scene.render.compositor_precision
r["previous"] = scene[osc.PREVIOUS_KEY].name
r["map"] = dict(layer=mapnode.layer, outputs=[o.name for o in mapnode.outputs],
                filepath=mapnode.image.filepath,
                exists=os.path.isfile(bpy.path.abspath(mapnode.image.filepath)))
r["lut_packed"] = tree.nodes["Starbow LUT"].image.packed_file is not None
r["canvas"] = list(tree.nodes["Starbow Canvas"].image.size)
r["drivers"] = [[tree.path_resolve(fc.data_path.rsplit(".", 1)[0]).name, fc.array_index,
                 fc.driver.expression, fc.driver.is_simple_expression, fc.driver.is_valid]
                for fc in tree.animation_data.drivers]
r["beta"], r["beta_expected"] = {}, {}
for f in (1, 2, 3):
    scene.frame_set(f)
    r["beta"][f] = list(node.inputs["Beta"].default_value)
    r["beta_expected"][f] = list(props.evaluate_velocity(scene, cam).beta)

# The preview: F12 runs only the compositor, from the baked map.
scene.frame_set(3)
renders.clear()
a3 = f12(scene, os.path.join(out, "f12_3.exr"))
r["renders_f12"] = list(renders)
res = pipeline.render_frame(scene, 3, os.path.join(out, "pipeline_3.exr"),
                            pipeline.FrameSettings(face_size=16, samples=1))
p3 = read_rgb(os.path.join(out, "pipeline_3.exr"))
r["f12_vs_pipeline"] = float(np.abs(a3 - p3).max() / p3.max())
for ob in scene.objects:
    if ob.type == "MESH":
        ob.hide_render = True  # a scene render would now be black
scene.frame_set(2)
renders.clear()
a2 = f12(scene, os.path.join(out, "f12_2_hidden.exr"))
r["renders_f12_hidden"] = list(renders)
r["f12_2_max"] = float(a2.max())
r["f12_2_vs_3"] = float(np.abs(a2 - a3).max() / a3.max())
s.exposure = 1.0
a2e = f12(scene, os.path.join(out, "f12_2_exposure.exr"))
r["exposure_driven"] = node.inputs["Exposure"].default_value
r["exposure_ratio"] = [float(a2e.max() / a2.max()), float(np.abs(a2e - 2 * a2).max() / a2e.max())]
s.exposure = 0.0
cam.rotation_euler.z += 0.3
cam.data.lens = 35.0
bpy.context.view_layer.update()
model = camera_bridge.camera_model(scene, cam)
r["rotation"] = [list(node.inputs["Rotation"].default_value),
                 list(lens.rotation_to_euler_xyz(np.array(cam.matrix_world.to_3x3())))]
r["plane"] = [[node.inputs[k].default_value for k in ("Scale X", "Scale Y", "Offset X",
                                                       "Offset Y")],
              list(model.plane_params())]
r["f12_rotated_differs"] = float(np.abs(f12(scene, os.path.join(out, "rot.exr")) - a2).max())
cam.rotation_euler.z -= 0.3
cam.data.lens = 50.0
for ob in scene.objects:
    ob.hide_render = False

# References for the reload tests, then save.
scene.frame_set(2)
f12(scene, os.path.join(out, "ref_f12_2.exr"))
scene.render.filepath = os.path.join(out, "op", "img_####")
r["render_image"] = sorted(bpy.ops.starbow.render_image())
r["frame_after_render_image"] = scene.frame_current
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(os.path.dirname(blend), "saved.blend"))

# The synchronous background path of the animation (and INVOKE_DEFAULT falls back to it).
scene.frame_start, scene.frame_end = 1, 2
scene.render.filepath = os.path.join(out, "anim", "f_####")
r["render_animation"] = sorted(bpy.ops.starbow.render_animation("INVOKE_DEFAULT"))
r["anim_files"] = sorted(os.listdir(os.path.join(out, "anim")))
a1, a2 = (read_rgb(os.path.join(out, "anim", f"f_000{f}.exr")) for f in (1, 2))
r["anim_frames_differ"] = float(np.abs(a1 - a2).max())
# Cancelling between frames keeps the finished frames and writes no more.
scene.render.filepath = os.path.join(out, "cancel", "c_####")
scene.frame_set(3)
# Driven through the modal handler itself (the bpy module has no window to send events): a
# timer tick renders frame 1, a mouse move passes through, Esc stops before frame 2.
class FakeWindowManager:
    removed = None
    def event_timer_remove(self, timer):
        self.removed = timer
class FakeContext:
    def __init__(self, scene):
        self.scene, self.window_manager = scene, FakeWindowManager()
        self.window = self.screen = self.workspace = None
class DrivenRender(op_render._RenderOperator):
    def __init__(self):
        self.reports = []
    def report(self, kind, message):
        self.reports.append([sorted(kind)[0], message])
    def frames(self, scene):
        return [1, 2]
class Event:
    def __init__(self, type, value="NOTHING", timer=None):
        self.type, self.value, self.timer = type, value, timer
ctx = FakeContext(scene)
op = DrivenRender()
op._job, op._progress = op._start(ctx)
op._timer = tick = object()
r["esc_steps"] = [sorted(op.modal(ctx, Event("TIMER", timer=tick))),
                  sorted(op.modal(ctx, Event("MOUSEMOVE"))),
                  sorted(op.modal(ctx, Event("ESC", "PRESS")))]
r["esc_reports"] = op.reports
r["esc_timer_removed"] = ctx.window_manager.removed is tick and op._timer is None
r["cancel_files"] = sorted(os.listdir(os.path.join(out, "cancel")))
r["frame_after_cancel"] = scene.frame_current
# Cancelled while a frame renders (Esc delivered mid-frame, or a handler calling
# RenderJob.cancel): that frame is dropped at its next step, its placeholder and temporaries
# go, nothing more is written, the frames before it stay.
scene.render.filepath = os.path.join(out, "midframe", "m_####")
scene.render.use_placeholder = True
class DrivenRender3(DrivenRender):
    def frames(self, scene):
        return [1, 2, 3]
class CancelInFrame2:
    def __init__(self, job, inner):
        self.job, self.inner, self.seen = job, inner, []
    def __call__(self, fraction, message):
        self.seen.append(message)
        if message.startswith("frame 2"):
            self.job.cancel()
        self.inner(fraction, message)
    def step_done(self, message):
        self.inner.step_done(message)
op = DrivenRender3()
op._job, op._progress = op._start(ctx)
op._job.progress = watch = CancelInFrame2(op._job, op._progress)
op._timer = tick = object()
r["mid_steps"] = [sorted(op.modal(ctx, Event("TIMER", timer=tick))),
                  sorted(op.modal(ctx, Event("TIMER", timer=tick)))]
r["mid_reports"] = op.reports
r["mid_files"] = sorted(os.listdir(os.path.join(out, "midframe")))
r["mid_seen"] = watch.seen
r["mid_leftover_objects"] = sorted(o.name for o in bpy.data.objects if o.name.startswith("Starbow"))
r["mid_step_after"] = op._job.step()
scene.render.use_placeholder = False

# A set-up that fails half-way reports one line and leaves the working one as it was.
working = scene.compositing_node_group
n_groups, n_images = len(bpy.data.node_groups), len(bpy.data.images)
real_add_drivers = osc.add_drivers
def boom(*a, **k):
    raise RuntimeError("simulated failure")
osc.add_drivers = boom
r["failed_setup"] = op_error(bpy.ops.starbow.setup_compositor)
osc.add_drivers = real_add_drivers
r["after_failed_setup"] = [scene.compositing_node_group == working, working.name,
                           len(bpy.data.node_groups) - n_groups,
                           len(bpy.data.images) - n_images]

# Along View: β = speed × the camera's view direction, following the rotation.
scene.frame_start, scene.frame_end = 1, 3
s.velocity_mode, s.speed = "VIEW", 0.7
r["setup_view"] = sorted(bpy.ops.starbow.setup_compositor())
node = scene.compositing_node_group.nodes["Starbow Lens"]
r["view"] = []
for rot in ((math.pi / 2, 0, 0), (1.2, 0.3, 0.5), (-0.4, 2.0, -1.1)):
    cam.rotation_euler = rot
    bpy.context.view_layer.update()
    r["view"].append([list(node.inputs["Beta"].default_value),
                      list(props.evaluate_velocity(scene, cam).beta)])
cam.rotation_euler = (math.pi / 2, 0, 0)

# Camera Motion: set-up keys motion_velocity per frame from the camera's animation.
s.velocity_mode, s.light_speed = "MOTION", 500.0
cam.location = (0, 0, 0)
cam.keyframe_insert("location", frame=1)
cam.location = (0, 10, 0)
cam.keyframe_insert("location", frame=3)
scene.frame_set(1)
r["setup_motion"] = sorted(bpy.ops.starbow.setup_compositor())
node = scene.compositing_node_group.nodes["Starbow Lens"]
bag = osc._channelbag(cam)
r["motion_keys"] = [len(bag.fcurves.find("starbow.motion_velocity", index=i).keyframe_points)
                    for i in range(3)]
r["motion"] = []
for f in (1, 2, 3):
    scene.frame_set(f)
    got = list(node.inputs["Beta"].default_value)
    r["motion"].append([got, list(props.evaluate_velocity(scene, cam, f).beta)])
r["trees"] = sorted(t.name for t in bpy.data.node_groups if osc.TAG in t)
r["lens_groups"] = sorted(t.name for t in bpy.data.node_groups if osc.PART_TAG in t)
from starbow.addon.blender import cache
r["map_files"] = sorted(n for n in os.listdir(cache.cache_dir_for(scene))
                        if n.startswith("compositor_"))
r["map_in_use"] = os.path.basename(
    bpy.path.abspath(scene.compositing_node_group.nodes["Starbow Map"].image.filepath))
r["previous_after_resetup"] = scene[osc.PREVIOUS_KEY].name

r["remove"] = sorted(bpy.ops.starbow.remove_compositor())
r["after_remove"] = dict(
    group=scene.compositing_node_group.name if scene.compositing_node_group else None,
    precision=scene.render.compositor_precision,
    previous_key=osc.PREVIOUS_KEY in scene,
    left=[i.name for i in list(bpy.data.images) + list(bpy.data.node_groups)
          if osc.TAG in i or osc.PART_TAG in i])
report(**r)
'''


@pytest.fixture(scope="module")
def session(scenes, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ui_session")
    shutil.copy(scenes / "sky.blend", tmp / "sky.blend")
    out = tmp / "out"
    out.mkdir()
    r, p = run_script(tmp, "session", SESSION, tmp / "sky.blend", out)
    return r, p, tmp, out


def smoothstep(t):
    return 3 * t * t - 2 * t ** 3


def test_setup_builds_the_compositor(session):
    r, p, tmp, out = session
    assert r["setup"] == ["FINISHED"]
    assert r["capture_renders_in_setup"] == 6  # one cube-face capture of the current frame
    assert r["tree"] == "Starbow Compositor"
    assert r["precision"] == "FULL"  # the viewport compositor would use half floats
    assert r["previous"] == "My Compositor"
    m = r["map"]
    assert m["layer"] == "Starbow" and m["exists"]
    assert {"T3500", "T5900"} <= set(m["outputs"])
    assert m["filepath"].startswith("//starbow_cache/"), m["filepath"]  # relative to the .blend
    assert r["lut_packed"]
    assert r["canvas"] == [32, 24]


def test_drivers_are_simple_expressions(session):
    drivers = session[0]["drivers"]
    driven = sorted({(name, index) for name, index, *_ in drivers})
    assert driven == sorted([("Beta", 0), ("Beta", 1), ("Beta", 2), ("Rotation", 0),
                             ("Rotation", 1), ("Rotation", 2), ("Exposure", 0), ("Scale X", 0),
                             ("Scale Y", 0), ("Offset X", 0), ("Offset Y", 0)])
    for name, index, expr, simple, valid in drivers:
        # Simple expressions run without Python ("Auto Run Python Scripts" may stay off).
        assert simple and valid, (name, expr)


def test_driven_beta_follows_the_keyframes(session):
    r = session[0]
    for f in (1, 2, 3):
        t = (f - 1) / 2
        expected = [0.3 * t, 0.6 * smoothstep(t), 0.0]  # x linear, y Bezier (auto-clamped)
        assert r["beta"][str(f)] == pytest.approx(expected, abs=1e-6), f
        assert r["beta"][str(f)] == pytest.approx(r["beta_expected"][str(f)], abs=1e-6), f


def test_preview_updates_without_rendering_the_scene(session):
    r = session[0]
    # F12 with the Starbow Compositor equals Starbow's own render of the frame ...
    assert r["f12_vs_pipeline"] < 1e-5
    # ... is one render of the scene's camera (no capture: the capture renders through a
    # temporary "Starbow capture" camera) ...
    assert r["renders_f12"] == ["Camera"] and r["renders_f12_hidden"] == ["Camera"]
    # ... comes from the baked map: with every object hidden it still shows the scene ...
    assert r["f12_2_max"] > 0.05
    # ... and follows β (frames 2 and 3 have different keyed β), exposure and rotation.
    assert r["f12_2_vs_3"] > 0.01
    assert r["exposure_driven"] == 1.0
    assert r["exposure_ratio"][0] == pytest.approx(2.0, rel=1e-5)
    assert r["exposure_ratio"][1] < 1e-5
    got, want = r["rotation"]
    assert got == pytest.approx(want, abs=1e-6)
    got, want = r["plane"]
    assert got == pytest.approx(want, rel=1e-6)
    assert r["f12_rotated_differs"] > 0.01


def test_view_and_motion_modes(session):
    r = session[0]
    assert r["setup_view"] == ["FINISHED"] and r["setup_motion"] == ["FINISHED"]
    for got, want in r["view"]:
        assert np.linalg.norm(want) == pytest.approx(0.7)
        assert got == pytest.approx(want, abs=1e-6)
    assert r["motion_keys"] == [3, 3, 3]
    for got, want in r["motion"]:
        assert got == pytest.approx(want, abs=1e-6)
    assert max(abs(g[0][1]) for g in r["motion"]) > 0.1  # the camera does move
    # Set-up again replaces its tree; the artist's compositor stays the one to go back to.
    assert r["trees"] == ["Starbow Compositor"]
    assert r["lens_groups"] == ["Starbow Compositor Lens"]
    assert r["previous_after_resetup"] == "My Compositor"
    # Each set-up keeps its own copy of the map (named by content), the newest few only.
    assert r["map_in_use"] in r["map_files"] and 1 <= len(r["map_files"]) <= 5
    assert r["remove"] == ["FINISHED"]
    assert r["after_remove"] == {"group": "My Compositor", "precision": "AUTO",
                                 "previous_key": False, "left": []}


def test_failed_setup_keeps_the_working_one(session):
    r = session[0]
    msg, result = r["failed_setup"]
    assert result == "raised" and len(msg.strip().splitlines()) == 1, msg
    assert "simulated failure" in msg and "Traceback" not in msg
    assert r["after_failed_setup"] == [True, "Starbow Compositor", 0, 0]


def test_render_operators_write_frames(session):
    r, p, tmp, out = session
    assert r["render_image"] == ["FINISHED"]
    assert (out / "op" / "img_0002.exr").is_file()
    assert r["frame_after_render_image"] == 2
    assert r["render_animation"] == ["FINISHED"]
    assert r["anim_files"] == ["f_0001.exr", "f_0002.exr"]
    assert r["anim_frames_differ"] > 0.01  # keyed β: 0 at frame 1, (0.15, 0.3, 0) at frame 2
    # The synchronous path prints Starbow's progress line per frame on stderr.
    assert re.search(r"starbow: \[1/2\] frame 1: β = \(0\.0000, 0\.0000, 0\.0000\)", p.stderr)
    assert re.search(r"starbow: \[2/2\] frame 2: β = \(0\.1500, 0\.3000, 0\.0000\)", p.stderr)
    # Cancelled after one frame: that frame is kept, nothing else written, frame restored.
    assert r["esc_steps"] == [["RUNNING_MODAL"], ["PASS_THROUGH"], ["CANCELLED"]]
    assert r["esc_reports"] == [["WARNING", "Starbow render cancelled: 1 of 2 frame(s) written "
                                            "and kept"]]
    assert r["esc_timer_removed"]
    assert r["cancel_files"] == ["c_0001.exr"]
    assert r["frame_after_cancel"] == 3
    # Cancelled while frame 2 renders: dropped at its next step (before its composite), no
    # placeholder, claim or temporary of it; frame 1 kept; nothing rendered after.
    assert r["mid_steps"] == [["RUNNING_MODAL"], ["CANCELLED"]]
    assert r["mid_reports"] == [["WARNING", "Starbow render cancelled: 1 of 3 frame(s) written "
                                            "and kept"]]
    assert r["mid_files"] == ["m_0001.exr"], r["mid_files"]
    assert "frame 2: capture" in r["mid_seen"], r["mid_seen"]  # cancelled inside frame 2
    assert r["mid_leftover_objects"] == []
    assert r["mid_step_after"] is None
    assert not list(out.rglob(".starbow-*")), "temporary files left behind"


# ---------------------------------------------------------------------------------------------
# Reload: with the extension (registered before loading) and without it
# ---------------------------------------------------------------------------------------------

RELOAD = '''
with_addon = sys.argv[3] == "with"
if with_addon:
    import starbow
    starbow.register()
blend, out = sys.argv[1], sys.argv[2]
# use_scripts=False: "Auto Run Python Scripts" off; simple-expression drivers still run.
bpy.ops.wm.open_mainfile(filepath=blend, load_ui=False, use_scripts=False)
scene = bpy.context.scene
exr_output(scene)
tree = scene.compositing_node_group
node = tree.nodes["Starbow Lens"]
scene.frame_set(2)
r = dict(tree=tree.name, has_props=hasattr(bpy.types.Object, "starbow"),
         beta=list(node.inputs["Beta"].default_value),
         rotation=list(node.inputs["Rotation"].default_value),
         drivers_valid=[fc.driver.is_valid for fc in tree.animation_data.drivers],
         fallback_used={})
for fc in tree.animation_data.drivers:
    for v in fc.driver.variables:
        if v.type == "SINGLE_PROP":
            key = "starbow" if v.targets[0].data_path.startswith("starbow.") else "camera"
            r["fallback_used"].setdefault(key, set()).add(v.targets[0].is_fallback_used)
r["fallback_used"] = {k: sorted(v) for k, v in r["fallback_used"].items()}
a = f12(scene, os.path.join(out, f"reload_{sys.argv[3]}.exr"))
ref = read_rgb(os.path.join(out, "ref_f12_2.exr"))
r["f12_vs_saved"] = float(np.abs(a - ref).max() / ref.max())
r["f12_finite_max"] = [bool(np.isfinite(a).all()), float(a.max())]
if with_addon:
    scene.render.filepath = os.path.join(out, "reload", "img_####")
    r["render_image"] = sorted(bpy.ops.starbow.render_image())
    b = read_rgb(os.path.join(out, "reload", "img_0002.exr"))
    c = read_rgb(os.path.join(out, "op", "img_0002.exr"))
    r["render_vs_saved"] = float(np.abs(b - c).max() / c.max())
report(**r)
'''


def test_reload_with_the_extension_gives_the_same_pixels(session):
    _, _, tmp, out = session
    r, p = run_script(tmp, "reload_with", RELOAD, tmp / "saved.blend", out, "with")
    assert r["tree"] == "Starbow Compositor" and r["has_props"]
    assert r["beta"] == pytest.approx([0.15, 0.6 * smoothstep(0.5), 0.0], abs=1e-6)
    assert all(r["drivers_valid"])
    assert r["fallback_used"] == {"starbow": [False], "camera": [False]}
    assert r["f12_vs_saved"] == 0.0  # the compositor: bit for bit
    assert r["render_image"] == ["FINISHED"]
    assert r["render_vs_saved"] < 1e-5  # a new capture in a new session: the same image
    assert "Traceback" not in p.stderr


def test_reload_without_the_extension_renders_at_rest(session):
    _, _, tmp, out = session
    r, p = run_script(tmp, "reload_without", RELOAD, tmp / "saved.blend", out, "without")
    assert not r["has_props"]
    # The velocity and exposure variables fall back to 0 (β = 0, the baked map at rest); the
    # rotation still follows the camera; F12 renders a finite image without errors.
    assert r["beta"] == [0.0, 0.0, 0.0]
    assert r["rotation"] == pytest.approx([math.pi / 2, 0.0, 0.0], abs=1e-6)
    assert all(r["drivers_valid"])
    # Only the starbow.* variables fall back (lens, sensor and shift still resolve).
    assert r["fallback_used"] == {"starbow": [True], "camera": [False]}
    assert r["f12_finite_max"][0] and r["f12_finite_max"][1] > 0.05
    assert r["f12_vs_saved"] > 0.01  # not the moving view, of course
    assert "Traceback" not in p.stderr and "Error" not in p.stderr


# ---------------------------------------------------------------------------------------------
# The command line follows keyframed velocity, and the optics core predicts the pixels
# ---------------------------------------------------------------------------------------------

KEYED_SCENE = '''
import starbow
starbow.register()
src, dst = sys.argv[1], sys.argv[2]
bpy.ops.wm.open_mainfile(filepath=src)
scene = bpy.context.scene
cam = scene.camera
for ob in list(scene.objects):
    if ob.type == "MESH" and "Cube" in ob.name:
        bpy.data.objects.remove(ob)  # only the sky is left: uniform 5900 K all round
nt = bpy.data.materials["Sky 5900K"].node_tree
em = next(n for n in nt.nodes if n.type == "EMISSION")
for link in list(em.inputs["Strength"].links):
    nt.links.remove(link)
em.inputs["Strength"].default_value = 1.0
cam.starbow.velocity = (0.0, 0.0, 0.0)
cam.keyframe_insert("starbow.velocity", frame=0)
cam.starbow.velocity = (0.3, 0.6, 0.0)
cam.keyframe_insert("starbow.velocity", frame=3)
ad = cam.animation_data
from bpy_extras import anim_utils
bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
for k in bag.fcurves.find("starbow.velocity", index=0).keyframe_points:
    k.interpolation = "LINEAR"
bpy.ops.wm.save_as_mainfile(filepath=dst)
report(ok=True)
'''


def test_cli_render_follows_keyframed_velocity(scenes, tmp_path):
    from starbow.addon.core import colorspaces, spectra

    run_script(tmp_path, "keyed", KEYED_SCENE, scenes / "sky.blend", tmp_path / "keyed.blend")
    out = tmp_path / "out" / "k_####.exr"
    p = starbow("render", tmp_path / "keyed.blend", "--output", out, "--frames", "1-2",
                "--face-size", "16", "--samples", "1", timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    betas = {}
    for m in re.finditer(r"frame (\d+): β = \(([-\d.]+), ([-\d.]+), ([-\d.]+)\)", p.stderr):
        betas[int(m.group(1))] = [float(m.group(k)) for k in (2, 3, 4)]
    assert sorted(betas) == [1, 2], p.stderr
    centre = {}
    for f in (1, 2):
        t = f / 3  # keys at frames 0 and 3
        assert betas[f] == pytest.approx([0.3 * t, 0.6 * smoothstep(t), 0.0], abs=1e-4), f
        rgb = read_rgb(tmp_path / "out" / f"k_000{f}.exr")
        centre[f] = rgb[11:13, 15:17].mean(axis=(0, 1))  # the 2×2 pixels round the centre
    # The centre looks along +Y; in a uniform 5900 K sky it sees Planck(5900 K / D) with
    # D = γ (1 − β·ŷ), whatever the aberration: the ratio of the two frames per channel is
    # X(D2) / X(D1), X the working-space RGB of the Planck spectrum (searchlight included).
    m = colorspaces.xyz_to_rgb_matrix("Linear Rec.709")

    def x_of(beta):
        b = np.asarray(beta)
        d = (1 - b[1]) / math.sqrt(1 - b @ b)
        return spectra.planck_xyz(np.array([5900.0 / d]))[0] @ m.T

    exact = {f: [0.3 * f / 3, 0.6 * smoothstep(f / 3), 0.0] for f in (1, 2)}
    predicted = x_of(exact[2]) / x_of(exact[1])
    assert predicted.min() > 2  # a strong effect: the test can tell
    assert centre[2] / centre[1] == pytest.approx(predicted, rel=0.03)


GPU = '''
import starbow
starbow.register()
bpy.ops.wm.open_mainfile(filepath=sys.argv[1], load_ui=False)
scene = bpy.context.scene
exr_output(scene)
scene.frame_set(2)
cpu = f12(scene, os.path.join(sys.argv[2], "cpu.exr"))
scene.render.compositor_device = "GPU"
gpu = f12(scene, os.path.join(sys.argv[2], "gpu.exr"))
report(diff=float(np.abs(gpu - cpu).max() / cpu.max()), gpu_max=float(gpu.max()))
'''


def test_gpu_compositor_evaluates_the_same_tree(session):
    """The viewport compositor is Blender's GPU compositor: the same tree on the GPU device
    (here Mesa's llvmpipe) gives the CPU's image.  Skipped only where a Starbow-free probe
    (tests/helpers/gpu_probe.py) finds no GPU compositor device."""
    _, _, tmp, out = session
    gpu_compositor_probe(out)
    r, _ = run_script(tmp, "gpu", GPU, tmp / "saved.blend", out)
    assert r["gpu_max"] > 0.05
    assert r["diff"] < 1e-4
