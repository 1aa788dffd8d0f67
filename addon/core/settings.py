# SPDX-License-Identifier: GPL-3.0-or-later
"""What a frame is rendered with, and every check of a user-given value (pure; no bpy).

The command line, the Dask farm, the operators and the pipeline all describe a frame with one
:class:`FrameSettings` and check what users give them with the functions here, so every value
is checked once, in one place, with one message: a :class:`.errors.StarbowError` of one line.

Examples
--------
>>> FrameSettings(velocity=(0, 0.6, 0)).velocity
(0.0, 0.6, 0.0)
>>> FrameSettings(velocity=(0, 1, 0))
Traceback (most recent call last):
...
starbow.addon.core.errors.StarbowError: |velocity| = 1 must be below 1: Starbow supports |β| ≤ 0.9999 (γ ≈ 70.7), where its Doppler–searchlight table ends
>>> frame_path("out/f_####.png", 7)
'out/f_0007.png'
>>> parse_frames("3-5")
(3, 5)
"""

from __future__ import annotations

import math
import os
import re
import socket
import stat
import tempfile
import threading
import time
from dataclasses import dataclass, field

from . import velocity as vel
from .errors import StarbowError

#: The command line's engine names → Blender's render-engine identifiers.
ENGINE_IDS = {"cycles": "CYCLES", "eevee": "BLENDER_EEVEE"}
#: The engines a capture can use.
SUPPORTED_ENGINES = tuple(ENGINE_IDS.values())
METHODS = ("cubemap", "direct")
CAPTURES = ("auto", "adaptive", "full")
EFFECTS = ("geometry", "doppler", "all")
INTERPOLATIONS = ("Nearest", "Bilinear", "Bicubic", "Anisotropic")
#: Doppler colour of RGB content (README, "The spectral model"); as :data:`.rgb_model.MODELS`.
RGB_MODELS = ("tint", "spectral")
#: The files a relativistic frame can be written as.
OUTPUT_EXTS = (".png", ".exr")
#: Blender's frame numbers (``MINAFRAME``, ``MAXFRAME`` in DNA_scene_types.h).
FRAME_MIN, FRAME_MAX = -1048574, 1048574
#: The largest cube face Blender can render with its one-pixel seam margin (resolution ≤ 65536).
FACE_SIZE_MAX = 16384
#: Render samples per pixel Blender accepts (Cycles' soft limit is 2^24).
SAMPLES_MAX = 1 << 24
#: The longest file name and path an output may have (Linux' NAME_MAX and PATH_MAX, which are
#: also the common limits of network file systems).
NAME_MAX, PATH_MAX = 255, 4096


def check_velocity(beta, *, name="velocity"):
    """The one check of a user-given world-frame β: a finite 3-vector with ``|β| ≤ BETA_LIMIT``.

    ``|β| < 1`` is physics; the supported range ends at :data:`.velocity.BETA_LIMIT`
    (0.9999, γ ≈ 70.7) because the Doppler–searchlight table ends there: beyond it colours
    would be clamped, so a faster β is refused rather than silently changed.

    Returns
    -------
    tuple of float

    Raises
    ------
    StarbowError
        Not three numbers, NaN or infinite components, or ``|β| > BETA_LIMIT``.

    Examples
    --------
    >>> check_velocity([0, 0, -0.5])
    (0.0, 0.0, -0.5)
    """
    try:
        b = [float(x) for x in beta]
    except (TypeError, ValueError):
        raise StarbowError(f"{name} must be three numbers (BX BY BZ), got {beta!r}") from None
    if len(b) != 3:
        raise StarbowError(f"{name} must be three numbers (BX BY BZ), got {len(b)}")
    if not all(math.isfinite(x) for x in b):
        raise StarbowError(f"{name} has NaN or infinite components: {b}")
    scale = max(abs(x) for x in b)
    speed = scale * math.sqrt(sum((x / scale) ** 2 for x in b)) if scale else 0.0
    if not speed <= vel.BETA_LIMIT:
        shown = f"{speed:.10g}" if math.isfinite(speed) else "inf"
        raise StarbowError(
            f"|{name}| = {shown} must be below 1: Starbow supports |β| ≤ "
            f"{vel.BETA_LIMIT} (γ ≈ 70.7), where its Doppler–searchlight table ends")
    return tuple(x + 0.0 for x in b)


def check_choice(value, choices, what):
    """``value`` if it is one of ``choices``, else a StarbowError naming them."""
    if value not in choices:
        raise StarbowError(f"unknown {what} {value!r}: use {', '.join(map(str, choices))}")
    return value


def check_positive_int(value, what, *, maximum=None):
    """A whole number ≥ 1 (and ≤ ``maximum``), or a StarbowError."""
    if isinstance(value, bool) or not isinstance(value, int):
        try:
            if float(value) != int(value):
                raise ValueError
            value = int(value)
        except (TypeError, ValueError, OverflowError):
            raise StarbowError(f"{what} must be a whole number, got {value!r}") from None
    if value < 1:
        raise StarbowError(f"{what} must be at least 1, got {value}")
    if maximum is not None and value > maximum:
        raise StarbowError(f"{what} must be at most {maximum}, got {value}")
    return int(value)


