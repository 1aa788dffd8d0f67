# SPDX-License-Identifier: GPL-3.0-or-later
"""OpenEXR files as numpy arrays: a thin layer over the ``OpenEXR`` Python package.

Starbow reads the EXRs Blender renders and writes its multilayer radiance maps through the
``OpenEXR`` package (the Academy Software Foundation's own bindings, 3.5.x), which the extension
bundles as wheels (Blender's Python does not ship it).  This module adds what Starbow needs on
top of it:

* **Atomic writes**: the file is written under a temporary name in the target's folder, flushed
  to disk and renamed over the target (:func:`os.replace`), so a reader never sees a half-written
  file and a failed write leaves neither the target nor the temporary file behind.
* **Typed header attributes** that round-trip: Python ``float`` is stored as ``double``
  (exact), ``numpy.float32`` as ``float``, vectors, matrices, string and float vectors; or an
  explicit :class:`Attribute`.  Values are checked before anything is written.
* **One-line errors**: a missing file raises :class:`OSError`; an empty, foreign, truncated or
  corrupt file, or a deep file, raises a one-line :class:`ValueError` that starts with the path.
* **Blender's multilayer files**: Blender 5 writes ``OPEN_EXR_MULTILAYER`` as *multi-part* files,
  one part per pass, named ``'<ViewLayer>.<Pass>'``, whose channels carry the full names
  (``'ViewLayer.Combined.R'``).  :func:`read_exr` merges the parts into one dict of channels
  (a channel whose name does not start with ``'<part name>.'`` gets that prefix, so names stay
  unique); :func:`group_passes` stacks them per pass.

Every compression the OpenEXR library knows is read (NONE, RLE, ZIPS, ZIP, PIZ, PXR24, B44,
B44A, DWAA, DWAB, ZSTD, HTJ2K), scan-line and tiled parts alike.  Any of them can be written;
for float32 data only NONE, RLE, ZIPS, ZIP, PIZ and ZSTD are lossless, and Blender 5.0-5.3
cannot read ZSTD files (its image loader fails to decode them), so files that Blender must open
use one of the other five.

Image orientation
-----------------
Arrays are indexed ``[row, column]`` with **row 0 = the top of the image** (the first scan line
of the data window, the smallest y in EXR's y-down pixel space) and column 0 = the left edge, as
every EXR viewer shows the file and as Blender writes its renders.  Arrays cover the data window
(``attributes['dataWindow']``, ``((xmin, ymin), (xmax, ymax))``, inclusive); the files written
here have data window = display window with origin (0, 0).

Channel names and Blender
-------------------------
Blender's multilayer convention is ``'<Layer>.<Pass>.<Channel>'`` with a one-letter channel
(``R G B A``, ``X Y Z W``, ``U V``...), e.g. ``'Starbow.T5900.G'``.  A single-part file written
here with such names is loaded by Blender as a ``'MULTILAYER'`` image (render layer ``Starbow``,
one pass per ``<Pass>``; a compositor Image node has one output per pass).  Two-part names
(``'T5900.G'``) load as passes of a layer with an empty name.  In bpy,
``bpy.data.images.load(path)`` is lazy: ``image.type`` reads ``'IMAGE'`` until the buffer is
loaded (e.g. by reading ``image.size``).
"""

from __future__ import annotations

import contextlib
import io
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from .files import atomic_write

__all__ = [
    "Attribute",
    "ExrPart",
    "write_exr",
    "read_exr",
    "read_exr_parts",
    "read_exr_header",
    "group_passes",
    "ungroup_passes",
]


def _openexr():
    """The ``OpenEXR`` module, imported on first use.

    Lazy on purpose: ``import starbow.addon.core`` (the pure physics, also used by tools and
    tests that never touch a file) stays cheap (importing OpenEXR costs ~0.1-0.2 s), and an
    install without the bundled wheel still registers the add-on and fails with one clear message
    only where an EXR is actually read or written.
    """
    try:
        import OpenEXR
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "Starbow needs the 'OpenEXR' Python package (3.5) to read and write EXR files; the "
            "Starbow extension bundles it as a wheel - install the platform build of the "
            f"extension, or 'pip install OpenEXR' for a bpy module ({exc})") from None
    return OpenEXR


# Lossless for float32 pixels: the compressions a cache map may use.
LOSSLESS_COMPRESSIONS = ("none", "rle", "zips", "zip", "piz", "zstd")

