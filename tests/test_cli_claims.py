"""The promises of docs/command-line.md about the ``starbow`` command, each tried: exit 1 and
STARBOW_DEBUG, STARBOW_VERBOSE, exit 130 on Ctrl-C, the fisheye refusal, ``starbow bake``'s bad input,
``--engine eevee`` end to end, ``starbow check``, ``starbow demo --quick``, and that a render
never writes into Starbow's own folder."""

import ctypes.util
import signal
import subprocess
import textwrap
from pathlib import Path

import pytest

from starbow.addon.app import cli
from starbow.addon.core import checks
from support.images import read_rgb
from support.run import CLI, starbow
from support.run import python as run_python

ROOT = Path(__file__).resolve().parents[1]
RENDER = ("--face-size", "16", "--samples", "1")


def one_error_line(p, pattern):
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("starbow: error: "), p.stderr
    assert pattern in lines[0], lines[0]
    assert "Traceback" not in p.stderr + p.stdout


# --- exit status 1, STARBOW_DEBUG --------------------------------------------------------------

def test_internal_error_is_exit_1_in_one_line_and_debug_shows_it(monkeypatch, capsys):
    def broken():
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(checks, "format_table", broken)
    monkeypatch.delenv("STARBOW_DEBUG", raising=False)
    assert cli.main(["check"]) == 1
    err = capsys.readouterr().err
    assert err == ("starbow: internal error: RuntimeError: simulated bug "
                   "(set STARBOW_DEBUG=1 for the traceback)\n")
    monkeypatch.setenv("STARBOW_DEBUG", "1")
    with pytest.raises(RuntimeError, match="simulated bug"):
        cli.main(["check"])


# --- starbow check -------------------------------------------------------------------------------

def test_check_prints_every_public_check_and_passes():
    p = starbow("check", timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    rows = [l.split() for l in p.stdout.splitlines()[2:] if l.strip()]
    assert {int(r[0]) for r in rows} == set(range(1, 9))  # docs/physics.md's table: checks 1-8
    assert all(r[-1] == "pass" for r in rows), p.stdout
    circles = [l for l in p.stdout.splitlines() if l.split()[0] == "5"]
    assert circles and "circle" in circles[0]


def test_check_fails_when_the_optics_are_wrong(monkeypatch):
    real = checks.optics.rest_to_obs
    monkeypatch.setattr(checks.optics, "rest_to_obs", lambda d, b: real(d, -1.1 * b))
    assert not checks.all_pass()
    failing = [l for l in checks.format_table().splitlines() if l.endswith("FAIL")]
    assert any(l.split()[0] == "3" for l in failing), failing


# --- STARBOW_VERBOSE; never writes into its own folder --------------------------------------------

def _snapshot(folder):
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts
            and ".git" not in p.parts}


