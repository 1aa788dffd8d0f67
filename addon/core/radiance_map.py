# SPDX-License-Identifier: GPL-3.0-or-later
"""The radiance map: what reaches the observer's position, per Planck basis (pure numpy).

A :class:`RadianceMap` is a world-aligned equirectangular map (:mod:`.sphere`'s convention, which
is Blender's World texture mapping: +X at the centre, +Z at the top row, ``H × 2H``) holding, per
basis temperature ``T_j``, the scene-linear RGB radiance ``c_j`` that reaches the observer from
the emitters of that basis, and the normal (combined) image.  The channels add up:
``combined = Σ_j c_j`` (up to float rounding; :attr:`RadianceMap.residual` says how far the
renderer's own passes were from it before Starbow closed the gap).

File format (``.exr``)
----------------------
One single-part scan-line OpenEXR file, float32, ZIP, written by :func:`.exr.write_exr`.
Channels use Blender's multilayer naming ``<layer>.<pass>.<channel>`` with the layer
``Starbow``, so Blender opens it as a ``MULTILAYER`` image with one pass per basis:

* ``Starbow.Combined.R/G/B``: the normal image;
* ``Starbow.T<kelvin>.R/G/B``: one per basis, e.g. ``Starbow.T5900.R`` (temperatures are whole
  kelvin);
* optional, for emitters whose Blackbody temperature is driven (:mod:`.vartemp`):
  ``Starbow.Varying.R/G/B``, their light seen directly, and ``Starbow.VaryingLogT.V``,
  ``Y(c) ln T`` of it (T in K).  ``combined = Σ_j c_j + varying``;
* optional, for objects that move (:mod:`.moving`): ``Starbow.MotionLogD.R/G/B``, the moving
  objects seen directly: ``R`` their ln D_e weighted by their coverage of the pixel, ``G`` that
  coverage (0 where nothing moves), so that ``R/G`` is their mean ln D_e (the emitter's Doppler
  factor, which multiplies the observer's along each ray); ``B`` is 0 (Blender's Image node
  reads three-channel passes, not two-channel ones);
* with ``MotionLogD``, ``Starbow.M<kelvin>.R/G/B`` for each basis with light from the moving
  objects seen directly: that part of the basis (the ``T<kelvin>`` pass holds the rest), so
  that the lens can shift it by the objects' Doppler factor too, and only it.
  ``combined = Σ_j c_j + Σ_j m_j + varying``.

Header attributes (all written, all checked by :meth:`RadianceMap.load`):

==================================  ===========  =============================================
``starbow/format``                  int          file-format version (``FORMAT_VERSION``)
``starbow/version``                 string       Starbow version that wrote it
``starbow/temperatures``            floatvector  basis temperatures, K, ascending
``starbow/default_temperature``     double       the default basis temperature, K
``starbow/observer``                v3d          observer position, world coordinates
``starbow/face_size``               int          cube face size N (the map is 4N × 2N)
``starbow/frame``                   int          scene frame
``starbow/engine``                  string       ``CYCLES`` or ``BLENDER_EEVEE``
``starbow/method``                  string       ``cube`` or ``equirect``
``starbow/residual``                double       max |combined − Σ passes| / max |combined|
                                                 of the engine's passes before closing
``starbow/warnings``                stringvector what the capture could not separate
                                                 (optional; ``info['warnings']``)
``starbow/varying``                 int          1 when the Varying passes are present
                                                 (optional)
``starbow/moving``                  int          1 when the MotionLogD pass is present
                                                 (optional)
``starbow/moving_bases``            floatvector  the temperatures with an ``M<kelvin>`` pass
                                                 (optional)
==================================  ===========  =============================================

``starbow/extra/*`` attributes (e.g. the cache key) pass through to ``info['attributes']``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from . import exr

__all__ = ["RadianceMap", "FORMAT_VERSION", "STARBOW_VERSION", "LAYER", "basis_channel",
           "moving_channel"]

#: 2: the moving objects' passes (``MotionLogD``, ``M<kelvin>``); 1 had none.
FORMAT_VERSION = 2
LAYER = "Starbow"


def _read_version():
    """Starbow's version from the extension manifest (two folders up), else ``'unknown'``."""
    path = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "blender_manifest.toml")
    try:
        import tomllib

        with open(path, "rb") as f:
            return str(tomllib.load(f).get("version", "unknown"))
    except (OSError, ValueError, ImportError):
        return "unknown"


