"""The gallery (``starbow demo``): each image's method, the colour-shift panel, and the
sharpness where D > 1.

* Every image is rendered with the speed/accuracy study's method (``demo.RENDER``), and that
  method keeps the detail a full capture blurs where the aberration magnifies (D > 1):
  ``benchmarks/gallery_sharpness.py`` at a small size, against a converged direct render.
* The colour-shift panel: its layout and labels (D from ``optics``, exposures from a
  colour-science integration of Planck's law), the scene's colours at rest, the tint model's
  unchanged hues, and the spectral model's hue shift (red toward yellow approaching, green
  toward red receding), and every tile against Starbow's numpy model.
"""

import colorsys
import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from starbow.addon.app import demo
from starbow.addon.core import optics
from starbow.addon.core.errors import StarbowError
from starbow.addon.core.settings import FrameSettings
from support.run import python as run_python

ROOT = Path(__file__).resolve().parents[1]

# --------------------------------------------------------------------------------------------
# Which method renders each image (pure)
# --------------------------------------------------------------------------------------------

def test_every_gallery_image_uses_a_method_that_is_sharp_where_d_exceeds_1():
    """The study (docs/accuracy-and-speed.md, "Speed against accuracy"): with Cycles, the direct
    method; the full capture at a fixed face size blurs where D > 1 (adaptive would not)."""
    assert set(demo.RENDER) == set(demo.SIZES)
    for name in demo.RENDER:
        for quick in (False, True):
            kw = demo.frame_settings(name, quick, cache_dir="c")
            FrameSettings(**kw)  # valid settings
            assert kw["method"] == "direct" or kw.get("capture") == "adaptive", (name, kw)
            assert "face_size" not in kw, (name, kw)
    # --quick stays a smoke test: few samples, small images
    for name in demo.SIZES:
        (w, h), _, samples = demo.image_size(name, True)
        assert samples <= 4 and w * h <= 512 * 256, name


def test_frame_settings_can_still_render_the_old_way():
    kw = demo.frame_settings("penrose_terrell", True, cache_dir="c",
                             render=dict(method="cubemap", capture="full"))
    assert kw == {"method": "cubemap", "capture": "full", "samples": 4, "face_size": 256,
                  "cache_dir": "c"}
    kw = demo.frame_settings("vr360", False, render=dict(method="cubemap", capture="adaptive"))
    assert "face_size" not in kw and kw["capture"] == "adaptive"
    FrameSettings(**kw)


# --------------------------------------------------------------------------------------------
# The colour-shift panel's layout and labels (pure)
# --------------------------------------------------------------------------------------------

def test_colour_panel_layout_and_labels():
    speeds = [b for _, b in demo.COLOUR_SPEEDS]
    assert speeds == sorted(speeds) and 0.0 in speeds  # receding fastest first
    assert any(b < 0 for b in speeds) and any(b >= 0.3 for b in speeds)
    assert demo.COLOUR_MODELS == ("tint", "spectral")
    panels = demo.COLOUR_PANELS
    assert len(panels) == len(speeds) * 2
    assert len({k for k, _, _ in panels}) == len(panels)
    rows = demo.colour_rows()
    assert len(rows) == len(speeds)
    for r, (label, beta) in enumerate(demo.COLOUR_SPEEDS):
        pair = panels[2 * r:2 * r + 2]
        assert [kw["rgb_model"] for _, _, kw in pair] == ["tint", "spectral"]
        (_, cap_t, kw_t), (_, cap_s, kw_s) = pair
        # the same frame but for the model
        assert {k: v for k, v in kw_t.items() if k != "rgb_model"} == \
            {k: v for k, v in kw_s.items() if k != "rgb_model"}
        FrameSettings(**kw_t)
        assert kw_t["effects"] == "doppler"
        # the camera looks along +Y (scene_kit.LOOK_ALONG_Y): approaching is +Y
        assert kw_t["velocity"] == (0.0, beta, 0.0)
        assert label == ("approaching" if beta > 0 else "receding" if beta < 0 else "at rest")
        assert cap_t.startswith("tint: ") and cap_s.startswith("spectral: ")
        if beta:
            d = float(optics.doppler_factor([0.0, 1.0, 0.0], [0.0, beta, 0.0]))
            assert (d < 1) == (beta > 0)
            assert f"D = {d:.2f}" in cap_t and f"D = {d:.2f}" in rows[r], (cap_t, rows[r])
            assert f"β = {abs(beta):g}" in rows[r]