# Attributes the writer produces from the image itself; callers may not set them.
_STRUCTURAL = frozenset(
    {"channels", "compression", "dataWindow", "lineOrder", "tiles", "type", "chunkCount",
     "version", "name"}
)
# Required attributes a caller may override, with the type they must be written as.
_OVERRIDABLE = {
    "displayWindow": "box2i",
    "pixelAspectRatio": "float",
    "screenWindowCenter": "v2f",
    "screenWindowWidth": "float",
}
_PIXEL_DTYPES = {"half": np.dtype(np.float16), "float": np.dtype(np.float32),
                 "uint": np.dtype(np.uint32)}
_DTYPE_NAMES = {np.dtype(v): k for k, v in _PIXEL_DTYPES.items()}
_INT32 = (-2**31, 2**31 - 1)


# --------------------------------------------------------------------------------------------
# Attributes
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Attribute:
    """A header attribute value with an explicit EXR type.

    Use it where the type inferred by :func:`write_exr` is not the one wanted, e.g.
    ``Attribute('v3f', (0.0, 1.0, 2.0))`` or ``Attribute('floatvector', [5900.0])``.

    Parameters
    ----------
    type : str
        One of ``'string'``, ``'int'``, ``'float'``, ``'double'``, ``'v2i'``, ``'v2f'``,
        ``'v2d'``, ``'v3i'``, ``'v3f'``, ``'v3d'``, ``'box2i'``, ``'box2f'``, ``'m33f'``,
        ``'m33d'``, ``'m44f'``, ``'m44d'``, ``'stringvector'``, ``'floatvector'``,
        ``'rational'``, ``'chromaticities'``.
    value : object
        The value; vectors and matrices as (nested) sequences or arrays, boxes as
        ``((xmin, ymin), (xmax, ymax))``, a rational as ``(numerator, denominator)``,
        chromaticities as 8 floats.  String and float vectors must not be empty (the OpenEXR
        package cannot write empty lists).
    """

    type: str
    value: Any


_VECTOR_TYPES = {  # type -> (shape, dtype)
    "v2i": ((2,), np.int32), "v2f": ((2,), np.float32), "v2d": ((2,), np.float64),
    "v3i": ((3,), np.int32), "v3f": ((3,), np.float32), "v3d": ((3,), np.float64),
    "m33f": ((3, 3), np.float32), "m33d": ((3, 3), np.float64),
    "m44f": ((4, 4), np.float32), "m44d": ((4, 4), np.float64),
}


def _infer_attribute(name: str, value: Any) -> Attribute:
    """Pick the EXR type for a plain Python/numpy attribute value."""
    if name in _OVERRIDABLE:
        if isinstance(value, Attribute):
            if value.type != _OVERRIDABLE[name]:
                raise ValueError(f"attribute {name!r} must have type {_OVERRIDABLE[name]!r}")
            return value
        return Attribute(_OVERRIDABLE[name], value)
    if isinstance(value, Attribute):
        return value
    if isinstance(value, str):
        return Attribute("string", value)
    if isinstance(value, (bool, np.bool_, int, np.integer)):
        return Attribute("int", int(value))
    if isinstance(value, np.float32):
        return Attribute("float", float(value))
    if isinstance(value, (float, np.floating)):
        return Attribute("double", float(value))
    if isinstance(value, (list, tuple, np.ndarray)):
        if len(value) == 0:
            raise ValueError(f"attribute {name!r}: cannot infer the type of an empty sequence")
        if all(isinstance(v, str) for v in value):
            return Attribute("stringvector", list(value))
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"attribute {name!r}: unsupported value {value!r}")
        single = arr.dtype == np.float32
        kind = "i" if arr.dtype.kind in "biu" else ("f" if single else "d")
        if arr.shape in ((2,), (3,)):
            return Attribute(f"v{arr.shape[0]}{kind}", arr.tolist())
        if arr.shape in ((3, 3), (4, 4)):
            return Attribute(f"m{arr.shape[0]}{arr.shape[0]}{'f' if single else 'd'}",
                             arr.tolist())
        if arr.ndim == 1:
            return Attribute("floatvector", arr.tolist())
        raise ValueError(f"attribute {name!r}: cannot store an array of shape {arr.shape}")
    raise ValueError(f"attribute {name!r}: unsupported value type {type(value).__name__}; "
                     "use str, int, float, a sequence, or Attribute(type, value)")


