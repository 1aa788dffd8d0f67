"""The direct method (``--method direct``): the aberrating Cycles OSL camera + "Starbow Doppler".

* ray directions: a World whose colour encodes the ray direction (the World's Generated
  coordinate is the world-space ray direction) rendered with one sample and a tiny pixel filter,
  so every pixel is its centre ray: compared with ``CameraModel`` + ``optics.obs_to_rest``;
* β = 0 equals the ordinary render of the same camera (same samples and seed);
* agreement with the cubemap method at a large face size on a smooth scene;
* per-pixel D of the Doppler group against ``optics.doppler_factor``, and the LUT applied with it;
* errors: engines other than Cycles, a shader that does not compile, a missing ``oslquery``.

All renders are tiny (≤ 48×32 px, ≤ 16 samples), Cycles on the CPU in this process.
"""

import math
import os
import sys

import bpy
import numpy as np
import pytest

import support  # noqa: F401  (puts sample_scenes/ on sys.path, for scene_kit)
import scene_kit  # noqa: E402  (sample_scenes/scene_kit.py)
from starbow.addon.blender import compat, compositor, direct, frame, pipeline
from starbow.addon.core import optics
from starbow.addon.core.camera import CameraModel
from starbow.addon.core.errors import StarbowError
from starbow.node_groups import doppler, lens
from support.images import psnr, read_rgb
from support.run import starbow

BETA_OBLIQUE = tuple((0.9 * np.array([0.4, 0.8, 0.3]) / np.linalg.norm([0.4, 0.8, 0.3])).tolist())


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------

def new_scene(width=32, height=24, samples=1, filter_width=0.01):
    return scene_kit.fresh_scene(resolution=(width, height), samples=samples,
                                 adaptive_sampling=False, filter_width=filter_width,
                                 factory_settings=True)


def add_camera(sc, location=(0.0, 0.0, 0.0), rotation=scene_kit.LOOK_ALONG_Y):
    return scene_kit.add_camera("cam", location=location, rotation=rotation, scene=sc)


def direction_world(sc):
    """World colour = (1 + d)/2, d the world-space ray direction."""
    w = bpy.data.worlds.new("direction")
    sc.world = w
    nt = w.node_tree
    tc = nt.nodes.new("ShaderNodeTexCoord")
    vm = scene_kit.math_node(nt, "MULTIPLY_ADD", tc.outputs["Generated"], (0.5, 0.5, 0.5),
                             (0.5, 0.5, 0.5), vector=True)
    nt.links.new(vm, nt.nodes["Background"].inputs["Color"])


def blackbody_world(sc, temperature, pattern=True):
    """World = Blackbody(T) × (a smooth colour field of the direction, or 1)."""
    w = bpy.data.worlds.new("sky")
    sc.world = w
    nt = w.node_tree
    bb = nt.nodes.new("ShaderNodeBlackbody")
    bb.inputs[0].default_value = temperature
    if not pattern:
        nt.links.new(bb.outputs[0], nt.nodes["Background"].inputs["Color"])
        return
    tc = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(tc.outputs["Generated"], sep.inputs[0])
    x, y, z = sep.outputs

    def wave(op, a, u, b, v, amp):  # 1 + amp op(a u + b v)
        node = scene_kit.math_node
        arg = node(nt, "MULTIPLY_ADD", v, b, node(nt, "MULTIPLY", u, a))
        return node(nt, "MULTIPLY_ADD", node(nt, op, arg), amp, 1.0)

    comb = nt.nodes.new("ShaderNodeCombineXYZ")
    nt.links.new(wave("SINE", 3, x, 2, y, 0.5), comb.inputs[0])
    nt.links.new(wave("COSINE", 3, y, -2, z, 0.5), comb.inputs[1])
    nt.links.new(wave("SINE", 2, z, 3, x, 0.4), comb.inputs[2])
    mul = scene_kit.math_node(nt, "MULTIPLY", comb.outputs[0], bb.outputs[0], vector=True)
    nt.links.new(mul, nt.nodes["Background"].inputs["Color"])


