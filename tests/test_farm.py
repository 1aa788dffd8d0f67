"""``starbow render … --scheduler``: frames rendered on a Dask cluster (a scheduler and two
single-threaded worker processes on 127.0.0.1) are the frames a local render makes, a worker
killed mid-frame costs nothing but time, and failures are one clear line."""

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
Image = pytest.importorskip("PIL.Image")
psutil = pytest.importorskip("psutil")  # a dependency of distributed

from support import ROOT  # noqa: E402
from support.farm import (dask_cluster, documented_commands, free_port_range,  # noqa: E402
                          listening_sockets)
from support.run import python, starbow, starbow_bg  # noqa: E402

FRAMES = 6
RENDER = ["--frames", f"1-{FRAMES}", "--face-size", "16", "--samples", "1",
          "--velocity", "0", "0.5", "0", "--exposure", "-4"]


def copy_scene(scenes, name, folder):
    """A copy of a scene in its own folder, so that runs don't share the capture cache."""
    folder.mkdir(parents=True, exist_ok=True)
    return Path(shutil.copy(scenes / name, folder / name))


def pixels(path):
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


@pytest.fixture(scope="module")
def reference(farm_scenes, tmp_path_factory):
    """The frames rendered locally, without a scheduler."""
    d = tmp_path_factory.mktemp("farm_local")
    blend = copy_scene(farm_scenes, "anim.blend", d / "scene")
    p = starbow("render", blend, "--output", d / "out" / "f_####.png", *RENDER)
    assert p.returncode == 0, p.stderr
    frames = [pixels(d / "out" / f"f_{i:04d}.png") for i in range(1, FRAMES + 1)]
    assert max(np.abs(a - b).max() for a, b in zip(frames, frames[1:])) > 16, \
        "the test animation should change from frame to frame"
    return frames


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    with dask_cluster(tmp_path_factory.mktemp("farm_cluster")) as c:
        yield c


def assert_frames(out_dir, reference):
    for i, ref in enumerate(reference, start=1):
        f = out_dir / f"f_{i:04d}.png"
        assert f.is_file(), f"frame {i} missing"
        diff = np.abs(pixels(f) - ref).max()
        assert diff <= 1, f"frame {i} differs from the local render by {diff}/255"
    assert not list(out_dir.glob(".starbow-*")), "temporary files left behind"


def test_a_moving_object_renders_on_the_farm_as_at_home(farm_scenes, cluster, tmp_path):
    # the object's own velocity travels with the .blend: a worker's frame is the local one
    args = ["--frames", "1-2", "--face-size", "16", "--samples", "1", "--velocity", "0", "0.5",
            "0", "--exposure", "-4"]
    frames = {}
    for where, extra in (("local", []), ("farm", ["--scheduler", cluster.address])):
        blend = copy_scene(farm_scenes, "moving.blend", tmp_path / where / "scene")
        out = tmp_path / where / "out"
        p = starbow("render", blend, "--output", out / "f_####.png", *args, *extra)
        assert p.returncode == 0, p.stderr + (cluster.log_tail() if extra else "")
        frames[where] = [pixels(out / f"f_{i:04d}.png") for i in (1, 2)]
        assert not list(out.glob(".starbow-*")), "temporary files left behind"
    assert "2 frames sent to" in p.stderr
    for a, b in zip(frames["local"], frames["farm"]):
        assert np.abs(a - b).max() <= 1
    # and the box's own motion shows: the same frames at rest differ
    rest = tmp_path / "rest"
    blend = copy_scene(farm_scenes, "anim.blend", rest / "scene")
    p = starbow("render", blend, "--output", rest / "out" / "f_####.png", *args)
    assert p.returncode == 0, p.stderr
    assert np.abs(pixels(rest / "out" / "f_0001.png") - frames["local"][0]).max() > 16


