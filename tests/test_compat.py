"""Tests for starbow.addon.blender.compat: the same behaviour on Blender 5.0, 5.2 and 5.3.

Every test runs on whichever bpy is installed and checks what the function promises there, by
rendering tiny compositor-only frames (no scene render) and reading the pixels back.
"""

from __future__ import annotations

import json
import os
import sys
import warnings

import bpy
import numpy as np
import pytest

from starbow.addon.blender import compat
from starbow.addon.core import colorspaces
from starbow.addon.core.radiance_map import RadianceMap
from support.images import read_rgb

W, H = 8, 6


@pytest.fixture
def scene(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    r = sc.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = W, H, 100
    r.use_compositing = True
    r.compositor_device = "CPU"  # 5.2/5.3 default to GPU (EGL noise headless)
    ims = r.image_settings
    ims.media_type = "IMAGE"
    ims.file_format = "OPEN_EXR"
    ims.color_depth = "32"
    r.filepath = str(tmp_path / "f12.exr")
    with warnings.catch_warnings():
        # 5.3: 'Scene.compositing_node_group' is expected to be removed in Blender 6.0
        warnings.simplefilter("error", DeprecationWarning)
        yield sc
        # No effect a test added (a grade after the lens) is left to composite the next
        # module's frames (5.3: tests/test_rgb_wiring.py's groups rendered a flat grey).
        if compat.has_compositor_stack():
            while len(sc.compositor_effects):
                sc.compositor_effects.remove(sc.compositor_effects[0])


def flat_tree(name, rgb, with_input=False):
    """A compositor group that outputs one colour (an Image node), optionally with an input."""
    t = bpy.data.node_groups.new(name, "CompositorNodeTree")
    if with_input:
        t.interface.new_socket("Image", in_out="INPUT", socket_type="NodeSocketColor")
    t.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    out = t.nodes.new("NodeGroupOutput")
    img = bpy.data.images.new(name, W, H, float_buffer=True)
    img.pixels.foreach_set(np.tile(np.array([*rgb, 1.0], np.float32), W * H))
    n = t.nodes.new("CompositorNodeImage")
    n.image = img
    t.links.new(n.outputs["Image"], out.inputs[0])
    return t


def f12(sc):
    """Render ``sc`` (F12) and return the colour of its (uniform) image."""
    assert "FINISHED" in bpy.ops.render.render(write_still=True, scene=sc.name)
    px = read_rgb(sc.render.filepath)
    assert px.shape == (H, W, 3)
    assert np.ptp(px, axis=(0, 1)).max() < 1e-6
    return px[0, 0]


def stack_state(sc):
    if not compat.has_compositor_stack():
        return sc.compositing_node_group
    return [(e.name, e.node_group, e.enable_for_render, e.enable_for_preview)
            for e in sc.compositor_effects]


# --------------------------------------------------------------------------------------------
# The compositor
# --------------------------------------------------------------------------------------------

def test_stack_is_detected_by_feature():
    assert compat.has_compositor_stack() == hasattr(bpy.context.scene, "compositor_effects")
    if not compat.has_compositor_stack():
        assert hasattr(bpy.context.scene, "compositing_node_group")


def test_group_get_set_round_trip_renders_and_does_not_warn(scene):
    assert compat.compositor_group(scene) is None and compat.compositor_groups(scene) == []
    compat.set_compositor_group(scene, None)  # nothing to clear: no empty effect is made
    assert compat.compositor_groups(scene) == []
    a, b = flat_tree("A", (0.2, 0.4, 0.6)), flat_tree("B", (0.9, 0.1, 0.3))
    compat.set_compositor_group(scene, a)
    assert compat.compositor_group(scene) == a and compat.compositor_groups(scene) == [a]
    np.testing.assert_allclose(f12(scene), (0.2, 0.4, 0.6), atol=1e-6)
    compat.set_compositor_group(scene, b)  # replaces, as the old property did
    assert compat.compositor_group(scene) == b and compat.compositor_groups(scene) == [b]
    np.testing.assert_allclose(f12(scene), (0.9, 0.1, 0.3), atol=1e-6)
    compat.set_compositor_group(scene, None)
    assert compat.compositor_group(scene) is None
    if not compat.has_compositor_stack():
        assert scene.compositing_node_group is None


def test_compositor_only_renders_the_tree_alone_and_restores(scene):
    artist = flat_tree("Artist", (0.9, 0.1, 0.3))
    compat.set_compositor_group(scene, artist)
    if compat.has_compositor_stack():  # an artist's grade after it, reading its input
        grade = flat_tree("Grade", (0.5, 0.5, 0.5), with_input=True)
        e = scene.compositor_effects.new("Grade")
        e.node_group = grade
        e.enable_for_preview = False
        scene.compositor_effects.active = scene.compositor_effects[0]
    before = stack_state(scene)
    lens = flat_tree("Lens", (0.2, 0.4, 0.6))
    with compat.compositor_only(scene, lens):
        np.testing.assert_allclose(f12(scene), (0.2, 0.4, 0.6), atol=1e-6)
    assert stack_state(scene) == before
    assert compat.compositor_group(scene) == artist
    try:
        with compat.compositor_only(scene, lens):
            raise KeyError("boom")
    except KeyError:
        pass
    assert stack_state(scene) == before


def test_lens_effect_is_what_f12_renders_and_uninstall_gives_the_artists_back(scene):
    artist = flat_tree("Artist", (0.9, 0.1, 0.3))
    compat.set_compositor_group(scene, artist)
    before = stack_state(scene)
    lens = flat_tree("Lens", (0.2, 0.4, 0.6))
    displaced = compat.install_lens_effect(scene, lens)
    assert displaced == artist
    assert compat.compositor_group(scene) == lens and lens in compat.compositor_groups(scene)
    np.testing.assert_allclose(f12(scene), (0.2, 0.4, 0.6), atol=1e-6)
    if compat.has_compositor_stack():
        effects = scene.compositor_effects
        first = effects[0]
        assert (first.name, first.node_group) == (compat.LENS_EFFECT, lens)
        assert first.enable_for_render and first.enable_for_preview and first.is_active
        assert [(e.enable_for_render, e.enable_for_preview) for e in effects][1:] == \
            [(False, False)]
        assert json.loads(scene[compat.DISABLED_KEY]) == {before[0][0]: [True, True]}
        # The artist picks another effect in the editor: the lens is still the compositor.
        effects.active = effects[1]
        assert compat.compositor_group(scene) == lens
        # A second bake re-points the same effect.
        lens2 = flat_tree("Lens 2", (0.1, 0.7, 0.2))
        assert compat.install_lens_effect(scene, lens2) == lens
        assert [e.node_group for e in effects] == [lens2, artist]
        np.testing.assert_allclose(f12(scene), (0.1, 0.7, 0.2), atol=1e-6)
    compat.uninstall_lens_effect(scene, displaced, lens=lens)
    assert stack_state(scene) == before
    assert compat.compositor_group(scene) == artist
    np.testing.assert_allclose(f12(scene), (0.9, 0.1, 0.3), atol=1e-6)
    compat.uninstall_lens_effect(scene, displaced, lens=lens)  # twice: harmless
    assert stack_state(scene) == before
    # As Remove Compositor does it: the lens tree is deleted first, then uninstall.
    compat.install_lens_effect(scene, lens)
    bpy.data.node_groups.remove(lens)
    compat.uninstall_lens_effect(scene, displaced)
    assert stack_state(scene) == before
    np.testing.assert_allclose(f12(scene), (0.9, 0.1, 0.3), atol=1e-6)


# --------------------------------------------------------------------------------------------
# Files, paths, colour
# --------------------------------------------------------------------------------------------

def test_file_matches_disk_is_false_where_is_dirty_means_nothing(scene, tmp_path):
    assert bpy.app.background  # the bpy module runs as background Blender
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "a.blend"))
    assert bpy.data.is_saved
    assert not compat.file_matches_disk()
    bpy.data.objects.new("moved", None)  # 5.2/5.3 still say is_dirty = False here
    assert not compat.file_matches_disk()