def _white_exposure_reference(d, temperature=6504.0):
    """−log2 of Y(D⁵ B(λ, T/D)) / Y(B(λ, T)), integrated with colour-science's CIE 1931 CMFs."""
    colour = pytest.importorskip("colour")
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    shape = colour.SpectralShape(360, 830, 1)
    y = cmfs.copy().align(shape).values[:, 1]
    lam = shape.wavelengths

    def Y(t, scale=1.0):
        return np.sum(scale * colour.colorimetry.planck_law(lam * 1e-9, t) * y)

    return -math.log2(Y(temperature / d, d ** 5) / Y(temperature))


@pytest.mark.parametrize("beta", [-0.3, -0.1, 0.1, 0.2, 0.3, 0.6])
def test_colour_panel_exposure_keeps_white_at_its_rest_luminance(beta):
    d = demo.doppler_ahead(beta)
    ref = _white_exposure_reference(d)
    assert abs(demo.white_exposure(d) - ref) < 0.01, (demo.white_exposure(d), ref)
    (kw,) = {json.dumps(kw["exposure"]) for _, _, kw in demo.COLOUR_PANELS
             if kw["velocity"][1] == beta}
    assert abs(json.loads(kw) - ref) < 0.01


def test_grid_sheet_refuses_a_wrong_count(tmp_path):
    pytest.importorskip("matplotlib")
    with pytest.raises(StarbowError, match="2 × 2 sheet needs 4 images, got 3"):
        demo.grid_sheet(["a", "b", "c"], ("r1", "r2"), ("c1", "c2"), tmp_path / "s.png", "t")
    assert not (tmp_path / "s.png").exists()


# --------------------------------------------------------------------------------------------
# Rendered: the colour-shift panel (--quick size) and the sharpness where D > 1
# --------------------------------------------------------------------------------------------

PANEL_JOB = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    from starbow.addon.app import demo
    out = Path(sys.argv[1])
    paths, info = demo.colour_shift(out, quick=True)
    json.dump({"paths": paths, "info": info}, open(out / "job.json", "w"))
