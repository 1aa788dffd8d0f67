# SPDX-License-Identifier: GPL-3.0-or-later
"""OpenEXR reader and writer in pure Python (numpy + zlib + struct).

Blender's bundled Python ships numpy but not the ``OpenEXR`` package, so Starbow reads the
EXRs Blender renders and writes its own multilayer radiance maps with this module.

Scope
-----
* **Write**: single-part scanline files; compression ``'none'``, ``'zips'`` (1 scan line per
  block) or ``'zip'`` (16 scan lines per block); pixel types ``'half'``, ``'float'`` (and
  ``'uint'``); typed header attributes.  Writes are atomic: the data goes to a temporary file in
  the target's directory that is then renamed over the target (:func:`os.replace`), so a reader
  never sees a half-written file and a failed write leaves neither the target nor the
  temporary file behind.
* **Read**: single-part and multi-part *scanline* files with compression NONE, RLE, ZIPS or
  ZIP and pixel types HALF, FLOAT and UINT.  Other compressions (PIZ, PXR24, B44, B44A, DWAA,
  DWAB, HTJ2K, ZSTD...) raise a :class:`ValueError` that names the compression; tiled and deep
  files raise a :class:`ValueError` as well.  Subsampled channels (x/y sampling other than 1)
  are not supported.

Image orientation
-----------------
Arrays are indexed ``[row, column]`` with **row 0 = the top of the image** (the first scan
line of the data window, the smallest y in EXR's y-down pixel space) and column 0 = the left
edge.  This is how every EXR viewer shows the file and how Blender writes its renders.
Blender's ``bpy.types.Image.pixels`` is the other way up (row 0 = bottom, flat RGBA): convert
with :func:`from_blender_pixels` and :func:`to_blender_pixels`.

Channel names and Blender
-------------------------
Blender's multilayer convention is ``'<Layer>.<Pass>.<Channel>'`` with a one-letter channel
(``R G B A``, ``X Y Z W``, ``U V``...), e.g. ``'Starbow.Combined.R'`` or ``'Starbow.T5900.G'``.
A single-part file written here with such names is loaded by Blender as a ``'MULTILAYER'``
image: render layer ``Starbow``, one pass per ``<Pass>``, and a compositor Image node gets one
output socket per pass.  Two-part names (``'T5900.G'``) also load as multilayer, as passes of
a layer with an empty name.

Blender 5.0 itself writes ``OPEN_EXR_MULTILAYER`` renders as **multi-part** files: one part per
pass, the part named ``'<ViewLayer>.<Pass>'`` and its channels carrying the full names
(``'ViewLayer.Combined.R'``...).  :func:`read_exr` merges all parts into one dict; a channel
whose name does not already start with ``'<part name>.'`` is prefixed with it, so names are
unique across parts.  With ``color_depth = '16'`` the colour passes (Combined, Noisy Image)
are HALF while data passes (Depth, Normal, value AOVs) stay FLOAT.  Its plain ``OPEN_EXR``
output is a single part with channels ``A B G R`` (and an empty ``name`` attribute).  The
``image_settings.exr_codec`` names are ``NONE ZIP PIZ DWAA DWAB ZIPS RLE PXR24 B44 B44A``;
have Blender write ``'ZIP'`` (or NONE/ZIPS/RLE) for files this module reads.

In bpy, ``bpy.data.images.load(path)`` is lazy: ``image.type`` reads ``'IMAGE'`` until the
file is actually loaded (e.g. by reading ``image.size``), then ``'MULTILAYER'``.

Arrays always cover the data window (``attributes['dataWindow']``, ``((xmin, ymin), (xmax,
ymax))``, inclusive); the files written here have data window = display window with origin
(0, 0).  Large images are encoded/decoded block-parallel in threads (zlib and numpy release
the GIL).
"""

from __future__ import annotations

import math
import os
import secrets
import struct
import threading
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

__all__ = [
    "Attribute",
    "ExrPart",
    "write_exr",
    "read_exr",
    "read_exr_parts",
    "read_exr_header",
    "group_passes",
    "ungroup_passes",
    "from_blender_pixels",
    "to_blender_pixels",
]

MAGIC = 20000630
_MAGIC_BYTES = struct.pack("<i", MAGIC)

_FLAG_TILED = 0x200
_FLAG_LONG_NAMES = 0x400
_FLAG_DEEP = 0x800
_FLAG_MULTIPART = 0x1000

#: EXR compression ids -> lower-case names (as used by :func:`write_exr` and in the
#: ``'compression'`` attribute returned by the readers).
COMPRESSION_NAMES = {
    0: "none",
    1: "rle",
    2: "zips",
    3: "zip",
    4: "piz",
    5: "pxr24",
    6: "b44",
    7: "b44a",
    8: "dwaa",
    9: "dwab",
    10: "htj2k256",
    11: "htj2k32",
    12: "lj2k",
    13: "zstd",
}
_COMPRESSION_IDS = {name: cid for cid, name in COMPRESSION_NAMES.items()}
_READABLE_COMPRESSIONS = {0: 1, 1: 1, 2: 1, 3: 16}  # id -> scan lines per chunk
_WRITABLE_COMPRESSIONS = ("none", "zips", "zip")

