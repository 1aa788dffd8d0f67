# SPDX-License-Identifier: GPL-3.0-or-later
"""Starbow's user-facing error type (pure; no bpy)."""


class StarbowError(Exception):
    """A problem with the user's input or environment, reported as one clear line.

    The command line prints ``starbow: error: <message>`` and exits with status 2; operators
    report it with ``self.report({'ERROR'}, message)``.
    """