""")


def _run(code, *args, timeout=600):
    p = run_python("-c", code, *args, cwd=ROOT, timeout=timeout)  # a hang guard
    assert "Traceback" not in p.stderr
    return p


@pytest.fixture(scope="module")
def colour_panel(blender, tmp_path_factory):
    pytest.importorskip("matplotlib")
    out = tmp_path_factory.mktemp("colour_shift")
    _run(PANEL_JOB, out)
    return out, json.loads((out / "job.json").read_text())


def _srgb(c):
    c = np.clip(np.asarray(c, dtype=float), 0, 1)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def panel_colours(png):
    """The five panels' display colours (median of each panel's middle), left to right."""
    import matplotlib.image as mpimg

    img = mpimg.imread(str(png))[..., :3].astype(float)
    lit = img.max(axis=-1) > 0.08
    cols = np.flatnonzero(lit.any(axis=0))
    runs = np.split(cols, np.flatnonzero(np.diff(cols) > 1) + 1)
    out = []
    for run in runs:
        a, b = run[0], run[-1] + 1
        rows = np.flatnonzero(lit[:, a:b].any(axis=1))
        r0, r1 = rows[0], rows[-1] + 1
        qa, qb = a + (b - a) // 4, b - (b - a) // 4
        qr0, qr1 = r0 + (r1 - r0) // 4, r1 - (r1 - r0) // 4
        out.append(np.median(img[qr0:max(qr1, qr0 + 1), qa:max(qb, qa + 1)].reshape(-1, 3),
                             axis=0))
    return out


def hue(rgb):
    return 360.0 * colorsys.rgb_to_hsv(*np.clip(rgb, 0, 1))[0]


def _hue_delta(h, h0):
    """Signed hue change h − h0 in degrees, in (−180, 180]."""
    return (h - h0 + 180.0) % 360.0 - 180.0


def _tile(out, model, key):
    return out / f"colour_shift_{model}_{key}.png"


def test_colour_panel_renders_the_grid(colour_panel):
    out, job = colour_panel
    info = job["info"]
    layout = info["layout"]
    assert layout["rows"] == list(demo.colour_rows())
    assert layout["columns"] == ["tint", "spectral"]
    assert layout["cells"] == [[f"colour_shift_{k}.png" for k, _, _ in demo.COLOUR_PANELS[i:i + 2]]
                               for i in range(0, len(demo.COLOUR_PANELS), 2)]
    assert info["render"]["method"] == demo.RENDER["colour_shift"]["method"]
    for k, _, _ in demo.COLOUR_PANELS:
        png = out / f"colour_shift_{k}.png"
        assert png.read_bytes()[:4] == b"\x89PNG", png
    from PIL import Image

    (w, h), _, _ = demo.image_size("colour_shift", True)
    with Image.open(_tile(out, "tint", "00")) as im:
        assert im.size == (w, h)
    with Image.open(out / "colour_shift.png") as im:  # 2 columns of 7 rows, plus labels
        assert im.width >= 2 * w and im.height >= 7 * h


def test_colour_panel_at_rest_shows_the_scenes_colours(colour_panel):
    out, _ = colour_panel
    import colour_shift  # sample_scenes/colour_shift.py (conftest puts it on sys.path)

    t = panel_colours(_tile(out, "tint", "00"))
    s = panel_colours(_tile(out, "spectral", "00"))
    assert len(t) == len(colour_shift.PANELS) == 5
    for (name, c), got, got_s in zip(colour_shift.PANELS, t, s):
        assert np.abs(got - got_s).max() <= 1.5 / 255, name  # β = 0: both models are identity
        if name == "Checker":
            continue
        want = _srgb(c)  # Standard view transform: the sRGB curve of the linear colour
        assert np.abs(got - want).max() < 0.04, (name, got, want)


def test_colour_panel_tint_model_keeps_each_hue(colour_panel):
    out, _ = colour_panel
    rest = [hue(c) for c in panel_colours(_tile(out, "tint", "00"))[:4]]
    for key in ("r30", "r10", "a10", "a20", "a30"):
        got = panel_colours(_tile(out, "tint", key))
        assert len(got) == 5, key
        for name, h0, c in zip(("red", "green", "blue", "yellow"), rest, got):
            assert abs(_hue_delta(hue(c), h0)) < 12.0, (key, name, hue(c), h0)


def test_colour_panel_spectral_model_shifts_hue_toward_shorter_wavelengths_approaching(
        colour_panel):
    """Approaching (D < 1) the light left at longer wavelengths: a red reflectance's rising
    edge moves toward the green, so red turns orange, then yellow (hue up from 0°), and green
    turns toward cyan/blue (hue up from 120°); receding (D > 1) the other way: green toward
    yellow/red (hue down), blue toward cyan (hue down).  The tint model keeps the hues."""
    out, _ = colour_panel
    h = {key: [hue(c) for c in panel_colours(_tile(out, "spectral", key))[:4]]
         for key in ("r10", "00", "a10", "a20")}
    red, green, blue = 0, 1, 2
    # the tiles differ from the tint ones once the motion shifts them
    for key in ("r10", "a10", "a20"):
        import matplotlib.image as mpimg

        a = mpimg.imread(str(_tile(out, "tint", key)))[..., :3]
        b = mpimg.imread(str(_tile(out, "spectral", key)))[..., :3]
        assert np.abs(a - b).mean() > 0.01, key
    assert 8.0 < _hue_delta(h["a10"][red], h["00"][red]) \
        < _hue_delta(h["a20"][red], h["00"][red]) < 120.0, [v[red] for v in h.values()]
    assert _hue_delta(h["a10"][green], h["00"][green]) > 20.0, [v[green] for v in h.values()]
    assert _hue_delta(h["r10"][green], h["00"][green]) < -20.0, [v[green] for v in h.values()]
    assert _hue_delta(h["r10"][blue], h["00"][blue]) < -8.0, [v[blue] for v in h.values()]


def _predicted_display(rgb, centre, beta, model, exposure):
    """The display colour of a panel of linear ``rgb`` at ``centre`` for a camera at the origin
    moving at (0, ``beta``, 0): Starbow's numpy model of default-basis content
    (:func:`starbow.addon.core.rgb_model.apply`, Effects = Doppler) at the D of the panel's own
    direction, exposed, through the Standard view (sRGB curve, clipped)."""
    from starbow.addon.core import lut, rgb_model

    d_rest = np.asarray(centre, dtype=float) / np.linalg.norm(centre)
    b = [0.0, beta, 0.0]
    d = float(optics.doppler_factor(optics.rest_to_obs(d_rest, b), b))
    planck = lut.build_lut([6504.0])
    lin = rgb_model.apply(np.asarray(rgb, dtype=float), d, planck, 0, model, effects="doppler")
    return _srgb(lin * 2.0 ** exposure)


@pytest.mark.parametrize("model", ["tint", "spectral"])
def test_colour_panel_matches_the_numpy_rgb_model(colour_panel, model):
    """Each plain panel's rendered colour against :func:`_predicted_display`, to 0.05 of the
    display range (the panels' own D, sampling noise and the 8-bit PNG)."""
    out, _ = colour_panel
    import colour_shift

    centres = colour_shift.panel_centres()
    for key, _, kw in demo.COLOUR_PANELS:
        if kw["rgb_model"] != model or abs(kw["velocity"][1]) > 0.3:
            continue  # at 0.6 approaching the --quick panels are a few pixels wide
        got = panel_colours(out / f"colour_shift_{key}.png")
        assert len(got) == 5, key
        for (name, rgb), c in zip(colour_shift.PANELS[:4], got):
            want = _predicted_display(rgb, centres[name], kw["velocity"][1], model,
                                      kw["exposure"])
            assert np.abs(c - want).max() < 0.05, (key, name, c, want)


SHARPNESS_JOB = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, "benchmarks")
    import gallery_sharpness
    res = gallery_sharpness.measure(["penrose_terrell", "vr360"], quick=True,
                                    resolution=(192, 96), log=lambda *a: None)
    json.dump(res, open(sys.argv[1], "w"))
