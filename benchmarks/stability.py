# SPDX-License-Identifier: GPL-3.0-or-later
"""Stability study: where each method breaks as |β| → 0 and |β| → 1, at poles and seams.

β ∈ :data:`BETAS` × views :data:`VIEWS` × methods.  Views (camera 64 × 36 px, 36 mm lens):

* ``forward`` / ``backward`` / ``sideways``: β along, against, perpendicular to the view;
* ``pole``: the camera looks at the equirect map's +Z pole, β along the view;
* ``seam``: the camera looks across a cube edge (+X/+Y, slightly up), β along the view.

Part 1, numpy (every β × view), no Blender:

* ``exact``: the direct method's rays: ``d_rest`` unit and finite, D finite and > 0, D inside
  the LUT's range (else the LUT lookup clamps it);
* ``texture-cube`` / ``texture-equirect``: the numpy lens (:func:`remap.relativistic_image`,
  geometry only) on an analytic map ``f(d)`` either stitched from six cube faces
  (:func:`sphere.stitch_cube_to_equirect`, 64 px faces, margin 1) or sampled straight into an
  equirect map (256 × 128); the error against ``f(d_rest)`` exactly, and the largest jump between
  neighbouring pixels *beyond* the analytic image's own jump there (seams, poles);
* ``lut-float32`` / ``lut-float16``: the LUT's R(D) for the temperatures in :data:`TEMPS` over the
  frame's D: range, non-finite, float16 overflow (> 65504) / underflow to 0 / subnormal, and the
  relative error of that path against ``planck_rgb(T/D)/planck_rgb(T)`` exactly.

Part 2, Blender (a subset: β ∈ :data:`BLENDER_BETAS` × views forward / pole / seam × methods
cubemap (face 64) and direct (4 spp)): a uniform 5 900 K blackbody World, so the exact frame is
``c0 ⊙ planck_rgb(T/D)/planck_rgb(T)``; finite, black / NaN pixels, max and p99 relative error,
the largest seam/pole jump of ln Y beyond the exact one.

Run: ``.venv/bin/python benchmarks/stability.py [--json docs/stability.json] [--no-blender]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time

import numpy as np

from starbow.addon.core import colorspaces, optics, remap, sphere
from starbow.addon.core import lut as lut_mod
from starbow.addon.core.camera import CameraModel

BETAS = (0.0, 1e-9, 1e-6, 0.3, 0.6, 0.9, 0.99, 0.999, 0.9999)
BLENDER_BETAS = (0.0, 1e-9, 0.9, 0.9999, 0.99999)
TEMPS = (1000.0, 3500.0, 5900.0, 10000.0, 40000.0)
SPACE = "Linear Rec.709"
LUMA = colorspaces.luminance_weights(SPACE)
F16_MAX = float(np.finfo(np.float16).max)
F16_TINY = float(np.finfo(np.float16).tiny)  # smallest normal


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def look_rotation(forward, up_hint=(0.0, 0.0, 1.0)):
    """Camera rotation (columns right, up, -forward) looking along ``forward``."""
    f = _unit(forward)
    u = np.asarray(up_hint, float)
    if abs(f @ _unit(u)) > 0.99:
        u = np.array([0.0, 1.0, 0.0])
    r = _unit(np.cross(f, u))
    u = np.cross(r, f)
    return np.stack([r, u, -f], axis=1)


#: name -> (view direction, velocity direction)
VIEWS = {
    "forward": ((0, 1, 0), (0, 1, 0)),
    "backward": ((0, 1, 0), (0, -1, 0)),
    "sideways": ((0, 1, 0), (1, 0, 0)),
    "pole": ((0, 0, 1), (0, 0, 1)),
    "seam": ((1, 1, 0.25), (1, 1, 0.25)),
}


def camera_for(view, width=64, height=36):
    fwd, _ = VIEWS[view]
    return CameraModel(width=width, height=height, lens=36.0, rotation=look_rotation(fwd))


def velocity_for(view, beta):
    return _unit(VIEWS[view][1]) * beta


def analytic(d):
    d = np.asarray(d, float)
    return 1.0 + 0.5 * d[..., 0] + 0.25 * d[..., 1] + 0.4 * d[..., 2] ** 2


def _maps(face=64, margin=1):
    faces = {f.name: np.repeat(analytic(sphere.face_directions(f, face, margin))[..., None], 3,
                               axis=-1) for f in sphere.CUBE_FACES}
    cube = sphere.stitch_cube_to_equirect(faces, face, margin)
    eq = np.repeat(analytic(sphere.equirect_directions(4 * face, 2 * face))[..., None], 3, -1)
    return {"texture-cube": cube, "texture-equirect": eq}


def excess_jump(img, ref):
    """Largest neighbour difference of ``img`` beyond ``ref``'s own, relative to ref's mean."""
    out = 0.0
    for ax in (0, 1):
        di = np.abs(np.diff(img, axis=ax))
        dr = np.abs(np.diff(ref, axis=ax))
        out = max(out, float(np.max(di - dr)))
    return out / float(np.mean(np.abs(ref)))


def numpy_study():
    rows = []
    maps = _maps()
    lut = lut_mod.build_lut(TEMPS, working_space=SPACE)
    for view in VIEWS:
        cam = camera_for(view)
        d_obs = cam.world_directions()
        for beta in BETAS:
            b = velocity_for(view, beta)
            rec = dict(view=view, beta=beta)
            with np.errstate(all="ignore"):
                d_rest = optics.obs_to_rest(d_obs, b)
                dop = optics.doppler_factor(d_obs, b)
            # exact rays (the direct method's camera)
            norm_err = float(np.max(np.abs(np.linalg.norm(d_rest, axis=-1) - 1.0)))
            exact = dict(finite=bool(np.isfinite(d_rest).all() and np.isfinite(dop).all()),
                         unit_error=norm_err, d_min=float(dop.min()), d_max=float(dop.max()),
                         d_in_lut_range=bool(dop.min() >= lut.d_min and dop.max() <= lut.d_max),
                         d_minus_1_max=float(np.max(np.abs(dop - 1.0))))
            rec["exact"] = exact
            ref = analytic(d_rest)
            for name, m in maps.items():
                with np.errstate(all="ignore"):
                    img = remap.relativistic_image([m], cam, b, effects="geometry")[..., 0]
                rel = np.abs(img - ref) / np.abs(ref)
                rec[name] = dict(finite=bool(np.isfinite(img).all()),
                                 black_pixels=int(np.sum(img <= 0)),
                                 nan_pixels=int(np.sum(np.isnan(img))),
                                 rel_max=float(np.nanmax(rel)), rel_p99=float(np.nanpercentile(rel, 99)),
                                 excess_jump=excess_jump(img, ref))
            # LUT, float32 and float16 image paths
            for dtype, tag in ((np.float32, "lut-float32"), (np.float16, "lut-float16")):
                per_t = {}
                for j, t in enumerate(TEMPS):
                    with np.errstate(all="ignore"):
                        r64 = lut.lookup(dop, j)
                        stored = lut.ratio[j].astype(dtype)
                        exact_r = (colorspaces.planck_rgb(t / dop, SPACE)
                                   / colorspaces.planck_rgb(t, SPACE))
                        # the path: table stored in dtype, interpolated (in float32) in ln D
                        i0, f, _ = lut._position(dop)
                        s32 = stored.astype(np.float32)
                        path = s32[i0] * (1 - f[..., None]) + s32[i0 + 1] * f[..., None]
                    unflagged = ~lut.flagged[j]
                    # Error relative to the channel, floored at 5 % of the luminance ratio
                    # rho = Y(D)/Y(1) (a channel crossing zero has no relative error of its own).
                    rho = ((colorspaces.planck_rgb(t / dop, SPACE) @ LUMA)
                           / (colorspaces.planck_rgb(t, SPACE) @ LUMA))[..., None]
                    ok = np.isfinite(exact_r) & (rho > 0) & unflagged[None, None, :]
                    den = np.where(ok, np.maximum(np.maximum(np.abs(exact_r), 0.05 * rho), 1e-30), 1.0)
                    relerr = np.abs(path - exact_r) / den
                    relerr64 = np.abs(r64 - exact_r) / den
                    tab = lut.ratio[j][:, unflagged]
                    per_t[f"{int(t)}K"] = dict(
                        frame_ratio_min=float(np.min(r64)), frame_ratio_max=float(np.max(r64)),
                        nonfinite=int(np.sum(~np.isfinite(path))),
                        overflow=int(np.sum(np.abs(r64) > F16_MAX)) if dtype is np.float16 else 0,
                        underflow_to_zero=int(np.sum((r64 != 0) & (path == 0))),
                        subnormal=int(np.sum((np.abs(r64) < F16_TINY) & (r64 != 0)))
                        if dtype is np.float16 else 0,
                        rel_err_p99=float(np.percentile(relerr[ok], 99)) if ok.any() else None,
                        interp_rel_err_max=(float(np.nanmax(np.where(ok, relerr64, 0)))
                                            if ok.any() else None),
                        rel_err_max=(float(np.max(relerr[ok][np.isfinite(relerr[ok])]))
                                     if ok.any() and np.isfinite(relerr[ok]).any() else None),
                        table_max=float(tab.max()) if tab.size else None,
                        table_min_positive=float(tab[tab > 0].min()) if (tab > 0).any() else None)
                rec[tag] = per_t
            rows.append(rec)
    whole = {}
    for dtype, tag in ((np.float32, "float32"), (np.float16, "float16")):
        with np.errstate(all="ignore"):
            st = lut.ratio.astype(dtype)
        whole[tag] = dict(nonfinite=int(np.sum(~np.isfinite(st))),
                          zero_from_nonzero=int(np.sum((st == 0) & (lut.ratio != 0))))
    info = dict(lut_d_min=lut.d_min, lut_d_max=lut.d_max, lut_size=lut.size,
                ratio_max=float(lut.ratio.max()), ratio_min=float(lut.ratio.min()),
                cross_absmax=float(np.abs(lut.cross).max()), table_storage=whole)
    # Above the LUT's β_max: the lookup clamps silently (documented); how wrong is it?
    over = []
    for beta in (0.99995, 0.99999, 1 - 1e-7, optics.BETA_MAX):
        b = np.array([0.0, beta, 0.0])
        d = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
        dop = optics.doppler_factor(d, b)
        r = lut.lookup(dop, 2)
        ex = colorspaces.planck_rgb(5900.0 / dop, SPACE) / colorspaces.planck_rgb(5900.0, SPACE)
        over.append(dict(beta=beta, d=dop.tolist(), lut_ratio_g=r[:, 1].tolist(),
                         exact_ratio_g=ex[:, 1].tolist(),
                         clamped=bool(dop.min() < lut.d_min or dop.max() > lut.d_max)))
    info["above_beta_max"] = over
    return rows, info


# --------------------------------------------------------------------------------------------
# Blender subset
# --------------------------------------------------------------------------------------------

def blender_study(workdir, width=64, height=36):
    import importlib.util

    import bpy
    import mathutils

    from starbow.addon.blender import cache as cache_mod
    from starbow.addon.blender import pipeline
    from starbow.addon.core.errors import StarbowError
    from starbow.addon.core.exr import read_exr

    here = os.path.dirname(os.path.abspath(__file__))
    spec = importlib.util.spec_from_file_location(
        "starbow_stab_sky", os.path.join(here, os.pardir, "tests", "helpers", "blackbody_sky.py"))
    sky = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sky)
    rows = []
    # How is the LUT stored when packed into the .blend (a final render needs no Python)?
    from starbow.node_groups import images as images_mod
    from starbow.addon.core.exr import read_exr_header

    bpy.ops.wm.read_factory_settings(use_empty=True)
    packed = {}
    try:
        img = images_mod.new_lut_image(lut_mod.build_lut(TEMPS, working_space=SPACE),
                                       "Stability LUT", pack=True)
        pf = img.packed_file
        fn = os.path.join(workdir, "packed_lut.exr")
        with open(fn, "wb") as f:
            f.write(bytes(pf.data))
        hdr = read_exr_header(fn)
        packed = dict(size=pf.size, header=str(hdr)[:600])
        try:
            ch, _ = read_exr(fn, keep_dtype=True)
            dtypes = {k: str(v.dtype) for k, v in ch.items()}
            vals = np.stack([ch["R"], ch["G"], ch["B"]], -1).astype(np.float64)
            packed.update(dtypes=dtypes, nonfinite=int((~np.isfinite(vals)).sum()),
                          max=float(np.nanmax(vals[np.isfinite(vals)])))
        except (KeyError, ValueError) as e:
            packed["read_error"] = str(e)
    except Exception as e:  # report, do not stop the study
        packed = dict(error=f"{type(e).__name__}: {e}")
    rows.append(dict(view="-", method="packed LUT image", beta=float("nan"), status="info",
                     packed=packed))
    for view in ("forward", "pole", "seam"):
        sky.build((width, height), samples=2)
        for ob in list(bpy.data.objects):
            if ob.type == "MESH":
                bpy.data.objects.remove(ob)
        scene = bpy.context.scene
        cam = scene.camera
        cam.data.lens = 36.0
        rot = look_rotation(VIEWS[view][0])
        cam.matrix_world = mathutils.Matrix(rot.tolist()).to_4x4()
        path = os.path.join(workdir, f"sky_{view}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path, compress=False)
        bpy.ops.wm.open_mainfile(filepath=path)
        cache_mod.mark_file_backed(path)
        scene = bpy.context.scene
        c0 = None
        for method in ("cubemap", "direct"):
            for beta in BLENDER_BETAS:
                b = velocity_for(view, beta)
                out = os.path.join(workdir, f"{view}_{method}_{beta}.exr")
                st = pipeline.FrameSettings(velocity=tuple(b.tolist()), method=method,
                                            engine="cycles", face_size=64,
                                            samples=4, effects="all", exposure=0.0,
                                            cache_dir=os.path.join(workdir, "cache"),
                                            overlay=False)
                rec = dict(view=view, method=method, beta=beta)
                t0 = time.perf_counter()
                try:
                    res = pipeline.render_frame(scene, scene.frame_start, out, st)
                except StarbowError as e:
                    rec.update(status="error", error=str(e))
                    rows.append(rec)
                    continue
                rec["time"] = time.perf_counter() - t0
                rec["warnings"] = list(res.warnings)
                ch, _ = read_exr(out)
                img = np.stack([ch["R"], ch["G"], ch["B"]], -1).astype(np.float64)
                ctx = pipeline.frame_context(scene, scene.frame_start, st)
                dop = optics.doppler_factor(ctx.camera.world_directions(), b)
                if c0 is None:  # the uniform sky's rest colour (β = 0 frame of this view)
                    c0 = np.median(img.reshape(-1, 3), axis=0)
                ratio = (colorspaces.planck_rgb(sky.SKY_T / dop, SPACE)
                         / colorspaces.planck_rgb(sky.SKY_T, SPACE))
                ref = c0 * ratio
                y, yr = img @ LUMA, ref @ LUMA
                rel = np.linalg.norm(img - ref, axis=-1) / np.linalg.norm(ref, axis=-1)
                with np.errstate(all="ignore"):
                    ly, lyr = np.log(np.maximum(y, 1e-300)), np.log(yr)
                jump = 0.0
                for ax in (0, 1):
                    jump = max(jump, float(np.max(np.abs(np.diff(ly, axis=ax))
                                                  - np.abs(np.diff(lyr, axis=ax)))))
                rec.update(status="ok", finite=bool(np.isfinite(img).all()),
                           nan_pixels=int(np.isnan(img).any(axis=-1).sum()),
                           black_pixels=int((y <= 0).sum()),
                           rel_max=float(np.nanmax(rel)), rel_p99=float(np.nanpercentile(rel, 99)),
                           excess_jump_lnY=jump, d_min=float(dop.min()), d_max=float(dop.max()),
                           y_min=float(np.nanmin(y)), y_max=float(np.nanmax(y)))
                rows.append(rec)
                os.remove(out)
    return rows


def summary(rows, info, brows):
    lines = []
    lines.append("numpy study (max over views unless stated)")
    lines.append("| β | exact finite | D range (all views) | D in LUT range | cube rel max | "
                 "cube excess jump | equirect rel max | equirect excess jump | f16 overflow | "
                 "f16 underflow→0 | f32 rel err max (5900K) |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for beta in BETAS:
        rs = [r for r in rows if r["beta"] == beta]
        dmin = min(r["exact"]["d_min"] for r in rs)
        dmax = max(r["exact"]["d_max"] for r in rs)
        f16o = sum(v["overflow"] for r in rs for v in r["lut-float16"].values())
        f16u = sum(v["underflow_to_zero"] for r in rs for v in r["lut-float16"].values())
        e32 = max((r["lut-float32"]["5900K"]["rel_err_max"] or 0) for r in rs)
        lines.append(
            f"| {beta:g} | {all(r['exact']['finite'] for r in rs)} | {dmin:.4g} … {dmax:.4g} | "
            f"{all(r['exact']['d_in_lut_range'] for r in rs)} | "
            f"{max(r['texture-cube']['rel_max'] for r in rs):.2e} | "
            f"{max(r['texture-cube']['excess_jump'] for r in rs):.2e} | "
            f"{max(r['texture-equirect']['rel_max'] for r in rs):.2e} | "
            f"{max(r['texture-equirect']['excess_jump'] for r in rs):.2e} | {f16o} | {f16u} | "
            f"{e32:.2e} |")
    if brows:
        lines.append("")
        lines.append("Blender subset (uniform 5900 K sky, 64×36)")
        lines.append("| view | method | β | status | finite | NaN px | black px | rel p99 | rel max |"
                     " excess jump ln Y | warnings |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in brows:
            if r["status"] == "info":
                lines.append(f"| packed LUT | {r['packed']} |||||||||")
                continue
            if r["status"] != "ok":
                lines.append(f"| {r['view']} | {r['method']} | {r['beta']:g} | {r['status']}: "
                             f"{r['error'][:80]} |||||||")
                continue
            lines.append(f"| {r['view']} | {r['method']} | {r['beta']:g} | ok | {r['finite']} | "
                         f"{r['nan_pixels']} | {r['black_pixels']} | {r['rel_p99']:.2e} | "
                         f"{r['rel_max']:.2e} | {r['excess_jump_lnY']:.3f} | "
                         f"{'; '.join(r['warnings'])[:60]} |")
    return "\n".join(lines)


def _clean(o):
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else str(float(o))
    if isinstance(o, (np.integer, np.bool_)):
        return o.item()
    return o


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=None)
    p.add_argument("--no-blender", dest="blender", action="store_false")
    a = p.parse_args(sys.argv[1:] if argv is None else argv)
    t0 = time.perf_counter()
    rows, info = numpy_study()
    brows = []
    if a.blender:
        with tempfile.TemporaryDirectory(prefix="starbow_stability_") as d:
            brows = blender_study(d)
    data = _clean(dict(schema="starbow-stability/1", betas=list(BETAS), views=VIEWS,
                       numpy=rows, lut=info, blender=brows, wall_time=time.perf_counter() - t0))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(data, f, indent=1)
    print(summary(rows, info, brows))
    print(json.dumps(_clean(info), indent=1)[:3000])
    return data


if __name__ == "__main__":
    main()