def workers_of(stderr):
    """{frame: worker address} from the progress lines ("… (0.3 s on tcp://…)")."""
    out = {}
    for line in stderr.splitlines():
        if "] frame " in line and " on tcp://" in line:
            frame = int(line.split("] frame ")[1].split(":")[0])
            out[frame] = "tcp://" + line.split(" on tcp://")[1].split(")")[0].split(",")[0]
    return out


def test_frames_match_the_local_render(farm_scenes, reference, cluster, tmp_path):
    blend = copy_scene(farm_scenes, "anim.blend", tmp_path / "scene")
    t0 = time.perf_counter()
    p = starbow("render", blend, "--output", tmp_path / "out" / "f_####.png", *RENDER,
                "--scheduler", cluster.address)
    elapsed = time.perf_counter() - t0
    assert p.returncode == 0, p.stderr + cluster.log_tail()
    assert f"{FRAMES} frames sent to {cluster.address} (2 workers)" in p.stderr
    # one plan, decided on a worker before the frames: the box moves, a map per frame
    assert "plan: full capture per frame, 16-px faces (as asked: --face-size 16; the scene " \
           "is animated: a map per frame)" in p.stderr
    assert f"[{FRAMES}/{FRAMES}]" in p.stderr
    assert "β = (0.0000, 0.5000, 0.0000)" in p.stderr
    assert_frames(tmp_path / "out", reference)
    used = workers_of(p.stderr)
    assert sorted(used) == list(range(1, FRAMES + 1)), p.stderr
    assert len(set(used.values())) == 2, f"both workers should have rendered frames: {used}"
    print(f"farm render of {FRAMES} frames: {elapsed:.1f} s")


def test_a_shared_map_is_captured_once_before_the_frames(farm_scenes, cluster, tmp_path):
    """Nothing moves in sky.blend: the plan's one map is captured by the planning task, and
    every frame, on either worker, reads it from the cache next to the .blend."""
    blend = copy_scene(farm_scenes, "sky.blend", tmp_path / "scene")
    p = starbow("render", blend, "--output", tmp_path / "out" / "f_####.png", "--frames",
                "1-3", "--face-size", "16", "--samples", "1", "--scheduler", cluster.address)
    assert p.returncode == 0, p.stderr + cluster.log_tail()
    assert "plan: one full map, 16-px faces, for every frame" in p.stderr
    done = [ln for ln in p.stderr.splitlines() if "] frame " in ln and " on " in ln]
    assert len(done) == 3 and all("cached map" in ln for ln in done), done
    assert len(list((tmp_path / "scene" / "starbow_cache").rglob("frame_*.exr"))) == 1


def test_worker_killed_mid_frame(farm_scenes, reference, tmp_path):
    blend = copy_scene(farm_scenes, "anim.blend", tmp_path / "scene")
    out = tmp_path / "out"
    with dask_cluster(tmp_path / "cluster") as c:
        names = {a: w["name"] for a, w in c.client.scheduler_info(n_workers=-1)["workers"].items()}
        t0 = time.perf_counter()
        p = starbow_bg("render", blend, "--output", out / "f_####.png", *RENDER,
                       "--scheduler", c.address)
        victim = None
        try:
            while victim is None:  # the first worker seen *executing* a frame task
                # (the render finishing before any task was seen running fails here; a hung
                # one ends at the test run's own limit: no timing is asserted)
                assert p.poll() is None, p.communicate()[1]
                for addr, tasks in c.client.call_stack().items():
                    keys = [str(k) for k in tasks if str(k).startswith("starbow-frame-")]
                    if keys:
                        victim = addr, keys
                        break
                else:
                    time.sleep(0.02)
            doomed = c.workers[names[victim[0]]]
            blender = psutil.Process(doomed.pid).children()  # its Blender process
            assert blender, "the worker renders in a Blender child process"
            doomed.kill()  # SIGKILL, mid-frame
            t_kill = time.perf_counter() - t0
            _, stderr = p.communicate(timeout=180)
        finally:
            if p.poll() is None:
                p.kill()
                p.communicate()
        elapsed = time.perf_counter() - t0
        assert p.returncode == 0, stderr + c.log_tail()
        killed_frame = int(victim[1][0].split("-")[2])
        used = workers_of(stderr)
        assert sorted(used) == list(range(1, FRAMES + 1)), stderr
        assert used[killed_frame] != victim[0], (victim, used)  # retried on the survivor
        assert f"[{FRAMES}/{FRAMES}]" in stderr
        assert "Remove worker" in (tmp_path / "cluster" / "scheduler.log").read_text()
        _, alive = psutil.wait_procs(blender, timeout=10)
        assert not alive, "the killed worker's Blender should stop by itself"
        # bpy lives in the main thread of the Blender child, so a worker exits cleanly (bpy
        # used from a worker thread segfaults the process at exit).
        survivor = next(p for p in c.workers.values() if p is not doomed)
        survivor.terminate()
        assert survivor.wait(timeout=30) == 0, c.log_tail()
    assert_frames(out, reference)
    print(f"killed {victim[0]} while it rendered frame {killed_frame} at {t_kill:.1f} s; "
          f"all {FRAMES} frames done at {elapsed:.1f} s")


