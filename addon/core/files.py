# SPDX-License-Identifier: GPL-3.0-or-later
"""Starbow's files: atomic writes and the names of radiance-map files (pure; no bpy).

Every file Starbow writes (frames, radiance maps, the cache's copies, the demo's sheets) goes
through :func:`atomic_write`: it is written under a temporary name in its own folder and renamed
over the target when complete, so a reader never sees a half-written file and a failed or
interrupted write leaves the target as it was and no temporary behind (a process stopped by a
signal removes it too: :mod:`.cleanup`).  Temporaries are named
``.starbow-tmp-PID@HOST-XXXXXXXX<ext>`` (:func:`.frame_files.temp_prefix`), so that a later run,
on this machine or another one sharing the folder, can tell an abandoned one from one being
written (:func:`.frame_files.clean_stale_temporaries`).

Radiance-map files are named by :func:`map_file_name`: what made them, the scene, the frame and
a content key, ``compositor_Scene_00012_<key>.exr``.

Examples
--------
>>> import os, tempfile
>>> d = tempfile.mkdtemp()
>>> path = os.path.join(d, "notes.txt")
>>> atomic_write(path, lambda tmp: open(tmp, "w").write("complete"))
8
>>> open(path).read(), os.listdir(d)
('complete', ['notes.txt'])
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets

from . import cleanup
from .frame_files import temp_prefix

__all__ = ["atomic_write", "safe_name", "map_file_name", "map_file_prefix"]


def atomic_write(path, write, *, fsync=False):
    """Write ``path`` atomically: ``write(tmp)`` fills a temporary file in ``path``'s folder,
    which is renamed onto ``path`` once ``write`` has returned.

    The temporary (``.starbow-tmp-PID@HOST-XXXXXXXX`` and ``path``'s extension, so writers that
    choose the format by the extension see the right one) exists, empty, when ``write`` is
    called, with the permissions of any new file (``0o666`` less the umask); it keeps them
    whatever ``write`` does to it.  On any failure or interruption (``BaseException``) the
    temporary is removed and the exception passes on; ``path`` is then as it was.

    Parameters
    ----------
    path : str or os.PathLike
        The target; its folder must exist.  An existing file is replaced only by a complete one.
    write : callable
        ``write(tmp) -> result``: writes the file's content at the path ``tmp``.
    fsync : bool, default False
        Flush the file to disk before the rename, and the folder after it (a crash then leaves
        the old file or the new one, never an empty one).

    Returns
    -------
    object
        What ``write`` returned.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    ext = os.path.splitext(path)[1]
    while True:
        tmp = os.path.join(folder, f"{temp_prefix()}{secrets.token_hex(4)}{ext}")
        try:
            # Ours alone (O_EXCL), with a new file's permissions (0o666: the umask applies).
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                         0o666)
            break
        except FileExistsError:
            continue
    token = cleanup.track(tmp)  # removed if the process is stopped meanwhile
    try:
        mode = os.fstat(fd).st_mode & 0o7777
    finally:
        os.close(fd)
    try:
        result = write(tmp)
        # A writer may replace the file by one of its own (with its own permissions).
        os.chmod(tmp, mode)
        if fsync:
            fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_BINARY", 0))
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        with cleanup.committing():  # never renamed once the process is stopping
            os.replace(tmp, path)
            cleanup.untrack(token)
        if fsync and hasattr(os, "O_DIRECTORY"):
            _fsync_directory(folder)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    finally:
        cleanup.untrack(token)
    return result


def _fsync_directory(directory):
    """Persist the rename itself (POSIX); failures here are not errors of the write."""
    try:
        dfd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def safe_name(name):
    """``name`` (a scene's, say) as a file-name part: runs of other characters than letters,
    digits, ``_ . -`` become ``_``; ``'scene'`` if nothing is left.

    >>> safe_name("My Scene/2"), safe_name("..."), safe_name("Tunnel.001")
    ('My_Scene_2', 'scene', 'Tunnel.001')
    """
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "scene"


#: ``frame`` of :func:`map_file_prefix` left out: the prefix of every frame's files.
EVERY_FRAME = object()


def map_file_prefix(kind, scene_name=None, frame=EVERY_FRAME):
    """The start of :func:`map_file_name`'s names: ``<kind>_[<scene>_][<frame>_]``.

    >>> map_file_prefix("compositor", "Scene")
    'compositor_Scene_'
    >>> map_file_prefix("frame", frame=12), map_file_prefix("frame", frame=None)
    ('frame_00012_', 'frame_static_')
    """
    parts = [kind]
    if scene_name is not None:
        parts.append(safe_name(scene_name))
    if frame is not EVERY_FRAME:
        parts.append("static" if frame is None else f"{int(frame):05d}")
    return "_".join(parts) + "_"


def map_file_name(kind, frame, key, *, scene_name=None, key_chars=16):
    """The file name of a radiance map: ``<kind>_[<scene>_]<frame>_<key>.exr``.

    Parameters
    ----------
    kind : str
        What keeps it: ``'frame'`` (the capture cache), ``'compositor'`` (Set Up Relativistic
        Compositor), ``'live'`` (the live preview).
    frame : int or None
        Five digits; None: ``static`` (a map that serves every frame).
    key : str
        The content key (a hex digest), cut to ``key_chars`` characters.
    scene_name : str, optional
        The scene's name, made :func:`safe_name`.

    >>> map_file_name("live", 3, "0123456789abcdef0123", scene_name="My Scene")
    'live_My_Scene_00003_0123456789abcdef.exr'
    """
    return f"{map_file_prefix(kind, scene_name, frame)}{key[:key_chars]}.exr"
