"""A Blackbody whose temperature is driven (here by a Map Range of the surface position) is
Doppler-shifted by its own temperature at every pixel (addon/blender/varying.py,
addon/core/vartemp.py).

Scene (tiny: 32 × 32 pixels, a 90° camera at the origin looking along +x): one UV sphere of
radius 20 around the camera, Emission(Blackbody(T)) with
``T = MapRange(normalize(position).z, −1…1 → 2500…10000 K)``: every direction has its own
temperature, ``T(d) = 6250 + 3750 d_z`` (:func:`support.spectral_scenes.lava_scene`).

References are independent of Starbow's code: the temperature of a pixel comes from the scene's
definition and the pixel's rest-frame direction (aberration written out in
tests/support/references.py), the observed colour is Planck(T/D) integrated against
colour-science's CIE 1931 CMFs, scaled by the rest luminance measured on an ordinary render.
Eevee runs in a subprocess (this file as a script).
"""

import json
import math

import bpy
import numpy as np
import pytest

pytest.importorskip("colour")  # colour-science: the references (support.references) need it

from starbow.addon.blender import capture, pipeline, scene_analysis  # noqa: E402
from starbow.addon.core.radiance_map import RadianceMap  # noqa: E402
from support import compositor_harness as harness  # noqa: E402
from support.images import psnr, read_rgb  # noqa: E402
from support.references import (check_pixels, planck_xyz, rest_direction_and_d,  # noqa: E402
                                 rgb_to_xyz)
from support.run import eevee_job, jobs_main, run_script  # noqa: E402
from support.spectral_scenes import (T_HI, T_LO, camera_directions, lava_scene,  # noqa: E402
                                     ordinary_render, pipeline_render, reopened, saved)

VELOCITIES = {
    "0.3 ahead": (0.3, 0.0, 0.0),
    "0.3 side": (0.0, 0.3, 0.0),
    "0.3 oblique": (0.2, -0.15, 0.15),
    "0.9 ahead": (0.9, 0.0, 0.0),
    "0.9 back": (-0.9, 0.0, 0.0),
    "0.9 oblique": (0.6, 0.0, 0.6),
    "0.9 up": (0.0, 0.0, 0.9),
}


def scene_temperature(d):
    """T of the sphere seen along the rest-frame direction ``d`` (the scene's Map Range)."""
    return T_LO + (T_HI - T_LO) * (np.clip(d[..., 2], -1, 1) + 1) / 2


def lava_checks(img, d_obs, beta, y_rest, what):
    d_rest, dop = rest_direction_and_d(d_obs, beta)
    t = scene_temperature(d_rest)
    xyz = planck_xyz(t / dop) * (y_rest / planck_xyz(t)[..., 1])[..., None]
    return check_pixels(img, np.ones(dop.shape, bool), xyz, what)


def scene_fingerprint():
    vl = bpy.context.view_layer
    nt = bpy.data.materials["lava"].node_tree
    return (sorted(o.name for o in bpy.data.objects), sorted(n.name for n in nt.nodes),
            len(nt.links), [a.name for a in vl.aovs], [g.name for g in vl.lightgroups],
            bpy.data.objects["lava"].lightgroup)


