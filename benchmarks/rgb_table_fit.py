"""How well the spectral RGB tables reproduce colour-science's own recovery (issue #14).

For sample reflectance RGBs off the table's nodes (interior, near a gamut edge, near a vertex;
max component 0.5, the tables' brightness), the reference is colour-science's
``find_coefficients_Jakob2019`` fitted at that very colour under Planck(6504 K) (its cold
start), its sigmoid-polynomial spectrum shifted exactly, L_obs = rho(lambda/D) B(lambda, T0/D),
with rho extended as a constant beyond its 360-830 nm fit range (rho(clip(lambda/D, 360, 830)),
colour-science's default ``'Constant'`` extrapolator, as the tables do), and integrated at 1 nm
against the CIE 1931 CMFs. The table's answer is ``rgb_model.apply`` (the
interpolated Delta). Error: CIE ΔE2000 relative to a white reflector at the same D (Y = 1, its
xy the Lab white), over 25 D from 0.3 to 3 and over the 9 of them in 0.7-1.4. Reference fits are
cached (``--cache``), so tables (e.g. cold-start vs continuation fits, ``tools/gen_rgb_tables.py
--cold``) are compared on the same references.  Where colour-science's own fit misses the
sample's colour by more than 1 ΔE76 (wide-gamut colours beyond the sigmoid's reach at max 0.5)
its spectrum is no reference; the ``all, fit reached`` line leaves those samples out.  Run from the repository root::

    PYTHONPATH=.. .venv/bin/python benchmarks/rgb_table_fit.py [--tables FOLDER] [--spaces ...]
"""

from __future__ import annotations

import argparse
import io
import json
import math
import pathlib
import warnings

import colour
import numpy as np

from starbow.addon.core import colorspaces, lut, rgb_model

ROOT = pathlib.Path(__file__).resolve().parents[1]
T0 = 6504.0
D = np.exp(np.linspace(math.log(0.3), math.log(3.0), 25))
N = 30  # the tables' chromaticity cells per axis (n_chroma - 1)


def samples(seed: int = 14) -> list[tuple[str, np.ndarray]]:
    """(group, reflectance RGB) pairs: 60 interior, 60 within 1.5 cells of an edge, 24 near a
    vertex (within 1.5 cells of two edges)."""
    rng = np.random.default_rng(seed)
    out = []
    want = {"interior": 60, "edge": 60, "vertex": 24}
    while any(want.values()):
        k = rng.dirichlet((1.0, 1.0, 1.0)) if rng.random() < 0.5 else rng.dirichlet((0.3,) * 3)
        near = np.sum(k < 1.5 / N)
        g = "interior" if k.min() > 2.0 / N else ("vertex" if near >= 2 else
                                                  ("edge" if near == 1 else None))
        if g and want[g]:
            want[g] -= 1
            out.append((g, 0.5 * k / k.max()))
    return out


def reference_fit(q, space):
    from colour.recovery.jakob2019 import find_coefficients_Jakob2019

    shape = colour.SpectralShape(360, 830, 5)
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(shape)
    ill = colour.sd_blackbody(T0, shape)
    c = np.asarray(q) * _rest_white(space)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        coef, err = find_coefficients_Jakob2019(colorspaces.rgb_to_xyz_matrix(space) @ c,
                                                cmfs, ill)
    return np.asarray(coef), err


def _rest_white(space):
    x1 = colorspaces.planck_rgb(T0, space)
    return x1 / (colorspaces.luminance_weights(space) @ x1)


def reference_rgb(coef, space, d_values=D):
    """colour-science's spectrum for ``coef``, shifted exactly, constant beyond 360-830 nm;
    (rgb per D, white XYZ per D)."""
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(
        colour.SpectralShape(360, 830, 1))
    wl, cmf = cmfs.wavelengths, cmfs.values
    sd = colour.recovery.sd_Jakob2019(coef, cmfs.shape)
    sd.extrapolator_kwargs = {"method": "Constant", "left": None, "right": None}
    y_b = colour.colorimetry.planck_law(wl * 1e-9, T0) @ cmf[:, 1]
    m = colorspaces.xyz_to_rgb_matrix(space)
    out, white = [], []
    for d in d_values:
        rho = sd[wl / d]  # colour-science's spectrum at lambda / D, its Constant extrapolator
        b = colour.colorimetry.planck_law(wl * 1e-9, T0 / d)  # = D^-5 B(lambda / D, T0)
        out.append(m @ ((rho * b) @ cmf / y_b))
        white.append(b @ cmf / y_b)
    return np.array(out), np.array(white)