def objects_scene(samples=16):
    """Blackbody and RGB spheres, a diffuse floor, a 2500 K point light, a dim RGB world."""
    sc = new_scene(48, 32, samples=samples, filter_width=1.5)
    emission = scene_kit.emission_material
    for name, loc, mat in (("hot", (-1.2, 5, 0), emission("hot", 3000.0, strength=4.0)),
                           ("rgb", (1.3, 6, 0.3), emission("rgb", rgb=(0.2, 0.8, 0.4),
                                                           strength=4.0))):
        bpy.ops.mesh.primitive_uv_sphere_add(radius=0.8, location=loc, segments=16,
                                             ring_count=8)
        bpy.context.object.name = name
        bpy.context.object.data.materials.append(mat)
    bpy.ops.mesh.primitive_plane_add(size=30, location=(0, 0, -1.2))
    bpy.ops.object.light_add(type="POINT", location=(0, 3, 2))
    lamp = bpy.context.object
    lamp.data.energy = 300
    lamp.data.use_temperature = True
    lamp.data.temperature = 2500.0
    w = bpy.data.worlds.new("world")
    sc.world = w
    w.node_tree.nodes["Background"].inputs["Color"].default_value = (0.03, 0.02, 0.05, 1)
    add_camera(sc, rotation=(math.radians(85), 0, 0))
    return sc


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

def render_direct(sc, path, **kw):
    settings = pipeline.FrameSettings(method="direct", **kw)
    result = pipeline.render_frame(sc, sc.frame_current, str(path), settings)
    return read_rgb(path), result


def model(sc, beta=(0.0, 0.0, 0.0)):
    return pipeline.frame_context(sc, sc.frame_current,
                                  pipeline.FrameSettings(velocity=beta)).camera


def scene_state(sc):
    """What a direct render must leave as it found it."""
    r = sc.render
    vl = sc.view_layers[0]
    return dict(
        engine=r.engine, res=(r.resolution_x, r.resolution_y, r.resolution_percentage),
        filepath=r.filepath, device=sc.cycles.device, samples=sc.cycles.samples,
        fmt=(r.image_settings.media_type, r.image_settings.file_format),
        camera=sc.camera.name, camera_type=sc.camera.data.type,
        lightgroups=[lg.name for lg in vl.lightgroups],
        object_groups={o.name: o.lightgroup for o in bpy.data.objects},
        world_group=sc.world.lightgroup if sc.world else None,
        objects=sorted(o.name for o in bpy.data.objects), cameras=len(bpy.data.cameras),
        texts=len(bpy.data.texts), images=sorted(i.name for i in bpy.data.images
                                                 if i.name != "Render Result"),
        trees=sorted(t.name for t in bpy.data.node_groups if not t.name.startswith("Starbow ")),
        compositing=compat.compositor_group(sc),
    )


