"""Scene analysis (addon/blender/scene_analysis.py): which temperatures a scene's emitters have,
followed through node groups, reroutes, Principled BSDF emission, mixed and multi-slot materials,
and what cannot be split (a warning).

Scenes are built in this process and never rendered.
"""

import bpy
import pytest

from starbow.addon.blender import scene_analysis
from support.scenes import LIGHT_T, emissive_material, emitters_scene


def _clear_tree(nt):
    for n in list(nt.nodes):
        nt.nodes.remove(n)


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
