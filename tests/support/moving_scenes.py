"""The moving-object scenes of ``tests/test_moving_objects.py`` (imports bpy): a camera at the
origin looking along +x and a 6000 K emitting sphere passing it, placed so that the light now
reaching the camera left it 6 units straight ahead; and a render through Starbow's pipeline."""

import math

import bpy
import numpy as np

import scene_kit  # sample_scenes/scene_kit.py (on sys.path through the support package)
from starbow.addon.blender import pipeline

from .images import read_rgb

W, H = 96, 64
LENS, SENSOR = 30.0, 36.0
T = 6000.0
R = 1.0
DIST = 6.0


def camera_rotation_matrix(cam):
    return np.asarray(cam.matrix_world.to_3x3())


def sphere_scene(beta_e, samples=4, engine="CYCLES"):
    """Camera at the origin looking along +x; a 6000 K emitting UV sphere of radius 1 whose
    light reaching the camera now left it at (6, 0, 0); world black."""
    if engine == "CYCLES":
        sc = scene_kit.fresh_scene(engine=engine, samples=samples, resolution=(W, H),
                                   adaptive_sampling=False, filter_width=0.01,
                                   factory_settings=True)
    else:
        sc = scene_kit.fresh_scene(engine=engine, samples=samples, resolution=(W, H),
                                   factory_settings=True)
        sc.eevee.use_shadows = False
        sc.eevee.use_raytracing = False
    cam = scene_kit.add_camera(rotation=(math.pi / 2, 0.0, -math.pi / 2))
    cam.data.lens, cam.data.sensor_width = LENS, SENSOR
    cam.data.sensor_fit = "HORIZONTAL"
    cam.data.clip_end = 1000.0
    b = np.asarray(beta_e, float)
    centre = np.array([DIST, 0.0, 0.0]) + DIST * b  # τ = 6 for the retarded centre
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=R,
                                         location=tuple(centre))
    ob = bpy.context.active_object
    ob.name = "Ball"
    bpy.ops.object.shade_smooth()
    ob.data.materials.append(scene_kit.emission_material("Ball hot", T))
    ob.starbow.velocity = tuple(float(x) for x in b)
    return sc, cam, ob, centre


def render(sc, tmp_path, name, method, beta_obs=(0.0, 0.0, 0.0), effects="all"):
    path = tmp_path / f"{name}_{method}.exr"
    kw = dict(velocity=tuple(beta_obs), effects=effects, exposure=0.0)
    if method == "direct":
        settings = pipeline.FrameSettings(method="direct", **kw)
    elif method == "adaptive":
        settings = pipeline.FrameSettings(method="cubemap", capture="adaptive",
                                          cache_dir=str(tmp_path / "cache"), **kw)
    else:  # "cubemap" or "cubemap-<face size>"
        face = int(method.split("-")[1]) if "-" in method else 256
        settings = pipeline.FrameSettings(method="cubemap", capture="full", face_size=face,
                                          cache_dir=str(tmp_path / "cache"), **kw)
    result = pipeline.render_frame(sc, 1, str(path), settings)
    return read_rgb(path), result
