# SPDX-License-Identifier: GPL-3.0-or-later
"""Keep Blender's C-level console chatter ("Fra:1 Mem:...") off the user's terminal.

Only used by the command line and workers (``STARBOW_VERBOSE=1`` turns it off): inside the
Blender UI the console belongs to Blender.  What Blender printed is kept and shown when
something fails.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile

_DEPTH = [0]
ENABLED = [False]


@contextlib.contextmanager
def quiet_blender():
    """Redirect file descriptor 1 (Blender's stdout) to a temporary log while active."""
    if not ENABLED[0] or os.environ.get("STARBOW_VERBOSE") or _DEPTH[0]:
        _DEPTH[0] += 1
        try:
            yield
        finally:
            _DEPTH[0] -= 1
        return
    sys.stdout.flush()
    saved = os.dup(1)
    log = tempfile.TemporaryFile(mode="w+b")
    os.dup2(log.fileno(), 1)
    _DEPTH[0] += 1
    ok = False
    try:
        yield
        ok = True
    finally:
        _DEPTH[0] -= 1
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        if not ok:
            log.seek(0)
            tail = log.read()[-2000:].decode("utf-8", "replace").strip()
            if tail:
                sys.stderr.write("Blender said:\n" + tail + "\n")
        log.close()
