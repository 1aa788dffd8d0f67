"""The Flamenco job type (tools/flamenco/starbow-render.js): its compileJob run under Node with a
stub of Flamenco's ``author`` API, on sample jobs; the commands it produces are checked."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from starbow.addon.app import cli

JOB_TYPE = Path(__file__).resolve().parents[1] / "tools" / "flamenco" / "starbow-render.js"

# Flamenco's job compiler gives the script `author` and `print`; the stub records what it makes.
HARNESS = r"""
const fs = require("fs");
const vm = require("vm");
const made = [];
const author = {
  Task(name, type) {
    const t = {name, type, commands: [], addCommand(c) { this.commands.push(c); }};
    return t;
  },
  Command(type, params) { return {type, params}; },
};
const job = {settings: JSON.parse(process.argv[3]),
             addTask(t) { made.push({name: t.name, type: t.type, commands: t.commands}); }};
const ctx = vm.createContext({author, print: () => {}, console});
vm.runInContext(fs.readFileSync(process.argv[2], "utf8") +
                "\n;globalThis.JOB_TYPE = JOB_TYPE; globalThis.compileJob = compileJob;", ctx);
try {
  ctx.compileJob(job);
  process.stdout.write(JSON.stringify({ok: true, tasks: made,
                                       keys: ctx.JOB_TYPE.settings.map((s) => s.key)}));
} catch (e) {
  process.stdout.write(JSON.stringify({ok: false, error: String(e)}));
}
"""

needs_node = pytest.mark.skipif(shutil.which("node") is None, reason="needs Node.js")


def compile_job(tmp_path, **settings):
    harness = tmp_path / "harness.js"
    harness.write_text(HARNESS)
    base = {"frames": "1-50", "chunk_size": 24, "render_output_root": "/farm/out/shot1/",
            "blendfile": "/farm/shot1.blend"}
    p = subprocess.run(["node", str(harness), str(JOB_TYPE), json.dumps({**base, **settings})],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


@needs_node
def test_chunks_and_commands(tmp_path):
    r = compile_job(tmp_path)
    assert r["ok"], r
    assert {"frames", "chunk_size", "render_output_root", "blendfile"} <= set(r["keys"])
    tasks = r["tasks"]
    assert [t["name"] for t in tasks] == ["render-1-24", "render-25-48", "render-49-50"]
    for t, (a, b) in zip(tasks, [(1, 24), (25, 48), (49, 50)]):
        (cmd,) = t["commands"]
        assert cmd["type"] == "exec" and cmd["params"]["exe"] == "starbow"
        args = cmd["params"]["args"]
        assert args == ["render", "/farm/shot1.blend", "--frames", f"{a}-{b}", "--output",
                        "/farm/out/shot1/frame_####.png", "--skip-existing"]
        # What the workers will run is a valid `starbow render` command line.
        ns = cli.build_parser().parse_args(args)
        assert ns.frames == (a, b) and ns.skip_existing and ns.output.endswith("_####.png")


@needs_node
def test_every_frame_once(tmp_path):
    r = compile_job(tmp_path, frames="-3-10, 20-22,30", chunk_size=5, output_name="f_####.exr",
                    extra_args=" --samples 16  --engine cycles", starbow_exe="/opt/sb/starbow")
    assert r["ok"], r
    frames = []
    for t in r["tasks"]:
        params = t["commands"][0]["params"]
        assert params["exe"] == "/opt/sb/starbow"
        args = params["args"]
        assert args[-4:] == ["--samples", "16", "--engine", "cycles"]
        a, b = cli.parse_frames(args[args.index("--frames") + 1])
        assert b - a < 5
        frames += range(a, b + 1)
    assert frames == [*range(-3, 11), 20, 21, 22, 30]


@needs_node
@pytest.mark.parametrize("settings, message", [
    ({"frames": "10-1"}, "ends before it starts"),
    ({"frames": "all"}, "must look like"),
    ({"output_name": "frame.png"}, "####"),
    ({"output_name": "frame_####.jpg"}, ".png or .exr"),
])
def test_bad_jobs_are_refused(tmp_path, settings, message):
    r = compile_job(tmp_path, **settings)
    assert not r["ok"] and message in r["error"], r
