"""bpy scene builders of the capture tests (this module imports bpy).

* :func:`emitters_scene`: blackbody spheres at 3000 K and 9000 K, an RGB sphere, a floor, a
  2000 K point light (:data:`EMITTERS`, :data:`LIGHT_T`): one basis channel each;
* :func:`field_world_scene`: an emissive world whose colour is :func:`support.sky.sky` of the
  view direction, so every capture of it is known exactly in numpy;
* :func:`scene_settings`: what a capture must leave as it found it.

Used by ``tests/test_capture.py``, ``test_scene_analysis.py``, ``test_cache.py``,
``test_adaptive.py``, ``test_spectral_separation.py`` and ``benchmarks/bench_capture.py``,
``bench_adaptive.py``.
"""

import bpy

import scene_kit  # sample_scenes/scene_kit.py (on sys.path through the support package)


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


def field_world_scene(filter_width=0.01, samples=1):
    """Emissive world whose colour is :func:`support.sky.sky` of the view direction (Generated
    coords).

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
