"""Farm-grade rendering: every bad input is exit 2 with one line before any rendering (a fuzz
test over the command line), resumable frame ranges (``--skip-existing``, ``--placeholders``),
abandoned temporaries cleaned, and one full map serving a static scene's frames."""

import contextlib
import io
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from starbow.addon.app import cli, commands
from starbow.addon.core import frame_files as sb
from support.run import python as run_python
from support.run import starbow

# The extra scenes: a missing texture, a missing linked library, an Empty as the scene camera.
EXTRA_SCENES = r'''
import os, sys, bpy
out = sys.argv[1]
sky = os.path.join(out, "sky.blend")
bpy.ops.wm.open_mainfile(filepath=sky)
img = bpy.data.images.new("Wall texture", 4, 4)
img.filepath_raw = os.path.join(out, "gone.png")
img.file_format = "PNG"
img.save()
node = bpy.data.materials["Box 3500K"].node_tree.nodes.new("ShaderNodeTexImage")
node.image = img
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "tex.blend"))
os.remove(os.path.join(out, "gone.png"))
bpy.ops.wm.open_mainfile(filepath=sky)
lib = os.path.join(out, "lib.blend")
bpy.ops.wm.save_as_mainfile(filepath=lib, copy=True)
with bpy.data.libraries.load(lib, link=True) as (src, dst):
    dst.objects = ["Cube"]
for ob in dst.objects:
    bpy.context.scene.collection.objects.link(ob)
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "linked.blend"))
os.remove(lib)
bpy.ops.wm.open_mainfile(filepath=sky)
empty = bpy.data.objects.new("Not a camera", None)
bpy.context.scene.collection.objects.link(empty)
bpy.context.scene.camera = empty
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "empty_cam.blend"))
'''


@pytest.fixture(scope="module")
def scenes(farm_scenes):
    """The farm scenes (``anim.blend``, ``sky.blend``) and the extra ones above."""
    run_python("-c", EXTRA_SCENES, farm_scenes)
    return farm_scenes


def files_in(folder):
    return sorted(p.name for p in Path(folder).rglob("*") if p.is_file()) \
        if Path(folder).exists() else []


