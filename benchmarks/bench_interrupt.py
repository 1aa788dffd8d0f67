# SPDX-License-Identifier: GPL-3.0-or-later
"""Time from Ctrl-C (SIGINT) or SIGTERM to the exit of ``starbow render``, the signal landing
inside a Cycles render (docs/command-line.md, "Interrupting a render").

The tiny test sky (``tests/helpers/make_scenes.py``) without adaptive sampling
(``tests/helpers/make_slow_scene.py``), 16-px cube faces at a million samples: one face takes
minutes, so a signal sent 1.5 s after the capture starts lands inside Cycles' render of the
first face.  For each try: the exit status, the
seconds from ``send_signal`` to the exit, and whether anything was left (frame files,
temporaries, placeholders, capture or Blender folders in the temp directory).

Run: ``.venv/bin/python benchmarks/bench_interrupt.py [--tries 5]`` (about 10 s a try).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = [sys.executable, "-m", "starbow.addon.app.cli"]
ARGS = ["--face-size", "16", "--capture", "full"]


def one_try(blend, work, signum):
    out, tmp = os.path.join(work, "out"), os.path.join(work, "tmp")
    os.makedirs(tmp)
    env = {**os.environ, "TMPDIR": tmp}
    proc = subprocess.Popen([*CLI, "render", blend, "--output", os.path.join(out, "f_####.png"),
                             "--frames", "1-2", "--samples", "1000000", "--placeholders",
                             *ARGS], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, env=env)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    while not any("frame 1: capture" in line for line in lines):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit("the render did not start:\n" + "".join(lines))
        time.sleep(0.05)
    time.sleep(1.5)
    sent = time.monotonic()
    proc.send_signal(signum)
    rc = proc.wait(timeout=60)
    took = time.monotonic() - sent
    reader.join(timeout=5)
    left = sorted(os.listdir(out)) + sorted(os.listdir(tmp))
    return rc, took, left


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tries", type=int, default=5, help="tries per signal")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="starbow-bench-interrupt-") as work:
        scenes = os.path.join(work, "scenes")
        subprocess.run([sys.executable, os.path.join(ROOT, "tests", "helpers", "make_scenes.py"),
                        scenes], check=True, capture_output=True)
        blend = os.path.join(work, "slow.blend")
        subprocess.run([sys.executable, os.path.join(ROOT, "tests", "helpers",
                                                     "make_slow_scene.py"),
                        os.path.join(scenes, "sky.blend"), blend], check=True,
                       capture_output=True)
        for signum in (signal.SIGINT, signal.SIGTERM):
            times, statuses, leftovers = [], set(), []
            for i in range(args.tries):
                rc, took, left = one_try(blend, os.path.join(work, f"{signum}-{i}"), signum)
                times.append(took)
                statuses.add(rc)
                leftovers += left
            print(f"{signal.Signals(signum).name}: exit {sorted(statuses)}, signal to exit "
                  f"median {statistics.median(times):.3f} s, max {max(times):.3f} s over "
                  f"{args.tries} tries; left behind: {leftovers or 'nothing'}", flush=True)


if __name__ == "__main__":
    main()
