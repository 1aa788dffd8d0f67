# SPDX-License-Identifier: GPL-3.0-or-later
"""Keep Blender's C-level console chatter ("Fra:1 Mem:...") off the user's terminal.

Only the command line and the farm's workers turn this on (:func:`enable`;
``STARBOW_VERBOSE=1`` keeps it off): inside the Blender UI the console belongs to Blender.
What Blender printed is kept and shown when something fails.  :func:`captured_output` is the
same redirection for code that needs to read what C code printed (the OSL compiler's errors).

Blender's stderr normally passes straight through.  Around one Blender call that may start
the GPU (a composite on the GPU compositor device, the 5.2/5.3 default; an Eevee render),
``quiet_blender(stderr=True)`` holds it until the call returns and passes it on without the
lines of Blender's headless OpenGL start-up (:data:`GL_PROBE_NOISE`), which look like errors
but are not: nothing else is dropped, and on failure all of it is shown.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile

_STATE = {"enabled": False, "depth": 0, "stderr_depth": 0}

#: The one line Blender's headless OpenGL start-up prints on stderr for each OpenGL version the
#: driver refuses: it asks EGL for an OpenGL 4.6 core context first, then 4.5, 4.4 and 4.3
#: (``GHOST_SystemHeadless::createOffscreenContext``), and prints this line for every refusal
#: before the next version works.  Mesa's llvmpipe in Debian 12 (Mesa 22.3) offers 4.5, so each
#: context Blender makes prints it once: three lines at the first GPU composite of a process.
GL_PROBE_NOISE = re.compile(
    r"EGL Error \(0x3009\): EGL_BAD_MATCH: Arguments are inconsistent \(for example, a valid "
    r"context requires buffers not supplied by a valid surface\)\.")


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


def without_gl_probe_noise(text):
    """``text`` without the lines of :data:`GL_PROBE_NOISE`.

    >>> without_gl_probe_noise("EGL Error (0x3009): EGL_BAD_MATCH: Arguments are inconsistent "
    ...     "(for example, a valid context requires buffers not supplied by a valid surface).\\n"
    ...     "Error: something else\\n")
    'Error: something else\\n'
    """
    return "".join(line for line in text.splitlines(keepends=True)
                   if not GL_PROBE_NOISE.fullmatch(line.rstrip("\r\n")))


@contextlib.contextmanager
def quiet_blender(*, stderr=False):
    """Hide Blender's stdout while active (when :func:`enable`d); show its tail on failure.

    Parameters
    ----------
    stderr : bool
        Also hold what is written to stderr until the block ends, then write it out without the
        lines of :data:`GL_PROBE_NOISE` (all of it when the block raises).  Only for a block
        that is one Blender call writing nothing of Starbow's (it would come late): the
        composite render, an Eevee render.
    """
    if not enabled():
        yield
        return
    hide_out = not _STATE["depth"]
    hold_err = stderr and not _STATE["stderr_depth"]
    _STATE["depth"] += 1
    _STATE["stderr_depth"] += int(stderr)
    printed = said = None
    failed = False
    try:
        with contextlib.ExitStack() as stack:
            if hide_out:
                printed = stack.enter_context(captured_output((1,)))
            if hold_err:
                said = stack.enter_context(captured_output((2,)))
            yield
    except BaseException:
        failed = True
        raise
    finally:
        _STATE["depth"] -= 1
        _STATE["stderr_depth"] -= int(stderr)
        if said is not None:
            text = said() if failed else without_gl_probe_noise(said())
            if text:
                sys.stderr.write(text)
                sys.stderr.flush()
        tail = printed()[-2000:].strip() if failed and printed is not None else ""
        if tail:
            sys.stderr.write("Blender said:\n" + tail + "\n")