@pytest.fixture(scope="module")
def lava_file(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lava")
    sc, cam = lava_scene()
    sc.frame_set(1)
    ref = ordinary_render(sc, tmp / "ordinary.exr")
    y = rgb_to_xyz(ref)[..., 1]
    return dict(blend=saved(tmp, "lava"), tmp=tmp, ref=ref, d=camera_directions(cam),
                y_rest=float(np.median(y)), y_spread=float(np.ptp(y) / np.median(y)),
                before=scene_fingerprint())


@pytest.fixture
def lava(lava_file):
    return dict(lava_file, scene=reopened(lava_file["blend"]))


def test_the_analysis_finds_the_driven_temperature(lava):
    plan = scene_analysis.analyse_scene(lava["scene"])
    assert plan.varying_materials["lava"].blackbody == "Blackbody"
    assert plan.object_temperature("lava") == scene_analysis.VARYING
    assert not plan.warnings


def test_blenders_blackbody_has_constant_luminance(lava):
    """The reference's rest luminance is one number: Blender normalises Blackbody's colour."""
    assert lava["y_spread"] < 0.02


@pytest.mark.parametrize("method", ["cubemap", "direct"])
def test_at_rest_the_channels_add_up_and_the_scene_is_restored(lava, method):
    img, result = pipeline_render(lava["scene"], lava["tmp"], "rest", (0, 0, 0), method)
    assert psnr(img, lava["ref"]) > (40.0 if method == "direct" else 34.0)
    assert not result.warnings
    lava_checks(img, lava["d"], (0, 0, 0), lava["y_rest"], f"{method} rest")
    assert scene_fingerprint() == lava["before"]


@pytest.mark.parametrize("method", ["cubemap", "direct"])
@pytest.mark.parametrize("name", list(VELOCITIES))
def test_every_pixel_is_planck_at_its_own_t_over_d(lava, name, method):
    beta = VELOCITIES[name]
    img, _ = pipeline_render(lava["scene"], lava["tmp"], name.replace(" ", "_"), beta, method)
    lava_checks(img, lava["d"], beta, lava["y_rest"], f"{method} {name}")


@pytest.mark.parametrize("name", ["0.3 side", "0.9 ahead", "0.9 oblique"])
def test_the_adaptive_capture_keeps_each_pixels_temperature(lava, name):
    beta = VELOCITIES[name]
    path = lava["tmp"] / f"adaptive_{name.replace(' ', '_')}.exr"
    result = pipeline.render_frame(lava["scene"], 1, str(path), pipeline.FrameSettings(
        method="cubemap", capture="adaptive", velocity=beta, cache_dir=str(lava["tmp"] / "ac")))
    assert not result.warnings
    lava_checks(read_rgb(path), lava["d"], beta, lava["y_rest"], f"adaptive {name}")


def test_the_map_keeps_the_varying_passes(lava, tmp_path):
    rmap = capture.capture_radiance_map(lava["scene"], face_size=16, samples=1)
    assert rmap.varying is not None
    # Nothing bounces in this scene: no basis is added for the varying emitter.
    assert rmap.temperatures == (6504.0,)
    np.testing.assert_allclose(rmap.basis_sum(), rmap.combined, atol=1e-5)
    rmap.save(tmp_path / "m.exr")
    back = RadianceMap.load(tmp_path / "m.exr")
    np.testing.assert_array_equal(back.varying[0], rmap.varying[0])
    np.testing.assert_array_equal(back.varying[1], rmap.varying[1])
    # The stored temperature is the scene's (map rows = latitudes; 16 px faces).
    colour_, weighted = rmap.varying
    y = colour_ @ np.array([0.2126390, 0.7151687, 0.0721923])
    lat = (0.5 - (np.arange(rmap.height) + 0.5) / rmap.height) * math.pi
    t_map = np.exp(np.median(weighted[..., 0] / y, axis=1))
    t_ref = T_LO + (T_HI - T_LO) * (np.sin(lat) + 1) / 2
    assert np.abs(t_map / t_ref - 1).max() < 0.02


def test_antialiased_edges_keep_the_emitters_own_temperature():
    """A black sphere in front of the lava: pixels along its outline are partly lava.  Their
    stored temperature is the lava's there, not diluted by the black part."""
    from starbow.addon.core import sphere as sph
    sc, cam = lava_scene()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=4, location=(8, 0, 0))
    black = bpy.data.materials.new("black")
    black.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0, 0, 0, 1)
    bpy.context.object.data.materials.append(black)
    sc.frame_set(1)
    rmap = capture.capture_radiance_map(sc, face_size=16, samples=4)
    colour_, weighted = rmap.varying
    y = colour_ @ np.array([0.2126390, 0.7151687, 0.0721923])
    d = sph.equirect_directions(rmap.width, rmap.height)
    lit = y > 0.02 * y.max()
    edge = lit & (y < 0.9 * np.median(y[lit]))  # partly covered pixels
    assert edge.sum() >= 8
    t_map = np.exp(weighted[..., 0] / np.where(lit, y, 1.0))
    err = np.abs(t_map - scene_temperature(d))
    # A partly covered pixel's lava light comes from off its centre, by up to the footprint of
    # a face pixel resampled bilinearly (about two map pixels): that much temperature span
    # (the Map Range's 3 750 K per unit z, π/H radians a map pixel).
    span = 2 * 0.5 * (T_HI - T_LO) * math.pi / rmap.height
    assert err[lit].max() < span, (err[lit].max(), span)
    assert np.median(err[edge] / scene_temperature(d[edge])) < 0.02


