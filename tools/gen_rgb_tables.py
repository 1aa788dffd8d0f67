"""Generate ``addon/core/data/rgb_jakob2019_<space>.npy`` (+ ``.json``): the RGB spectral model's table.

What is tabulated (``addon/core/rgb_model.py`` documents the model; summary here)
-------------------------------------------------------------------------------
Default-basis content c (linear RGB in a working space) is read as a reflectance lit by the
default illuminant, Planck(T0 = 6504 K): with the illuminant's rest colour normalised to unit
luminance, ``u = X(1) / Y(X(1))``, the *reflectance RGB* is ``q = c / u`` (per channel), its sum
``S = q_r + q_g + q_b`` and its chromaticity ``k = q / S``.  For every node of a grid over
(k_r, k_g) the reflectance RGB ``q_t = 0.5 k / max(k)`` (max component 0.5: pbrt-v4's convention
for unbounded RGB, ``RGBUnboundedSpectrum``) is upsampled to a Jakob & Hanika (2019)
sigmoid-polynomial reflectance rho(lambda) by colour-science's
``colour.recovery.find_coefficients_Jakob2019`` under that illuminant.  The observed colour of
the shifted spectrum, with the searchlight law ``L_obs(lambda) = D^-5 L(lambda / D)`` exactly as
for the Planck bases (Planck closure: ``D^-5 B(lambda/D, T0) = B(lambda, T0/D)``), is

    A(D) = RGB( rho(lambda / D) * B(lambda, T0 / D) ) / Y(X(1))

integrated at 1 nm against the shipped CIE 1931 CMFs (360-830 nm, ``spectra.load_cmfs``).  The
table stores the departure from the tint model, per unit S and per unit luminance ratio
``rho_Y(D) = Y(T0/D) / Y(T0)``:

    Delta(k, D) = [ A(D) - q_rec * X(D) / Y(X(1)) ] / (S_t * rho_Y(D)),   q_rec = A(1) / u,

so that the compositor's output is ``c' = c * X(D)/X(1) + S(c) rho_Y(D) Delta(k(c), D)``:
Delta is 0 at D = 1 (stored as exact zeros: the identity is exact) and 0 for white (the
constant reflectance, exact: white behaves like the default Planck basis).

Grid: ``N_CHROMA`` x ``N_CHROMA`` nodes k_r = i / (N-1), k_g = j / (N-1) (the white 1/3 is a
node); nodes inside the triangle (i + j <= N-1) and the one layer outside it (i + j = N, which
bilinear interpolation inside the triangle touches; fitted at the gamut-clipped chromaticity,
b -> 0) are computed, the rest (never sampled) are 0.  ``N_D`` nodes uniform in t = tanh(ln D / WARP) over
``lut.d_range(0.9999)``, D = 1 the centre node.  Layout (N_D, N, N, 3), float32, [d, i_r, i_g].

colour-science (with SciPy) is a development dependency only; the extension reads the .npy.
Run from the repository root (about 5 minutes per working space on 2 cores)::

    PYTHONPATH=.. .venv/bin/python tools/gen_rgb_tables.py [--spaces "Linear Rec.709" ...]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import pathlib
import warnings

import numpy as np

from starbow.addon.core import colorspaces, lut, spectra

DATA = pathlib.Path(__file__).resolve().parents[1] / "addon" / "core" / "data"
T0 = 6504.0
N_CHROMA = 31
N_D = 129
#: Scale a of the D axis warp t = tanh(ln D / a): nodes are uniform in t, dense where the visible
#: window slides across the reflectance (0.4 < D < 2.5) and sparse where only the model's
#: extrapolation and the Planck colour change.
WARP = 1.5
BRIGHTNESS = 0.5
FIT_SHAPE = (360, 830, 5)  # the wavelength grid colour-science fits on (nm)


def file_stem(space: str) -> str:
    return "rgb_jakob2019_" + space.lower().replace("linear ", "").replace(".", "").replace(" ", "")


def sigmoid(x):
    """Jakob & Hanika's S(x) = 1/2 + x / (2 sqrt(1 + x^2)), without cancellation for x << 0."""
    x = np.asarray(x, dtype=np.float64)
    r = np.sqrt(1.0 + x * x)
    return np.where(x >= 0, 0.5 + 0.5 * x / r, 0.5 / (r * (r - x)))


def rest_white(space: str) -> np.ndarray:
    x1 = colorspaces.planck_rgb(T0, space)
    return x1 / float(colorspaces.luminance_weights(space) @ x1)


def log_d_grid(n_d: int = N_D) -> np.ndarray:
    """ln D at the nodes: uniform in t = tanh(ln D / WARP) up to ln d_max; centre node exactly 0."""
    _, d_max = lut.d_range(lut.DEFAULT_BETA_MAX)
    k0 = (n_d - 1) // 2
    t = math.tanh(math.log(d_max) / WARP) / k0 * (np.arange(n_d) - k0)
    out = WARP * np.arctanh(t)
    out[k0] = 0.0
    return out


def shifted_rgb(coeffs, log_d, space: str) -> np.ndarray:
    """A(D) for nm-unit Jakob coefficients: (n_d, 3), exact shift, 1 nm integration."""
    wl_nm, xb, yb, zb = spectra.load_cmfs()
    d = np.exp(log_d)[:, None]
    lam = wl_nm[None, :] / d  # rest-frame wavelength seen at wl_nm
    c0, c1, c2 = coeffs
    rho = sigmoid(c0 * lam * lam + c1 * lam + c2)
    b = spectra.planck(wl_nm[None, :] * 1e-9, T0 / d)  # = D^-5 B(lambda/D, T0)
    cmf = np.stack([xb, yb, zb], axis=1) * spectra.CMF_STEP_M
    xyz = (rho * b) @ cmf
    x1 = colorspaces.planck_rgb(T0, space)
    y1 = float(colorspaces.luminance_weights(space) @ x1)
    return xyz @ colorspaces.xyz_to_rgb_matrix(space).T / y1


