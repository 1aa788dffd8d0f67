"""Every constant-temperature emitter is Doppler-shifted by its own spectrum, however it is built.

Scenes (tiny: 32 × 32 pixels, a 90° camera at the origin looking along +x):

* ``sky``: one UV-sphere mesh around the camera with three Blackbody emission materials on its
  faces: 3 500 K above latitude 30°, 5 900 K between, 10 000 K below −30°;
* ``mixed``: a sphere whose one material adds two Blackbody emissions (2 500 K and 8 000 K);
* ``lit``: a grey diffuse wall lit by two sun lamps, 2 500 K and 9 000 K (bounced light only).

References are independent of Starbow's code: the aberration and Doppler formulas written out,
Planck's law integrated at 1 nm against colour-science's CIE 1931 2° colour-matching functions
(``tests/support/references.py``), and the rest luminance of each part measured on ordinary
Blender renders (with the other parts switched off).  Per pixel the observed light is
Planck(T/D) for each rest-frame temperature T (seed eq. 3), scaled by the rest luminance over
Y(Planck(T)).

Eevee runs in a subprocess (this file as a script), as in ``tests/test_capture.py``.
"""

import json
import math

import bpy
import numpy as np
import pytest

pytest.importorskip("colour")  # colour-science: the references (support.references) need it

import support  # noqa: E402,F401  (puts sample_scenes/ on sys.path, also run as a script)
import scene_kit  # noqa: E402  (sample_scenes/scene_kit.py)
from support.images import psnr  # noqa: E402
from support.references import (check_pixels, planck_xyz, rest_direction_and_d,  # noqa: E402
                                 rgb_to_xyz)
from support.run import eevee_job, jobs_main  # noqa: E402
from support.scenes import scene_settings  # noqa: E402
from support.spectral_scenes import (EEVEE_MIX_T, FOV, LAT_EDGE, PLAIN_T, RES,  # noqa: E402
                                     big_sphere, camera_directions, camera_scene,
                                     eevee_mixed_scene, ordinary_render, pipeline_render,
                                     reopened, saved)

SKY_T = (3500.0, 5900.0, 10000.0)
#: name -> β (the camera looks along +x)
VELOCITIES = {
    "0.6 ahead": (0.6, 0.0, 0.0),
    "0.6 side": (0.0, 0.6, 0.0),
    "0.6 oblique": (0.35, -0.35, 0.35),
    "0.99 ahead": (0.99, 0.0, 0.0),
    "0.99 oblique": (0.7, 0.0, 0.7),
}


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------

def sky_scene(engine="CYCLES"):
    sc, cam = camera_scene(engine)
    ob = big_sphere("sky")
    for t in SKY_T:
        ob.data.materials.append(scene_kit.emission_material(f"sky{int(t)}", t, strength=1.0))
    for p in ob.data.polygons:
        lat = math.asin(max(-1.0, min(1.0, p.center.z / p.center.length)))
        p.material_index = 0 if lat > LAT_EDGE else (2 if lat < -LAT_EDGE else 1)
    return sc, cam


MIX_T = (2500.0, 8000.0)


def mixed_scene():
    sc, cam = camera_scene()
    m = bpy.data.materials.new("two_blackbodies")
    nt = m.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    add = nt.nodes.new("ShaderNodeAddShader")
    for k, t in enumerate(MIX_T):
        em = nt.nodes.new("ShaderNodeEmission")
        em.name = f"E{int(t)}"
        bb = nt.nodes.new("ShaderNodeBlackbody")
        bb.inputs[0].default_value = t
        em.inputs["Strength"].default_value = 1.0
        nt.links.new(bb.outputs[0], em.inputs["Color"])
        nt.links.new(em.outputs[0], add.inputs[k])
    nt.links.new(add.outputs[0], out.inputs["Surface"])
    big_sphere("mixed").data.materials.append(m)
    return sc, cam


LAMP_T = (2500.0, 9000.0)


