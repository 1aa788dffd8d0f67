"""A 360° equirectangular view (for VR video) from inside the seed's tunnel, moving at β = 0.9.

The tunnel is :mod:`tunnel`'s; the camera sits halfway down it (y = 20 of 40), moving toward the
10 000 K far end (+Y) at β = 0.9, and is a panoramic camera (``type = 'PANO'``,
``panorama_type = 'EQUIRECTANGULAR'``) with a 2:1 output (default 1024 × 512): the direction of
motion is at the image centre, straight behind at the left and right edges, up at the top.
Starbow renders equirectangular output cameras the same way as perspective ones (the lens only
needs a viewing direction per pixel).  ``--scene penrose_terrell`` makes the same camera from
:mod:`penrose_terrell` instead (the camera at the origin, moving along +X at β = 0.9).

What to look at: the whole rest-frame sky is squeezed toward the direction of motion.  The
camera sits in the plane of a 3 500 K ring, at 90° to the motion in the rest frame (at ±90° of
longitude in the picture at rest); moving, that ring is seen at 25.8° from the direction of
motion (cos θ = β), where D = 1/γ = 0.44 makes it white (3 500 K / D = 8 000 K).  The far end
shrinks, turns blue and brightens (D = γ (1 − β) = 0.23 forward); the rest-frame half of the
tunnel behind the camera swells to fill 95 % of the sky ((1 + β)/2), red (D up to γ (1 + β) =
4.36) and dim.  In the Penrose–Terrell variant every sphere along the equator stays round.

Build it with::

    .venv/bin/starbow python sample_scenes/vr360.py --output out/vr360.blend
    .venv/bin/starbow render out/vr360.blend --output out/vr360.png

(For a VR player the image is a standard monoscopic equirectangular frame; an animation made
this way, e.g. :mod:`flythrough` with this camera, is a 360° video.)
"""

import math
import os
import sys

if (_HERE := os.path.dirname(os.path.abspath(__file__))) not in sys.path:
    sys.path.insert(0, _HERE)  # for its siblings, also when imported as a package module (demo)
import penrose_terrell  # noqa: E402
import scene_kit  # noqa: E402
import tunnel  # noqa: E402

BETA = 0.9


def make_equirect(cam):
    """Turn ``cam`` into a full-sphere equirectangular panoramic camera (Blender 5)."""
    data = cam.data
    data.type = "PANO"
    data.panorama_type = "EQUIRECTANGULAR"
    data.latitude_min, data.latitude_max = -math.pi / 2, math.pi / 2
    data.longitude_min, data.longitude_max = -math.pi, math.pi
    return cam


def build(path=None, *, resolution=(1024, 512), samples=8, beta=BETA, scene="tunnel"):
    """Build the 360° variant of ``scene`` ('tunnel' or 'penrose_terrell'); save it to ``path``.

    ``resolution`` should be 2:1 (a full equirectangular frame).
    """
    w, h = resolution
    if w != 2 * h:
        raise ValueError(f"an equirectangular frame is 2:1, got {w}×{h}")
    if scene == "tunnel":
        sc = tunnel.build(None, resolution=resolution, samples=samples, beta=beta)
        sc.camera.location = (0.0, tunnel.LENGTH / 2, 0.0)
    elif scene == "penrose_terrell":
        sc = penrose_terrell.build(None, resolution=resolution, samples=samples, beta=beta)
    else:
        raise ValueError(f"unknown scene {scene!r}: use 'tunnel' or 'penrose_terrell'")
    sc.name = f"{sc.name} 360"
    make_equirect(sc.camera)
    scene_kit.save(path)
    return sc


def main(argv=None):
    p = scene_kit.scene_parser(__doc__, resolution=(1024, 512),
                               resolution_help="width and height in pixels, 2:1")
    p.add_argument("--beta", type=float, default=BETA)
    p.add_argument("--scene", choices=("tunnel", "penrose_terrell"), default="tunnel")
    a = p.parse_args(argv)
    build(a.output, resolution=tuple(a.resolution), samples=a.samples, beta=a.beta,
          scene=a.scene)
    print(f"saved {a.output}")


if __name__ == "__main__":
    main(sys.argv[1:])