def check_frame(frame):
    """A frame number Blender can set (``FRAME_MIN`` … ``FRAME_MAX``), or a StarbowError."""
    if isinstance(frame, bool) or not isinstance(frame, int):
        raise StarbowError(f"a frame must be a whole number, got {frame!r}")
    if not FRAME_MIN <= frame <= FRAME_MAX:
        raise StarbowError(f"frame {frame} is outside Blender's frame range "
                           f"{FRAME_MIN}…{FRAME_MAX}")
    return frame


def check_method(method, capture=None, face_size=None):
    """Refuse rendering methods and capture combinations this version cannot run.

    ``capture`` None is the default (``'auto'``: adaptive with Cycles, full with Eevee or with
    a face size).
    """
    check_choice(method, METHODS, "method")
    if capture is not None:
        check_choice(capture, CAPTURES, "capture")
    if capture == "adaptive" and face_size:
        raise StarbowError("--face-size sets the cube faces of --capture full; the adaptive "
                           "capture chooses its own resolution (drop one of them)")


def check_engine(engine, *, method="cubemap", where=None):
    """Blender's engine id if Starbow can render ``method`` with it, else a StarbowError.

    ``where`` names the setting in the message (default: the engine id itself).

    Examples
    --------
    >>> check_engine("CYCLES", method="direct")
    'CYCLES'
    """
    where = where or f"render engine {engine!r}"
    if method == "direct":
        if engine != "CYCLES":
            raise StarbowError(f"--method direct traces rays with a Cycles OSL camera, so it "
                               f"needs Cycles, not {where}: use --engine cycles, or --method "
                               "cubemap")
        return engine
    if engine not in SUPPORTED_ENGINES:
        raise StarbowError(f"{where} is not supported: Starbow captures with Cycles or Eevee "
                           "(--engine cycles|eevee, or Render Properties › Render Engine)")
    return engine


def engine_id(name):
    """``'cycles'`` → ``'CYCLES'`` (Blender's ids pass through); None stays None."""
    if name is None:
        return None
    return ENGINE_IDS.get(name, name)


@dataclass(frozen=True)
class FrameSettings:
    """What a frame is rendered with; ``None`` means "the camera's Starbow setting".

    Every field is checked when the settings are made (:func:`check_velocity` and the other
    checks here), so settings that exist are valid.
    """

    velocity: tuple | None = None
    method: str = "cubemap"
    capture: str | None = None  # 'auto' | 'adaptive' | 'full'; None: the camera's
    engine: str | None = None  # 'cycles' | 'eevee' | None (the scene's)
    face_size: int | None = None
    samples: int | None = None
    effects: str | None = None
    exposure: float | None = None
    interpolation: str | None = None
    capture_method: str = "cube"  # 'cube' | 'equirect' (Cycles)
    cache_dir: str | None = None
    overlay: bool | None = None
    rgb_model: str | None = None  # 'tint' | 'spectral'; None: the camera's

    def __post_init__(self):
        put = object.__setattr__
        if self.velocity is not None:
            put(self, "velocity", check_velocity(self.velocity))
        check_method(self.method, self.capture, self.face_size)
        if self.engine is not None:
            check_choice(self.engine, tuple(ENGINE_IDS), "engine")
        if self.face_size is not None:
            put(self, "face_size", check_positive_int(self.face_size, "the face size",
                                                      maximum=FACE_SIZE_MAX))
        if self.samples is not None:
            put(self, "samples", check_positive_int(self.samples, "the sample count",
                                                    maximum=SAMPLES_MAX))
        if self.effects is not None:
            check_choice(self.effects, EFFECTS, "effects")
        if self.exposure is not None:
            try:
                e = float(self.exposure)
            except (TypeError, ValueError):
                e = math.nan
            if not math.isfinite(e):
                raise StarbowError(f"the exposure must be a finite number of stops, got "
                                   f"{self.exposure!r}")
            put(self, "exposure", e)
        if self.interpolation is not None:
            check_choice(self.interpolation, INTERPOLATIONS, "interpolation")
        check_choice(self.capture_method, ("cube", "equirect"), "capture method")
        if self.rgb_model is not None:
            check_choice(self.rgb_model, RGB_MODELS, "RGB model")


@dataclass
class FrameResult:
    """What rendering one frame gave: its velocity, output file, timings and warnings."""

    frame: int
    beta: tuple
    gamma: float
    limited: bool
    output: str | None
    timings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    cache_hit: bool = False

    def message(self):
        """The progress line's text for the finished frame.

        Examples
        --------
        >>> FrameResult(3, (0.0, -0.0, 0.6), 1.25, False, "a.png", {"total": 2.0}).message()
        'frame 3: β = (0.0000, 0.0000, 0.6000), γ = 1.2500 → a.png (2.0 s)'
        """
        return (f"frame {self.frame}: β = ({', '.join(f'{b + 0.0:.4f}' for b in self.beta)}), "
                f"γ = {self.gamma:.4f} → {self.output} "
                f"({self.timings.get('total', 0.0):.1f} s"
                f"{', cached map' if self.cache_hit else ''})")