def test_bounced_light_is_split_by_temperature_with_a_warning_naming_the_error(tmp_path):
    """A grey wall in front of the camera, lit by the lava sphere: its light is bounced.  The
    sphere's faces are baked and cut into temperature bins of at most √2 (one basis each)."""
    sc, cam = lava_scene()
    bpy.ops.mesh.primitive_plane_add(size=12, location=(3, 0, 0), rotation=(0, math.pi / 2, 0))
    wall = bpy.context.object
    mat = bpy.data.materials.new("grey")
    diffuse = mat.node_tree.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    mat.node_tree.links.new(diffuse.outputs[0],
                            mat.node_tree.nodes["Material Output"].inputs["Surface"])
    wall.data.materials.append(mat)
    sc.frame_set(1)
    wall.select_set(True)
    bpy.context.view_layer.objects.active = wall
    before = (sorted(o.name for o in bpy.data.objects), len(bpy.data.meshes),
              len(bpy.data.materials), [o.name for o in bpy.context.selected_objects],
              bpy.context.view_layer.objects.active.name)
    rmap = capture.capture_radiance_map(sc, face_size=16, samples=4)
    after = (sorted(o.name for o in bpy.data.objects), len(bpy.data.meshes),
             len(bpy.data.materials), [o.name for o in bpy.context.selected_objects],
             bpy.context.view_layer.objects.active.name)
    assert after == before
    lines = [w for w in rmap.info["warnings"] if "'lava'" in w]
    assert len(lines) == 1 and "Δu'v'" in lines[0] and "other surfaces" in lines[0], lines
    assert "split by temperature into 4 bases" in lines[0], lines
    # 2 500…10 000 K in bins of at most √2: four bases inside the range, the empty default
    # basis dropped.
    t = np.array(rmap.temperatures)
    assert len(t) == 4 and t[0] > T_LO and t[-1] < T_HI, t
    assert np.all((t[1:] / t[:-1] > 1.2) & (t[1:] / t[:-1] < 1.7)), t
    np.testing.assert_allclose(rmap.basis_sum(), rmap.combined, rtol=1e-5, atol=1e-5)
    # The channels add up to the ordinary render (64 spp: the split changes the noise).
    sc.cycles.samples = 64
    ref = ordinary_render(sc, tmp_path / "o.exr")
    img, result = pipeline_render(sc, tmp_path, "rest", (0, 0, 0), "direct")
    assert psnr(img, ref) > 30.0
    assert abs(img.mean() / ref.mean() - 1) < 0.01


# --------------------------------------------------------------------------------------------
# The node groups against the numpy reference (remap.relativistic_image, PlanckTable.apply)
# --------------------------------------------------------------------------------------------

def _synthetic_varying(width=128, height=64):
    """Light of a varying blackbody over the sphere, 1200…30000 K (Rec.709 blue is flagged
    below 2130 K), tinted, with black patches (no varying light: T is then unread)."""
    from starbow.addon.core import colorspaces, sphere
    d = sphere.equirect_directions(width, height)
    t = np.exp(np.log(1200) + (np.log(30000) - np.log(1200)) * (d[..., 2] + 1) / 2
               + 0.1 * np.sin(3 * d[..., 0]))
    rgb = colorspaces.planck_rgb(t)
    rgb = rgb / (rgb @ colorspaces.luminance_weights("Linear Rec.709"))[..., None]
    rgb = rgb * np.array([1.0, 0.9, 0.8]) * (d[..., 0] > -0.7)[..., None]
    w = colorspaces.luminance_weights("Linear Rec.709")
    return rgb.astype(np.float32), ((rgb @ w) * np.log(t))[..., None].astype(np.float32)


