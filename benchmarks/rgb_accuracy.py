"""Accuracy of the two RGB models (tint, spectral) against MEASURED reflectance spectra.

Measured spectra shipped with colour-science: the 24 ColorChecker patches (N. Ohta, 380-780 nm),
the 14 CIE test colour samples (``SDS_TCS``, 360-830 nm) and the 15 NIST CQS 9.0 samples
(``SDS_VS``, 380-830 nm).  Each is lit by Planck(6504 K) (Starbow's default basis) and by CIE
D65 (tabulated 300-780 nm), both at unit luminance.  Its RGB (Linear Rec.709) is what a capture
stores; the truth is the *measured* spectrum shifted exactly,
L_obs(lambda) = D^-5 R(lambda/D) E(lambda/D), integrated against the CIE 1931 CMFs (1 nm,
360-830).  Both models start from the RGB alone (``rgb_model.apply``) and are compared with the
truth in CIE ΔE2000, judged relative to a white reflector under the same shifted light (its
Y = 1 and its chromaticity the Lab white).

Coverage: at a given D the observed 360-830 nm window sees rest wavelengths 360/D-830/D.  Where
they leave the measured range, colour-science's constant extrapolation of R (and of D65 above
780 nm) is the "truth", i.e. a guess.  A patch counts as *covered* at D when at least 98 % of
its white's CMF-weighted observed light (x̄+ȳ+z̄) comes from rest wavelengths inside both the
reflectance's and the illuminant's data; statistics are given over covered patches (``covered``)
and over all patches (``all``, extrapolated).

Writes ``docs/rgb_model_accuracy.json`` and ``docs/rgb_model_accuracy.png``.  Run::

    PYTHONPATH=.. .venv/bin/python benchmarks/rgb_accuracy.py
"""

from __future__ import annotations

import json
import pathlib
import warnings

import colour
import numpy as np

from starbow.addon.core import colorspaces, lut, rgb_model

ROOT = pathlib.Path(__file__).resolve().parents[1]
SPACE = "Linear Rec.709"
T0 = 6504.0
D_GRID = np.exp(np.linspace(np.log(0.3), np.log(3.3), 61))
COVERAGE = 0.98


def _datasets():
    from colour.quality.datasets import SDS_TCS
    from colour.quality.datasets.vs import SDS_VS

    tcs = SDS_TCS["CIE 1995"] if "CIE 1995" in SDS_TCS else SDS_TCS  # keyed from colour 0.4.7
    sets = {
        "ColorChecker (Ohta)": colour.SDS_COLOURCHECKERS["ColorChecker N Ohta"],
        "CIE TCS": tcs,
        "NIST CQS 9.0": SDS_VS["NIST CQS 9.0"],
    }
    out = []
    for name, sds in sets.items():
        for patch, sd in sds.items():
            out.append((name, patch, sd))
    return out


def _values(sd, wl_nm):
    """sd at wl (nm), constant extrapolation outside its data (colour-science's default)."""
    s = sd.copy()
    s.extrapolator_kwargs = {"method": "Constant", "left": None, "right": None}
    return s[wl_nm], (wl_nm >= sd.wavelengths[0]) & (wl_nm <= sd.wavelengths[-1])


def _summary(v) -> dict:
    """Median, 90th and 95th percentile and worst of the non-NaN values."""
    return {"median": float(np.nanmedian(v)), "p90": float(np.nanpercentile(v, 90)),
            "p95": float(np.nanpercentile(v, 95)), "max": float(np.nanmax(v))}


