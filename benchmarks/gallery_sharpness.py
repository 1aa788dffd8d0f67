"""Sharpness of the gallery images where D > 1: the old full capture against the demo's method.

Where the Doppler factor D = γ(1 − β·d) exceeds 1 the aberration magnifies the rest-frame sky
by D (dΩ_obs = D² dΩ_rest), so a full capture at a fixed face size is resampled coarser than
the output there and blurs; the direct method (and the adaptive capture) render those pixels
at the output's own density.  This script renders panel (b) (aberration only) of the
Penrose–Terrell and 360° gallery images exactly as ``starbow demo`` builds them, with

* ``full``: the old demo (``--capture full`` at the demo's face size),
* ``adaptive``: ``--capture adaptive`` (Cycles),
* ``demo``: what ``starbow demo`` now renders (``addon/app/demo.py``'s ``RENDER``),
* ``reference``: the direct method at 4 × the samples (converged anti-aliasing),

and measures, on the image's display luminance L (Rec. 709 weights of the PNG the gallery
shows) over the pixels where D > 1 (and, as a control, D < 1):

* ``grad``: the gradient energy, mean |∇L|² (forward differences, both pixels in the region);
* ``hf``: the high-frequency energy, mean (L − G_σ L)² with a Gaussian of σ = 1 px;

each also as a ratio to the reference's (1: as sharp as the converged exact image; blur
lowers it, sampling noise raises it), and, insensitive to noise,

* ``detail``: the share of the reference's high frequencies the image keeps,
  Σ H(L)·H(L_ref) / Σ H(L_ref)² with H = 1 − G_σ over the region (1: all of them; noise, which
  is uncorrelated with them, averages out; blur lowers it).  Usage (``--quick``: the demo's ``--quick`` sizes, ≈ 10 s)::

    .venv/bin/python benchmarks/gallery_sharpness.py [--quick] [--json out.json]

The numbers are in docs/gallery.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, os.pardir))
sys.path.insert(0, os.path.join(ROOT, "sample_scenes"))

from starbow.addon.app import demo  # noqa: E402

#: Rec. 709 luma weights of the display values.
LUMA = np.array([0.2126, 0.7152, 0.0722])

#: image -> (scene script, its build keywords, demo's panel list).
IMAGES = {
    "penrose_terrell": ("penrose_terrell", {}, demo.PT_PANELS),
    "vr360": ("vr360", {"scene": "tunnel"}, demo.VR_PANELS),
}


def display_luminance(png):
    """Rec. 709 luma of a PNG's display values (what the gallery shows)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(str(png))
    return img[..., :3] @ LUMA


def sharpness(lum, mask):
    """``(grad, hf)`` of luminance image ``lum`` over the pixels where ``mask`` holds.

    ``grad``: mean |∇L|² by forward differences, over pixel pairs inside ``mask``; ``hf``: mean
    (L − G_σ L)² over ``mask``, G_σ a Gaussian of σ = 1 px (scipy).
    """
    from scipy.ndimage import gaussian_filter

    gx = np.diff(lum, axis=1)[mask[:, 1:] & mask[:, :-1]]
    gy = np.diff(lum, axis=0)[mask[1:, :] & mask[:-1, :]]
    grad = float((np.sum(gx ** 2) + np.sum(gy ** 2)) / max(1, gx.size + gy.size) * 2)
    hf = float(np.mean((lum - gaussian_filter(lum, 1.0, mode="nearest"))[mask] ** 2))
    return grad, hf


def detail_kept(lum, ref, mask):
    """Σ H(L)·H(L_ref) / Σ H(L_ref)² over ``mask``, H = 1 − G_σ (σ = 1 px): how much of the
    reference's high-frequency detail ``lum`` keeps."""
    from scipy.ndimage import gaussian_filter

    h = (lum - gaussian_filter(lum, 1.0, mode="nearest"))[mask]
    h_ref = (ref - gaussian_filter(ref, 1.0, mode="nearest"))[mask]
    return float(np.sum(h * h_ref) / np.sum(h_ref * h_ref))


def doppler_map(scene):
    """D per output pixel (top row first) of the scene's camera at its own velocity."""
    from starbow.addon.blender import camera_bridge, frame
    from starbow.addon.core import optics
    from starbow.addon.core.settings import FrameSettings

    cam = camera_bridge.camera_object(scene)
    beta = frame.resolve_velocity(scene, cam, FrameSettings(), scene.frame_current).beta
    dirs = camera_bridge.camera_model(scene, cam).world_directions()
    return optics.doppler_factor(dirs, beta)


