"""Radiance-map capture: basis analysis, per-basis passes, seams and poles, methods, cache.

Cycles renders run in this process (tiny: ≤ 64 px faces, 1–16 samples).  Eevee runs in a
subprocess (this file run as a script: ``python tests/test_capture.py eevee OUT.npz``), because
Eevee through Mesa EGL can abort the process in C.
"""

import ctypes.util
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import conftest  # noqa: E402,F401  (sample_scenes/ on sys.path, also when run as a script)
import scene_kit  # noqa: E402
from starbow.addon.blender import cache, capture, compat, scene_analysis  # noqa: E402
from starbow.addon.core import exr, sphere  # noqa: E402
from starbow.addon.core.radiance_map import RadianceMap  # noqa: E402


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------

def _clear_tree(nt):
    for n in list(nt.nodes):
        nt.nodes.remove(n)


def emissive_material(name, temperature=None, rgb=None, strength=5.0):
    """Emission(Blackbody(T)) or Emission(rgb)."""
    return scene_kit.emission_material(name, temperature, rgb=rgb, strength=strength)


#: name -> (temperature or None, rgb, direction from the observer at the origin)
EMITTERS = {
    "hot": (3000.0, None, (1.0, 0.0, 0.0)),
    "cold": (9000.0, None, (0.0, 1.0, 0.0)),
    "rgb": (None, (0.2, 0.9, 0.3), (-1.0, 0.0, 0.0)),
}
LIGHT_T = 2000.0


def emitters_scene(engine="CYCLES", samples=8, light=True):
    """Blackbody spheres at 3000 K and 9000 K, an RGB sphere, a floor, a 2000 K point light."""
    sc = scene_kit.fresh_scene(engine=engine, samples=samples, factory_settings=True)
    if engine != "CYCLES":
        sc.eevee.use_shadows = False
        sc.eevee.use_raytracing = False
    for name, (t, rgb, d) in EMITTERS.items():
        bpy.ops.mesh.primitive_uv_sphere_add(radius=0.8, location=[3 * c for c in d],
                                             segments=16, ring_count=8)
        ob = bpy.context.object
        ob.name = name
        ob.data.materials.append(emissive_material(name, t, rgb))
    bpy.ops.mesh.primitive_plane_add(size=30, location=(0, 0, -1.5))
    bpy.context.object.name = "floor"
    if light:
        bpy.ops.object.light_add(type="POINT", location=(0, -2, 2))
        lamp = bpy.context.object
        lamp.name = "lamp"
        lamp.data.energy = 300
        lamp.data.use_temperature = True
        lamp.data.temperature = LIGHT_T
    w = bpy.data.worlds.new("world")
    sc.world = w
    w.node_tree.nodes["Background"].inputs["Color"].default_value = (0.02, 0.02, 0.03, 1)
    scene_kit.add_camera(rotation=(0.0, 0.0, 0.0))
    return sc