def _to_openexr(name: str, attr: Attribute) -> Any:
    """The Python value from which the OpenEXR package writes ``attr`` with its type.

    The package infers the EXR type from the Python type (``float`` -> float, a float64 array
    of one value -> double, float32/float64/int32 arrays of 2 or 3 -> v2f/v2d/v2i..., a list of
    floats -> floatvector), so each type is built exactly; nonsense raises ValueError here,
    before a file is touched.
    """
    t, v = attr.type, attr.value
    try:
        if t == "string":
            if not isinstance(v, str):
                raise TypeError("not a str")
            return v
        if t == "int":
            if isinstance(v, (float, np.floating)) and not float(v).is_integer():
                raise TypeError("not an integer")
            i = int(v)
            if not _INT32[0] <= i <= _INT32[1]:
                raise OverflowError("outside the 32-bit int range")
            return i
        if t == "float":
            return float(v)
        if t == "double":
            return np.array([float(v)], np.float64)
        if t in _VECTOR_TYPES:
            shape, dtype = _VECTOR_TYPES[t]
            arr = np.asarray(v, dtype=np.float64)
            if arr.shape != shape:
                raise ValueError(f"needs shape {shape}, got {arr.shape}")
            if dtype is np.int32 and (not np.all(arr == np.round(arr)) or
                                      arr.min() < _INT32[0] or arr.max() > _INT32[1]):
                raise ValueError("needs 32-bit integers")
            return np.ascontiguousarray(arr, dtype=dtype)
        if t in ("box2i", "box2f"):
            arr = np.asarray(v, dtype=np.float64)
            if arr.shape != (2, 2):
                raise ValueError(f"needs ((xmin, ymin), (xmax, ymax)), got shape {arr.shape}")
            dtype = np.int32 if t == "box2i" else np.float32
            if dtype is np.int32 and not np.all(arr == np.round(arr)):
                raise ValueError("needs integers")
            return (np.array(arr[0], dtype), np.array(arr[1], dtype))
        if t == "stringvector":
            out = list(v)
            if not out or not all(isinstance(s, str) for s in out):
                raise ValueError("needs a non-empty sequence of str")
            return out
        if t == "floatvector":
            out = [float(x) for x in np.asarray(v, dtype=np.float64).reshape(-1)]
            if not out:
                raise ValueError("needs at least one value")
            return out
        if t == "rational":
            import fractions
            num, den = (int(x) for x in v)
            return fractions.Fraction(num, den)
        if t == "chromaticities":
            out = tuple(float(x) for x in v)
            if len(out) != 8:
                raise ValueError("needs 8 values")
            return out
    except (TypeError, ValueError, OverflowError, ZeroDivisionError) as exc:
        raise ValueError(f"attribute {name!r}: cannot store {v!r} as {t!r} ({exc})") from None
    raise ValueError(f"attribute {name!r}: unknown or unsupported attribute type {t!r}")


def _name_ok(name: Any, what: str) -> str:
    if not isinstance(name, str):
        raise ValueError(f"{what}s must be str, got {name!r}")
    b = name.encode("utf-8")
    if not b or b"\0" in b or len(b) > 255:
        raise ValueError(f"invalid {what} {name!r}: must be 1-255 UTF-8 bytes without NUL")
    return name


def _from_openexr(value: Any) -> Any:
    """A header value as returned by the OpenEXR package -> plain Python (see read_exr)."""
    OpenEXR = _openexr()
    enums = (OpenEXR.Compression, OpenEXR.LineOrder, OpenEXR.Storage)
    if isinstance(value, enums):
        name = value.name.lower()
        if name.endswith("_compression"):
            name = name[:-len("_compression")]
        return "none" if name == "no" else name
    if isinstance(value, OpenEXR.Envmap):
        return int(value.value)
    if isinstance(value, np.ndarray):
        if value.shape == (1,) and value.dtype == np.float64:  # a double
            return float(value[0])
        return _plain(value.tolist())
    if isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, np.ndarray)
                                                            for v in value):
        return tuple(_plain(v.tolist()) for v in value)  # a box
    if isinstance(value, list) and value and isinstance(value[0], OpenEXR.Channel):
        # The header's channel list carries no pixel types; read_exr_parts fills them in.
        return {c.name: None for c in value}
    if isinstance(value, list):
        return [float(v) if isinstance(v, float) else v for v in value]
    return value


