"""The adaptive capture in Blender: tiles as planned, agreement with the full capture end to end,
per-basis channels, restored scenes, the cache.

The scene for the comparisons is an emissive world whose colour is a known function of the
rest-frame direction (:func:`support.sky.sky`: detail in every direction), rendered
by Cycles with one sample and a tiny pixel filter, so every pixel is that function at its centre
and the exact answer of every frame is known in numpy.
"""

import dataclasses
import json
import math
import os

import bpy
import mathutils
import numpy as np
import pytest

from starbow.addon.blender import adaptive, cache, pipeline
from starbow.addon.core import capture_plan as cp
from starbow.addon.core import optics
from starbow.addon.core.camera import CameraModel
from support import compositor_harness as harness
from support import scenes
from support.images import read_rgb
from support.run import eevee_job, jobs_main
from support.sky import SKY_CURVATURE, VIEWS, look_at, rms
from support.sky import sky as field

W, H = 64, 48
MOTION = np.array([1.0, 0.0, 0.0])


def field_scene():
    sc = scenes.field_world_scene(filter_width=0.01, samples=1)
    sc.world.cycles.sampling_method = "NONE"  # no importance map to rebuild per render
    cam = sc.camera
    cam.location = (0.0, 0.0, 0.0)
    cam.data.lens = 35.0
    r = sc.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = W, H, 100
    return sc


def aim(sc, forward):
    sc.camera.matrix_world = mathutils.Matrix(look_at(forward).tolist()).to_4x4()
    bpy.context.view_layer.update()
    return pipeline.camera_bridge.camera_model(sc)


@pytest.fixture
def sky():
    return field_scene()


# --------------------------------------------------------------------------------------------
# Tiles are rendered as planned
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("speed, view", [(0.99, "sideways"), (0.9, "forward"),
                                         (0.6, "pole")])
def test_blender_renders_the_planned_tiles(sky, speed, view):
    """Blender's tiles (roll, off-axis shift, lens, resolution) are exactly the plan's camera
    models: the assembled map equals the one assembled from the field at their pixel centres."""
    model = aim(sky, VIEWS[view])
    plan = cp.plan_capture(model, speed * MOTION)
    # Planned tiles are centred on their texels; move each off-axis (larger, lens-shifted)
    # to test Blender's shift convention too: the texels stay inside.
    plan = dataclasses.replace(plan, tiles=tuple(
        dataclasses.replace(t, width=t.width + 8, height=t.height + 4,
                            center=(t.center[0] + 2.5 * t.pixel, t.center[1] - 1.5 * t.pixel))
        for t in plan.tiles))
    rm = adaptive.capture_adaptive_map(sky, plan, samples=1)
    expect = plan.assemble([field(t.camera_model().world_directions())
                            for t in plan.tiles])
    assert rm.method == "adaptive" and rm.combined.shape == expect.shape
    assert np.abs(rm.combined - expect).max() < 2e-4
    assert rm.info["tiles"] == len(plan.tiles)
    assert rm.info["pixel_ratio"] == plan.pixel_ratio
    assert set(rm.info["timings"]) >= {"setup", "render", "read", "stitch", "split", "total"}


# --------------------------------------------------------------------------------------------
# Adaptive against full, end to end (capture → compositor lens → file)
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("speed", [0.0, 0.6, 0.9, 0.99])
@pytest.mark.parametrize("view", ["forward", "sideways", "backward", "pole"])
def test_adaptive_and_full_agree(sky, tmp_path, speed, view):
    model = aim(sky, VIEWS[view])
    beta = speed * MOTION
    out = {}
    for mode in ("full", "adaptive"):
        settings = pipeline.FrameSettings(
            velocity=tuple(beta), capture=mode, effects="geometry", samples=1,
            face_size=W if mode == "full" else None, cache_dir=str(tmp_path.parent / "cache"))
        path = tmp_path / f"{mode}.exr"
        res = pipeline.render_frame(sky, 1, str(path), settings)
        out[mode] = read_rgb(path)
        assert out[mode].shape == (H, W, 3)
    exact = field(optics.obs_to_rest(model.world_directions(), beta))
    a, f = out["adaptive"], out["full"]
    plan = cp.plan_capture(model, beta)
    # the resampling errors (tests/test_capture_plan.py), plus float32 and Cycles' own rays
    bound_full = 2 * 2 * (2.0 / W) ** 2 * SKY_CURVATURE / 8 + 1e-3
    bound_adaptive = 2 * max(t.pixel for t in plan.tiles) ** 2 * SKY_CURVATURE / 8 + 1e-3
    assert np.abs(f - exact).max() <= bound_full
    assert np.abs(a - exact).max() <= bound_adaptive
    assert np.abs(a - f).max() <= bound_full + bound_adaptive
    if not (view == "forward" and speed >= 0.99):
        assert rms(a, exact) <= rms(f, exact) + 2e-5
    assert not res.warnings


