# SPDX-License-Identifier: GPL-3.0-or-later
"""Frame files on shared storage: atomic temporaries, placeholders and claims (pure; no bpy).

Several processes, on one machine or many sharing the output folder (the command line, the
farm's workers, the Render operator), may write the frames of one animation.  Frames are
written atomically (a temporary in the output folder, renamed when complete), so a frame file
that exists and is not empty is complete (:func:`output_complete`).  Temporaries are named
``.starbow-tmp-PID@HOST-XXXXXXXX.ext`` (:func:`temp_prefix`), so that
:func:`clean_stale_temporaries` can tell an abandoned one from one being written; placeholders
are Blender's: an empty file at the frame's own name, created with O_CREAT|O_EXCL by the
process that renders the frame, with its owner in a ``.starbow-claim-NAME`` file beside it
(:func:`plan_frame`, :class:`Claim`).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import stat
import threading
import time

from . import cleanup
from .errors import StarbowError, os_reason

#: How often a process renews (touches) the placeholders of the frames it renders, seconds.
PLACEHOLDER_HEARTBEAT = 10.0
#: A placeholder or temporary not renewed for this long is abandoned and may be taken over.
STALE_AFTER = 120.0
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_EXR_MAGIC = b"\x76\x2f\x31\x01"
_TEMP_RE = re.compile(r"\.starbow-(?:tmp|probe)-(\d+)@([^/]*)-[^-/]+$")
_OLD_TEMP_RE = re.compile(r"\.starbow-[a-z0-9_]{8}\.(?:png|exr)$")


def _host():
    return re.sub(r"[^A-Za-z0-9._]", "_", socket.gethostname())[:64] or "host"


def temp_prefix(kind="tmp"):
    """The name prefix of this process' temporaries: ``.starbow-tmp-PID@HOST-``.

    >>> temp_prefix().startswith(".starbow-tmp-")
    True
    """
    return f".starbow-{kind}-{os.getpid()}@{_host()}-"


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def output_complete(path):
    """True when ``path`` is a finished frame: a PNG from its signature to its IEND chunk, or an
    OpenEXR file (magic number); an empty placeholder, a truncated or another kind of file is
    not."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
            if head.startswith(_EXR_MAGIC):
                return os.fstat(f.fileno()).st_size > 64
            if head != _PNG_SIGNATURE:
                return False
            f.seek(0, os.SEEK_END)
            if f.tell() < 8 + 25 + 12:
                return False
            f.seek(-12, os.SEEK_END)
            return f.read(12) == _PNG_END
    except OSError:
        return False


def _entries(folder, prefix, kind):
    """``(name, path, lstat)`` of the entries of ``folder`` whose name starts with ``prefix``
    and whose type passes ``kind`` (:func:`stat.S_ISREG`, :func:`stat.S_ISDIR`); nothing when
    the folder cannot be read."""
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if not name.startswith(prefix):
            continue
        path = os.path.join(folder, name)
        try:
            st = os.lstat(path)
        except OSError:
            continue
        if kind(st.st_mode):
            yield name, path, st


def clean_stale_temporaries(folder, *, stale_after=STALE_AFTER, now=None):
    """Remove the Starbow temporaries in ``folder`` that no one is writing any more; returns
    their paths.

    A temporary (``.starbow-tmp-*``, ``.starbow-probe-*``, and the ``.starbow-XXXXXXXX.png``
    of earlier versions) is abandoned when the process named in it ran on this host and is
    gone, or when it was not modified for ``stale_after`` seconds.  A claim file
    (``.starbow-claim-NAME``) is abandoned with its frame: when NAME is complete or gone, or
    its placeholder is stale.
    """
    now = time.time() if now is None else now
    removed = []
    host = _host()
    for name, path, st in _entries(folder, ".starbow-", stat.S_ISREG):
        old = now - st.st_mtime > stale_after
        m = _TEMP_RE.match(name)
        if m:
            dead = m.group(2) == host and not _alive(int(m.group(1)))
            drop = dead or old
        elif name.startswith(".starbow-claim-"):
            frame = os.path.join(folder, name[len(".starbow-claim-"):])
            drop = old and (output_complete(frame) or not os.path.exists(frame)
                            or _placeholder_stale(frame, stale_after, now))
        else:
            drop = bool(_OLD_TEMP_RE.match(name)) and old
        if drop:
            try:
                os.remove(path)
                removed.append(path)
            except OSError:
                pass
    return removed


