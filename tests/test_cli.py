"""The ``starbow`` command line: bad input gets one clear line, exit 2 and no file; good input
renders."""

from pathlib import Path

import numpy as np
import pytest

from support.images import read_rgb
from support.run import starbow


def assert_clean_failure(p, pattern, out_dir):
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("starbow: error: ")
    assert pattern in lines[0], lines[0]
    assert "Traceback" not in p.stderr + p.stdout
    leftovers = [f for f in Path(out_dir).rglob("*") if f.is_file()] if Path(out_dir).exists() \
        else []
    assert leftovers == [], leftovers


@pytest.mark.parametrize("velocity, pattern", [
    (("0", "0", "1"), "|velocity| = 1 is above the limit 0.9999"),
    (("0.8", "0.8", "0"), "|velocity| = 1.131 is above the limit 0.9999"),
    (("-1e-1", "0", "0.9949"), "|velocity| = 0.99991 is above the limit 0.9999"),
    (("-1E-1", "-0", "-.5e+1"), "|velocity| = 5.001 is above the limit 0.9999"),
    (("0", "-inf", "0"), "finite"),
    (("0", "nan", "0"), "finite"),
    (("0", "inf", "0"), "finite"),
])
def test_bad_velocity(scenes, tmp_path, velocity, pattern):
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "o.png",
                "--velocity", *velocity)
    assert_clean_failure(p, pattern, tmp_path)


@pytest.mark.parametrize("exposure", ["128", "-1e308", "1e39", "-127"])
def test_exposures_a_32_bit_float_cannot_hold_are_refused(scenes, tmp_path, exposure):
    # 2^128 is inf in the compositor's floats (NaN and inf pixels in an .exr); a negative
    # number in exponent notation is a value, not an option.
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "o.exr",
                "--exposure", exposure)
    assert_clean_failure(p, "-126 to 127 stops", tmp_path)


def test_an_exposure_that_overflows_the_frame_writes_nothing(scenes, tmp_path):
    # 2^127 is a float32, but the searchlight-brightened sky times it is not: never an .exr with
    # inf or NaN pixels (the map has none); the same scene at 100 stops is written, finite.
    args = ["--face-size", "16", "--samples", "1", "--velocity", "0", "0.9", "0"]
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "o.exr", *args,
                "--exposure", "127")
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.splitlines()[-1].endswith(
        "o.exr came out infinite or NaN, beyond 32-bit floats: lower the exposure (nothing "
        "written)"), p.stderr
    assert list(tmp_path.iterdir()) == []
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "ok.exr", *args,
                "--exposure", "100")
    assert p.returncode == 0, p.stderr
    rgb = read_rgb(tmp_path / "ok.exr")
    assert np.isfinite(rgb).all() and rgb.max() > 1e30


def test_missing_and_bad_blend(tmp_path):
    p = starbow("render", tmp_path / "missing.blend", "--output", tmp_path / "out" / "o.png")
    assert_clean_failure(p, "no such .blend", tmp_path)
    junk = tmp_path / "junk.blend"
    junk.write_text("not a blend")
    p = starbow("render", junk, "--output", tmp_path / "out" / "o.png")
    assert p.returncode == 2 and "not a .blend" in p.stderr


def test_unwritable_output(scenes, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = starbow("render", scenes / "sky.blend", "--output", blocker / "o.png")
    assert p.returncode == 2 and "cannot write" in p.stderr
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "o.jpg")
    assert p.returncode == 2 and ".png or .exr" in p.stderr


def test_no_camera(scenes, tmp_path):
    p = starbow("render", scenes / "nocam.blend", "--output", tmp_path / "o.png",
                "--face-size", "16")
    assert_clean_failure(p, "no camera", tmp_path)


def test_unsupported_engine_and_camera(scenes, tmp_path):
    p = starbow("render", scenes / "workbench.blend", "--output", tmp_path / "o.png")
    assert_clean_failure(p, "not supported", tmp_path)
    p = starbow("render", scenes / "ortho.blend", "--output", tmp_path / "o.png",
                "--face-size", "16")
    assert_clean_failure(p, "orthographic", tmp_path)


def test_several_frames_need_numbering(scenes, tmp_path):
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "o.png",
                "--frames", "1-3")
    assert_clean_failure(p, "####", tmp_path)


def test_render_png_and_exr(scenes, tmp_path):
    out = tmp_path / "r" / "frame_##.exr"
    p = starbow("render", scenes / "sky.blend", "--output", out, "--velocity", "0.3", "0.5",
                "0.1", "--face-size", "32", "--samples", "2")
    assert p.returncode == 0, p.stderr
    f = tmp_path / "r" / "frame_01.exr"
    assert f.is_file()
    rgb = read_rgb(f)
    assert rgb.shape == (24, 32, 3)
    assert np.isfinite(rgb).all() and rgb.max() > 0.05
    assert "β = (0.3000, 0.5000, 0.1000)" in p.stderr  # the progress line reports the frame
    png = tmp_path / "r.png"
    p = starbow("render", scenes / "sky.blend", "--output", png, "--face-size", "32",
                "--samples", "2", "--effects", "geometry")
    assert p.returncode == 0, p.stderr
    assert png.stat().st_size > 100
    assert not [f for f in tmp_path.rglob(".starbow-*")], "temporary files left behind"