def test_adaptive_lens_inputs(sky):
    model = aim(sky, VIEWS["sideways"])
    ctx = pipeline.frame_context(sky, 1, pipeline.FrameSettings(velocity=(0.6, 0.0, 0.0)))
    rmap, extra = pipeline.capture_map(ctx, pipeline.FrameSettings(samples=1))
    assert extra["Interpolation"] == "Bilinear"  # the map is read at its texel centres
    assert extra["Map Projection"] == "Perspective"
    assert extra["Map Beta"] == pytest.approx((0.6, 0.0, 0.0))
    assert rmap.combined.shape[1] == 2 * rmap.combined.shape[0] >= W
    assert model.width == W


def test_the_capture_setting_resolves():
    from types import SimpleNamespace

    from starbow.addon.blender import props

    bpy.utils.register_class(props.StarbowCameraSettings)
    try:  # cam.starbow.capture's default
        rna = props.StarbowCameraSettings.bl_rna.properties["capture"]
        assert rna.default == "auto"
    finally:
        bpy.utils.unregister_class(props.StarbowCameraSettings)
    # The capture is the shot's plan's (tests/test_shot_plan.py has every kind of shot): one
    # frame with the radiance-map method is adaptive with Cycles, full with Eevee.
    from starbow.addon.core import shot_plan as sp

    def capture(engine=sp.CYCLES, **kw):
        facts = sp.ShotFacts(engine=engine, frames=(1,), width=W, height=H, samples=1,
                             method=kw.pop("method", "cubemap"), **kw)
        return sp.plan_shot(facts).capture

    assert capture() == "adaptive"
    assert capture(sp.EEVEE) == "full"  # per-render overhead
    assert capture(face_size=64) == "full"  # faces mean full
    assert capture(capture="auto", face_size=64) == "full"  # --capture auto too
    assert capture(sp.EEVEE, capture="adaptive") == "adaptive"
    assert capture(capture="full") == "full"
    assert capture(method="auto", capture="adaptive") == "adaptive"  # a capture means a map
    with pytest.raises(pipeline.StarbowError, match="face-size"):
        pipeline.FrameSettings(capture="adaptive", face_size=64)


def test_engine_costs_and_the_faces_alternative():
    cam = CameraModel(W, H, lens=35.0, rotation=look_at(VIEWS["forward"]))
    cycles = adaptive.tile_cost("CYCLES", W * H)
    eevee = adaptive.tile_cost("BLENDER_EEVEE", W * H)
    assert cycles == cp.default_tile_cost(W * H) and eevee == adaptive.EEVEE_TILE_COST
    many = cp.plan_capture(cam, 0.99 * MOTION, tile_cost=eevee)
    assert len(many.tiles) > 6
    n, cost = adaptive.faces_alternative(many, eevee)
    # six faces fine enough for every tile's density, and cheaper by the planner's measure
    assert 2.0 / n <= min(t.pixel for t in many.tiles)
    assert cost < many.rendered_pixels + len(many.tiles) * eevee
    assert adaptive.faces_alternative(many, cycles) is None  # cheap calls: the tiles
    one = cp.plan_capture(aim_model(VIEWS["backward"]), 0.6 * MOTION, tile_cost=eevee)
    assert len(one.tiles) == 1 and adaptive.faces_alternative(one, eevee) is None


def aim_model(forward):
    return CameraModel(W, H, lens=35.0, rotation=look_at(forward))


def test_expensive_render_calls_fall_back_to_faces(sky, tmp_path, monkeypatch):
    """Where each render call costs more than the pixels (Eevee), the adaptive capture renders
    six faces at the plan's finest density: a full map, and as accurate as one."""
    model = aim(sky, VIEWS["forward"])
    beta = 0.9 * MOTION
    monkeypatch.setattr(adaptive, "tile_cost", lambda engine, px: adaptive.EEVEE_TILE_COST)
    plan = cp.plan_capture(model, beta, tile_cost=adaptive.EEVEE_TILE_COST)
    n = adaptive.faces_alternative(plan, adaptive.EEVEE_TILE_COST)[0]
    ctx = pipeline.frame_context(sky, 1, pipeline.FrameSettings(velocity=tuple(beta)))
    rmap, extra = pipeline.capture_map(ctx, pipeline.FrameSettings(samples=1,
                                                                   cache_dir=str(tmp_path)))
    assert extra == {} and rmap.method != "adaptive"
    assert rmap.width == 4 * n and rmap.info["adaptive_choice"]["faces"] == n
    path = tmp_path / "o.exr"
    res = pipeline.render_frame(sky, 1, str(path), pipeline.FrameSettings(
        velocity=tuple(beta), method="cubemap", effects="geometry", samples=1,
        cache_dir=str(tmp_path)))
    assert res.cache_hit  # the same faces, from the cache
    exact = field(optics.obs_to_rest(model.world_directions(), beta))
    bound_full = 2 * 2 * (2.0 / n) ** 2 * SKY_CURVATURE / 8 + 1e-3
    assert np.abs(read_rgb(path) - exact).max() <= bound_full


