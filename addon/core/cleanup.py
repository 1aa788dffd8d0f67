# SPDX-License-Identifier: GPL-3.0-or-later
"""What this process has on disk that is not finished yet, to remove if it is stopped (pure).

Starbow writes every file under a temporary name and renames it when complete
(:func:`.files.atomic_write`), claims frames with placeholders (:class:`.frame_files.Claim`) and
renders captures into a temporary folder (:class:`..blender.capture.CaptureSession`).  Each of
them is :func:`track`\\ ed here while it exists.  A process that is stopped mid-render (the
command line on SIGINT / SIGTERM: docs/command-line.md, "Interrupting a render") calls
:func:`remove_all` and exits at once: every frame already renamed is complete and kept, and
nothing unfinished is left behind.

:func:`committing` wraps the step that makes a temporary final (the rename): after
:func:`remove_all` has begun, no temporary becomes a file, so nothing is written after the
process has decided to stop.

Examples
--------
>>> token = track("/tmp/half-written.png")
>>> "/tmp/half-written.png" in tracked()
True
>>> untrack(token); "/tmp/half-written.png" in tracked()
False
"""

from __future__ import annotations

import contextlib
import itertools
import os
import shutil
import tempfile
import threading

__all__ = ["track", "untrack", "tracked", "temporary_folder", "committing", "remove_all",
           "stopping"]

_LOCK = threading.RLock()
_TRACKED = {}  # token -> path (a file or folder) or a callable
_COUNTER = itertools.count(1)
_STATE = {"stopping": False}


def track(what):
    """Remember ``what`` until :func:`untrack`: a path (a file, or a folder removed with all it
    holds) or a callable (``what()`` undoes something, e.g. a placeholder).  Returns a
    token."""
    with _LOCK:
        token = next(_COUNTER)
        _TRACKED[token] = what
        return token


def untrack(token):
    """Forget a :func:`track`\\ ed item (it is finished or removed); None is ignored."""
    if token is None:
        return
    with _LOCK:
        _TRACKED.pop(token, None)


@contextlib.contextmanager
def temporary_folder(prefix="starbow_"):
    """:class:`tempfile.TemporaryDirectory`, tracked while it exists: yields its path."""
    with tempfile.TemporaryDirectory(prefix=prefix) as folder:
        token = track(folder)
        try:
            yield folder
        finally:
            untrack(token)


def tracked():
    """What is tracked now, oldest first (paths and callables)."""
    with _LOCK:
        return [what for _, what in sorted(_TRACKED.items())]


@contextlib.contextmanager
def committing():
    """Hold while a temporary becomes final (renamed): :func:`remove_all` waits for it to end,
    and once :func:`remove_all` has begun, a thread entering here waits for the process to
    exit."""
    with _LOCK:
        yield


def stopping():
    """True once :func:`remove_all` has run (the process is about to exit)."""
    return _STATE["stopping"]


def remove_all():
    """Remove every tracked file and folder and undo every tracked callable; returns a line
    per thing removed (its path, or the callable's description).

    Holds the lock for good: afterwards nothing passes :func:`committing` in another thread,
    so the caller should exit.  Errors are ignored (the process is going).
    """
    _LOCK.acquire()  # never released: see the docstring
    _STATE["stopping"] = True
    done = []
    for token, what in sorted(_TRACKED.items(), reverse=True):  # newest first
        try:
            if callable(what):
                said = what()
                if said:
                    done.append(str(said))
            elif os.path.isdir(what) and not os.path.islink(what):
                shutil.rmtree(what, ignore_errors=True)
                done.append(what)
            elif os.path.lexists(what):
                os.remove(what)
                done.append(what)
        except Exception:  # noqa: BLE001 - best effort while exiting
            pass
        _TRACKED.pop(token, None)
    return done
