# SPDX-License-Identifier: GPL-3.0-or-later
"""What a frame is rendered with, and every check of a user-given value (pure; no bpy).

The command line, the Dask farm, the operators and the pipeline all describe a frame with one
:class:`FrameSettings` and check what users give them with the functions here, so every value
is checked once, in one place, with one message: a :class:`.errors.StarbowError` of one line.
A .blend file given by a user is checked by :func:`.blendfile.check_blend`; how frame files are
written and claimed on shared storage is :mod:`.frame_files`.

Examples
--------
>>> FrameSettings(velocity=(0, 0.6, 0)).velocity
(0.0, 0.6, 0.0)
>>> FrameSettings(velocity=(0, 1, 0))
Traceback (most recent call last):
...
starbow.addon.core.errors.StarbowError: |velocity| = 1 is above the limit 0.9999
>>> frame_path("out/f_####.png", 7)
'out/f_0007.png'
>>> parse_frames("3-5")
(3, 5)
"""

from __future__ import annotations

import math
import os
import re
import stat
import tempfile
from dataclasses import dataclass, field

from . import velocity as vel
from .errors import StarbowError, os_reason
from .frame_files import temp_prefix

#: The command line's engine names → Blender's render-engine identifiers.
ENGINE_IDS = {"cycles": "CYCLES", "eevee": "BLENDER_EEVEE"}
#: The engines a capture can use.
SUPPORTED_ENGINES = tuple(ENGINE_IDS.values())
METHODS = ("auto", "cubemap", "direct")
CAPTURES = ("auto", "adaptive", "full")
EFFECTS = ("geometry", "doppler", "all")
INTERPOLATIONS = ("Nearest", "Bilinear", "Bicubic", "Anisotropic")
#: Doppler colour of RGB content (docs/physics.md, "The spectral model and where it
#: approximates"); as :data:`.rgb_model.MODELS`.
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
    """The one check of a world-frame β given directly (the command line's ``--velocity``, a
    script's :class:`FrameSettings`): a finite 3-vector within the limit.

    ``|β| < 1`` is physics; the supported range ends at :data:`.velocity.BETA_LIMIT`
    (0.9999, γ ≈ 70.7) because the Doppler–searchlight table ends there: beyond it colours
    would be clamped, so a faster β is refused rather than silently changed (the rule and
    message of :func:`.velocity.settle` for a velocity set directly).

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
    >>> check_velocity([0, 0, 0.99995])
    Traceback (most recent call last):
    ...
    starbow.addon.core.errors.StarbowError: |velocity| = 0.99995 is above the limit 0.9999
    """
    try:
        b = [float(x) for x in beta]
    except (TypeError, ValueError):
        raise StarbowError(f"{name} must be three numbers (BX BY BZ), got {beta!r}") from None
    if len(b) != 3:
        raise StarbowError(f"{name} must be three numbers (BX BY BZ), got {len(b)}")
    if not all(math.isfinite(x) for x in b):
        raise StarbowError(f"{name} has NaN or infinite components: {b}")
    speed = vel.norm(b)
    if not speed <= vel.BETA_LIMIT:
        raise StarbowError(vel.above_limit(speed))
    return tuple(x + 0.0 for x in b)


#: The exposures the compositor can apply: 2^stops a normal 32-bit float (its pixels' type),
#: ``EXPOSURE_MIN <= stops <= EXPOSURE_MAX``.  Beyond them the factor itself is 0 or inf, and
#: every pixel would be black, or inf / NaN.
EXPOSURE_MIN, EXPOSURE_MAX = -126.0, 127.0


def check_exposure(stops):
    """An exposure in stops the compositor can apply (a float), or a StarbowError.

    Examples
    --------
    >>> check_exposure(-3)
    -3.0
    >>> check_exposure(128)
    Traceback (most recent call last):
    ...
    starbow.addon.core.errors.StarbowError: the exposure 128 stops is out of range: 2^stops must be a 32-bit float, the compositor's, so -126 to 127 stops
    """
    try:
        e = float(stops)
    except (TypeError, ValueError, OverflowError):
        e = math.nan
    if not math.isfinite(e):
        raise StarbowError(f"the exposure must be a finite number of stops, got {stops!r}")
    if not EXPOSURE_MIN <= e <= EXPOSURE_MAX:
        raise StarbowError(f"the exposure {e:g} stops is out of range: 2^stops must be a 32-bit "
                           f"float, the compositor's, so {EXPOSURE_MIN:g} to {EXPOSURE_MAX:g} "
                           "stops")
    return e + 0.0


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

    ``method`` and ``capture`` None are the camera's (default ``'auto'``: the shot's plan
    chooses, :mod:`.shot_plan`).
    """
    if method is not None:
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
    method: str | None = None  # 'auto' | 'cubemap' | 'direct'; None: the camera's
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
            # Decided by the settings alone: refused before any scene is opened.
            check_engine(engine_id(self.engine), method=self.method,
                         where=f"--engine {self.engine}")
        if self.face_size is not None:
            put(self, "face_size", check_positive_int(self.face_size, "the face size",
                                                      maximum=FACE_SIZE_MAX))
        if self.samples is not None:
            put(self, "samples", check_positive_int(self.samples, "the sample count",
                                                    maximum=SAMPLES_MAX))
        if self.effects is not None:
            check_choice(self.effects, EFFECTS, "effects")
        if self.exposure is not None:
            put(self, "exposure", check_exposure(self.exposure))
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
    check_writable_folder(os.path.dirname(path))
    return path


def check_writable_folder(folder, what=None):
    """Refuse ``folder`` unless a new file can be written there: it exists, or can be made
    under its nearest existing folder, which must accept a new file — tried with a temporary
    file that is removed again (special file systems such as ``/proc`` pass permission checks
    but refuse new files).  Nothing is created.

    ``what`` names what would be written there (``'the radiance-map cache'``) in the message,
    which has one form for every folder: ``cannot write [WHAT ]to FOLDER: DETAIL (REASON)``.
    """
    head = f"cannot write {what} to" if what else "cannot write to"
    probe = folder
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise StarbowError(f"{head} {folder}: {probe} is not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix("probe"), dir=probe)
    except OSError as e:
        raise StarbowError(f"{head} {folder}: {probe} does not accept new files "
                           f"({os_reason(e)})") from None
    os.close(fd)
    os.remove(tmp)


def settings_from_args(args):
    """The :class:`FrameSettings` of the command line's parsed arguments (``starbow render`` /
    ``bake``; absent options are the camera's settings)."""
    velocity = getattr(args, "velocity", None)
    return FrameSettings(
        velocity=tuple(velocity) if velocity is not None else None,
        method=getattr(args, "method", None),
        capture=getattr(args, "capture", None),
        engine=getattr(args, "engine", None),
        face_size=getattr(args, "face_size", None),
        samples=getattr(args, "samples", None),
        effects=getattr(args, "effects", None),
        exposure=getattr(args, "exposure", None),
        rgb_model=getattr(args, "rgb_model", None),
    )