@pytest.mark.parametrize("projection, map_speed", [("PERSP", 0.9), ("PERSP", 0.85),
                                                  ("EQUIRECT", 0.9)])
def test_lens_reads_observer_maps(tmp_path, projection, map_speed):
    """The lens's Map panel against its numpy twin (ObserverMap.sample), also with a map made
    for another β (a preview whose velocity changed after the capture)."""
    from starbow.node_groups import images, lens

    rot = look_at((0.3, 1.0, 0.2))
    cam = (CameraModel(96, 64, lens=35.0, rotation=rot) if projection == "PERSP"
           else CameraModel(96, 48, projection="EQUIRECT", rotation=rot))
    beta = 0.9 * np.array([0.6, 0.8, 0.0])
    m = cp.observer_map(cam, beta / 0.9 * map_speed)
    img = harness.smooth_field(m.directions()).astype(np.float32)
    comp = harness.Compositor(cam.width, cam.height)
    try:
        node = comp.node("CompositorNodeGroup")
        node.node_tree = lens.build_lens_group(1)
        comp.link(comp.image(images.new_float_image("Test Map 0", img)), node.inputs["Basis 0"])
        comp.link(comp.image(images.new_canvas_image(cam.width, cam.height, "Test Canvas")),
                  node.inputs["Canvas"])
        lens.set_lens_inputs(node, lens.lens_inputs(cam, beta, effects="geometry",
                                                    observer_map=m))
        got = comp.render(tmp_path / "map.exr", node.outputs["Image"])[..., :3]
    finally:
        comp.close()
    ref = m.sample(img, cam.world_directions(), beta)
    inside = ref.max(axis=-1) > 0
    assert harness.rel_error(got[inside], ref[inside]) < 1e-4
    if map_speed == 0.9:  # map velocity = β: the lens reads the texels themselves
        assert harness.rel_error(got, harness.smooth_field(cam.world_directions())) < 1e-5


def test_map_inputs_defaults_are_the_full_capture():
    from starbow.node_groups import lens

    v = lens.map_inputs()
    assert v == {"Map Frame": "Rest", "Map Beta": (0.0, 0.0, 0.0),
                 "Map Rotation": (0.0, 0.0, 0.0), "Map Projection": "Equirectangular",
                 "Map Scale": (1.0, 1.0, 1.0), "Map Offset": (0.0, 0.0, 0.0)}
    g = lens.build_lens_group(1, name="Test Map Defaults")
    try:
        sockets = {i.name: i for i in g.interface.items_tree if i.item_type == "SOCKET"}
        for k, value in v.items():
            got = sockets[k].default_value
            assert (got == value if isinstance(value, str) else tuple(got) == value), k
    finally:
        bpy.data.node_groups.remove(g)


# --------------------------------------------------------------------------------------------
# Bases, restore, cache
# --------------------------------------------------------------------------------------------

def test_bases_add_up_and_the_scene_is_restored():
    sc = scenes.emitters_scene(samples=4)
    sc.render.resolution_x, sc.render.resolution_y = 48, 32
    sc.camera.rotation_euler = (math.pi / 2, 0.0, -math.pi / 2)  # looking along +X ("hot")
    bpy.context.view_layer.update()
    before = scenes.scene_settings(sc)
    model = pipeline.camera_bridge.camera_model(sc)
    plan = cp.plan_capture(model, (0.0, 0.5, 0.0))
    rm = adaptive.capture_adaptive_map(sc, plan)
    assert scenes.scene_settings(sc) == before
    assert rm.temperatures == (2000.0, 3000.0, 6504.0, 9000.0)
    np.testing.assert_allclose(rm.basis_sum(), rm.combined, atol=1e-5 * rm.combined.max())
    # the hot sphere fills the middle of the view: its light is in T3000
    d = plan.map.directions()
    d_rest = optics.obs_to_rest(d, (0.0, 0.5, 0.0))
    sel = d_rest @ np.array([1.0, 0.0, 0.0]) > 0.995
    assert sel.sum() > 10
    hot = rm.basis_for(3000.0)[sel].sum()
    assert hot == pytest.approx(rm.combined[sel].sum(), rel=1e-3)