def _plain(x):
    return tuple(_plain(v) for v in x) if isinstance(x, list) else x


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------

def write_exr(
    path: str | os.PathLike,
    channels: Mapping[str, np.ndarray],
    *,
    attributes: Mapping[str, Any] | None = None,
    compression: str = "zip",
    pixel_type: str | Mapping[str, str] = "float",
    fsync: bool = True,
) -> None:
    """Write a single-part scan-line OpenEXR file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Target file.  Its directory must exist.  An existing file is replaced only once the new
        one is complete.
    channels : mapping of str to numpy.ndarray
        Channel name -> 2-D array ``(height, width)``; all the same shape, **row 0 = top of the
        image**.  Any real numeric dtype; NaN, inf and negative values are stored as they are
        (for ``'half'``, values beyond +-65504 become +-inf).  Use ``'Layer.Pass.C'`` names
        (e.g. ``'Starbow.Combined.R'``) for a file that Blender loads as a multilayer image.
    attributes : mapping of str to object, optional
        Extra header attributes.  Types are inferred: ``str`` -> string, ``int``/``bool`` ->
        int (32-bit), Python ``float``/``numpy.float64`` -> double (exact round trip),
        ``numpy.float32`` -> float, 2/3-sequences -> v2i/v3i (all ints) or v2d/v3d, a float32
        array of 2/3 -> v2f/v3f, 3x3/4x4 -> m33/m44, other 1-D numeric sequences -> floatvector
        (float32), sequences of str -> stringvector.  Wrap a value in :class:`Attribute` to
        choose the type (e.g. ``Attribute('v3f', pos)``).  ``displayWindow``,
        ``pixelAspectRatio``, ``screenWindowCenter`` and ``screenWindowWidth`` may be
        overridden; ``channels``, ``compression``, ``dataWindow``, ``lineOrder``, ``type``,
        ``name``, ``chunkCount``, ``tiles`` may not.
    compression : str, default 'zip'
        Any OpenEXR compression, lower case: ``'none'``, ``'rle'``, ``'zips'``, ``'zip'``,
        ``'piz'``, ``'pxr24'``, ``'b44'``, ``'b44a'``, ``'dwaa'``, ``'dwab'``, ``'zstd'``...
        Lossless for float data: ``'none'``, ``'rle'``, ``'zips'``, ``'zip'``, ``'piz'``,
        ``'zstd'`` (see ``LOSSLESS_COMPRESSIONS``).
    pixel_type : {'float', 'half', 'uint'} or mapping of str to str
        Storage type for all channels, or per channel name (missing names default to
        ``'float'``).  ``'uint'`` needs integer data in [0, 2**32).
    fsync : bool, default True
        Flush the temporary file to disk before the rename (crash-safe replacement).

    Raises
    ------
    ValueError
        Bad channel names/shapes/types, unknown compression or pixel type, or an attribute that
        cannot be stored.  Nothing is written in that case.
    OSError
        The file cannot be created or written; no temporary file is left behind.
    """
    OpenEXR = _openexr()
    path = os.fspath(path)
    comp = str(compression).lower()
    comp_enum = getattr(OpenEXR, f"{comp.upper()}_COMPRESSION", None)
    if comp == "none":
        comp_enum = OpenEXR.NO_COMPRESSION
    if not isinstance(comp_enum, OpenEXR.Compression) or comp.startswith("num"):
        raise ValueError(f"unknown compression {compression!r}; use e.g. 'zip', 'zips', 'piz', "
                         "'none'")
    if not channels:
        raise ValueError("write_exr needs at least one channel")
    if isinstance(pixel_type, Mapping):
        unknown = set(pixel_type) - set(channels)
        if unknown:
            raise ValueError(f"pixel_type names channels that are not given: {sorted(unknown)}")
    shape = None
    converted: dict[str, np.ndarray] = {}
    for name in channels:
        _name_ok(name, "channel name")
        arr = np.asarray(channels[name])
        if arr.ndim != 2:
            raise ValueError(f"channel {name!r} must be a 2-D (height, width) array, "
                             f"got shape {arr.shape}")
        if shape is None:
            shape = arr.shape
        elif arr.shape != shape:
            raise ValueError(f"channel {name!r} has shape {arr.shape}, expected {shape}")
        if 0 in arr.shape:
            raise ValueError(f"channel {name!r} is empty (shape {arr.shape})")
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"channel {name!r} has unsupported dtype {arr.dtype}")
        ptype = pixel_type.get(name, "float") if isinstance(pixel_type, Mapping) else pixel_type
        ptype = str(ptype).lower()
        if ptype not in _PIXEL_DTYPES:
            raise ValueError(f"unknown pixel type {ptype!r} for channel {name!r}; "
                             "use 'half', 'float' or 'uint'")
        if ptype == "uint":
            if arr.dtype.kind == "f":
                raise ValueError(f"channel {name!r}: 'uint' storage needs integer data, "
                                 f"got {arr.dtype}")
            if arr.min() < 0 or arr.max() > 0xFFFFFFFF:
                raise ValueError(f"channel {name!r}: values out of range for 'uint'")
        with np.errstate(over="ignore", invalid="ignore"):
            converted[name] = np.ascontiguousarray(arr, dtype=_PIXEL_DTYPES[ptype])

    header: dict[str, Any] = {"compression": comp_enum, "type": OpenEXR.scanlineimage,
                              "lineOrder": OpenEXR.INCREASING_Y}
    for key, value in (attributes or {}).items():
        _name_ok(key, "attribute name")
        if key in _STRUCTURAL:
            raise ValueError(f"attribute {key!r} is set by write_exr and cannot be given")
        header[key] = _to_openexr(key, _infer_attribute(key, value))

    # The package replaces the arrays in the dict it is given by Channel objects: pass a copy.
    try:
        image = OpenEXR.File(header, dict(converted))
    except RuntimeError as exc:
        raise ValueError(f"{path}: OpenEXR refuses the image "
                         f"({' '.join(str(exc).split()) or 'error'})") from None

    def write_to(tmp):
        try:
            image.write(tmp)
        except RuntimeError as exc:  # the library reports I/O failures as RuntimeError
            raise OSError(f"{path}: cannot write the OpenEXR file "
                          f"({str(exc).splitlines()[0] if str(exc) else 'error'})") from None

    atomic_write(path, write_to, fsync=fsync)


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------

