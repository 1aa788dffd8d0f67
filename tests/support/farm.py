"""A local Dask cluster: a scheduler and single-threaded worker processes on 127.0.0.1.

For ``tests/test_farm.py`` (frames rendered on a cluster match a local render; a worker killed
mid-frame costs nothing but time) and ``benchmarks/soak.py``; :func:`documented_commands` and
:func:`listening_sockets` for the test of the documented Dask commands (docs/farm.md).
"""

import contextlib
import json
import re
import shlex
import socket
import subprocess
import sys
import time

import distributed
import psutil


class Cluster:
    def __init__(self, address, client, workers, logs):
        self.address, self.client, self.workers, self.logs = address, client, workers, logs

    def log_tail(self):
        return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in self.logs)


@contextlib.contextmanager
def dask_cluster(folder, n_workers=2):
    """``dask scheduler`` + ``n_workers`` × ``dask worker --nthreads 1 --no-nanny``.

    No nanny, so that a killed worker stays dead and its frames must go to another one.
    """
    folder.mkdir(parents=True, exist_ok=True)
    sched_file = folder / "scheduler.json"
    procs, logs, client = [], [], None

    def spawn(name, *args):
        log = folder / f"{name}.log"
        logs.append(log)
        with open(log, "w") as f:
            p = subprocess.Popen([sys.executable, "-m", "dask", *args], cwd=folder,
                                 stdout=f, stderr=subprocess.STDOUT)
        procs.append(p)
        return p

    try:
        spawn("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(sched_file))
        deadline = time.monotonic() + 60
        while not sched_file.is_file() or not sched_file.read_text().strip():
            assert time.monotonic() < deadline, "the Dask scheduler did not start"
            assert procs[0].poll() is None, logs[0].read_text()
            time.sleep(0.1)
        time.sleep(0.1)  # the file is written in one go, but be sure it is complete
        address = json.loads(sched_file.read_text())["address"]
        workers = {}
        for i in range(n_workers):
            workers[f"w{i}"] = spawn(f"w{i}", "worker", address, "--name", f"w{i}",
                                     "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                     "--host", "127.0.0.1", "--local-directory", str(folder))
        client = distributed.Client(address, timeout=30, set_as_default=False)
        client.wait_for_workers(n_workers, timeout=60)
        yield Cluster(address, client, workers, logs)
    finally:
        if client is not None:
            client.close()
        # The workers first, then the scheduler (closing both at once races in Dask's
        # shutdown and can leave a worker hanging).
        for group in (procs[1:], procs[:1]):
            for p in group:
                if p.poll() is None:
                    p.terminate()
            for p in group:
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


def documented_commands(markdown, tag):
    """The commands of the ``sh`` block after ``<!-- farm-commands: TAG -->`` in ``markdown``
    (comments dropped), each split into words."""
    m = re.search(rf"<!-- farm-commands: {re.escape(tag)} -->\s*```sh\n(.*?)```", markdown,
                  re.S)
    assert m, f"no farm-commands block {tag!r}"
    lines = [line.split(" #")[0].strip() for line in m.group(1).splitlines()]
    return [shlex.split(line) for line in lines if line and not line.startswith("#")]


def free_port_range(n, tries=200):
    """A first port of ``n`` consecutive free TCP ports on 127.0.0.1."""
    for _ in range(tries):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            first = s.getsockname()[1]
        if first + n >= 65536:
            continue
        ok = True
        for port in range(first, first + n):
            with socket.socket() as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    ok = False
                    break
        if ok:
            return first
    raise AssertionError(f"no {n} consecutive free ports")


def listening_sockets(pids):
    """``(pid, ip, port)`` of every TCP socket listening in the processes ``pids`` and their
    children."""
    out = set()
    for pid in pids:
        try:
            procs = [psutil.Process(pid)]
            procs += procs[0].children(recursive=True)
        except psutil.NoSuchProcess:
            continue
        for proc in procs:
            try:
                for c in proc.net_connections(kind="tcp"):
                    if c.status == psutil.CONN_LISTEN:
                        out.add((proc.pid, c.laddr.ip, c.laddr.port))
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                pass
    return sorted(out)