#: The temporary folders a capture renders into (in the system's temp folder):
#: ``starbow_capture_PID@HOST-XXXXXXXX`` (:func:`capture_folder_prefix`).
CAPTURE_FOLDER = "starbow_capture_"
_CAPTURE_RE = re.compile(r"starbow_capture_(\d+)@([^/]*)-[^-/]*$")
#: An unnamed capture folder of an earlier version (``starbow_capture_XXXXXXXX``) that nobody
#: has touched for this long is abandoned (its process is unknown: renders take a while).
OLD_CAPTURE_STALE_AFTER = 24 * 3600.0


def capture_folder_prefix():
    """The name prefix of this process' capture folders: ``starbow_capture_PID@HOST-``.

    >>> capture_folder_prefix().startswith("starbow_capture_")
    True
    """
    return f"{CAPTURE_FOLDER}{os.getpid()}@{_host()}-"


def clean_stale_capture_folders(parent, *, now=None):
    """Remove the capture folders in ``parent`` (the temp folder) whose process is gone; returns
    their paths.

    A folder named by :func:`capture_folder_prefix` is abandoned when its process ran on this
    host and is gone (another host's — a shared temp folder — after
    :data:`OLD_CAPTURE_STALE_AFTER`); one of an earlier version, without a process in its name,
    when it was not modified for :data:`OLD_CAPTURE_STALE_AFTER`.
    """
    now = time.time() if now is None else now
    removed = []
    host = _host()
    for name, path, st in _entries(parent, CAPTURE_FOLDER, stat.S_ISDIR):
        old = now - st.st_mtime > OLD_CAPTURE_STALE_AFTER
        m = _CAPTURE_RE.match(name)
        if m and m.group(2) == host:
            drop = not _alive(int(m.group(1)))
        else:
            drop = old
        if drop:
            shutil.rmtree(path, ignore_errors=True)
            if not os.path.exists(path):
                removed.append(path)
    return removed


def _claim_file(path):
    folder, name = os.path.split(path)
    return os.path.join(folder, f".starbow-claim-{name}")


def _placeholder_stale(path, stale_after, now=None):
    """An empty file at ``path`` that its owner abandoned (see :func:`plan_frame`)."""
    try:
        st = os.stat(path)
    except OSError:
        return False
    if st.st_size:
        return False
    now = time.time() if now is None else now
    if now - st.st_mtime > stale_after:
        return True
    try:
        with open(_claim_file(path)) as f:
            pid, _, host = f.read().strip().partition("@")
        return host == _host() and not _alive(int(pid))
    except (OSError, ValueError):
        return False


class Claim:
    """This process' placeholder for one frame: renewed every :data:`PLACEHOLDER_HEARTBEAT`
    seconds until :meth:`release`."""

    def __init__(self, path, ino):
        self.path, self.ino = path, ino
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._renew, daemon=True)
        self._thread.start()
        self._token = cleanup.track(self._abandon)  # a stopped process leaves no placeholder

    def _abandon(self):
        """Remove the placeholder (if still ours and empty) and the claim file, at once."""
        self._stop.set()
        if self._ours():
            with contextlib.suppress(OSError):
                os.remove(self.path)
        with contextlib.suppress(OSError):
            os.remove(_claim_file(self.path))
        return f"the placeholder {self.path}"

    def _ours(self):
        try:
            st = os.stat(self.path)
        except OSError:
            return False
        return st.st_ino == self.ino and st.st_size == 0

    def _renew(self):
        while not self._stop.wait(PLACEHOLDER_HEARTBEAT):
            if self._ours():
                try:
                    os.utime(self.path)
                except OSError:
                    pass

    def release(self):
        """Stop renewing; the placeholder goes if the frame was not written over it."""
        self._stop.set()
        self._thread.join()
        self._abandon()
        cleanup.untrack(self._token)


