# SPDX-License-Identifier: GPL-3.0-or-later
"""``starbow render … --scheduler ADDRESS``: an animation rendered on a Dask cluster.

One Dask task per frame.  The command line (the *client*) never imports bpy: it checks the
arguments, connects to an existing scheduler, submits the frames and prints a progress line
per finished frame.  Each *worker* renders through its own Blender: one child process per
worker process (:class:`_Blender`), started on the first frame and kept while the worker lives,
which imports bpy once, keeps the .blend open between frames while the file is unchanged and
calls :func:`..blender.pipeline.render_frame` with the client's
:class:`~..core.settings.FrameSettings` (the same the local ``starbow render`` would use, checked
on the client before any frame is sent) and the shot's plan (decided once, by a first task,
:func:`plan_task`, which also captures a map that all the frames share); that writes each
frame atomically (temporary name, then rename).  Frames are deterministic and independent, so a frame rendered twice is the same
file: tasks are submitted ``pure=False`` (a fresh key per run) but are idempotent.

Why a child process: Dask runs tasks in threads, its event loop owns the main thread, and
bpy wants the main thread.  bpy imported in a worker thread renders, but the process then
segfaults at exit (Blender's exit handler runs in the main thread); bpy imported in the main
thread and called from another crashes mid-render.  In the child, bpy lives in the main thread,
a crash of Blender costs a retry of one frame rather than the worker and the frames queued on
it, and the worker exits cleanly.

Workers
    ``dask worker tcp://HOST:8786 --nthreads 1 [--preload starbow.addon.app.farm]``, run in an
    environment where Starbow (and so bpy) is installed, with the .blend and the output folder
    at the same paths as on the client (shared storage).  One frame at a time per worker (a
    per-process lock around its Blender): a worker with ``--nthreads 4`` only queues frames
    behind the one being rendered, so the client warns about it.  ``--preload
    starbow.addon.app.farm`` starts the Blender process (and imports bpy) before the first frame.
    Dask's memory limits watch the worker process, not its Blender child.

Failures
    * What the .blend and the settings alone decide (a .blend of a newer Blender, no camera, an
      engine that cannot render the method, an unwritable map cache) is checked once, on one
      worker, before any frame is sent (:func:`plan_task`): one error line, exit 2.
    * A :class:`StarbowError` of a frame on a worker is deterministic: it comes back as a
      result value, is not retried, and is reported with its frames.
    * Anything else, a crash of the Blender child included, is retried (``retries=RETRIES``
      times, on whichever worker the scheduler picks) before the frame counts as failed.
    * A worker that dies (killed, out of memory, lost machine) is not an exception: the
      scheduler reschedules every task it held on the remaining workers, and its Blender child
      stops within a second (it watches its parent).  ``retries`` does not apply there; the
      scheduler's ``distributed.scheduler.allowed-failures`` (default 3) does: a frame that
      was *assigned* to ``allowed-failures + 1`` workers when they died (Dask counts the frames
      queued on a worker as well as the running one) fails with ``KilledWorker``.  Set it on
      the scheduler (``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=10 dask scheduler``), not
      on the client.
    * Ctrl-C or SIGTERM (exit 130 / 143) cancels the frames not yet started; the ones being
      rendered finish on their workers and, like the finished ones, are complete files.
      A worker killed mid-write may leave a ``.starbow-tmp-PID@HOST-*.png`` temporary in the
      output folder; the next run removes it (its process is gone, or it is older than
      :data:`~..core.frame_files.STALE_AFTER`), and it never counts as a frame.
    * ``--skip-existing`` (and ``--placeholders``) leave out the frames whose files are
      complete before submitting, so a re-run after a failure renders only what is missing.

``STARBOW_SCHEDULER_TIMEOUT`` (seconds, default 10): how long to try to reach the scheduler.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import threading
import time
import uuid

from ..core import cleanup
from ..core.errors import StarbowError, first_line, os_reason
from ..core.frame_files import clean_stale_temporaries, output_complete
from ..core.progress import ProgressLine
from ..core.settings import frame_list, frame_path
from .session import check_scene, open_blend, start_bpy

#: Re-runs of a frame whose task raised something other than a StarbowError.
RETRIES = 3
TIMEOUT_ENV = "STARBOW_SCHEDULER_TIMEOUT"
DEFAULT_TIMEOUT = 10.0

# ---------------------------------------------------------------- the Blender child

_LOADED = {"key": None}  # (path, mtime_ns, size) of the .blend open in this (child) process


def _file_id(path):
    st = os.stat(path)
    return st.st_mtime_ns, st.st_size


def _open_cached(blend, expected):
    """The scene of ``blend``, opened once per process and reused while the file is unchanged."""
    try:
        mtime_ns, size = _file_id(blend)
    except OSError as e:
        raise StarbowError(f"this worker cannot read {blend} ({os_reason(e)}): workers need "
                           "the .blend at the same path as the client") from None
    # The client's view of the file: a worker seeing another file (a stale copy, no shared
    # storage, the .blend saved again since submitting) must not render it.  Whole seconds,
    # since file systems keep mtimes at different precisions.
    if expected is not None and (size, mtime_ns // 10**9) != (expected[1], expected[0] // 10**9):
        raise StarbowError(f"the .blend this worker sees at {blend} is not the one submitted "
                           "(size or modification time differs)")
    key = (blend, mtime_ns, size)
    if _LOADED["key"] == key:
        import bpy  # started by open_blend for this key

        return bpy.context.scene, True
    _LOADED["key"] = None
    scene = open_blend(blend)
    _LOADED["key"] = key
    return scene, False


def _plan_here(blend, frames, settings, expected):
    """Check and plan the shot in this process: what the .blend and the settings alone decide
    (:func:`.session.check_scene`, and the file's Blender version), the shot's plan
    (:func:`..blender.shot.plan_shot`), and the map its frames share, captured into the cache
    next to the .blend so that every worker reads it; StarbowErrors come back as values."""
    try:
        try:
            scene, _ = _open_cached(blend, expected)
            # The Blender glue imports bpy (started by _open_cached): only the worker's Blender
            # child does.
            from ..blender import pipeline, shot
        except ImportError as e:
            raise StarbowError(f"this worker cannot import bpy: {e}") from None
        plan = shot.plan_shot(scene, [scene.frame_current if f is None else int(f)
                                      for f in frames], settings)
        check_scene(scene, settings, method=plan.method)
        pipeline.prepare_shot(scene, plan, settings)
    except StarbowError as e:
        _LOADED["key"] = None
        return {"ok": False, "error": str(e)}
    except BaseException:
        _LOADED["key"] = None
        raise
    return {"ok": True, "plan": plan}


def _render_here(blend, frame, output, settings, expected, plan=None):
    """Render one frame in this process (following the shot's ``plan``); StarbowErrors come
    back as values."""
    t0 = time.perf_counter()
    try:
        try:
            scene, reused = _open_cached(blend, expected)
            # The Blender glue imports bpy (started by _open_cached): only the worker's Blender
            # child does.
            from ..blender import pipeline
        except ImportError as e:
            raise StarbowError(f"this worker cannot import bpy: {e}") from None
        f = scene.frame_current if frame is None else int(frame)
        path = frame_path(output, f)
        res = pipeline.render_frame(scene, f, path, settings, plan=plan)
    except StarbowError as e:
        _LOADED["key"] = None  # open the file afresh for the next frame
        return {"ok": False, "frame": frame, "error": str(e)}
    except BaseException:
        _LOADED["key"] = None  # and let Dask retry the frame
        raise
    return {"ok": True, "frame": f, "output": path, "beta": tuple(res.beta),
            "gamma": float(res.gamma), "warnings": list(res.warnings),
            "cache_hit": bool(res.cache_hit), "reused_file": reused,
            "seconds": time.perf_counter() - t0}




def _watch_parent(parent):
    """Stop this Blender when its worker is gone (killed: no one wants the frame any more),
    removing what its frame in progress left unfinished (its temporary, placeholder and claim:
    :func:`..core.cleanup.remove_all`, as a signal does)."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:
            cleanup.remove_all()  # nothing is renamed into place after this
            os._exit(3)


def _child_main():
    """The Blender child of a worker: requests (pickles) on stdin, replies on the original
    stdout; everything printed, Blender's chatter included, goes to the worker's stderr."""
    import signal
    import traceback

    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    requests = sys.stdin.buffer
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the worker, which closes us
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    if "--warm" in sys.argv:
        try:
            start_bpy()
        except Exception:
            pass  # reported with the first frame
    while True:
        try:
            request = pickle.load(requests)
        except EOFError:
            return 0
        kind, args = request
        try:
            reply = ("ok", _REQUESTS[kind](*args))
        except BaseException as e:
            tb = traceback.format_exc(limit=-3)
            reply = ("error", f"{type(e).__name__}: {e}\n{tb}")
        try:
            pickle.dump(reply, replies, protocol=pickle.HIGHEST_PROTOCOL)
            replies.flush()
        except (BrokenPipeError, OSError):
            return 0


#: What a worker's Blender child does: a frame, or the check before the first frame.
_REQUESTS = {"render": _render_here, "plan": _plan_here}


class _Blender:
    """A worker's Blender child process (started on demand, restarted after a crash)."""

    def __init__(self):
        self.proc = None
        self.lock = threading.Lock()  # one frame at a time per worker process

    def start(self, warm=False):
        if self.proc is not None and self.proc.poll() is None:
            return
        code = f"import sys; from {__name__} import _child_main; sys.exit(_child_main())"
        self.proc = subprocess.Popen([sys.executable, "-c", code, *(["--warm"] if warm else [])],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)

    def call(self, kind, *args):
        request = (kind, args)
        with self.lock:
            self.start()
            proc = self.proc
            try:
                pickle.dump(request, proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
                proc.stdin.flush()
                status, payload = pickle.load(proc.stdout)
            except (EOFError, OSError, pickle.UnpicklingError):
                try:
                    rc = proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    rc = proc.wait()
                self.proc = None
                raise RuntimeError(f"the Blender process of this worker died (exit status "
                                   f"{rc}) while rendering") from None
        if status != "ok":
            raise RuntimeError(payload)
        return payload


_BLENDER = _Blender()


def render_task(blend, frame, output, settings, expected=None, plan=None):
    """The Dask task of one frame (runs in a worker's task thread), following the shot's
    ``plan`` (:func:`plan_task`).

    Returns a dict: ``ok``, ``frame``, and ``error`` or the frame's ``output``, ``beta``,
    ``gamma``, ``warnings``, ``seconds``; ``worker`` is the worker's address.
    """
    result = _BLENDER.call("render", blend, frame, output, settings, expected, plan)
    try:
        from distributed import get_worker

        result["worker"] = get_worker().address
    except (ImportError, ValueError):
        result["worker"] = f"pid {os.getpid()}"
    return result


def plan_task(blend, frames, settings, expected=None):
    """The Dask task run once before any frame is sent: the errors that the .blend and the
    settings alone decide (a newer .blend, no camera, an engine that cannot render the method,
    an unwritable map cache), the shot's plan (:func:`..blender.shot.plan_shot`), and the map
    its frames share, captured into the cache next to the .blend.  Returns ``{'ok': True,
    'plan': ShotPlan}`` or ``{'ok': False, 'error': …}``."""
    return _BLENDER.call("plan", blend, frames, settings, expected)


def dask_setup(worker):
    """``dask worker … --preload starbow.addon.app.farm``: start Blender before the first
    frame."""
    if worker.state.nthreads > 1:
        sys.stderr.write(f"starbow: warning: this worker has {worker.state.nthreads} threads "
                         "but renders one frame at a time; start it with --nthreads 1\n")
    with _BLENDER.lock:
        _BLENDER.start(warm=True)


# ---------------------------------------------------------------- client side


def _connect(distributed, address):
    try:
        timeout = float(os.environ.get(TIMEOUT_ENV, DEFAULT_TIMEOUT))
    except ValueError:
        raise StarbowError(f"{TIMEOUT_ENV} must be a number of seconds") from None
    import logging

    # distributed logs each failed connection attempt; the one line below says it all.
    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        # A malformed address or unknown host first: a Client that fails on one is left half
        # made, and its clean-up at exit prints a traceback.
        from distributed.comm import resolve_address

        resolve_address(address)
        return distributed.Client(address, timeout=timeout, set_as_default=False)
    except Exception as e:  # OSError, TimeoutError, ValueError (bad address), …
        reason = first_line(e)
        raise StarbowError(f"cannot reach the Dask scheduler at {address}: {reason}") from None
    finally:
        log.setLevel(level)


def _ranges(frames):
    """[1, 2, 3, 5] → '1-3, 5'."""
    out, frames = [], sorted(f for f in frames if f is not None)
    for f in frames:
        if out and out[-1][1] == f - 1:
            out[-1][1] = f
        else:
            out.append([f, f])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in out) or "current"


def _one_line(exc):
    if type(exc).__name__ == "KilledWorker":
        n = getattr(exc, "allowed_failures", None)
        if n is None:
            return "the workers holding it died (see their logs)"
        return (f"{n + 1} worker{'s' * (n > 0)} died while holding it (the scheduler's "
                f"distributed.scheduler.allowed-failures is {n}; see the workers' logs)")
    text = str(exc).strip()
    line = text.splitlines()[-1] if text else ""
    msg = f"{type(exc).__name__}: {line}" if line else type(exc).__name__
    if isinstance(exc, ImportError) and "starbow" in text:
        msg += " (workers need Starbow installed in their environment)"
    return msg


def _check_workers(client, address):
    try:
        info = client.scheduler_info(n_workers=-1)  # all of them (newer Dask lists 5 by default)
    except TypeError:
        info = client.scheduler_info()
    workers = info.get("workers", {})
    if not workers:
        sys.stderr.write(f"starbow: no Dask workers at {address} yet; the frames wait for "
                         "one (start: dask worker ADDRESS --nthreads 1)\n")
    for addr, w in workers.items():
        n = int(w.get("nthreads", 1))
        if n > 1:
            sys.stderr.write(f"starbow: warning: worker {addr} has {n} threads but renders one "
                             "frame at a time (one Blender per worker); start workers with "
                             "--nthreads 1\n")
    return len(workers)


def _plan_once(client, blend, frames, settings, expected, token):
    """Run :func:`plan_task` on one worker and return its plan, or raise its error, once,
    before the frames go out (instead of the same error coming back from every frame)."""
    task = client.submit(plan_task, blend, frames, settings, expected,
                         key=f"starbow-plan-{token}", pure=False, retries=RETRIES)
    try:
        r = task.result()
    except KeyboardInterrupt:
        client.cancel([task])
        raise
    except Exception as e:  # retries used up, or KilledWorker
        raise StarbowError(f"the workers could not open the scene: {_one_line(e)}") from None
    finally:
        task.release()
    if not r["ok"]:
        raise StarbowError(r["error"])
    return r["plan"]


def render_distributed(args, settings, blend, output):
    """Render the frames of ``args`` on the Dask scheduler ``args.scheduler``; returns 0.

    Raises
    ------
    StarbowError
        The scheduler cannot be reached, or frames failed (listed, with the reason).
    """
    try:
        import distributed
    except ImportError:
        raise StarbowError("--scheduler needs Dask: pip install 'dask[distributed]'") from None
    # None: the scene's current frame, read on the worker.
    frames = frame_list(getattr(args, "frames", None), getattr(args, "frame", None), None)
    for folder in sorted({os.path.dirname(frame_path(output, f or 0)) for f in frames}):
        for t in clean_stale_temporaries(folder):
            sys.stderr.write(f"starbow: removed the abandoned temporary {t}\n")
    if getattr(args, "skip_existing", False) or getattr(args, "placeholders", False):
        # The scheduler hands each frame to one worker: placeholders are not needed between
        # them, only complete frames are kept.
        kept = [f for f in frames if f is not None and output_complete(frame_path(output, f))]
        if kept:
            sys.stderr.write(f"starbow: frames {_ranges(kept)} skipped: complete files exist\n")
        frames = [f for f in frames if f not in kept]
        if not frames:
            return 0
    expected = _file_id(blend)
    client = _connect(distributed, args.scheduler)
    try:
        n_workers = _check_workers(client, args.scheduler)
        token = uuid.uuid4().hex[:8]
        # One plan for the shot, decided on a worker (the client has no Blender) before any
        # frame is sent; a map the frames share is captured there once.
        plan = _plan_once(client, blend, frames, settings, expected, token)
        sys.stderr.write(f"starbow: {plan.describe()}\n")
        for w in plan.warnings:
            sys.stderr.write(f"starbow: warning: {w}\n")
        futures = {}
        for i, f in enumerate(frames):
            fut = client.submit(render_task, blend, f, output, settings, expected, plan,
                                key=f"starbow-frame-{'current' if f is None else f}-{token}",
                                pure=False, retries=RETRIES, priority=len(frames) - i)
            futures[fut.key] = (f, fut)
        sys.stderr.write(f"starbow: {len(frames)} frame{'s' * (len(frames) != 1)} sent to "
                         f"{args.scheduler} ({n_workers} worker{'s' * (n_workers != 1)})\n")
        sys.stderr.flush()
        prog = ProgressLine(len(frames))
        failed = {}
        pending = set(futures)
        try:
            for fut in distributed.as_completed([fut for _, fut in futures.values()],
                                                 loop=client.loop):
                f = futures[fut.key][0]
                pending.discard(fut.key)
                try:
                    r = fut.result()
                except Exception as e:  # retries used up, or KilledWorker
                    r = {"ok": False, "frame": f, "error": _one_line(e)}
                finally:
                    fut.release()
                label = "current frame" if r["frame"] is None else f"frame {r['frame']}"
                if not r["ok"]:
                    failed[f] = r["error"]
                    prog.step_done(f"{label}: failed: {r['error']}")
                    continue
                for w in r.get("warnings", ()):
                    sys.stderr.write(f"starbow: warning: {w}\n")
                prog.step_done(f"{label}: β = ({', '.join(f'{b:.4f}' for b in r['beta'])}), "
                               f"γ = {r['gamma']:.4f} → {r['output']} ({r['seconds']:.1f} s on "
                               f"{r['worker']}{', cached map' if r['cache_hit'] else ''})")
        except KeyboardInterrupt:
            client.cancel([futures[k][1] for k in pending])
            raise
    finally:
        try:
            client.close(timeout=5)
        except Exception:
            pass
    if failed:
        by_reason = {}
        for f, reason in failed.items():
            by_reason.setdefault(reason, []).append(f)
        detail = "; ".join(f"frame{'s' * (len(fs) > 1)} {_ranges(fs)}: {reason}"
                           for reason, fs in by_reason.items())
        raise StarbowError(f"{len(failed)} of {len(frames)} frames failed: {detail}")
    return 0
