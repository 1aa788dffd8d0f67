"""starbow.addon.core.exr: Starbow's layer over the OpenEXR package (atomic writes, typed
attributes, one-line errors, Blender's multilayer files), checked against files the OpenEXR
package writes and reads directly and against what Blender 5 writes and reads."""

import os
import subprocess
import sys

import numpy as np
import OpenEXR
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from starbow.addon.core import exr

OE_COMP = {
    "none": OpenEXR.NO_COMPRESSION,
    "rle": OpenEXR.RLE_COMPRESSION,
    "zips": OpenEXR.ZIPS_COMPRESSION,
    "zip": OpenEXR.ZIP_COMPRESSION,
    "piz": OpenEXR.PIZ_COMPRESSION,
    "zstd": OpenEXR.ZSTD_COMPRESSION,
    "pxr24": OpenEXR.PXR24_COMPRESSION,
    "b44": OpenEXR.B44_COMPRESSION,
    "dwaa": OpenEXR.DWAA_COMPRESSION,
}
STORE = {"half": np.float16, "float": np.float32}


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------

def nasty(shape, seed, smooth=False):
    """Random data with NaN, +-inf, negatives, zeros, denormals (or a smooth ramp + specials)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    if smooth:
        y, x = np.mgrid[0:h, 0:w].astype(np.float32)
        a = (np.sin(x / 7.0) * np.cos(y / 5.0) * 3.0 + 1.0).astype(np.float32)
    else:
        a = (rng.standard_normal(shape) * 10.0 ** rng.integers(-3, 4, shape)).astype(np.float32)
    flat = a.reshape(-1)
    if flat.size >= 6:
        idx = rng.choice(flat.size, 6, replace=False)
        flat[idx] = [np.nan, np.inf, -np.inf, -0.0, 1e-42, -12345.5]
    return a


def make_channels(shape, names, seed=0, smooth=False):
    return {n: nasty(shape, seed + i, smooth) for i, n in enumerate(names)}


def oe_read(path):
    """Channels of all parts via the OpenEXR package, as {name: array}."""
    out = {}
    with OpenEXR.File(str(path), separate_channels=True) as f:
        for part in f.parts:
            for name, ch in part.channels.items():
                out[name] = np.array(ch.pixels)
    return out


def oe_header(path):
    with OpenEXR.File(str(path)) as f:
        return dict(f.header())


def oe_write(path, channels, compression="zip", extra=None):
    header = {"compression": OE_COMP[compression], "type": OpenEXR.scanlineimage}
    header.update(extra or {})
    OpenEXR.File(header, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(
        str(path))


def same(a, b):
    a = np.asarray(a)
    b = np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    if a.dtype.kind == "f" and b.dtype.kind == "f":
        assert np.array_equal(a.astype(np.float64), b.astype(np.float64), equal_nan=True)
        # signed zeros survive too
        assert np.array_equal(np.signbit(a[~np.isnan(a)]), np.signbit(b[~np.isnan(b)]))
    else:
        assert np.array_equal(a, b)


SHAPES = [(1, 1), (17, 33), (40, 64)]


# ---------------------------------------------------------------------------------------------
# ours -> OpenEXR
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("compression", ["none", "rle", "zips", "zip", "piz", "zstd"])
@pytest.mark.parametrize("pixel_type", ["half", "float"])
@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("smooth", [False, True])
def test_ours_read_by_openexr(tmp_path, compression, pixel_type, shape, smooth):
    names = ["Starbow.Combined.R", "Starbow.Combined.G", "Starbow.Combined.B",
             "Starbow.Combined.A", "Starbow.T5900.G", "Z"]
    chans = make_channels(shape, names, seed=3, smooth=smooth)
    path = tmp_path / "ours.exr"
    exr.write_exr(path, chans, compression=compression, pixel_type=pixel_type)

    ref = oe_read(path)
    assert set(ref) == set(names)
    for n in names:
        assert ref[n].dtype == STORE[pixel_type]
        with np.errstate(over="ignore"):
            same(ref[n], chans[n].astype(STORE[pixel_type]))
    hdr = oe_header(path)
    assert hdr["compression"] == OE_COMP[compression]
    assert [c.name for c in hdr["channels"]] == sorted(names)
    # ... and our own reader agrees
    ours, attrs = exr.read_exr(path)
    assert attrs["compression"] == compression
    for n in names:
        assert ours[n].dtype == np.float32
        same(ours[n], ref[n].astype(np.float32))


@pytest.mark.parametrize("compression", ["zip", "zips", "zstd"])  # (PIZ suits half data)
def test_compression_really_compresses(tmp_path, compression):
    chans = make_channels((50, 64), ["R", "G", "B"], smooth=True)
    raw = sum(a.nbytes for a in chans.values())
    path = tmp_path / "z.exr"
    exr.write_exr(path, chans, compression=compression)
    exr.write_exr(tmp_path / "n.exr", chans, compression="none")
    assert os.path.getsize(path) < raw / 2 < os.path.getsize(tmp_path / "n.exr")
    same(oe_read(path)["G"], chans["G"])


@pytest.mark.parametrize("compression, pixel_type", [
    ("pxr24", "float"), ("b44", "half"), ("dwaa", "half")])
def test_lossy_compressions_are_readable(tmp_path, compression, pixel_type):
    y, x = np.mgrid[0:32, 0:48].astype(np.float32)
    ramp = {"R": 1.0 + x / 48.0, "G": 1.0 + y / 32.0, "B": np.full_like(x, 0.5)}
    path = tmp_path / "lossy.exr"
    exr.write_exr(path, ramp, compression=compression, pixel_type=pixel_type)
    got, attrs = exr.read_exr(path)
    assert attrs["compression"] == compression
    ref = oe_read(path)
    for k in ramp:
        same(got[k], ref[k].astype(np.float32))  # we read what the library reads
        assert np.allclose(got[k], ramp[k], rtol=0.01)
    if compression == "pxr24":  # 24-bit floats: 15 mantissa bits kept
        assert np.allclose(got["R"], ramp["R"], rtol=2.0 ** -15, atol=0)


def test_mixed_and_uint_pixel_types(tmp_path):
    rng = np.random.default_rng(5)
    chans = {
        "a.V": nasty((9, 13), 1),
        "b.V": nasty((9, 13), 2),
        "id.X": rng.integers(0, 2**32, (9, 13), dtype=np.uint64).astype(np.uint32),
    }
    path = tmp_path / "mixed.exr"
    exr.write_exr(path, chans, pixel_type={"a.V": "half", "id.X": "uint"}, compression="zip")
    ref = oe_read(path)
    assert ref["a.V"].dtype == np.float16 and ref["b.V"].dtype == np.float32
    assert ref["id.X"].dtype == np.uint32
    same(ref["id.X"], chans["id.X"])
    with np.errstate(over="ignore"):
        same(ref["a.V"], chans["a.V"].astype(np.float16))
    same(ref["b.V"], chans["b.V"])
    native, _ = exr.read_exr(path, keep_dtype=True)
    assert native["a.V"].dtype == np.float16 and native["id.X"].dtype == np.uint32
    same(native["id.X"], chans["id.X"])


def test_half_overflow_becomes_inf(tmp_path):
    chans = {"V": np.array([[1e6, -1e6, 65504.0, 0.5]], np.float32)}
    exr.write_exr(tmp_path / "h.exr", chans, pixel_type="half")
    got, _ = exr.read_exr(tmp_path / "h.exr")
    same(got["V"], np.array([[np.inf, -np.inf, 65504.0, 0.5]], np.float32))


def test_long_channel_names(tmp_path):
    name = "Starbow." + "VeryLongPassName" * 3 + ".R"
    assert len(name) > 31
    chans = {name: nasty((3, 4), 0), "G": nasty((3, 4), 1)}
    exr.write_exr(tmp_path / "long.exr", chans)
    same(oe_read(tmp_path / "long.exr")[name], chans[name])
    same(exr.read_exr(tmp_path / "long.exr")[0][name], chans[name])


# ---------------------------------------------------------------------------------------------
# OpenEXR -> ours
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("compression", ["none", "rle", "zips", "zip", "piz"])
@pytest.mark.parametrize("pixel_type", ["half", "float", "uint"])
@pytest.mark.parametrize("shape", SHAPES)
def test_openexr_read_by_ours(tmp_path, compression, pixel_type, shape):
    rng = np.random.default_rng(11)
    if pixel_type == "uint":
        chans = {n: rng.integers(0, 2**24, shape).astype(np.uint32) for n in ("X", "Y")}
        chans["Y"][: shape[0] // 2] = 7  # runs for RLE
    else:
        chans = make_channels(shape, ["L.P.R", "L.P.G", "L.P.B", "L.Q.V"], seed=4,
                              smooth=compression == "rle")
        with np.errstate(over="ignore"):
            chans = {k: v.astype(STORE[pixel_type]) for k, v in chans.items()}
    path = tmp_path / "ref.exr"
    oe_write(path, chans, compression)
    got, attrs = exr.read_exr(path)
    assert set(got) == set(chans)
    assert attrs["compression"] == compression
    assert attrs["dataWindow"] == ((0, 0), (shape[1] - 1, shape[0] - 1))
    for k, v in chans.items():
        assert got[k].dtype == np.float32 and got[k].shape == shape
        same(got[k], v.astype(np.float32))
    native, _ = exr.read_exr(path, keep_dtype=True)
    for k, v in chans.items():
        assert native[k].dtype == v.dtype
        same(native[k], v)


def test_openexr_offset_data_window_and_decreasing_y(tmp_path):
    chans = make_channels((20, 9), ["R", "G"], seed=2)
    path = tmp_path / "dw.exr"
    dw = (np.array([-3, 5], np.int32), np.array([5, 24], np.int32))
    oe_write(path, chans, "zip", {"dataWindow": dw, "displayWindow": dw,
                                  "lineOrder": OpenEXR.DECREASING_Y})
    got, attrs = exr.read_exr(path)
    assert attrs["dataWindow"] == ((-3, 5), (5, 24))
    assert attrs["lineOrder"] == "decreasing_y"
    for k in chans:
        same(got[k], chans[k])


@pytest.mark.parametrize("compression", ["piz", "dwaa"])
def test_header_alone(tmp_path, compression):
    path = tmp_path / "p.exr"
    oe_write(path, make_channels((8, 8), ["R", "G"]), compression, {"note": "n"})
    hdr = exr.read_exr_header(path)
    assert hdr["compression"] == compression and hdr["note"] == "n"
    assert hdr["channels"] == {"G": None, "R": None}  # no pixel types without the pixels
    assert exr.read_exr(path)[1]["channels"] == {"G": "float", "R": "float"}


def test_multipart_file_from_openexr(tmp_path):
    a = make_channels((6, 5), ["R", "G"], seed=1)
    b = make_channels((6, 5), ["Layer.Pass.X"], seed=2)
    c = make_channels((6, 5), ["deep.V"], seed=3)
    parts = [
        OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                     dict(a), name="beauty"),
        OpenEXR.Part({"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.scanlineimage},
                     dict(b), name="Layer.Pass"),
        OpenEXR.Part({"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage},
                     dict(c), name="aux"),
    ]
    path = tmp_path / "mp.exr"
    OpenEXR.File(parts).write(str(path))
    got, attrs = exr.read_exr(path)
    # names that do not carry the part name get it as a prefix; others are kept as they are
    assert set(got) == {"beauty.R", "beauty.G", "Layer.Pass.X", "aux.deep.V"}
    same(got["beauty.R"], a["R"])
    same(got["Layer.Pass.X"], b["Layer.Pass.X"])
    same(got["aux.deep.V"], c["deep.V"])
    assert attrs["name"] == "beauty"
    parts_read = exr.read_exr_parts(path)
    assert [p.name for p in parts_read] == ["beauty", "Layer.Pass", "aux"]
    assert set(parts_read[0].channels) == {"R", "G"}
    assert [p.attributes["compression"] for p in parts_read] == ["zip", "zips", "none"]
    assert [h["name"] for h in exr.read_exr_header(path, all_parts=True)] == [
        "beauty", "Layer.Pass", "aux"]


# ---------------------------------------------------------------------------------------------
# attributes
# ---------------------------------------------------------------------------------------------

def test_attributes_round_trip(tmp_path):
    attrs = {
        "starbow.version": "0.1.0",
        "starbow.frame": 42,
        "starbow.beta": 0.123456789012345,           # double: exact
        "starbow.faceSize": np.float32(0.25),         # float
        "starbow.observer": (1.5, -2.25, 1e-7),       # v3d
        "starbow.observer_f": exr.Attribute("v3f", (1.5, -2.25, 3.0)),
        "starbow.pixel": (3, 4),                      # v2i
        "starbow.temps": [3000.0, 5900.0, 9000.0, 12000.0],  # floatvector
        "starbow.passes": ["T3000", "T5900"],         # stringvector
        "starbow.m": np.eye(4),                       # m44d
        "starbow.flag": True,                         # int
        "pixelAspectRatio": 2.0,                      # override of a required attribute
    }
    path = tmp_path / "a.exr"
    exr.write_exr(path, {"R": np.zeros((2, 3))}, attributes=attrs)

    _, got = exr.read_exr(path)
    assert got["starbow.version"] == "0.1.0"
    assert got["starbow.frame"] == 42
    assert got["starbow.beta"] == 0.123456789012345
    assert got["starbow.faceSize"] == 0.25
    assert got["starbow.observer"] == (1.5, -2.25, 1e-7)
    assert got["starbow.observer_f"] == (1.5, -2.25, 3.0)
    assert got["starbow.pixel"] == (3, 4)
    assert got["starbow.temps"] == [3000.0, 5900.0, 9000.0, 12000.0]
    assert got["starbow.passes"] == ["T3000", "T5900"]
    assert np.array_equal(np.array(got["starbow.m"]), np.eye(4))
    assert got["starbow.flag"] == 1
    assert got["pixelAspectRatio"] == 2.0
    assert got["channels"] == {"R": "float"}
    assert got["compression"] == "zip" and got["lineOrder"] == "increasing_y"
    assert got["displayWindow"] == got["dataWindow"] == ((0, 0), (2, 1))
    assert got["screenWindowCenter"] == (0.0, 0.0) and got["screenWindowWidth"] == 1.0
    assert exr.read_exr_header(path) == got | {"channels": {"R": None}}

    ref = oe_header(path)
    assert ref["starbow.version"] == "0.1.0"
    assert ref["starbow.frame"] == 42
    # the OpenEXR package hands a double back as a float64 array of one value
    assert ref["starbow.beta"].dtype == np.float64 and ref["starbow.beta"].tolist() == [
        0.123456789012345]
    assert isinstance(ref["starbow.faceSize"], float) and ref["starbow.faceSize"] == 0.25
    assert ref["starbow.observer"].dtype == np.float64  # v3d
    assert ref["starbow.observer"].tolist() == [1.5, -2.25, 1e-7]
    assert ref["starbow.observer_f"].dtype == np.float32  # v3f
    assert np.array_equal(ref["starbow.observer_f"], np.array([1.5, -2.25, 3.0], np.float32))
    assert ref["starbow.temps"] == [3000.0, 5900.0, 9000.0, 12000.0]  # floatvector
    assert list(ref["starbow.pixel"]) == [3, 4]
    assert list(ref["starbow.passes"]) == ["T3000", "T5900"]
    assert np.array_equal(np.array(ref["starbow.m"]).reshape(4, 4), np.eye(4))
    assert ref["pixelAspectRatio"] == 2.0


def test_attributes_written_by_openexr_are_read(tmp_path):
    path = tmp_path / "oa.exr"
    oe_write(path, {"R": np.ones((2, 2), np.float32)}, "zip",
             {"note": "hello", "n": 7, "f": 0.5, "v": np.array([1.0, 2.0, 3.0], np.float32),
              "sv": ["a", "bc"]})
    _, got = exr.read_exr(path)
    assert (got["note"], got["n"], got["f"], got["v"], got["sv"]) == (
        "hello", 7, 0.5, (1.0, 2.0, 3.0), ["a", "bc"])


def test_short_float_and_string_vectors_keep_their_type(tmp_path):
    """A radiance map with one temperature: a floatvector of one value stays a list (it must
    not come back as a double), and so do short float vectors next to v2d/v3d."""
    path = tmp_path / "fv.exr"
    attrs = {"t1": exr.Attribute("floatvector", [5900.0]),
             "t2": exr.Attribute("floatvector", [3000.0, 5900.0]),
             "t3": exr.Attribute("floatvector", (3000, 5900, 6504)),
             "v2": (0.5, 0.25), "d": 2.5, "s1": ["only"]}
    exr.write_exr(path, {"R": np.zeros((2, 2))}, attributes=attrs)
    _, got = exr.read_exr(path)
    assert got["t1"] == [5900.0] and got["t2"] == [3000.0, 5900.0]
    assert got["t3"] == [3000.0, 5900.0, 6504.0]
    assert got["v2"] == (0.5, 0.25) and got["d"] == 2.5 and got["s1"] == ["only"]


def test_bad_attributes_rejected_before_anything_is_written(tmp_path):
    path = tmp_path / "x.exr"
    one = {"R": np.zeros((2, 2))}
    for bad in ({"channels": "x"}, {"compression": 1}, {"dataWindow": (0, 0, 1, 1)},
                {"x": object()}, {"x": []}, {"": "empty name"}, {"x": 2**40}, {"x": -2**31 - 1},
                {"x": exr.Attribute("int", 0.5)}, {"x": exr.Attribute("v2i", (0.5, 1))},
                {"x": exr.Attribute("floatvector", [])}, {"x": exr.Attribute("string", 3)},
                {"x": exr.Attribute("v3f", (1, 2))}, {"x": exr.Attribute("nonsense", 1)}):
        with pytest.raises(ValueError):
            exr.write_exr(path, one, attributes=bad)
    assert os.listdir(tmp_path) == []


# ---------------------------------------------------------------------------------------------
# property test: ours -> ours is lossless for float, and agrees with OpenEXR
# ---------------------------------------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(h=st.integers(1, 40), w=st.integers(1, 40), nch=st.integers(1, 5),
       comp=st.sampled_from(["none", "zips", "zip"]), seed=st.integers(0, 2**16),
       smooth=st.booleans())
def test_property_round_trip(tmp_path_factory, h, w, nch, comp, seed, smooth):
    path = tmp_path_factory.mktemp("prop") / "p.exr"
    chans = make_channels((h, w), [f"L{i}.P.{c}" for i, c in enumerate("RGBAV"[:nch])], seed,
                          smooth)
    exr.write_exr(path, chans, compression=comp)
    got, _ = exr.read_exr(path)
    ref = oe_read(path)
    for k, v in chans.items():
        same(got[k], v)
        same(ref[k], v)


# ---------------------------------------------------------------------------------------------
# atomic writes
# ---------------------------------------------------------------------------------------------

def test_failed_write_leaves_no_file_and_no_temp(tmp_path, monkeypatch):
    path = tmp_path / "map.exr"
    chans = make_channels((20, 20), ["R", "G", "B"])

    def boom(*a, **k):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(exr.os, "replace", boom)
    with pytest.raises(OSError, match="simulated"):
        exr.write_exr(path, chans)
    assert os.listdir(tmp_path) == []


def test_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "map.exr"
    old = make_channels((8, 8), ["R"], seed=1)
    exr.write_exr(path, old)
    before = path.read_bytes()

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(exr.os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        exr.write_exr(path, make_channels((8, 8), ["R"], seed=2))
    assert os.listdir(tmp_path) == ["map.exr"]
    assert path.read_bytes() == before


def test_write_replaces_and_respects_umask(tmp_path):
    path = tmp_path / "map.exr"
    exr.write_exr(path, {"R": np.zeros((2, 2))})
    exr.write_exr(path, {"G": np.ones((3, 2))}, fsync=False)
    got, _ = exr.read_exr(path)
    assert list(got) == ["G"] and os.listdir(tmp_path) == ["map.exr"]
    umask = os.umask(0)
    os.umask(umask)
    assert (path.stat().st_mode & 0o777) == (0o666 & ~umask)


def test_write_into_missing_directory(tmp_path):
    with pytest.raises(OSError):
        exr.write_exr(tmp_path / "nope" / "x.exr", {"R": np.zeros((2, 2))})


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("channels, kwargs", [
    ({}, {}),
    ({"R": np.zeros((2, 2)), "G": np.zeros((2, 3))}, {}),
    ({"R": np.zeros((2, 2, 3))}, {}),
    ({"R": np.zeros((0, 2))}, {}),
    ({"R": np.zeros((2, 2), complex)}, {}),
    ({"": np.zeros((2, 2))}, {}),
    ({"a\0b": np.zeros((2, 2))}, {}),
    ({"x" * 256: np.zeros((2, 2))}, {}),
    ({"R": np.zeros((2, 2))}, {"compression": "lzw"}),
    ({"R": np.zeros((2, 2))}, {"compression": "num_compression_methods"}),
    ({"R": np.zeros((2, 2))}, {"pixel_type": "double"}),
    ({"R": np.zeros((2, 2))}, {"pixel_type": "uint"}),            # float data as uint
    ({"R": -np.ones((2, 2), int)}, {"pixel_type": "uint"}),       # negative uint
    ({"R": np.zeros((2, 2))}, {"pixel_type": {"G": "half"}}),     # names a missing channel
    ({"R": np.zeros((2, 2))}, {"attributes": {"displayWindow": exr.Attribute("v2i", (1, 2))}}),
])
def test_write_rejects_bad_input(tmp_path, channels, kwargs):
    with pytest.raises(ValueError):
        exr.write_exr(tmp_path / "bad.exr", channels, **kwargs)
    assert os.listdir(tmp_path) == []


def test_read_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        exr.read_exr(tmp_path / "missing.exr")
    with pytest.raises(FileNotFoundError):
        exr.read_exr_header(tmp_path / "missing.exr")


def test_read_not_an_exr(tmp_path):
    p = tmp_path / "x.exr"
    p.write_text("this is a text file, not an image\n")
    with pytest.raises(ValueError, match="not an OpenEXR file"):
        exr.read_exr(p)
    p.write_bytes(b"")
    with pytest.raises(ValueError, match="empty file"):
        exr.read_exr(p)
    with pytest.raises(ValueError, match="not an OpenEXR"):
        exr.read_exr_header(p)


def test_tiled_file_is_read(tmp_path):
    p = tmp_path / "tiled.exr"
    tiles = OpenEXR.TileDescription()
    tiles.xSize = tiles.ySize = 8
    tiles.mode = OpenEXR.ONE_LEVEL
    r = nasty((16, 20), 4)
    OpenEXR.File({"type": OpenEXR.tiledimage, "compression": OpenEXR.ZIP_COMPRESSION,
                  "tiles": tiles}, {"R": r.copy()}).write(str(p))
    got, attrs = exr.read_exr(p)
    assert attrs["type"] == "tiledimage"
    same(got["R"], r)


@pytest.mark.parametrize("compression", ["none", "zip"])
def test_every_truncation_gives_a_clear_error(tmp_path, compression):
    src = tmp_path / "full.exr"
    exr.write_exr(src, make_channels((20, 12), ["A", "B"], smooth=True),
                  attributes={"note": "x" * 40}, compression=compression)
    data = src.read_bytes()
    cut = tmp_path / "cut.exr"
    # every cut in the first 700 bytes (header, offset table, first chunk); then every 7th byte
    for n in list(range(700)) + list(range(700, len(data), 7)):
        cut.write_bytes(data[:n])
        with pytest.raises(ValueError) as info:
            exr.read_exr(cut)
        msg = str(info.value)
        assert "\n" not in msg and msg.startswith(str(cut)), msg
        assert info.value.__cause__ is None


def test_corrupted_bytes_never_leak_low_level_errors(tmp_path):
    src = tmp_path / "full.exr"
    exr.write_exr(src, make_channels((33, 10), ["A", "B", "C"], smooth=True),
                  compression="zip")
    data = bytearray(src.read_bytes())
    rng = np.random.default_rng(0)
    bad = tmp_path / "bad.exr"
    for _ in range(300):
        d = bytearray(data)
        for i in rng.integers(0, len(d), rng.integers(1, 4)):
            d[i] = rng.integers(0, 256)
        bad.write_bytes(bytes(d))
        try:
            exr.read_exr(bad)
        except ValueError as e:
            assert "\n" not in str(e)


def test_corrupt_zip_stream(tmp_path):
    src = tmp_path / "z.exr"
    exr.write_exr(src, {"R": np.full((16, 16), 0.5)}, compression="zip")
    data = bytearray(src.read_bytes())
    assert len(data) < 16 * 16 * 4  # the chunk is really compressed
    # the one chunk (a short zlib stream) is the file's tail
    data[-10:] = b"\xff" * 10
    src.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupt") as info:
        exr.read_exr(src)
    assert "\n" not in str(info.value)


def test_import_is_cheap_and_lazy():
    """import starbow.addon.core(.exr) does not import OpenEXR (nor bpy); writing does."""
    code = ("import sys, numpy as np; from starbow.addon.core import exr, radiance_map; "
            "assert 'OpenEXR' not in sys.modules and 'bpy' not in sys.modules; "
            "import tempfile, os; d = tempfile.mkdtemp(); p = os.path.join(d, 'a.exr'); "
            "exr.write_exr(p, {'R': np.zeros((2, 2))}); assert 'OpenEXR' in sys.modules")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert r.returncode == 0, r.stderr


# ---------------------------------------------------------------------------------------------
# helpers: pass grouping
# ---------------------------------------------------------------------------------------------

def test_group_and_ungroup_passes():
    h, w = 3, 4
    chans = {f"VL.Combined.{c}": np.full((h, w), i, np.float32) for i, c in enumerate("RGBA")}
    chans |= {f"VL.Normal.{c}": np.full((h, w), 10 + i, np.float32) for i, c in enumerate("XYZ")}
    chans |= {"VL.Depth.Z": np.zeros((h, w), np.float32), "R": np.ones((h, w), np.float32)}
    chans |= {"VL.UV.A": np.full((h, w), 3.0), "VL.UV.U": np.zeros((h, w)),
              "VL.UV.V": np.ones((h, w))}
    shuffled = dict(sorted(chans.items()))
    g = exr.group_passes(shuffled)
    assert set(g) == {"VL.Combined", "VL.Normal", "VL.Depth", "", "VL.UV"}
    assert g["VL.Combined"].shape == (h, w, 4)
    assert list(g["VL.Combined"][0, 0]) == [0, 1, 2, 3]
    assert list(g["VL.Normal"][0, 0]) == [10, 11, 12]
    assert g["VL.Depth"].shape == (h, w, 1)
    assert list(g["VL.UV"][0, 0]) == [0, 1, 3]
    gc = exr.group_passes(shuffled, with_components=True)
    assert gc["VL.Combined"][1] == list("RGBA") and gc["VL.UV"][1] == list("UVA")

    back = exr.ungroup_passes({"VL.Combined": g["VL.Combined"], "VL.Normal": g["VL.Normal"],
                               "VL.Depth": g["VL.Depth"]}, components={"VL.Normal": "XYZ",
                                                                      "VL.Depth": "Z"})
    for k, v in back.items():
        same(v, chans[k])
    assert set(exr.ungroup_passes({"S.T5900": np.zeros((2, 2, 3))})) == {
        "S.T5900.R", "S.T5900.G", "S.T5900.B"}
    assert list(exr.ungroup_passes({"S.V": np.zeros((2, 2))})) == ["S.V.V"]
    with pytest.raises(ValueError):
        exr.ungroup_passes({"S.X": np.zeros((2, 2, 5))})


# ---------------------------------------------------------------------------------------------
# Blender 5.0: what it writes, and that it reads ours
# ---------------------------------------------------------------------------------------------

def _tiny_cycles_scene(bpy, w, h):
    bpy.ops.wm.read_homefile(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = 1
    sc.render.resolution_x, sc.render.resolution_y = w, h
    sc.render.resolution_percentage = 100
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    sc.collection.objects.link(cam)
    sc.camera = cam
    cam.location = (0.0, -6.0, 0.0)
    cam.rotation_euler = (1.5708, 0.0, 0.0)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.5, segments=16, ring_count=8)
    world = bpy.data.worlds.new("w")
    world.color = (0.2, 0.3, 0.4)
    sc.world = world
    vl = sc.view_layers[0]
    vl.use_pass_z = True
    vl.use_pass_normal = True
    aov = vl.aovs.add()
    aov.name = "myaov"
    aov.type = "VALUE"
    return sc


@pytest.fixture(scope="module")
def blender_renders(bpy, tmp_path_factory):
    """An 8x8 1-sample Cycles render saved as multilayer EXR (ZIP, float and half) and as a
    plain single-layer EXR."""
    out = tmp_path_factory.mktemp("blender")
    sc = _tiny_cycles_scene(bpy, 8, 8)
    s = sc.render.image_settings
    files = {}
    s.media_type = "MULTI_LAYER_IMAGE"       # 5.0: before file_format
    s.file_format = "OPEN_EXR_MULTILAYER"
    s.exr_codec = "ZIP"
    for depth in ("32", "16"):
        s.color_depth = depth
        sc.render.filepath = str(out / f"ml{depth}.exr")
        bpy.ops.render.render(write_still=True)
        files[f"ml{depth}"] = out / f"ml{depth}.exr"
    s.exr_codec = "RLE"
    s.color_depth = "32"
    sc.render.filepath = str(out / "ml_rle.exr")
    bpy.ops.render.render(write_still=True)
    files["ml_rle"] = out / "ml_rle.exr"
    s.media_type = "IMAGE"
    s.file_format = "OPEN_EXR"
    s.color_mode = "RGBA"
    s.exr_codec = "ZIP"
    sc.render.filepath = str(out / "single.exr")
    bpy.ops.render.render(write_still=True)
    files["single"] = out / "single.exr"
    return files


@pytest.mark.parametrize("key", ["ml32", "ml16", "ml_rle", "single"])
def test_blender_written_exr_matches_openexr(blender_renders, key):
    path = blender_renders[key]
    got, attrs = exr.read_exr(path)
    ref = oe_read(path)
    assert set(got) == set(ref)
    for k, v in ref.items():
        same(got[k], v.astype(np.float32))
    assert attrs["Software"].startswith("Blender 5.")
    if key == "single":
        assert set(got) == {"R", "G", "B", "A"}
        assert attrs.get("name", "") == ""  # Blender 5.0 writes an empty 'name' here
        assert len(exr.read_exr_parts(path)) == 1
        return
    # Blender 5.0 multilayer = multi-part, one part per pass, full names in every part
    parts = exr.read_exr_parts(path)
    assert len(parts) == 5
    assert [p.name for p in parts] == ["ViewLayer.Combined", "ViewLayer.Depth",
                                       "ViewLayer.Normal", "ViewLayer.Noisy Image",
                                       "ViewLayer.myaov"]
    for p in parts:
        assert all(c.startswith(p.name + ".") for c in p.channels)
    assert {"ViewLayer.Combined.R", "ViewLayer.Depth.Z", "ViewLayer.Normal.X",
            "ViewLayer.myaov.X"} <= set(got)
    assert attrs["compression"] == ("rle" if key == "ml_rle" else "zip")
    colour_type = "half" if key == "ml16" else "float"
    assert parts[0].attributes["channels"]["ViewLayer.Combined.R"] == colour_type
    assert parts[1].attributes["channels"]["ViewLayer.Depth.Z"] == "float"  # data stays float
    g = exr.group_passes(got)
    assert g["ViewLayer.Combined"].shape == (8, 8, 4)
    # the sphere is in the middle, the world around it: depth is finite only in the centre
    depth = g["ViewLayer.Depth"][..., 0]
    assert np.isfinite(depth[3:5, 3:5]).all() and depth[3:5, 3:5].max() < 10
    assert depth[0, 0] > 1e9


@pytest.mark.parametrize("pixel_type, compression", [("float", "zip"), ("half", "zips")])
def test_blender_reads_our_multilayer(bpy, tmp_path, pixel_type, compression):
    h, w = 6, 9
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    passes = {
        "Starbow.Combined": np.stack([y, x, y + x, np.ones_like(x)], -1),
        "Starbow.T5900": np.stack([-y - 0.5, x * 0.25, np.full_like(x, 3.0),
                                   np.full_like(x, 0.5)], -1),
        "Starbow.Depth": y[..., None] * 2.0,
    }
    chans = exr.ungroup_passes(passes, components={"Starbow.Depth": "Z"})
    path = tmp_path / "ours_ml.exr"
    exr.write_exr(path, chans, compression=compression, pixel_type=pixel_type,
                  attributes={"starbow.frame": 1})

    bpy.ops.wm.read_homefile(use_empty=True)
    img = bpy.data.images.load(str(path))
    img.size[:]  # loading is lazy; the type is known once the buffer is (size loads it)
    assert img.type == "MULTILAYER"
    tree = bpy.data.node_groups.new("exr_test", "CompositorNodeTree")
    node = tree.nodes.new("CompositorNodeImage")
    node.image = img
    assert node.layer == "Starbow"
    outputs = [o.name for o in node.outputs if o.enabled]
    assert {"Combined", "T5900", "Depth"} <= set(outputs)

    # Push one pass through the compositor and let Blender write it: the values must come back
    # exactly, the right way up.
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y = w, h
    sc.render.resolution_percentage = 100
    from starbow.addon.blender import compat

    compat.set_compositor_group(sc, tree)
    tree.interface.new_socket(name="Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    group_out = tree.nodes.new("NodeGroupOutput")
    tree.links.new(node.outputs["T5900"], group_out.inputs["Image"])
    s = sc.render.image_settings
    s.file_format = "OPEN_EXR"
    s.color_depth = "32"
    s.color_mode = "RGBA"
    s.exr_codec = "ZIP"
    sc.render.filepath = str(tmp_path / "through_blender.exr")
    bpy.ops.render.render(write_still=True)
    back, _ = exr.read_exr(tmp_path / "through_blender.exr")
    want = passes["Starbow.T5900"]
    if pixel_type == "half":
        want = want.astype(np.float16).astype(np.float32)
    for i, c in enumerate("RGBA"):
        same(back[c], want[..., i])
    bpy.data.images.remove(img)
    bpy.data.node_groups.remove(tree)


def test_blender_reads_two_token_names_as_multilayer(bpy, tmp_path):
    path = tmp_path / "two.exr"
    exr.write_exr(path, exr.ungroup_passes({"T5900": np.zeros((4, 4, 3)),
                                            "T6500": np.ones((4, 4, 3))}))
    bpy.ops.wm.read_homefile(use_empty=True)
    img = bpy.data.images.load(str(path))
    img.size[:]  # loading is lazy; the type is known once the buffer is (size loads it)
    assert img.type == "MULTILAYER"
    tree = bpy.data.node_groups.new("exr_test2", "CompositorNodeTree")
    node = tree.nodes.new("CompositorNodeImage")
    node.image = img
    assert {"T5900", "T6500"} <= {o.name for o in node.outputs if o.enabled}
    bpy.data.images.remove(img)
    bpy.data.node_groups.remove(tree)
