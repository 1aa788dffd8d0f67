"""Smoke test of the speed/accuracy benchmark: ``benchmarks/speed_accuracy.py --quick``.

Runs the harness in a subprocess (its own Blender session) and checks that the JSON has every
expected key with finite numbers and that the three PNG charts were written.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("colour")
pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[1]
RUN_KEYS = ("scene", "method", "variant", "beta", "status")
OK_KEYS = ("time_frame", "timings", "peak_rss_mb", "de_mean", "de_p99", "rel_median", "rel_mean",
           "rel_p99", "finite", "black_fraction")
STAGES = ("lut", "composite", "write", "total")


def _finite(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@pytest.mark.usefixtures("blender")
def test_quick_benchmark(tmp_path):
    out = tmp_path / "sa.json"
    charts = tmp_path / "charts"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "speed_accuracy.py"), "--quick", "--quiet",
         "--json", str(out), "--charts", str(charts)],
        cwd=ROOT, capture_output=True, text=True, timeout=900)  # a hang guard, not a timing
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    for key in ("schema", "config", "machine", "reference", "runs", "wall_time", "charts"):
        assert key in data, key
    assert data["reference"]["runs"], "no reference frame was rendered"
    for ref in data["reference"]["runs"]:
        assert ref["finite"] and _finite(ref["time_render"])
    runs = data["runs"]
    ok = [r for r in runs if r["status"] == "ok"]
    methods = {r["method"] for r in ok}
    assert {"full", "direct", "lut", "interp"} <= methods, methods
    assert {r["interpolation"] for r in ok if r["method"] == "interp"} == {
        "Bilinear", "Bicubic", "Anisotropic"}
    assert len({r["beta"] for r in ok}) >= 2  # the error-against-β sweep
    for r in runs:
        for k in RUN_KEYS:
            assert k in r, (k, r)
        # Every method the quick run asks for exists: "unavailable" (a StarbowError from the
        # pipeline) is a failure here, not a pass.
        assert r["status"] == "ok", r
    for r in ok:
        for k in OK_KEYS:
            assert k in r, (k, r["variant"])
        for k in ("time_frame", "peak_rss_mb", "de_mean", "de_p99", "rel_median", "rel_mean",
                  "rel_p99"):
            assert _finite(r[k]) and r[k] >= 0, (k, r[k], r["variant"])
        for k in STAGES:
            assert _finite(r["timings"][k]), (k, r["variant"])
        if r["method"] != "direct":
            assert _finite(r["timings"]["capture"])
        assert r["finite"], r["variant"]
    for name in ("pareto", "beta", "split"):
        png = Path(data["charts"][name])
        assert png.is_file() and png.stat().st_size > 1000, png
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
