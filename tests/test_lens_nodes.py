"""The "Starbow Lens" compositor node group against the numpy lens (remap.relativistic_image).

Every test builds a compositor-only scene (no Render Layers node, so ``render()`` skips the
scene render and only evaluates the compositor), feeds synthetic equirectangular maps as float
Non-Color images and reads the composite back from a 32-bit OpenEXR written by
``render(write_still=True)`` (in bpy 5.0 neither the Viewer image nor the Render Result have
readable pixels after a background render).  The GPU compositor device runs in a subprocess:
it needs an EGL context, and a failing EGL set-up aborts the process.
"""

import math
from pathlib import Path

import bpy
import numpy as np
import pytest

from starbow.addon.core import lut as lut_mod
from starbow.addon.core import optics, remap, sphere
from starbow.addon.core.camera import CameraModel
from starbow.node_groups import images, lens
from support.compositor_harness import (Compositor, euler_matrix, make_maps, rel_error,
                                        render_lens, unit)
from support.run import gpu_compositor_probe, job, jobs_main

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "node_groups" / "starbow_nodes.blend"

# --------------------------------------------------------------------------------------------
# Helpers (the compositor harness: support.compositor_harness)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def luts():
    """Symmetric (odd-size) LUTs; 1500 K has a flagged blue channel in Rec.709 (cross term)."""
    return {n: lut_mod.build_lut([1500.0, 5900.0, 12000.0][:n] if n > 1 else [5900.0],
                                 size=257)
            for n in (1, 2, 3)}


# --------------------------------------------------------------------------------------------
# Blender 5.0 compositor facts the node group relies on
# --------------------------------------------------------------------------------------------


def test_image_coordinates_outputs(tmp_path):
    """Pixel: integer indices from the bottom-left; Normalized: centres/size; Uniform: centres
    scaled by the longer side to [-1, 1]."""
    w, h = 7, 4
    comp = Compositor(w, h)
    try:
        ic = comp.node("CompositorNodeImageCoordinates")
        comp.link(comp.image(images.new_canvas_image(w, h, "Test Canvas")), ic.inputs[0])
        got = {k: comp.render(tmp_path / f"{k}.exr", ic.outputs[k])[..., :3]
               for k in ("Pixel", "Normalized", "Uniform")}
    finally:
        comp.close()
    px, py = np.meshgrid(np.arange(w), np.arange(h)[::-1])  # top row first: py = h - 1 first
    zero = np.zeros_like(px, dtype=float)
    np.testing.assert_array_equal(got["Pixel"], np.stack([px, py, zero], -1))
    np.testing.assert_allclose(got["Normalized"],
                               np.stack([(px + 0.5) / w, (py + 0.5) / h, zero], -1), atol=1e-7)
    m = max(w, h)
    np.testing.assert_allclose(got["Uniform"], np.stack([(2 * (px + 0.5) - w) / m,
                                                         (2 * (py + 0.5) - h) / m, zero], -1),
                               atol=1e-7)


def test_map_uv_is_the_numpy_bilinear_sampler(tmp_path):
    """Map UV (Bilinear, Repeat × Extend) = sphere's bilinear sampler, texel centres at
    (i + ½)/n, output of the UV's size; UV.z is the mask."""
    rng = np.random.default_rng(1)
    src = rng.random((8, 16, 3)).astype(np.float32)
    w, h = 40, 24
    comp = Compositor(w, h)
    try:
        ic = comp.node("CompositorNodeImageCoordinates")
        comp.link(comp.image(images.new_canvas_image(w, h, "Test Canvas")), ic.inputs[0])
        aff = comp.node("ShaderNodeVectorMath")
        aff.operation = "MULTIPLY_ADD"
        comp.link(ic.outputs["Normalized"], aff.inputs[0])
        aff.inputs[1].default_value = (1.37, 1.4, 0.0)
        aff.inputs[2].default_value = (-0.3, -0.2, 1.0)
        muv = comp.node("CompositorNodeMapUV")
        comp.link(comp.image(images.new_float_image("Test Src", src)), muv.inputs["Image"])
        comp.link(aff.outputs[0], muv.inputs["UV"])
        muv.inputs["Interpolation"].default_value = "Bilinear"
        muv.inputs["Extension X"].default_value = "Repeat"
        muv.inputs["Extension Y"].default_value = "Extend"
        got = comp.render(tmp_path / "muv.exr", muv.outputs[0])
        aff.inputs[2].default_value = (-0.3, -0.2, 0.0)  # UV.z = 0: masked out
        masked = comp.render(tmp_path / "masked.exr", muv.outputs[0])
    finally:
        comp.close()
    assert got.shape == (h, w, 4)
    u = (np.arange(w) + 0.5) / w * 1.37 - 0.3
    v = (np.arange(h)[::-1] + 0.5) / h * 1.4 - 0.2
    uu, vv = np.meshgrid(u, v)
    ref = sphere.bilinear(src, uu * 16, (1 - vv) * 8, wrap_x=True)
    np.testing.assert_allclose(got[..., :3], ref, atol=3e-6)
    assert np.all(masked == 0.0)


