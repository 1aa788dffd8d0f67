# SPDX-License-Identifier: GPL-3.0-or-later
"""The main job (``starbow demo``): the sample scenes rendered into ``out/``.

What it writes (``--quick``: smaller images and a fly-through of 7 frames instead of 73):

* the seed's Fig. 3 on the tunnel (β = 0.6): ``fig3_{a,b,c,d}.png`` and ``fig3_tunnel.png``;
* Penrose–Terrell (spheres passed sideways at β = 0.9): ``penrose_terrell_{a,b,c,d}.png``, the
  sheet ``penrose_terrell.png`` and ``penrose_terrell_fit.png``, the centre sphere's outline with
  the circle fitted to it (:func:`outline_circle`);
* Terrell (a checkered cube and two gridded spheres passing a camera at rest at β = 0, 0.5, 0.9,
  then with the camera riding along): ``terrell_{a,b,c,d}.png``, the sheet ``terrell.png``, the
  abeam sphere's circle fits and the colours the physics predicts for each object;
* the tunnel in 360° (equirectangular, β = 0.9): ``vr360_{a,b,c,d}.png`` and ``vr360_tunnel.png``;
* the colour shift (red, green, blue, yellow and a checker, RGB emission, approached and left
  behind at β = 0.1 … 0.6 under both RGB models): ``colour_shift_{tint,spectral}_*.png`` and
  the sheet ``colour_shift.png``;
* the fly-through (β from 0 to 0.99 in 3 s, with the β/γ/time overlay, and a ship at β = 0.6):
  ``flythrough/frame_####.png``, ``flythrough.gif``, ``flythrough.mp4`` (when Blender has FFmpeg)
  and the sheet ``flythrough.png``;
* each scene's ``.blend`` and ``measurements.json`` (how each image was rendered, circle fits,
  per-frame β, γ and times).

Every image is rendered with the method the speed/accuracy study recommends for it
(:data:`RENDER`).

Development-side only: it needs the repository's ``sample_scenes/`` (imported as
``starbow.sample_scenes``) and matplotlib, and the extension's zip leaves it out with them.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import textwrap
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..core import lut, moving, optics
from ..core.circle_fit import outline_circle
from ..core.errors import StarbowError
from ..core.files import atomic_write
from ..core.progress import ProgressLine
from .session import start_bpy

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "sample_scenes"

FIG3_PANELS = (
    ("a", "(a) at rest, β = 0", dict(velocity=(0.0, 0.0, 0.0), effects="geometry")),
    ("b", "(b) aberration only, β = 0.6", dict(effects="geometry")),
    ("c", "(c) + Doppler shift", dict(effects="doppler")),
    ("d", "(d) + searchlight, intensity × 0.1", dict(effects="all", exposure=math.log2(0.1))),
)

PT_PANELS = (
    ("a", "(a) at rest, β = 0", dict(velocity=(0.0, 0.0, 0.0), effects="geometry")),
    ("b", "(b) aberration only, β = 0.9 (→)", dict(effects="geometry")),
    ("c", "(c) + Doppler shift", dict(effects="doppler")),
    ("d", "(d) + searchlight, intensity × 4", dict(effects="all", exposure=2.0)),
)

VR_PANELS = (
    ("a", "(a) at rest, β = 0", dict(velocity=(0.0, 0.0, 0.0), effects="geometry")),
    ("b", "(b) aberration only, β = 0.9", dict(effects="geometry")),
    ("c", "(c) + Doppler shift", dict(effects="doppler")),
    ("d", "(d) + searchlight, intensity × 0.1", dict(effects="all", exposure=math.log2(0.1))),
)

#: The Terrell panels: (key, caption, frame of ``sample_scenes/terrell.py``, FrameSettings
#: overrides).  Each frame keys the objects' (and in frame 4 the camera's) velocities.  The
#: captions say what to look for (docs/gallery.md says why).
TERRELL_PANELS = (
    ("a", "(a) at rest: the cube's front and a sliver of its right side", 1,
     dict(exposure=0.0)),
    ("b", "(b) β = 0.5 (→): the cube turns, the pole swings 30°; approaching blue, "
          "receding red", 2, dict(exposure=0.0)),
    ("c", "(c) β = 0.9, intensity × 4: the trailing face shows, the sphere stays round; "
          "all redder", 3, dict(exposure=2.0)),
    ("d", "(d) the camera riding along at β = 0.9: all as at rest but the lamps, "
          "which rush by", 4, dict(exposure=0.0)),
)

#: The colour-shift panel's speeds, top row first: (label, β toward the row; negative: away).
COLOUR_SPEEDS = (("receding", -0.3), ("receding", -0.1), ("at rest", 0.0), ("approaching", 0.1),
                 ("approaching", 0.2), ("approaching", 0.3), ("approaching", 0.6))
#: Its columns: the RGB models (``FrameSettings.rgb_model``), left to right.
COLOUR_MODELS = ("tint", "spectral")


def doppler_ahead(beta):
    """D = γ (1 − β) = √((1 − β)/(1 + β)) straight ahead of a camera moving at ``beta`` along
    its view (negative: away from it); eq. (2) of D. Weiskopf, "Fast Visualization of Special
    Relativistic Effects on Geometry and Illumination", Data Visualization 2000.

    Examples
    --------
    >>> f"{doppler_ahead(0.6):.2f} {doppler_ahead(-0.6):.2f}"
    '0.50 2.00'
    """
    return math.sqrt((1.0 - beta) / (1.0 + beta))


def white_exposure(d, temperature=6504.0):
    """The exposure (stops) that keeps a white of the default basis (Planck at
    ``temperature``) at its rest luminance under Effects = Doppler at Doppler factor ``d``.

    With the wavelength shift alone, :math:`L_{obs}(\\lambda) = L_{rest}(\\lambda/D)`, a
    Planck spectrum becomes :math:`D^5\\,B(\\lambda, T/D)` (the searchlight law, eq. (3) of
    [1]_, without its :math:`D^{-5}`); its luminance relative to the rest one is read from
    Starbow's Doppler LUT.

    References
    ----------
    .. [1] D. Weiskopf, "Fast Visualization of Special Relativistic Effects on Geometry and
       Illumination", Data Visualization 2000 (Proc. VisSym).

    Examples
    --------
    >>> white_exposure(1.0)
    0.0
    >>> round(white_exposure(0.5), 2), round(white_exposure(1.36), 2)  # dimmer, then brighter
    (1.92, -0.13)
    """
    if d == 1.0:
        return 0.0
    planck = lut.build_lut([temperature])
    white = planck.rest_rgb[:1]  # (1 basis, 3): the basis itself
    ratio = float(planck.apply(white, d, "doppler") @ planck.luminance
                  / (white[0] @ planck.luminance))
    return -math.log2(ratio)


def colour_rows():
    """The colour-shift panel's row labels, top first (:data:`COLOUR_SPEEDS`).

    Examples
    --------
    >>> colour_rows()[:3]
    ('receding, β = 0.3\\nD = 1.36', 'receding, β = 0.1\\nD = 1.11', 'at rest, β = 0')
    """
    return tuple(f"{label}, β = {abs(b):g}" + (f"\nD = {doppler_ahead(b):.2f}" if b else "")
                 for label, b in COLOUR_SPEEDS)


def colour_panels():
    """``(key, caption, FrameSettings overrides)`` of the colour-shift panel, row by row
    (:data:`COLOUR_SPEEDS`), each row the models of :data:`COLOUR_MODELS` in order.

    Every tile is Effects = Doppler (aberration and colour, no searchlight), exposed by
    :func:`white_exposure` of the D straight ahead, so a white panel would look equally bright
    in every row: what changes is the colour.

    Examples
    --------
    >>> key, caption, kw = colour_panels()[-1]
    >>> key, caption
    ('spectral_a60', 'spectral: approaching, β = 0.6 (D = 0.50)')
    >>> kw["velocity"], kw["effects"], kw["rgb_model"], round(kw["exposure"], 2)
    ((0.0, 0.6, 0.0), 'doppler', 'spectral', 1.92)
    """
    panels = []
    for label, beta in COLOUR_SPEEDS:
        tag = ("a" if beta > 0 else "r" if beta < 0 else "") + f"{round(abs(beta) * 100):02d}"
        speed = f"β = {abs(beta):g}" + (f" (D = {doppler_ahead(beta):.2f})" if beta else "")
        exposure = white_exposure(doppler_ahead(beta))
        for model in COLOUR_MODELS:
            panels.append((f"{model}_{tag}", f"{model}: {label}, {speed}",
                           dict(velocity=(0.0, beta + 0.0, 0.0), effects="doppler",
                                exposure=exposure, rgb_model=model)))
    return tuple(panels)


COLOUR_PANELS = colour_panels()
COLOUR_TITLE = ("Red, green, blue and yellow RGB emission and a checker, approached and left "
                "behind: Doppler colour without the searchlight, exposed so white keeps its "
                "brightness")

#: Sizes: (default, quick).  ``samples`` are Cycles' samples per pixel of the render (the
#: direct method's view, or a full capture's faces); ``face`` is a full capture's cube face.
SIZES = {
    "fig3": dict(resolution=((640, 360), (320, 180)), face=(512, 256), samples=(16, 4)),
    "penrose_terrell": dict(resolution=((640, 360), (320, 180)), face=(512, 256),
                            samples=(16, 4)),
    "terrell": dict(resolution=((640, 360), (320, 180)), face=(512, 256), samples=(16, 4)),
    "vr360": dict(resolution=((1024, 512), (512, 256)), face=(512, 256), samples=(16, 4)),
    "flythrough": dict(resolution=((480, 270), (240, 135)), face=(192, 128), samples=(4, 2)),
    "colour_shift": dict(resolution=((320, 96), (160, 48)), face=(256, 128), samples=(16, 4)),
}
FLY_QUICK_STEP = 12  # --quick renders every 12th frame: 1, 13, ..., 73

#: How each gallery image is rendered: the method the speed/accuracy study recommends for it
#: (docs/accuracy-and-speed.md, "Speed against accuracy": with Cycles prefer ``--method
#: direct``, the most accurate variant on the tunnel, 16 spp ΔE2000 0.29 against 0.40 adaptive and 1.18 for the full capture
#: at face 512, and tied with adaptive on Penrose–Terrell at a third of its time).  Every scene
#: here is Cycles, so every image is direct: it resamples nothing, so it is as sharp where
#: D > 1 (magnified: the Penrose–Terrell spheres at 67.5°–135°, the 360° view's rear half, the
#: fly-through's rim) as anywhere, where a full capture at the old face sizes is blurred
#: (``benchmarks/gallery_sharpness.py`` measures it).  ``{"method": "cubemap", "capture":
#: "full"}`` renders an image the old way, at its ``face`` size.
RENDER = {
    "fig3": dict(method="direct"),
    "penrose_terrell": dict(method="direct"),
    "terrell": dict(method="direct"),
    "vr360": dict(method="direct"),
    "flythrough": dict(method="direct"),
    "colour_shift": dict(method="direct"),
}


def image_size(name, quick):
    s = SIZES[name]
    i = 1 if quick else 0
    return s["resolution"][i], s["face"][i], s["samples"][i]


def frame_settings(name, quick, cache_dir=None, render=None, **overrides):
    """The :class:`FrameSettings` keywords of gallery image ``name`` (:data:`RENDER`,
    :data:`SIZES`); ``render`` replaces its :data:`RENDER` entry, ``overrides`` add to it.

    Examples
    --------
    >>> frame_settings("vr360", quick=True)
    {'method': 'direct', 'samples': 4}
    >>> frame_settings("vr360", quick=True, render=dict(method="cubemap", capture="full"),
    ...                cache_dir="c")
    {'method': 'cubemap', 'capture': 'full', 'samples': 4, 'face_size': 256, 'cache_dir': 'c'}
    """
    _, face, samples = image_size(name, quick)
    kw = dict(RENDER[name] if render is None else render)
    kw["samples"] = samples
    if kw.get("method", "cubemap") == "cubemap":
        if kw.get("capture") != "adaptive":
            kw["face_size"] = face
        kw["cache_dir"] = cache_dir
    kw.update(overrides)
    return kw


def _file_backed(blend):
    """The demo saved ``blend`` and only renders it from here on: key its maps by the file."""
    from ..blender import cache  # Blender glue: bpy

    cache.mark_file_backed(str(blend))


def _build(name, size, out_dir, blend_name, quick, **kw):
    """Start bpy and build the sample scene ``name`` into ``out_dir/blend_name`` at the
    ``size`` entry of :data:`SIZES`; its maps are keyed by the saved file.

    Returns ``(module, scene, blend, resolution, face)``: the scene script's module too.
    """
    start_bpy()
    res, face, samples = image_size(size, quick)
    blend = out_dir / blend_name
    module = load_scene_module(name)
    from ..blender.quiet import quiet_blender  # Blender glue: bpy, started above

    with quiet_blender():  # Blender's 'Info: Saved as …' lines
        scene = module.build(str(blend), resolution=res, samples=samples, **kw)
    _file_backed(blend)
    return module, scene, blend, res, face


def _render_info(name, quick):
    """What ``measurements.json`` records of how image ``name`` was rendered."""
    kw = frame_settings(name, quick)
    kw.pop("cache_dir", None)
    return {"render": kw}


def load_scene_module(name):
    """The sample scene script ``sample_scenes/<name>.py``, imported (it imports bpy)."""
    path = SCENES / f"{name}.py"
    if not path.is_file():
        raise StarbowError(f"sample scene script not found: {path} (run from a Starbow checkout)")
    # Lazily: the scene scripts import bpy (start_bpy starts it first) and exist only in a
    # checkout (neither the extension nor an installed package has sample_scenes/).
    from ...sample_scenes import (colour_shift, flythrough, penrose_terrell, terrell, tunnel,
                                  vr360)

    scenes = {m.__name__.rsplit(".", 1)[-1]: m
              for m in (colour_shift, flythrough, penrose_terrell, terrell, tunnel, vr360)}
    if name not in scenes:
        raise StarbowError(f"not a sample scene: {name!r} (one of {', '.join(sorted(scenes))})")
    return scenes[name]


def read_gray(path):
    """A PNG's brightness, max(R, G, B) in [0, 1] (display values)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(str(path))
    return img[..., :3].max(axis=-1) if img.ndim == 3 else img


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------