def field(d):
    """The world's colour as a function of direction (what the world shader below computes)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([1 + 0.5 * np.sin(7 * x + 5 * y), 1 + 0.5 * np.cos(6 * y - 7 * z),
                     1 + 0.4 * np.sin(5 * z + 4 * x)], axis=-1)


def field_world_scene(filter_width=0.01, samples=1):
    """Emissive world whose colour is :func:`field` of the view direction (Generated coords).

    A world shader's Generated coordinate is exactly the unit view direction, so the expected
    map is computed in numpy, independently of Blender.  With a tiny pixel filter and one
    sample, every pixel is the field at its centre.
    """
    sc = scene_kit.fresh_scene(samples=samples, adaptive_sampling=False,
                               filter_width=filter_width, factory_settings=True)
    w = bpy.data.worlds.new("field")
    sc.world = w
    nt = w.node_tree
    tc = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(tc.outputs["Generated"], sep.inputs[0])
    x, y, z = sep.outputs

    def lin(a, u, b, v):  # a u + b v
        return scene_kit.math_node(nt, "MULTIPLY_ADD", v, b,
                                   scene_kit.math_node(nt, "MULTIPLY", u, a))

    def wave(op, arg, amp):  # 1 + amp op(arg)
        return scene_kit.math_node(nt, "MULTIPLY_ADD", scene_kit.math_node(nt, op, arg), amp, 1.0)

    comb = nt.nodes.new("ShaderNodeCombineXYZ")
    nt.links.new(wave("SINE", lin(7, x, 5, y), 0.5), comb.inputs[0])
    nt.links.new(wave("COSINE", lin(6, y, -7, z), 0.5), comb.inputs[1])
    nt.links.new(wave("SINE", lin(5, z, 4, x), 0.4), comb.inputs[2])
    nt.links.new(comb.outputs[0], nt.nodes["Background"].inputs["Color"])
    # the capture ignores the camera's rotation
    scene_kit.add_camera("cam", location=(1.0, 2.0, 3.0), rotation=(0.3, 0.2, 0.1))
    return sc


def cone_sums(rmap, direction, cos_min=0.99):
    """Per-basis and combined radiance summed over map pixels within a cone."""
    d = sphere.equirect_directions(rmap.width, rmap.height)
    sel = d @ np.asarray(direction, float) > cos_min
    return ([float(b[sel].sum()) for b in rmap.basis], float(rmap.combined[sel].sum()))


def scene_settings(sc):
    """What a capture must leave as it found it."""
    r = sc.render
    vl = sc.view_layers[0]
    return dict(
        engine=r.engine, res=(r.resolution_x, r.resolution_y, r.resolution_percentage),
        filepath=r.filepath, fmt=(r.image_settings.media_type, r.image_settings.file_format,
                                  r.image_settings.color_depth, r.image_settings.exr_codec),
        flags=(r.film_transparent, r.use_persistent_data, r.use_compositing),
        camera=sc.camera.name, frame=sc.frame_current,
        lightgroups=[lg.name for lg in vl.lightgroups], aovs=[a.name for a in vl.aovs],
        passes=(vl.use_pass_emit, vl.use_pass_environment),
        object_groups={o.name: o.lightgroup for o in bpy.data.objects},
        world_group=sc.world.lightgroup if sc.world else None,
        objects=sorted(o.name for o in bpy.data.objects),
        cameras=len(bpy.data.cameras),
        nodes={m.name: len(m.node_tree.nodes) for m in bpy.data.materials if m.node_tree},
        samples=(sc.cycles.samples, sc.eevee.taa_render_samples),
    )


# --------------------------------------------------------------------------------------------
# Scene analysis
# --------------------------------------------------------------------------------------------

def test_analysis_finds_the_scene_temperatures():
    sc = emitters_scene()
    plan = scene_analysis.analyse_scene(sc, default_temperature=6504.4)
    assert plan.temperatures == (2000.0, 3000.0, 6504.0, 9000.0)
    assert plan.default_temperature == 6504.0
    assert plan.object_temperature("hot") == 3000.0
    assert plan.object_temperature("cold") == 9000.0
    assert plan.object_temperature("rgb") == 6504.0
    assert plan.object_temperature("lamp") == LIGHT_T
    assert plan.object_temperature("floor") is None  # not an emitter
    assert plan.world_temperature == 6504.0
    assert plan.material_temperatures == {"hot": 3000.0, "cold": 9000.0, "rgb": 6504.0}
    assert plan.warnings == ()
    assert plan.names() == ["T2000", "T3000", "T6504", "T9000"]


def test_analysis_dedups_to_one_kelvin_and_omits_an_unused_default():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    for i, t in enumerate((3000.2, 2999.8, 5000.0)):
        bpy.ops.mesh.primitive_plane_add(location=(i * 3, 0, 0))
        bpy.context.object.data.materials.append(emissive_material(f"m{i}", t))
    plan = scene_analysis.analyse_scene(sc)  # no world: nothing without a temperature
    assert plan.temperatures == (3000.0, 5000.0)
    assert not plan.uses_default


def _group(nt_name, temperature):
    """A node group 'Glow' whose output is Blackbody(Group Input 'T') -> Emission."""
    g = bpy.data.node_groups.new(nt_name, "ShaderNodeTree")
    g.interface.new_socket("T", in_out="INPUT", socket_type="NodeSocketFloat")
    g.interface.new_socket("Shader", in_out="OUTPUT", socket_type="NodeSocketShader")
    gi = g.nodes.new("NodeGroupInput")
    go = g.nodes.new("NodeGroupOutput")
    bb = g.nodes.new("ShaderNodeBlackbody")
    em = g.nodes.new("ShaderNodeEmission")
    g.links.new(gi.outputs["T"], bb.inputs["Temperature"])
    g.links.new(bb.outputs[0], em.inputs["Color"])
    g.links.new(em.outputs[0], go.inputs["Shader"])
    return g


def test_analysis_follows_groups_reroutes_and_warns_about_what_it_cannot_split():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene

    def plane(name, x):
        bpy.ops.mesh.primitive_plane_add(location=(x, 0, 0))
        ob = bpy.context.object
        ob.name = name
        return ob

    # 1. Blackbody (through a Value node and a reroute) inside a node group.
    m = bpy.data.materials.new("grouped")
    nt = m.node_tree
    _clear_tree(nt)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    grp = nt.nodes.new("ShaderNodeGroup")
    grp.node_tree = _group("Glow", 0)
    val = nt.nodes.new("ShaderNodeValue")
    val.outputs[0].default_value = 4200.0
    rr = nt.nodes.new("NodeReroute")
    nt.links.new(val.outputs[0], rr.inputs[0])
    nt.links.new(rr.outputs[0], grp.inputs["T"])
    nt.links.new(grp.outputs[0], out.inputs["Surface"])
    plane("grouped", 0).data.materials.append(m)

    # 2. A temperature driven by a texture: followed per pixel (VARYING, no warning); the
    #    same mixed with a constant Blackbody in one Emission: default basis + warning.
    m = emissive_material("driven", 3000.0)
    nt = m.node_tree
    tex = nt.nodes.new("ShaderNodeTexNoise")
    nt.links.new(tex.outputs["Fac"], nt.nodes["Blackbody"].inputs["Temperature"])
    plane("driven", 3).data.materials.append(m)
    m = emissive_material("driven_mix", 3000.0)
    nt = m.node_tree
    tex = nt.nodes.new("ShaderNodeTexNoise")
    nt.links.new(tex.outputs["Fac"], nt.nodes["Blackbody"].inputs["Temperature"])
    bb2 = nt.nodes.new("ShaderNodeBlackbody")
    bb2.inputs[0].default_value = 4200.0
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    nt.links.new(nt.nodes["Blackbody"].outputs[0], mix.inputs["A"])
    nt.links.new(bb2.outputs[0], mix.inputs["B"])
    nt.links.new(mix.outputs["Result"], nt.nodes["Emission"].inputs["Color"])
    plane("driven_mix", 18).data.materials.append(m)

    # 3. Principled BSDF emission at 1500 K (tinted through a Multiply).
    m = bpy.data.materials.new("principled")
    nt = m.node_tree
    p = nt.nodes["Principled BSDF"]
    bb = nt.nodes.new("ShaderNodeBlackbody")
    bb.inputs[0].default_value = 1500.0
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = "MULTIPLY"
    mix.inputs["Factor"].default_value = 1.0
    nt.links.new(bb.outputs[0], mix.inputs["A"])
    mix.inputs["B"].default_value = (1.0, 0.5, 0.5, 1.0)
    nt.links.new(mix.outputs["Result"], p.inputs["Emission Color"])
    p.inputs["Emission Strength"].default_value = 2.0
    plane("principled", 6).data.materials.append(m)

    # 4. A material mixing 2500 K (weight 0.8) and 8000 K (0.2): dominant 2500 K + warning.
    m = bpy.data.materials.new("mixed")
    nt = m.node_tree
    _clear_tree(nt)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    ms = nt.nodes.new("ShaderNodeMixShader")
    ms.inputs["Fac"].default_value = 0.2
    for k, t in ((1, 2500.0), (2, 8000.0)):
        em = nt.nodes.new("ShaderNodeEmission")
        bb = nt.nodes.new("ShaderNodeBlackbody")
        bb.inputs[0].default_value = t
        nt.links.new(bb.outputs[0], em.inputs["Color"])
        nt.links.new(em.outputs[0], ms.inputs[k])
    nt.links.new(ms.outputs[0], out.inputs["Surface"])
    plane("mixed", 9).data.materials.append(m)

    # 5. An object with two slots: 3/4 of its faces at 3300 K, 1/4 at 7700 K.
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=3, y_subdivisions=3, location=(12, 0, 0))
    ob = bpy.context.object
    ob.name = "two_slots"
    ob.data.materials.append(emissive_material("slot_a", 3300.0))
    ob.data.materials.append(emissive_material("slot_b", 7700.0))
    ob.data.polygons[0].material_index = 1  # 1 of 4 faces

    # 6. A non-emitting Principled BSDF (Emission Strength 0): not an emitter.
    plane("dull", 15).data.materials.append(bpy.data.materials.new("dull"))

    # 7. A world lit by a 12000 K blackbody; an RGB light.
    w = bpy.data.worlds.new("w")
    sc.world = w
    bb = w.node_tree.nodes.new("ShaderNodeBlackbody")
    bb.inputs[0].default_value = 12000.0
    w.node_tree.links.new(bb.outputs[0], w.node_tree.nodes["Background"].inputs["Color"])
    bpy.ops.object.light_add(type="SUN")
    bpy.context.object.name = "sun"

    plan = scene_analysis.analyse_scene(sc, engine="CYCLES")
    assert plan.object_temperature("grouped") == 4200.0
    assert plan.object_temperature("driven") == scene_analysis.VARYING
    assert plan.varying_materials["driven"].blackbody == "Blackbody"
    assert plan.object_temperature("driven_mix") == 4200.0  # dominant (tie: a real one)
    assert "driven_mix" not in plan.varying_materials
    assert plan.object_temperature("principled") == 1500.0
    assert plan.object_temperature("mixed") == 2500.0
    assert plan.object_temperature("two_slots") == 3300.0
    assert plan.object_temperature("dull") is None
    assert plan.object_temperature("sun") == scene_analysis.DEFAULT_TEMPERATURE
    assert plan.world_temperature == 12000.0
    assert plan.material_temperatures["slot_b"] == 7700.0  # the per-material rule (Eevee)
    # Cycles separates the mixed material's two bases and the two slots: no warning for them.
    assert plan.temperatures == (scene_analysis.VARYING, 1500.0, 2500.0, 3300.0, 4200.0,
                                 6504.0, 7700.0, 8000.0, 12000.0)
    assert set(plan.separable_materials["mixed"]) == {2500.0, 8000.0}
    assert plan.material_bases["mixed"] == pytest.approx({2500.0: 0.8, 8000.0: 0.2})
    text = "\n".join(plan.warnings)
    assert "material 'driven_mix'" in text and "not a constant" in text
    assert "several Blackbody nodes" in text and "material 'driven'" not in text
    assert "material 'driven_mix' mixes temperatures" in text
    assert len(plan.warnings) == 2
    # Eevee separates the mixed material's first-hit emission basis by basis too (the capture's
    # EeveeBasisRenders): no warning for it, both of its bases are in the plan.
    eevee = scene_analysis.analyse_scene(sc, engine="BLENDER_EEVEE")
    text = "\n".join(eevee.warnings)
    assert "material 'mixed'" not in text
    assert set(eevee.separable_materials["mixed"]) == {2500.0, 8000.0}
    assert 8000.0 in eevee.temperatures and 2500.0 in eevee.temperatures


# --------------------------------------------------------------------------------------------
# (a) Per-basis passes (Cycles light groups)
# --------------------------------------------------------------------------------------------

def test_cycles_bases_add_up_and_each_emitter_lands_in_its_own_basis():
    sc = emitters_scene(samples=8)
    before = scene_settings(sc)
    calls = []
    rm = capture.capture_radiance_map(sc, face_size=24, progress=lambda f, m: calls.append(f))
    assert scene_settings(sc) == before
    assert calls == pytest.approx([k / 6 for k in range(1, 7)])
    assert rm.temperatures == (2000.0, 3000.0, 6504.0, 9000.0)
    assert rm.combined.shape == (48, 96, 3) and rm.method == "cube" and rm.engine == "CYCLES"
    assert rm.observer == (0.0, 0.0, 0.0) and rm.face_size == 24
    assert np.isfinite(rm.combined).all()
    # Light groups sum to the (noisy) combined pass up to float rounding.
    assert rm.residual < 1e-5
    np.testing.assert_allclose(rm.basis_sum(), rm.combined, atol=1e-5 * rm.combined.max())
    index = {t: k for k, t in enumerate(rm.temperatures)}
    for name, (t, _, d) in EMITTERS.items():
        parts, total = cone_sums(rm, d)
        own = index[t if t is not None else 6504.0]
        assert total > 10
        assert parts[own] == pytest.approx(total, rel=1e-4), name
    # The floor is lit by the 2000 K lamp (and by the spheres): its basis shows there.
    parts, total = cone_sums(rm, (0.0, -0.3, -1.0), cos_min=0.95)
    assert parts[index[2000.0]] > 0.3 * total


def test_cycles_object_with_two_temperatures_is_split_per_basis():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.samples = 2
    sc.cycles.use_denoising = False
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=3, y_subdivisions=3, size=2,
                                    location=(3, 0, 0), rotation=(0, np.pi / 2, 0))
    ob = bpy.context.object
    ob.data.materials.append(emissive_material("big", 3300.0))
    ob.data.materials.append(emissive_material("small", 7700.0))
    ob.data.polygons[0].material_index = 1
    bpy.ops.object.camera_add(location=(0, 0, 0))
    sc.camera = bpy.context.object
    names = {o.name for o in bpy.data.objects}
    rm = capture.capture_radiance_map(sc, face_size=16)
    # The capture splits the object per basis (restored afterwards): the 7700 K face is seen
    # in T7700 only, the three others in T3300 (no default basis: nothing without a
    # temperature).
    assert {o.name for o in bpy.data.objects} == names and not ob.hide_render
    assert rm.temperatures == (3300.0, 7700.0)
    hot, cold = rm.basis_for(3300.0).sum(), rm.basis_for(7700.0).sum()
    assert cold / (hot + cold) == pytest.approx(1 / 9, abs=0.03)  # 1 face of 9, same strength
    np.testing.assert_allclose(rm.basis_sum(), rm.combined, atol=1e-5)
    assert not any("several temperatures" in w for w in rm.info["warnings"])


def test_cycles_denoised_combined_still_equals_the_sum():
    sc = emitters_scene(samples=4)
    sc.cycles.use_denoising = True
    sc.cycles.denoiser = "OPENIMAGEDENOISE"
    rm = capture.capture_radiance_map(sc, face_size=16)
    # Denoising changes Combined but not the light-group passes: the gap is shared out.
    assert rm.residual > 1e-4
    np.testing.assert_allclose(rm.basis_sum(), rm.combined, atol=1e-5 * rm.combined.max())
    parts, total = cone_sums(rm, EMITTERS["hot"][2])
    assert parts[rm.temperatures.index(3000.0)] == pytest.approx(total, rel=1e-3)


def test_capture_at_another_frame_uses_the_camera_there_and_restores_the_frame():
    sc = emitters_scene(samples=1, light=False)
    cam = sc.camera
    cam.location = (0, 0, 0)
    cam.keyframe_insert("location", frame=1)
    cam.location = (0.5, -0.25, 0.125)
    cam.keyframe_insert("location", frame=10)
    sc.frame_set(1)
    rm = capture.capture_radiance_map(sc, frame=10, face_size=8)
    assert rm.observer == pytest.approx((0.5, -0.25, 0.125))
    assert rm.frame == 10
    assert sc.frame_current == 1 and tuple(cam.location) == pytest.approx((0, 0, 0))


# --------------------------------------------------------------------------------------------
# (b) Seams and poles, (c) equirect vs cube
# --------------------------------------------------------------------------------------------

def _seam_pole_masks(rm, pole_rows=2):
    d = sphere.equirect_directions(rm.width, rm.height)
    a = np.sort(np.abs(d), axis=-1)
    seam = a[..., 1] > 0.94 * a[..., 2]  # within ~1.8° of an edge between two faces
    rows = np.arange(rm.height)
    pole = np.broadcast_to(((rows < pole_rows) | (rows >= rm.height - pole_rows))[:, None],
                           seam.shape)
    return d, seam, pole, ~seam & ~pole


@pytest.mark.parametrize("filter_width, samples", [(0.01, 1), (1.5, 16)])
def test_cube_seams_and_poles_are_no_worse_than_face_interiors(filter_width, samples):
    sc = field_world_scene(filter_width, samples)
    rm = capture.capture_radiance_map(sc, face_size=32, samples=samples)
    d, seam, pole, interior = _seam_pole_masks(rm)
    err = np.abs(rm.combined - field(d)).max(axis=-1)
    assert pole.sum() == 4 * rm.width
    # Seam pixels lie along all 12 cube edges.
    order = np.argsort(-np.abs(d[seam]), axis=-1)[:, :2]
    signs = np.sign(np.take_along_axis(d[seam], order, axis=-1))
    edges = {frozenset(((int(a), int(sa)), (int(b), int(sb))))
             for (a, b), (sa, sb) in zip(order, signs)}
    assert len(edges) == 12
    assert err[seam].max() <= err[interior].max()
    assert err[pole].max() <= err[interior].max()
    # Bilinear stitching of 32-px faces (+ the pixel filter's blur at 1.5 px).
    assert err[interior].max() < (0.025 if filter_width < 0.1 else 0.05)
    assert err.mean() < (0.006 if filter_width < 0.1 else 0.012)


def test_equirect_rotation_reproduces_the_map_convention_exactly():
    sc = field_world_scene(0.01, 1)
    rm = capture.capture_radiance_map(sc, face_size=16, method="equirect", samples=1)
    assert rm.combined.shape == (32, 64, 3) and rm.method == "equirect"
    d = sphere.equirect_directions(64, 32)
    # Pixel-centre samples of the world field: equal up to float rounding.
    assert np.abs(rm.combined - field(d)).max() < 1e-4
    np.testing.assert_allclose(capture.PANORAMA_ROTATION,
                               [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], atol=1e-12)


def test_equirect_and_cube_methods_agree():
    sc = field_world_scene(0.01, 1)
    cube = capture.capture_radiance_map(sc, face_size=32, samples=1)
    pano = capture.capture_radiance_map(sc, face_size=32, method="equirect", samples=1)
    diff = np.abs(cube.combined - pano.combined)
    assert diff.max() < 0.025 and diff.mean() < 0.006
    # A scene with objects, light groups and a light: the bases agree too (up to noise).
    sc = emitters_scene(samples=16)
    cube = capture.capture_radiance_map(sc, face_size=24)
    pano = capture.capture_radiance_map(sc, face_size=24, method="equirect")
    assert pano.temperatures == cube.temperatures
    for name, (_, _, d) in EMITTERS.items():
        pc, tc = cone_sums(cube, d)
        pp, tp = cone_sums(pano, d)
        assert tp == pytest.approx(tc, rel=0.05), name
        np.testing.assert_allclose(pp, pc, rtol=0.05, atol=1e-3 * tc)
    np.testing.assert_allclose(pano.basis_sum(), pano.combined, atol=1e-5 * pano.combined.max())


# --------------------------------------------------------------------------------------------
# (d) Eevee, in a subprocess
# --------------------------------------------------------------------------------------------

def _eevee_job(out_path):
    """Subprocess body: Eevee and Cycles captures of the emitter scene, saved to an .npz."""
    sc = emitters_scene("BLENDER_EEVEE", samples=2)
    before = scene_settings(sc)
    ee = capture.capture_radiance_map(sc, face_size=16)
    restored = scene_settings(sc) == before
    cy = capture.capture_radiance_map(sc, face_size=16, engine="CYCLES", samples=16)
    arrays = {"ee_combined": ee.combined, "cy_combined": cy.combined,
              "ee_basis": np.stack(ee.basis), "cy_basis": np.stack(cy.basis)}
    meta = dict(ee_temperatures=ee.temperatures, cy_temperatures=cy.temperatures,
                ee_engine=ee.engine, restored=restored, warnings=ee.info["warnings"],
                ee_seconds=ee.info["timings"]["total"])
    np.savez(out_path, meta=json.dumps(meta), **arrays)


@pytest.mark.eevee
def test_eevee_capture_in_a_subprocess(tmp_path):
    if ctypes.util.find_library("EGL") is None:
        pytest.fail("Eevee needs Mesa's EGL (libEGL not found): "
                    "apt install libegl1 libegl-mesa0 libgl1-mesa-dri")
    out = tmp_path / "eevee.npz"
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), "eevee", str(out)],
                          capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        tail = (proc.stdout + proc.stderr)[-2000:]
        hint = (" (SIGABRT: Eevee could not get an EGL/OpenGL context; is Mesa's EGL installed? "
                "apt install libegl1 libegl-mesa0 libgl1-mesa-dri)"
                if proc.returncode in (-6, 134) else "")
        pytest.fail(f"Eevee capture subprocess exited with {proc.returncode}{hint}:\n{tail}")
    data = np.load(out)
    meta = json.loads(str(data["meta"]))
    assert meta["ee_engine"] == "BLENDER_EEVEE" and meta["restored"]
    # Eevee has no light groups: the 2000 K lamp's light lands in the default basis, so
    # there is no T2000 channel (Cycles has one), and a warning says so.
    assert meta["ee_temperatures"] == [3000.0, 6504.0, 9000.0]
    assert meta["cy_temperatures"] == [2000.0, 3000.0, 6504.0, 9000.0]
    assert any("'lamp' (T2000)" in w and "default basis" in w for w in meta["warnings"])
    ee_c, cy_c = data["ee_combined"], data["cy_combined"]
    ee_b, cy_b = data["ee_basis"], data["cy_basis"]
    assert np.isfinite(ee_c).all() and ee_c.max() > 1.0
    np.testing.assert_allclose(ee_b.sum(axis=0), ee_c, atol=1e-5 * ee_c.max())
    d = sphere.equirect_directions(ee_c.shape[1], ee_c.shape[0])
    temps = meta["ee_temperatures"]
    for name, (t, _, v) in EMITTERS.items():
        sel = d @ np.asarray(v) > 0.99
        own = temps.index(t if t is not None else 6504.0)
        cy_own = meta["cy_temperatures"].index(t if t is not None else 6504.0)
        # First-hit emission: each sphere in its own basis, matching Cycles' light group.
        assert ee_b[own][sel].sum() == pytest.approx(ee_c[sel].sum(), rel=0.02), name
        assert ee_b[own][sel].sum() == pytest.approx(cy_b[cy_own][sel].sum(), rel=0.05), name


# --------------------------------------------------------------------------------------------
# (e) Cache
# --------------------------------------------------------------------------------------------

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
    from test_ui import run_script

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


# --------------------------------------------------------------------------------------------
# (f) Bad input; the map file
# --------------------------------------------------------------------------------------------

def test_bad_input_gives_one_line_value_errors(tmp_path):
    sc = emitters_scene(samples=1, light=False)
    cam = sc.camera
    sc.camera = None
    with pytest.raises(ValueError, match="has no camera"):
        capture.capture_radiance_map(sc, face_size=8)
    with pytest.raises(ValueError, match="has no camera"):
        cache.cached_capture(sc, face_size=8, cache_dir=str(tmp_path))
    sc.camera = cam
    cases = [
        (dict(face_size=0), "face_size"),
        (dict(face_size=8, margin=0), "margin"),
        (dict(face_size=8, method="fisheye"), "method"),
        (dict(face_size=8, engine="BLENDER_WORKBENCH"), "CYCLES or BLENDER_EEVEE"),
        (dict(face_size=8, engine="BLENDER_EEVEE", method="equirect"), "needs Cycles"),
        (dict(face_size=8, samples=0), "samples"),
        (dict(face_size=8, default_temperature=-5.0), "default_temperature"),
        (dict(face_size=8, view_layer="nope"), "no view layer"),
    ]
    folder = tmp_path / "cache"
    for kwargs, msg in cases:
        with pytest.raises(ValueError, match=msg) as info:
            capture.capture_radiance_map(sc, **kwargs)
        assert "\n" not in str(info.value)
        # The cached capture refuses the same input and writes nothing, not even its folder.
        with pytest.raises(ValueError, match=msg) as info:
            cache.cached_capture(sc, cache_dir=str(folder), **kwargs)
        assert "\n" not in str(info.value)
        assert not folder.exists(), kwargs
    assert not os.listdir(tmp_path)


def test_map_file_round_trip_and_blender_sees_one_pass_per_basis(tmp_path):
    rng = np.random.default_rng(1)
    basis = [rng.random((8, 16, 3), dtype=np.float32) for _ in range(3)]
    rm = RadianceMap(temperatures=[3000, 5900, 6504], basis=basis, combined=sum(basis),
                     default_temperature=6504, observer=(1.0, -2.0, 0.5), face_size=4,
                     frame=7, engine="CYCLES", method="cube", residual=0.01,
                     info={"warnings": ["material 'x' mixes temperatures"]})
    path = tmp_path / "map.exr"
    rm.save(path)
    channels, attrs = exr.read_exr(path)
    assert sorted(channels) == sorted(f"Starbow.{p}.{c}" for p in ("Combined", "T3000", "T5900",
                                                                   "T6504") for c in "RGB")
    assert attrs["starbow/temperatures"] == [3000.0, 5900.0, 6504.0]
    assert attrs["starbow/observer"] == (1.0, -2.0, 0.5)
    for k in ("starbow/default_temperature", "starbow/face_size", "starbow/frame",
              "starbow/engine", "starbow/version", "starbow/format"):
        assert k in attrs
    back = RadianceMap.load(path)
    assert back.temperatures == rm.temperatures and back.observer == rm.observer
    assert (back.frame, back.face_size, back.engine, back.residual) == (7, 4, "CYCLES", 0.01)
    assert back.info["warnings"] == ["material 'x' mixes temperatures"]
    for a, b in zip(back.basis, rm.basis):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.basis_for(5900.4), rm.basis[1])
    # Blender opens it as a multilayer image: layer 'Starbow', one pass per basis.
    img = bpy.data.images.load(str(path))
    tree = bpy.data.node_groups.new("probe", "CompositorNodeTree")
    node = tree.nodes.new("CompositorNodeImage")
    node.image = img
    assert img.type == "MULTILAYER" and node.layer == "Starbow"
    # (5.0 adds an "Alpha" output after Combined; 5.2 and 5.3 do not.)
    assert compat.image_pass_outputs(node) == ["Combined", "T3000", "T5900", "T6504"]
    bpy.data.node_groups.remove(tree)
    bpy.data.images.remove(img)


def test_map_load_errors_are_one_line(tmp_path):
    with pytest.raises(ValueError, match="no such radiance map"):
        RadianceMap.load(tmp_path / "missing.exr")
    junk = tmp_path / "junk.exr"
    junk.write_bytes(b"hello")
    with pytest.raises(ValueError) as info:
        RadianceMap.load(junk)
    assert "\n" not in str(info.value) and str(junk) in str(info.value)
    plain = tmp_path / "plain.exr"
    exr.write_exr(plain, {c: np.zeros((2, 4), np.float32) for c in "RGB"})
    with pytest.raises(ValueError, match="not a Starbow radiance map"):
        RadianceMap.load(plain)
    with pytest.raises(ValueError, match="distinct and ascending"):
        RadianceMap(temperatures=[5000, 3000], basis=[np.zeros((2, 4, 3))] * 2,
                    combined=np.zeros((2, 4, 3)), default_temperature=6504,
                    observer=(0, 0, 0), face_size=1)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "eevee":
        _eevee_job(sys.argv[2])
    else:
        sys.exit("usage: test_capture.py eevee OUT.npz")