@pytest.mark.parametrize("beta", [(0.0, 0.0, 0.0), (0.3, 0.0, 0.2), (0.0, -0.9, 0.1),
                                  (0.0, 0.0, 0.99)])
def test_the_lens_group_is_the_numpy_reference(tmp_path, beta):
    from starbow.addon.core import lut as lut_mod
    from starbow.addon.core import remap, vartemp
    from starbow.addon.core.camera import CameraModel
    from starbow.node_groups import images, lens

    camera = CameraModel(96, 48, projection="EQUIRECT",
                         rotation=harness.euler_matrix(1.3, 0.2, 0.7))
    maps = harness.make_maps(1)
    lut = lut_mod.build_lut([5900.0], size=257)
    table = vartemp.build_planck_table()
    colour_, weighted = _synthetic_varying()
    group = lens.build_lens_group(1, varying=True)
    comp = harness.Compositor(camera.width, camera.height)
    try:
        node = comp.node("CompositorNodeGroup")
        node.node_tree = group
        comp.link(comp.image(images.new_float_image("m0", maps[0])), node.inputs["Basis 0"])
        comp.link(comp.image(images.new_canvas_image(camera.width, camera.height, "c")),
                  node.inputs["Canvas"])
        comp.link(comp.image(images.new_lut_image(lut, "l", pack=False)), node.inputs["LUT"])
        comp.link(comp.image(images.new_float_image("v", colour_)), node.inputs["Varying"])
        comp.link(comp.image(images.new_float_image("a", weighted)),
                  node.inputs["Varying Log T"])
        comp.link(comp.image(images.new_planck_table_image(table, "p")),
                  node.inputs["Planck Table"])
        lens.set_lens_inputs(node, {**lens.lens_inputs(camera, beta, lut),
                                    "Planck log T min": table.log_t_min,
                                    "Planck log T max": table.log_t_max})
        got = comp.render(tmp_path / "lens.exr", node.outputs["Image"])
    finally:
        comp.close()
        bpy.data.node_groups.remove(group)
    ref = remap.relativistic_image(maps, camera, beta, lut, varying=(colour_, weighted),
                                   table=table)
    no_var = remap.relativistic_image(maps, camera, beta, lut)
    assert np.abs(ref - no_var).max() > 0.1 * np.abs(ref).max()  # the varying light counts
    err = harness.rel_error(got[..., :3], ref)
    assert err < 5e-4, f"max relative error {err:.3g}"


@pytest.mark.parametrize("beta", [(0.0, 0.0, 0.0), (0.0, -0.9, 0.1), (0.6, 0.0, 0.6)])
def test_the_doppler_group_is_the_numpy_reference(tmp_path, beta):
    """The direct method's group: images at the output's pixels, D from each pixel's ray."""
    from starbow.addon.core import lut as lut_mod
    from starbow.addon.core import optics, vartemp
    from starbow.addon.core.camera import CameraModel
    from starbow.node_groups import doppler, images

    camera = CameraModel(96, 48, projection="EQUIRECT",
                         rotation=harness.euler_matrix(0.4, 0.1, 1.1))
    maps = harness.make_maps(1, 96, 48)
    lut = lut_mod.build_lut([5900.0], size=257)
    table = vartemp.build_planck_table()
    colour_, weighted = _synthetic_varying(96, 48)  # already at the output's pixels
    group = doppler.build_doppler_group(1, varying=True)
    comp = harness.Compositor(camera.width, camera.height)
    try:
        node = comp.node("CompositorNodeGroup")
        node.node_tree = group
        comp.link(comp.image(images.new_float_image("m0", maps[0])), node.inputs["Basis 0"])
        comp.link(comp.image(images.new_lut_image(lut, "l", pack=False)), node.inputs["LUT"])
        comp.link(comp.image(images.new_float_image("v", colour_)), node.inputs["Varying"])
        comp.link(comp.image(images.new_float_image("a", weighted)),
                  node.inputs["Varying Log T"])
        comp.link(comp.image(images.new_planck_table_image(table, "p")),
                  node.inputs["Planck Table"])
        doppler.set_doppler_inputs(node, {**doppler.doppler_inputs(camera, beta, lut),
                                          "Planck log T min": table.log_t_min,
                                          "Planck log T max": table.log_t_max})
        got = comp.render(tmp_path / "doppler.exr", node.outputs["Image"])
    finally:
        comp.close()
        bpy.data.node_groups.remove(group)
    dop = optics.doppler_factor(camera.world_directions(), beta)
    ref = lut.apply(maps[0][None], dop) + table.apply(colour_, weighted[..., 0], dop)
    err = harness.rel_error(got[..., :3], ref)
    assert err < 5e-4, f"max relative error {err:.3g}"


