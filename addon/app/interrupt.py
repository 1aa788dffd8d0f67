# SPDX-License-Identifier: GPL-3.0-or-later
"""Ctrl-C (SIGINT) and SIGTERM (what farm managers send) stop a ``starbow render`` / ``bake``
at once, even inside a Cycles or Eevee render (docs/command-line.md, "Interrupting a render").

Python runs a signal handler only between two bytecodes of the main thread, and a render is one
long call into Blender: the ``KeyboardInterrupt`` of the default handler surfaced inside
Cycles' Python engine, which printed it and rendered on, so a render ran to its last frame and
exited 0.  Here the signal is also written to a socket (:func:`signal.set_wakeup_fd`, done by
Python's C-level handler at once); a thread waiting on it wakes while Blender renders
(Cycles and Eevee release the interpreter lock while they work) and stops the process:

1. :func:`..core.cleanup.remove_all` removes what is unfinished — the frame or map being written
   under its temporary name, the frame's placeholder and claim, the capture's temporary folder,
   Blender's session folder — and from then on no temporary is renamed into place;
2. one line says so on the terminal (the stderr Starbow started with, even while a Blender
   call holds fd 2);
3. the process exits at once (:func:`os._exit`) with 130 for SIGINT and 143 for SIGTERM
   (128 + the signal number, the shell's convention).

Every frame renamed before is complete and kept (frames are written atomically); nothing is
written after the exit, since the process and Blender's render threads are gone.  Measured
from the signal to the exit: well under a second inside a Cycles render
(``tests/test_interrupt.py``).

The Dask client (``--scheduler``) renders nothing itself: there :func:`install_client` makes
SIGTERM raise :class:`Interrupted` like Ctrl-C's ``KeyboardInterrupt``, and the client cancels
the frames not yet started (:mod:`.farm`).
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import threading

from ..core import cleanup

__all__ = ["install", "install_client", "Interrupted", "exit_status"]

#: The signals that stop a render.
SIGNALS = (signal.SIGINT, signal.SIGTERM)
_STATE = {"stderr": None, "installed": False}


class Interrupted(KeyboardInterrupt):
    """A stop asked for by a signal other than Ctrl-C (SIGTERM); ``signum`` says which."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def exit_status(signum):
    """The exit status of a process stopped by ``signum``: 128 + its number (130, 143).

    >>> exit_status(signal.SIGINT), exit_status(signal.SIGTERM)
    (130, 143)
    """
    return 128 + int(signum)


def _say(text):
    fd = _STATE["stderr"]
    try:
        if os.isatty(fd):
            text = "\r\x1b[K" + text  # over a progress line being rewritten in place
        os.write(fd, text.encode("utf-8", "replace"))
    except OSError:
        pass


def _stop(signum):
    """Remove what is unfinished, say so, and exit with :func:`exit_status` (never returns)."""
    cleanup.remove_all()  # holds its lock from here on: nothing is renamed into place any more
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    name = signal.Signals(signum).name
    _say(f"starbow: interrupted ({name}): the frames already written are kept; the one in "
         "progress is dropped\n")
    os._exit(exit_status(signum))


def _handler(signum, frame):  # the main thread, between two bytecodes
    _stop(signum)


def _watch(sock):
    while True:
        try:
            data = sock.recv(64)
        except InterruptedError:
            continue
        except OSError:
            return
        if not data:
            return
        for signum in data:
            if signum in SIGNALS:
                _stop(signum)


def install():
    """Stop this process at once on SIGINT and SIGTERM, from anywhere (module docstring).

    Called by ``starbow render`` and ``bake`` (in the main thread) once the .blend is open
    (before, while bpy starts, Ctrl-C is Python's ``KeyboardInterrupt``, exit 130, and nothing
    of Starbow's is on disk yet); idempotent.
    """
    if _STATE["installed"]:
        return
    _STATE["installed"] = True
    _STATE["stderr"] = os.dup(2)
    # A socket pair rather than a pipe: set_wakeup_fd takes only sockets on Windows.
    reader, writer = socket.socketpair()
    writer.setblocking(False)
    _STATE["sockets"] = (reader, writer)  # kept open for the life of the process
    signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    for s in SIGNALS:
        signal.signal(s, _handler)
    threading.Thread(target=_watch, args=(reader,), name="starbow-interrupt",
                     daemon=True).start()


def _raise(signum, frame):
    raise Interrupted(signum)


def install_client():
    """SIGTERM raises :class:`Interrupted` (Ctrl-C raises ``KeyboardInterrupt`` as usual): for
    the Dask client, which renders nothing and stops by cancelling its frames."""
    signal.signal(signal.SIGTERM, _raise)
