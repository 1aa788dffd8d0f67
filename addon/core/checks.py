# SPDX-License-Identifier: GPL-3.0-or-later
"""The public physics checks (docs/physics.md, "Public physics checks"), computed by the optics and colour cores (``starbow check``).

Each row: number, what is checked, the value computed, the value expected, pass/fail.  The same
numbers are asserted by the test-suite; this table is for people.
"""

from __future__ import annotations

import math

import numpy as np

from . import optics, spectra

BETA = 0.9


def _rows():
    b = np.array([0.0, 0.0, BETA])
    g = float(optics.gamma(b))
    fwd, back, side = np.array([0, 0, 1.0]), np.array([0, 0, -1.0]), np.array([1.0, 0, 0])
    rows = []

    def row(num, what, got, want, tol):
        rows.append((num, what, float(got), float(want), abs(got - want) <= tol))

    rng = np.random.default_rng(0)
    d = rng.normal(size=(1000, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    row(1, "beta = 0: max |d_rest - d_obs|", np.abs(optics.obs_to_rest(d, np.zeros(3)) - d).max(),
        0.0, 0.0)
    row(1, "beta = 0: max |D - 1|", np.abs(optics.doppler_factor(d, np.zeros(3)) - 1).max(), 0.0,
        0.0)
    row(2, "forward fixed point: angle moved (deg)",
        math.degrees(math.acos(min(1.0, optics.obs_to_rest(fwd, b) @ fwd))), 0.0, 1e-6)
    row(2, "D forward = gamma(1 - beta)", optics.doppler_factor(fwd, b), 0.2294, 5e-5)
    row(2, "D backward = gamma(1 + beta)", optics.doppler_factor(back, b), 4.359, 5e-4)
    row(2, "D forward * D backward", optics.doppler_factor(fwd, b) * optics.doppler_factor(back, b),
        1.0, 1e-12)
    seen = optics.rest_to_obs(side, b)
    row(3, "rest 90 deg is seen at (deg)", math.degrees(math.acos(seen @ fwd)), 25.84, 5e-3)
    src = optics.obs_to_rest(side, b)
    row(3, "observer 90 deg comes from (deg)", math.degrees(math.acos(src @ fwd)), 154.16, 5e-3)
    row(3, "boost by beta then -beta: max error",
        np.abs(optics.rest_to_obs(optics.obs_to_rest(d, b), b) - d).max(), 0.0, 1e-12)
    row(3, "0.9 (+) 0.9", optics.add_velocities(b, b)[2], 0.99448, 5e-6)
    row(4, "D at 90 deg in the rest frame = 1/gamma", optics.doppler_factor_rest(side, b),
        0.4359, 5e-5)
    row(4, "D at 90 deg in the observer frame = gamma", optics.doppler_factor(side, b), g, 1e-12)
    row(4, "D = 1 ring from the motion (deg)", math.degrees(math.acos((1 - 1 / g) / BETA)), 51.19,
        5e-3)
    # Check 5: aberration is conformal, so a circle on the sky stays a circle: the points seen
    # lie in one plane n.x = c (Penrose 1959; Terrell 1959).  Residual: the smallest singular
    # value of [x, -1] over the largest.
    centre = np.array([1.0, 0.0, 1.0]) / math.sqrt(2.0)
    ax, ay = np.array([1.0, 0.0, -1.0]) / math.sqrt(2.0), np.array([0.0, 1.0, 0.0])
    t = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)[:, None]
    circle = math.cos(0.3) * centre + math.sin(0.3) * (np.cos(t) * ax + np.sin(t) * ay)
    seen = optics.rest_to_obs(circle, b)
    sv = np.linalg.svd(np.c_[seen, -np.ones(len(seen))], compute_uv=False)
    row(5, "circle of radius 0.3 rad stays a circle: plane fit", sv[-1] / sv[0], 0.0, 1e-12)
    mu, w = np.polynomial.legendre.leggauss(200)
    dd = np.stack([np.sqrt(1 - mu**2), np.zeros_like(mu), mu], axis=-1)
    dop = optics.doppler_factor(dd, b)
    row(7, "mean D^-4 over the observer's sphere", 0.5 * np.sum(w * dop**-4), 6.684, 5e-4)
    row(7, "mean D^-2 over the observer's sphere", 0.5 * np.sum(w * dop**-2), 1.0, 1e-12)
    theta = np.linspace(math.pi, 0, 1001)
    line = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
    row(8, "D strictly falls toward the motion (1 = yes)",
        float(np.all(np.diff(optics.doppler_factor(line, b)) < 0)), 1.0, 0.0)
    lam = np.linspace(300e-9, 3000e-9, 2000)
    for t in (3500.0, 5900.0, 10000.0):
        dfac = float(optics.doppler_factor(fwd, b))
        lhs = dfac**-5 * spectra.planck(lam / dfac, t)
        rhs = spectra.planck(lam, t / dfac)
        row(6, f"Planck closure at {t:.0f} K: max rel. error", np.max(np.abs(lhs / rhs - 1)), 0.0,
            1e-12)
    return rows


def format_table():
    """The checks as a plain-text table."""
    lines = [f"Starbow physics checks (docs/physics.md), beta = {BETA} along +Z",
             f"{'#':>2}  {'check':<46} {'computed':>14} {'expected':>10}  result"]
    for num, what, got, want, ok in _rows():
        lines.append(f"{num:>2}  {what:<46} {got:>14.6g} {want:>10.6g}  {'pass' if ok else 'FAIL'}")
    return "\n".join(lines)


def all_pass():
    return all(r[-1] for r in _rows())