def test_blender_site_packages_has_ocio_and_oslquery():
    path = compat.blender_site_packages()
    assert path is not None and os.path.isdir(path)
    assert f"python{sys.version_info[0]}.{sys.version_info[1]}" in path
    assert os.path.isdir(os.path.join(path, "PyOpenColorIO"))
    assert os.path.isdir(os.path.join(path, "oslquery"))
    assert compat.add_blender_site_packages() == path and path in sys.path
    n = sys.path.count(path)
    compat.add_blender_site_packages()
    assert sys.path.count(path) == n


def test_ocio_config_and_working_spaces_are_blenders():
    path = compat.ocio_config_path()
    assert path is not None and path.endswith("config.ocio")
    with open(path, encoding="utf-8") as f:
        text = f.read()
    assert "cie_xyz_d65_interchange: Linear CIE-XYZ D65" in text
    prop = type(bpy.data.colorspace).bl_rna.properties["working_space"]
    assert tuple(e.identifier for e in prop.enum_items) == colorspaces.WORKING_SPACES
    assert compat.working_space() == colorspaces.DEFAULT_WORKING_SPACE
    for name in colorspaces.WORKING_SPACES:
        assert f"name: {name}\n" in text


def test_image_pass_outputs_are_the_map_passes(tmp_path):
    rng = np.random.default_rng(3)
    basis = [rng.random((4, 8, 3), dtype=np.float32) for _ in range(2)]
    rm = RadianceMap(temperatures=[3000, 6504], basis=basis, combined=sum(basis),
                     default_temperature=6504, observer=(0.0, 0.0, 0.0), face_size=2, frame=1,
                     engine="CYCLES", method="cube")
    path = tmp_path / "map.exr"
    rm.save(path)
    img = bpy.data.images.load(str(path))
    tree = bpy.data.node_groups.new("probe", "CompositorNodeTree")
    try:
        node = tree.nodes.new("CompositorNodeImage")
        node.image = img
        assert node.layer == "Starbow"
        assert compat.image_pass_outputs(node) == ["Combined", "T3000", "T6504"]
    finally:
        bpy.data.node_groups.remove(tree)
        bpy.data.images.remove(img)