#: Scenes whose error the .blend and the arguments alone decide, made from sky.blend:
#: (script run on it, extra arguments, what the one error line says).
DECIDED_ONCE = {
    "no camera": ("bpy.data.objects.remove(bpy.context.scene.camera)", [], "no camera"),
    "Eevee, direct method": ("bpy.context.scene.render.engine = 'BLENDER_EEVEE'",
                             ["--method", "direct"], "needs Cycles, not the scene's render "
                                                     "engine 'BLENDER_EEVEE'"),
    "a newer .blend": ("pass", [], "was saved by Blender 9.99, newer than this Blender"),
}
MAKE = '''
import sys, bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
exec(sys.argv[3])
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[2], compress=False)
'''


@pytest.mark.parametrize("case", sorted(DECIDED_ONCE))
def test_scene_errors_are_decided_once_before_submitting(farm_scenes, cluster, tmp_path, case):
    """The shot is checked and planned on a worker before its frames are sent (farm.plan_task):
    a scene error is one line, and no frame is sent."""
    code, extra, said = DECIDED_ONCE[case]
    blend = tmp_path / "scene" / "bad.blend"
    blend.parent.mkdir()
    python("-c", MAKE, farm_scenes / "sky.blend", blend, code)
    if case == "a newer .blend":  # the header's version, as Blender 9.99 would write it
        data = bytearray(blend.read_bytes())
        assert data[:9] == b"BLENDER17" and data[12:13] == b"v"
        data[13:17] = b"0999"
        blend.write_bytes(bytes(data))
    p = starbow("render", blend, "--output", tmp_path / "out" / "f_####.png",
                "--frames", "1-3", "--face-size", "16", *extra, "--scheduler", cluster.address)
    assert p.returncode == 2, p.stderr
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, lines  # once, not once per frame; no frame was sent
    assert lines[0].startswith("starbow: error: ") and said in lines[0], lines
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def test_unreachable_scheduler(farm_scenes, tmp_path):
    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p = starbow("render", farm_scenes / "anim.blend", "--output",
                tmp_path / "out" / "f_####.png",
                "--frames", "1-2", "--scheduler", f"tcp://127.0.0.1:{port}",
                env={"STARBOW_SCHEDULER_TIMEOUT": "2"})
    assert p.returncode == 2, p.stderr
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith(
        f"starbow: error: cannot reach the Dask scheduler at tcp://127.0.0.1:{port}"), lines
    assert not (tmp_path / "out").exists()
    p = starbow("render", farm_scenes / "anim.blend", "--output", tmp_path / "out" / "f.png",
                "--scheduler", "no-port-here")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "cannot reach the Dask scheduler at no-port-here" in p.stderr


