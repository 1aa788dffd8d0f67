# SPDX-License-Identifier: GPL-3.0-or-later
"""The progress of a Starbow job run from Blender: the window manager's progress cursor in the
interface, Starbow's progress line on stderr in background mode and in the ``bpy`` module
(:class:`..core.progress.ProgressLine`)."""

from __future__ import annotations

import bpy

from ..core.progress import ProgressLine

__all__ = ["Progress", "in_ui"]


def in_ui(context):
    """Whether the operator runs in Blender's interface (not background mode / the bpy module)."""
    return not bpy.app.background and context.window is not None


class Progress:
    """Progress of ``total`` steps: the progress cursor in the UI, a stderr line otherwise.

    Callable as the pipeline's ``progress(fraction, message)`` for the step under way.
    """

    def __init__(self, context, total):
        self.wm = context.window_manager
        self.total = max(1, int(total))
        self.done = 0
        self.ui = in_ui(context)
        self.line = None if self.ui else ProgressLine(self.total)
        if self.ui:
            self.wm.progress_begin(0, self.total)

    def __call__(self, fraction, message):
        if self.ui:
            self.wm.progress_update(self.done + max(0.0, min(1.0, float(fraction))))
        else:
            self.line(fraction, message)

    def step_done(self, message):
        self.done += 1
        if self.ui:
            self.wm.progress_update(self.done)
        else:
            self.line.step_done(message)

    def end(self):
        if self.ui:
            self.wm.progress_end()
            self.ui = False
