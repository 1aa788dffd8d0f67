"""The frames of one render share their compositor's group and images (compositor.py's reuse).

A frame's lens compositor built with ``reuse`` keeps its node group and images for the next
frame of the same kind, which rewrites the images' pixels instead of making them and builds no
group; the result must be the fresh compositor's bit for bit, and what is kept must have no
users between frames (a saved file never holds it) and go away on request.
"""

import os

import bpy
import numpy as np

from starbow.addon.blender import compositor, frame
from starbow.addon.core.camera import CameraModel
from starbow.node_groups import lens
from support.compositor_harness import euler_matrix, make_maps
from support.images import read_rgba


class Map:
    """The parts of a RadianceMap the lens compositor reads."""

    def __init__(self, basis, temperatures, log_doppler=None):
        self.basis, self.temperatures = basis, list(temperatures)
        self.default_temperature = 6504.0
        if log_doppler is not None:
            self.log_doppler = log_doppler

    def names(self):
        return [f"T{t:.0f}" for t in self.temperatures]


def _scene(w=48, h=32):
    scene = bpy.context.scene
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.compositor_device = "CPU"
    return scene


def _render(tmp_path, tag, rmap, lut, rgb, reuse, beta=(0.1, 0.6, 0.0)):
    scene = _scene()
    cam = CameraModel(48, 32, lens=30.0, rotation=euler_matrix(1.4, 0.1, 0.3))
    comp = compositor.lens_compositor(scene, rmap, lut, rgb=rgb, reuse=reuse)
    try:
        values = lens.lens_inputs(cam, beta, lut, "all", rgb_table=rgb.table,
                                  rgb_model=rgb.model)
        path = os.path.join(tmp_path, f"{tag}.exr")
        comp.render(scene, values, path)
    finally:
        comp.remove()
    return read_rgba(path)


def _kept():
    groups = [g for g in bpy.data.node_groups if compositor.PART_TAG in g]
    images = [i for i in bpy.data.images if compositor.PART_TAG in i]
    return groups, images


def test_reused_frames_equal_fresh_ones_bit_for_bit(tmp_path):
    temps = [1500.0, 6504.0, 12000.0]
    lut = frame.build_lut(temps)
    rgb = frame.rgb_choice("spectral", temps, 6504.0)
    maps = [make_maps(3), [m * 0.5 + 0.1 for m in make_maps(3)]]
    compositor.clear_kept_parts()
    try:
        fresh = [_render(tmp_path, f"fresh{k}", Map(m, temps), lut, rgb, False)
                 for k, m in enumerate(maps)]
        assert not np.array_equal(fresh[0], fresh[1])
        reused = [_render(tmp_path, "reused0", Map(maps[0], temps), lut, rgb, True)]
        groups, images = _kept()
        assert [g.name for g in groups] == ["Starbow Frame Lens"]
        built = groups[0].as_pointer()
        reused.append(_render(tmp_path, "reused1", Map(maps[1], temps), lut, rgb, True))
        groups_after, images_after = _kept()
        assert [g.as_pointer() for g in groups_after] == [built]  # not built again
        assert sorted(i.name for i in images_after) == sorted(i.name for i in images)
        for f, r in zip(fresh, reused):
            np.testing.assert_array_equal(r, f)
        # Another LUT of the same size: its image is rewritten, not left stale.
        temps2 = [1500.0, 6504.0, 11000.0]
        lut2 = frame.build_lut(temps2)
        assert list(lut2.flagged.any(axis=1)) == list(lut.flagged.any(axis=1))
        got = _render(tmp_path, "lut2", Map(maps[0], temps2), lut2, rgb, True)
        np.testing.assert_array_equal(
            got, _render(tmp_path, "lut2fresh", Map(maps[0], temps2), lut2, rgb, False))
        assert not np.array_equal(got, fresh[0])
    finally:
        compositor.clear_kept_parts()


def test_kept_parts_have_no_users_are_never_saved_and_go(tmp_path):
    temps = [5900.0]
    lut = frame.build_lut(temps)
    rgb = frame.rgb_choice("tint", temps, 6504.0)
    compositor.clear_kept_parts()
    trees = set(bpy.data.node_groups.keys())
    _render(tmp_path, "a", Map(make_maps(1), temps), lut, rgb, True)
    groups, images = _kept()
    assert groups and images
    assert all(idb.users == 0 for idb in groups + images)
    assert set(bpy.data.node_groups.keys()) - trees == {g.name for g in groups}  # no tree
    group_name = groups[0].name

    # Another kind of frame (more bases) replaces them: nothing accumulates.
    temps3 = [1500.0, 5900.0, 12000.0]
    _render(tmp_path, "b", Map(make_maps(3), temps3), frame.build_lut(temps3),
            frame.rgb_choice("tint", temps3, 6504.0), True)
    groups3, images3 = _kept()
    assert len(groups3) == 1 and groups3[0].name == group_name
    assert len(images3) == 3 + 2  # three maps, the canvas, the LUT

    names = {i.name for i in images3} | {g.name for g in groups3}
    blend = os.path.join(tmp_path, "saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend, copy=True)
    with bpy.data.libraries.load(blend) as (src, _dst):
        assert not names & (set(src.node_groups) | set(src.images))

    compositor.clear_kept_parts()
    assert _kept() == ([], [])