def fit(q_t, space: str):
    """Jakob 2019 coefficients (nm units over FIT_SHAPE) for reflectance RGB q_t (>= 0)."""
    import colour  # development dependency: only the generator and the tests use it
    from colour.recovery.jakob2019 import find_coefficients_Jakob2019

    shape = colour.SpectralShape(*FIT_SHAPE)
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(shape)
    ill = colour.sd_blackbody(T0, shape)
    xyz = colorspaces.rgb_to_xyz_matrix(space) @ (np.asarray(q_t) * rest_white(space))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c, err = find_coefficients_Jakob2019(xyz, cmfs, ill)
    return np.asarray(c, dtype=np.float64), float(err)


def node_target(i: int, j: int, n: int = N_CHROMA):
    """(k, q_t fitted, S_t): k the node's chromaticity, q_t its (clipped) reflectance RGB."""
    k = np.array([i, j, n - 1 - i - j], dtype=np.float64) / (n - 1)
    kc = np.clip(k, 0.0, None)
    kc /= kc.sum()
    q_fit = BRIGHTNESS * kc / kc.max()
    s_t = BRIGHTNESS * k.sum() / k.max()  # q_t = 0.5 k / max(k): the node's own S
    return k, q_fit, s_t


def delta_for(coeffs, s_t: float, log_d, space: str) -> np.ndarray:
    """Delta(k, D) of the module docstring for one node, (n_d, 3) float64."""
    a = shifted_rgb(coeffs, log_d, space)
    k0 = (log_d.size - 1) // 2
    u = rest_white(space)
    q_rec = a[k0] / u
    x = colorspaces.planck_rgb(T0 * np.exp(-log_d), space)
    x1 = colorspaces.planck_rgb(T0, space)
    w = colorspaces.luminance_weights(space)
    y1 = float(w @ x1)
    rho_y = (x @ w) / y1
    out = (a - q_rec * x / y1) / (s_t * rho_y[:, None])
    out[k0] = 0.0
    return out


def _work(args):
    i, j, space = args
    k, q_fit, s_t = node_target(i, j)
    if i * 3 == N_CHROMA - 1 and j * 3 == N_CHROMA - 1:
        coeffs, err = np.zeros(3), 0.0  # white: the constant reflectance 0.5 is exact
    else:
        coeffs, err = fit(q_fit, space)
    return i, j, coeffs, err


def generate(space: str, processes: int = 2, coeff_cache: str | None = None) -> None:
    n = N_CHROMA
    log_d = log_d_grid()
    cache = pathlib.Path(coeff_cache) / f"{file_stem(space)}_fits.npz" if coeff_cache else None
    if cache is not None and cache.exists():
        z = np.load(cache)
        results = [(int(i), int(j), c, float(e)) for i, j, c, e in zip(z["i"], z["j"], z["c"], z["e"])]
    else:
        jobs = [(i, j, space) for i in range(n) for j in range(n) if i + j <= n]
        with multiprocessing.Pool(processes) as pool:
            results = pool.map(_work, jobs, chunksize=4)
        if cache is not None:
            np.savez(cache, i=[r[0] for r in results], j=[r[1] for r in results],
                     c=[r[2] for r in results], e=[r[3] for r in results])
    table = np.zeros((log_d.size, n, n, 3), dtype=np.float64)
    worst = 0.0
    for i, j, c, err in results:
        _, _, s_t = node_target(i, j)
        table[:, i, j] = delta_for(c, s_t, log_d, space)
        if i + j <= n - 1:
            worst = max(worst, err)
    w = (n - 1) // 3
    if np.abs(table[:, w, w]).max() > 1e-12:
        raise RuntimeError("white node is not the tint model")
    table[:, w, w] = 0.0
    stem = file_stem(space)
    np.save(DATA / f"{stem}.npy", table.astype(np.float32))
    import colour  # development dependency: only for the version stamp

    meta = {
        "model": "Jakob & Hanika 2019 sigmoid-polynomial reflectance, shifted exactly",
        "working_space": space,
        "temperature": T0,
        "brightness": BRIGHTNESS,
        "n_chroma": n,
        "n_d": int(log_d.size),
        "beta_max": lut.DEFAULT_BETA_MAX,
        "warp": WARP,
        "t_max": float(np.tanh(log_d[-1] / WARP)),
        "fit_shape_nm": list(FIT_SHAPE),
        "worst_fit_delta_e76_inside_gamut": worst,
        "colour_science": colour.__version__,
        "generator": "tools/gen_rgb_tables.py",
    }
    (DATA / f"{stem}.json").write_text(json.dumps(meta, indent=1) + "\n", encoding="ascii")
    print(f"wrote {stem}.npy {table.shape} (worst fit dE76 {worst:.3g})")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spaces", nargs="+", default=list(colorspaces.WORKING_SPACES))
    p.add_argument("--processes", type=int, default=2)
    p.add_argument("--coeff-cache", help="folder to keep/reuse the fitted coefficients in")
    a = p.parse_args()
    for s in a.spaces:
        generate(s, a.processes, a.coeff_cache)


if __name__ == "__main__":
    main()
