# SPDX-License-Identifier: GPL-3.0-or-later
"""A one-line progress report for the command line (pure; no bpy)."""

from __future__ import annotations

import sys
import time


class ProgressLine:
    """Prints ``starbow: [2/10] frame 12: capture 3/6 faces  (4.1 s)`` on stderr.

    On a terminal the line is rewritten in place; in logs (CI, farms) each update is its own
    line, at most one per ``min_interval`` seconds unless the message changes step.
    """

    def __init__(self, total=1, stream=None, min_interval=0.5):
        self.total = max(1, int(total))
        self.done = 0
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()
        self.min_interval = min_interval
        self._last = 0.0
        self._last_msg = None

    def update(self, fraction, message):
        now = time.perf_counter()
        if not self.tty and message == self._last_msg and now - self._last < self.min_interval:
            return
        self._last, self._last_msg = now, message
        line = f"starbow: [{self.done + 1}/{self.total}] {message}  ({now - self.t0:.1f} s)"
        if self.tty:
            self.stream.write("\r\x1b[K" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def __call__(self, fraction, message):
        self.update(fraction, message)

    def note(self, message):
        """A line of its own that counts no step (``starbow: plan: …``)."""
        self.stream.write(("\r\x1b[K" if self.tty else "") + f"starbow: {message}\n")
        self.stream.flush()

    def step_done(self, message):
        self.done += 1
        line = f"starbow: [{self.done}/{self.total}] {message}"
        self.stream.write(("\r\x1b[K" if self.tty else "") + line + "\n")
        self.stream.flush()