def one_error_line(p):
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = [line for line in p.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("starbow: error: "), p.stderr
    assert "Traceback" not in p.stderr + p.stdout and "internal error" not in p.stderr
    return lines[0]


# ---------------------------------------------------------------- bad input, each case


@pytest.mark.parametrize("output, pattern", [
    ("/proc/x.png", "does not accept new files"),
    ("/proc/self/x.png", "does not accept new files"),
    ("/dev/null", ".png or .exr"),
    ("/dev/null/x.png", "not a folder"),
])
def test_special_outputs(scenes, output, pattern):
    line = one_error_line(starbow("render", scenes / "sky.blend", "--output", output))
    assert pattern in line, line


def test_overlong_output_name(scenes, tmp_path):
    line = one_error_line(starbow("render", scenes / "sky.blend", "--output",
                                  tmp_path / ("x" * 300 + ".png")))
    assert "longer than 255" in line
    assert files_in(tmp_path) == []


@pytest.mark.parametrize("args, pattern", [
    (("--frame", "999999999999"), "outside Blender's frame range"),
    (("--frames", "1-9999999"), "outside Blender's frame range"),
    (("--velocity", "1e308", "0", "0"), "|velocity| = 1e+308 is above the limit 0.9999"),
    (("--velocity", "0.99995", "0", "0"), "|velocity| = 0.99995 is above the limit 0.9999"),
    (("--face-size", "99999"), "at most 16384"),
])
def test_out_of_range_values(scenes, tmp_path, args, pattern):
    line = one_error_line(starbow("render", scenes / "sky.blend", "--output",
                                  tmp_path / "f_####.png", *args))
    assert pattern in line, line
    assert files_in(tmp_path) == []


def test_camera_not_a_camera(scenes, tmp_path):
    line = one_error_line(starbow("render", scenes / "empty_cam.blend", "--output",
                                  tmp_path / "o.png", "--face-size", "16"))
    assert "'Not a camera' is not a camera object" in line
    assert files_in(tmp_path) == []


@pytest.mark.parametrize("blend, named", [("tex.blend", "'Wall texture'"),
                                          ("linked.blend", "lib.blend")])
def test_missing_files_are_named(scenes, tmp_path, blend, named):
    p = starbow("render", scenes / blend, "--output", tmp_path / "o.png", "--face-size", "16",
                "--samples", "1")
    assert p.returncode == 0, p.stderr
    warnings = [line for line in p.stderr.splitlines()
                if line.startswith("starbow: warning:") and "missing" in line]
    assert len(warnings) == 1 and named in warnings[0], p.stderr
    assert p.stderr.index(warnings[0]) < p.stderr.index("capture")  # before any rendering
    assert files_in(tmp_path) == ["o.png"]


def test_frames_outside_an_animated_scene(scenes, tmp_path):
    p = starbow("render", scenes / "anim.blend", "--output", tmp_path / "f_##.png",
                "--frames", "8-9", "--face-size", "16", "--samples", "1")
    assert p.returncode == 0, p.stderr
    assert "outside the scene's frame range 1-8" in p.stderr
    assert files_in(tmp_path) == ["f_08.png", "f_09.png"]


# ---------------------------------------------------------------- fuzz over the command line

numbers = st.one_of(
    st.sampled_from(["nan", "-nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "0", "-0",
                     "0.9999", "0.99991", "1", "0x10", "1_000", "", " ", "½", "1e999"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-10**30, max_value=10**30).map(str),
)
frames = st.one_of(
    st.integers(min_value=-10**15, max_value=10**15).map(str),
    st.tuples(st.integers(-2 * 10**6, 2 * 10**6), st.integers(-2 * 10**6, 2 * 10**6)).map(
        lambda ab: f"{ab[0]}-{ab[1]}"),
    st.sampled_from(["1-", "-", "a-b", "1--2", "1-2-3", "1.5", "", "--1"]),
)
outputs = st.sampled_from([
    "{tmp}/o.png", "{tmp}/f_####.png", "{tmp}/f_#.exr", "{tmp}/new/deeper/o.png",
    "{tmp}/o.jpg", "{tmp}/o", "{tmp}/", "{tmp}/.png", "{tmp}/o.PNG", "{tmp}/blocker/o.png",
    "{tmp}/blocker", "/proc/x.png", "/proc/self/x.exr", "/dev/null", "/dev/null/o.png",
    "/nonexistent-root-folder-xyz/../proc/o.png", "{tmp}/" + "n" * 256 + ".png",
    "{tmp}/fifo.png",
])
options = st.lists(st.one_of(
    st.tuples(st.just("--frame"), frames),
    st.tuples(st.just("--frames"), frames),
    st.tuples(st.just("--velocity"), numbers, numbers, numbers),
    st.tuples(st.just("--exposure"), numbers),
    st.tuples(st.just("--face-size"), numbers),
    st.tuples(st.just("--samples"), numbers),
    st.tuples(st.just("--engine"), st.sampled_from(["cycles", "eevee", "workbench", ""])),
    st.tuples(st.just("--method"), st.sampled_from(["cubemap", "direct", "x"])),
    st.tuples(st.just("--capture"), st.sampled_from(["auto", "adaptive", "full", "x"])),
    st.tuples(st.just("--effects"), st.sampled_from(["geometry", "doppler", "all", "x"])),
    st.tuples(st.sampled_from(["--skip-existing", "--placeholders"])),
), max_size=4)
blends = st.sampled_from(["sky.blend", "missing.blend", "junk.blend", "folder.blend",
                          "/dev/null", "/proc/self/status"])


class ReachedBlender(BaseException):  # past main()'s catch-all
    """Raised in place of opening the .blend: every check before bpy passed."""


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(blend=blends, output=outputs, opts=options)
def test_fuzz_command_line(scenes, tmp_path_factory, monkeypatch, blend, output, opts):
    """Exit 0 or 2, never a traceback or an internal error, never a file left behind.

    In process, with the .blend's opening replaced by a marker: what passes every check before
    bpy reaches Blender (a few such argument sets run for real in
    :func:`test_fuzz_reaching_blender`)."""
    tmp = tmp_path_factory.mktemp("fuzz")
    (tmp / "blocker").write_text("x")
    os.mkfifo(tmp / "fifo.png")
    (tmp / "junk.blend").write_text("junk")
    (tmp / "folder.blend").mkdir()
    before = files_in(tmp)
    blend_path = str(scenes / blend) if blend == "sky.blend" else (
        blend if blend.startswith("/") else str(tmp / blend))
    argv = ["render", blend_path, "--output", output.format(tmp=tmp)]
    for opt in opts:
        argv += list(opt)

    def marker(path):
        raise ReachedBlender(path)

    monkeypatch.setattr(commands, "open_blend", marker)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = cli.main(argv)
        except SystemExit as e:
            rc = e.code
        except ReachedBlender:
            rc = "blender"
    text = err.getvalue()
    assert rc in (0, 2, "blender"), (argv, rc, text)
    assert "Traceback" not in text and "internal error" not in text, (argv, text)
    if rc == 2:
        assert len(text.strip().splitlines()) == 1 and text.startswith("starbow: error: "), \
            (argv, text)
    assert files_in(tmp) == before, argv  # not a byte written, no temporary left


@pytest.mark.parametrize("opts", [
    ("--frames", "3-4", "--velocity", "0", "0.5", "0"),
    ("--frame", "-1048574", "--exposure", "-1e300", "--effects", "geometry"),
    ("--frame", "2", "--engine", "eevee", "--method", "direct"),
    ("--frames", "1-2", "--capture", "adaptive", "--face-size", "16"),
])
def test_fuzz_reaching_blender(scenes, tmp_path, opts):
    """Argument sets that pass the checks before bpy, run for real (tiny scene)."""
    out = tmp_path / "out"
    p = starbow("render", scenes / "sky.blend", "--output", out / "f_####.png", "--samples",
                "1", *(() if "--face-size" in opts else ("--face-size", "16")), *opts)
    assert p.returncode in (0, 2), p.stderr
    assert "Traceback" not in p.stderr and "internal error" not in p.stderr, p.stderr
    if p.returncode == 2:
        one_error_line(p)
        assert files_in(out) == []
    else:
        assert all(sb.output_complete(out / n) for n in files_in(out)), files_in(out)
    assert not list(tmp_path.rglob(".starbow-*"))


# ---------------------------------------------------------------- resumable renders


def test_output_complete(tmp_path):
    png = tmp_path / "a.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40 + b"\x00\x00\x00\x00IEND\xaeB`\x82")
    assert sb.output_complete(png)
    png.write_bytes(png.read_bytes()[:-1])  # truncated
    assert not sb.output_complete(png)
    (tmp_path / "e.png").write_bytes(b"")
    assert not sb.output_complete(tmp_path / "e.png")
    assert not sb.output_complete(tmp_path / "missing.png")


def test_placeholders_one_owner(tmp_path):
    path = str(tmp_path / "f_0001.png")
    action, claim = sb.plan_frame(path, placeholders=True)
    assert action == "render" and os.path.getsize(path) == 0
    assert sb.plan_frame(path, placeholders=True, skip_existing=True) == \
        ("skip", "another process is rendering it")
    claim.release()
    assert os.listdir(tmp_path) == []  # the frame failed: its placeholder goes with the claim


def test_placeholders_in_parallel(tmp_path):
    """Processes racing for the same frames: each frame gets exactly one owner.

    Every racer stays alive until all have finished: a placeholder whose owner has exited is
    abandoned and rightly taken over (see ``test_stale_and_orphaned_placeholders_…``).
    """
    code = ("import sys; from starbow.addon.core.frame_files import plan_frame\n"
            "won = [f for f in range(40) if plan_frame(f'{sys.argv[1]}/f_{f:02d}.png', "
            "placeholders=True)[0] == 'render']\nprint(*won, flush=True)\nsys.stdin.read()")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True) for _ in range(4)]
    try:
        won = [list(map(int, p.stdout.readline().split())) for p in procs]
    finally:
        for p in procs:
            p.communicate(timeout=60)
    assert sorted(f for w in won for f in w) == list(range(40))


def test_stale_and_orphaned_placeholders_are_taken_over(tmp_path):
    stale = tmp_path / "f_1.png"
    stale.write_bytes(b"")
    old = time.time() - sb.STALE_AFTER - 5
    os.utime(stale, (old, old))
    assert sb.plan_frame(str(stale), skip_existing=True) == ("render", None)
    action, claim = sb.plan_frame(str(stale), placeholders=True)
    assert action == "render" and claim is not None
    claim.release()

    orphan = tmp_path / "f_2.png"
    orphan.write_bytes(b"")  # fresh, but its owner on this host is gone
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = sb.temp_prefix().split("@", 1)[1][:-1]
    (tmp_path / ".starbow-claim-f_2.png").write_text(f"{dead.pid}@{host}\n")
    action, claim = sb.plan_frame(str(orphan), placeholders=True)
    assert action == "render" and claim is not None
    claim.release()

    live = tmp_path / "f_3.png"
    live.write_bytes(b"")
    (tmp_path / ".starbow-claim-f_3.png").write_text(f"{os.getpid()}@{host}\n")
    assert sb.plan_frame(str(live), placeholders=True)[0] == "skip"


def test_clean_stale_temporaries(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = sb.temp_prefix().split("@", 1)[1][:-1]
    gone = tmp_path / f".starbow-tmp-{dead.pid}@{host}-abcd1234.png"
    mine = tmp_path / f"{sb.temp_prefix()}efgh5678.png"
    elsewhere = tmp_path / f".starbow-tmp-1@another.host-ijkl9012.exr"
    old_style = tmp_path / ".starbow-mnop3456.png"
    frame = tmp_path / "f_0001.png"
    for p in (gone, mine, elsewhere, old_style, frame):
        p.write_bytes(b"x")
    old = time.time() - sb.STALE_AFTER - 5
    os.utime(old_style, (old, old))
    removed = sb.clean_stale_temporaries(str(tmp_path))
    assert sorted(removed) == sorted(map(str, (gone, old_style)))
    os.utime(elsewhere, (old, old))
    assert sb.clean_stale_temporaries(str(tmp_path)) == [str(elsewhere)]
    assert files_in(tmp_path) == sorted([mine.name, frame.name])


def test_skip_existing_resumes(scenes, tmp_path):
    out = tmp_path / "f_####.png"
    args = ("render", scenes / "anim.blend", "--output", out, "--face-size", "16",
            "--samples", "1")
    p = starbow(*args, "--frames", "1-2")
    assert p.returncode == 0, p.stderr
    first = {n: (tmp_path / n).stat().st_mtime_ns for n in files_in(tmp_path)}
    # A worker killed mid-write: its temporary, and an abandoned placeholder of frame 3.
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = sb.temp_prefix().split("@", 1)[1][:-1]
    (tmp_path / f".starbow-tmp-{dead.pid}@{host}-abcd1234.png").write_bytes(b"\x89PNG")
    (tmp_path / "f_0003.png").write_bytes(b"")
    (tmp_path / ".starbow-claim-f_0003.png").write_text(f"{dead.pid}@{host}\n")
    p = starbow(*args, "--frames", "1-4", "--placeholders")
    assert p.returncode == 0, p.stderr
    assert p.stderr.count("skipped, it exists") == 2, p.stderr
    assert "removed the abandoned temporary" in p.stderr
    assert files_in(tmp_path) == ["f_0001.png", "f_0002.png", "f_0003.png", "f_0004.png"]
    assert all((tmp_path / n).stat().st_mtime_ns == t for n, t in first.items())
    assert all(sb.output_complete(tmp_path / n) for n in files_in(tmp_path))


def test_static_scene_reuses_one_map(scenes, tmp_path):
    p = starbow("render", scenes / "sky.blend", "--output", tmp_path / "s_####.png",
                "--frames", "1-3", "--face-size", "16", "--samples", "1")
    assert p.returncode == 0, p.stderr
    done = [line for line in p.stderr.splitlines() if "→" in line]
    assert len(done) == 3 and all("cached map" in line for line in done[1:]), done
    p = starbow("render", scenes / "anim.blend", "--output", tmp_path / "a_####.png",
                "--frames", "1-3", "--face-size", "16", "--samples", "2")  # not cached before
    assert p.returncode == 0, p.stderr
    done = [line for line in p.stderr.splitlines() if "→" in line]
    assert len(done) == 3 and not any("cached map" in line for line in done), done


def test_placeholders_into_a_folder_that_does_not_exist_yet(scenes, tmp_path):
    # The folder is made, as without --placeholders (the claim needs it first).
    out = tmp_path / "new" / "deeper" / "f_####.png"
    p = starbow("render", scenes / "sky.blend", "--output", out, "--frames", "1-2",
                "--face-size", "16", "--samples", "1", "--placeholders")
    assert p.returncode == 0, p.stderr
    assert files_in(out.parent) == ["f_0001.png", "f_0002.png"]
    assert all(sb.output_complete(out.parent / n) for n in files_in(out.parent))