""")


@pytest.mark.usefixtures("blender")
def test_gallery_method_keeps_the_detail_a_full_capture_blurs_where_d_exceeds_1(tmp_path):
    """Panel (b) of Penrose–Terrell and the 360° still, 192 × 96, the demo's --quick face size
    scaled to the width: the full capture keeps under half of a converged direct render's
    high-frequency detail where D > 1, the demo's method nearly all of it (its sampling noise
    raises the gradient and high-pass energies, which is why ``detail`` is the main check)."""
    pytest.importorskip("scipy")
    out = tmp_path / "sharp.json"
    _run(SHARPNESS_JOB, out)
    res = json.loads(out.read_text())
    for name, img in res["images"].items():
        assert img["d_range"][1] > 3.5 and img["share_d_above_1"] > 0.5, (name, img["d_range"])
        v = img["variants"]
        full, mine = v["full"]["D>1"], v["demo"]["D>1"]
        # measured (Blender 5.0 and 5.3): full 0.04 / 0.36, the demo's 0.90 / 1.01
        assert full["detail"] < 0.5 and mine["detail"] > 0.75, (name, full, mine)
        assert mine["grad"] > 1.5 * full["grad"] and mine["hf"] > 2 * full["hf"], (name, v)


# --------------------------------------------------------------------------------------------
# Rendered: the Terrell panels (--quick size), and what the demo says of them
# --------------------------------------------------------------------------------------------

TERRELL_JOB = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    from starbow.addon.app import demo
    out = Path(sys.argv[1])
    paths, info = demo.terrell(out, quick=True)
    json.dump({"paths": paths, "info": info}, open(out / "job.json", "w"))
""")