def lit_scene():
    sc, cam = camera_scene(samples=64)
    bpy.ops.mesh.primitive_plane_add(size=400, location=(3, 0, 0), rotation=(0, math.pi / 2, 0))
    wall = bpy.context.object
    mat = bpy.data.materials.new("grey")  # Lambertian: the same radiance in every direction
    nt = mat.node_tree
    diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    nt.links.new(diffuse.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    wall.data.materials.append(mat)
    for t, rot in zip(LAMP_T, ((0, -1.2, 0.6), (0, -1.0, -0.8))):
        bpy.ops.object.light_add(type="SUN", rotation=rot)
        lamp = bpy.context.object
        lamp.name = f"sun{int(t)}"
        lamp.data.energy = 2.0
        lamp.data.use_temperature = True
        lamp.data.temperature = t
    return sc, cam


# --------------------------------------------------------------------------------------------
# Rendering through the pipeline
# --------------------------------------------------------------------------------------------

def sky_rest_luminance(img, d):
    """Median rest luminance (Y) of each sky band, from an ordinary render."""
    lat = np.arcsin(np.clip(d[..., 2], -1, 1))
    y = rgb_to_xyz(img)[..., 1]
    out = []
    for k in range(3):
        sel = sky_band(lat, k, np.radians(4.0))
        out.append(float(np.median(y[sel])) if sel.sum() > 3 else np.nan)
    return out


def sky_band(lat, k, margin):
    if k == 0:
        return lat > LAT_EDGE + margin
    if k == 2:
        return lat < -LAT_EDGE - margin
    return np.abs(lat) < LAT_EDGE - margin


def sky_checks(img, d_obs, beta, y_rest, what):
    """Each band's pixels against Planck(T/D) of its own temperature; returns the errors."""
    d_rest, dop = rest_direction_and_d(d_obs, beta)
    lat = np.arcsin(np.clip(d_rest[..., 2], -1, 1))
    # Keep away from the bands' edges by the rest-frame size of a pixel (1/D of the observer's).
    margin = np.radians(4.0) + 2.5 * (FOV / RES) / dop
    done = []
    for k, t in enumerate(SKY_T):
        sel = sky_band(lat, k, margin)
        if sel.sum() < 8 or np.isnan(y_rest[k]):
            continue
        xyz = planck_xyz(t / dop) * (y_rest[k] / planck_xyz(t)[1])
        done.append((t, int(sel.sum()), *check_pixels(img, sel, xyz, f"{what} T{int(t)}")))
    assert done, f"{what}: no band far enough from its edges"
    return done


@pytest.fixture(scope="module")
def sky_file(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sky")
    sc, cam = sky_scene()
    sc.frame_set(1)
    ref = ordinary_render(sc, tmp / "ordinary.exr")
    d = camera_directions(cam)
    return dict(blend=saved(tmp, "sky"), tmp=tmp, ref=ref, d=d,
                y_rest=sky_rest_luminance(ref, d))


@pytest.fixture
def sky(sky_file):
    return dict(sky_file, scene=reopened(sky_file["blend"]))


@pytest.mark.parametrize("method", ["cubemap", "direct"])
def test_sky_at_rest_is_the_ordinary_render_and_has_no_warning(sky, method):
    img, result = pipeline_render(sky["scene"], sky["tmp"], "rest", (0, 0, 0), method)
    # the cubemap resamples a 48 px face map: the bands' edges soften
    assert psnr(img, sky["ref"]) > (40.0 if method == "direct" else 34.0)
    assert not [w for w in result.warnings if "sky" in w]
    assert bpy.data.objects["sky"].hide_render is False
    assert {o.name for o in bpy.data.objects} == {"sky", "Camera"}


@pytest.mark.parametrize("method", ["cubemap", "direct"])
@pytest.mark.parametrize("name", list(VELOCITIES))
def test_sky_bands_are_planck_at_t_over_d(sky, name, method):
    beta = VELOCITIES[name]
    img, _ = pipeline_render(sky["scene"], sky["tmp"], name.replace(" ", "_"), beta, method)
    sky_checks(img, sky["d"], beta, sky["y_rest"], f"{method} {name}")


def _strength_off(sc, tmp, name, emission):
    """Rest luminance of the mixed sphere with emission ``emission`` switched off."""
    em = bpy.data.materials["two_blackbodies"].node_tree.nodes[emission]
    em.inputs["Strength"].default_value = 0.0
    try:
        img = ordinary_render(sc, tmp / f"{name}.exr")
    finally:
        em.inputs["Strength"].default_value = 1.0
    return float(np.median(rgb_to_xyz(img)[..., 1]))


def test_a_material_mixing_two_blackbodies_is_split_into_both(tmp_path):
    sc, cam = mixed_scene()
    sc.frame_set(1)
    ref = ordinary_render(sc, tmp_path / "ordinary.exr")
    # Rest luminance of each part: E2500 alone (E8000 off) and E8000 alone.
    y = [_strength_off(sc, tmp_path, "a", "E8000"), _strength_off(sc, tmp_path, "b", "E2500")]
    a = [y[k] / planck_xyz(t)[1] for k, t in enumerate(MIX_T)]
    d_obs = camera_directions(cam)
    for method in ("cubemap", "direct"):
        img, result = pipeline_render(sc, tmp_path, "rest", (0, 0, 0), method)
        assert psnr(img, ref) > 40.0, method
        assert not [w for w in result.warnings if "two_blackbodies" in w]
        for name in ("0.6 ahead", "0.99 oblique"):
            beta = VELOCITIES[name]
            img, _ = pipeline_render(sc, tmp_path, name.replace(" ", "_"), beta, method)
            _, dop = rest_direction_and_d(d_obs, beta)
            xyz = sum(a[k] * planck_xyz(t / dop) for k, t in enumerate(MIX_T))
            check_pixels(img, np.ones(dop.shape, bool), xyz, f"mixed {method} {name}")
    assert bpy.data.materials["two_blackbodies"].node_tree.nodes["E2500"].inputs[
        "Strength"].default_value == 1.0
    assert len(bpy.data.materials["two_blackbodies"].node_tree.links) == 5


def test_a_grey_wall_lit_by_two_lamps_reflects_both_spectra(tmp_path):
    sc, cam = lit_scene()
    sc.frame_set(1)
    ref = ordinary_render(sc, tmp_path / "ordinary.exr")
    y = []
    for t in LAMP_T:
        other = bpy.data.objects[f"sun{int(LAMP_T[1] if t == LAMP_T[0] else LAMP_T[0])}"]
        other.hide_render = True
        y.append(float(np.median(rgb_to_xyz(ordinary_render(sc, tmp_path / "o.exr"))[..., 1])))
        other.hide_render = False
    a = [y[k] / planck_xyz(t)[1] for k, t in enumerate(LAMP_T)]
    d_obs = camera_directions(cam)
    for method in ("cubemap", "direct"):
        img, _ = pipeline_render(sc, tmp_path, "rest", (0, 0, 0), method)
        assert psnr(img, ref) > 30.0, method  # 64 samples of a diffuse wall: noise
        for name in ("0.6 side", "0.6 oblique"):
            beta = VELOCITIES[name]
            img, _ = pipeline_render(sc, tmp_path, name.replace(" ", "_"), beta, method)
            d_rest, dop = rest_direction_and_d(d_obs, beta)
            sel = d_rest[..., 0] > 0.2  # the wall (rest directions toward +x)
            xyz = sum(a[k] * planck_xyz(t / dop) for k, t in enumerate(LAMP_T))
            check_pixels(img, sel, xyz, f"lit {method} {name}")


# --------------------------------------------------------------------------------------------
# Eevee (cubemap method), in a subprocess
# --------------------------------------------------------------------------------------------

def _eevee_job(out_dir):
    """Subprocess body: the sky scene with Eevee; errors per velocity into ``out.json``."""
    from pathlib import Path  # only the subprocess writes files by path here
    out_dir = Path(out_dir)
    sc, cam = sky_scene("BLENDER_EEVEE")
    sc.frame_set(1)
    ref = ordinary_render(sc, out_dir / "ordinary.exr")
    d = camera_directions(cam)
    y_rest = sky_rest_luminance(ref, d)
    report = {}
    img, result = pipeline_render(sc, out_dir, "rest", (0, 0, 0), "cubemap")
    report["psnr"] = psnr(img, ref)
    report["warnings"] = result.warnings
    failures = []
    for name in ("0.6 ahead", "0.99 oblique", "0.6 side"):
        img, _ = pipeline_render(sc, out_dir, name.replace(" ", "_"), VELOCITIES[name], "cubemap")
        try:
            report[name] = sky_checks(img, d, VELOCITIES[name], y_rest, f"eevee {name}")
        except AssertionError as exc:
            failures.append(str(exc))
    report["failures"] = failures
    (out_dir / "out.json").write_text(json.dumps(report))


def _run_eevee(tmp_path, job):
    eevee_job(__file__, job, tmp_path)
    return json.loads((tmp_path / "out.json").read_text())


@pytest.mark.eevee
def test_eevee_sky_bands_are_planck_at_t_over_d(tmp_path):
    report = _run_eevee(tmp_path, "eevee")
    assert report["psnr"] > 40.0
    assert not report["failures"], report["failures"]


def _mix_luminance(sc, out_dir, name, value):
    """Median rest luminance of the mixed material with its factor fixed at ``value``."""
    nt = bpy.data.materials["mix_3500_10000"].node_tree
    sock = nt.nodes["Mix"].inputs["Fac"]
    src = sock.links[0].from_socket
    nt.links.remove(sock.links[0])
    sock.default_value = value
    try:
        img = ordinary_render(sc, out_dir / f"{name}.exr")
    finally:
        nt.links.new(src, sock)
    lat = np.arcsin(np.clip(camera_directions(sc.camera)[..., 2], -1, 1))
    return float(np.median(rgb_to_xyz(img)[..., 1][lat > -LAT_EDGE + np.radians(4.0)]))


def eevee_mixed_checks(img, d_obs, beta, y_mix, y_plain, what):
    """The mixed region against Σ_k w_k Planck(T_k/D) (w from the factor in each pixel's
    rest-frame direction and each component's rest luminance), the plain region against
    Planck(5 900 K/D); returns the errors."""
    d_rest, dop = rest_direction_and_d(d_obs, beta)
    lat = np.arcsin(np.clip(d_rest[..., 2], -1, 1))
    margin = np.radians(4.0) + 2.5 * (FOV / RES) / dop
    f = (1 + d_rest[..., 2]) / 2
    done = []
    sel = lat > -LAT_EDGE + margin
    if sel.sum() >= 8:
        share = ((1 - f)[..., None], f[..., None])
        xyz = sum(share[k] * y_mix[k] / planck_xyz(t)[1] * planck_xyz(t / dop)
                  for k, t in enumerate(EEVEE_MIX_T))
        done.append(("mixed", int(sel.sum()), *check_pixels(img, sel, xyz, f"{what} mixed")))
    sel = lat < -LAT_EDGE - margin
    if sel.sum() >= 8:
        xyz = planck_xyz(PLAIN_T / dop) * (y_plain / planck_xyz(PLAIN_T)[1])
        done.append(("plain", int(sel.sum()), *check_pixels(img, sel, xyz, f"{what} plain")))
    assert done, f"{what}: no region far enough from its edge"
    return done


EEVEE_MIX_VELOCITIES = ("0.6 ahead", "0.6 side", "0.99 ahead", "0.99 oblique")


def _eevee_mixed_job(out_dir):
    """Subprocess body: the mixed-material sphere with Eevee; errors into ``out.json``."""
    from pathlib import Path
    out_dir = Path(out_dir)
    sc, cam = eevee_mixed_scene()
    sc.frame_set(1)
    ref = ordinary_render(sc, out_dir / "ordinary.exr")
    d = camera_directions(cam)
    lat = np.arcsin(np.clip(d[..., 2], -1, 1))
    y_plain = float(np.median(rgb_to_xyz(ref)[..., 1][lat < -LAT_EDGE - np.radians(4.0)]))
    # Rest luminance of each component: the factor fixed at 0 (3 500 K) and 1 (10 000 K).
    y_mix = [_mix_luminance(sc, out_dir, "a", 0.0), _mix_luminance(sc, out_dir, "b", 1.0)]
    nt = bpy.data.materials["mix_3500_10000"].node_tree
    before = (len(nt.nodes), len(nt.links), len(sc.view_layers[0].aovs),
              [nt.nodes[f"E{int(t)}"].inputs["Strength"].default_value for t in EEVEE_MIX_T])
    settings = scene_settings(sc)  # what a capture must leave as it found it
    report = {"y_mix": y_mix, "y_plain": y_plain}
    img, result = pipeline_render(sc, out_dir, "rest", (0, 0, 0), "cubemap", face_size=32)
    report["psnr"] = psnr(img, ref)
    report["warnings"] = result.warnings
    failures = []
    for name in ("0 rest",) + EEVEE_MIX_VELOCITIES:
        beta = (0, 0, 0) if name == "0 rest" else VELOCITIES[name]
        if name != "0 rest":
            img, _ = pipeline_render(sc, out_dir, name.replace(" ", "_"), beta, "cubemap",
                                     face_size=32)
        try:
            report[name] = eevee_mixed_checks(img, d, beta, y_mix, y_plain, f"eevee {name}")
        except AssertionError as exc:
            failures.append(str(exc))
    report["failures"] = failures
    after = (len(nt.nodes), len(nt.links), len(sc.view_layers[0].aovs),
             [nt.nodes[f"E{int(t)}"].inputs["Strength"].default_value for t in EEVEE_MIX_T])
    report["restored"] = (before == after and scene_settings(sc) == settings
                          and nt.nodes["Mix"].inputs["Fac"].is_linked
                          and all(nt.nodes[f"E{int(t)}"].inputs["Color"].is_linked
                                  for t in EEVEE_MIX_T))
    report["objects"] = sorted(o.name for o in bpy.data.objects)
    (out_dir / "out.json").write_text(json.dumps(report))


@pytest.mark.eevee
def test_eevee_material_mixing_two_blackbodies_is_exact_seen_directly(tmp_path):
    report = _run_eevee(tmp_path, "eevee_mixed")
    print(json.dumps({k: v for k, v in report.items() if k != "warnings"}))
    assert report["psnr"] > 40.0
    assert not [w for w in report["warnings"] if "mix_3500_10000" in w], report["warnings"]
    assert not report["failures"], report["failures"]
    assert report["restored"]
    assert report["objects"] == ["Camera", "sky"]


if __name__ == "__main__":
    jobs_main({"eevee": _eevee_job, "eevee_mixed": _eevee_mixed_job})
