# SPDX-License-Identifier: GPL-3.0-or-later
"""Soak: memory over a long animation in one process, and the Dask path losing a worker.

1. One process (``starbow python``-style: bpy started once, the .blend opened once) renders
   ``--frames`` frames (default 100) of a camera flying through the tiny test sky (32×24 px,
   16-px faces, 1 sample; every frame captured, since the camera moves); RSS (now and peak) is
   printed at frames 10, 50 and the last.  Flat memory: the peak at the last frame within a few
   MiB of that at frame 10.
2. The same frames through ``--scheduler``: a ``dask scheduler`` and two ``dask worker
   --nthreads 1 --no-nanny``; one worker is killed (SIGKILL) once a quarter of the frames are
   done.  Checked: every frame file exists and is complete, the client reported each frame once,
   no ``.starbow-*`` temporary is left.

Run: ``.venv/bin/python benchmarks/soak.py [--frames 100] [--no-dask]`` (a few minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

MOVE = r'''
import sys
from starbow.addon.app.session import start_bpy
bpy = start_bpy()  # the add-on registered: cam.starbow
n = int(sys.argv[2])
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
scene = bpy.context.scene
cam = scene.camera
scene.frame_start, scene.frame_end = 1, n
for f, x in ((1, -8.0), (n, 8.0)):
    cam.location.x = x
    cam.keyframe_insert("location", index=0, frame=f)
cam.starbow.velocity = (0.0, 0.5, 0.0)
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[3])
'''


def rss_mib():
    with open("/proc/self/status") as f:
        now = int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1)) / 1024
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    return now, peak


def one_process(blend, out, n):
    """Part 1, run in a child: returns {frame: (rss, peak)} in MiB."""
    from starbow.addon.app.session import open_blend
    from starbow.addon.core.settings import FrameSettings

    scene = open_blend(blend)
    from starbow.addon.blender import pipeline  # Blender glue: bpy, started by open_blend

    settings = FrameSettings(face_size=16, samples=1, capture="full")
    marks, t0 = {}, time.perf_counter()
    for f in range(1, n + 1):
        pipeline.render_frame(scene, f, os.path.join(out, f"soak_{f:04d}.png"), settings)
        if f in (1, 10, 50, n):
            marks[f] = rss_mib() + (time.perf_counter() - t0,)
    return marks


def dask_part(blend, folder, n):
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from support.farm import dask_cluster  # the test suite's two-worker local cluster

    out = os.path.join(folder, "dask")
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "10"}
    cfg = os.path.join(folder, "cluster")
    from pathlib import Path

    with dask_cluster(Path(cfg)) as c:
        names = {a: w["name"] for a, w in c.client.scheduler_info(n_workers=-1)["workers"].items()}
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "starbow.addon.app.cli", "render", blend,
                              "--frames", f"1-{n}", "--output",
                              os.path.join(out, "d_####.png"), "--face-size", "16",
                              "--samples", "1", "--scheduler", c.address],
                             stderr=subprocess.PIPE, text=True, env=env)
        lines, killed = [], None
        for line in p.stderr:
            lines.append(line)
            done = sum("→" in x for x in lines)
            if killed is None and done >= n // 4:
                m = re.search(r"on (tcp://[\d.:]+)", line)
                if m:
                    killed = names[m.group(1)]
                    c.workers[killed].send_signal(signal.SIGKILL)
        rc = p.wait()
        wall = time.perf_counter() - t0
    reported = [int(m.group(1)) for x in lines if "→" in x
                for m in [re.search(r"frame (-?\d+):", x)] if m]
    from starbow.addon.core.frame_files import output_complete

    files = sorted(os.listdir(out))
    return {
        "exit": rc, "killed": killed, "seconds": wall,
        "frames_reported_once": sorted(reported) == list(range(1, n + 1)),
        "files_complete": files == [f"d_{f:04d}.png" for f in range(1, n + 1)]
        and all(output_complete(os.path.join(out, x)) for x in files),
        "temporaries_left": [x for x in files if x.startswith(".starbow-")],
        "tail": "" if rc == 0 else "".join(lines[-5:]),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--child", nargs=2, metavar=("BLEND", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(one_process(*args.child, args.frames)))
        return 0
    with tempfile.TemporaryDirectory(prefix="starbow-soak-") as d:
        subprocess.run([sys.executable, os.path.join(ROOT, "tests/helpers/make_scenes.py"), d],
                       check=True, capture_output=True)
        blend = os.path.join(d, "fly.blend")
        subprocess.run([sys.executable, "-c", MOVE, os.path.join(d, "sky.blend"),
                        str(args.frames), blend], check=True, capture_output=True)
        p = subprocess.run([sys.executable, __file__, "--frames", str(args.frames), "--child",
                            blend, os.path.join(d, "one")], capture_output=True, text=True)
        if p.returncode:
            sys.exit(p.stderr[-3000:])
        marks = json.loads(p.stdout.strip().splitlines()[-1])
        print(f"one process, {args.frames} frames of a moving camera (32×24 px, 16-px faces):")
        for f, (now, peak, t) in sorted(marks.items(), key=lambda kv: int(kv[0])):
            print(f"  frame {int(f):4d}: RSS {now:7.1f} MiB, peak {peak:7.1f} MiB ({t:.1f} s)")
        first = marks["10"][1]
        last = marks[str(args.frames)][1]
        print(f"  peak growth frame 10 → {args.frames}: {last - first:+.1f} MiB")
        if not args.no_dask:
            r = dask_part(blend, d, args.frames)
            print(f"Dask, 2 workers, {r['killed']} killed after a quarter of the frames: exit "
                  f"{r['exit']}, {r['seconds']:.1f} s; every frame reported once: "
                  f"{r['frames_reported_once']}; every file complete: {r['files_complete']}; "
                  f"temporaries left: {r['temporaries_left'] or 'none'}")
            if r["tail"]:
                print(r["tail"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
