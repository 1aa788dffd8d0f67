"""``cache.scene_is_static``: one map serves every frame only while nothing the capture sees
changes with the frame.

For each kind of animation the function looks for, the smallest scene that has it: captured at
frame 1 and then at frame 2 (:func:`starbow.addon.blender.cache.cached_capture`), frame 2 does
not reuse frame 1's map, while the same scene without it does (the control).  Where one check
covers a list (the time-dependent modifiers, the scene-time and simulation nodes), each entry
is checked on the cache key alone (the key of frame 2 is not frame 1's), without rendering.

Cycles renders run in this process (a 16 × 16 px emitter, 8 px faces, 1 sample).
"""

import os

import numpy as np
import pytest

import bpy  # noqa: E402  (a missing bpy is an error, not a skip)

import support  # noqa: E402,F401  (sample_scenes/ on sys.path)
import scene_kit  # noqa: E402
from starbow.addon.blender import cache  # noqa: E402

FACE = 8


def still_scene(world=None):
    """A 3000 K square in front of a still camera; ``world``: an RGBA colour for the world's
    background (default none)."""
    sc = scene_kit.fresh_scene(samples=1, factory_settings=True)
    sc.frame_start, sc.frame_end = 1, 2
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(0.0, 3.0, 0.0),
                                     rotation=(np.pi / 2, 0.0, 0.0))
    plane = bpy.context.object
    plane.name = "square"
    plane.data.materials.append(scene_kit.emission_material("hot", 3000.0))
    scene_kit.add_camera()
    if world is not None:
        sc.world = bpy.data.worlds.new("world")
        sc.world.node_tree.nodes["Background"].inputs["Color"].default_value = world
    return sc, plane


def frame_2_reuses_frame_1(sc, tmp_path):
    """Capture frame 1 (a new map), then frame 2: whether frame 2 reused frame 1's map (and
    the maps)."""
    kw = dict(face_size=FACE, samples=1, cache_dir=str(tmp_path / "cache"))
    first = cache.cached_capture(sc, frame=1, **kw)
    assert not first.info["cache"]["hit"]
    second = cache.cached_capture(sc, frame=2, **kw)
    return second.info["cache"]["hit"], first, second


def key_has_the_frame(sc):
    """Whether frame 2's cache key differs from frame 1's (the state held fixed)."""
    args = dict(face_size=FACE, margin=1, engine=None, samples=1, method="cube",
                default_temperature=6504.0, state="held fixed")
    return cache.capture_key(sc, frame=1, **args)[0] != cache.capture_key(sc, frame=2, **args)[0]


def mean_rgb(rmap):
    return rmap.combined.reshape(-1, rmap.combined.shape[-1])[:, :3].mean(axis=0)


def test_a_still_scene_reuses_one_map_for_every_frame(tmp_path):
    """The control: nothing animated, frame 2 reuses frame 1's map."""
    sc, _ = still_scene()
    assert cache.scene_is_static(sc)
    assert frame_2_reuses_frame_1(sc, tmp_path)[0]


# --------------------------------------------------------------------------------------------
# Animation data: actions, drivers, NLA
# --------------------------------------------------------------------------------------------

def _key(idb, data_path, values, index=-1):
    """Keys ``values`` at frames 1, 2, … on ``idb``'s ``data_path``."""
    for frame, value in enumerate(values, start=1):
        prop = getattr(idb, data_path)
        if index >= 0:
            prop[index] = value
        else:
            setattr(idb, data_path, value)
        idb.keyframe_insert(data_path, index=index, frame=frame)


def test_a_keyed_object_is_not_reused(tmp_path):
    sc, plane = still_scene()
    _key(plane, "location", [0.0, 0.5], index=2)
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_a_keyed_camera_position_is_not_reused(tmp_path):
    """The camera's own action is exempt only for Starbow's velocity settings."""
    sc, _ = still_scene()
    _key(sc.camera, "location", [0.0, 0.5], index=0)
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def _key_paths(ob, paths):
    """An action on ``ob`` with F-curves on ``paths`` (``(data path, index)``), keyed at frames 1
    and 2 (the paths need not resolve: Starbow is not registered here)."""
    ob.animation_data_create()
    ob.animation_data.action = action = bpy.data.actions.new("keys")
    for path, index in paths:
        fc = action.fcurve_ensure_for_datablock(ob, path, index=index)
        fc.keyframe_points.insert(1, 0.1)
        fc.keyframe_points.insert(2, 0.6)