_LINE_ORDERS = {0: "increasing_y", 1: "decreasing_y", 2: "random_y"}

# EXR pixel type id -> (name, little-endian numpy dtype)
_PIXEL_TYPES = {
    0: ("uint", np.dtype("<u4")),
    1: ("half", np.dtype("<f2")),
    2: ("float", np.dtype("<f4")),
}
_PIXEL_TYPE_IDS = {name: pid for pid, (name, _) in _PIXEL_TYPES.items()}

# Attributes the writer itself produces from the image; callers may not set them.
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

_PARALLEL_MIN_BYTES = 1 << 20  # use threads once the raw image is at least this big


# --------------------------------------------------------------------------------------------
# Attributes
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Attribute:
    """A header attribute value with an explicit EXR type.

    Use it where the type inferred by :func:`write_exr` is not the one wanted, e.g.
    ``Attribute('v3f', (0.0, 1.0, 2.0))`` or ``Attribute('float', 0.5)``.

    Parameters
    ----------
    type : str
        An EXR attribute type name: ``'string'``, ``'int'``, ``'float'``, ``'double'``,
        ``'v2i'``, ``'v2f'``, ``'v2d'``, ``'v3i'``, ``'v3f'``, ``'v3d'``, ``'box2i'``,
        ``'box2f'``, ``'m33f'``, ``'m33d'``, ``'m44f'``, ``'m44d'``, ``'stringvector'``,
        ``'floatvector'``, ``'rational'``, ``'chromaticities'``, ``'timecode'``,
        ``'keycode'``, ``'compression'``, ``'lineOrder'``, ``'envmap'``.
    value : object
        The value; vectors and matrices as (nested) sequences or arrays, boxes as
        ``((xmin, ymin), (xmax, ymax))``.
    """

    type: str
    value: Any


# type name -> struct format for fixed-size numeric attribute types
_FIXED_FORMATS = {
    "int": "<i", "float": "<f", "double": "<d",
    "v2i": "<2i", "v2f": "<2f", "v2d": "<2d",
    "v3i": "<3i", "v3f": "<3f", "v3d": "<3d",
    "box2i": "<4i", "box2f": "<4f",
    "m33f": "<9f", "m33d": "<9d", "m44f": "<16f", "m44d": "<16d",
    "chromaticities": "<8f", "rational": "<iI", "timecode": "<II", "keycode": "<7i",
    "compression": "<B", "lineOrder": "<B", "envmap": "<B", "deepImageState": "<B",
    "tiledesc": "<IIB",
}