def test_bake_writes_a_multilayer_map(scenes, tmp_path):
    from starbow.addon.core.radiance_map import RadianceMap

    out = tmp_path / "map.exr"
    p = starbow("bake", scenes / "sky.blend", "--output", out, "--face-size", "16",
                "--samples", "2")
    assert p.returncode == 0, p.stderr
    m = RadianceMap.load(str(out))
    assert m.temperatures == (3500.0, 5900.0)
    assert m.width == 64 and m.height == 32
    assert np.allclose(m.basis_sum(), m.combined, atol=1e-4)


def test_direct_needs_cycles(scenes, tmp_path):
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "o.png",
                "--method", "direct", "--engine", "eevee")
    assert_clean_failure(p, "needs Cycles", tmp_path)


def test_second_render_reuses_the_cached_map(scenes, tmp_path):
    import shutil

    blend = tmp_path / "sky.blend"
    shutil.copy(scenes / "sky.blend", blend)
    args = ["--face-size", "16", "--samples", "1", "--capture", "full"]
    p1 = starbow("render", blend, "--output", tmp_path / "a.png", *args)
    p2 = starbow("render", blend, "--output", tmp_path / "b.png", "--velocity", "0", "0.9", "0",
                 *args)
    assert p1.returncode == 0 and p2.returncode == 0, p1.stderr + p2.stderr
    assert "cached map" not in p1.stderr
    assert "cached map" in p2.stderr  # a new β looks at the same map
    assert list((tmp_path / "starbow_cache").rglob("*.exr"))  # next to the .blend
    p3 = starbow("render", blend, "--output", tmp_path / "c.png", "--face-size", "32",
                 "--samples", "1", "--capture", "full")
    assert p3.returncode == 0, p3.stderr
    assert (tmp_path / "c.png").is_file()
    assert "cached map" not in p3.stderr  # another face size is another map


def test_speeds_beyond_the_lut_are_refused(scenes, tmp_path):
    # 0.9999 < |β| < 1 is physical, but the Doppler table ends at 0.9999: refuse, never clamp.
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "o.png",
                "--velocity", "0", "0", "0.99995")
    assert_clean_failure(p, "|velocity| = 0.99995 is above the limit 0.9999", tmp_path)


@pytest.mark.usefixtures("bpy")
def test_auto_face_size_follows_the_doppler_factor():
    from starbow.addon.blender.frame import auto_face_size  # Blender glue: bpy (the fixture)
    from starbow.addon.core.camera import CameraModel

    rot = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])  # looks along +Y
    cam = CameraModel(320, 180, lens=18.0, sensor_width=36.0, rotation=rot)  # 90° wide
    assert auto_face_size(cam, (0, 0, 0)) == 512  # 320 px over 90° → 320 → next power of 2
    # Forward at 0.9 the rest-frame sky is squeezed by D = 0.229: a quarter of the texels.
    assert auto_face_size(cam, (0, 0.9, 0)) == 128
    # Backward D > 1 would ask for more; the view centre's own need is kept (no blow-up).
    assert auto_face_size(cam, (0, -0.9, 0)) == 512
    assert auto_face_size(CameraModel(8, 8, rotation=rot), (0, 0, 0)) == 64
    assert auto_face_size(CameraModel(20000, 10000, lens=10, rotation=rot), (0, 0, 0)) == 2048


def test_a_physically_black_view_is_reported(scenes, tmp_path):
    # Backward at 0.9999 every temperature of the sky scene is redshifted ~141×: the frame is
    # black at any exposure, which is right, but it must never be silent.
    out = tmp_path / "black.png"
    p = starbow("render", scenes / "sky.blend", "--output", out, "--velocity", "0", "-0.9999",
                "0", "--face-size", "16", "--samples", "1")
    assert p.returncode == 0, p.stderr
    assert "black at any exposure" in p.stderr
    assert out.is_file()
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "ok.png", "--velocity",
                "0", "0.5", "0", "--face-size", "16", "--samples", "1")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "ok.png").is_file()
    assert "black at any exposure" not in p.stderr


def test_adaptive_full_and_the_default_direct_method_agree(scenes, tmp_path):
    """Converged, the adaptive capture agrees with the full capture and with the direct method
    (the accuracy reference, and the default for one Cycles frame) on the sharp-edged checker
    sky.  At 2 samples per pixel each differs from its converged self by 5-7 % here
    (pixel-filter noise on the checker's edges): two such renders differ by ≈ 10 %, which is
    noise, not the capture."""
    v = ("--velocity", "0", "0.6", "0")
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "a.exr", *v,
                "--samples", "48", "--capture", "adaptive")
    assert p.returncode == 0, p.stderr
    assert "adaptive capture, 1 tile," in p.stderr
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "f.exr", *v,
                "--samples", "48", "--face-size", "64")  # a face size means full
    assert p.returncode == 0, p.stderr
    assert "adaptive capture" not in p.stderr
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "d.exr", *v,
                "--samples", "128")
    assert p.returncode == 0, p.stderr
    assert "plan: direct method" in p.stderr
    for out in (p.stdout, p.stderr):  # Blender's own chatter stays hidden (quiet.py)
        assert "Saved:" not in out and "Fra:" not in out, out
    a, f, d = (read_rgb(tmp_path / n) for n in ("a.exr", "f.exr", "d.exr"))

    def rel(x, y):
        return float(np.abs(x - y).mean() / y.mean())

    assert rel(a, d) < 0.04 and rel(f, d) < 0.04 and rel(a, f) < 0.04, \
        (rel(a, d), rel(f, d), rel(a, f))


def test_adaptive_capture_takes_no_face_size(scenes, tmp_path):
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "o.png",
                "--capture", "adaptive", "--face-size", "32")
    assert_clean_failure(p, "--face-size", tmp_path)