def test_render_writes_only_its_output_and_cache_and_verbose_shows_blender(scenes, tmp_path):
    blend = tmp_path / "sky.blend"
    blend.write_bytes((scenes / "sky.blend").read_bytes())
    before = _snapshot(ROOT)
    env = {"PYTHONDONTWRITEBYTECODE": "1"}  # Python's own caches are not Starbow's writes
    p = starbow("render", blend, "--output", tmp_path / "a.png", *RENDER, env=env,
                cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "Read blend" not in p.stdout + p.stderr  # Blender's chatter is hidden
    p = starbow("render", blend, "--output", tmp_path / "b.png", *RENDER, "--exposure", "1",
                env={**env, "STARBOW_VERBOSE": "1"}, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "Read blend" in p.stdout + p.stderr  # ... and shown with STARBOW_VERBOSE=1
    p = starbow("bake", blend, "--output", tmp_path / "m.exr", *RENDER, env=env, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert _snapshot(ROOT) == before, "a render wrote into Starbow's own folder"
    top = sorted(f.name for f in tmp_path.iterdir())
    assert top == ["a.png", "b.png", "m.exr", "sky.blend", "starbow_cache"], top


# --- Ctrl-C -------------------------------------------------------------------------------------

def test_ctrl_c_exits_130_and_keeps_finished_frames(scenes, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*CLI, "render", str(scenes / "sky.blend"),
         "--output", str(out / "f_####.png"), "--frames", "1-200", "--capture", "full",
         *RENDER], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    seen = []
    try:
        for line in proc.stderr:  # wait until frame 1 is written and frame 2 under way
            seen.append(line)
            if "[2/200]" in line:
                break
        assert proc.poll() is None, "".join(seen)
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    err = "".join(seen) + rest
    assert proc.returncode == 130, err
    assert ("starbow: interrupted (SIGINT): the frames already written are kept; the one in "
            "progress is dropped") in err
    assert "Traceback" not in err
    files = sorted(f.name for f in out.iterdir())
    assert files and files[0] == "f_0001.png" and len(files) < 200, files
    assert all(f.startswith("f_") and f.endswith(".png") for f in files), files  # no temporary


# --- bad input ----------------------------------------------------------------------------------

FISHEYE = textwrap.dedent("""
    import sys, bpy
    bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
    cam = bpy.context.scene.camera.data
    cam.type = "PANO"
    cam.panorama_type = "FISHEYE_EQUISOLID"
    bpy.ops.wm.save_as_mainfile(filepath=sys.argv[2])
""")


def test_fisheye_camera_is_refused(scenes, tmp_path):
    script = tmp_path / "fisheye.py"
    script.write_text(FISHEYE)
    blend = tmp_path / "fisheye.blend"
    run_python(script, scenes / "sky.blend", blend)
    out = tmp_path / "out"
    one_error_line(starbow("render", blend, "--output", out / "f.png", *RENDER), "fisheye")
    assert not out.exists() or not list(out.iterdir())


@pytest.mark.parametrize("args, pattern", [
    (("--face-size", "0"), "face"),
    (("--samples", "0"), "samples"),
    (("--frame", "x"), "frame"),
    (("--engine", "workbench"), "engine"),
])
def test_bake_bad_input(scenes, tmp_path, args, pattern):
    p = starbow("bake", scenes / "sky.blend", "--output", tmp_path / "m.exr", *args)
    one_error_line(p, pattern)
    assert list(tmp_path.iterdir()) == []


def test_bake_bad_scene_and_output(scenes, tmp_path):
    one_error_line(starbow("bake", tmp_path / "missing.blend", "--output", tmp_path / "m.exr"),
                   "missing.blend")
    one_error_line(starbow("bake", scenes / "nocam.blend", "--output", tmp_path / "m.exr"),
                   "no camera")
    one_error_line(starbow("bake", scenes / "sky.blend", "--output", tmp_path / "m.png"),
                   ".exr")
    assert list(tmp_path.iterdir()) == []


def test_bake_into_a_new_folder(scenes, tmp_path):
    """check_output accepts a folder that can be created: bake creates it, as render does."""
    out = tmp_path / "new" / "deeper" / "m.exr"
    p = starbow("bake", scenes / "sky.blend", "--output", out, "--face-size", "8",
                "--samples", "1")
    assert p.returncode == 0, p.stderr
    assert out.is_file() and out.stat().st_size > 0
    assert [f.name for f in out.parent.iterdir()] == ["m.exr"]


# --- Eevee end to end; the demo ------------------------------------------------------------------

@pytest.mark.eevee
def test_render_with_eevee_end_to_end(scenes, tmp_path):
    """Eevee only ever in a subprocess (without Mesa's EGL Blender aborts in C)."""
    if ctypes.util.find_library("EGL") is None:
        pytest.skip("capability absent: Mesa's EGL (libEGL), which Eevee needs headless")
    out = tmp_path / "e.exr"
    p = starbow("render", scenes / "sky.blend", "--output", out, "--engine", "eevee",
                "--velocity", "0", "0.5", "0", *RENDER)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "β = (0.0000, 0.5000, 0.0000)" in p.stderr
    img = read_rgb(out)
    rgb = [img[..., k] for k in range(3)]
    assert all(c.min() >= 0 for c in rgb) and max(float(c.max()) for c in rgb) > 0


@pytest.mark.usefixtures("blender")
def test_demo_quick_smoke(tmp_path):
    out = tmp_path / "demo"
    p = starbow("demo", "--quick", "--output-dir", out, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    pngs = list(out.rglob("*.png"))
    assert pngs, sorted(str(f) for f in out.rglob("*"))
    assert all(f.stat().st_size > 1000 and f.read_bytes()[:4] == b"\x89PNG" for f in pngs)
    assert "Traceback" not in p.stderr