def delta_e(rgb_test, rgb_ref, white, space):
    m = colorspaces.rgb_to_xyz_matrix(space)
    s = 1.0 / white[:, 1:2]
    xy_n = colour.XYZ_to_xy(white)
    lab = [colour.XYZ_to_Lab(x @ m.T * s, xy_n) for x in (rgb_test, rgb_ref)]
    return colour.delta_E(lab[0], lab[1], method="CIE 2000")


def table_from(folder: pathlib.Path | None, space: str) -> rgb_model.RGBTable:
    """The table as :func:`rgb_model.load_table` builds it, from ``folder`` (None: shipped)."""
    if folder is None:
        return rgb_model.load_table(space)
    stem = rgb_model.table_file_stem(space)
    meta = json.loads((folder / f"{stem}.json").read_text())
    delta = np.load(io.BytesIO((folder / f"{stem}.npy").read_bytes()))
    k0 = (delta.shape[0] - 1) // 2
    log_d = meta["warp"] * np.arctanh(meta["t_max"] * (np.arange(delta.shape[0]) - k0) / k0)
    log_d[k0] = 0.0
    return rgb_model.RGBTable(delta=delta, log_d=log_d, warp=meta["warp"], t_max=meta["t_max"],
                              temperature=meta["temperature"], working_space=space,
                              rest_white=_rest_white(space))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tables", type=pathlib.Path, help="folder of tables (default: shipped)")
    p.add_argument("--spaces", nargs="+", default=["Linear Rec.709"])
    p.add_argument("--cache", type=pathlib.Path, default=pathlib.Path("/tmp/starbow_rgb_refs"))
    p.add_argument("--json", type=pathlib.Path, help="write the statistics here")
    a = p.parse_args()
    a.cache.mkdir(parents=True, exist_ok=True)
    result = {}
    for space in a.spaces:
        smp = samples()
        f = a.cache / f"{rgb_model.table_file_stem(space)}_refs.npz"
        if f.exists():
            coefs = np.load(f)["c"]
        else:
            coefs = np.array([reference_fit(q, space)[0] for _, q in smp])
            np.savez(f, c=coefs)
        planck = lut.build_lut([T0], space)
        table = table_from(a.tables, space)
        res = {g: [] for g in ("interior", "edge", "vertex")}
        worst = (0.0, None, None)
        missed = []
        for (g, q), coef in zip(smp, coefs):
            ref, white = reference_rgb(coef, space)
            c = q * _rest_white(space)
            rest, white1 = reference_rgb(coef, space, [1.0])
            m = colorspaces.rgb_to_xyz_matrix(space)
            xy_n = colour.XYZ_to_xy(white1[0])
            fit_de76 = float(np.linalg.norm(colour.XYZ_to_Lab(m @ rest[0], xy_n)
                                            - colour.XYZ_to_Lab(m @ c, xy_n)))
            missed.append(fit_de76 > 1.0)  # colour-science's own fit misses this colour
            de = delta_e(rgb_model.apply(c, D, planck, 0, "spectral", table=table), ref, white,
                         space)
            res[g].append(de)
            if de.max() > worst[0]:
                i = int(np.argmax(de))
                worst = (float(de.max()), q.round(4).tolist(), float(D[i]))
        stats = {}
        band = (D >= 0.7) & (D <= 1.4)
        reached = [v for v, miss in zip(sum(res.values(), []), sum(
            ([m for (g2, _), m in zip(smp, missed) if g2 == g] for g in res), [])) if not miss]
        for g, v in list(res.items()) + [("all", sum(res.values(), [])),
                                         ("all, fit reached", reached)]:
            v = np.array(v)
            for name, sel in (("", slice(None)), (" 0.7<=D<=1.4", band)):
                stats[g + name] = {"median": round(float(np.median(v[:, sel])), 3),
                                   "p95": round(float(np.percentile(v[:, sel], 95)), 2),
                                   "max": round(float(v[:, sel].max()), 2)}
        stats["worst_at"] = {"q": worst[1], "d": worst[2]}
        stats["colours colour-science's fit misses by > 1 dE76"] = int(sum(missed))
        result[space] = stats
        print(space)
        for g, v in stats.items():
            print(f"  {g:22s} {v}")
    if a.json:
        a.json.write_text(json.dumps({"d": D.tolist(), "results": result}, indent=1) + "\n")


if __name__ == "__main__":
    main()