def test_vector_rotate_euler_is_blenders_object_euler(tmp_path):
    """The lens's Rotation input is a camera's world Euler XYZ, as a driver reads it: check it
    with a parented, rotated camera object (its matrix_world is the truth)."""
    parent = bpy.data.objects.new("Test Parent", None)
    cam = bpy.data.objects.new("Test Camera", bpy.data.cameras.new("Test Camera"))
    try:
        parent.rotation_euler = (0.3, -0.7, 2.1)
        cam.parent = parent
        cam.rotation_euler = (1.1, 0.4, -0.8)
        bpy.context.scene.collection.objects.link(parent)
        bpy.context.scene.collection.objects.link(cam)
        bpy.context.view_layer.update()
        mw = np.array(cam.matrix_world.to_3x3())
        euler = tuple(cam.matrix_world.to_euler("XYZ"))
    finally:
        bpy.data.objects.remove(cam)
        bpy.data.objects.remove(parent)
    np.testing.assert_allclose(euler_matrix(*euler), mw, atol=1e-6)
    camera = CameraModel(48, 32, lens=28.0, rotation=mw)
    maps = make_maps(1)
    group = lens.build_lens_group(1)
    comp = Compositor(48, 32)
    try:
        node = comp.node("CompositorNodeGroup")
        node.node_tree = group
        comp.link(comp.image(images.new_float_image("Test Map", maps[0])), node.inputs["Basis 0"])
        comp.link(comp.image(images.new_canvas_image(48, 32, "Test Canvas")),
                  node.inputs["Canvas"])
        lens.set_lens_inputs(node, lens.lens_inputs(camera, (0, 0, 0), effects="geometry"))
        node.inputs["Rotation"].default_value = euler  # straight from the object
        got = comp.render(tmp_path / "rot.exr", node.outputs["Image"])
    finally:
        comp.close()
    ref = remap.relativistic_image(maps, camera, (0, 0, 0), effects="geometry")
    assert rel_error(got[..., :3], ref) < 2e-5


# --------------------------------------------------------------------------------------------
# The lens against numpy
# --------------------------------------------------------------------------------------------

# (id, n_basis, camera kwargs, Euler XYZ, beta (world) or ('view', speed, tilt), effects, exposure)
CASES = [
    ("rest-persp-all", 3, dict(width=96, height=64, lens=50.0), (1.2, 0.1, 0.3),
     (0.0, 0.0, 0.0), "all", 0.0),
    ("sideways-0.6", 2, dict(width=96, height=64, lens=35.0), (math.pi / 2, 0.0, 0.0),
     ("right", 0.6), "all", 0.0),
    ("oblique-0.9-doppler-shift", 3,
     dict(width=96, height=64, lens=24.0, shift_x=0.1, shift_y=-0.05), (0.9, -0.3, 2.4),
     (0.9 * unit([0.5, -0.5, 0.4])).tolist(), "doppler", -1.5),
    ("forward-0.99-portrait-vfit", 3,
     dict(width=64, height=96, lens=85.0, sensor_fit="VERTICAL", sensor_height=24.0),
     (1.4, 0.0, -0.6), ("view", 0.99), "all", 0.0),
    ("backward-0.9-geometry-aspect", 1,
     dict(width=96, height=64, lens=40.0, pixel_aspect_x=1.0, pixel_aspect_y=1.25),
     (1.0, 0.5, 0.2), ("view", -0.9), "geometry", 1.0),
    ("equirect-0.9-geometry", 1, dict(width=96, height=48, projection="EQUIRECT"),
     (1.3, 0.2, 0.7), (0.0, 0.9, 0.0), "geometry", 0.0),
    ("equirect-0.99-all", 3, dict(width=96, height=48, projection="EQUIRECT"),
     (math.pi / 2, 0.0, 0.0), (0.3, 0.94, -0.1), "all", 0.0),
    ("equirect-0.6-doppler", 2, dict(width=96, height=48, projection="EQUIRECT"),
     (0.0, 0.0, 0.0), (0.0, 0.0, 0.6), "doppler", 0.0),
]