def _decode_attribute(type_name: str, data: bytes) -> Any:
    """Decode one attribute value from its bytes (unknown types come back as ``bytes``)."""
    if type_name == "string":
        return data.decode("utf-8", errors="replace")
    if type_name == "chlist":
        return _decode_chlist(data)
    if type_name == "stringvector":
        out, pos = [], 0
        while pos < len(data):
            (n,) = struct.unpack_from("<i", data, pos)
            if n < 0 or pos + 4 + n > len(data):
                raise ValueError("corrupt stringvector attribute")
            out.append(data[pos + 4:pos + 4 + n].decode("utf-8", errors="replace"))
            pos += 4 + n
        return out
    if type_name == "floatvector":
        return [float(v) for v in np.frombuffer(data, "<f4", len(data) // 4)]
    fmt = _FIXED_FORMATS.get(type_name)
    if fmt is None or struct.calcsize(fmt) != len(data):
        return bytes(data)
    vals = struct.unpack(fmt, data)
    if type_name in ("int", "float", "double"):
        return vals[0]
    if type_name == "compression":
        return COMPRESSION_NAMES.get(vals[0], vals[0])
    if type_name == "lineOrder":
        return _LINE_ORDERS.get(vals[0], vals[0])
    if type_name in ("envmap", "deepImageState"):
        return vals[0]
    if type_name in ("box2i", "box2f"):
        return (vals[0:2], vals[2:4])
    if type_name in ("m33f", "m33d"):
        return tuple(vals[i:i + 3] for i in range(0, 9, 3))
    if type_name in ("m44f", "m44d"):
        return tuple(vals[i:i + 4] for i in range(0, 16, 4))
    return vals


def _decode_chlist(data: bytes) -> dict[str, dict[str, Any]]:
    chans: dict[str, dict[str, Any]] = {}
    pos = 0
    while True:
        end = data.index(b"\0", pos)
        if end == pos:
            return chans
        name = data[pos:end].decode("utf-8", errors="replace")
        ptype, plinear, xs, ys = struct.unpack_from("<iB3xii", data, end + 1)
        chans[name] = {"type": ptype, "p_linear": bool(plinear), "x_sampling": xs,
                       "y_sampling": ys}
        pos = end + 1 + 16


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
    if isinstance(value, (bool, np.bool_)):
        return Attribute("int", int(value))
    if isinstance(value, (int, np.integer)):
        return Attribute("int", int(value))
    if isinstance(value, np.float32):
        return Attribute("float", float(value))
    if isinstance(value, (float, np.floating)):
        return Attribute("double", float(value))
    if isinstance(value, (list, tuple, np.ndarray)):
        if len(value) == 0:
            raise ValueError(f"attribute {name!r}: cannot infer the type of an empty sequence; "
                             "wrap it in Attribute(type, value)")
        if all(isinstance(v, str) for v in value):
            return Attribute("stringvector", list(value))
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"attribute {name!r}: unsupported value {value!r}")
        single = arr.dtype == np.float32
        if arr.dtype.kind in "biu":
            kind = "i"
        else:
            kind = "f" if single else "d"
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


def _encode_attribute(name: str, attr: Attribute) -> bytes:
    """Serialise ``name`` + type + size + value."""
    t = attr.type
    v = attr.value
    try:
        if t == "string":
            data = str(v).encode("utf-8")
        elif t == "stringvector":
            data = b"".join(struct.pack("<i", len(s)) + s
                            for s in (str(x).encode("utf-8") for x in v))
        elif t == "floatvector":
            data = np.asarray(v, dtype="<f4").reshape(-1).tobytes()
        elif t == "compression":
            data = struct.pack("<B", _COMPRESSION_IDS[v] if isinstance(v, str) else int(v))
        elif t == "lineOrder":
            rev = {n: i for i, n in _LINE_ORDERS.items()}
            data = struct.pack("<B", rev[v] if isinstance(v, str) else int(v))
        elif t in _FIXED_FORMATS:
            fmt = _FIXED_FORMATS[t]
            flat = np.asarray(v, dtype=object).reshape(-1).tolist() if not np.isscalar(v) else [v]
            if fmt[-1] in "iIB" and t not in ("rational",):
                flat = [int(x) for x in flat]
            elif t == "rational":
                flat = [int(flat[0]), int(flat[1])]
            else:
                flat = [float(x) for x in flat]
            data = struct.pack(fmt, *flat)
        else:
            raise ValueError(f"unknown attribute type {t!r}")
    except (struct.error, TypeError, ValueError, KeyError, OverflowError) as exc:
        raise ValueError(f"attribute {name!r}: cannot encode {v!r} as {t!r} ({exc})") from None
    return _name_bytes(name, "attribute name") + _name_bytes(t, "attribute type") + \
        struct.pack("<i", len(data)) + data


def _name_bytes(name: str, what: str) -> bytes:
    b = name.encode("utf-8")
    if not b or b"\0" in b or len(b) > 255:
        raise ValueError(f"invalid {what} {name!r}: must be 1-255 UTF-8 bytes without NUL")
    return b + b"\0"


# --------------------------------------------------------------------------------------------
# Byte transforms shared by ZIP, ZIPS and RLE
# --------------------------------------------------------------------------------------------

class _Scratch:
    """Per-call, per-thread reusable byte buffers.

    Fresh multi-megabyte allocations per block cost page faults (and, with threads, contention
    on them) that can outweigh the actual work; each worker thread reuses its own buffers.
    """

    def __init__(self) -> None:
        self._bufs: dict[tuple[int, str], np.ndarray] = {}

    def get(self, key: str, n: int) -> np.ndarray:
        k = (threading.get_ident(), key)
        buf = self._bufs.get(k)
        if buf is None or buf.size < n:
            buf = np.empty(n, np.uint8)
            self._bufs[k] = buf
        return buf[:n]


def _interleave_predict(raw: np.ndarray, t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """EXR's pre-compression transform: split even/odd bytes, then delta-encode (+128).

    ``t`` and ``p`` are scratch buffers of ``raw.size`` bytes; the result is ``p``.
    """
    n = raw.size
    half = (n + 1) // 2
    t[:half] = raw[0::2]
    t[half:] = raw[1::2]
    p[:1] = t[:1]
    np.subtract(t[1:], t[:-1], out=p[1:])
    p[1:] += np.uint8(128)
    return p


def _unpredict_deinterleave(packed: np.ndarray, out: np.ndarray, d: np.ndarray) -> None:
    """Invert :func:`_interleave_predict` into ``out`` (``d``: scratch of the same size)."""
    n = packed.size
    half = (n + 1) // 2
    np.subtract(packed, np.uint8(128), out=d)
    d[:1] = packed[:1]
    np.cumsum(d, dtype=np.uint8, out=d)
    out[0::2] = d[:half]
    out[1::2] = d[half:]


def _rle_decode(data: memoryview, expected: int) -> bytes:
    """Undo OpenEXR's byte-run-length coding (before the predictor/interleave step)."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        c = data[i]
        if c >= 128:  # signed count < 0: -count literal bytes follow
            cnt = 256 - c
            if i + 1 + cnt > n:
                raise ValueError("corrupt RLE data")
            out += data[i + 1:i + 1 + cnt]
            i += 1 + cnt
        else:  # count + 1 copies of the next byte
            if i + 1 >= n:
                raise ValueError("corrupt RLE data")
            out += bytes(data[i + 1:i + 2]) * (c + 1)
            i += 2
        if len(out) > expected:
            raise ValueError("corrupt RLE data (too long)")
    if len(out) != expected:
        raise ValueError("corrupt RLE data (too short)")
    return bytes(out)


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
    zip_level: int = 4,
    fsync: bool = True,
) -> None:
    """Write a single-part scanline OpenEXR file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Target file.  Its directory must exist.  An existing file is replaced only once the new
        one is complete.
    channels : mapping of str to numpy.ndarray
        Channel name -> 2-D array ``(height, width)``; all the same shape, **row 0 = top of the
        image**.  Any real numeric dtype; NaN, inf and negative values are stored as they are
        (for ``'half'``, values beyond +-65504 become +-inf).  Names are stored in the sorted
        (byte-wise) order EXR requires.  Use ``'Layer.Pass.C'`` names (e.g.
        ``'Starbow.Combined.R'``) for a file that Blender loads as a multilayer image.
    attributes : mapping of str to object, optional
        Extra header attributes.  Types are inferred: ``str`` -> string, ``int``/``bool`` ->
        int, Python ``float``/``numpy.float64`` -> double (exact round trip),
        ``numpy.float32`` -> float, 2/3-sequences -> v2i/v3i (all ints) or v2d/v3d, a float32
        array of 2/3 -> v2f/v3f, 3x3/4x4 -> m33/m44, other 1-D numeric sequences -> floatvector
        (float32), sequences of str -> stringvector.  Wrap a value in :class:`Attribute` to
        choose the type (e.g. ``Attribute('v3f', pos)``).  ``displayWindow``,
        ``pixelAspectRatio``, ``screenWindowCenter`` and ``screenWindowWidth`` may be
        overridden; ``channels``, ``compression``, ``dataWindow``, ``lineOrder``, ``type``,
        ``name``, ``chunkCount``, ``tiles`` may not.
    compression : {'zip', 'zips', 'none'}
        ``'zip'``: zlib over blocks of 16 scan lines; ``'zips'``: one scan line per block;
        ``'none'``: raw.  (The EXR byte interleave + delta predictor is applied before zlib.)
    pixel_type : {'float', 'half', 'uint'} or mapping of str to str
        Storage type for all channels, or per channel name (missing names default to
        ``'float'``).  ``'uint'`` needs integer data in [0, 2**32).
    zip_level : int, default 4
        zlib level (OpenEXR's own default is 4).
    fsync : bool, default True
        Flush the temporary file to disk before the rename (crash-safe replacement).

    Raises
    ------
    ValueError
        Bad channel names/shapes/types, unknown compression or pixel type, or an attribute that
        cannot be encoded.  Nothing is written in that case.
    OSError
        The file cannot be created or written; no temporary file is left behind.
    """
    path = os.fspath(path)
    comp = str(compression).lower()
    if comp not in _WRITABLE_COMPRESSIONS:
        raise ValueError(f"unsupported compression {compression!r} for writing; "
                         f"use one of {_WRITABLE_COMPRESSIONS}")
    comp_id = _COMPRESSION_IDS[comp]
    lines_per_block = 16 if comp == "zip" else 1

    if isinstance(zip_level, bool) or not isinstance(zip_level, int) or \
            not -1 <= zip_level <= 9:
        raise ValueError(f"zip_level must be an int from -1 to 9, got {zip_level!r}")
    if not channels:
        raise ValueError("write_exr needs at least one channel")
    if isinstance(pixel_type, Mapping):
        unknown = set(pixel_type) - set(channels)
        if unknown:
            raise ValueError(f"pixel_type names channels that are not given: {sorted(unknown)}")
    shape = None
    converted: dict[str, np.ndarray] = {}
    for name in sorted(channels, key=lambda s: str(s).encode("utf-8")):
        if not isinstance(name, str):
            raise ValueError(f"channel names must be str, got {name!r}")
        _name_bytes(name, "channel name")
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
        if ptype not in _PIXEL_TYPE_IDS:
            raise ValueError(f"unknown pixel type {ptype!r} for channel {name!r}; "
                             "use 'half', 'float' or 'uint'")
        converted[name] = _convert_channel(name, arr, ptype)
    assert shape is not None
    height, width = shape

    header_attrs: dict[str, Attribute] = {
        "channels": Attribute("chlist", None),
        "compression": Attribute("compression", comp_id),
        "dataWindow": Attribute("box2i", ((0, 0), (width - 1, height - 1))),
        "displayWindow": Attribute("box2i", ((0, 0), (width - 1, height - 1))),
        "lineOrder": Attribute("lineOrder", 0),
        "pixelAspectRatio": Attribute("float", 1.0),
        "screenWindowCenter": Attribute("v2f", (0.0, 0.0)),
        "screenWindowWidth": Attribute("float", 1.0),
    }
    for key, value in (attributes or {}).items():
        if not isinstance(key, str):
            raise ValueError(f"attribute names must be str, got {key!r}")
        if key in _STRUCTURAL:
            raise ValueError(f"attribute {key!r} is set by write_exr and cannot be given")
        header_attrs[key] = _infer_attribute(key, value)

    long_names = False
    chunks_hdr = []
    for key in sorted(header_attrs, key=lambda s: s.encode("utf-8")):
        attr = header_attrs[key]
        if len(key.encode("utf-8")) > 31 or len(attr.type.encode("utf-8")) > 31:
            long_names = True
        if key == "channels":
            chunks_hdr.append(_encode_chlist(converted))
        else:
            chunks_hdr.append(_encode_attribute(key, attr))
    if any(len(n.encode("utf-8")) > 31 for n in converted):
        long_names = True
    version = 2 | (_FLAG_LONG_NAMES if long_names else 0)
    header = _MAGIC_BYTES + struct.pack("<i", version) + b"".join(chunks_hdr) + b"\0"

    # Encode the scan-line blocks.
    line_bytes = width * sum(a.dtype.itemsize for a in converted.values())
    arrays = list(converted.values())
    n_blocks = math.ceil(height / lines_per_block)

    scratch = _Scratch()

    def encode(block: int) -> bytes | np.ndarray:
        y0 = block * lines_per_block
        y1 = min(height, y0 + lines_per_block)
        size = (y1 - y0) * line_bytes
        if comp == "none":
            buf = np.empty((y1 - y0, line_bytes), np.uint8)
        else:
            buf = scratch.get("lines", size).reshape(y1 - y0, line_bytes)
        col = 0
        for a in arrays:
            nb = width * a.dtype.itemsize
            buf[:, col:col + nb] = a[y0:y1].view(np.uint8).reshape(y1 - y0, nb)
            col += nb
        raw = buf.reshape(-1)
        if comp == "none":
            return raw
        pre = _interleave_predict(raw, scratch.get("t", size), scratch.get("p", size))
        packed = zlib.compress(pre, zip_level)
        return packed if len(packed) < size else raw.tobytes()

    blocks = _map(encode, range(n_blocks), height * line_bytes)

    table_pos = len(header)
    offsets = np.empty(n_blocks, "<u8")
    pos = table_pos + 8 * n_blocks
    for i, b in enumerate(blocks):
        offsets[i] = pos
        pos += 8 + len(b) if isinstance(b, bytes) else 8 + b.nbytes

    def write_to(f) -> None:
        f.write(header)
        f.write(offsets.tobytes())
        for i, b in enumerate(blocks):
            size = len(b) if isinstance(b, bytes) else b.nbytes
            f.write(struct.pack("<ii", i * lines_per_block, size))
            f.write(b)

    _atomic_write(path, write_to, fsync)


def _convert_channel(name: str, arr: np.ndarray, ptype: str) -> np.ndarray:
    """Convert a channel to its little-endian storage dtype, C-contiguous."""
    if ptype == "uint":
        if arr.dtype.kind == "f":
            raise ValueError(f"channel {name!r}: 'uint' storage needs integer data, "
                             f"got {arr.dtype}")
        if arr.size and (arr.min() < 0 or arr.max() > 0xFFFFFFFF):
            raise ValueError(f"channel {name!r}: values out of range for 'uint'")
        return np.ascontiguousarray(arr, dtype="<u4")
    dtype = "<f2" if ptype == "half" else "<f4"
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(arr, dtype=dtype)


def _encode_chlist(converted: Mapping[str, np.ndarray]) -> bytes:
    body = bytearray()
    for name, arr in converted.items():
        pid = {"<u4": 0, "<f2": 1, "<f4": 2}[arr.dtype.str]
        body += _name_bytes(name, "channel name")
        body += struct.pack("<iB3xii", pid, 0, 1, 1)
    body += b"\0"
    return b"channels\0chlist\0" + struct.pack("<i", len(body)) + bytes(body)


def _atomic_write(path: str, write_to, fsync: bool) -> None:
    """Write via a temporary sibling file and :func:`os.replace`; never leave debris."""
    directory = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    while True:
        tmp = os.path.join(directory, f".{base}.{secrets.token_hex(6)}.tmp")
        try:
            # 0o666 so the umask applies as for any normally created file.
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                         0o666)
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(fd, "wb") as f:
            write_to(f)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
        if fsync and hasattr(os, "O_DIRECTORY"):
            _fsync_directory(directory)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _fsync_directory(directory: str) -> None:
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


def _map(func, items: Iterable[int], total_bytes: int) -> list:
    """Run ``func`` over ``items`` with threads for big images (zlib/numpy release the GIL)."""
    items = list(items)
    workers = min(len(items), os.cpu_count() or 1, 16)
    if total_bytes < _PARALLEL_MIN_BYTES or workers < 2:
        return [func(i) for i in items]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(func, items))


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------

@dataclass
class ExrPart:
    """One part of an EXR file as returned by :func:`read_exr_parts`.

    Attributes
    ----------
    name : str or None
        The part's ``name`` attribute (``None`` for single-part files without one).
    channels : dict of str to numpy.ndarray
        Channel name (exactly as stored) -> ``(height, width)`` array, row 0 = top.
    attributes : dict
        All header attributes, decoded (see :func:`read_exr`).
    attribute_types : dict of str to str
        Attribute name -> EXR type name (``'string'``, ``'v3f'``...).
    """

    name: str | None
    channels: dict[str, np.ndarray] = field(default_factory=dict)
    attributes: dict[str, Any] = field(default_factory=dict)
    attribute_types: dict[str, str] = field(default_factory=dict)


class _Truncated(Exception):
    """Internal: the buffer ended inside the headers."""


def _parse_headers(buf: bytes) -> tuple[list[tuple[dict, dict]], int, int]:
    """Parse magic, version and all headers.

    Returns
    -------
    headers : list of (attributes, attribute_types)
    pos : int
        Offset of the first offset table.
    flags : int
        The version field.
    """
    n = len(buf)
    if n == 0:
        raise ValueError("empty file, not an OpenEXR file")
    if n < 8:
        if bytes(buf[:4]) != _MAGIC_BYTES[:len(buf[:4])]:
            raise ValueError("not an OpenEXR file (bad magic number)")
        raise _Truncated
    if bytes(buf[:4]) != _MAGIC_BYTES:
        raise ValueError("not an OpenEXR file (bad magic number)")
    (flags,) = struct.unpack_from("<i", buf, 4)
    if flags & 0xFF != 2:
        raise ValueError(f"unsupported OpenEXR version {flags & 0xFF}")
    if flags & _FLAG_DEEP:
        raise ValueError("deep OpenEXR files are not supported")
    multipart = bool(flags & _FLAG_MULTIPART)
    if flags & _FLAG_TILED and not multipart:
        raise ValueError("tiled OpenEXR files are not supported (scan-line files only)")
    raw = buf
    pos = 8
    headers = []
    while True:
        if pos >= n:
            raise _Truncated
        if raw[pos] == 0:  # end of header (single part) / end of header list (multi-part)
            pos += 1
            if not multipart and not headers:
                headers.append(({}, {}))
            break
        attrs: dict[str, Any] = {}
        types: dict[str, str] = {}
        while True:
            if pos >= n:
                raise _Truncated
            if raw[pos] == 0:
                pos += 1
                break
            try:
                e1 = raw.index(b"\0", pos, pos + 256)
                e2 = raw.index(b"\0", e1 + 1, e1 + 257)
            except ValueError:
                if n - pos < 600:
                    raise _Truncated from None
                raise ValueError("corrupt OpenEXR header (attribute name too long)") from None
            if e2 + 5 > n:
                raise _Truncated
            aname = raw[pos:e1].decode("utf-8", errors="replace")
            atype = raw[e1 + 1:e2].decode("utf-8", errors="replace")
            (size,) = struct.unpack_from("<i", raw, e2 + 1)
            if size < 0:
                raise ValueError(f"corrupt OpenEXR header (attribute {aname!r} size {size})")
            start = e2 + 5
            if start + size > n:
                raise _Truncated
            try:
                attrs[aname] = _decode_attribute(atype, raw[start:start + size])
            except (struct.error, ValueError) as exc:
                raise ValueError(f"corrupt OpenEXR attribute {aname!r} ({exc})") from None
            types[aname] = atype
            pos = start + size
        headers.append((attrs, types))
        if not multipart:
            break
    return headers, pos, flags


def _read_file(path: str) -> bytes:
    with open(path, "rb") as f:
        return f.read()


def _describe(path: str, msg: str) -> ValueError:
    return ValueError(f"{path}: {msg}")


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
        Decoded attributes, as in :func:`read_exr`.

    Raises
    ------
    OSError
        The file cannot be opened.
    ValueError
        Not an OpenEXR file, or the header is corrupt or truncated.
    """
    path = os.fspath(path)
    size = 1 << 16
    with open(path, "rb") as f:
        while True:
            f.seek(0)
            data = f.read(size)
            try:
                headers, _, _ = _parse_headers(data)
                break
            except _Truncated:
                if len(data) < size:
                    raise _describe(path, "truncated OpenEXR file (header incomplete)") from None
                size *= 4
            except ValueError as exc:
                raise _describe(path, str(exc)) from None
    out = [_public_attributes(a) for a, _ in headers]
    return out if all_parts else out[0]


def _public_attributes(attrs: dict) -> dict:
    """Attributes as returned to callers: channel list reduced to name -> pixel type name."""
    out = dict(attrs)
    if isinstance(out.get("channels"), dict):
        out["channels"] = {
            k: _PIXEL_TYPES.get(v["type"], (v["type"],))[0] for k, v in out["channels"].items()
        }
    return out


def read_exr_parts(path: str | os.PathLike, *, keep_dtype: bool = False) -> list[ExrPart]:
    """Read every part of a scan-line EXR file.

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
        Not an OpenEXR file, truncated or corrupt, or uses an unsupported feature (the message
        names it, e.g. ``compression PIZ``).
    """
    return _read_parts(os.fspath(path), keep_dtype)[0]


def _read_parts(path: str, keep_dtype: bool) -> tuple[list[ExrPart], bool]:
    data = _read_file(path)
    try:
        return _decode_file(data, keep_dtype)
    except _Truncated:
        raise _describe(path, "truncated OpenEXR file (header incomplete)") from None
    except ValueError as exc:
        raise _describe(path, str(exc)) from None
    except (struct.error, zlib.error, IndexError, KeyError, TypeError, OverflowError) as exc:
        raise _describe(path, f"corrupt OpenEXR file ({type(exc).__name__}: {exc})") from None


def read_exr(
    path: str | os.PathLike, *, keep_dtype: bool = False
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a scan-line OpenEXR file (single- or multi-part) into numpy arrays.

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
        float32 unless ``keep_dtype``.  For multi-part files (what Blender 5.0 writes for
        ``OPEN_EXR_MULTILAYER``) all parts are merged; a channel name that does not already start
        with ``'<part name>.'`` gets that prefix (Blender's names already carry it, so they come
        out unchanged, e.g. ``'ViewLayer.Combined.R'``).
    attributes : dict
        The first part's header attributes, decoded: strings -> str, int -> int,
        float/double -> float, vectors -> tuples, boxes -> ``((xmin, ymin), (xmax, ymax))``,
        ``'compression'`` -> lower-case name (``'zip'``), ``'lineOrder'`` ->
        ``'increasing_y'``..., ``'channels'`` -> {name: 'half' | 'float' | 'uint'} (of that
        part).  Unknown attribute types come back as ``bytes``.  Use :func:`read_exr_parts` for
        every part's header.

    Raises
    ------
    OSError
        The file cannot be opened (e.g. :class:`FileNotFoundError`).
    ValueError
        Not an OpenEXR file, truncated or corrupt, tiled/deep, subsampled channels, or an
        unsupported compression (the message names it; have Blender write ZIP).
    """
    parts, multipart = _read_parts(os.fspath(path), keep_dtype)
    merged: dict[str, np.ndarray] = {}
    for part in parts:
        for cname, arr in part.channels.items():
            key = cname
            if multipart and part.name and not cname.startswith(part.name + "."):
                key = f"{part.name}.{cname}"
            if key in merged:
                raise ValueError(f"{os.fspath(path)}: channel name {key!r} occurs in more than "
                                 "one part")
            merged[key] = arr
    return merged, parts[0].attributes


def _decode_file(data: bytes, keep_dtype: bool) -> tuple[list[ExrPart], bool]:
    headers, pos, flags = _parse_headers(data)
    buf = memoryview(data)
    multipart = bool(flags & _FLAG_MULTIPART)
    n = len(buf)

    # Layout of each part and its offset table.
    layouts = []
    for index, (attrs, types) in enumerate(headers):
        where = f"part {index}: " if multipart else ""
        ptype = attrs.get("type", "scanlineimage")
        if ptype != "scanlineimage":
            raise ValueError(f"{where}part type {ptype!r} is not supported (scan-line images only)")
        for req, rtype in (("channels", "chlist"), ("compression", "compression"),
                           ("dataWindow", "box2i")):
            if req not in attrs:
                raise ValueError(f"{where}corrupt OpenEXR header (no {req!r} attribute)")
            if types[req] != rtype or isinstance(attrs[req], bytes):
                raise ValueError(f"{where}corrupt OpenEXR header ({req!r} has type "
                                 f"{types[req]!r})")
        comp = attrs["compression"]
        comp_id = _COMPRESSION_IDS.get(comp, comp) if isinstance(comp, str) else comp
        if comp_id not in _READABLE_COMPRESSIONS:
            cname = COMPRESSION_NAMES.get(comp_id, f"#{comp_id}").upper()
            raise ValueError(f"{where}compression {cname} is not supported (readable: NONE, "
                             "RLE, ZIPS, ZIP); save the EXR with ZIP compression")
        lpb = _READABLE_COMPRESSIONS[comp_id]
        (xmin, ymin), (xmax, ymax) = attrs["dataWindow"]
        width, height = xmax - xmin + 1, ymax - ymin + 1
        if width < 1 or height < 1:
            raise ValueError(f"{where}empty or invalid data window {attrs['dataWindow']}")
        chans = []
        for cname, c in attrs["channels"].items():
            if c["type"] not in _PIXEL_TYPES:
                raise ValueError(f"{where}channel {cname!r} has unknown pixel type {c['type']}")
            if c["x_sampling"] != 1 or c["y_sampling"] != 1:
                raise ValueError(f"{where}channel {cname!r} is subsampled "
                                 f"({c['x_sampling']}x{c['y_sampling']}); not supported")
            chans.append((cname, _PIXEL_TYPES[c["type"]][1]))
        n_chunks = math.ceil(height / lpb)
        if multipart:
            cc = attrs.get("chunkCount")
            if not isinstance(cc, int) or cc != n_chunks:
                raise ValueError(f"{where}chunkCount {cc!r} does not match the data window")
        if pos + 8 * n_chunks > n:
            raise ValueError("truncated OpenEXR file (offset table incomplete)")
        offsets = np.frombuffer(buf, "<u8", n_chunks, pos).astype(np.int64)
        pos += 8 * n_chunks
        line_bytes = width * sum(dt.itemsize for _, dt in chans)
        # zlib inflates at most ~1032:1 and RLE 64:1, so a data window needing far more bytes
        # than the file could hold is corruption; refuse it before allocating the pixels.
        ratio = {0: 1, 1: 64}.get(comp_id, 1100)
        if height * line_bytes > ratio * n + (1 << 16):
            raise ValueError(f"{where}corrupt OpenEXR header (data window "
                             f"{width}x{height} is too large for a {n}-byte file)")
        layouts.append(dict(attrs=attrs, types=types, comp=comp_id, lpb=lpb, ymin=ymin,
                            ymax=ymax, width=width, height=height, chans=chans,
                            offsets=offsets, line_bytes=line_bytes, where=where))

    parts: list[ExrPart] = []
    for index, lay in enumerate(layouts):
        height, lpb, line_bytes = lay["height"], lay["lpb"], lay["line_bytes"]
        where = lay["where"]
        width = lay["width"]
        seen = np.zeros(len(lay["offsets"]), bool)
        head = 12 if multipart else 8
        # Decode straight into the output arrays (float32 unless keep_dtype): no full-image
        # byte buffer, and the casts run per block in the worker threads.
        outs = [np.empty((height, width), dt.newbyteorder("=") if keep_dtype else np.float32)
                for _, dt in lay["chans"]]
        cols = []
        col = 0
        for _, dt in lay["chans"]:
            cols.append((col, col + width * dt.itemsize, dt))
            col += width * dt.itemsize

        scratch = _Scratch()

        def decode(off: int, lay=lay, scratch=scratch, seen=seen, head=head, index=index, outs=outs,
                   cols=cols) -> None:
            if off <= 0 or off + head > n:
                raise ValueError(f"{where}truncated or incomplete OpenEXR file "
                                 f"(chunk offset {off} outside the file)")
            if multipart:
                part_no, y, size = struct.unpack_from("<iii", buf, off)
                if part_no != index:
                    raise ValueError(f"{where}corrupt chunk (belongs to part {part_no})")
            else:
                y, size = struct.unpack_from("<ii", buf, off)
            rel = y - lay["ymin"]
            if rel < 0 or y > lay["ymax"] or rel % lpb:
                raise ValueError(f"{where}corrupt chunk (scan line {y})")
            block = rel // lpb
            if seen[block]:
                raise ValueError(f"{where}corrupt file (scan line {y} stored twice)")
            seen[block] = True
            nlines = min(lpb, height - rel)
            expected = nlines * line_bytes
            start = off + head
            if size < 0 or start + size > n:
                raise ValueError(f"{where}truncated OpenEXR file (chunk at scan line {y})")
            chunk = buf[start:start + size]
            if lay["comp"] == 0 or size == expected:
                if size != expected:
                    raise ValueError(f"{where}corrupt chunk at scan line {y} "
                                     f"({size} bytes, expected {expected})")
                lines = np.frombuffer(chunk, np.uint8)
            else:
                if lay["comp"] == 1:
                    raw = _rle_decode(chunk, expected)
                else:
                    d = zlib.decompressobj()
                    raw = d.decompress(chunk, expected)
                    if len(raw) != expected or d.unconsumed_tail:
                        raise ValueError(f"{where}corrupt chunk at scan line {y} (inflates to "
                                         f"{len(raw)}+ bytes, expected {expected})")
                lines = scratch.get("lines", expected)
                _unpredict_deinterleave(np.frombuffer(raw, np.uint8), lines,
                                        scratch.get("d", expected))
            lines = lines.reshape(nlines, line_bytes)
            for out, (c0, c1, dt) in zip(outs, cols):
                out[rel:rel + nlines] = lines[:, c0:c1].view(dt)

        _map(decode, lay["offsets"].tolist(), height * line_bytes)
        if not seen.all():
            raise ValueError(f"{where}incomplete OpenEXR file (missing scan-line blocks)")
        channels = {cname: out for (cname, _), out in zip(lay["chans"], outs)}
        attrs = _public_attributes(lay["attrs"])
        parts.append(ExrPart(name=attrs.get("name"), channels=channels, attributes=attrs,
                             attribute_types=dict(lay["types"])))
    return parts, multipart


# --------------------------------------------------------------------------------------------
# Pass grouping and Blender orientation helpers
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


def from_blender_pixels(pixels, width: int, height: int, channels: int = 4) -> np.ndarray:
    """Turn Blender's flat, bottom-up ``Image.pixels`` into a top-down ``(H, W, C)`` array.

    Parameters
    ----------
    pixels : array_like
        Flat float buffer, e.g. filled with ``image.pixels.foreach_get(buf)``.
    width, height : int
        ``image.size``.
    channels : int, default 4
        ``image.channels``.

    Returns
    -------
    numpy.ndarray
        float32 ``(height, width, channels)``, row 0 = top (a copy).
    """
    arr = np.asarray(pixels, dtype=np.float32).reshape(height, width, channels)
    return np.ascontiguousarray(arr[::-1])


def to_blender_pixels(image: np.ndarray) -> np.ndarray:
    """Turn a top-down ``(H, W, C)`` array into Blender's flat bottom-up pixel buffer.

    Parameters
    ----------
    image : numpy.ndarray
        ``(H, W, C)``, row 0 = top.

    Returns
    -------
    numpy.ndarray
        Flat float32 array, suitable for ``image.pixels.foreach_set(...)``.
    """
    arr = np.asarray(image, dtype=np.float32)
    if arr.ndim != 3:
        raise ValueError(f"expected an (H, W, C) array, got shape {arr.shape}")
    return np.ascontiguousarray(arr[::-1]).reshape(-1)
