# SPDX-License-Identifier: GPL-3.0-or-later
"""One shot's plan: the method, capture and face size its frames follow, and why (pure).

A *shot* is the frames one command renders (``starbow render --frames A-B``, *Render
Animation*, a farm job, one frame).  Its plan is decided once, before the first frame, from
what Starbow knows of the shot (:class:`ShotFacts`, gathered by ``addon/blender/shot.py``):
the engine; what the user asked for (``auto`` or a fixed method, capture, face size); whether
one radiance map can serve every frame (nothing in the scene changes but the camera's velocity
and look settings, the camera stays put, no object moves); the output's
size; each frame's automatic face size; the samples.  :func:`plan_shot` turns them into one
:class:`ShotPlan` (docs/how-it-works.md, "What `auto` chooses"):

* ``--method direct`` / ``--capture …`` / ``--face-size N`` are followed as asked;
* otherwise the cheapest path that is exact for the shot: with Cycles the direct method (an
  aberrating camera: exact, about one ordinary render per frame), unless one map captured once
  at the density the whole range needs (:func:`range_face_size`) and re-composited for every
  frame costs less (a camera at rest over many frames while β, exposure or effects change);
  with Eevee (no direct method) a full map, one for the range where it can serve every frame,
  else one per frame;
* a map-only purpose (*Set Up Relativistic Compositor*, *Bake*, Live) keeps a full map;
* a full capture whose faces make it many times dearer per frame than a render of the view is
  named in a warning with its cost (:data:`WARN_RATIO`).

The costs (:class:`CostModel`) are wall-clock estimates calibrated on this project's 2-core CPU
machine with ``benchmarks/bench_defaults.py`` (docs/accuracy-and-speed.md, "The default
against every fixed choice"); only their ratios decide.

Examples
--------
>>> facts = ShotFacts(engine="CYCLES", frames=(1,), width=480, height=270, samples=32,
...                   auto_faces=(256,))
>>> p = plan_shot(facts)
>>> p.method, p.capture, p.reason
('direct', None, 'Cycles, one frame: exact, cheaper than any capture')
>>> still = ShotFacts(engine="BLENDER_EEVEE", frames=(1, 2, 3, 4), width=480, height=270,
...                   samples=4, auto_faces=(2048, 1024, 512, 256))
>>> p = plan_shot(still)
>>> p.method, p.capture, p.face_size, p.shared_map
('cubemap', 'full', 2048, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from . import optics, sphere

__all__ = ["ShotFacts", "ShotPlan", "CostModel", "COSTS", "plan_shot", "auto_face_size",
           "range_face_size", "face_needs", "range_face_sizes", "AUTO_FACE_MIN",
           "AUTO_FACE_MAX", "UNSEEN_FACE", "FACE_STEP", "NEED_SAMPLES", "WARN_RATIO", "CYCLES", "EEVEE"]

CYCLES, EEVEE = "CYCLES", "BLENDER_EEVEE"

#: Bounds of the automatic face size.
AUTO_FACE_MIN, AUTO_FACE_MAX = 64, 2048

#: The size of a cube face no frame of a shot looks at (rendered all the same, small: the map
#: has no hole).
UNSEEN_FACE = 16

#: A shared map's per-face sizes are rounded up to a multiple of this many pixels.
FACE_STEP = 8

#: Output pixels per axis :func:`face_needs` looks at (at most; every pixel of smaller views).
NEED_SAMPLES = 96

#: A full capture costing more than this many renders of the view per frame it serves is named
#: in a warning with its cost.
WARN_RATIO = 4.0


def auto_face_size(camera, beta):
    """The cube-face size whose texels match the output's pixels at the view's centre.

    A 90° face of N pixels has texels of 90°/N; an output pixel at the view centre spans
    ``fov_x / W`` in the observer's frame, which is ``1/D`` times larger in the rest frame
    (the aberration map's local scale factor is D).  So N = W · (90°/fov_x) · D_centre,
    rounded up to a power of two and kept in [64, 2048].  Larger faces do not help: forward at
    high β bilinear lookups then point-sample a squeezed sky and alias
    (docs/accuracy-and-speed.md, "Speed against accuracy": at β = 0.9 forward, face 1024 is
    1.7–3.5× worse than 128–256 for a 320-px output).

    Parameters
    ----------
    camera : CameraModel
    beta : sequence of float
        The frame's world-frame β.

    Returns
    -------
    int
    """
    n_rest = _rest_density(camera)
    d_centre = 1.0 if camera.projection == "EQUIRECT" else \
        float(optics.doppler_factor(camera.view_direction, beta))
    # A power of two: at most 2× the texels needed, and nearby velocities share one map.
    n = 2 ** math.ceil(math.log2(max(1.0, n_rest * min(1.0, d_centre))))
    return int(min(AUTO_FACE_MAX, max(AUTO_FACE_MIN, n)))


def _rest_density(camera):
    """Texels per 90° that match the output's pixels at rest (:func:`auto_face_size`)."""
    if camera.projection == "EQUIRECT":
        return camera.width / 4.0
    sx, _, ox, _ = camera.plane_params()
    half = max(abs(ox), abs(camera.width * sx + ox))
    return camera.width * (math.pi / 2) / (2.0 * math.atan(half))


def face_needs(camera, beta):
    r"""Each cube face's size that matches the output's pixels where this view reads it.

    :func:`auto_face_size` sizes all six faces for the view's centre.  A view reads only some
    faces, and each at its own density: an output pixel looking along :math:`d_{obs}` spans
    :math:`1/D(d_{obs})` times its angle in the rest frame (the aberration map's local scale
    factor, :math:`D = \gamma(1 - eta\cdot d_{obs})`, Weiskopf [1]_ eq. (2);
    docs/how-it-works.md, "What `auto` chooses").  A face's need is the rest density
    ``N₀`` (:func:`auto_face_size`'s, texels per 90° at rest) times ``min(1, D)`` at the
    finest pixel the view sends into that face, as :func:`auto_face_size` does at the centre;
    0 for a face no pixel reads.  Pixels on a regular subsample of the view
    (the same view at most :data:`NEED_SAMPLES` pixels across) are counted for every face
    within 1.5 sample spacings of them, so a face that only a sliver of the view reaches
    still gets its density.

    Parameters
    ----------
    camera : CameraModel
    beta : sequence of float
        The frame's world-frame β.

    Returns
    -------
    tuple of int
        One need per face of :data:`.sphere.CUBE_FACES` (in its order), unrounded.

    References
    ----------
    .. [1] D. Weiskopf, "Fast Visualization of Special Relativistic Effects on Geometry and
       Illumination", Data Visualization 2000 (Proc. VisSym).

    Examples
    --------
    A 50 mm view along +Y at rest reads only the +Y face, at :func:`auto_face_size`'s density
    before its power-of-two rounding; at β = 0.9 along the view it reads five faces, all
    coarsely: D = 0.23 at the centre, 0.39 in the corners, which reach
    about 80° off the motion in the rest frame, on the side faces.

    >>> from starbow.addon.core.camera import CameraModel
    >>> cam = CameraModel(width=256, height=144, lens=50.0, rotation=np.array(
    ...     [[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]))
    >>> face_needs(cam, (0, 0, 0))
    (0, 0, 582, 0, 0, 0)
    >>> face_needs(cam, (0, 0.9, 0))
    (223, 223, 170, 0, 182, 182)
    """
    n_rest = _rest_density(camera)
    k = min(1.0, NEED_SAMPLES / max(camera.width, camera.height))
    small = replace(camera, width=max(2, round(camera.width * k)),
                    height=max(2, round(camera.height * k)))
    d_obs = small.world_directions()
    d_rest, dop = optics.observer_to_rest(d_obs, beta)
    # One sample spacing, in direction components: every face within it of a sample counts it.
    steps = [np.linalg.norm(np.diff(d_rest, axis=a), axis=-1).max(initial=0.0) for a in (0, 1)]
    slack = 1.5 * max(steps)
    need = (n_rest * np.minimum(1.0, dop)).ravel()
    d_rest = d_rest.reshape(-1, 3)
    top = np.abs(d_rest).max(axis=-1)
    out = []
    for face in sphere.CUBE_FACES:
        along = d_rest @ np.asarray(face.forward, float)
        near = along >= top - slack
        out.append(int(math.ceil(need[near].max() - 1e-9)) if near.any() else 0)
    return tuple(out)


def range_face_sizes(needs):
    """The per-face sizes of one map serving every frame: each face at the largest need any
    frame has of it (:func:`face_needs`), rounded up to :data:`FACE_STEP` and kept in
    [:data:`AUTO_FACE_MIN`, :data:`AUTO_FACE_MAX`]; a face no frame reads at
    :data:`UNSEEN_FACE`.

    >>> range_face_sizes([(0, 0, 582, 0, 0, 0), (223, 223, 170, 0, 182, 182)])
    (224, 224, 584, 16, 184, 184)
    """
    top = np.max(np.asarray(needs, dtype=float).reshape(-1, len(sphere.CUBE_FACES)), axis=0)
    out = []
    for n in top:
        if n <= 0:
            out.append(UNSEEN_FACE)
        else:
            n = FACE_STEP * math.ceil(n / FACE_STEP)
            out.append(int(min(AUTO_FACE_MAX, max(AUTO_FACE_MIN, n))))
    return tuple(out)


def range_face_size(auto_faces):
    """The one face size a map serving every frame needs: the largest of the frames' own
    (:func:`auto_face_size`), so no frame is coarser than it would be on its own.

    >>> range_face_size([2048, 1024, 512, 256])
    2048
    """
    return int(max(auto_faces))


@dataclass(frozen=True)
class CostModel:
    """Wall-clock estimates (seconds) of the paths a frame can take.

    A render call costs ``call`` (Cycles) or ``eevee_call + eevee_call_sample · samples``
    (Eevee) plus its pixel-samples at ``pixel_sample`` / ``eevee_pixel_sample`` each; a map of
    face N costs ``map_texel`` per texel of its 4N × 2N equirectangular map (stitch, basis
    split, EXR write and read); a frame from a map costs the lens composite
    (``composite`` + ``composite_pixel`` per output pixel + ``composite_texel`` per map texel);
    a direct frame the OSL camera's set-up (``direct_frame``), one render and the Doppler
    composite.  Calibrated with ``benchmarks/bench_defaults.py`` on this project's 2-core CPU
    (docs/accuracy-and-speed.md, "The default against every fixed choice").
    """

    pixel_sample: float = 1.6e-6
    call: float = 0.25
    # Eevee through software GL (llvmpipe): each render call costs seconds whatever its size
    # (4–10 s for a 34-px face, docs/live-preview.md); the pixel-sample cost is the slope
    # between six 256-px and six 512-px faces (bench_defaults.py --shots eevee --fixed-face
    # 256 512; docs/accuracy-and-speed.md).
    eevee_pixel_sample: float = 2.3e-6
    eevee_call: float = 5.0
    eevee_call_sample: float = 0.49
    map_texel: float = 6.0e-7
    composite: float = 0.35
    composite_pixel: float = 2.0e-6
    composite_texel: float = 3.0e-8
    direct_frame: float = 1.2
    adaptive_ratio: float = 1.5  # rendered pixels / output pixels, typical (bench_adaptive.py)
    adaptive_tiles: int = 40

    def render(self, engine, pixels, samples, calls=1):
        """One or more render calls rendering ``pixels`` in all."""
        if engine == EEVEE:
            return calls * (self.eevee_call + self.eevee_call_sample * samples) \
                + pixels * samples * self.eevee_pixel_sample
        return calls * self.call + pixels * samples * self.pixel_sample

    def full_capture(self, engine, face, samples, faces=None):
        """Six cube faces of ``face`` pixels (one-pixel margins) and their map; ``faces``:
        each face's own size instead (the map's is their largest)."""
        faces = tuple(faces) if faces else (face,) * 6
        face = max(faces)
        return self.render(engine, sum((f + 2) ** 2 for f in faces), samples, calls=6) \
            + 8 * face * face * self.map_texel

    def map_frame(self, width, height, face):
        """One frame composited from a map of ``face``-pixel faces."""
        return self.composite + width * height * self.composite_pixel \
            + 8 * face * face * self.composite_texel

    def direct(self, width, height, samples):
        """One direct-method frame (Cycles)."""
        return self.direct_frame + self.render(CYCLES, width * height, samples) \
            + self.composite + width * height * self.composite_pixel

    def adaptive(self, engine, width, height, samples):
        """One adaptive-capture frame (typical pixel ratio and tile count)."""
        px = self.adaptive_ratio * width * height
        return self.render(engine, px, samples, calls=self.adaptive_tiles) \
            + px * self.map_texel + self.map_frame(width, height, 0)


COSTS = CostModel()


@dataclass(frozen=True)
class ShotFacts:
    """What Starbow knows of a shot before its first frame (gathered once per shot).

    Attributes
    ----------
    engine : str
        Blender's engine id the frames render with (``'CYCLES'`` or ``'BLENDER_EEVEE'``).
    frames : tuple of int
    width, height : int
        The output's pixels.
    samples : int
        The render samples a capture or a direct frame uses.
    method : {'auto', 'cubemap', 'direct'}
        Asked for.
    capture : {'auto', 'adaptive', 'full'}
        Asked for (a face size means full).
    face_size : int or None
        Asked for: a full capture's faces.
    static : bool
        Nothing the capture sees changes over the frames (only the camera's velocity and look
        settings are animated).
    camera_still : bool
        The camera's position is the same at every frame.
    movers : bool
        Some object moves (a Starbow velocity): no map serves another frame or position.
    auto_faces : tuple of int
        Each frame's automatic face size (:func:`auto_face_size`), in ``frames`` order.
    face_needs : tuple of tuple of int
        Each frame's per-face needs (:func:`face_needs`), in ``frames`` order; empty where
        not known (then a shared map has one face size).
    purpose : {'render', 'map'}
        ``'map'``: a radiance map is the point (Set Up, Bake, Live), whatever the method.
    """

    engine: str
    frames: tuple
    width: int
    height: int
    samples: int
    method: str = "auto"
    capture: str = "auto"
    face_size: int | None = None
    static: bool = True
    camera_still: bool = True
    movers: bool = False
    auto_faces: tuple = ()
    face_needs: tuple = ()
    purpose: str = "render"

    @property
    def one_map(self):
        """Whether one map can serve every frame: several frames, nothing but the camera's
        velocity changing, the camera's position the same, no mover."""
        return len(self.frames) > 1 and self.static and self.camera_still and not self.movers

    def why_not_one_map(self):
        """A few words on why no map serves every frame (None where one can)."""
        if len(self.frames) <= 1:
            return "one frame"
        if self.movers:
            return "objects move"
        if not self.camera_still:
            return "the camera moves"
        if not self.static:
            return "the scene is animated"
        return None


@dataclass(frozen=True)
class ShotPlan:
    """How every frame of a shot renders (:func:`plan_shot`).

    Attributes
    ----------
    engine : str
        Blender's engine id.
    method : {'direct', 'cubemap'}
    capture : {'full', 'adaptive'} or None
        None with the direct method.
    face_size : int or None
        A full capture's faces: the one size of every frame's map, or None for each frame's
        own automatic size (:func:`auto_face_size`).  With ``face_sizes`` the largest of them
        (the map's size).
    face_sizes : tuple of int or None
        A shared map's faces, each at the density the frames need there
        (:func:`range_face_sizes`, in :data:`.sphere.CUBE_FACES` order); None: all at
        ``face_size``.
    shared_map : bool
        One map serves every frame (captured by the first, re-composited by the others).
    frames : tuple of int
    reason : str
        Why, in a few words (the progress line's ``plan:``).
    warnings : tuple of str
        Costs worth knowing (a full capture many times dearer than a render of the view).
    estimates : dict
        The cost model's seconds for the paths it compared (``'direct'``, ``'one map'``, ...).
    """

    engine: str
    method: str
    capture: str | None
    face_size: int | None
    shared_map: bool
    frames: tuple
    reason: str
    warnings: tuple = ()
    estimates: dict = field(default_factory=dict, compare=False)
    face_sizes: tuple | None = None

    def describe(self):
        """The progress line's text: what the frames do and why.

        >>> ShotPlan("CYCLES", "direct", None, None, False, (1,), "one frame").describe()
        'plan: direct method (one frame)'
        """
        if self.method == "direct":
            what = "direct method"
        elif self.capture == "adaptive":
            what = "adaptive capture per frame"
        elif self.shared_map and self.face_sizes:
            what = (f"one full map, faces of {min(self.face_sizes)}–{max(self.face_sizes)} px "
                    f"as the frames need them, for every frame")
        elif self.shared_map:
            what = f"one full map, {self.face_size}-px faces, for every frame"
        elif self.face_size:
            what = f"full capture per frame, {self.face_size}-px faces"
        else:
            what = "full capture per frame, each at its own face size"
        return f"plan: {what} ({self.reason})"


def _frames_text(frames):
    return f"{len(frames)} frames" if len(frames) != 1 else "one frame"


def _engine_name(engine):
    return "Cycles" if engine == CYCLES else "Eevee"


def _cost_warning(facts, face, frames_served, costs, faces=None):
    """A warning when a full capture at ``face`` (``faces``: each face's) costs many renders
    of the view per frame, because of its face size: its pixels too, not only its six render
    calls, are many times the view's (small faces for a small view cost six calls, not a dear
    face size)."""
    view = costs.render(facts.engine, facts.width * facts.height, facts.samples)
    capture = costs.full_capture(facts.engine, face, facts.samples, faces)
    ratio = capture / (frames_served * view)
    if ratio < WARN_RATIO:
        return None
    pixels = sum((f + 2) ** 2 for f in (faces or (face,) * 6))
    if pixels < WARN_RATIO * frames_served * facts.width * facts.height:
        return None
    cheaper = ("--method direct costs about one render per frame" if facts.engine == CYCLES
               else "a smaller --face-size costs less")
    per = "per frame" if frames_served == 1 else f"per frame of the {frames_served} it serves"
    size = f"{face}-px cube faces" if not faces else f"cube faces of up to {face} px"
    return (f"{size}: {pixels / 1e6:.1f} Mpx per map, ≈ {ratio:.0f}× "
            f"a render of the {facts.width}×{facts.height} view {per}: {cheaper}")


def plan_shot(facts, costs=COSTS):
    """The plan every frame of the shot ``facts`` follows (module docstring).

    Parameters
    ----------
    facts : ShotFacts
    costs : CostModel

    Returns
    -------
    ShotPlan

    Raises
    ------
    ValueError
        Facts that contradict each other (the direct method with Eevee; no frames; not one
        automatic face size per frame).
    """
    frames = tuple(int(f) for f in facts.frames)
    if not frames:
        raise ValueError("a shot needs at least one frame")
    if facts.auto_faces and len(facts.auto_faces) != len(frames):
        raise ValueError("give one automatic face size per frame")
    engine, n = facts.engine, len(frames)
    w, h, spp = facts.width, facts.height, facts.samples
    faces = tuple(int(f) for f in facts.auto_faces) or (AUTO_FACE_MIN,) * n
    one = facts.one_map
    why_not = facts.why_not_one_map()
    shared_face = int(facts.face_size or range_face_size(faces))
    # A shared map at the density each face needs (not when a face size is asked, nor for a
    # map that is the point: that one serves velocities not known now).
    shared_faces = None
    if one and not facts.face_size and facts.face_needs and facts.purpose == "render":
        if len(facts.face_needs) != n:
            raise ValueError("give one set of face needs per frame")
        shared_faces = range_face_sizes(facts.face_needs)
        shared_face = max(shared_faces)
    per_frame_faces = [int(facts.face_size or f) for f in faces]
    est = {}
    if engine == CYCLES:
        est["direct"] = n * costs.direct(w, h, spp)
    if one:
        est["one map"] = costs.full_capture(engine, shared_face, spp, shared_faces) \
            + n * costs.map_frame(w, h, shared_face)
    est["full per frame"] = sum(costs.full_capture(engine, f, spp) + costs.map_frame(w, h, f)
                                for f in per_frame_faces)
    est["adaptive per frame"] = n * costs.adaptive(engine, w, h, spp)

    def plan(method, capture, reason, face=None, shared=False):
        warnings = ()
        each = shared_faces if shared else None
        if capture == "full":
            sizes = [face] if face else sorted(set(per_frame_faces), reverse=True)
            line = _cost_warning(facts, sizes[0], n if shared else 1, costs, each)
            warnings = (line,) if line else ()
        return ShotPlan(engine, method, capture, face, shared, frames, reason, warnings, est,
                        each)

    def full(reason):
        if one:
            return plan("cubemap", "full", reason, shared_face, True)
        return plan("cubemap", "full", reason, facts.face_size)

    # What serves the frames, in a few words.
    if one:
        serves = "the camera stays put: one map"
    elif n > 1:
        serves = f"{why_not}: a map per frame"
    else:
        serves = ""
    tail = f"; {serves}" if serves else ""
    if facts.purpose == "map":
        return full("a radiance map" + tail)
    if facts.method == "direct":
        if engine != CYCLES:
            raise ValueError("the direct method needs Cycles")
        return plan("direct", None, "as asked: --method direct")
    capture = "full" if facts.face_size else facts.capture
    if capture == "adaptive":
        return plan("cubemap", "adaptive", "as asked: --capture adaptive (a map for each "
                                           "frame's β and view)")
    if capture == "full":
        asked = f"--face-size {facts.face_size}" if facts.face_size else "--capture full"
        if not facts.face_size and one:
            tail = ("; the camera stays put: one map, each face at the range's density"
                    if shared_faces else "; the camera stays put: one face size, one map")
        elif not facts.face_size and n > 1:
            tail = f"; {why_not}: each frame's own face size"
        return full(f"as asked: {asked}{tail}")
    if facts.method == "auto" and engine == CYCLES:
        if one and est["one map"] < est["direct"]:
            return full(f"the camera stays put: one map ≈ {est['one map']:.0f} s < {n} direct "
                        f"frames ≈ {est['direct']:.0f} s")
        if n == 1:
            return plan("direct", None, "Cycles, one frame: exact, cheaper than any capture")
        if one:
            return plan("direct", None, f"Cycles: {n} direct frames ≈ {est['direct']:.0f} s < "
                                        f"one {shared_face}-px map ≈ {est['one map']:.0f} s")
        return plan("direct", None, f"Cycles; {why_not}: no map serves two frames")
    # A map with the capture left to Starbow: --method cubemap, or Eevee (no direct method).
    lead = "as asked: --method cubemap" if facts.method == "cubemap" else "Eevee"
    if engine == EEVEE:
        return full(lead + tail)
    if one and est["one map"] <= est["adaptive per frame"]:
        return full(f"{lead}; the camera stays put: one map ≈ {est['one map']:.0f} s < {n} "
                    f"adaptive captures ≈ {est['adaptive per frame']:.0f} s")
    if one:
        tail = (f" ({n} captures ≈ {est['adaptive per frame']:.0f} s < one map ≈ "
                f"{est['one map']:.0f} s)")
    else:
        tail = f"; {why_not}" if n > 1 else ""
    return plan("cubemap", "adaptive", f"{lead}; adaptive renders only what the view needs"
                                       + tail)