def case_beta(spec, rotation):
    if isinstance(spec[0], str):
        axis = {"right": rotation[:, 0], "view": -rotation[:, 2]}[spec[0]]
        return spec[1] * axis
    return np.asarray(spec, dtype=np.float64)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_lens_matches_numpy(tmp_path, luts, case):
    _, n, cam_kw, euler, beta_spec, effects, exposure = case
    rot = euler_matrix(*euler)
    camera = CameraModel(rotation=rot, **cam_kw)
    beta = case_beta(beta_spec, rot)
    maps = make_maps(n)
    lut = luts[n]
    got = render_lens(tmp_path / "lens.exr", maps, camera, beta, lut, effects, exposure)
    ref = remap.relativistic_image(maps, camera, beta, lut, effects, exposure)
    assert got.shape == (camera.height, camera.width, 4)
    assert np.all(got[..., 3] == 1.0)
    assert np.all(np.isfinite(got))
    err = rel_error(got[..., :3], ref)
    assert err < 1e-4, f"max relative error {err:.3g}"


def test_doppler_factor_output(tmp_path, luts):
    rot = euler_matrix(1.2, 0.0, 0.4)
    camera = CameraModel(96, 64, lens=20.0, rotation=rot)
    beta = 0.99 * unit([0.2, 1.0, 0.1])
    got = render_lens(tmp_path / "d.exr", make_maps(1), camera, beta, luts[1],
                      output="Doppler Factor")
    ref = optics.doppler_factor(camera.world_directions(), beta)
    np.testing.assert_allclose(got[..., 0], ref, rtol=2e-5)
    assert ref.min() < 0.2 and ref.max() > 1.0  # the view spans blue- and redshift


def test_rest_is_the_identity(tmp_path, luts):
    """β = 0: D = 1 exactly, the LUT reads its D = 1 node exactly, so every effect gives the
    same image bit for bit, and it is the plain map sample."""
    camera = CameraModel(96, 64, lens=30.0, rotation=euler_matrix(1.0, 0.3, -2.0))
    maps = make_maps(3)
    out = {e: render_lens(tmp_path / f"{e}.exr", maps, camera, (0, 0, 0), luts[3], e)
           for e in ("geometry", "doppler", "all")}
    d = render_lens(tmp_path / "d.exr", maps, camera, (0, 0, 0), luts[3],
                    output="Doppler Factor")
    assert np.all(d[..., 0] == 1.0)
    np.testing.assert_array_equal(out["all"], out["geometry"])
    np.testing.assert_array_equal(out["doppler"], out["geometry"])
    ref = remap.relativistic_image(maps, camera, (0, 0, 0), effects="geometry")
    assert rel_error(out["geometry"][..., :3], ref) < 1e-5


def test_cross_terms_matter_and_can_be_skipped(tmp_path, luts):
    """The 1500 K basis has a flagged channel: without its cross term the image is wrong;
    the bases without flagged channels lose nothing when theirs is skipped."""
    lut = luts[3]
    flagged = list(lut.flagged.any(axis=1))
    assert flagged == [True, False, False]
    camera = CameraModel(64, 48, lens=30.0, rotation=euler_matrix(1.5, 0.0, 0.0))
    beta = (0.0, 0.9, 0.0)
    maps = make_maps(3)
    ref = remap.relativistic_image(maps, camera, beta, lut, "all")
    skipped = render_lens(tmp_path / "a.exr", maps, camera, beta, lut, cross_terms=flagged)
    assert rel_error(skipped[..., :3], ref) < 1e-4
    none = render_lens(tmp_path / "b.exr", maps, camera, beta, lut, cross_terms=False)
    assert rel_error(none[..., :3], ref) > 1e-2