@dataclass
class ExrPart:
    """One part of an EXR file as returned by :func:`read_exr_parts`.

    Attributes
    ----------
    name : str or None
        The part's ``name`` attribute (``None`` where the header has none).
    channels : dict of str to numpy.ndarray
        Channel name (exactly as stored) -> ``(height, width)`` array, row 0 = top.
    attributes : dict
        All header attributes, decoded (see :func:`read_exr`).
    """

    name: str | None
    channels: dict[str, np.ndarray] = field(default_factory=dict)
    attributes: dict[str, Any] = field(default_factory=dict)


def _open(path: str, header_only: bool):
    """Open ``path`` with the OpenEXR package; every failure becomes one clear error."""
    OpenEXR = _openexr()
    with open(path, "rb"):  # OSError (FileNotFoundError, PermissionError...) as it is
        pass
    if os.path.getsize(path) == 0:
        raise ValueError(f"{path}: empty file, not an OpenEXR file")
    if not OpenEXR.isOpenExrFile(path):
        raise ValueError(f"{path}: not an OpenEXR file (bad magic number)")
    # The package reports a part whose pixels it cannot read by printing a warning (to
    # sys.stdout) and leaving the part out; catch that text and turn it into the error.  (While
    # a file is read, other threads' prints go to the same buffer: Starbow reads on the main
    # thread.  The library's C core also reports such errors on stderr, out of Python's reach.)
    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said):
            f = OpenEXR.File(path, separate_channels=True, header_only=header_only)
    except Exception as exc:  # noqa: BLE001 - the bindings raise RuntimeError, IndexError...
        raise _corrupt(path, str(exc)) from None
    problem = said.getvalue().strip()
    if problem:
        raise _corrupt(path, problem.splitlines()[0].replace("Warning: ", ""))
    if not f.parts:
        raise _corrupt(path, "no readable part")
    return f


def _corrupt(path: str, detail: str) -> ValueError:
    detail = " ".join(detail.replace(path, "").split()).strip(": ") or "unreadable"
    return ValueError(f"{path}: truncated or corrupt OpenEXR file ({detail})")


def _decode_header(raw: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _from_openexr(v) for k, v in raw.items()}


