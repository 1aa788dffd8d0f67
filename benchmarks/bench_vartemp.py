# SPDX-License-Identifier: GPL-3.0-or-later
"""Accuracy of the varying-temperature Planck table (addon/core/vartemp.py) and the error of
shifting bounced light from a varying emitter as one basis temperature.

    PYTHONPATH=.. python benchmarks/bench_vartemp.py

Prints (1) per table size: the worst relative luminance error and the worst u'v' error of
PlanckTable.apply against planck_xyz(T/D) integrated directly, over 200 rest temperatures in
[1000, 40000] K and 400 values of D over the whole |β| ≤ 0.9999 range, where the observed
luminance is at least 1e-4 of the rest luminance; (2) the nearest-basis error table.
"""

import numpy as np

from starbow.addon.core import colorspaces, lut, spectra, vartemp


def uv(xyz):
    den = xyz[..., 0] + 15 * xyz[..., 1] + 3 * xyz[..., 2]
    return np.stack([4 * xyz[..., 0] / den, 9 * xyz[..., 1] / den], axis=-1)


def table_accuracy(size):
    table = vartemp.build_planck_table(size=size)
    m = colorspaces.xyz_to_rgb_matrix("Linear Rec.709")
    minv = np.linalg.inv(m)
    t = np.geomspace(lut.T_MIN, lut.T_MAX, 200)
    d_min, d_max = lut.d_range(lut.DEFAULT_BETA_MAX)
    d = np.geomspace(d_min * lut.D_MARGIN, d_max / lut.D_MARGIN, 400)  # |β| ≤ 0.9999
    tt, dd = np.meshgrid(t, d, indexing="ij")
    rest = spectra.planck_xyz(tt)
    c = rest @ m.T
    a = (c @ table.luminance) * np.log(tt)
    out = table.apply(c, a, dd) @ minv.T
    ref = spectra.planck_xyz(tt / dd)
    keep = ref[..., 1] >= 1e-4 * rest[..., 1]
    out, ref = out[keep], ref[keep]
    dy = np.abs(out[..., 1] / ref[..., 1] - 1)
    duv = np.linalg.norm(uv(out) - uv(ref), axis=-1)
    return float(dy.max()), float(duv.max())


def main():
    print("size   max|dY/Y|   max du'v'")
    for size in (513, 1025, 2049, 4097):
        dy, duv = table_accuracy(size)
        print(f"{size:5d}  {dy:9.2e}  {duv:9.2e}")
    print()
    print("bounced light of a varying emitter shifted as one basis (uniform in ln T over the "
          "bin, basis at its geometric mean): median/max over D for |β| ≤ β")
    print("bin (K)          β     median du'v'  max du'v'  median |dY/Y|  max |dY/Y|")
    for lo, hi in ((2500, 10000), (2500, 5000), (5000, 10000), (2500, 3536), (3536, 5000),
                   (5000, 7071), (7071, 10000)):
        ts = np.geomspace(lo, hi, 64)
        w = np.ones_like(ts)
        tb = float(np.sqrt(lo * hi))
        for beta in (0.3, 0.9):
            g = 1 / np.sqrt(1 - beta * beta)
            d = g * (1 - beta * np.linspace(-1, 1, 201))
            duv, dy = vartemp.nearest_basis_error(ts, w, tb, d)
            print(f"{lo:5d}-{hi:<6d}  {beta:4.1f}  {np.median(duv):12.4f}  {duv.max():9.4f}  "
                  f"{np.median(np.abs(dy)):13.4f}  {np.abs(dy).max():10.4f}")


if __name__ == "__main__":
    main()