def _create_placeholder(path):
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        return None
    try:
        ino = os.fstat(fd).st_ino
    finally:
        os.close(fd)
    claim = _claim_file(path)
    try:
        with open(claim, "w") as f:
            f.write(f"{os.getpid()}@{_host()}\n")
    except OSError:
        pass  # the placeholder alone still keeps others off while it is renewed
    return Claim(path, ino)


def _take_over(path, stale_after):
    """Replace an abandoned placeholder by ours; None when someone else was quicker."""
    lock = _claim_file(path) + ".takeover"
    try:
        fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        try:  # a taker that died between its two steps
            if time.time() - os.stat(lock).st_mtime > stale_after:
                os.remove(lock)
        except OSError:
            pass
        return None
    os.close(fd)
    try:
        if not _placeholder_stale(path, stale_after):  # re-checked under the lock
            return None
        try:
            os.remove(path)
        except FileNotFoundError:
            pass
        return _create_placeholder(path)
    finally:
        os.remove(lock)


def plan_frame(path, *, skip_existing=False, placeholders=False, stale_after=STALE_AFTER):
    """Whether to render the frame file ``path``: ``("render", claim)`` or ``("skip", why)``.

    ``skip_existing`` (Blender's *Overwrite* off): a complete file (:func:`output_complete`)
    is kept, and so is a live placeholder.  ``placeholders`` (Blender's *Placeholders*): the
    frame is claimed first with an empty file at its name, created atomically
    (``O_CREAT|O_EXCL``: of several machines sharing the folder exactly one gets it), which
    the renderer renews every :data:`PLACEHOLDER_HEARTBEAT` seconds and which the finished
    frame replaces (``claim`` is then a :class:`Claim` to :meth:`~Claim.release` after
    rendering, else None).  An empty placeholder is abandoned, and may be taken over (under a
    lock, once), when it was not renewed for ``stale_after`` seconds, or when its claim file
    names a process on this host that is gone.  With ``placeholders`` the frame's folder is
    made first when it does not exist (as rendering without them would).

    Raises
    ------
    StarbowError
        ``placeholders`` and the folder cannot be made.

    Examples
    --------
    >>> import tempfile, os
    >>> d = tempfile.mkdtemp()
    >>> action, claim = plan_frame(os.path.join(d, "f.png"), placeholders=True)
    >>> action, os.path.getsize(os.path.join(d, "f.png"))
    ('render', 0)
    >>> plan_frame(os.path.join(d, "f.png"), skip_existing=True)
    ('skip', 'another process is rendering it')
    >>> claim.release(); os.listdir(d)
    []
    """
    if skip_existing and output_complete(path):
        return "skip", "it exists"
    if placeholders:  # the claim needs the folder, which a render would make
        folder = os.path.dirname(os.path.abspath(path))
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as e:
            raise StarbowError(f"cannot write to {folder} ({os_reason(e)})") from None
    if not placeholders:
        if skip_existing and os.path.isfile(path) and not os.path.getsize(path) \
                and not _placeholder_stale(path, stale_after):
            return "skip", "another process is rendering it"
        return "render", None
    for _ in range(3):  # a placeholder may come and go between the steps
        if not os.path.lexists(path):
            claim = _create_placeholder(path)
            if claim is not None:
                return "render", claim
            continue
        if output_complete(path):
            return ("skip", "it exists") if skip_existing else ("render", None)
        if os.path.getsize(path):  # not a frame (truncated by something else): written over
            return "render", None
        if _placeholder_stale(path, stale_after):
            claim = _take_over(path, stale_after)
            if claim is not None:
                return "render", claim
            continue
        return "skip", "another process is rendering it"
    return "skip", "another process is rendering it"