def test_keys_on_other_camera_settings_are_not_reused(tmp_path):
    """A Starbow camera setting that changes what the map holds (the default temperature of
    RGB content), keyed: not a velocity key, so the frame is in the key."""
    sc, _ = still_scene()
    _key_paths(sc.camera, [("starbow.speed", 0), ("starbow.default_temperature", 0)])
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_keys_on_the_camera_velocity_alone_reuse_the_map(tmp_path):
    """β changes how the map is looked at, not what it holds: keys on the camera's
    ``starbow.velocity`` / ``starbow.speed`` keep the scene static."""
    sc, _ = still_scene()
    _key_paths(sc.camera, [("starbow.speed", 0), ("starbow.velocity", 1)])
    assert cache.scene_is_static(sc)
    assert frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_a_driver_is_not_reused(tmp_path):
    sc, plane = still_scene()
    fc = plane.driver_add("location", 2)
    fc.driver.expression = "frame / 4"
    assert not plane.animation_data.action and not plane.animation_data.nla_tracks
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_an_nla_strip_is_not_reused(tmp_path):
    """An action played by an NLA strip only (no active action)."""
    sc, plane = still_scene()
    _key(plane, "location", [0.0, 0.5], index=2)
    ad = plane.animation_data
    action = ad.action
    ad.nla_tracks.new().strips.new("lift", 1, action)
    ad.action = None
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_drivers_of_the_compositor_reuse_the_map(tmp_path):
    """The compositor (where Set Up Relativistic Compositor drives the lens from the camera)
    never runs in a capture, so its animation keeps the scene static."""
    sc, _ = still_scene()
    tree = bpy.data.node_groups.new("lens", "CompositorNodeTree")
    math = tree.nodes.new("ShaderNodeMath")
    math.inputs[0].driver_add("default_value").driver.expression = "frame"
    _key(math.inputs[1], "default_value", [0.0, 1.0])
    assert tree.animation_data.drivers and tree.animation_data.action
    assert cache.scene_is_static(sc)
    assert frame_2_reuses_frame_1(sc, tmp_path)[0]


# --------------------------------------------------------------------------------------------
# Time without animation data: modifiers, nodes, simulations, sequences, caches, the seed
# --------------------------------------------------------------------------------------------

#: Modifiers whose result changes with the frame with no animation data at all.
TIME_MODIFIERS = ["CLOTH", "SOFT_BODY", "FLUID", "DYNAMIC_PAINT", "OCEAN", "PARTICLE_SYSTEM",
                  "EXPLODE", "WAVE", "MESH_CACHE", "MESH_SEQUENCE_CACHE", "BUILD"]


def test_a_wave_modifier_is_not_reused(tmp_path):
    sc, plane = still_scene()
    plane.modifiers.new("wave", "WAVE")
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


@pytest.mark.parametrize("kind", TIME_MODIFIERS)
def test_each_time_modifier_keys_the_frame(kind):
    sc, plane = still_scene()
    assert not key_has_the_frame(sc)
    plane.modifiers.new(kind.lower(), kind)
    assert key_has_the_frame(sc)


def _geometry_nodes(plane, name):
    """A Geometry Nodes modifier on ``plane`` with a new group (input → output)."""
    tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    gin = tree.nodes.new("NodeGroupInput")
    gout = tree.nodes.new("NodeGroupOutput")
    plane.modifiers.new(name, "NODES").node_group = tree
    return tree, gin.outputs[0], gout.inputs[0]


def test_a_scene_time_node_is_not_reused(tmp_path):
    """Geometry nodes that move the square by the scene's time."""
    sc, plane = still_scene()
    tree, geo_in, geo_out = _geometry_nodes(plane, "rise")
    move = tree.nodes.new("GeometryNodeSetPosition")
    time_node = tree.nodes.new("GeometryNodeInputSceneTime")
    offset = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(time_node.outputs["Seconds"], offset.inputs["Z"])
    tree.links.new(offset.outputs[0], move.inputs["Offset"])
    tree.links.new(geo_in, move.inputs["Geometry"])
    tree.links.new(move.outputs["Geometry"], geo_out)
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_a_simulation_zone_is_not_reused(tmp_path):
    """A simulation zone that moves the square a little every frame."""
    sc, plane = still_scene()
    tree, geo_in, geo_out = _geometry_nodes(plane, "drift")
    sim_in = tree.nodes.new("GeometryNodeSimulationInput")
    sim_out = tree.nodes.new("GeometryNodeSimulationOutput")
    sim_in.pair_with_output(sim_out)
    move = tree.nodes.new("GeometryNodeSetPosition")
    move.inputs["Offset"].default_value = (0.0, 0.0, 0.1)
    tree.links.new(geo_in, sim_in.inputs[0])
    tree.links.new(sim_in.outputs[1], move.inputs["Geometry"])
    tree.links.new(move.outputs["Geometry"], sim_out.inputs[0])
    tree.links.new(sim_out.outputs[0], geo_out)
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


@pytest.mark.parametrize("node", ["GeometryNodeInputSceneTime", "GeometryNodeSimulationInput",
                                  "GeometryNodeSimulationOutput", "GeometryNodeBake"])
def test_each_time_node_keys_the_frame(node):
    sc, plane = still_scene()
    tree, _, _ = _geometry_nodes(plane, "nodes")
    assert not key_has_the_frame(sc)
    tree.nodes.new(node)
    assert key_has_the_frame(sc)


def _world_image(sc, img):
    """The world's background shows ``img`` (an environment texture)."""
    sc.world = w = bpy.data.worlds.new("sky")
    w.cycles.sampling_method = "NONE"  # no importance map to build per face
    env = w.node_tree.nodes.new("ShaderNodeTexEnvironment")
    env.image = img
    w.node_tree.links.new(env.outputs["Color"], w.node_tree.nodes["Background"].inputs["Color"])
    return env


