"""bpy scenes around the camera of the spectral tests, and renders of them (imports bpy).

Tiny (:data:`RES` × :data:`RES` pixels, a :data:`FOV` camera at the origin looking along +x),
with UV spheres of radius 20 around the camera (:func:`big_sphere`):

* :func:`lava_scene`: Emission(Blackbody(T)) with T = MapRange(normalize(position).z,
  −1…1 → :data:`T_LO`…:data:`T_HI`): every direction has its own temperature
  (``tests/test_varying_temperature.py``, ``benchmarks/bench_vartemp_capture.py``);
* :func:`eevee_mixed_scene`: above latitude −:data:`LAT_EDGE` one material mixing
  :data:`EEVEE_MIX_T` by a position-driven Mix Shader, below it a plain :data:`PLAIN_T`
  emission (``tests/test_spectral_separation.py``, ``benchmarks/bench_eevee_mixed.py``).

:func:`ordinary_render` renders a scene as Blender does, :func:`pipeline_render` through
Starbow's pipeline; both read the frame back (:func:`support.images.read_rgb`).
"""

import math

import bpy
import numpy as np

import scene_kit  # sample_scenes/scene_kit.py (on sys.path through the support package)
from starbow.addon.blender import pipeline

from .images import read_rgb

RES = 32
FOV = math.pi / 2
#: The latitude of the edges between the bands of the spectral tests' skies.
LAT_EDGE = math.radians(30.0)
#: The lava's temperature range.
T_LO, T_HI = 2500.0, 10000.0
#: The Eevee mixed sphere's two mixed temperatures and its plain one.
EEVEE_MIX_T = (3500.0, 10000.0)
PLAIN_T = 5900.0


def camera_directions(ob):
    """World view directions (RES, RES, 3) of the pixels of a square perspective camera."""
    tan = math.tan(FOV / 2)
    c = (np.arange(RES) + 0.5) / RES * 2 - 1
    x, y = np.meshgrid(c * tan, -c * tan)
    d = np.stack([x, y, -np.ones_like(x)], axis=-1) @ np.asarray(ob.matrix_world.to_3x3()).T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def camera_scene(engine="CYCLES", samples=4):
    """A fresh scene of :data:`RES` × :data:`RES` pixels, its camera at the origin looking
    along +x (a :data:`FOV` field of view); returns ``(scene, camera)``."""
    sc = scene_kit.fresh_scene(engine=engine, samples=samples, resolution=(RES, RES),
                               adaptive_sampling=False, factory_settings=True)
    if engine != "CYCLES":
        sc.eevee.use_shadows = False
        sc.eevee.use_raytracing = False
    cam = scene_kit.add_camera(rotation=(math.pi / 2, 0.0, -math.pi / 2))  # along +x
    cam.data.angle = FOV
    cam.data.clip_end = 1000.0
    return sc, cam


def big_sphere(name):
    """A UV sphere of radius 20 around the camera, named ``name``."""
    bpy.ops.mesh.primitive_uv_sphere_add(radius=20, segments=32, ring_count=6)
    ob = bpy.context.object
    ob.name = name
    return ob


def eevee_mixed_scene():
    """A sphere around the camera: above latitude −30° one material mixing 3 500 K and
    10 000 K emission by a Mix Shader whose factor is f = (1 + z)/2 of the normalised position
    (so f is known in every rest-frame direction), below it a plain 5 900 K emission."""
    sc, cam = camera_scene("BLENDER_EEVEE", samples=2)
    m = bpy.data.materials.new("mix_3500_10000")
    nt = m.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    mix = nt.nodes.new("ShaderNodeMixShader")
    mix.name = "Mix"
    geo = nt.nodes.new("ShaderNodeNewGeometry")
    norm = nt.nodes.new("ShaderNodeVectorMath")
    norm.operation = "NORMALIZE"
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    fac = nt.nodes.new("ShaderNodeMath")
    fac.operation = "MULTIPLY_ADD"
    fac.inputs[1].default_value = 0.5
    fac.inputs[2].default_value = 0.5
    nt.links.new(geo.outputs["Position"], norm.inputs[0])
    nt.links.new(norm.outputs["Vector"], sep.inputs[0])
    nt.links.new(sep.outputs["Z"], fac.inputs[0])
    nt.links.new(fac.outputs[0], mix.inputs["Fac"])
    for k, t in enumerate(EEVEE_MIX_T):
        em = nt.nodes.new("ShaderNodeEmission")
        em.name = f"E{int(t)}"
        bb = nt.nodes.new("ShaderNodeBlackbody")
        bb.inputs[0].default_value = t
        em.inputs["Strength"].default_value = 1.0
        nt.links.new(bb.outputs[0], em.inputs["Color"])
        nt.links.new(em.outputs[0], mix.inputs[1 + k])
    nt.links.new(mix.outputs[0], out.inputs["Surface"])
    ob = big_sphere("sky")
    ob.data.materials.append(m)
    ob.data.materials.append(scene_kit.emission_material("plain", PLAIN_T, strength=1.0))
    for p in ob.data.polygons:
        lat = math.asin(max(-1.0, min(1.0, p.center.z / p.center.length)))
        p.material_index = 1 if lat < -LAT_EDGE else 0
    return sc, cam


