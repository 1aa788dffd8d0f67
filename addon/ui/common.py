# SPDX-License-Identifier: GPL-3.0-or-later
"""What every Starbow operator shares: one-line error reports, the one-render-at-a-time
guard, the status-bar text and the timer of a modal operator.  (Progress is
:mod:`..blender.progress`; the camera's frame settings and baking the current frame are
:mod:`..blender.frame` and :mod:`..blender.pipeline`.)"""

from __future__ import annotations

import os
import traceback

from ..core.errors import StarbowError, first_line

#: The modal Starbow render that is running, if any (only one at a time; others wait for it).
_RUNNING = {"job": None}


def set_running(owner):
    """Record ``owner`` as the modal render that is running (None: none)."""
    _RUNNING["job"] = owner


def running():
    """The modal Starbow render that is running, or None."""
    return _RUNNING["job"]


def busy(cls):
    """True (and the poll message set on ``cls``) while a modal Starbow render is running."""
    if _RUNNING["job"] is None:
        return False
    cls.poll_message_set("A Starbow render is running (Esc cancels it)")
    return True


#: The first non-empty line of an exception's message.
one_line = first_line


def run_reporting(op, fn):
    """Run ``fn()``; a failure becomes one ``ERROR`` report and ``{'CANCELLED'}``, never a
    traceback (``STARBOW_DEBUG=1`` prints the traceback of unexpected errors on stderr)."""
    try:
        return fn()
    except StarbowError as e:
        op.report({"ERROR"}, one_line(e))
    except Exception as e:  # noqa: BLE001 - the user gets one line, the console the details
        if os.environ.get("STARBOW_DEBUG"):
            traceback.print_exc()
        op.report({"ERROR"}, f"Starbow internal error: {type(e).__name__}: {one_line(e)}")
    return {"CANCELLED"}


def set_status(context, text):
    """Show ``text`` in the status bar (None: Blender's own again), where there is one."""
    ws = getattr(context, "workspace", None)
    if ws is not None:
        try:
            ws.status_text_set(text)
        except (AttributeError, RuntimeError, TypeError):
            pass


def start_timer(op, context, period):
    """Run the modal operator ``op`` on a window timer of ``period`` seconds (``op._timer``)."""
    wm = context.window_manager
    op._timer = wm.event_timer_add(period, window=context.window)
    wm.modal_handler_add(op)


def stop_timer(op, context):
    """Remove ``op``'s timer, if it has one."""
    if op._timer is not None:
        context.window_manager.event_timer_remove(op._timer)
        op._timer = None