def render_panels(scene, panels, prefix, out_dir, *, name, quick, progress=None, label="",
                  render=None, frames=None):
    """Render one still per panel ``(key, caption, FrameSettings overrides)``, each with the
    settings of gallery image ``name`` (:func:`frame_settings`), at the scene's current frame
    or, with ``frames``, at each panel's own."""
    from ..blender import pipeline  # Blender glue: bpy, started by start_bpy

    paths, seconds = [], []
    frames = [scene.frame_current] * len(panels) if frames is None else list(frames)
    for (key, _, kw), frame in zip(panels, frames, strict=True):
        path = str(out_dir / f"{prefix}_{key}.png")
        settings = pipeline.FrameSettings(**frame_settings(
            name, quick, str(out_dir / "cache"), render, **kw))
        res = pipeline.render_frame(scene, frame, path, settings, progress=progress)
        paths.append(path)
        seconds.append(round(res.timings["total"], 2))
        if progress:
            progress.step_done(f"{label} {key} → {path} ({res.timings['total']:.1f} s)")
    return paths, seconds


def fig3(out_dir, *, quick=False, progress=None):
    """Render the seed's Fig. 3 on the tunnel scene; return the paths written."""
    return _fig3(out_dir, quick=quick, progress=progress)[0]


def _fig3(out_dir, *, quick, progress):
    _, scene, blend, res, face = _build("tunnel", "fig3", out_dir, "tunnel.blend", quick)
    paths, seconds = render_panels(scene, FIG3_PANELS, "fig3", out_dir, name="fig3",
                                   quick=quick,
                                   progress=progress, label="tunnel Fig. 3")
    sheet = out_dir / "fig3_tunnel.png"
    contact_sheet(paths, [p[1] for p in FIG3_PANELS], sheet,
                  "The tunnel (3 500 K, 5 900 K, 10 000 K) seen moving toward its end at β = 0.6")
    return [*paths, str(sheet), str(blend)], {"resolution": res, **_render_info("fig3", quick),
                                              "seconds": seconds}


