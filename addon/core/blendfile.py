# SPDX-License-Identifier: GPL-3.0-or-later
"""A .blend file read without Blender: its header and the Blender version that wrote it (pure;
no bpy).

:func:`check_blend` checks a user-given path before bpy is started (a one-line
:class:`.errors.StarbowError`); :func:`read_blend_header` and :func:`blend_file_version` tell
which Blender saved a file, so that :mod:`..app.session` can refuse one saved by a newer
Blender than the running one.
"""

from __future__ import annotations

import os
import re

from .errors import StarbowError, os_reason


def blend_file_version(head):
    """``(major, minor)`` of the Blender that wrote a .blend, from its first bytes, else None.

    The header is ``BLENDER`` + pointer size + endianness + version: ``-v402`` (before 5.0:
    three digits, 4.02) or ``17-01v0500`` (5.0 on: four digits, 5.00).

    Examples
    --------
    >>> blend_file_version(b"BLENDER17-01v0503REND")
    (5, 3)
    >>> blend_file_version(b"BLENDER-v402REND")
    (4, 2)
    """
    m = re.match(rb"BLENDER(?:[_-][vV](\d{3})|\d\d-\d\d[vV](\d{4}))", head)
    if not m:
        return None
    digits = (m.group(1) or m.group(2)).decode()
    number = int(digits)
    return number // 100, number % 100


def read_blend_header(path, size=32):
    """The first ``size`` bytes of a .blend's content (zstd- or gzip-compressed files are
    decompressed as far as that; None when the compression cannot be read here)."""
    with open(path, "rb") as f:
        head = f.read(size)
        if head.startswith(b"\x28\xb5\x2f\xfd"):
            try:
                import zstandard  # lazily: only compressed files need it (bpy requires it)
            except ImportError:
                return None
            f.seek(0)
            return zstandard.ZstdDecompressor().stream_reader(f).read(size)
        if head.startswith(b"\x1f\x8b"):
            import gzip  # lazily: only old compressed files need it

            f.seek(0)
            return gzip.GzipFile(fileobj=f).read(size)
    return head


def check_blend(path):
    """An absolute path to a readable .blend file, or a StarbowError."""
    if not os.path.exists(path):
        raise StarbowError(f"no such .blend file: {path}")
    if not os.path.isfile(path):
        raise StarbowError(f"not a file: {path}")
    try:
        with open(path, "rb") as f:
            head = f.read(12)
    except OSError as e:
        raise StarbowError(f"cannot read {path} ({os_reason(e)})") from None
    # .blend files start with "BLENDER" (uncompressed) or are gzip / zstd compressed.
    if not (head.startswith(b"BLENDER") or head.startswith(b"\x1f\x8b")
            or head.startswith(b"\x28\xb5\x2f\xfd")):
        raise StarbowError(f"not a .blend file: {path}")
    return os.path.abspath(path)