def frame_path(pattern, frame):
    """Blender's frame-number convention: each run of ``#`` becomes the zero-padded frame."""
    if "#" not in pattern:
        return pattern
    return re.sub(r"#+", lambda m: f"{frame:0{len(m.group(0))}d}", pattern)


def parse_frames(text):
    """``"7"`` → (7, 7); ``"1-48"`` → (1, 48); else ValueError with a one-line message."""
    m = re.fullmatch(r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?", text)
    if not m:
        raise ValueError(f"frames must look like N or A-B, got {text!r}")
    a = int(m.group(1))
    b = int(m.group(2)) if m.group(2) is not None else a
    if b < a:
        raise ValueError(f"frame range {text!r} ends before it starts")
    for f in (a, b):
        if not FRAME_MIN <= f <= FRAME_MAX:
            raise ValueError(f"frame {f} is outside Blender's frame range "
                             f"{FRAME_MIN}…{FRAME_MAX}")
    return a, b


def frame_list(frames=None, frame=None, current=None):
    """The frames to render: a range ``(a, b)``, else one ``frame``, else ``current``."""
    if frames:
        return list(range(frames[0], frames[1] + 1))
    return [frame if frame is not None else current]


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
        raise StarbowError(f"cannot read {path}: {e.strerror}") from None
    # .blend files start with "BLENDER" (uncompressed) or are gzip / zstd compressed.
    if not (head.startswith(b"BLENDER") or head.startswith(b"\x1f\x8b")
            or head.startswith(b"\x28\xb5\x2f\xfd")):
        raise StarbowError(f"not a .blend file: {path}")
    return os.path.abspath(path)


def check_output(path, *, exts=OUTPUT_EXTS):
    """An absolute output path that Starbow can write, or a StarbowError.

    The type goes by the extension; an existing output must be a regular file; the folder must
    exist (or be creatable under an existing folder) and accept a new file — which is tried, in
    the existing folder, with a temporary file that is removed again (special file systems such
    as ``/proc`` pass permission checks but refuse new files).
    """
    ext = os.path.splitext(path)[1].lower()
    if ext not in exts:
        raise StarbowError(
            f"output must end in {' or '.join(exts)}, got {os.path.basename(path) or path!r}")
    path = os.path.abspath(path)
    if os.path.lexists(path):
        mode = os.stat(path).st_mode if os.path.exists(path) else 0
        if not stat.S_ISREG(mode):
            raise StarbowError(f"cannot write {path}: it exists and is not a regular file")
    for part in path.split(os.sep):
        if len(os.fsencode(part)) > NAME_MAX:
            raise StarbowError(f"cannot write {path}: the name {part[:24]!r}… is longer than "
                               f"{NAME_MAX} bytes")
    if len(os.fsencode(path)) + 32 > PATH_MAX:  # room for the frame number and a temporary
        raise StarbowError(f"cannot write {path[:40]}…: the path is longer than "
                           f"{PATH_MAX - 32} bytes")
    folder = os.path.dirname(path)
    probe = folder
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise StarbowError(f"cannot write to {folder}: {probe} is not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix("probe"), dir=probe)
    except OSError as e:
        raise StarbowError(f"cannot write to {folder}: {probe} does not accept new files "
                           f"({e.strerror or e})") from None
    os.close(fd)
    os.remove(tmp)
    return path


def settings_from_args(args):
    """The :class:`FrameSettings` of the command line's parsed arguments (``starbow render`` /
    ``bake``; absent options are the camera's settings)."""
    velocity = getattr(args, "velocity", None)
    return FrameSettings(
        velocity=tuple(velocity) if velocity is not None else None,
        method=getattr(args, "method", "cubemap"),
        capture=getattr(args, "capture", None),
        engine=getattr(args, "engine", None),
        face_size=getattr(args, "face_size", None),
        samples=getattr(args, "samples", None),
        effects=getattr(args, "effects", None),
        exposure=getattr(args, "exposure", None),
        rgb_model=getattr(args, "rgb_model", None),
    )


# ---------------------------------------------------------------- output files on shared storage
#
# Frames are written atomically (a temporary in the output folder, renamed when complete), so a
# frame file that exists and is not empty is complete.  Temporaries are named
# ``.starbow-tmp-PID@HOST-XXXXXXXX.ext``; placeholders are Blender's: an empty file at the frame's
# own name, created with O_CREAT|O_EXCL by the process that renders the frame, with its owner in
# a ``.starbow-claim-NAME`` file beside it.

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
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    host = _host()
    for name in names:
        if not name.startswith(".starbow-"):
            continue
        path = os.path.join(folder, name)
        try:
            st = os.lstat(path)
        except OSError:
            continue
        if not stat.S_ISREG(st.st_mode):
            continue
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
        if self._ours():
            try:
                os.remove(self.path)
            except OSError:
                pass
        try:
            os.remove(_claim_file(self.path))
        except OSError:
            pass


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
    names a process on this host that is gone.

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
