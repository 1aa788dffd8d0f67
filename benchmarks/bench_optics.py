"""Time aberration + Doppler factor for every pixel of a 1920×1080 view.

Run: ``.venv/bin/python benchmarks/bench_optics.py``.  Aim (issue 2): ≤ 100 ms on 2 cores.
"""

import numpy as np

from _util import median_time
from starbow.addon.core import camera, optics


def main():
    cam = camera.CameraModel(1920, 1080, lens=35.0)
    d = cam.world_directions()
    beta = np.array([0.3, -0.5, 0.7])

    def both():
        optics.observer_to_rest(d, beta)

    t_ab = median_time(lambda: optics.obs_to_rest(d, beta))
    t_d = median_time(lambda: optics.doppler_factor(d, beta))
    t_both = median_time(both)
    print(f"1920x1080 directions, beta = {beta.tolist()}, median of 7")
    print(f"  aberration obs->rest : {t_ab * 1e3:7.1f} ms")
    print(f"  Doppler factor       : {t_d * 1e3:7.1f} ms")
    print(f"  both (observer_to_rest): {t_both * 1e3:7.1f} ms   (aim <= 100 ms)")


if __name__ == "__main__":
    main()