def penrose_terrell(out_dir, *, quick=False, progress=None):
    """The Penrose–Terrell stills, the sheet, and the centre sphere's circle fit."""
    pt, scene, blend, res, face = _build("penrose_terrell", "penrose_terrell", out_dir,
                                         "penrose_terrell.blend", quick)
    paths, seconds = render_panels(scene, PT_PANELS, "penrose_terrell", out_dir, name="penrose_terrell",
                                   quick=quick,
                                   progress=progress, label="Penrose–Terrell")
    fits = {}
    for key in ("b", "c", "d"):
        gray = read_gray(paths["abcd".index(key)])
        fits[key] = {kind: _rounded(outline_circle(gray, subpixel=sub, **FIT))
                     for kind, sub in (("subpixel", True), ("pixel_centres", False))}
    # For contrast: at rest, the sphere 32° left of the view's centre, through the perspective
    # projection (a sphere off the axis projects to an ellipse, relativity or not).
    x, y, _ = pt.sphere_positions()["Sphere 45"]
    seed = (res[1] // 2, int(res[0] / 2 * (1 + (x / y) / math.tan(math.radians(45)))))
    fits["a_off_centre"] = _rounded(outline_circle(read_gray(paths[0]), seed=seed, **FIT))
    fit_png = out_dir / "penrose_terrell_fit.png"
    _fit_figure(paths[1], fits["b"]["subpixel"], fit_png)
    b = fits["b"]["subpixel"]
    sheet = out_dir / "penrose_terrell.png"
    contact_sheet(paths, [p[1] for p in PT_PANELS], sheet,
                  "Identical 10 000 K spheres passed sideways at β = 0.9: the centre one's "
                  f"outline is a circle to {b['rms']:.2f} px rms (r = {b['radius']:.1f} px)")
    return [*paths, str(sheet), str(fit_png), str(blend)], {
        "resolution": res, **_render_info("penrose_terrell", quick), "seconds": seconds,
        "centre_sphere": pt.HERO,
        "circle_fit": fits}


#: How the demo finds a sphere's edge: at 30 % of the local brightness (a 9 px window), the same
#: for every panel, however the searchlight grades the disc.
FIT = dict(level=0.3, local=9)


def _rounded(fit):
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in asdict(fit).items()}


