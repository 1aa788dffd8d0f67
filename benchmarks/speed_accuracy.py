# SPDX-License-Identifier: GPL-3.0-or-later
"""Speed against accuracy of every rendering method, measured against an exact reference.

Scenes
------
* ``fine``: synthetic, "fine detail everywhere": the camera at the centre of an emissive
  5 900 K sky sphere whose strength is a 3-D checker of ~0.9° cells times a noise texture
  (≈ 2.5 output pixels per cell at the full run's 320 × 180), plus six small 10 000 K
  icospheres (forward, backward, sideways, up, and two across cube-face seams).
* ``tunnel`` and ``penrose_terrell``: the sample scenes (``sample_scenes/``), re-built at the
  benchmark's resolution (full run only).

Reference
---------
The direct method (the aberrating OSL camera, Cycles) at ``--ref-samples`` samples per pixel gives
the per-basis radiance ``c_j`` along each pixel's exact rest-frame ray
(:func:`starbow.addon.blender.direct.render_passes`, i.e. ``effects='geometry'`` per basis).  The
spectral step is then done in numpy by exact integration, not through any LUT:

    ref = Σ_j c_j ⊙ planck_rgb(T_j / D) / planck_rgb(T_j),   D = optics.doppler_factor(d_obs, β)

with ``planck_rgb`` integrated at 1 nm against the CIE 1931 CMFs (``core.spectra``) and ``d_obs``
from the scene camera's :class:`CameraModel`.  Every variant renders an EXR with
``effects='all'``, exposure 0, and is compared with it:

* linear: per-pixel relative error ``|v - r| / max(|r|, 1e-3 · mean|r|)`` (RGB Euclidean
  norms): median, mean and 99th percentile;
* display-referred: both images times the one factor that puts the *reference's* 99th-percentile
  luminance at 1.0, clipped to [0, 1], sRGB-encoded (IEC 61966-2-1, i.e. Blender's "Standard"
  view transform), then CIE ΔE2000 (colour-science, CIELAB under D65): mean and 99th percentile.

Variants (each at β = (0, 0.9, 0) forward unless stated; Cycles capture at ``--capture-samples``)
---------------------------------------------------------------------------------------------------
* ``full``: full cube capture at face sizes ``--face-sizes`` (default 128 … 1024; 2048 only
  when ``--face-sizes`` names it: see docs/accuracy-and-speed.md for its cost on 2 cores);
* ``adaptive``: ``capture='adaptive'`` when the pipeline has it (else recorded "unavailable");
* ``direct``: ``--direct-samples`` samples per pixel;
* ``lut``: LUT sizes ``--lut-sizes`` (full capture at ``--fixed-face``, the capture reused);
* ``interp``: Map UV interpolation Bilinear / Bicubic / Anisotropic (same);
* ``eevee``: Eevee capture at ``--fixed-face`` (when Eevee runs here);
* error against β: ``full`` at ``--fixed-face`` and ``direct`` at the largest of
  ``--direct-samples``, β ∈ ``--betas``.

Per run: wall time per frame by stage (``FrameResult.timings``; the capture's own render / read /
stitch / split), peak resident memory of the run (``VmHWM`` reset through
``/proc/self/clear_refs`` before it), the errors above, and ``finite`` / black-pixel checks.
Captures are cached (``cache_dir``), so a capture is rendered once per scene / face size /
engine; the frame time reported for a cached run is ``cold capture time + its own lut +
composite + write`` (``time_frame``): every frame of a moving camera needs its own capture.

Output: ``--json`` (every measurement) and the PNG charts in ``--charts`` (``pareto.png``,
``error_vs_beta.png``, ``time_split.png``).

Run:  ``.venv/bin/python benchmarks/speed_accuracy.py [--quick] [--json docs/speed_accuracy.json]
[--charts docs]``, or ``.venv/bin/python -m benchmarks.speed_accuracy ...``.  ``--quick``: the
``fine`` scene only at 128 × 72, face sizes 128 / 256, fewer samples and β (a few minutes).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import math
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
import traceback

import numpy as np

import bpy  # noqa: E402  (after numpy)

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, os.pardir))
sys.path.insert(0, os.path.join(ROOT, "sample_scenes"))

import scene_kit  # noqa: E402  (sample_scenes/scene_kit.py)

from starbow.addon.blender import cache as cache_mod  # noqa: E402
from starbow.addon.blender import frame as frame_mod  # noqa: E402
from starbow.addon.blender import direct, pipeline  # noqa: E402
from starbow.addon.core import colorspaces, optics  # noqa: E402
from starbow.addon.core import lut as lut_mod  # noqa: E402
from starbow.addon.core.errors import StarbowError  # noqa: E402
from starbow.addon.core.exr import read_exr  # noqa: E402

SPACE = "Linear Rec.709"
LUMA = colorspaces.luminance_weights(SPACE)
INTERPOLATIONS = ("Bilinear", "Bicubic", "Anisotropic")


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------

def _emission_material(name, temperature, strength, *, checker_scale=None, noise=False):
    mat = scene_kit.emission_material(name, temperature, strength=strength)
    if not checker_scale:
        return mat
    nt = mat.node_tree
    tc = nt.nodes.new("ShaderNodeTexCoord")
    ck = nt.nodes.new("ShaderNodeTexChecker")
    ck.inputs["Scale"].default_value = checker_scale
    ck.inputs["Color1"].default_value = (1, 1, 1, 1)
    ck.inputs["Color2"].default_value = (0.15, 0.15, 0.15, 1)
    nt.links.new(tc.outputs["Object"], ck.inputs["Vector"])
    fac = scene_kit.math_node(nt, "MULTIPLY_ADD", ck.outputs["Fac"], 0.85, 0.15)
    if noise:
        nz = nt.nodes.new("ShaderNodeTexNoise")
        nz.inputs["Scale"].default_value = 0.6
        nz.inputs["Detail"].default_value = 6.0
        nt.links.new(tc.outputs["Object"], nz.inputs["Vector"])
        fac = scene_kit.math_node(nt, "MULTIPLY", fac, nz.outputs["Fac"])
    nt.links.new(scene_kit.math_node(nt, "MULTIPLY", fac, strength),
                 nt.nodes["Emission"].inputs["Strength"])
    return mat


def build_fine(resolution, samples):
    """The synthetic fine-detail scene (module docstring), in a fresh file."""
    scene = scene_kit.fresh_scene("Fine", resolution=resolution, samples=samples,
                                  view_transform="Standard", world="Black")
    radius = 20.0
    bpy.ops.mesh.primitive_uv_sphere_add(radius=radius, segments=96, ring_count=48)
    sky = bpy.context.active_object
    sky.data.polygons.foreach_set("use_smooth", [True] * len(sky.data.polygons))
    # Checker cells of 2 r sin(0.45°) ≈ 0.31 m at r = 20 m: scale = 1 / 0.31 per unit
    sky.data.materials.append(_emission_material("Sky 5900K", 5900.0, 1.0,
                                                 checker_scale=3.2, noise=True))
    hot = _emission_material("Dots 10000K", 10000.0, 2.0)
    for d in [(0, 1, 0), (0, -1, 0), (1, 0, 0), (0, 0, 1), (0.7071, 0.7071, 0),
              (0.577, 0.577, 0.577), (0.15, 1, 0.1), (-0.2, 1, -0.12)]:
        v = np.asarray(d, float)
        v = v / np.linalg.norm(v) * 12.0
        bpy.ops.mesh.primitive_ico_sphere_add(radius=0.35, subdivisions=3, location=v.tolist())
        bpy.context.active_object.data.materials.append(hot)
    scene_kit.add_camera(lens=36.0, clip=(0.05, 100.0))  # looking along +Y
    return scene


def build_scene(name, resolution, samples):
    if name == "fine":
        return build_fine(resolution, samples)
    mod = importlib.import_module(name)  # sample_scenes/<name>.py
    scene = mod.build(None, resolution=tuple(resolution), samples=samples)
    scene.view_settings.view_transform = "Standard"
    return scene


# --------------------------------------------------------------------------------------------
# Measurement helpers
# --------------------------------------------------------------------------------------------

def _status_kb(key):
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def peak_mb():
    kb = _status_kb("VmHWM") or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0


def read_rgb(path):
    ch, _ = read_exr(path)
    return np.stack([ch["R"], ch["G"], ch["B"]], axis=-1).astype(np.float64)


def exact_spectral(basis, temperatures, camera, beta):
    """Σ_j c_j ⊙ planck_rgb(T_j/D)/planck_rgb(T_j), D per pixel, exact 1 nm integration."""
    d_obs = camera.world_directions()
    dop = optics.doppler_factor(d_obs, np.asarray(beta, float))
    out = np.zeros(basis[0].shape[:2] + (3,))
    for c, t in zip(basis, temperatures):
        ratio = colorspaces.planck_rgb(t / dop, SPACE) / colorspaces.planck_rgb(t, SPACE)
        out += np.asarray(c, np.float64)[..., :3] * ratio
    return out, dop


def srgb_encode(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def error_metrics(img, ref):
    """Linear relative error and display-referred ΔE2000 (module docstring)."""
    import colour

    img = np.asarray(img, np.float64)
    ref = np.asarray(ref, np.float64)
    nr = np.linalg.norm(ref, axis=-1)
    floor = max(1e-3 * float(nr.mean()), 1e-30)
    rel = np.linalg.norm(img - ref, axis=-1) / np.maximum(nr, floor)
    y = ref @ LUMA
    k = 1.0 / max(float(np.percentile(y, 99)), 1e-30)
    cs = colour.RGB_COLOURSPACES["sRGB"]
    wp = cs.whitepoint

    def lab(lin):
        enc = srgb_encode(k * lin)
        xyz = colour.RGB_to_XYZ(enc, cs, apply_cctf_decoding=True)
        return colour.XYZ_to_Lab(xyz, wp)

    with np.errstate(all="ignore"):
        de = colour.delta_E(lab(img), lab(ref), method="CIE 2000")
    finite = bool(np.isfinite(img).all())
    de = np.where(np.isfinite(de), de, 100.0)
    return dict(de_mean=float(de.mean()), de_p99=float(np.percentile(de, 99)),
                rel_median=float(np.median(rel)), rel_mean=float(np.mean(rel)),
                rel_p99=float(np.percentile(rel, 99)), finite=finite,
                black_fraction=float(np.mean((img @ LUMA) <= 0.0) if finite else 1.0),
                ref_black_fraction=float(np.mean(y <= 0.0)))


# --------------------------------------------------------------------------------------------
# The runs
# --------------------------------------------------------------------------------------------

class Bench:
    def __init__(self, args, workdir):
        self.args = args
        self.workdir = workdir
        self.runs = []
        self.references = []
        self.cold_capture = {}  # (scene, engine, face) -> (capture seconds, capture split)
        self.refs = {}  # (scene, beta) -> reference image

    def log(self, *a):
        if not self.args.quiet:
            print(*a, flush=True)

    def reference(self, scene, sname, beta):
        key = (sname, float(beta[1]))
        if key in self.refs:
            return self.refs[key]
        settings = pipeline.FrameSettings(velocity=tuple(beta), method="direct",
                                          samples=self.args.ref_samples, engine="cycles")
        t0 = time.perf_counter()
        ctx = pipeline.frame_context(scene, scene.frame_start, settings)
        passes = direct.render_passes(ctx, settings)
        t1 = time.perf_counter()
        ref, dop = exact_spectral(passes["basis"], passes["temperatures"], ctx.camera, beta)
        t2 = time.perf_counter()
        self.references.append(dict(scene=sname, beta=float(np.linalg.norm(beta)),
                                    samples=self.args.ref_samples,
                                    temperatures=list(map(float, passes["temperatures"])),
                                    time_render=t1 - t0, time_exact_spectral=t2 - t1,
                                    d_min=float(dop.min()), d_max=float(dop.max()),
                                    finite=bool(np.isfinite(ref).all())))
        self.refs[key] = ref
        return ref

    def run(self, scene, sname, method, variant, *, beta, capture="full", engine="cycles",
            face_size=None, samples=None, interpolation="Bilinear", lut_size=None):
        a = self.args
        rec = dict(scene=sname, method=method, variant=variant, capture=capture, engine=engine,
                   face_size=face_size, samples=samples, interpolation=interpolation,
                   lut_size=lut_size or lut_mod.DEFAULT_SIZE, beta=float(np.linalg.norm(beta)),
                   velocity=list(map(float, beta)))
        out = os.path.join(self.workdir, f"{sname}_{len(self.runs)}.exr")
        settings = pipeline.FrameSettings(
            velocity=tuple(beta), method="direct" if method == "direct" else "cubemap",
            capture=capture, engine=engine,
            face_size=None if capture == "adaptive" else face_size,
            samples=samples if method == "direct" else a.capture_samples, effects="all",
            exposure=0.0, interpolation=interpolation,
            cache_dir=os.path.join(self.workdir, "cache"), overlay=False)
        saved_build = frame_mod.build_lut
        if lut_size:  # the pipeline builds its LUT itself: that call gets the size
            frame_mod.build_lut = functools.partial(saved_build, size=int(lut_size))
        reset_peak()
        rss0 = _status_kb("VmRSS") / 1024.0
        try:
            res = pipeline.render_frame(scene, scene.frame_start, out, settings)
        except StarbowError as e:
            rec.update(status="unavailable", error=str(e))
            self.log(f"  {sname} {method} {variant}: unavailable ({e})")
            self.runs.append(rec)
            return rec
        except Exception as e:  # a failure the pipeline did not turn into StarbowError
            rec.update(status="failed", error=f"{type(e).__name__}: {e}",
                       traceback=traceback.format_exc(limit=4))
            self.log(f"  {sname} {method} {variant}: FAILED {e}")
            self.runs.append(rec)
            return rec
        finally:
            frame_mod.build_lut = saved_build
        rec["peak_rss_mb"] = peak_mb()
        rec["peak_over_start_mb"] = rec["peak_rss_mb"] - rss0
        t = {k: float(v) for k, v in res.timings.items() if isinstance(v, (int, float))}
        rec["timings"] = t
        rec["cache_hit"] = bool(res.cache_hit)
        rec["warnings"] = list(res.warnings)
        if method == "direct":
            rec["time_frame"] = t["total"]
        else:
            ck = (sname, engine, face_size, capture)
            if not res.cache_hit or ck not in self.cold_capture:
                self.cold_capture[ck] = t.get("capture", 0.0)
            rec["time_capture_cold"] = self.cold_capture[ck]
            rec["time_frame"] = (self.cold_capture[ck] + t.get("lut", 0.0)
                                 + t.get("composite", 0.0) + t.get("write", 0.0))
        img = read_rgb(out)
        os.remove(out)
        ref = self.reference(scene, sname, beta)
        rec.update(error_metrics(img, ref))
        rec["status"] = "ok"
        self.log(f"  {sname:8s} {method:8s} {variant:22s} β={rec['beta']:<6g} "
                 f"t={rec['time_frame']:7.2f}s  ΔE mean {rec['de_mean']:6.3f} p99 "
                 f"{rec['de_p99']:6.2f}  rel med {rec['rel_median']:.4f} p99 "
                 f"{rec['rel_p99']:.3f}  peak {rec['peak_rss_mb']:.0f} MB")
        self.runs.append(rec)
        return rec

    def scene_runs(self, sname):
        a = self.args
        build_scene(sname, a.resolution, a.capture_samples)
        # Saved and marked file-backed (as the command line does), so the capture cache is keyed
        # by the file's hash and reused across β, LUT sizes and interpolations.
        path = os.path.join(self.workdir, f"{sname}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path, compress=False)
        bpy.ops.wm.open_mainfile(filepath=path)
        cache_mod.mark_file_backed(path)
        scene = bpy.context.scene
        fwd = lambda b: (0.0, float(b), 0.0)  # noqa: E731
        b0 = fwd(a.beta)
        self.log(f"scene {sname} ({a.resolution[0]}×{a.resolution[1]}), β = {a.beta}")
        for n in a.face_sizes:
            self.run(scene, sname, "full", f"face {n}", beta=b0, face_size=n)
        for q in a.adaptive_levels:
            r = self.run(scene, sname, "adaptive", f"adaptive {q}", beta=b0, capture="adaptive",
                         face_size=q)
            if r["status"] != "ok":
                break
        for s in a.direct_samples:
            self.run(scene, sname, "direct", f"direct {s} spp", beta=b0, samples=s)
        n0 = a.fixed_face
        for size in a.lut_sizes:
            self.run(scene, sname, "lut", f"LUT {size}", beta=b0, face_size=n0, lut_size=size)
        for interp in INTERPOLATIONS:
            self.run(scene, sname, "interp", interp, beta=b0, face_size=n0, interpolation=interp)
        if a.eevee:
            self.run(scene, sname, "eevee", f"eevee face {a.eevee_face}", beta=b0,
                     engine="eevee", face_size=a.eevee_face)
        if sname in a.beta_scenes:
            for b in a.betas:
                self.run(scene, sname, "full", f"face {n0}", beta=fwd(b), face_size=n0)
                self.run(scene, sname, "direct", f"direct {max(a.direct_samples)} spp",
                         beta=fwd(b), samples=max(a.direct_samples))
                if a.eevee:
                    self.run(scene, sname, "eevee", f"eevee face {a.eevee_face}", beta=fwd(b),
                             engine="eevee", face_size=a.eevee_face)


# --------------------------------------------------------------------------------------------
# Charts
# --------------------------------------------------------------------------------------------

METHOD_STYLE = {"full": ("C0", "o"), "adaptive": ("C1", "s"), "direct": ("C3", "^"),
                "lut": ("C2", "D"), "interp": ("C4", "v"), "eevee": ("C5", "P")}


def pareto_front(points):
    """Indices of the points (t, e) not dominated by a faster-and-more-accurate one."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def make_charts(data, folder):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(folder, exist_ok=True)
    runs = [r for r in data["runs"] if r.get("status") == "ok"]
    beta0 = data["config"]["beta"]
    scenes = list(dict.fromkeys(r["scene"] for r in runs))
    paths = {}

    # 1. error against time (Pareto front), one panel per scene, two metrics.
    fig, axes = plt.subplots(2, len(scenes), figsize=(5.2 * len(scenes), 8), squeeze=False)
    for k, s in enumerate(scenes):
        at = [r for r in runs if r["scene"] == s and abs(r["beta"] - beta0) < 1e-9]
        for row, (metric, label) in enumerate((("de_mean", "mean ΔE2000"),
                                               ("rel_p99", "99th pct relative error (linear)"))):
            ax = axes[row][k]
            for m, (col, mk) in METHOD_STYLE.items():
                pts = [r for r in at if r["method"] == m]
                if not pts:
                    continue
                ax.plot([r["time_frame"] for r in pts], [r[metric] for r in pts], mk,
                        color=col, label=m, ms=7, ls="-" if m in ("full", "direct") else "")
                for r in pts:
                    tag = (str(r["face_size"]) if m in ("full", "eevee", "adaptive")
                           else f"{r['samples']}" if m == "direct"
                           else str(r["lut_size"]) if m == "lut" else r["interpolation"][:4])
                    ax.annotate(tag, (r["time_frame"], r[metric]), fontsize=7,
                                xytext=(3, 3), textcoords="offset points")
            pts = [(r["time_frame"], r[metric]) for r in at]
            if pts:
                fr = sorted(pareto_front(pts), key=lambda i: pts[i][0])
                ax.plot([pts[i][0] for i in fr], [pts[i][1] for i in fr], "k--", lw=1,
                        alpha=0.6, label="Pareto front")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
            ax.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
            ax.set_xlabel("wall time per frame (s, cold capture)")
            ax.set_ylabel(label)
            ax.set_title(f"{s}, β = {beta0} forward")
            ax.grid(True, which="both", alpha=0.3)
            if k == 0 and row == 0:
                ax.legend(fontsize=8)
    fig.tight_layout()
    paths["pareto"] = os.path.join(folder, "speed_accuracy_pareto.png")
    fig.savefig(paths["pareto"], dpi=110)
    plt.close(fig)

    # 2. error against β per method.
    bs = data["config"]["beta_scenes"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for s in bs:
        sel = [r for r in runs if r["scene"] == s]
        variants = {}
        for r in sel:
            if r["method"] in ("full", "direct", "eevee", "adaptive"):
                variants.setdefault((r["method"], r["variant"]), []).append(r)
        for (m, v), rs in variants.items():
            rs = sorted({r["beta"]: r for r in rs}.values(), key=lambda r: r["beta"])
            if len(rs) < 3:
                continue
            col, mk = METHOD_STYLE[m]
            xs = [r["beta"] for r in rs]
            for ax, metric in zip(axes, ("de_mean", "rel_p99")):
                ax.plot(range(len(xs)), [r[metric] for r in rs], mk + "-", color=col,
                        label=f"{s}: {v}")
                ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
    for ax, lab in zip(axes, ("mean ΔE2000", "99th pct relative error (linear)")):
        ax.set_xlabel("|β| (forward)")
        ax.set_ylabel(lab)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    paths["beta"] = os.path.join(folder, "speed_accuracy_beta.png")
    fig.savefig(paths["beta"], dpi=110)
    plt.close(fig)

    # 3. time split (first scene, runs at β0, one bar per variant).
    s = scenes[0] if scenes else None
    at = [r for r in runs if r["scene"] == s and abs(r["beta"] - beta0) < 1e-9]
    seen, bars = set(), []
    for r in at:
        if r["variant"] not in seen:
            seen.add(r["variant"])
            bars.append(r)
    stages = ["capture", "setup", "compile", "render", "read", "split", "lut", "composite",
              "write"]
    fig, ax = plt.subplots(figsize=(max(6, 0.55 * len(bars) + 2), 4.5))
    bottom = np.zeros(len(bars))
    for i, st in enumerate(stages):
        vals = []
        for r in bars:
            t = r["timings"]
            v = t.get(st, 0.0)
            if st == "capture" and r["method"] != "direct":
                v = r.get("time_capture_cold", v)
            if r["method"] != "direct" and st in ("setup", "compile", "render", "read", "split"):
                v = 0.0
            vals.append(v)
        vals = np.asarray(vals)
        if vals.any():
            ax.bar(range(len(bars)), vals, bottom=bottom, label=st, color=f"C{i}")
            bottom += vals
    ax.set_xticks(range(len(bars)), [f"{r['method']}: {r['variant']}" for r in bars],
                  rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("seconds per frame")
    ax.set_title(f"time split, {s}, β = {beta0}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    paths["split"] = os.path.join(folder, "speed_accuracy_time_split.png")
    fig.savefig(paths["split"], dpi=110)
    plt.close(fig)
    # 4. the LUT alone (numpy): ΔE against table size, per temperature.
    lo = data.get("lut_only") or []
    if lo:
        fig, ax = plt.subplots(figsize=(6, 4))
        for (t, b) in sorted({(r["temperature"], r["beta"]) for r in lo}):
            rs = sorted((r for r in lo if r["temperature"] == t and r["beta"] == b),
                        key=lambda r: r["lut_size"])
            ax.plot([r["lut_size"] for r in rs], [max(r["de_p99"], 1e-4) for r in rs], "o-",
                    label=f"{t:.0f} K, β = {b:g}")
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("LUT size (nodes per basis)")
        ax.set_ylabel("99th pct ΔE2000 (LUT alone)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths["lut"] = os.path.join(folder, "speed_accuracy_lut.png")
        fig.savefig(paths["lut"], dpi=110)
        plt.close(fig)
    return paths


# --------------------------------------------------------------------------------------------
# Tables and main
# --------------------------------------------------------------------------------------------

def table(data):
    lines = ["| scene | method | variant | β | frame s | capture s | lut s | composite s | "
             "write s | peak MB | ΔE mean | ΔE p99 | rel med | rel p99 |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["runs"]:
        if r.get("status") != "ok":
            lines.append(f"| {r['scene']} | {r['method']} | {r['variant']} | {r['beta']:g} | "
                         f"{r.get('status')}: {r.get('error', '')[:60]} |||||||||")
            continue
        t = r["timings"]
        cap = r.get("time_capture_cold", t.get("render", 0.0))
        lines.append(
            f"| {r['scene']} | {r['method']} | {r['variant']} | {r['beta']:g} | "
            f"{r['time_frame']:.2f} | {cap:.2f} | {t.get('lut', 0):.3f} | "
            f"{t.get('composite', 0):.2f} | {t.get('write', 0):.3f} | {r['peak_rss_mb']:.0f} | "
            f"{r['de_mean']:.3f} | {r['de_p99']:.2f} | {r['rel_median']:.4f} | "
            f"{r['rel_p99']:.3f} |")
    return "\n".join(lines)


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a few minutes; the smoke test's mode")
    p.add_argument("--json", default=None, help="write every measurement here")
    p.add_argument("--charts", default=None, help="folder for the PNG charts")
    p.add_argument("--table", default=None, help="write the Markdown table here")
    p.add_argument("--scenes", nargs="+", default=None)
    p.add_argument("--resolution", nargs=2, type=int, default=None)
    p.add_argument("--beta", type=float, default=0.9)
    p.add_argument("--betas", nargs="+", type=float, default=None)
    p.add_argument("--face-sizes", nargs="+", type=int, default=None)
    p.add_argument("--fixed-face", type=int, default=None)
    p.add_argument("--adaptive-levels", nargs="*", type=int, default=None)
    p.add_argument("--direct-samples", nargs="+", type=int, default=None)
    p.add_argument("--lut-sizes", nargs="*", type=int, default=None)
    p.add_argument("--ref-samples", type=int, default=None)
    p.add_argument("--capture-samples", type=int, default=None)
    p.add_argument("--eevee", dest="eevee", action="store_true", default=None)
    p.add_argument("--no-eevee", dest="eevee", action="store_false")
    p.add_argument("--eevee-face", type=int, default=256)
    p.add_argument("--keep", action="store_true", help="keep the work folder")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--merge-lut-study", default=None, metavar="JSON",
                   help="only run the numpy LUT study and add it to an existing JSON")
    a = p.parse_args(argv)
    q = a.quick
    dflt = dict(scenes=["fine"] if q else ["fine", "tunnel", "penrose_terrell"],
                resolution=[128, 72] if q else [320, 180],
                betas=[0.0, 0.99] if q else [0.0, 0.3, 0.6, 0.9, 0.99],
                face_sizes=[128, 256] if q else [128, 256, 512, 1024],
                fixed_face=256 if q else 512,
                adaptive_levels=[256] if q else [256, 512, 1024],
                direct_samples=[1, 4] if q else [1, 4, 16],
                lut_sizes=[65] if q else [65, 257, 1025, 2049, 4097],
                ref_samples=64 if q else 256, capture_samples=4 if q else 8,
                eevee=not q)
    for k, v in dflt.items():
        if getattr(a, k) is None:
            setattr(a, k, v)
    a.beta_scenes = a.scenes[:1]
    return a


def lut_study(sizes, resolution, betas, temps=(1000.0, 3500.0, 5900.0, 10000.0)):
    """The LUT alone: blackbody content of one temperature through ``DopplerLUT.apply`` (size N)
    against ``planck_rgb(T/D)`` exactly, over the ``fine`` scene camera's D field (forward)."""
    from starbow.addon.core.camera import CameraModel

    rot = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # looking along +Y, +Z up
    cam = CameraModel(width=resolution[0], height=resolution[1], lens=36.0, rotation=rot)
    d_obs = cam.world_directions()
    rows = []
    for n in sizes:
        t0 = time.perf_counter()
        lut = lut_mod.build_lut(list(temps), working_space=SPACE, size=int(n))
        t_build = time.perf_counter() - t0
        for b in betas:
            beta = np.array([0.0, float(b), 0.0])
            dop = optics.doppler_factor(d_obs, beta)
            for j, t in enumerate(temps):
                c = np.broadcast_to(colorspaces.planck_rgb(t, SPACE), d_obs.shape)
                c = c / (colorspaces.planck_rgb(t, SPACE) @ LUMA)
                chans = np.zeros((len(temps),) + d_obs.shape)
                chans[j] = c
                got = lut.apply(chans, dop, "all")
                ref, _ = exact_spectral([c], [t], cam, beta)
                e = error_metrics(got, ref)
                rows.append(dict(lut_size=int(n), beta=float(b), temperature=t,
                                 build_s=t_build, **{k: e[k] for k in (
                                     "de_mean", "de_p99", "rel_median", "rel_p99")}))
    return rows


def _finite_json(o):
    """Non-finite floats become the strings 'nan' / 'inf' (JSON has no NaN), recorded as such."""
    if isinstance(o, dict):
        return {k: _finite_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite_json(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else str(float(o))
    if isinstance(o, np.integer):
        return int(o)
    return o


def main(argv=None):
    a = parse_args(sys.argv[1:] if argv is None else argv)
    if a.merge_lut_study:  # add / refresh the numpy LUT study of an existing JSON
        with open(a.merge_lut_study) as f:
            data = json.load(f)
        c = data["config"]
        data["lut_only"] = _finite_json(lut_study(c["lut_sizes"], c["resolution"],
                                                  [c["beta"], max(c["betas"])]))
        if a.charts:
            data["charts"] = make_charts(data, a.charts)
        with open(a.merge_lut_study, "w") as f:
            json.dump(data, f, indent=1, allow_nan=False)
        return data
    workdir = tempfile.mkdtemp(prefix="starbow_speed_accuracy_")
    bench = Bench(a, workdir)
    t0 = time.perf_counter()
    try:
        for s in a.scenes:
            bench.scene_runs(s)
    finally:
        if not a.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    cfg = {k: v for k, v in vars(a).items() if k not in ("json", "charts", "table", "keep",
                                                         "quiet", "merge_lut_study")}
    data = dict(
        schema="starbow-speed-accuracy/1",
        config=cfg,
        machine=dict(platform=platform.platform(), cpus=os.cpu_count(),
                     python=platform.python_version(), blender=bpy.app.version_string),
        reference=dict(method="direct (OSL camera, Cycles), per-basis passes; spectral step by "
                              "exact 1 nm integration in numpy",
                       display="scale so the reference's 99th-pct luminance = 1, clip [0,1], "
                               "sRGB OETF (Blender 'Standard'), ΔE2000 in CIELAB D65",
                       linear="|v-r| / max(|r|, 1e-3 mean|r|), RGB norms",
                       runs=bench.references),
        runs=bench.runs,
        lut_only=lut_study(a.lut_sizes, a.resolution, [a.beta, max(a.betas)]),
        wall_time=time.perf_counter() - t0,
    )
    if a.charts:
        data["charts"] = make_charts(data, a.charts)
    data = _finite_json(data)
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w") as f:
            json.dump(data, f, indent=1, allow_nan=False,
                      default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
    tab = table(data)
    if a.table:
        with open(a.table, "w") as f:
            f.write(tab + "\n")
    if not a.quiet:
        print(tab)
        print(f"wall time {data['wall_time']:.1f} s")
    return data


if __name__ == "__main__":
    main()