@pytest.fixture(scope="module")
def terrell_panel(blender, tmp_path_factory):
    pytest.importorskip("matplotlib")
    out = tmp_path_factory.mktemp("terrell")
    _run(TERRELL_JOB, out)
    return out, json.loads((out / "job.json").read_text())


def test_terrell_panels_are_the_scenes_frames(terrell_panel):
    """One panel per frame of ``sample_scenes/terrell.py`` (the objects at rest, at 0.5, at 0.9,
    and the camera riding along), rendered like every gallery image (``RENDER``), with a sheet."""
    out, job = terrell_panel
    info = job["info"]
    assert [p["frame"] for p in info["panels"]] == [1, 2, 3, 4]
    assert [p["key"] for p in info["panels"]] == ["a", "b", "c", "d"]
    assert info["render"] == demo.frame_settings("terrell", True)
    from PIL import Image

    (w, h), _, _ = demo.image_size("terrell", True)
    for key in "abcd":
        with Image.open(out / f"terrell_{key}.png") as im:
            assert im.size == (w, h)
    with Image.open(out / "terrell.png") as im:
        assert im.width >= 2 * w and im.height >= 2 * h
    assert (out / "terrell.blend").is_file()


def test_terrell_abeam_sphere_is_the_same_circle_in_every_panel(terrell_panel):
    """The sphere straight ahead: a circle in every panel (Penrose), of one size, and riding
    along the very circle of the panel at rest."""
    _, job = terrell_panel
    fits = job["info"]["circle_fit"]
    for key, fit in fits.items():
        assert fit["rms"] < 0.5 and fit["axis_ratio"] > 0.99, (key, fit)
    radii = [fit["radius"] for fit in fits.values()]
    assert max(radii) - min(radii) < 0.6, radii
    a, d = fits["a"], fits["d"]
    assert math.hypot(a["cx"] - d["cx"], a["cy"] - d["cy"]) < 0.2
    assert abs(a["radius"] - d["radius"]) < 0.2


def test_terrell_predictions_are_the_doppler_factors_of_the_seen_light(terrell_panel):
    """``terrell_colours``: with the camera at rest, D = γ (1 + β·d) for the direction d in which
    each object's origin is seen (its light's photon runs along −d; written out here); riding
    along, D_obs·D_e = 1 for every object; the seen temperatures are T/D."""
    _, job = terrell_panel
    pred = job["info"]["predicted"]
    import terrell  # sample_scenes/terrell.py (conftest puts it on sys.path)

    seen = {terrell.CUBE: terrell.CUBE_SEEN, terrell.SPHERE: terrell.SPHERE_SEEN,
            terrell.RECEDING: terrell.RECEDING_SEEN}
    for key, frame in (("a", 1), ("b", 2), ("c", 3)):
        beta = terrell.PANELS[frame - 1][1]
        g = 1 / math.sqrt(1 - beta * beta)
        for name, where in seen.items():
            d = np.asarray(where) / np.linalg.norm(where)
            want = g * (1 + beta * d[0])
            got = pred[key][name]
            assert got["D"] == pytest.approx(want, abs=1e-4) and got["D_obs"] == 1.0
            for t, t_seen in got["seen_K"].items():
                assert t_seen == pytest.approx(float(t) / want, abs=1.0)
    assert pred["c"][terrell.SPHERE]["D"] == pytest.approx(1 / math.sqrt(1 - 0.81), abs=1e-4)
    assert pred["b"][terrell.CUBE]["D"] < 1 < pred["b"][terrell.RECEDING]["D"]  # blue, red
    for name in seen:
        got = pred["d"][name]
        assert got["D"] == pytest.approx(1.0, abs=1e-4) and got["D_e"] < 1 < got["D_obs"]