def test_cache_hits_and_misses(tmp_path):
    sc = field_scene()
    model = aim(sc, VIEWS["sideways"])
    plan = cp.plan_capture(model, 0.9 * MOTION)
    kw = dict(samples=1, cache_dir=str(tmp_path))
    first = adaptive.cached_adaptive_capture(sc, plan, **kw)
    assert not first.info["cache"]["hit"]
    again = adaptive.cached_adaptive_capture(sc, plan, **kw)
    assert again.info["cache"]["hit"] and again.method == "adaptive"
    np.testing.assert_array_equal(again.combined, first.combined)
    assert again.info["capture_plan"] is plan
    other = cp.plan_capture(model, 0.8 * MOTION)
    assert not adaptive.cached_adaptive_capture(sc, other, **kw).info["cache"]["hit"]
    # a full capture of the same scene is another entry
    full = cache.cached_capture(sc, face_size=16, cache_dir=str(tmp_path), samples=1)
    assert not full.info["cache"]["hit"] and full.method == "cube"
    assert adaptive.cached_adaptive_capture(sc, plan, **kw).info["cache"]["hit"]


def _eevee_job(out_path):
    """Subprocess body: an adaptive Eevee capture of the emitter scene, summarised as JSON."""
    sc = scenes.emitters_scene("BLENDER_EEVEE", samples=2)
    sc.render.resolution_x, sc.render.resolution_y = 32, 24
    sc.camera.rotation_euler = (math.pi / 2, 0.0, -math.pi / 2)  # looking along +X ("hot")
    bpy.context.view_layer.update()
    before = scenes.scene_settings(sc)
    plan = cp.plan_capture(pipeline.camera_bridge.camera_model(sc), (0.0, 0.5, 0.0))
    rm = adaptive.capture_adaptive_map(sc, plan)
    sel = optics.obs_to_rest(plan.map.directions(), (0.0, 0.5, 0.0)) @ (1.0, 0.0, 0.0) > 0.995
    with open(out_path, "w") as f:
        json.dump(dict(restored=scenes.scene_settings(sc) == before, engine=rm.engine,
                       temperatures=rm.temperatures, tiles=len(plan.tiles),
                       closure=float(np.abs(rm.basis_sum() - rm.combined).max()),
                       peak=float(rm.combined.max()),
                       hot=float(rm.basis_for(3000.0)[sel].sum()),
                       total=float(rm.combined[sel].sum())), f)


@pytest.mark.eevee
def test_eevee_adaptive_capture_in_a_subprocess(tmp_path):
    out = tmp_path / "eevee.json"
    eevee_job(__file__, "eevee", out, cwd=os.path.dirname(os.path.abspath(__file__)))
    r = json.loads(out.read_text())
    assert r["engine"] == "BLENDER_EEVEE" and r["restored"]
    assert r["temperatures"] == [3000.0, 6504.0, 9000.0]  # Eevee: no light groups (T2000)
    assert r["closure"] <= 1e-5 * r["peak"]
    assert r["hot"] == pytest.approx(r["total"], rel=0.02)  # first-hit emission per basis


def _scene_fingerprint(sc):
    r, cam = sc.render, sc.camera
    return (r.resolution_x, r.resolution_y, r.resolution_percentage, r.filepath, r.engine,
            sc.frame_current, cam.data.type, cam.data.lens, cam.data.shift_x, cam.data.shift_y,
            tuple(tuple(row) for row in cam.matrix_world), len(bpy.data.objects),
            len(bpy.data.cameras), len(bpy.data.images), len(bpy.data.scenes),
            len(bpy.data.node_groups))


def test_bad_plans_are_refused(sky):
    """Refused with a clear error, and the scene is left exactly as it was."""
    model = aim(sky, VIEWS["forward"])
    plan = cp.plan_capture(model, (0.3, 0.0, 0.0))
    before = _scene_fingerprint(sky)
    with pytest.raises(ValueError, match="samples"):
        adaptive.capture_adaptive_map(sky, plan, samples=0)
    assert _scene_fingerprint(sky) == before
    empty = cp.CapturePlan(model, plan.beta, plan.map, (), plan.labels, 1.0)
    with pytest.raises(ValueError, match="no tiles"):
        adaptive.capture_adaptive_map(sky, empty)
    assert _scene_fingerprint(sky) == before


if __name__ == "__main__":
    jobs_main({"eevee": _eevee_job})