def loopback_version(cmds, scene, out):
    """The documented commands with the farm's addresses on 127.0.0.1, each documented port
    replaced by a free one (a range by a free range), the render made tiny; and the ports."""
    ports = {}  # documented "N" or "A:B" -> the free one(s)

    def free(text):
        if text not in ports:
            a, _, b = text.partition(":")
            n = int(b) - int(a) + 1 if b else 1
            first = free_port_range(n)
            ports[text] = f"{first}:{first + n - 1}" if b else str(first)
        return ports[text]

    done = []
    for words in cmds:
        new = []
        for i, w in enumerate(words):
            w = w.replace("10.0.0.5", "127.0.0.1").replace("10.0.0.21", "127.0.0.1")
            prev = words[i - 1] if i else ""
            if prev in ("--port", "--worker-port", "--nanny-port"):
                w = free(w)
            elif ":" in w and w.rsplit(":", 1)[1].isdigit() and w.rsplit(":", 1)[1] != "0":
                host, port = w.rsplit(":", 1)
                w = f"{host}:{free(port)}"
            new.append(w)
        done.append(new)
    sched, worker, render = done
    render = [str(scene) if w == "SCENE.blend" else w for w in render]
    i = render.index("--output")
    render[i + 1] = str(out / "frame_####.png")
    render[render.index("--frames") + 1] = "1-2"
    render += ["--face-size", "16", "--samples", "1"]
    expected = set()
    for text in ports.values():
        a, _, b = text.partition(":")
        expected.update(range(int(a), int(b or a) + 1))
    return sched, worker, render, expected


@pytest.mark.parametrize("block", ["loopback", "farm"])
def test_the_documented_dask_commands_listen_on_the_given_address_only(farm_scenes, tmp_path,
                                                                        block):
    cmds = documented_commands((Path(ROOT) / "docs" / "farm.md").read_text(), block)
    assert [c[:2] for c in cmds] == [["dask", "scheduler"], ["dask", "worker"],
                                     ["starbow", "render"]], cmds
    sched, worker, render, expected = loopback_version(
        cmds, copy_scene(farm_scenes, "anim.blend", tmp_path / "scene"), tmp_path / "out")
    address = sched_address = f"tcp://127.0.0.1:{sched[sched.index('--port') + 1]}"
    assert worker[2] == sched_address and render[-5] == address, (worker, render)
    n_workers = int(worker[worker.index("--nworkers") + 1])
    procs = []
    try:
        for name, words in (("scheduler", sched), ("worker", worker)):
            with open(tmp_path / f"{name}.log", "w") as log:
                procs.append(subprocess.Popen([sys.executable, "-m", *words], cwd=tmp_path,
                                              stdout=log, stderr=subprocess.STDOUT))
            if name == "scheduler":
                deadline = time.monotonic() + 60
                while True:
                    with socket.socket() as s:
                        if s.connect_ex(("127.0.0.1", int(address.rsplit(":", 1)[1]))) == 0:
                            break
                    assert procs[0].poll() is None and time.monotonic() < deadline, \
                        (tmp_path / "scheduler.log").read_text()
                    time.sleep(0.2)
        import distributed

        with distributed.Client(address, timeout=30, set_as_default=False) as client:
            client.wait_for_workers(n_workers, timeout=120)
        socks = listening_sockets([p.pid for p in procs])
        assert socks and all(ip == "127.0.0.1" for _, ip, _ in socks), socks  # no 0.0.0.0, ::
        assert expected <= {port for _, _, port in socks}, (expected, socks)
        p = starbow(*render[1:])
        assert p.returncode == 0, p.stderr + (tmp_path / "worker.log").read_text()[-2000:]
        assert sorted(os.listdir(tmp_path / "out")) == ["frame_0001.png", "frame_0002.png"]
    finally:
        for proc in reversed(procs):  # the workers first, then the scheduler
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