def test_output_has_the_canvas_size_whatever_the_maps(tmp_path):
    w, h = 96, 64
    camera = CameraModel(w, h)
    for mw, mh in ((128, 64), (40, 20), (300, 150)):
        maps = make_maps(2, mw, mh)
        group = lens.build_lens_group(2)
        comp = Compositor(w, h)
        try:
            node = comp.node("CompositorNodeGroup")
            node.node_tree = group
            for j, m in enumerate(maps):
                comp.link(comp.image(images.new_float_image(f"Test Map {j}", m)),
                          node.inputs[f"Basis {j}"])
            comp.link(comp.image(images.new_canvas_image(w, h, "Test Canvas")),
                      node.inputs["Canvas"])
            lens.set_lens_inputs(node, lens.lens_inputs(camera, (0.5, 0, 0), effects="geometry"))
            info = comp.node("CompositorNodeImageInfo")
            comp.link(node.outputs["Image"], info.inputs[0])
            got = comp.render(tmp_path / "res.exr", info.outputs["Resolution"])
        finally:
            comp.close()
        assert got[0, 0, 0] == w and got[0, 0, 1] == h, (mw, mh)


def test_render_resolution_must_be_the_canvas(tmp_path):
    """Documented pitfall: a canvas smaller than the render resolution is centred in it."""
    camera = CameraModel(48, 32)
    group = lens.build_lens_group(1)
    comp = Compositor(96, 64)  # render resolution twice the canvas
    try:
        node = comp.node("CompositorNodeGroup")
        node.node_tree = group
        comp.link(comp.image(images.new_float_image("Test Map", make_maps(1)[0])),
                  node.inputs["Basis 0"])
        comp.link(comp.image(images.new_canvas_image(48, 32, "Test Canvas")),
                  node.inputs["Canvas"])
        lens.set_lens_inputs(node, lens.lens_inputs(camera, (0, 0, 0), effects="geometry"))
        got = comp.render(tmp_path / "pad.exr", node.outputs["Image"])
    finally:
        comp.close()
    assert got.shape == (64, 96, 4)
    alpha = got[..., 3]
    # Centred.  5.0 places it on whole pixels; 5.2/5.3 resample it at an offset rounded in
    # float32 (edge columns 1 - 4.8e-7 and 4.8e-7 for any image, measured), hence the 1e-5.
    np.testing.assert_allclose(alpha[16:48, 24:72], 1.0, rtol=0, atol=1e-5)
    assert alpha.sum() == pytest.approx(48 * 32, abs=1e-3)
    assert alpha.sum() - alpha[16:48, 24:72].sum() < 1e-3


@pytest.mark.parametrize("interpolation", ["Nearest", "Bicubic", "Anisotropic"])
def test_interpolation_menu_reaches_the_map_lookups(tmp_path, luts, interpolation):
    camera = CameraModel(96, 64, lens=35.0, rotation=euler_matrix(1.4, 0.0, 0.3))
    beta = (0.0, 0.0, 0.0)
    maps = make_maps(2)
    bil = render_lens(tmp_path / "b.exr", maps, camera, beta, luts[2])
    other = render_lens(tmp_path / "o.exr", maps, camera, beta, luts[2],
                        interpolation=interpolation)
    assert np.all(np.isfinite(other))
    diff = np.abs(other[..., :3] - bil[..., :3]) / np.abs(bil[..., :3])
    assert diff.max() > 1e-5  # it did change the sampling
    # ... and it still samples the same place (Anisotropic blurs more: its EWA footprint does
    # not shrink below a texel when the map is magnified, as here)
    assert diff.max() < {"Nearest": 0.1, "Bicubic": 0.01, "Anisotropic": 0.05}[interpolation]


def look_at(forward, up=(0.0, 0.0, 1.0)):
    f = unit(forward)
    r = unit(np.cross(f, up))
    return np.stack([r, np.cross(r, f), -f], axis=1)


