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

    A(D) = RGB( rho(clip(lambda / D, 360, 830)) * B(lambda, T0 / D) ) / Y(X(1))

integrated at 1 nm against the shipped CIE 1931 CMFs (360-830 nm, ``spectra.load_cmfs``).
Beyond the fit range 360-830 nm rho is extended as a constant, rho(360) below and rho(830)
above (colour-science's default ``'Constant'`` extrapolator for spectral data), not by the
fitted quadratic, which often turns back up there (a red rising again in the ultraviolet
rendered a receding red panel blue).  So for D < 360/830 every colour is the grey rho(830)
under Planck(T0/D), for D > 830/360 the grey rho(360).  ``--extension quadratic`` builds the
tables as they were before (issue #14, for comparison; ``benchmarks/rgb_extrapolation.py``
measures the difference: Rec.709 nodes, 0.3 <= D <= 3, ΔE2000 median 1.0, p95 23, worst 99).
The table stores the departure from the tint model, per unit S and per unit luminance ratio
``rho_Y(D) = Y(T0/D) / Y(T0)``:

    Delta(k, D) = [ A(D) - q_rec * X(D) / Y(X(1)) ] / (S_t * rho_Y(D)),   q_rec = A(1) / u,

so that the compositor's output is ``c' = c * X(D)/X(1) + S(c) rho_Y(D) Delta(k(c), D)``:
Delta is 0 at D = 1 (stored as exact zeros: the identity is exact) and 0 for white (the
constant reflectance, exact: white behaves like the default Planck basis).

Grid: ``N_CHROMA`` x ``N_CHROMA`` (43 x 43) nodes k_r = i / (N-1), k_g = j / (N-1) (the white
1/3 is a node); nodes inside the triangle (i + j <= N-1) and the one layer outside it (i + j = N,
which bilinear interpolation inside the triangle touches; fitted at the gamut-clipped
chromaticity, b -> 0) are computed, the rest (never sampled) are 0.  ``N_D`` (65) nodes uniform
in t = tanh(ln D / WARP) over ``lut.d_range(0.9999)``, D = 1 the centre node.  Layout
(N_D, N, N, 3), float32, [d, i_r, i_g]: 1.4 MB per working space.

Fits (issue #14): by continuation, as Jakob & Hanika build their own tables.  White is exact
(coefficients 0); then ring by ring outward (hexagonal lattice distance from white), each node
starts from the coefficients of its already-fitted neighbour one ring in, and its target moves
from that neighbour's colour to its own (in more steps if a step does not converge), with
colour-science's own optimisation step (``error_function``, L-BFGS-B, ``max_error``).
``--cold`` fits every node from colour-science's cold start instead (the tables before #14;
note that ``find_coefficients_Jakob2019`` ignores its ``coefficients_0`` argument, so it cannot
be seeded from outside).  Measured (``benchmarks/rgb_table_fit.py``, 43 x 65 grid, quadratic
extension of the tables and references at the time, against
colour-science's cold-start recovery at 144 off-node colours, 0.3 <= D <= 3): where the fit
reaches its target (all of Rec.709) both give the same solutions, to within colour-science's
tolerance, and tables of the same accuracy; at the wide spaces' vertices, whose 0.5-max
reflectances no sigmoid reaches, continuation fits closer (Rec.2020: worst node ΔE76 8.3
against 21.3; table p95 ΔE2000 10.9 against 19.0, worst at the vertices 28 against 38).  It is
also about 10x faster.  The error that remains at the gamut edge is interpolation error (a
fit at the sample colour agrees with colour-science's; the bilinear table does not), which
the 43-node grid reduces (Rec.709 p95 16.0 -> 9.8 against 31 nodes x 129 D, same size).

colour-science (with SciPy) is a development dependency only; the extension reads the .npy.
Run from the repository root (about 1 minute per working space on 2 idle cores)::

    PYTHONPATH=.. .venv/bin/python tools/gen_rgb_tables.py [--spaces "Linear Rec.709" ...]
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import multiprocessing
import pathlib
import warnings

import numpy as np

from starbow.addon.core import colorspaces, lut, spectra

DATA = pathlib.Path(__file__).resolve().parents[1] / "addon" / "core" / "data"
T0 = 6504.0
N_CHROMA = 43
N_D = 65
#: Scale a of the D axis warp t = tanh(ln D / a): nodes are uniform in t, dense where the visible
#: window slides across the reflectance (0.4 < D < 2.5) and sparse where only the model's
#: extrapolation and the Planck colour change.
WARP = 1.5
BRIGHTNESS = 0.5
FIT_SHAPE = (360, 830, 5)  # the wavelength grid colour-science fits on (nm)
#: colour-science's default acceptable fit error (ΔE76): JND_CIE1976 / 100.
MAX_ERROR = 2.3 / 100
#: How rho is extended beyond FIT_SHAPE's range (``shifted_rgb``); the first is the default.
EXTENSIONS = ("constant", "quadratic")


def file_stem(space: str) -> str:
    return "rgb_jakob2019_" + space.lower().replace("linear ", "").replace(".", "").replace(" ", "")


def sigmoid(x):
    """Jakob & Hanika's S(x) = 1/2 + x / (2 sqrt(1 + x^2)), without cancellation for x << 0."""
    x = np.asarray(x, dtype=np.float64)
    r = np.sqrt(1.0 + x * x)
    with np.errstate(divide="ignore"):  # r - x = 0 for large x > 0: the branch not taken
        return np.where(x >= 0, 0.5 + 0.5 * x / r, 0.5 / (r * (r - x)))


def rest_white(space: str) -> np.ndarray:
    x1 = colorspaces.planck_rgb(T0, space)
    return x1 / float(colorspaces.luminance_weights(space) @ x1)


def log_d_grid(n_d: int | None = None) -> np.ndarray:
    """ln D at the nodes: uniform in t = tanh(ln D / WARP) up to ln d_max; centre node exactly 0."""
    n_d = N_D if n_d is None else n_d
    _, d_max = lut.d_range(lut.DEFAULT_BETA_MAX)
    k0 = (n_d - 1) // 2
    t = math.tanh(math.log(d_max) / WARP) / k0 * (np.arange(n_d) - k0)
    out = WARP * np.arctanh(t)
    out[k0] = 0.0
    return out


def shifted_rgb(coeffs, log_d, space: str, extension: str = "constant") -> np.ndarray:
    """A(D) for nm-unit Jakob coefficients: (n_d, 3), exact shift, 1 nm integration.

    ``extension``: how rho is read outside the fitted FIT_SHAPE range, ``'constant'`` (the
    tables: rho(clip(lambda / D, 360, 830))) or ``'quadratic'`` (the fitted polynomial itself,
    the tables before issue #14's extrapolation fix; for comparison only).
    """
    if extension not in EXTENSIONS:
        raise ValueError(f"extension must be one of {EXTENSIONS}, not {extension!r}")
    wl_nm, xb, yb, zb = spectra.load_cmfs()
    d = np.exp(log_d)[:, None]
    lam = wl_nm[None, :] / d  # rest-frame wavelength seen at wl_nm
    if extension == "constant":
        lam = np.clip(lam, FIT_SHAPE[0], FIT_SHAPE[1])
    c0, c1, c2 = coeffs
    rho = sigmoid(c0 * lam * lam + c1 * lam + c2)
    b = spectra.planck(wl_nm[None, :] * 1e-9, T0 / d)  # = D^-5 B(lambda/D, T0)
    cmf = np.stack([xb, yb, zb], axis=1) * spectra.CMF_STEP_M
    xyz = (rho * b) @ cmf
    x1 = colorspaces.planck_rgb(T0, space)
    y1 = float(colorspaces.luminance_weights(space) @ x1)
    return xyz @ colorspaces.xyz_to_rgb_matrix(space).T / y1


@functools.lru_cache(maxsize=None)
def _fit_setup(space: str):
    """colour-science's CMFs and illuminant on FIT_SHAPE, and the illuminant's xy (Lab white)."""
    import colour  # development dependency: only the generator and the tests use it

    shape = colour.SpectralShape(*FIT_SHAPE)
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(shape)
    ill = colour.sd_blackbody(T0, shape)
    xy_n = colour.XYZ_to_xy(colour.sd_to_XYZ(ill, cmfs, method="Integration"))
    return shape, cmfs, ill, xy_n


def _target_xyz(q_t, space: str) -> np.ndarray:
    return colorspaces.rgb_to_xyz_matrix(space) @ (np.asarray(q_t, dtype=np.float64)
                                                  * rest_white(space))


def fit(q_t, space: str):
    """Cold-start fit: colour-science's ``find_coefficients_Jakob2019`` as it stands.

    Returns dimensionless coefficients (over FIT_SHAPE normalised to [0, 1]) and the ΔE76 of
    the fit.  (colour-science 0.4.6/0.4.7 ignores its ``coefficients_0`` argument: it always
    starts from 0, i.e. from grey, and marches in XYZ toward the target.)
    """
    from colour.recovery.jakob2019 import find_coefficients_Jakob2019

    _, cmfs, ill, _ = _fit_setup(space)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c, err = find_coefficients_Jakob2019(_target_xyz(q_t, space), cmfs, ill,
                                             dimensionalise=False)
    return np.asarray(c, dtype=np.float64), float(err)


def _minimise(lab_target, c0, space: str):
    """colour-science's own optimisation step (L-BFGS-B on its ΔE76 ``error_function``, stopping
    at its default ``max_error``), started from ``c0`` (dimensionless)."""
    from colour.recovery.jakob2019 import (StopMinimizationEarlyError, error_function)
    from scipy.optimize import minimize

    _, cmfs, ill, _ = _fit_setup(space)
    try:
        r = minimize(error_function, np.asarray(c0, dtype=np.float64),
                     (lab_target, cmfs, ill, MAX_ERROR), method="L-BFGS-B", jac=True)
    except StopMinimizationEarlyError as e:
        return np.asarray(e.coefficients, dtype=np.float64), float(e.error)
    return np.asarray(r.x, dtype=np.float64), float(r.fun)


def fit_from(q_t, space: str, seed, q_seed):
    """Continuation fit: start from a fitted neighbour's coefficients ``seed`` (dimensionless,
    fitted to reflectance RGB ``q_seed``) and move the target from ``q_seed`` to ``q_t`` in
    1, 2, 4, ... steps until every step converges (ΔE76 <= colour-science's ``max_error``).

    This is how Jakob & Hanika build their tables (each cell starts from its already-solved
    neighbour, marching outward), so that neighbouring nodes hold the same branch of solution
    and the table interpolates between similar spectra.
    """
    import colour

    _, _, _, xy_n = _fit_setup(space)
    q_t, q_seed = np.asarray(q_t, dtype=np.float64), np.asarray(q_seed, dtype=np.float64)
    best = None
    for steps in (1, 2, 4, 8, 16):
        c = np.asarray(seed, dtype=np.float64)
        for s in range(1, steps + 1):
            q = q_seed + (q_t - q_seed) * (s / steps)
            c, err = _minimise(colour.XYZ_to_Lab(_target_xyz(q, space), xy_n), c, space)
            if err > MAX_ERROR and s < steps:
                break
        if best is None or err < best[1]:
            best = (c, err)
        if err <= MAX_ERROR:
            break
    return best


def node_target(i: int, j: int, n: int | None = None):
    """(k, q_t fitted, S_t): k the node's chromaticity, q_t its (clipped) reflectance RGB."""
    n = N_CHROMA if n is None else n
    k = np.array([i, j, n - 1 - i - j], dtype=np.float64) / (n - 1)
    kc = np.clip(k, 0.0, None)
    kc /= kc.sum()
    q_fit = BRIGHTNESS * kc / kc.max()
    s_t = BRIGHTNESS * k.sum() / k.max()  # q_t = 0.5 k / max(k): the node's own S
    return k, q_fit, s_t


def delta_for(coeffs, s_t: float, log_d, space: str,
              extension: str = "constant") -> np.ndarray:
    """Delta(k, D) of the module docstring for one node, (n_d, 3) float64."""
    a = shifted_rgb(coeffs, log_d, space, extension)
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


#: The six lattice neighbours of a node (steps that keep k_r + k_g + k_b = 1).
NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, -1), (-1, 1))


def march_rings(n: int | None = None):
    """The computed nodes grouped by lattice distance from white, each with its seed.

    Returns a list of rings; ring r lists ``(i, j, (a, b))``: node (i, j) at hexagonal
    distance r from white and the ring r-1 neighbour (a, b) it starts from, the one whose step
    to (i, j) points most nearly away from white.  Ring 0 is white, seeded by nothing.
    """
    n = N_CHROMA if n is None else n
    w = (n - 1) // 3
    nodes = {(i, j) for i in range(n) for j in range(n) if i + j <= n}

    def dist(i, j):
        return max(abs(i - w), abs(j - w), abs(i + j - 2 * w))

    def vec(i, j):  # the node's k - white, in k space (times n - 1)
        return np.array([i - w, j - w, w - (i + j - w)], dtype=np.float64)

    rings = [[] for _ in range(max(dist(*p) for p in nodes) + 1)]
    for i, j in sorted(nodes):
        r = dist(i, j)
        if r == 0:
            rings[0].append((i, j, None))
            continue
        v = vec(i, j)
        best = None
        for di, dj in NEIGHBOURS:
            a, b = i + di, j + dj
            if (a, b) in nodes and dist(a, b) == r - 1:
                step = vec(i, j) - vec(a, b)
                score = float(step @ v) / float(np.linalg.norm(step) * np.linalg.norm(v))
                if best is None or score > best[0]:
                    best = (score, (a, b))
        if best is None:
            raise RuntimeError(f"node {(i, j)} has no neighbour nearer white")
        rings[r].append((i, j, best[1]))
    return rings


def _work_cold(args):
    i, j, space = args
    _, q_fit, _ = node_target(i, j)
    if i * 3 == N_CHROMA - 1 and j * 3 == N_CHROMA - 1:
        return i, j, np.zeros(3), 0.0  # white: the constant reflectance 0.5 is exact
    c, err = fit(q_fit, space)
    return i, j, c, err


def _work_seeded(args):
    i, j, space, seed, q_seed = args
    _, q_fit, _ = node_target(i, j)
    c, err = fit_from(q_fit, space, seed, q_seed)
    return i, j, c, err


def fit_nodes(space: str, processes: int = 2, cold: bool = False):
    """Fit every computed node; returns {(i, j): (dimensionless coefficients, ΔE76)}.

    ``cold``: each node from colour-science's cold start (the tables before issue #14).
    Otherwise (default) by continuation: white is exact (coefficients 0), then ring by ring
    outward, each node from its seed's coefficients (:func:`march_rings`, :func:`fit_from`).
    """
    n = N_CHROMA
    with multiprocessing.get_context("fork").Pool(processes) as pool:
        if cold:
            jobs = [(i, j, space) for i in range(n) for j in range(n) if i + j <= n]
            return {(i, j): (c, e) for i, j, c, e in pool.map(_work_cold, jobs, chunksize=4)}
        rings = march_rings(n)
        w = (n - 1) // 3
        fits = {(w, w): (np.zeros(3), 0.0)}
        for ring in rings[1:]:
            jobs = [(i, j, space, fits[ab][0], node_target(*ab)[1]) for i, j, ab in ring]
            for i, j, c, e in pool.map(_work_seeded, jobs, chunksize=2):
                fits[(i, j)] = (c, e)
        return fits


def generate(space: str, processes: int = 2, coeff_cache: str | None = None,
             cold: bool = False, out: pathlib.Path = DATA,
             extension: str = "constant") -> None:
    import colour
    from colour.recovery.jakob2019 import dimensionalise_coefficients

    n = N_CHROMA
    log_d = log_d_grid()
    tag = "_cold" if cold else ""
    cache = (pathlib.Path(coeff_cache) / f"{file_stem(space)}{tag}_n{n}_fits.npz"
             if coeff_cache else None)
    if cache is not None and cache.exists():
        z = np.load(cache)
        fits = {(int(i), int(j)): (c, float(e))
                for i, j, c, e in zip(z["i"], z["j"], z["c"], z["e"])}
    else:
        fits = fit_nodes(space, processes, cold)
        if cache is not None:
            keys = sorted(fits)
            np.savez(cache, i=[k[0] for k in keys], j=[k[1] for k in keys],
                     c=[fits[k][0] for k in keys], e=[fits[k][1] for k in keys])
    shape = colour.SpectralShape(*FIT_SHAPE)
    results = [(i, j, dimensionalise_coefficients(c, shape), e) for (i, j), (c, e) in fits.items()]
    table = np.zeros((log_d.size, n, n, 3), dtype=np.float64)
    worst = 0.0
    for i, j, c, err in results:
        _, _, s_t = node_target(i, j)
        table[:, i, j] = delta_for(c, s_t, log_d, space, extension)
        if i + j <= n - 1:
            worst = max(worst, err)
    w = (n - 1) // 3
    if np.abs(table[:, w, w]).max() > 1e-12:
        raise RuntimeError("white node is not the tint model")
    table[:, w, w] = 0.0
    stem = file_stem(space)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / f"{stem}.npy", table.astype(np.float32))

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
        "extrapolation": ("constant: rho(clip(lambda / D, 360, 830))" if extension == "constant"
                          else "quadratic: the fitted polynomial outside 360-830 nm"),
        "fit": ("cold start per node (colour-science's find_coefficients_Jakob2019)" if cold
                else "continuation: outward from white, each node from its fitted neighbour"),
        "worst_fit_delta_e76_inside_gamut": worst,
        "colour_science": colour.__version__,
        "generator": "tools/gen_rgb_tables.py",
    }
    (out / f"{stem}.json").write_text(json.dumps(meta, indent=1) + "\n", encoding="ascii")
    print(f"wrote {stem}.npy {table.shape} (worst fit dE76 {worst:.3g})")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spaces", nargs="+", default=list(colorspaces.WORKING_SPACES))
    p.add_argument("--processes", type=int, default=2)
    p.add_argument("--coeff-cache", help="folder to keep/reuse the fitted coefficients in")
    p.add_argument("--cold", action="store_true",
                   help="fit each node from a cold start (the pre-#14 tables), for comparison")
    p.add_argument("--out", type=pathlib.Path, default=DATA, help="output folder")
    p.add_argument("--extension", choices=EXTENSIONS, default=EXTENSIONS[0],
                   help="rho beyond 360-830 nm: constant (the tables) or the fitted quadratic "
                        "(the tables before the fix, for comparison)")
    p.add_argument("--n-chroma", type=int, default=N_CHROMA,
                   help="chromaticity nodes per axis (n - 1 divisible by 3: white is a node)")
    p.add_argument("--n-d", type=int, default=N_D, help="D nodes (odd: D = 1 is a node)")
    p.add_argument("--warp", type=float, default=WARP, help="scale a of t = tanh(ln D / a)")
    a = p.parse_args()
    if (a.n_chroma - 1) % 3 or a.n_d % 2 == 0:
        p.error("--n-chroma must be 3m + 1 and --n-d odd")
    globals().update(N_CHROMA=a.n_chroma, N_D=a.n_d, WARP=a.warp)  # forked workers inherit them
    for s in a.spaces:
        generate(s, a.processes, a.coeff_cache, a.cold, a.out, a.extension)


if __name__ == "__main__":
    main()
