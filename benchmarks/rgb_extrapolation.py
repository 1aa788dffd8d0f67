"""How the spectral RGB model's extrapolation beyond 360-830 nm changes its colours (issue #14).

The Jakob & Hanika reflectance rho(lambda) = S(c0 lambda^2 + c1 lambda + c2) is fitted on
360-830 nm; a shift by D reads it at lambda / D, outside that range for D != 1.  Two ways to
extend it: the fitted quadratic itself (the tables before this benchmark's issue) and constant
extension, rho(clip(lambda / D, 360, 830)) (colour-science's default extrapolator for spectral
data, ``'Constant'``).  For every fitted node of the shipped tables (inside the triangle; the
generator's coefficient cache, ``tools/gen_rgb_tables.py --coeff-cache``) and 25 D from 0.3 to 3,
the observed colour L_obs = rho(lambda/D) B(lambda, T0/D) is integrated at 1 nm against
colour-science's CIE 1931 CMFs under both variants and compared in CIE ΔE2000 relative to a
white reflector at the same D (Y = 1, its xy the Lab white).  A *hue flip* is a CIELAB hue
difference over 60° between the two variants where both have chroma C* > 10; a *spurious
colour* is chroma C* > 20 under the quadratic where constant extension has less than half.
The gallery's red panel (0.80, 0.04, 0.03) receding at β = 0.3 (D = 1.36) is evaluated through
both tables (``--old-tables``: a folder of tables generated with the quadratic extension).

Measured (colour-science 0.4.7, 946 nodes per space, ``docs/rgb_extrapolation.json``): ΔE2000
median 1.0 / 0.22 / 0.16, 95th percentile 23 / 18 / 17, worst 99 / 102 / 100 (Rec.709 /
Rec.2020 / ACEScg; 0.7 <= D <= 1.4: median <= 0.007, p95 4.6 / 3.0 / 2.8).  Identical for
0.78 <= D <= 1.15; largest for 1.4 <= D <= 2 (Rec.709 median 3-6) and near D = 0.53.  No hue
flips; spurious colours at 3-5 % of (node, D), mostly saturated reds, blues and magentas at
D < 0.65 or > 1.39 (and cyans near D = 1.7-1.9).  The red panel: quadratic (0.013, 0.011,
0.086), constant (0.008, 0.016, 0.029).  Run::

    PYTHONPATH=.. .venv/bin/python benchmarks/rgb_extrapolation.py --coeff-cache /tmp/cache \
        [--old-tables FOLDER] [--json docs/rgb_extrapolation.json]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import colour
import numpy as np

from starbow.addon.core import lut, rgb_model

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from rgb_table_fit import table_from  # noqa: E402

T0 = 6504.0
D = np.exp(np.linspace(math.log(0.3), math.log(3.0), 25))
N = 43
HUES = ("red", "yellow", "green", "cyan", "blue", "magenta")


def _hue_name(h):
    """Coarse name of a CIELAB hue angle (degrees)."""
    edges = (0, 70, 100, 160, 220, 290, 345, 360)  # red, yellow, green, cyan, blue, magenta, red
    names = ("red", "yellow", "green", "cyan", "blue", "magenta", "red")
    return names[int(np.searchsorted(edges, h % 360, side="right")) - 1]


def observed(coefs, d_values, extension):
    """XYZ (n, n_d, 3) of the shifted reflectances (illuminant at unit luminance at rest) and
    a white reflector's XYZ (n_d, 3)."""
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(
        colour.SpectralShape(360, 830, 1))
    wl, cmf = cmfs.wavelengths, cmfs.values
    y_b = colour.colorimetry.planck_law(wl * 1e-9, T0) @ cmf[:, 1]
    lam = wl[None, :] / d_values[:, None]
    if extension == "constant":
        lam = np.clip(lam, 360.0, 830.0)
    b = np.array([colour.colorimetry.planck_law(wl * 1e-9, T0 / d)  # = D^-5 B(lambda/D, T0)
                  for d in d_values])
    c0, c1, c2 = (coefs[:, k, None, None] for k in range(3))
    x = c0 * lam**2 + c1 * lam + c2
    rho = 0.5 + x / (2 * np.sqrt(1 + x * x))  # colour.recovery.sd_Jakob2019's formula
    return (rho * b) @ cmf / y_b, b @ cmf / y_b


def lab_rel_white(xyz, white):
    return colour.XYZ_to_Lab(xyz / white[:, 1:2], colour.XYZ_to_xy(white))


