"""The farm's claims (docs/farm.md) at unit level: a Blender crash inside a worker is retried, the
scheduler's allowed-failures is reported, a .blend changed since submitting is refused."""

import os
import subprocess
import sys

import pytest

from starbow.addon.app import farm
from starbow.addon.core.errors import StarbowError


def test_a_changed_blend_is_refused_before_it_is_opened(tmp_path):
    blend = tmp_path / "shot.blend"
    blend.write_bytes(b"BLENDER17-01v0500" + b"\0" * 64)
    st = os.stat(blend)
    submitted = (st.st_mtime_ns - 5 * 10**9, st.st_size)  # saved again 5 s after submitting
    with pytest.raises(StarbowError, match="not the one submitted"):
        farm._open_cached(str(blend), submitted)
    with pytest.raises(StarbowError, match="not the one submitted"):
        farm._open_cached(str(blend), (st.st_mtime_ns, st.st_size + 1))
    with pytest.raises(StarbowError, match="cannot read"):
        farm._open_cached(str(tmp_path / "gone.blend"), submitted)


def test_a_crashed_blender_child_is_an_error_and_the_next_call_starts_a_new_one(monkeypatch):
    starts = []

    def start(self, warm=False):
        if self.proc is not None and self.proc.poll() is None:
            return
        starts.append(1)
        self.proc = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit(3)"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)

    monkeypatch.setattr(farm._Blender, "start", start)
    child = farm._Blender()
    for n in (1, 2):
        with pytest.raises(RuntimeError, match=r"died \(exit status 3\)"):
            child.call("x.blend", 1, "o.png", None, None)
        assert child.proc is None and len(starts) == n  # a fresh child for the retry


def test_dask_retries_a_task_that_raised_up_to_retries_times(tmp_path):
    distributed = pytest.importorskip("distributed")
    counter = tmp_path / "calls"

    def flaky(path, fails):
        n = int(open(path).read()) if os.path.exists(path) else 0
        open(path, "w").write(str(n + 1))
        if n < fails:
            raise RuntimeError("the Blender process of this worker died")
        return n + 1

    with distributed.Client(processes=False, n_workers=1, threads_per_worker=1,
                            dashboard_address=None) as client:
        ok = client.submit(flaky, str(counter), farm.RETRIES, retries=farm.RETRIES, pure=False)
        assert ok.result(timeout=60) == farm.RETRIES + 1  # failed RETRIES times, then rendered
        counter.unlink()
        bad = client.submit(flaky, str(counter), farm.RETRIES + 1, retries=farm.RETRIES,
                            pure=False)
        with pytest.raises(RuntimeError):
            bad.result(timeout=60)
    assert farm.RETRIES == 3  # docs/farm.md's figure


def test_killed_workers_are_reported_with_the_allowed_failures():
    class KilledWorker(Exception):
        allowed_failures = 3

    line = farm._one_line(KilledWorker("starbow-frame-7"))
    assert "4 workers died while holding it" in line
    assert "allowed-failures is 3" in line
    KilledWorker.allowed_failures = None
    assert "died" in farm._one_line(KilledWorker())
    assert farm._one_line(RuntimeError("a\nlast line")) == "RuntimeError: last line"