STARBOW_VERSION = _read_version()


def basis_channel(temperature):
    """Pass name of a basis temperature: ``'T5900'``."""
    return f"T{int(round(float(temperature)))}"


def moving_channel(temperature):
    """Pass name of a basis's moving part: ``'M5900'``."""
    return f"M{int(round(float(temperature)))}"


@dataclass(eq=False)
class RadianceMap:
    """Per-basis radiance arriving at the observer, as world-aligned equirectangular maps.

    Parameters
    ----------
    temperatures : sequence of float
        Basis temperatures, K (whole kelvin, ascending, distinct).
    basis : sequence of numpy.ndarray
        One ``(H, W, 3)`` float32 array per temperature, top row first, ``W = 2 H``.
    combined : numpy.ndarray
        ``(H, W, 3)``: the normal image; equal to ``sum(basis)`` up to rounding.
    default_temperature : float
        The temperature of the default basis (content without one), K.
    observer : sequence of 3 float
        The capture position in world coordinates.
    face_size : int
        Cube face size ``N``; the map is ``4N × 2N``.
    frame : int
    engine : str
    method : {'cube', 'equirect'}
    residual : float
        How far the renderer's passes were from adding up, relative to the brightest combined
        value, before Starbow closed the gap (0 for an exact split).
    version : str
        Starbow version that made the map.
    info : dict
        Not stored in the file, except ``'warnings'`` (a list of str): timings, the basis plan,
        cache details.
    varying : tuple of numpy.ndarray, optional
        ``(colour, weighted)``: the ``(H, W, 3)`` light of emitters with a driven Blackbody
        temperature seen directly, and ``(H, W, 1)`` ``Y(colour) · ln T`` (:mod:`.vartemp`).
        Part of the sum: ``combined = Σ_j c_j + colour``.
    log_doppler : numpy.ndarray, optional
        ``(H, W, 2)``: the moving objects seen directly: their ln D_e weighted by their
        coverage of each pixel, and that coverage (:mod:`.moving`); None for a scene where
        nothing moves.
    moving : dict, optional
        ``{temperature: (H, W, 3)}``: the part of a basis that comes from the moving objects
        seen directly (the basis image holds the rest); part of the sum.
    """

    temperatures: tuple
    basis: tuple
    combined: np.ndarray
    default_temperature: float
    observer: tuple
    face_size: int
    frame: int = 1
    engine: str = "CYCLES"
    method: str = "cube"
    residual: float = 0.0
    version: str = STARBOW_VERSION
    info: dict = field(default_factory=dict)
    varying: tuple = None
    log_doppler: np.ndarray = None
    moving: dict = None

    def __post_init__(self):
        temps = tuple(float(round(float(t))) for t in self.temperatures)
        if any(not np.isfinite(t) or t <= 0 for t in temps):
            raise ValueError(f"basis temperatures must be positive, got {temps}")
        if list(temps) != sorted(set(temps)):
            raise ValueError(f"basis temperatures must be distinct and ascending, got {temps}")
        self.temperatures = temps
        self.combined = np.ascontiguousarray(self.combined, dtype=np.float32)
        self.basis = tuple(np.ascontiguousarray(b, dtype=np.float32) for b in self.basis)
        if len(self.basis) != len(temps):
            raise ValueError(f"{len(temps)} temperatures but {len(self.basis)} basis images")
        shape = self.combined.shape
        if len(shape) != 3 or shape[2] != 3 or shape[1] != 2 * shape[0]:
            raise ValueError(f"combined must be (H, 2H, 3), got {shape}")
        for t, b in zip(temps, self.basis):
            if b.shape != shape:
                raise ValueError(f"basis {basis_channel(t)} has shape {b.shape}, expected {shape}")
        if self.varying is not None:
            colour, weighted = self.varying
            colour = np.ascontiguousarray(colour, dtype=np.float32)
            weighted = np.ascontiguousarray(weighted, dtype=np.float32).reshape(shape[:2] + (1,))
            if colour.shape != shape:
                raise ValueError(f"varying colour has shape {colour.shape}, expected {shape}")
            self.varying = (colour, weighted)
        if self.log_doppler is not None:
            ld = np.ascontiguousarray(self.log_doppler, dtype=np.float32)
            if ld.shape != shape[:2] + (2,):
                raise ValueError(f"log_doppler has shape {ld.shape}, expected "
                                 f"{shape[:2] + (2,)}")
            self.log_doppler = ld
        if self.moving:
            parts = {}
            for t, m in self.moving.items():
                t = float(round(float(t)))
                if t not in temps:
                    raise ValueError(f"moving part at {t:g} K, which is not a basis")
                m = np.ascontiguousarray(m, dtype=np.float32)
                if m.shape != shape:
                    raise ValueError(f"moving part {basis_channel(t)} has shape {m.shape}, "
                                     f"expected {shape}")
                parts[t] = m
            self.moving = {t: parts[t] for t in temps if t in parts}
        else:
            self.moving = None
        self.default_temperature = float(round(float(self.default_temperature)))
        self.observer = tuple(float(x) for x in self.observer)
        if len(self.observer) != 3:
            raise ValueError("observer must be a 3-vector")
        self.face_size = int(self.face_size)
        self.frame = int(self.frame)
        self.residual = float(self.residual)

    # ----------------------------------------------------------------------------------------
    @property
    def height(self):
        return self.combined.shape[0]

    @property
    def width(self):
        return self.combined.shape[1]

    def names(self):
        """Basis pass names (``'T5900'``...) in the order of :attr:`temperatures`."""
        return [basis_channel(t) for t in self.temperatures]

    def moving_names(self):
        """Pass names of the moving parts (``'M5900'``...), in basis order."""
        return [moving_channel(t) for t in (self.moving or {})]

    def basis_for(self, temperature):
        """The basis image of one temperature (KeyError if the map has no such basis)."""
        t = float(round(float(temperature)))
        try:
            return self.basis[self.temperatures.index(t)]
        except ValueError:
            raise KeyError(f"no basis at {t:g} K (have {self.names()})") from None

    def basis_sum(self):
        """Σ_j c_j, plus the varying light where there is some: equal to ``combined``."""
        out = np.zeros_like(self.combined)
        for b in self.basis:
            out += b
        for m in (self.moving or {}).values():
            out += m
        if self.varying is not None:
            out += self.varying[0]
        return out

    # ----------------------------------------------------------------------------------------
    def attributes(self):
        """The ``starbow/*`` header attributes of the map file."""
        out = {
            "starbow/format": FORMAT_VERSION,
            "starbow/version": str(self.version),
            "starbow/temperatures": exr.Attribute("floatvector", list(self.temperatures)),
            "starbow/default_temperature": float(self.default_temperature),
            "starbow/observer": exr.Attribute("v3d", list(self.observer)),
            "starbow/face_size": self.face_size,
            "starbow/frame": self.frame,
            "starbow/engine": str(self.engine),
            "starbow/method": str(self.method),
            "starbow/residual": float(self.residual),
        }
        if self.varying is not None:
            out["starbow/varying"] = 1
        if self.log_doppler is not None:
            out["starbow/moving"] = 1
        if self.moving:
            out["starbow/moving_bases"] = exr.Attribute("floatvector", list(self.moving))
        warnings = [str(w) for w in self.info.get("warnings", ())]
        if warnings:
            out["starbow/warnings"] = exr.Attribute("stringvector", warnings)
        return out

    def save(self, path, *, attributes=None):
        """Write the map as a multilayer EXR (atomically; see the module docstring).

        ``attributes``: extra header attributes (e.g. a cache key), names outside
        ``starbow/`` or under ``starbow/extra/``.
        """
        passes = {f"{LAYER}.Combined": self.combined}
        for name, b in zip(self.names(), self.basis):
            passes[f"{LAYER}.{name}"] = b
        if self.varying is not None:
            passes[f"{LAYER}.Varying"] = self.varying[0]
            passes[f"{LAYER}.VaryingLogT"] = self.varying[1]
        if self.log_doppler is not None:
            ld = self.log_doppler
            passes[f"{LAYER}.MotionLogD"] = np.concatenate([ld, np.zeros_like(ld[..., :1])],
                                                           axis=-1)
        for t, m in (self.moving or {}).items():
            passes[f"{LAYER}.{moving_channel(t)}"] = m
        attrs = self.attributes()
        for k, v in (attributes or {}).items():
            if k in attrs:
                raise ValueError(f"attribute {k!r} is written by RadianceMap itself")
            attrs[k] = v
        # ZIP: of the lossless compressions Blender can open (ZSTD it cannot), the smallest on
        # rendered maps (half of NONE; PIZ is larger) at ~5x NONE's write time
        # (benchmarks/bench_exr.py).
        exr.write_exr(os.fspath(path), exr.ungroup_passes(passes), attributes=attrs,
                      compression="zip", pixel_type="float")

    @classmethod
    def load(cls, path):
        """Read a map written by :meth:`save`.

        Raises
        ------
        ValueError
            One line naming the file: missing, not an EXR, not a Starbow radiance map, or an
            inconsistent one.
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ValueError(f"{path}: no such radiance map file")
        try:
            channels, attrs = exr.read_exr(path)
        except (OSError, ValueError) as exc:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            if not msg.startswith(path):
                msg = f"{path}: {msg}"
            raise ValueError(msg) from None
        need = ("starbow/format", "starbow/temperatures", "starbow/default_temperature",
                "starbow/observer", "starbow/face_size", "starbow/frame", "starbow/engine")
        missing = [k for k in need if k not in attrs]
        if missing:
            raise ValueError(f"{path}: not a Starbow radiance map (no {missing[0]!r} attribute)")
        if attrs["starbow/format"] != FORMAT_VERSION:
            raise ValueError(f"{path}: Starbow radiance map format {attrs['starbow/format']!r}, "
                             f"this Starbow reads format {FORMAT_VERSION}")
        passes = exr.group_passes(channels)
        temps = list(attrs["starbow/temperatures"] or [])
        try:
            combined = passes[f"{LAYER}.Combined"]
            basis = [passes[f"{LAYER}.{basis_channel(t)}"] for t in temps]
            varying = None
            if attrs.get("starbow/varying"):
                varying = (passes[f"{LAYER}.Varying"][..., :3], passes[f"{LAYER}.VaryingLogT"])
            log_doppler = (passes[f"{LAYER}.MotionLogD"][..., :2]
                           if attrs.get("starbow/moving") else None)
            moving = {t: passes[f"{LAYER}.{moving_channel(t)}"][..., :3]
                      for t in list(attrs.get("starbow/moving_bases") or [])}
        except KeyError as exc:
            raise ValueError(f"{path}: Starbow radiance map without the pass {exc.args[0]!r}") \
                from None
        extra = {k: v for k, v in attrs.items() if k.startswith("starbow/extra/")}
        try:
            return cls(temperatures=temps, basis=basis, combined=combined,
                       default_temperature=attrs["starbow/default_temperature"],
                       observer=attrs["starbow/observer"], face_size=attrs["starbow/face_size"],
                       frame=attrs["starbow/frame"], engine=attrs["starbow/engine"],
                       method=attrs.get("starbow/method", "cube"),
                       residual=attrs.get("starbow/residual", 0.0),
                       version=attrs.get("starbow/version", "unknown"), varying=varying,
                       log_doppler=log_doppler, moving=moving,
                       info={"path": path, "attributes": extra,
                             "warnings": list(attrs.get("starbow/warnings", []))})
        except ValueError as exc:
            raise ValueError(f"{path}: inconsistent Starbow radiance map ({exc})") from None