def measure(space, cache):
    from colour.recovery.jakob2019 import dimensionalise_coefficients

    z = np.load(cache / f"{rgb_model.table_file_stem(space)}_n{N}_fits.npz")
    inside = z["i"] + z["j"] <= N - 1
    shape = colour.SpectralShape(360, 830, 5)
    coefs = np.array([dimensionalise_coefficients(c, shape) for c in z["c"][inside]])
    white_node = (z["i"][inside] * 3 == N - 1) & (z["j"][inside] * 3 == N - 1)
    quad, white = observed(coefs, D, "quadratic")
    const, _ = observed(coefs, D, "constant")
    rest, white1 = observed(coefs, np.array([1.0]), "constant")
    lab_q, lab_c = lab_rel_white(quad, white), lab_rel_white(const, white)
    lab_rest = lab_rel_white(rest, white1)[:, 0]
    de = colour.delta_E(lab_q, lab_c, method="CIE 2000")
    assert np.all(de[white_node] < 1e-9)  # the constant reflectance needs no extension
    lch_q, lch_c = colour.Lab_to_LCHab(lab_q), colour.Lab_to_LCHab(lab_c)
    dh = np.abs((lch_q[..., 2] - lch_c[..., 2] + 180) % 360 - 180)
    flip = (dh > 60) & (lch_q[..., 1] > 10) & (lch_c[..., 1] > 10)
    spurious = (lch_q[..., 1] > 20) & (lch_c[..., 1] < 0.5 * lch_q[..., 1])
    odd = flip | spurious
    rest_hue = colour.Lab_to_LCHab(lab_rest)[:, 2]
    saturated = colour.Lab_to_LCHab(lab_rest)[:, 1] > 40
    band = (D >= 0.7) & (D <= 1.4)
    out = {"nodes": int(coefs.shape[0])}
    for name, sel in (("0.3<=D<=3", slice(None)), ("0.7<=D<=1.4", band)):
        v = de[:, sel]
        out[name] = {"median": round(float(np.median(v)), 3),
                     "p90": round(float(np.percentile(v, 90)), 2),
                     "p95": round(float(np.percentile(v, 95)), 2),
                     "max": round(float(v.max()), 2),
                     "fraction > 1": round(float(np.mean(v > 1)), 3),
                     "fraction > 5": round(float(np.mean(v > 5)), 3),
                     "fraction of (node, D) with a hue flip": round(float(np.mean(flip[:, sel])),
                                                                   3),
                     "fraction of (node, D) with a spurious colour": round(
                         float(np.mean(spurious[:, sel])), 3)}
    per_d = {f"{d:.3g}": {"median": round(float(np.median(de[:, m])), 2),
                          "max": round(float(de[:, m].max()), 1),
                          "flips or spurious colours": int(odd[:, m].sum())}
             for m, d in enumerate(D)}
    out["per_D"] = per_d
    flips_by_hue = {}
    for h in HUES:
        sel = np.array([_hue_name(x) == h for x in rest_hue]) & saturated
        if sel.any():
            flips_by_hue[h] = {
                "saturated nodes (C* > 40 at rest)": int(sel.sum()),
                "nodes affected at some D": int(odd[sel].any(axis=1).sum()),
                "D where": sorted({round(float(D[m]), 2)
                                   for m in np.nonzero(odd[sel].any(axis=0))[0]})}
    out["hue flips or spurious colours by rest hue"] = flips_by_hue
    worst = np.unravel_index(np.argmax(de), de.shape)
    i, j = int(z["i"][inside][worst[0]]), int(z["j"][inside][worst[0]])
    out["worst"] = {"k": [round(i / (N - 1), 3), round(j / (N - 1), 3),
                          round(1 - (i + j) / (N - 1), 3)], "d": round(float(D[worst[1]]), 3),
                    "dE2000": round(float(de[worst]), 1),
                    "hue quadratic/constant": [round(float(lch_q[worst][2])),
                                               round(float(lch_c[worst][2]))]}
    return out


def red_panel(old_tables):
    """The gallery's red panel through the shipped tables (and the old ones)."""
    c = np.array([0.80, 0.04, 0.03])
    d = math.sqrt((1 + 0.3) / (1 - 0.3))  # receding at beta = 0.3
    planck = lut.build_lut([T0], "Linear Rec.709")
    res = {"rgb": c.tolist(), "d": round(d, 4),
           "tint": rgb_model.apply(c, d, planck, 0, "tint").round(4).tolist(),
           "spectral (shipped tables)": rgb_model.apply(c, d, planck, 0, "spectral")
           .round(4).tolist()}
    if old_tables:
        t = table_from(old_tables, "Linear Rec.709")
        res["spectral (tables in --old-tables)"] = rgb_model.apply(c, d, planck, 0, "spectral",
                                                       table=t).round(4).tolist()
    return res


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--coeff-cache", type=pathlib.Path, required=True)
    p.add_argument("--old-tables", type=pathlib.Path)
    p.add_argument("--spaces", nargs="+", default=list(rgb_model.SHIPPED_SPACES))
    p.add_argument("--json", type=pathlib.Path)
    a = p.parse_args()
    result = {"d": D.tolist(), "red panel": red_panel(a.old_tables)}
    print("red panel", result["red panel"])
    for space in a.spaces:
        result[space] = measure(space, a.coeff_cache)
        print(space)
        for k, v in result[space].items():
            if k != "per_D":
                print(f"  {k}: {v}")
        print("  per D:", {k: (v["median"], v["flips or spurious colours"])
                           for k, v in result[space]["per_D"].items()})
    if a.json:
        a.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
