# SPDX-License-Identifier: GPL-3.0-or-later
"""Starbow's user-facing error type and message helpers (pure; no bpy)."""


class StarbowError(Exception):
    """A problem with the user's input or environment, reported as one clear line.

    The command line prints ``starbow: error: <message>`` and exits with status 2; operators
    report it with ``self.report({'ERROR'}, message)``.
    """


def first_line(error):
    """The first non-empty line of an exception's (or a text's) message, stripped.

    Examples
    --------
    >>> first_line(RuntimeError("\\n  Error: cannot read file\\nmore detail"))
    'Error: cannot read file'
    >>> first_line(KeyError())
    'KeyError'
    """
    for line in str(error).splitlines():
        if line.strip():
            return line.strip()
    return type(error).__name__ if isinstance(error, BaseException) else ""


def os_reason(error):
    """The reason of an OSError as Starbow's messages give it, in parentheses after what failed:
    its ``strerror`` (``'Permission denied'``), never the ``[Errno 13] …: 'path'`` form.

    Examples
    --------
    >>> os_reason(PermissionError(13, "Permission denied", "/x"))
    'Permission denied'
    >>> os_reason(OSError("disk on fire"))
    'disk on fire'
    """
    return getattr(error, "strerror", None) or first_line(error)