def _png(path, rgba):
    img = bpy.data.images.new(os.path.basename(path), 4, 4)
    img.filepath_raw, img.file_format = str(path), "PNG"
    img.pixels = list(rgba) * 16
    img.save()
    bpy.data.images.remove(img)


RED, BLUE = (1.0, 0.0, 0.0, 1.0), (0.0, 0.0, 1.0, 1.0)


def test_an_image_sequence_is_not_reused(tmp_path):
    """A red frame 1 and a blue frame 2 as the world: frame 2's map is blue."""
    sc, _ = still_scene()
    _png(tmp_path / "sky_0001.png", RED)
    _png(tmp_path / "sky_0002.png", BLUE)
    img = bpy.data.images.load(str(tmp_path / "sky_0001.png"))
    img.source = "SEQUENCE"
    env = _world_image(sc, img)
    env.image_user.frame_duration = 2
    env.image_user.use_auto_refresh = True
    hit, first, second = frame_2_reuses_frame_1(sc, tmp_path)
    assert not hit
    assert mean_rgb(first)[0] > 10 * mean_rgb(first)[2]
    assert mean_rgb(second)[2] > 10 * mean_rgb(second)[0]


@pytest.fixture(scope="module")
def movie(tmp_path_factory):
    """A two-frame movie, red then blue (16 × 16 px, FFV1 in Matroska)."""
    folder = tmp_path_factory.mktemp("movie")
    sc = scene_kit.fresh_scene(samples=1, factory_settings=True)
    sc.frame_start, sc.frame_end = 1, 2
    scene_kit.add_camera()
    r = sc.render
    r.resolution_x = r.resolution_y = 16
    r.resolution_percentage = 100
    sc.world = bpy.data.worlds.new("flat")
    colour = sc.world.node_tree.nodes["Background"].inputs["Color"]
    _key(colour, "default_value", [RED, BLUE])
    r.image_settings.media_type = "VIDEO"
    r.image_settings.file_format = "FFMPEG"
    r.ffmpeg.format, r.ffmpeg.codec = "MKV", "FFV1"
    r.filepath = str(folder / "sky_")
    bpy.ops.render.render(animation=True)
    (path,) = folder.glob("sky_*.mkv")
    return str(path)


def test_a_movie_is_not_reused(tmp_path, movie):
    sc, _ = still_scene()
    img = bpy.data.images.load(movie)
    assert img.source == "MOVIE"
    env = _world_image(sc, img)
    env.image_user.frame_duration = 2
    env.image_user.use_auto_refresh = True
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_a_movie_clip_is_not_reused(tmp_path, movie):
    """A clip (what a Camera Solver or Follow Track constraint follows)."""
    sc, plane = still_scene()
    clip = bpy.data.movieclips.load(movie)
    plane.constraints.new("CAMERA_SOLVER").clip = clip
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_an_alembic_transform_cache_is_not_reused(tmp_path):
    """An empty moved by an Alembic cache (a Transform Cache constraint, no modifier)."""
    sc, _ = still_scene()
    empty = bpy.data.objects.new("rising", None)
    sc.collection.objects.link(empty)
    _key(empty, "location", [0.0, 1.0], index=2)
    for ob in sc.objects:
        ob.select_set(ob is empty)
    abc = str(tmp_path / "rising.abc")
    bpy.ops.wm.alembic_export(filepath=abc, start=1, end=2, selected=True)
    sc, plane = still_scene()
    bpy.ops.wm.alembic_import(filepath=abc)
    (rising,) = [ob for ob in sc.objects if ob.type == "EMPTY"]
    assert [c.type for c in rising.constraints] == ["TRANSFORM_CACHE"]
    plane.parent = rising  # the square rides on the cached transform
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_a_rigid_body_is_not_reused(tmp_path):
    """A falling square (a rigid body world, no animation data).  Its simulation cache is part
    of the saved state, so the frame is checked in the key itself too."""
    sc, plane = still_scene()
    bpy.context.view_layer.objects.active = plane
    bpy.ops.rigidbody.object_add(type="ACTIVE")
    plane.rigid_body.collision_shape = "BOX"
    assert sc.rigidbody_world is not None and plane.animation_data is None
    assert key_has_the_frame(sc)
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]


def test_a_volume_sequence_is_not_reused(tmp_path):
    """A volume object reading one OpenVDB file per frame."""
    sc, _ = still_scene()
    vol = bpy.data.volumes.new("smoke")
    vol.filepath = str(tmp_path / "smoke_0001.vdb")
    vol.is_sequence = True
    sc.collection.objects.link(bpy.data.objects.new("smoke", vol))
    assert key_has_the_frame(sc)


def test_cycles_animated_seed_is_not_reused(tmp_path):
    """Cycles' noise pattern changes with the frame."""
    sc, _ = still_scene()
    sc.cycles.use_animated_seed = True
    assert not frame_2_reuses_frame_1(sc, tmp_path)[0]
