"""Radiance-map capture: per-basis passes, seams and poles, methods, bad input.

Cycles renders run in this process (tiny: ≤ 64 px faces, 1–16 samples).  Eevee runs in a
subprocess (this file run as a script: ``python tests/test_capture.py eevee OUT.npz``), because
Eevee through Mesa EGL can abort the process in C.  The scene analysis that decides the bases
is tested in ``tests/test_scene_analysis.py``, the cache in ``tests/test_cache.py``, the map
file in ``tests/test_radiance_map.py``.
"""

import json
import os

import bpy
import numpy as np
import pytest

from starbow.addon.blender import cache, capture
from starbow.addon.core import sphere
from support.run import eevee_job, jobs_main
from support.scenes import EMITTERS, emissive_material, emitters_scene, field_world_scene
from support.scenes import scene_settings
from support.sky import sky as field


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

def cone_sums(rmap, direction, cos_min=0.99):
    """Per-basis and combined radiance summed over map pixels within a cone."""
    d = sphere.equirect_directions(rmap.width, rmap.height)
    sel = d @ np.asarray(direction, float) > cos_min
    return ([float(b[sel].sum()) for b in rmap.basis], float(rmap.combined[sel].sum()))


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
    out = tmp_path / "eevee.npz"
    eevee_job(__file__, "eevee", out)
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
# (e) Bad input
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


if __name__ == "__main__":
    jobs_main({"eevee": _eevee_job})