# --------------------------------------------------------------------------------------------
# The Set Up Relativistic Compositor operator (F12 from the baked map), in a subprocess
# --------------------------------------------------------------------------------------------

SETUP = """
import starbow
from starbow.addon.blender import pipeline
from support.spectral_scenes import lava_scene
out = sys.argv[1]
starbow.register()
sc, cam = lava_scene()
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "lava.blend"))
sc = bpy.context.scene
cam = sc.camera
exr_output(sc)
s = cam.starbow
s.face_size, s.samples = 16, 2
s.velocity = (0.0, 0.6, 0.3)
r = {"setup": sorted(bpy.ops.starbow.setup_compositor())}
tree = sc.compositing_node_group
node = tree.nodes["Starbow Lens"]
r["linked"] = [node.inputs[k].is_linked for k in ("Varying", "Varying Log T", "Planck Table")]
r["table_packed"] = tree.nodes["Starbow Planck Table"].image.packed_file is not None
a = f12(sc, os.path.join(out, "f12.exr"))
pipeline.render_frame(sc, 1, os.path.join(out, "pipeline.exr"),
                      pipeline.FrameSettings(face_size=16, samples=2))
p = read_rgb(os.path.join(out, "pipeline.exr"))
r["f12_vs_pipeline"] = float(np.abs(a - p).max() / p.max())
r["remove"] = sorted(bpy.ops.starbow.remove_compositor())
report(**r)
"""


def test_the_set_up_compositor_shifts_each_pixel_by_its_own_temperature(tmp_path):
    r, _ = run_script(tmp_path, "setup", SETUP, tmp_path)
    assert r["setup"] == ["FINISHED"] and r["remove"] == ["FINISHED"]
    assert r["linked"] == [True, True, True] and r["table_packed"]
    assert r["f12_vs_pipeline"] < 1e-4, r


# --------------------------------------------------------------------------------------------
# Eevee (cubemap method, first hit), in a subprocess
# --------------------------------------------------------------------------------------------

def _eevee_job(out_dir):
    from pathlib import Path
    out_dir = Path(out_dir)
    sc, cam = lava_scene("BLENDER_EEVEE")
    sc.frame_set(1)
    ref = ordinary_render(sc, out_dir / "ordinary.exr")
    d = camera_directions(cam)
    y_rest = float(np.median(rgb_to_xyz(ref)[..., 1]))
    img, result = pipeline_render(sc, out_dir, "rest", (0, 0, 0), "cubemap")
    report = {"psnr": psnr(img, ref), "warnings": result.warnings, "failures": []}
    for name in ("0.3 side", "0.9 ahead", "0.9 oblique"):
        img, _ = pipeline_render(sc, out_dir, name.replace(" ", "_"), VELOCITIES[name], "cubemap")
        try:
            report[name] = lava_checks(img, d, VELOCITIES[name], y_rest, f"eevee {name}")
        except AssertionError as exc:
            report["failures"].append(str(exc))
    (out_dir / "out.json").write_text(json.dumps(report))


@pytest.mark.eevee
def test_eevee_every_pixel_is_planck_at_its_own_t_over_d(tmp_path):
    eevee_job(__file__, "eevee", tmp_path)
    report = json.loads((tmp_path / "out.json").read_text())
    assert report["psnr"] > 34.0, report
    assert not report["failures"], report["failures"]


if __name__ == "__main__":
    jobs_main({"eevee": _eevee_job})