def _fit_figure(png, fit, output):
    """The centre sphere cropped from ``png`` with its fitted circle drawn over it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    img = mpimg.imread(str(png))
    cx, cy, r = fit["cx"], fit["cy"], fit["radius"]
    m = 1.35 * r
    x0, x1 = max(0, int(cx - m)), min(img.shape[1], int(cx + m) + 1)
    y0, y1 = max(0, int(cy - m)), min(img.shape[0], int(cy + m) + 1)
    fig, ax = plt.subplots(figsize=(4.2, 4.6), dpi=100, layout="constrained")
    ax.imshow(img[y0:y1, x0:x1], extent=(x0, x1, y1, y0), interpolation="nearest")
    t = np.linspace(0, 2 * np.pi, 361)
    ax.plot(cx + r * np.cos(t), cy + r * np.sin(t), color="#00e0ff", lw=1.0)
    ax.plot([cx], [cy], "+", color="#00e0ff")
    ax.set_title(f"circle fit to the outline: r = {r:.2f} px\nresidual {fit['rms']:.2f} px rms, "
                 f"{fit['max']:.2f} px max ({fit['points']} edge points)\n"
                 f"best-fit ellipse: axis ratio {fit['axis_ratio']:.3f}", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    _save_figure(fig, output)


def terrell_colours(module):
    """What the physics predicts for each object of the Terrell scene (``module``: the scene
    script), panel by panel (:data:`TERRELL_PANELS`): the Doppler factor of the light from its
    origin, ``D = D_obs·D_e`` (docs/physics.md: ``D_e = γ_e (1 − β_e·k)`` for the photon's
    direction ``k`` in the world, ``D_obs = γ (1 − β·d)`` for the camera's view direction ``d``),
    and the temperatures it is seen at (``T/D``).

    Returns
    -------
    dict
        ``{panel key: {object name: {"D", "D_e", "D_obs", "seen_K": {rest K: seen K}}}}``.
    """
    temps = {module.CUBE: (module.CUBE_HOT, module.CUBE_COOL),
             module.SPHERE: (module.SPHERE_T,), module.RECEDING: (module.SPHERE_T,)}
    seen = {module.CUBE: module.CUBE_SEEN, module.SPHERE: module.SPHERE_SEEN,
            module.RECEDING: module.RECEDING_SEEN}
    out = {}
    for key, _, frame in ((k, c, f) for k, c, f, _ in TERRELL_PANELS):
        _, _, cam_beta = next(p for p in module.PANELS if p[0] == frame)
        b_obs = (cam_beta, 0.0, 0.0)
        row = {}
        for name, where in seen.items():
            loc, beta = module.object_states(where)[frame]
            # where the camera (at the origin) sees the origin, in the world; the photon's way
            x = moving.seen_positions([loc], loc, beta, (0.0, 0.0, 0.0))[0]
            d_world = x / np.linalg.norm(x)
            d_e = float(moving.emitter_doppler(beta, [-d_world])[0])
            d_obs = float(optics.doppler_factor(optics.rest_to_obs(d_world, b_obs), b_obs))
            d = d_e * d_obs
            row[name] = {"D": round(d, 4), "D_e": round(d_e, 4), "D_obs": round(d_obs, 4),
                         "seen_K": {f"{t:.0f}": round(t / d) for t in temps[name]}}
        out[key] = row
    return out


def terrell(out_dir, *, quick=False, progress=None):
    """The Terrell panels (:data:`TERRELL_PANELS`, one frame each), the sheet, the abeam
    sphere's circle fits and the predicted colours (:func:`terrell_colours`)."""
    module, scene, blend, res, _ = _build("terrell", "terrell", out_dir, "terrell.blend", quick)
    panels = [(k, c, kw) for k, c, _, kw in TERRELL_PANELS]
    paths, seconds = render_panels(scene, panels, "terrell", out_dir, name="terrell",
                                   quick=quick, progress=progress, label="Terrell",
                                   frames=[f for _, _, f, _ in TERRELL_PANELS])
    # the abeam sphere is straight ahead, at the view's centre (the fit's default seed)
    fits = {key: _rounded(outline_circle(read_gray(path), **FIT))
            for (key, *_), path in zip(TERRELL_PANELS, paths)}
    sheet = out_dir / "terrell.png"
    c = fits["c"]
    contact_sheet(paths, [p[1] for p in TERRELL_PANELS], sheet,
                  "A checkered cube (12 000 / 5 000 K) and 10 000 K spheres fly past a camera "
                  "at rest; the light of their far parts left earlier, so the cube "
                  "looks turned, the abeam sphere stays a circle (to "
                  f"{c['rms']:.2f} px rms at β = 0.9); riding along, all look as at rest")
    return [*paths, str(sheet), str(blend)], {
        "resolution": res, **_render_info("terrell", quick), "seconds": seconds,
        "panels": [{"key": k, "caption": cap, "frame": f, **kw}
                   for k, cap, f, kw in TERRELL_PANELS],
        "abeam_sphere": module.SPHERE, "circle_fit": fits,
        "predicted": terrell_colours(module)}


def vr360(out_dir, *, quick=False, progress=None):
    """The tunnel seen in 360° (equirectangular) at β = 0.9: four panels and the sheet."""
    _, scene, blend, res, face = _build("vr360", "vr360", out_dir, "vr360.blend", quick,
                                        scene="tunnel")
    paths, seconds = render_panels(scene, VR_PANELS, "vr360", out_dir, name="vr360",
                                   quick=quick,
                                   progress=progress, label="360°")
    sheet = out_dir / "vr360_tunnel.png"
    contact_sheet(paths, [p[1] for p in VR_PANELS], sheet,
                  "360° from the middle of the tunnel, moving toward its end (centre) at β = 0.9")
    return [*paths, str(sheet), str(blend)], {"resolution": res, **_render_info("vr360", quick),
                                              "seconds": seconds}


def colour_shift(out_dir, *, quick=False, progress=None):
    """The colour-shift panel: RGB-coloured objects at :data:`COLOUR_SPEEDS` under both RGB
    models (:data:`COLOUR_PANELS`), and the sheet ``colour_shift.png`` (2 columns: the models)."""
    _, scene, blend, res, _ = _build("colour_shift", "colour_shift", out_dir,
                                     "colour_shift.blend", quick)
    paths, seconds = render_panels(scene, COLOUR_PANELS, "colour_shift", out_dir,
                                   name="colour_shift", quick=quick, progress=progress,
                                   label="colour shift")
    sheet = out_dir / "colour_shift.png"
    layout = grid_sheet(paths, colour_rows(), COLOUR_MODELS, sheet, COLOUR_TITLE)
    return [*paths, str(sheet), str(blend)], {
        "resolution": res, **_render_info("colour_shift", quick), "seconds": seconds,
        "layout": layout,
        "panels": [{"key": k, "caption": c, "velocity": list(kw["velocity"]),
                    "exposure": round(kw["exposure"], 4), "rgb_model": kw["rgb_model"]}
                   for k, c, kw in COLOUR_PANELS]}


def fly_frames(scene, quick):
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    if quick:
        frames = frames[::FLY_QUICK_STEP]
        if frames[-1] != scene.frame_end:
            frames.append(scene.frame_end)
    return frames


def ship_note(ahead, beta, ship_beta, tol=0.02):
    """What the fly-through's sheet says of its ship on a frame: behind the camera (``ahead``
    False: not in view), or ahead of it and seen red while it is faster than the camera, in its
    own colours at the camera's speed, blue once the camera is faster.  Along the tunnel the
    product D = D_obs·D_e of the ship's light is the Doppler factor of their relative speed
    (docs/physics.md, "Objects that move"), above 1 while the ship pulls away.

    Examples
    --------
    >>> ship_note(False, 0.0, 0.6)
    'the ship is behind you'
    >>> ship_note(True, 0.35, 0.6)
    'the ship pulls away: red'
    >>> ship_note(True, 0.59, 0.6), ship_note(True, 0.9, 0.6)
    ('the ship at your speed: its own colours', 'you gain on the ship (far ahead): blue')
    """
    if not ahead:
        return "the ship is behind you"
    if beta < ship_beta - tol:
        return "the ship pulls away: red"
    if beta <= ship_beta + tol:
        return "the ship at your speed: its own colours"
    return "you gain on the ship (far ahead): blue"


def _ship_ahead(scene, module, frames):
    """``{frame: whether the ship is ahead of the camera along the tunnel}`` (none without it)."""
    ship = scene.objects.get(module.SHIP)
    if ship is None:
        return {}
    out = {}
    for f in frames:
        scene.frame_set(f)
        out[f] = ship.matrix_world.translation.y > scene.camera.matrix_world.translation.y
    return out


def flythrough(out_dir, *, quick=False, progress=None):
    """Render the fly-through animation, then the GIF, the MP4 and a sheet of six frames."""
    module, scene, blend, res, face = _build("flythrough", "flythrough", out_dir,
                                             "flythrough.blend", quick)
    from ..blender import pipeline  # Blender glue: bpy, started by _build
    frames = fly_frames(scene, quick)
    folder = out_dir / "flythrough"
    folder.mkdir(exist_ok=True)
    for old in folder.glob("frame_*.png"):  # a previous run's frames (e.g. the other size)
        old.unlink()
    rows, paths = [], []
    with tempfile.TemporaryDirectory(prefix="starbow-fly-") as cache:
        settings = pipeline.FrameSettings(**frame_settings("flythrough", quick, cache))
        for f in frames:
            path = str(folder / f"frame_{f:04d}.png")
            r = pipeline.render_frame(scene, f, path, settings, progress=progress)
            speed = math.sqrt(sum(b * b for b in r.beta))
            rows.append({"frame": f, "beta": round(speed, 6), "gamma": round(r.gamma, 5),
                         "limited": r.limited, "seconds": round(r.timings["total"], 3)})
            paths.append(path)
            if progress:
                progress.step_done(f"fly-through frame {f}: β = {speed:.4f}, γ = {r.gamma:.3f} "
                                   f"→ {path} ({r.timings['total']:.1f} s)")
    fps = scene.render.fps / scene.render.fps_base
    step = frames[1] - frames[0] if len(frames) > 1 else 1
    written = [*paths]
    gif = out_dir / "flythrough.gif"
    write_gif(paths, gif, fps=fps / step)
    written.append(str(gif))
    mp4 = out_dir / "flythrough.mp4"
    try:
        write_mp4(paths, mp4, fps=fps / step)
        written.append(str(mp4))
    except (RuntimeError, StarbowError) as e:
        sys.stderr.write(f"starbow: note: no MP4 ({e}); the PNG frames and the GIF are there\n")
    pick = [rows[i] for i in np.linspace(0, len(rows) - 1, min(6, len(rows))).round().astype(int)]
    sheet = out_dir / "flythrough.png"
    ahead = _ship_ahead(scene, module, [p["frame"] for p in pick])
    notes = {p["frame"]: "; " + ship_note(ahead[p["frame"]], p["beta"], module.SHIP_BETA)
             for p in pick if p["frame"] in ahead}
    contact_sheet([paths[rows.index(p)] for p in pick],
                  [f"frame {p['frame']}: β = {p['beta']:.3f}, γ = {p['gamma']:.2f}"
                   f"{notes.get(p['frame'], '')}" for p in pick], sheet,
                  "Fly-through: the camera accelerates down the tunnel, β = 0 → 0.99 in 3 s; "
                  "a ship at β = 0.6 overtakes it and pulls away orange; then the camera gains "
                  "on it")
    written += [str(sheet), str(blend)]
    secs = [r["seconds"] for r in rows]
    if progress:
        progress.step_done(f"fly-through: {len(frames)} frames, {np.mean(secs):.2f} s per frame "
                           f"→ {gif}")
    return written, {"resolution": res, **_render_info("flythrough", quick), "frames": rows,
                     "seconds_per_frame_mean": round(float(np.mean(secs)), 3)}


def write_gif(paths, output, *, fps, width=320):
    """An animated GIF of the frames (Pillow, which matplotlib brings), ``width`` px wide."""
    from PIL import Image

    imgs = []
    for p in paths:
        im = Image.open(p).convert("RGB")
        if im.width > width:
            im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
        imgs.append(im.quantize(colors=255, method=Image.Quantize.MEDIANCUT))
    atomic_write(output, lambda tmp: imgs[0].save(
        tmp, save_all=True, append_images=imgs[1:], duration=round(1000 / fps), loop=0,
        optimize=False))


def write_mp4(paths, output, *, fps):
    """An H.264 MP4 of the frames through Blender's own FFmpeg (the sequencer, a scratch scene).

    Raises
    ------
    StarbowError
        Blender was built without FFmpeg, or wrote nothing.
    """
    import bpy  # lazily: the demo imports Blender only when it renders

    from ..blender.quiet import quiet_blender  # Blender glue: bpy

    if not bpy.app.build_options.codec_ffmpeg:
        raise StarbowError("this Blender has no FFmpeg")
    from PIL import Image

    with Image.open(paths[0]) as im:
        w, h = im.size
    folder = os.path.dirname(os.path.abspath(paths[0]))
    if any(os.path.dirname(os.path.abspath(p)) != folder for p in paths):
        raise StarbowError("the frames must share one folder")
    sc = bpy.data.scenes.new("Starbow Video")
    try:
        ed = sc.sequence_editor_create()
        strip = ed.strips.new_image("frames", paths[0], 1, 1)
        for p in paths[1:]:
            strip.elements.append(os.path.basename(p))
        sc.frame_start, sc.frame_end = 1, len(paths)
        num, base = (int(fps), 1.0) if float(fps).is_integer() else (round(fps * 1000), 1000.0)
        sc.render.fps, sc.render.fps_base = num, base
        r = sc.render
        r.resolution_x, r.resolution_y, r.resolution_percentage = w - w % 2, h - h % 2, 100
        r.use_sequencer, r.use_compositing = True, False
        sc.view_settings.view_transform = "Standard"  # the frames are display images already
        ims = r.image_settings
        ims.media_type = "VIDEO"
        ims.file_format = "FFMPEG"
        r.ffmpeg.format = "MPEG4"
        r.ffmpeg.codec = "H264"
        r.ffmpeg.constant_rate_factor = "HIGH"

        def render(path):  # Blender names the video itself: render it into a scratch folder
            with tempfile.TemporaryDirectory(prefix="starbow-video-",
                                             dir=os.path.dirname(os.path.abspath(output))) as tmp:
                r.filepath = os.path.join(tmp, "video_")
                with quiet_blender():
                    bpy.ops.render.render(animation=True, scene=sc.name)
                made = [f for f in os.listdir(tmp) if f.endswith(".mp4")]
                if not made:
                    raise StarbowError("Blender wrote no video")
                os.replace(os.path.join(tmp, made[0]), path)

        atomic_write(output, render)
    finally:
        bpy.data.scenes.remove(sc)


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------

def _save_figure(fig, output):
    import matplotlib.pyplot as plt

    try:
        atomic_write(output, fig.savefig)
    finally:
        plt.close(fig)


def contact_sheet(paths, captions, output, title, *, cols=2):
    """Lay out images in a ``cols``-column grid, row by row, with captions (matplotlib),
    written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    imgs = [mpimg.imread(p) for p in paths]
    h, w = imgs[0].shape[:2]
    rows = math.ceil(len(imgs) / cols)
    title = textwrap.fill(title, width=max(30, int(cols * w / 8)))  # ~8 px per character
    lines = title.count("\n") + 1
    fig, axes = plt.subplots(rows, cols,
                             figsize=(cols * w / 100, rows * h / 100 + 0.4 + 0.2 * lines),
                             dpi=100, squeeze=False, layout="constrained")
    for ax in axes.flat:
        ax.axis("off")
    for ax, img, cap in zip(axes.flat, imgs, captions):
        ax.imshow(img)
        ax.set_title(cap, fontsize=10)
    fig.suptitle(title, fontsize=11)
    _save_figure(fig, output)


def grid_sheet(paths, row_labels, col_labels, output, title):
    """Lay out images in a grid, row by row, labelled by row (left) and column (top)
    (matplotlib), written atomically.

    Returns
    -------
    dict
        The layout: ``rows`` and ``columns`` (the labels) and ``cells``, each row's file names.

    Raises
    ------
    StarbowError
        The number of images is not rows × columns.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    rows, cols = len(row_labels), len(col_labels)
    if len(paths) != rows * cols:
        raise StarbowError(f"a {rows} × {cols} sheet needs {rows * cols} images, "
                           f"got {len(paths)}")
    imgs = [mpimg.imread(p) for p in paths]
    h, w = imgs[0].shape[:2]
    label_in = 1.5  # inches for the row labels
    title = textwrap.fill(title, width=max(30, int((cols * w / 100 + label_in) * 12)))
    lines = title.count("\n") + 1
    fig, axes = plt.subplots(rows, cols, squeeze=False, dpi=100, layout="constrained",
                             figsize=(cols * w / 100 + label_in,
                                      rows * (h / 100 + 0.06) + 0.35 + 0.2 * lines))
    for i, ax in enumerate(axes.flat):
        ax.imshow(imgs[i])
        ax.set_xticks([])
        ax.set_yticks([])
        for spine in ax.spines.values():
            spine.set_visible(False)
    for ax, label in zip(axes[0], col_labels):
        ax.set_title(label, fontsize=10)
    for ax, label in zip(axes[:, 0], row_labels):
        ax.set_ylabel(label, fontsize=9, rotation=0, ha="right", va="center")
    fig.suptitle(title, fontsize=10)
    _save_figure(fig, output)
    names = [os.path.basename(p) for p in paths]
    return {"rows": list(row_labels), "columns": list(col_labels),
            "cells": [names[r * cols:(r + 1) * cols] for r in range(rows)]}


# --------------------------------------------------------------------------------------------
# The job
# --------------------------------------------------------------------------------------------

def main(out_dir="out", *, quick=False):
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    n_fly = len(range(1, 74)[::FLY_QUICK_STEP]) if quick else 73
    prog = ProgressLine(len(FIG3_PANELS) + len(PT_PANELS) + len(TERRELL_PANELS)
                        + len(VR_PANELS) + len(COLOUR_PANELS) + n_fly + 1)
    written, report = [], {"quick": quick}
    for name, job in (("fig3", _fig3), ("penrose_terrell", penrose_terrell),
                      ("terrell", terrell), ("vr360", vr360), ("colour_shift", colour_shift),
                      ("flythrough", flythrough)):
        t = time.perf_counter()
        paths, info = job(out, quick=quick, progress=prog)
        info["seconds_total"] = round(time.perf_counter() - t, 1)
        written += paths
        report[name] = info
    report["seconds_total"] = round(time.perf_counter() - t0, 1)
    meas = out / "measurements.json"

    def dump(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=1, ensure_ascii=False)

    atomic_write(meas, dump)
    written.append(str(meas))
    fit = report["penrose_terrell"]["circle_fit"]["b"]["subpixel"]
    sys.stderr.write(
        f"starbow: demo done in {report['seconds_total']:.0f} s "
        f"(Fig. 3 {report['fig3']['seconds_total']:.0f} s, Penrose–Terrell "
        f"{report['penrose_terrell']['seconds_total']:.0f} s, Terrell "
        f"{report['terrell']['seconds_total']:.0f} s, 360° "
        f"{report['vr360']['seconds_total']:.0f} s, colour shift "
        f"{report['colour_shift']['seconds_total']:.0f} s, fly-through "
        f"{report['flythrough']['seconds_total']:.0f} s); the centre sphere's outline is a "
        f"circle of r = {fit['radius']:.1f} px to {fit['rms']:.2f} px rms, {fit['max']:.2f} px "
        f"max; wrote\n")
    fly_dir = out / "flythrough"
    frames = [p for p in written if Path(p).parent == fly_dir]
    for p in written:
        if p in frames:
            if p == frames[0]:
                sys.stderr.write(f"  {fly_dir}/frame_####.png ({len(frames)} frames)\n")
            continue
        sys.stderr.write(f"  {p}\n")
    return 0