def lava_material():
    """Emission(Blackbody(MapRange(normalize(position).z, −1…1 → T_LO…T_HI)))."""
    m = bpy.data.materials.new("lava")
    nt = m.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    em = nt.nodes.new("ShaderNodeEmission")
    bb = nt.nodes.new("ShaderNodeBlackbody")
    geo = nt.nodes.new("ShaderNodeNewGeometry")
    nrm = nt.nodes.new("ShaderNodeVectorMath")
    nrm.operation = "NORMALIZE"
    sxyz = nt.nodes.new("ShaderNodeSeparateXYZ")
    mr = nt.nodes.new("ShaderNodeMapRange")
    for k, v in (("From Min", -1.0), ("From Max", 1.0), ("To Min", T_LO), ("To Max", T_HI)):
        mr.inputs[k].default_value = v
    nt.links.new(geo.outputs["Position"], nrm.inputs[0])
    nt.links.new(nrm.outputs[0], sxyz.inputs[0])
    nt.links.new(sxyz.outputs["Z"], mr.inputs["Value"])
    nt.links.new(mr.outputs["Result"], bb.inputs["Temperature"])
    nt.links.new(bb.outputs[0], em.inputs["Color"])
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    return m


def lava_scene(engine="CYCLES"):
    """The lava sphere around the camera (:func:`lava_material`); returns ``(scene, camera)``."""
    sc, cam = camera_scene(engine)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=20, segments=32, ring_count=16)
    ob = bpy.context.object
    ob.name = "lava"
    ob.data.materials.append(lava_material())
    return sc, cam


def ordinary_render(sc, path):
    """Render ``sc`` as Blender does (F12, no Starbow) into the EXR ``path``; its RGB."""
    s = sc.render.image_settings
    s.media_type, s.file_format, s.color_depth = "IMAGE", "OPEN_EXR", "32"
    sc.render.filepath = str(path)
    assert "FINISHED" in bpy.ops.render.render(write_still=True, scene=sc.name)
    return read_rgb(path)


def pipeline_render(sc, tmp_path, name, beta, method, face_size=48):
    """Render frame 1 of ``sc`` at ``beta`` through Starbow's pipeline (``method`` "direct" or
    "cubemap", a full capture of ``face_size``-px faces), every effect; ``(RGB, FrameResult)``."""
    path = tmp_path / f"{name}_{method}.exr"
    kw = dict(velocity=tuple(beta), samples=None, effects="all", exposure=0.0)
    if method == "direct":
        settings = pipeline.FrameSettings(method="direct", **kw)
    else:
        settings = pipeline.FrameSettings(method="cubemap", capture="full", face_size=face_size,
                                          cache_dir=str(tmp_path / "cache"), **kw)
    result = pipeline.render_frame(sc, 1, str(path), settings)
    return read_rgb(path), result


def saved(folder, name):
    """Save the open file as ``folder/name.blend`` (a copy) for :func:`reopened`."""
    path = str(folder / f"{name}.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)
    return path


def reopened(path):
    """The scene of ``path``, opened afresh: a module's scene for each of its tests, whatever
    an earlier test (in any order) did to ``bpy.data``."""
    bpy.ops.wm.open_mainfile(filepath=path)
    return bpy.context.scene
