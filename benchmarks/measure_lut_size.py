"""Measure the Doppler LUT size needed for ΔE2000 < 0.1, and the conditioning of its channels.

For each table size, every basis temperature T of a log-spaced grid over [1000, 40000] K and
points at 1/4, 1/2 and 3/4 of every grid cell (linear interpolation errs most between nodes)
over the whole D range for |β| ≤ 0.9999, compare

- the LUT's colour for blackbody content, ``lut.apply(X_j(1), D)`` (linear in ln D), with
- the directly integrated ``planck_rgb(T / D)``.

Both are scaled by the same factor 0.5 / max(Y_direct, FLOOR · Y(T)) and compared in CIELAB
(D65, Y_n = 1) with CIE ΔE2000 (see ``addon/core/lut.py``, "Accuracy and table size").
Uses colour-science (development dependency only).

Run from the repository root::

    .venv/bin/python benchmarks/measure_lut_size.py [--space 'Linear Rec.709'] [--quick]
"""

from __future__ import annotations

import argparse
import time

import colour
import numpy as np

from starbow.addon.core import colorspaces, lut

FLOOR = 1e-4
D65 = np.array([0.3127, 0.3290])


def delta_e_normalised(rgb_test, rgb_ref, y_rest, working_space, floor=FLOOR):
    """ΔE2000 of two linear RGB colours (..., 3), both scaled so the reference has Y = 0.5.

    The scale is 0.5 / max(Y_ref, floor · y_rest): below ``floor`` times the emitter's rest
    luminance the comparison is made at that fixed exposure instead.
    """
    m = colorspaces.rgb_to_xyz_matrix(working_space)
    xyz_ref = rgb_ref @ m.T
    xyz_test = rgb_test @ m.T
    s = 0.5 / np.maximum(xyz_ref[..., 1], floor * y_rest)
    lab_ref = colour.XYZ_to_Lab(xyz_ref * s[..., None], D65)
    lab_test = colour.XYZ_to_Lab(xyz_test * s[..., None], D65)
    return colour.delta_E(lab_ref, lab_test, method="CIE 2000")


def worst_delta_e(size, temperatures, working_space, floor=FLOOR, fractions=(0.25, 0.5, 0.75)):
    """Worst ΔE2000 over the temperatures and in-cell points of every grid cell."""
    table = lut.build_lut(temperatures, working_space, size=size)
    worst = (-1.0, None, None)
    for j, t in enumerate(table.temperatures):
        ln_d = (table.log_d[:-1, None] + np.asarray(fractions)[None, :] * table.log_d_step).ravel()
        d = np.exp(ln_d)
        rest = table.rest_rgb[j]
        content = np.zeros((table.n_basis, 1, 3))
        content[j, 0] = rest
        got = table.apply(content, d)
        ref = colorspaces.planck_rgb(t / d, working_space)
        y_rest = float(rest @ table.luminance)
        de = delta_e_normalised(got, ref, y_rest, working_space, floor)
        k = int(np.argmax(de))
        if de[k] > worst[0]:
            worst = (float(de[k]), float(t), float(d[k]))
    return worst


def conditioning_table(temperatures=(1000, 1010, 1100, 1500, 1900, 2000, 2130, 2500, 6500, 40000)):
    """Print X_c(T)/Y(T) per working space: the denominators of the per-channel ratio."""
    print("\nX_c(1)/Y(1) of Planck(T) (flagged when <= CHANNEL_FLOOR = %g):" % lut.CHANNEL_FLOOR)
    for ws in colorspaces.WORKING_SPACES:
        print(f"  {ws}")
        rgb = colorspaces.planck_rgb(np.asarray(temperatures, float), ws)
        rel = rgb / (rgb @ colorspaces.luminance_weights(ws))[:, None]
        for t, r in zip(temperatures, rel):
            flag = "".join("RGB"[c] for c in range(3) if r[c] <= lut.CHANNEL_FLOOR)
            print(f"    {t:6d} K  R {r[0]:+.4f}  G {r[1]:+.4f}  B {r[2]:+.5f}  {flag}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--space", default="Linear Rec.709", choices=colorspaces.WORKING_SPACES)
    ap.add_argument("--quick", action="store_true", help="fewer temperatures and sizes")
    args = ap.parse_args()

    n_t = 9 if args.quick else 33
    temps = np.geomspace(lut.T_MIN, lut.T_MAX, n_t)
    sizes = [513, 1025, 2049] if args.quick else [257, 513, 1025, 1537, 1793, 2049, 3073, 4097]
    d_min, d_max = lut.d_range()
    print(f"working space {args.space!r}; D in [{d_min:.6g}, {d_max:.6g}] (|beta| <= "
          f"{lut.DEFAULT_BETA_MAX}); {n_t} temperatures in [1000, 40000] K; DEFAULT_SIZE = "
          f"{lut.DEFAULT_SIZE}")
    print(f"{'size':>6}  {'worst dE2000':>12}  {'at T (K)':>9}  {'at D':>9}  "
          f"{'floor 1e-6':>10}  {'time (s)':>8}")
    for size in sizes:
        t0 = time.perf_counter()
        de, t, d = worst_delta_e(size, temps, args.space)
        de6, _, _ = worst_delta_e(size, temps, args.space, floor=1e-6)
        ok = "ok" if de < 0.1 else ""
        print(f"{size:6d}  {de:12.4f}  {t:9.1f}  {d:9.4f}  {de6:10.4f}  "
              f"{time.perf_counter() - t0:8.1f}  {ok}")
    conditioning_table()


if __name__ == "__main__":
    main()