def read_exr_header(path: str | os.PathLike, *, all_parts: bool = False):
    """Read only the header(s) of an EXR file (no pixel data is decoded).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    all_parts : bool, default False
        Return a list with every part's attributes instead of the first part's.

    Returns
    -------
    dict or list of dict
        Decoded attributes, as in :func:`read_exr`, except that ``'channels'`` maps each name
        to ``None``: the OpenEXR package reports pixel types only with the pixels.

    Raises
    ------
    OSError
        The file cannot be opened.
    ValueError
        Not an OpenEXR file, or the header is corrupt or truncated.
    """
    path = os.fspath(path)
    f = _open(path, header_only=True)
    out = [_decode_header(f.header(i)) for i in range(len(f.parts))]
    return out if all_parts else out[0]


def read_exr_parts(path: str | os.PathLike, *, keep_dtype: bool = False) -> list[ExrPart]:
    """Read every part of an EXR file.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    keep_dtype : bool, default False
        Return channels in their stored dtype (float16, float32, uint32) instead of float32.

    Returns
    -------
    list of ExrPart
        In file order; channel names exactly as stored.

    Raises
    ------
    OSError
        The file cannot be opened.
    ValueError
        Not an OpenEXR file, truncated or corrupt, deep, or with subsampled channels.
    """
    path = os.fspath(path)
    n_parts = len(_open(path, header_only=True).parts)
    f = _open(path, header_only=False)
    if len(f.parts) != n_parts:
        raise _corrupt(path, f"{n_parts - len(f.parts)} of {n_parts} parts unreadable")
    parts = []
    for index, part in enumerate(f.parts):
        where = f"part {index}: " if n_parts > 1 else ""
        attrs = _decode_header(part.header)
        if "deep" in str(attrs.get("type", "")):
            raise ValueError(f"{path}: {where}deep OpenEXR images are not supported")
        (xmin, ymin), (xmax, ymax) = attrs["dataWindow"]
        shape = (ymax - ymin + 1, xmax - xmin + 1)
        attrs.setdefault("channels", {})
        channels = {}
        for cname, ch in part.channels.items():
            if ch.xSampling != 1 or ch.ySampling != 1:
                raise ValueError(f"{path}: {where}channel {cname!r} is subsampled "
                                 f"({ch.xSampling}x{ch.ySampling}); not supported")
            px = ch.pixels
            if not isinstance(px, np.ndarray) or px.shape != shape:
                raise _corrupt(path, f"{where}channel {cname!r} has no pixels of the data "
                                     f"window {shape[1]}x{shape[0]}")
            attrs["channels"][cname] = _DTYPE_NAMES.get(px.dtype, str(px.dtype))
            channels[cname] = px if keep_dtype else px.astype(np.float32, copy=False)
        if set(channels) != set(attrs["channels"]):
            raise _corrupt(path, f"{where}channels missing")
        name = attrs.get("name")
        parts.append(ExrPart(name=name, channels=channels, attributes=attrs))
    return parts