# --------------------------------------------------------------------------------------------
# Pure parts
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kw", [
    dict(width=40, height=30, lens=35.0, shift_x=0.1, shift_y=-0.07, sensor_fit="VERTICAL",
         pixel_aspect_x=1.0, pixel_aspect_y=1.25),
    dict(width=30, height=40, lens=80.0, sensor_fit="AUTO"),
    dict(width=40, height=20, lens=20.0, sensor_fit="HORIZONTAL", shift_x=-0.2),
])
def test_camera_parameters_reproduce_the_camera_model(kw):
    """Raster ((px + ½)/W, (py + ½)/H) through the shader's plane is CameraModel's pixel ray."""
    rot = np.array([[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]])  # a rotation
    cam = CameraModel(rotation=rot, **kw)
    beta = (0.3, -0.5, 0.6)
    p = direct.camera_parameters(cam, beta)
    assert p["projection"] == 0
    w, h = cam.width, cam.height
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h)[::-1] + 0.5) / h  # top row first
    uu, vv = np.meshgrid(u, v)
    d = np.stack([p["plane_left"] + uu * p["plane_width"],
                  p["plane_bottom"] + vv * p["plane_height"], np.ones_like(uu)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    want = cam.camera_directions()
    # OSL camera space (x, y, z) = Blender camera space (x, y, -z).
    assert np.abs(d * [1, 1, -1] - want).max() < 1e-12
    bc = np.array(p["beta"]) * [1, 1, -1]
    assert np.allclose(rot @ bc, beta, atol=1e-12)
    eq = direct.camera_parameters(CameraModel(width=8, height=4, projection="EQUIRECT"), beta)
    assert eq["projection"] == 1
    with pytest.raises(ValueError, match="below 1"):
        direct.camera_parameters(cam, (0.8, 0.8, 0.0))


def test_compiled_camera_exposes_keyframeable_parameters():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    cd = bpy.data.cameras.new("c")
    text = direct.compile_camera(cd)
    assert cd.type == "CUSTOM" and cd.custom_shader == text and cd.custom_bytecode
    assert set(direct.SHADER_PARAMETERS) <= set(cd.cycles_custom.keys())
    direct.set_camera_parameters(cd, direct.camera_parameters(CameraModel(32, 24),
                                                              (0.1, 0.2, 0.3)))
    assert cd.cycles_custom["projection"] == 0
    assert np.allclose(list(cd.cycles_custom["beta"]), (0.1, 0.2, -0.3))  # OSL: z forward
    for name in direct.SHADER_PARAMETERS:
        assert cd.keyframe_insert(f'cycles_custom["{name}"]', frame=1), name


# --------------------------------------------------------------------------------------------
# Ray directions
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("projection, beta", [
    ("PERSP", BETA_OBLIQUE),
    ("PERSP", (0.0, 0.0, 0.0)),
    ("EQUIRECT", (0.1, 0.55, -0.2)),
    ("EQUIRECT", (0.0, 0.0, -0.99)),
])
def test_ray_directions_are_the_aberrated_camera_rays(tmp_path, projection, beta):
    sc = new_scene(32, 24 if projection == "PERSP" else 16)
    direction_world(sc)
    co = add_camera(sc, location=(1.0, 2.0, 3.0), rotation=(1.1, 0.2, 0.7))
    co.scale = (1.0, 2.0, 0.5)  # dropped: only the rotation counts
    cd = co.data
    if projection == "PERSP":
        cd.lens, cd.shift_x, cd.shift_y, cd.sensor_fit = 30.0, 0.1, -0.05, "VERTICAL"
    else:
        cd.type, cd.panorama_type = "PANO", "EQUIRECTANGULAR"
    before = scene_state(sc)
    img, result = render_direct(sc, tmp_path / "dir.exr", velocity=beta, effects="geometry",
                                samples=1)
    assert scene_state(sc) == before
    got = 2.0 * img - 1.0
    cam = model(sc)
    want = optics.obs_to_rest(cam.world_directions(), beta)
    err = float(np.abs(got - want).max())
    # float32 in OSL: the aberration magnifies direction errors by up to γ(1 + |β|).
    b = float(np.linalg.norm(beta))
    assert err < 2e-6 * math.sqrt((1 + b) / (1 - b)), err
    assert result.output == str(tmp_path / "dir.exr")
    assert {"compile", "render", "composite"} <= set(result.timings)


# --------------------------------------------------------------------------------------------
# Radiometry
# --------------------------------------------------------------------------------------------

def test_beta_zero_is_the_ordinary_render(tmp_path):
    sc = objects_scene(samples=16)
    ims = sc.render.image_settings
    ims.file_format, ims.color_depth = "OPEN_EXR", "32"
    sc.render.filepath = str(tmp_path / "ordinary.exr")
    bpy.ops.render.render(write_still=True)
    ordinary = read_rgb(tmp_path / "ordinary.exr")
    img, result = render_direct(sc, tmp_path / "direct.exr", velocity=(0.0, 0.0, 0.0))
    assert img.shape == ordinary.shape == (32, 48, 3)
    assert ordinary.max() > 1.0
    value = psnr(img, ordinary)
    diff = np.abs(img - ordinary).max(axis=-1) / ordinary.max()
    print(f"\nβ = 0: direct vs ordinary render PSNR {value:.1f} dB, max |Δ|/peak "
          f"{diff.max():.2e}, 99th percentile {np.percentile(diff, 99):.2e}")
    # Same rays to float32 rounding and the same random numbers: near-identical.  (Cycles'
    # multi-threaded BVH build differs between processes, so a path here and there diverges
    # slightly: 85–112 dB measured.)
    assert value > 70.0, value
    assert np.percentile(diff, 99) < 1e-4


def test_direct_agrees_with_the_cubemap_method(tmp_path):
    """A smooth blackbody sky: the two methods differ only by the cubemap's resampling."""
    sc = new_scene(48, 32)
    blackbody_world(sc, 5000.0)
    add_camera(sc)  # looks along +Y: (0.6, 0, 0) is sideways
    # The cubemap method's own steps (pipeline._render_cubemap), one capture for both speeds.
    cube = pipeline.FrameSettings(method="cubemap", samples=1, face_size=256,
                                  cache_dir=str(tmp_path / "cache"))
    rmap = pipeline.bake_frame(sc, 1, cube)
    lut = frame.build_lut(rmap.temperatures)
    assert rmap.width == 1024 and rmap.temperatures == (5000.0,)
    for name, beta in (("sideways 0.6", (0.6, 0.0, 0.0)), ("oblique 0.9", BETA_OBLIQUE)):
        a, _ = render_direct(sc, tmp_path / "direct.exr", velocity=beta, samples=1)
        comp = compositor.lens_compositor(sc, rmap, lut)
        try:
            comp.render(sc, lens.lens_inputs(model(sc), beta, lut, "all", 0.0,
                                             interpolation="Bilinear"), str(tmp_path / "cube.exr"))
        finally:
            comp.remove()
        b = read_rgb(tmp_path / "cube.exr")
        rel = np.abs(a - b) / np.abs(b).max()
        value = psnr(a, b)
        print(f"\n{name}: direct vs cubemap (face 256) PSNR {value:.1f} dB, max |Δ|/peak "
              f"{rel.max():.2e}")
        assert b.max() > 1.0
        assert value > 90.0 and rel.max() < 3e-4, (name, value, rel.max())


@pytest.mark.parametrize("projection", ["PERSP", "EQUIRECT"])
def test_doppler_factor_per_pixel_is_the_optics(tmp_path, projection):
    """D from each pixel's own ray, and the LUT applied with it (uniform blackbody world)."""
    sc = new_scene(32, 24 if projection == "PERSP" else 16)
    blackbody_world(sc, 4000.0, pattern=False)
    co = add_camera(sc, rotation=(1.3, -0.4, 2.0))
    if projection == "PERSP":
        co.data.lens, co.data.shift_x = 24.0, 0.15
    else:
        co.data.type, co.data.panorama_type = "PANO", "EQUIRECTANGULAR"
    settings = pipeline.FrameSettings(method="direct", velocity=BETA_OBLIQUE, samples=1)
    ctx = pipeline.frame_context(sc, 1, settings)
    passes = direct.render_passes(ctx, settings)
    assert passes["temperatures"] == [4000.0]
    lut = frame.build_lut(passes["temperatures"])
    want_d = optics.doppler_factor(ctx.camera.world_directions(), BETA_OBLIQUE)
    comp = direct.doppler_compositor(sc, passes["temperatures"], passes["basis"], lut)
    try:
        comp.render(sc, doppler.doppler_inputs(ctx.camera, BETA_OBLIQUE, lut, "all", 0.0),
                    str(tmp_path / "d.exr"), socket="Doppler Factor")
        got_d = read_rgb(tmp_path / "d.exr")[..., 0]
        assert np.abs(got_d / want_d - 1).max() < 5e-6  # 3e-7 / 9e-7 measured
        # D varies across the view (a constant factor, or none, could not pass): measured
        # 2.31-4.28 in the perspective view, 0.23-4.35 in the panorama (both shifts).
        assert want_d.max() / want_d.min() > 1.5
        if projection == "EQUIRECT":
            assert want_d.min() < 0.3 and want_d.max() > 1.0
        for effects in ("all", "doppler"):
            comp.render(sc, doppler.doppler_inputs(ctx.camera, BETA_OBLIQUE, lut, effects, 1.0),
                        str(tmp_path / "i.exr"))
            got = read_rgb(tmp_path / "i.exr")
            want = 2.0 * lut.apply(np.stack(passes["basis"]), want_d, effects)
            # Relative to each pixel's largest channel (the float32 LUT lookup; 2e-5 measured).
            err = np.abs(got - want).max(axis=-1) / want.max(axis=-1)
            assert err.max() < 1e-4, (effects, err.max())
    finally:
        comp.remove()


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------

def test_engines_other_than_cycles_are_refused(tmp_path):
    sc = new_scene()
    direction_world(sc)
    add_camera(sc)
    out = tmp_path / "o.png"
    with pytest.raises(StarbowError, match="needs Cycles.*--engine eevee"):
        pipeline.render_frame(sc, 1, str(out), pipeline.FrameSettings(method="direct",
                                                                      engine="eevee"))
    sc.render.engine = "BLENDER_EEVEE"
    with pytest.raises(StarbowError, match="needs Cycles.*BLENDER_EEVEE"):
        pipeline.render_frame(sc, 1, str(out), pipeline.FrameSettings(method="direct"))
    sc.render.engine = "BLENDER_WORKBENCH"
    with pytest.raises(StarbowError, match="not supported|needs Cycles"):
        pipeline.render_frame(sc, 1, str(out), pipeline.FrameSettings(method="direct"))
    assert not out.exists()


def test_a_shader_that_does_not_compile_is_an_error_not_a_black_image(tmp_path, monkeypatch):
    sc = new_scene()
    direction_world(sc)
    add_camera(sc)
    before = scene_state(sc)
    broken = direct.SHADER_SOURCE.replace("float omb = 1.0 - b;", "float omb = 1.0 - ;")
    assert broken != direct.SHADER_SOURCE
    monkeypatch.setattr(direct, "SHADER_SOURCE", broken)
    out = tmp_path / "o.png"
    with pytest.raises(StarbowError) as e:
        pipeline.render_frame(sc, 1, str(out), pipeline.FrameSettings(method="direct"))
    msg = str(e.value)
    assert "failed to compile" in msg and "starbow_camera.osl line" in msg, msg
    assert "\n" not in msg
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert scene_state(sc) == before

    # A shader that compiles but lacks Starbow's parameters is refused too.
    monkeypatch.setattr(direct, "SHADER_SOURCE", "shader starbow_camera(output point position "
                        "= 0, output vector direction = vector(0, 0, 1), output color "
                        "throughput = 1) {}")
    with pytest.raises(StarbowError, match="without its parameters"):
        pipeline.render_frame(sc, 1, str(out), pipeline.FrameSettings(method="direct"))
    assert scene_state(sc) == before and not out.exists()


def test_missing_oslquery_is_a_clear_error(tmp_path, monkeypatch):
    sc = new_scene()
    direction_world(sc)
    add_camera(sc)
    monkeypatch.setitem(sys.modules, "oslquery", None)  # import oslquery → ImportError
    with pytest.raises(StarbowError, match="oslquery"):
        pipeline.render_frame(sc, 1, str(tmp_path / "o.png"),
                              pipeline.FrameSettings(method="direct"))
    assert not (tmp_path / "o.png").exists()


def test_bad_input(tmp_path):
    sc = new_scene()
    direction_world(sc)
    add_camera(sc)
    with pytest.raises(StarbowError, match="above the limit 0.9999"):
        pipeline.render_frame(sc, 1, str(tmp_path / "o.png"),
                              pipeline.FrameSettings(method="direct", velocity=(0.0, 1.0, 0.0)))
    with pytest.raises(StarbowError, match=r"\.png or \.exr"):
        pipeline.render_frame(sc, 1, str(tmp_path / "o.jpg"),
                              pipeline.FrameSettings(method="direct"))
    sc.camera.data.type = "ORTHO"
    with pytest.raises(StarbowError, match="orthographic"):
        pipeline.render_frame(sc, 1, str(tmp_path / "o.png"),
                              pipeline.FrameSettings(method="direct"))
    assert list(tmp_path.iterdir()) == []


def test_command_line(tmp_path):
    """``starbow render --method direct``: a PNG; with ``--engine eevee`` one line, exit 2."""
    sc = new_scene(24, 16, samples=2)
    blackbody_world(sc, 5000.0)
    add_camera(sc)
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)

    def run(*args):
        return starbow("render", blend, *args, timeout=300)

    out = tmp_path / "out" / "frame.png"
    p = run("--output", out, "--method", "direct", "--velocity", "0", "0.8", "0")
    assert p.returncode == 0, p.stderr[-2000:]
    assert out.is_file() and out.stat().st_size > 0
    bad = tmp_path / "bad" / "frame.png"
    p = run("--output", bad, "--method", "direct", "--engine", "eevee")
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("starbow: error: "), p.stderr
    assert "needs Cycles" in lines[0]
    assert not bad.exists()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v", "-s"]))


# --------------------------------------------------------------------------------------------
# Composites are written atomically (compositor.write_composite)
# --------------------------------------------------------------------------------------------

def _constant_tree(value):
    tree = bpy.data.node_groups.new("Starbow Test Constant", "CompositorNodeTree")
    tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    rgb = tree.nodes.new("CompositorNodeRGB")
    rgb.outputs[0].default_value = (value, value, value, 1.0)
    tree.links.new(rgb.outputs[0], tree.nodes.new("NodeGroupOutput").inputs[0])
    return tree


@pytest.mark.parametrize("ext", [".exr", ".png"])
def test_composite_write_is_atomic(tmp_path, monkeypatch, ext):
    """A write interrupted after Blender saved the image (Ctrl-C before the rename) keeps the
    old file byte for byte and leaves no temporary; an uninterrupted one replaces it."""
    sc = new_scene(8, 6)
    add_camera(sc)
    out = tmp_path / f"frame{ext}"
    old_tree, new_tree = _constant_tree(0.25), _constant_tree(0.75)
    try:
        compositor.write_composite(sc, old_tree, str(out))
        before = out.read_bytes()
        assert before

        def interrupted(*a, **k):
            raise KeyboardInterrupt

        with monkeypatch.context() as m:
            m.setattr(compositor.os, "chmod", interrupted)  # the step just before the rename
            with pytest.raises(KeyboardInterrupt):
                compositor.write_composite(sc, new_tree, str(out))
        assert os.listdir(tmp_path) == [out.name]
        assert out.read_bytes() == before
        compositor.write_composite(sc, new_tree, str(out))
        assert out.read_bytes() != before and os.listdir(tmp_path) == [out.name]
    finally:
        bpy.data.node_groups.remove(old_tree)
        bpy.data.node_groups.remove(new_tree)
