# SPDX-License-Identifier: GPL-3.0-or-later
"""Keep Blender's C-level console chatter ("Fra:1 Mem:...") off the user's terminal.

Only the command line and the farm's workers turn this on (:func:`enable`;
``STARBOW_VERBOSE=1`` keeps it off): inside the Blender UI the console belongs to Blender.
What Blender printed is kept and shown when something fails.  :func:`captured_output` is the
same redirection for code that needs to read what C code printed (the OSL compiler's errors).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile

_STATE = {"enabled": False, "depth": 0}


def enable(on=True):
    """Turn the quiet mode of :func:`quiet_blender` on (the command line and workers)."""
    _STATE["enabled"] = bool(on)


def enabled():
    return _STATE["enabled"] and not os.environ.get("STARBOW_VERBOSE")


@contextlib.contextmanager
def captured_output(fds=(1,)):
    """Send what is written to the file descriptors ``fds`` to a temporary file while active.

    Yields a callable that returns the text captured so far (complete after the block).
    """
    sys.stdout.flush()
    sys.stderr.flush()
    log = tempfile.TemporaryFile(mode="w+b")
    saved = [os.dup(fd) for fd in fds]
    text = []
    for fd in fds:
        os.dup2(log.fileno(), fd)
    try:
        yield lambda: "".join(text)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, old in zip(fds, saved):
            os.dup2(old, fd)
            os.close(old)
        log.seek(0)
        text.append(log.read().decode("utf-8", "replace"))
        log.close()


@contextlib.contextmanager
def quiet_blender():
    """Hide Blender's stdout while active (when :func:`enable`d); show its tail on failure."""
    if not enabled() or _STATE["depth"]:
        _STATE["depth"] += 1
        try:
            yield
        finally:
            _STATE["depth"] -= 1
        return
    _STATE["depth"] += 1
    printed = None
    try:
        with captured_output((1,)) as printed:
            yield
    except BaseException:
        tail = printed()[-2000:].strip() if printed is not None else ""
        if tail:
            sys.stderr.write("Blender said:\n" + tail + "\n")
        raise
    finally:
        _STATE["depth"] -= 1