def read_exr(
    path: str | os.PathLike, *, keep_dtype: bool = False
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read an OpenEXR file (single- or multi-part) into numpy arrays.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    keep_dtype : bool, default False
        Return channels in their stored dtype (float16, float32, uint32) instead of float32.

    Returns
    -------
    channels : dict of str to numpy.ndarray
        Channel name -> ``(height, width)`` array of the data window, **row 0 = top**.
        float32 unless ``keep_dtype``.  For multi-part files (what Blender 5 writes for
        ``OPEN_EXR_MULTILAYER``) all parts are merged; a channel name that does not already start
        with ``'<part name>.'`` gets that prefix (Blender's names already carry it, so they come
        out unchanged, e.g. ``'ViewLayer.Combined.R'``).
    attributes : dict
        The first part's header attributes, decoded: strings -> str, int -> int,
        float/double -> float, vectors and matrices -> (nested) tuples, boxes ->
        ``((xmin, ymin), (xmax, ymax))``, string/float vectors -> lists, ``'compression'`` ->
        lower-case name (``'zip'``), ``'lineOrder'`` -> ``'increasing_y'``..., ``'type'`` ->
        ``'scanlineimage'``..., ``'channels'`` -> {name: 'half' | 'float' | 'uint'} (of that
        part).  Other types as the OpenEXR package returns them.  Use :func:`read_exr_parts`
        for every part's header.

    Raises
    ------
    OSError
        The file cannot be opened (e.g. :class:`FileNotFoundError`).
    ValueError
        Not an OpenEXR file, truncated or corrupt, deep, or with subsampled channels (one line
        starting with the path).
    """
    path = os.fspath(path)
    parts = read_exr_parts(path, keep_dtype=keep_dtype)
    multipart = len(parts) > 1
    merged: dict[str, np.ndarray] = {}
    for part in parts:
        for cname, arr in part.channels.items():
            key = cname
            if multipart and part.name and not cname.startswith(part.name + "."):
                key = f"{part.name}.{cname}"
            if key in merged:
                raise ValueError(f"{path}: channel name {key!r} occurs in more than one part")
            merged[key] = arr
    return merged, parts[0].attributes


# --------------------------------------------------------------------------------------------
# Pass grouping
# --------------------------------------------------------------------------------------------

_COMPONENT_ORDER = {"R": 0, "G": 1, "B": 2, "A": 3, "X": 0, "Y": 1, "Z": 2, "W": 3, "U": 0, "V": 1}


def _component_key(comp: str) -> tuple[int, str]:
    return (_COMPONENT_ORDER.get(comp.upper(), 10), comp)


def group_passes(
    channels: Mapping[str, np.ndarray], *, with_components: bool = False
) -> dict[str, np.ndarray] | dict[str, tuple[np.ndarray, list[str]]]:
    """Group ``'Layer.Pass.C'`` channels into per-pass ``(H, W, C)`` arrays.

    The pass name is everything before the last dot (``'ViewLayer.Combined'``); a channel
    without a dot belongs to the pass ``''``.  Components are ordered R, G, B, A / X, Y, Z, W /
    U, V (case-insensitive); any others follow, alphabetically.

    Parameters
    ----------
    channels : mapping of str to numpy.ndarray
        As returned by :func:`read_exr`.
    with_components : bool, default False
        Return ``(array, component_names)`` per pass instead of the array alone.

    Returns
    -------
    dict
        Pass name -> stacked ``(H, W, C)`` array (float32 if the inputs are), in that order.
    """
    groups: dict[str, list[tuple[str, np.ndarray]]] = {}
    for name, arr in channels.items():
        pass_name, dot, comp = name.rpartition(".")
        if not dot:
            pass_name, comp = "", name
        groups.setdefault(pass_name, []).append((comp, arr))
    out: dict = {}
    for pass_name, items in groups.items():
        items.sort(key=lambda it: _component_key(it[0]))
        stacked = np.stack([a for _, a in items], axis=-1)
        out[pass_name] = (stacked, [c for c, _ in items]) if with_components else stacked
    return out


_DEFAULT_COMPONENTS = {1: "V", 2: "XY", 3: "RGB", 4: "RGBA"}


def ungroup_passes(
    passes: Mapping[str, np.ndarray], components: Mapping[str, str] | None = None
) -> dict[str, np.ndarray]:
    """Split per-pass ``(H, W, C)`` (or ``(H, W)``) arrays into named 2-D channels.

    The inverse of :func:`group_passes`: ``{'Starbow.Combined': rgba}`` ->
    ``{'Starbow.Combined.R': ..., '.G', '.B', '.A'}``, ready for :func:`write_exr`.

    Parameters
    ----------
    passes : mapping of str to numpy.ndarray
        Pass name (``'Layer.Pass'``) -> ``(H, W, C)`` array, C in 1..4, or a 2-D array (one
        channel).
    components : mapping of str to str, optional
        Pass name -> component letters, e.g. ``{'Starbow.Vector': 'XYZ'}``.  Defaults by channel
        count: 1 -> ``'V'``, 2 -> ``'XY'``, 3 -> ``'RGB'``, 4 -> ``'RGBA'``.

    Returns
    -------
    dict of str to numpy.ndarray
        Channel name -> ``(H, W)`` array (views of the inputs).
    """
    out: dict[str, np.ndarray] = {}
    for pass_name, arr in passes.items():
        arr = np.asarray(arr)
        if arr.ndim == 2:
            arr = arr[..., None]
        if arr.ndim != 3:
            raise ValueError(f"pass {pass_name!r} must be (H, W) or (H, W, C), got {arr.shape}")
        comps = (components or {}).get(pass_name) or _DEFAULT_COMPONENTS.get(arr.shape[2])
        if comps is None or len(comps) != arr.shape[2]:
            raise ValueError(f"pass {pass_name!r}: give {arr.shape[2]} component names")
        for i, c in enumerate(comps):
            out[f"{pass_name}.{c}" if pass_name else c] = arr[..., i]
    return out