@pytest.mark.parametrize("view", ["seam", "zenith", "nadir"])
def test_seam_and_poles(tmp_path, luts, view):
    """Looking at the map's u = 0/1 seam (−X) and at the poles: no seam, no NaN (Bilinear and
    Bicubic; Anisotropic, whose footprint comes from UV differences, smears a line of pixels
    along the seam on small maps: it is not the default)."""
    forward, up = {"seam": ((-1, 0, 0), (0, 0, 1)), "zenith": ((0, 0, 1), (1, 0, 0)),
                   "nadir": ((0, 0, -1), (1, 0, 0))}[view]
    camera = CameraModel(96, 64, lens=18.0, rotation=look_at(forward, up))
    maps = make_maps(2)
    beta = 0.5 * unit([0.3, 0.2, 1.0])
    got = render_lens(tmp_path / "a.exr", maps, camera, beta, luts[2])
    ref = remap.relativistic_image(maps, camera, beta, luts[2], "all")
    assert rel_error(got[..., :3], ref) < 1e-4
    cubic = render_lens(tmp_path / "c.exr", maps, camera, beta, luts[2], interpolation="Bicubic")
    assert np.all(np.isfinite(cubic)) and rel_error(cubic[..., :3], got[..., :3]) < 0.01


# --------------------------------------------------------------------------------------------
# Building, feeding, the library
# --------------------------------------------------------------------------------------------


def test_rebuild_in_place_keeps_links(tmp_path):
    g = lens.build_lens_group(2, name="Test Lens")
    try:
        ids = [(i.name, i.identifier) for i in g.interface.items_tree if i.item_type == "SOCKET"]
        comp = Compositor(16, 16)
        try:
            node = comp.node("CompositorNodeGroup")
            node.node_tree = g
            comp.link(comp.image(images.new_canvas_image(16, 16, "Test Canvas")),
                      node.inputs["Canvas"])
            n_nodes = len(g.nodes)
            g2 = lens.build_lens_group(2, name="Test Lens")
            assert g2 == g and len(g2.nodes) == n_nodes
            assert ids == [(i.name, i.identifier) for i in g.interface.items_tree
                           if i.item_type == "SOCKET"]
            assert node.inputs["Canvas"].is_linked
            g3 = lens.build_lens_group(3, name="Test Lens")
            assert "Basis 2" in node.inputs and g3 == g
        finally:
            comp.close()
    finally:
        bpy.data.node_groups.remove(g)


def test_build_arguments_are_checked():
    with pytest.raises(ValueError):
        lens.build_lens_group(0)
    with pytest.raises(ValueError):
        lens.build_lens_group(2, basis_names=["A", "A"])
    with pytest.raises(ValueError):
        lens.build_lens_group(1, basis_names=["Canvas"])
    with pytest.raises(ValueError):
        lens.build_lens_group(2, cross_terms=[True])


def test_basis_names():
    g = lens.build_lens_group(2, name="Test Named Lens", basis_names=["T1500", "T5900"])
    try:
        names = [i.name for i in g.interface.items_tree if i.item_type == "SOCKET"]
        assert "T1500" in names and "T5900" in names and "Basis 0" not in names
    finally:
        bpy.data.node_groups.remove(g)


def test_lens_inputs(luts):
    rot = euler_matrix(0.4, -1.1, 2.5)
    cam = CameraModel(320, 200, lens=42.0, shift_x=0.2, rotation=rot)
    v = lens.lens_inputs(cam, (0.1, 0.2, 0.3), luts[2], "doppler", 1.5, "Bicubic")
    assert v["Projection"] == "Perspective" and v["Effects"] == "Doppler"
    assert v["Interpolation"] == "Bicubic" and v["Exposure"] == 1.5
    assert v["Beta"] == (0.1, 0.2, 0.3)
    assert (v["Scale X"], v["Scale Y"], v["Offset X"], v["Offset Y"]) == \
        pytest.approx(cam.plane_params())
    np.testing.assert_allclose(euler_matrix(*v["Rotation"]), rot, atol=1e-12)
    assert v["LUT log D min"] == luts[2].log_d[0] and v["LUT log D max"] == luts[2].log_d[-1]
    np.testing.assert_allclose(v["LUT Luminance"], luts[2].luminance)
    eq = lens.lens_inputs(CameraModel(64, 32, projection="EQUIRECT"), (0, 0, 0),
                          effects="geometry")
    assert eq["Projection"] == "Equirectangular" and "Scale X" not in eq and "LUT" not in eq
    # a scaled world matrix (an object with scale) gives the same angles
    np.testing.assert_allclose(lens.rotation_to_euler_xyz(rot * [2.0, 3.0, 0.5]),
                               lens.rotation_to_euler_xyz(rot), atol=1e-12)
    for bad in (dict(beta=(1.0, 0, 0)), dict(beta=(0, 0)), dict(effects="colour"),
                dict(lut=None), dict(interpolation="Cubic"), dict(exposure=math.nan)):
        kw = dict(camera=cam, beta=(0, 0, 0), lut=luts[2], effects="all", exposure=0.0)
        kw.update(bad)
        with pytest.raises(ValueError):
            lens.lens_inputs(**kw)