def main() -> None:
    warnings.simplefilter("ignore")
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(
        colour.SpectralShape(360, 830, 1))
    wl = cmfs.wavelengths
    cmf = cmfs.values
    m_xyz2rgb = colorspaces.xyz_to_rgb_matrix(SPACE)
    planck = lut.build_lut([T0], SPACE)
    d65 = colour.SDS_ILLUMINANTS["D65"]

    def illum(name, lam):
        if name == "Planck 6504 K":
            return colour.colorimetry.planck_law(lam * 1e-9, T0), np.ones(lam.shape, bool)
        return _values(d65, lam)

    patches = _datasets()
    results = {}
    for ill_name in ("Planck 6504 K", "D65"):
        e0, _ = illum(ill_name, wl)
        y_e = e0 @ cmf[:, 1]
        de = {"tint": np.zeros((len(patches), D_GRID.size)),
              "spectral": np.zeros((len(patches), D_GRID.size))}
        covered = np.zeros((len(patches), D_GRID.size), bool)
        for p, (_, _, sd) in enumerate(patches):
            r0, _ = _values(sd, wl)
            c = (r0 * e0) @ cmf / y_e @ m_xyz2rgb.T  # the captured RGB
            out = {m: rgb_model.apply(c, D_GRID, planck, 0, m) for m in de}
            truth, white = [], []
            for i, d in enumerate(D_GRID):
                lam = wl / d
                r, r_in = _values(sd, lam)
                e, e_in = illum(ill_name, lam)
                e = e * d**-5
                w_obs = e @ cmf / y_e
                weight = e * cmf.sum(axis=1)
                covered[p, i] = weight[r_in & e_in].sum() >= COVERAGE * weight.sum()
                truth.append((r * e) @ cmf / y_e)
                white.append(w_obs)
            truth, white = np.array(truth), np.array(white)
            s = 1.0 / white[:, 1:2]
            xy_n = colour.XYZ_to_xy(white)
            lab_t = colour.XYZ_to_Lab(truth * s, xy_n)
            for m in de:
                xyz = out[m] @ colorspaces.rgb_to_xyz_matrix(SPACE).T
                de[m][p] = colour.delta_E(colour.XYZ_to_Lab(xyz * s, xy_n), lab_t,
                                          method="CIE 2000")
        res = {"d": D_GRID.tolist(), "n_covered": covered.sum(axis=0).tolist()}
        for m in de:
            for scope in ("covered", "all"):
                vals = np.where(covered, de[m], np.nan) if scope == "covered" else de[m]
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    res[f"{m}_{scope}_median"] = np.nanmedian(vals, axis=0).tolist()
                    res[f"{m}_{scope}_p90"] = np.nanpercentile(vals, 90, axis=0).tolist()
                    res[f"{m}_{scope}_max"] = np.nanmax(vals, axis=0).tolist()
        band = (D_GRID > 0.7) & (D_GRID < 1.4)
        res["summary_0.7<D<1.4_covered"] = {m: _summary(np.where(covered, de[m], np.nan)[:, band])
                                            for m in de}
        res["summary_all_d_all_patches"] = {m: _summary(de[m]) for m in de}  # extrapolated
        res["spectral_better_fraction_covered"] = float(
            np.mean((de["spectral"] < de["tint"])[covered]))
        results[ill_name] = res
    results["patches"] = [f"{a}: {b}" for a, b, _ in patches]
    results["notes"] = ("ΔE2000 relative to a white reflector under the same shifted light; "
                        f"covered = >= {COVERAGE:.0%} of the observed CMF-weighted white light "
                        "from rest wavelengths inside the measured data; "
                        "Linear Rec.709; default basis 6504 K; rgb table "
                        f"{rgb_model.table_file_stem(SPACE)}")
    (ROOT / "docs" / "rgb_model_accuracy.json").write_text(json.dumps(results, indent=1) + "\n")
    _chart(results)
    for ill_name in ("Planck 6504 K", "D65"):
        for key in ("summary_0.7<D<1.4_covered", "summary_all_d_all_patches"):
            print(ill_name, key, json.dumps(results[ill_name][key]))
        print(ill_name, "spectral better in", results[ill_name]["spectral_better_fraction_covered"])


def _chart(results) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), sharey=True)
    for ax, ill_name in zip(axes, ("Planck 6504 K", "D65")):
        r = results[ill_name]
        d = np.array(r["d"])
        for m, col in (("tint", "tab:orange"), ("spectral", "tab:blue")):
            ax.plot(d, r[f"{m}_covered_median"], color=col, lw=2, label=f"{m}: median (covered)")
            ax.plot(d, r[f"{m}_covered_p90"], color=col, lw=1, ls="--",
                    label=f"{m}: 90th pct (covered)")
            ax.plot(d, r[f"{m}_all_median"], color=col, lw=1, ls=":",
                    label=f"{m}: median, all (extrapolated data)")
        n = np.array(r["n_covered"])
        total = len(results["patches"])
        ax.fill_between(d, 0, 1, where=n < total, transform=ax.get_xaxis_transform(),
                        color="grey", alpha=0.12, lw=0)
        ax.fill_between(d, 0, 1, where=n == 0, transform=ax.get_xaxis_transform(),
                        color="grey", alpha=0.25, lw=0)
        ax.set_xscale("log")
        ax.set_xticks([0.3, 0.5, 0.7, 1, 1.4, 2, 3])
        ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("Doppler factor D  (< 1: blueshift, approaching)")
        ax.set_title(f"{total} measured reflectances under {ill_name}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("ΔE2000 vs the exactly shifted measured spectrum")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle("RGB models against measured spectra (shaded: some / all patches' shifted "
                 "wavelengths outside the data)", fontsize=10)
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "rgb_model_accuracy.png", dpi=110)


if __name__ == "__main__":
    main()
