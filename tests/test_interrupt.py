"""Ctrl-C and SIGTERM stop ``starbow render`` inside a long Cycles render: at once, exit 130 /
143, one line, the finished frames kept, no temporary (frame, placeholder, claim, capture
folder, Blender's session folder) left, nothing written after the exit."""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from support import HELPERS
from support.run import CLI, python

#: The sky scene without adaptive sampling (tests/helpers/make_slow_scene.py): at a million
#: samples one 18-px cube face takes minutes, so a signal sent a moment after the capture
#: starts lands inside Cycles' render.
ARGS = ["--face-size", "16", "--capture", "full"]
#: A hang guard, not a timing: the uninterrupted render of frame 2 takes minutes.
EXIT_WITHIN = 20.0


@pytest.fixture(scope="module")
def slow_scene(scenes, tmp_path_factory):
    d = tmp_path_factory.mktemp("slow")
    python(os.path.join(HELPERS, "make_slow_scene.py"), scenes / "sky.blend", d / "slow.blend")
    return d / "slow.blend"


class Lines:
    """The stderr of a process, read line by line in a thread."""

    def __init__(self, stream):
        self.lines, self.stream = [], stream
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        for line in self.stream:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, text, proc, timeout=120):
        deadline = time.monotonic() + timeout
        while not any(text in line for line in self.lines):
            assert proc.poll() is None, "\n".join(self.lines)
            assert time.monotonic() < deadline, "\n".join(self.lines)
            time.sleep(0.05)


def listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_inside_a_cycles_render_stops_it_at_once(slow_scene, tmp_path, signum, status):
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    # Frame 1 finished first (one sample); then frames 1-3 with placeholders, frame 1 kept.
    first = subprocess.run([*CLI, "render", slow_scene, "--output", out / "f_####.png",
                            "--frames", "1-1", "--samples", "1", *ARGS],
                           capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 0, first.stderr
    frame1 = (out / "f_0001.png").read_bytes()
    proc = subprocess.Popen([*CLI, "render", slow_scene, "--output", out / "f_####.png",
                             "--frames", "1-3", "--samples", "1000000", "--placeholders", *ARGS],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    try:
        err = Lines(proc.stderr)
        err.wait_for("frame 2: capture", proc)
        time.sleep(1.5)  # the capture's set-up is done: Cycles renders the first face
        assert not any("cube faces" in line for line in err.lines), err.lines  # inside it
        assert (out / "f_0002.png").is_file()  # frame 2's placeholder, as expected mid-render
        assert any(p.name.startswith("starbow_capture_") for p in tmp.iterdir())
        sent = time.monotonic()
        proc.send_signal(signum)
        rc = proc.wait(timeout=EXIT_WITHIN)
        took = time.monotonic() - sent
        err.thread.join(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    print(f"{signal.Signals(signum).name}: exit {rc} {took:.3f} s after the signal")
    assert rc == status, err.lines
    name = signal.Signals(signum).name
    assert err.lines[-1] == (f"starbow: interrupted ({name}): the frames already written are "
                             "kept; the one in progress is dropped"), err.lines
    assert not any("Traceback" in line or "KeyboardInterrupt" in line for line in err.lines)
    # Frame 1 kept as it was; frame 2's placeholder and claim, and every temporary, gone.
    assert listing(out) == ["f_0001.png"]
    assert (out / "f_0001.png").read_bytes() == frame1
    assert listing(tmp) == []  # no starbow_capture_* folder, no Blender session folder
    time.sleep(2.0)  # and nothing appears after the exit
    assert listing(out) == ["f_0001.png"] and listing(tmp) == []


def test_the_capture_folders_of_killed_renders_are_cleaned(scenes, tmp_path):
    from starbow.addon.core.frame_files import capture_folder_prefix

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    ours = capture_folder_prefix()  # this process's: alive
    host = ours.split("@", 1)[1].rstrip("-")
    dead = tmp / f"starbow_capture_{gone}@{host}-x_1"  # a killed render's (its face file too)
    dead.mkdir()
    (dead / "face.exr").write_bytes(b"partial")
    alive = tmp / f"{ours}abc"
    alive.mkdir()
    other = tmp / "starbow_capture_1@another.host-abc"  # another machine's: too young to know
    other.mkdir()
    old = tmp / "starbow_capture_k2j4_x9a"  # an earlier version's, untouched for two days
    old.mkdir()
    os.utime(old, (time.time() - 2 * 86400,) * 2)
    env = {**os.environ, "TMPDIR": str(tmp)}
    p = subprocess.run([*CLI, "render", scenes / "sky.blend", "--output", tmp_path / "o.png",
                        "--samples", "1", *ARGS], capture_output=True, text=True, env=env,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert not dead.exists() and not old.exists()
    assert alive.is_dir() and other.is_dir()
    assert sorted(x.name for x in tmp.iterdir()) == sorted([alive.name, other.name])