def variants(name, quick):
    """name -> FrameSettings keywords of the variants compared (module docstring)."""
    _, _, samples = demo.image_size(name, quick)
    return {
        "full": demo.frame_settings(name, quick, render=dict(method="cubemap", capture="full")),
        "adaptive": demo.frame_settings(name, quick,
                                        render=dict(method="cubemap", capture="adaptive")),
        "demo": demo.frame_settings(name, quick),
        "reference": demo.frame_settings(name, quick, render=dict(method="direct"),
                                         samples=4 * samples),
    }


def measure(names=tuple(IMAGES), *, quick=False, resolution=None, out_dir=None, log=print):
    """Render and measure every variant of each image in ``names``; returns a JSON-able dict.

    ``resolution`` (W, H) overrides the demo's size (the full capture's face is scaled with
    it, keeping the demo's face-to-width ratio), for the tests' small renders.
    """
    from starbow.addon.app.session import start_bpy

    start_bpy()
    from starbow.addon.blender import pipeline

    out = {"quick": quick, "images": {}}
    tmp = tempfile.TemporaryDirectory(prefix="starbow-sharp-") if out_dir is None else None
    folder = out_dir or tmp.name
    try:
        for name in names:
            script, build_kw, panels = IMAGES[name]
            res, face, samples = demo.image_size(name, quick)
            if resolution is not None:
                face = max(16, round(face * resolution[0] / res[0]))
                res = tuple(resolution)
            scene = demo.load_scene_module(script).build(None, resolution=res,
                                                         samples=samples, **build_kw)
            panel = dict(panels[1][2])  # (b) aberration only
            d = doppler_map(scene)
            regions = {"D>1": d > 1.0, "D<1": d < 1.0}
            rows = {}
            for variant, kw in variants(name, quick).items():
                kw = {**kw, **panel}
                if kw.get("face_size"):
                    kw["face_size"] = face
                if "cache_dir" in kw:
                    kw["cache_dir"] = os.path.join(folder, "cache")
                png = os.path.join(folder, f"{name}_{variant}.png")
                r = pipeline.render_frame(scene, scene.frame_current, png,
                                          pipeline.FrameSettings(**kw))
                row = {"settings": {k: v for k, v in kw.items() if k != "cache_dir"},
                       "seconds": round(r.timings["total"], 2), "png": png}
                rows[variant] = row
            ref_lum = display_luminance(rows["reference"]["png"])
            for row in rows.values():
                lum = display_luminance(row["png"])
                for region, mask in regions.items():
                    g, h = sharpness(lum, mask)
                    row[region] = {"grad": g, "hf": h,
                                   "detail": detail_kept(lum, ref_lum, mask)}
            ref = rows["reference"]
            for row in rows.values():
                for region in regions:
                    m = row[region]
                    m["grad_ratio"] = m["grad"] / ref[region]["grad"]
                    m["hf_ratio"] = m["hf"] / ref[region]["hf"]
            out["images"][name] = {
                "resolution": list(res), "face_size": face,
                "d_range": [float(d.min()), float(d.max())],
                "share_d_above_1": float(regions["D>1"].mean()), "variants": rows}
            log(f"{name} {res[0]}×{res[1]} (full: face {face}), D {d.min():.2f} … "
                f"{d.max():.2f}, D > 1 on {100 * regions['D>1'].mean():.0f} % of the pixels")
            log(f"  {'variant':<10} {'s':>6}  {'D>1: grad':>10} {'ratio':>6} {'hf':>10} "
                f"{'ratio':>6} {'detail':>6}  {'D<1: grad':>9} {'hf':>6} {'detail':>6}")
            for variant, row in rows.items():
                a, b = row["D>1"], row["D<1"]
                log(f"  {variant:<10} {row['seconds']:>6.2f}  {a['grad']:>10.3e} "
                    f"{a['grad_ratio']:>6.2f} {a['hf']:>10.3e} {a['hf_ratio']:>6.2f} "
                    f"{a['detail']:>6.2f}  {b['grad_ratio']:>9.2f} {b['hf_ratio']:>6.2f} "
                    f"{b['detail']:>6.2f}")
            log("  (ratio: to the reference's; detail: share of the reference's "
                "high frequencies kept; D<1 columns: ratios and detail)")
    finally:
        if tmp is not None:
            for row in (r for i in out["images"].values() for r in i["variants"].values()):
                row.pop("png", None)
            tmp.cleanup()
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the demo's --quick sizes")
    p.add_argument("--images", nargs="+", choices=tuple(IMAGES), default=tuple(IMAGES))
    p.add_argument("--resolution", nargs=2, type=int, metavar=("W", "H"),
                   help="override the demo's size (small renders for the tests)")
    p.add_argument("--json", help="write the measurements here")
    a = p.parse_args(argv)
    res = measure(a.images, quick=a.quick,
                  resolution=tuple(a.resolution) if a.resolution else None)
    if a.json:
        with open(a.json, "w", encoding="utf-8") as f:
            json.dump(res, f, indent=1, ensure_ascii=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