def test_set_lens_inputs_rejects_unknown_names():
    g = lens.build_lens_group(1, name="Test Lens Inputs")
    comp = Compositor(16, 16)
    try:
        node = comp.node("CompositorNodeGroup")
        node.node_tree = g
        lens.set_lens_inputs(node, {"Exposure": 2.0, "Effects": "Geometry"})
        assert node.inputs["Exposure"].default_value == 2.0
        assert node.inputs["Effects"].default_value == "Geometry"
        with pytest.raises(KeyError):
            lens.set_lens_inputs(node, {"Velocity": (0, 0, 0)})
    finally:
        comp.close()
        bpy.data.node_groups.remove(g)


def test_lut_image_layout(luts):
    """Four table values to a texel: the R, G, B of to_image_rows()'s rows end to end, so
    channel k of a texel column's sequence is channel k % 4 of image row k // 4."""
    lut = luts[3]
    img = images.new_lut_image(lut, "Test LUT Image", pack=True)
    try:
        assert img.packed_file is not None and img.is_float
        assert img.colorspace_settings.name == "Non-Color"
        assert img.alpha_mode == "CHANNEL_PACKED"  # alpha is data
        rows = lut.to_image_rows()
        n_values = 3 * len(rows)
        assert tuple(img.size) == (lut.size, -(-n_values // 4))
        px = np.empty(len(img.pixels), dtype=np.float32)
        img.pixels.foreach_get(px)
        px = px.reshape(img.size[1], lut.size, 4)
        seq = px.transpose(1, 0, 2).reshape(lut.size, -1)  # per texel column, row 0 first
        np.testing.assert_array_equal(seq[:, :n_values],
                                      rows[..., :3].transpose(1, 0, 2).reshape(lut.size, -1))
        assert np.all(seq[:, n_values:] == 0.0)
    finally:
        bpy.data.images.remove(img)


def test_planck_table_image_layout():
    """x̂, then ln Y (one channel) in the alpha next to it, then the flag m."""
    from starbow.addon.core import vartemp

    table = vartemp.build_planck_table("Linear Rec.709")
    rows = table.to_image_rows()
    img = images.new_planck_table_image(table, "Test Planck Image")
    try:
        assert img.alpha_mode == "CHANNEL_PACKED"
        assert tuple(img.size) == (rows.shape[1], 2)
        px = np.empty(len(img.pixels), dtype=np.float32)
        img.pixels.foreach_get(px)
        px = px.reshape(2, rows.shape[1], 4)
        np.testing.assert_array_equal(px[0, :, :3], rows[0, :, :3])  # x̂
        np.testing.assert_array_equal(px[0, :, 3], rows[2, :, 0])  # ℓ = ln Y
        np.testing.assert_array_equal(px[1, :, :3], rows[1, :, :3])  # the flag m
        assert np.all(px[1, :, 3] == 0.0)
    finally:
        bpy.data.images.remove(img)


def _tree_signature(tree):
    """Everything that defines a node group: interface, nodes with settings, links."""

    def val(v):  # floats to 7 significant digits (float32 round trip through the file)
        if hasattr(v, "__len__") and not isinstance(v, str):
            return tuple(float(f"{float(x):.7g}") for x in v)
        if isinstance(v, float):
            return float(f"{v:.7g}")
        return v

    iface = []
    for it in tree.interface.items_tree:
        if it.item_type == "PANEL":
            iface.append(("PANEL", it.name, it.parent.name if it.parent else None))
            continue
        iface.append(("SOCKET", it.in_out, it.name, it.socket_type,
                      getattr(it, "subtype", None),
                      val(it.default_value) if hasattr(it, "default_value") else None,
                      it.parent.name if it.parent else None))
    props = ("operation", "data_type", "rotation_type", "blend_type", "factor_mode",
             "clamp_factor", "clamp_result", "use_clamp", "invert", "label")
    nodes = []
    for n in sorted(tree.nodes, key=lambda n: n.name):
        p = tuple((k, getattr(n, k)) for k in props if hasattr(n, k))
        extra = ()
        if n.bl_idname == "GeometryNodeMenuSwitch":
            extra = tuple(i.name for i in n.enum_items)
        if n.bl_idname == "CompositorNodeGroup":
            extra = (n.node_tree.name,)
        defaults = tuple((s.identifier, val(s.default_value)) for s in n.inputs
                         if not s.is_linked and hasattr(s, "default_value"))
        nodes.append((n.name, n.bl_idname, n.parent.name if n.parent else None, p, extra,
                      defaults))
    links = sorted((lk.from_node.name, lk.from_socket.identifier, lk.to_node.name,
                    lk.to_socket.identifier) for lk in tree.links)
    return {"interface": iface, "nodes": nodes, "links": links,
            "description": tree.description}


def test_asset_library_matches_the_code():
    from starbow.node_groups import build_library

    assert LIBRARY.is_file(), "run node_groups/build_library.py"
    names = set(build_library.asset_names())

    def remove_ours():
        for g in [g for g in bpy.data.node_groups if g.name in names]:
            bpy.data.node_groups.remove(g)

    remove_ours()
    with bpy.data.libraries.load(str(LIBRARY), link=False, assets_only=True) as (src, dst):
        assert set(src.node_groups) == names
        dst.node_groups = list(src.node_groups)
    loaded = {g.name: g for g in dst.node_groups}
    assert set(loaded) == names  # no renaming on load
    assert all(g.asset_data is not None for g in loaded.values())
    assert all("Starbow" in g.asset_data.tags for g in loaded.values())
    saved = {name: _tree_signature(g) for name, g in loaded.items()}
    remove_ours()
    built = build_library.build_groups()
    assert {g.name for g in built} == names
    for g in built:
        assert _tree_signature(g) == saved[g.name], \
            f"{g.name} differs from the library: run node_groups/build_library.py"


# --------------------------------------------------------------------------------------------
# CPU and GPU compositor devices
# --------------------------------------------------------------------------------------------

def _gpu_job(out):
    """Subprocess body: the lens on both compositor devices and the numpy reference, saved."""
    lut = lut_mod.build_lut([1500.0, 5900.0, 12000.0], size=257)
    maps = make_maps(3)
    cases = {
        "persp": (CameraModel(96, 64, lens=24.0, shift_x=0.1,
                              rotation=euler_matrix(1.2, 0.1, 0.3)), (0.0, 0.9, 0.2)),
        "equirect": (CameraModel(96, 48, projection="EQUIRECT",
                                 rotation=euler_matrix(1.5, 0.0, 0.0)), (0.3, 0.94, 0.0)),
    }
    for name, (cam, beta) in cases.items():
        for dev in ("CPU", "GPU"):
            img = render_lens(f"{out}/{name}_{dev}.exr", maps, cam, beta, lut, "all",
                              device=dev)
            np.save(f"{out}/{name}_{dev}.npy", img)
        ref = remap.relativistic_image(maps, cam, beta, lut, "all")
        np.save(f"{out}/{name}_ref.npy", ref)
    print("DONE")


def test_cpu_and_gpu_compositor_devices_agree(tmp_path):
    """Both devices give the numpy reference.  (Where Blender renders the GPU device on the CPU,
    the two images are bit-identical and the check is still the reference's.)"""
    gpu_compositor_probe(tmp_path)
    p = job(__file__, "gpu", tmp_path, timeout=600, cwd=str(ROOT))
    assert p.returncode == 0 and "DONE" in p.stdout, (p.stderr or p.stdout)[-2000:]
    for name in ("persp", "equirect"):
        cpu = np.load(tmp_path / f"{name}_CPU.npy")
        gpu = np.load(tmp_path / f"{name}_GPU.npy")
        ref = np.load(tmp_path / f"{name}_ref.npy")
        assert np.all(gpu[..., 3] == 1.0)
        assert rel_error(cpu[..., :3], ref) < 1e-4, name
        assert rel_error(gpu[..., :3], cpu[..., :3]) < 1e-4, name
        assert rel_error(gpu[..., :3], ref) < 1e-4, name


if __name__ == "__main__":
    jobs_main({"gpu": _gpu_job})
