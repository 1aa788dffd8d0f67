"""Cost and bounce error of the capture of driven Blackbody temperatures (addon/blender/varying.py).

Run: ``PYTHONPATH=<parent of starbow> .venv/bin/python benchmarks/bench_vartemp_capture.py
[--face 32] [--samples 16] [--repeats 3]``.

Scene: the lava sphere of tests/test_varying_temperature.py (radius 20 around the camera,
T = 2500…10000 K by a Map Range of the surface position; ``tests/support/spectral_scenes.py``)
and a grey diffuse wall in front of the camera that only the sphere lights.

1. **Cost**: the cube capture of that scene against the same scene with a constant Blackbody
   (6250 K: the Map Range unlinked), median wall time of ``--repeats`` captures after a warm-up,
   side by side, and their ratio; the same for the Cycles equirect capture.
2. **Bounce error**: the wall's light is all bounced.  The reference is the same sphere cut into
   32 latitude bands, each a constant-temperature Blackbody at its band's temperature (exact
   per band: the constant-temperature separation), so only the within-band spread (±117 K)
   remains.  Both maps go through the numpy lens (remap.relativistic_image) for an
   equirectangular observer at β = 0.3 and 0.9 along x, y and z; the wall's pixels are
   compared (median and 95th percentile of Δu'v' and of the relative luminance error).
"""

import argparse
import math
import os
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, os.pardir, "tests"))  # the tests' support package

import bpy  # noqa: E402

from starbow.addon.blender import capture  # noqa: E402
from starbow.addon.core import colorspaces, lut, optics, remap, vartemp  # noqa: E402
from starbow.addon.core.camera import CameraModel  # noqa: E402
from support.spectral_scenes import T_HI, T_LO, lava_scene  # noqa: E402

BANDS = 32


def add_wall():
    bpy.ops.mesh.primitive_plane_add(size=12, location=(3, 0, 0), rotation=(0, math.pi / 2, 0))
    wall = bpy.context.object
    mat = bpy.data.materials.new("grey")
    diffuse = mat.node_tree.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    mat.node_tree.links.new(diffuse.outputs[0],
                            mat.node_tree.nodes["Material Output"].inputs["Surface"])
    wall.data.materials.append(mat)


def wall_scene(kind):
    sc, cam = lava_scene()
    ob = bpy.data.objects["lava"]
    if kind == "constant":
        nt = ob.data.materials[0].node_tree
        sock = nt.nodes["Blackbody"].inputs["Temperature"]
        for lk in list(sock.links):
            nt.links.remove(lk)
        sock.default_value = 0.5 * (T_LO + T_HI)
    elif kind == "bands":
        ob.data.materials.clear()
        import scene_kit
        for k in range(BANDS):
            z = -1 + (k + 0.5) * 2 / BANDS
            t = T_LO + (T_HI - T_LO) * (z + 1) / 2
            ob.data.materials.append(scene_kit.emission_material(f"band{k}", t))
        for p in ob.data.polygons:
            z = p.center.z / p.center.length
            p.material_index = min(BANDS - 1, int((z + 1) / 2 * BANDS))
    add_wall()
    sc.frame_set(1)
    return sc


def timed(sc, args, method):
    times = []
    for k in range(args.repeats + 1):
        t0 = time.perf_counter()
        capture.capture_radiance_map(sc, face_size=args.face, samples=args.samples,
                                     method=method)
        if k:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def uv(xyz):
    d = xyz[..., 0] + 15 * xyz[..., 1] + 3 * xyz[..., 2]
    return np.stack([4 * xyz[..., 0] / d, 9 * xyz[..., 1] / d], axis=-1)


def observe(rmap, camera, beta, table):
    lt = lut.build_lut(rmap.temperatures)
    return remap.relativistic_image(list(rmap.basis), camera, beta, lt, varying=rmap.varying,
                                    table=table)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--face", type=int, default=32)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    print(f"cost (face {args.face}, {args.samples} samples, median of {args.repeats}):")
    print("method    constant T (s)  driven T (s)  ratio")
    for method in ("cube", "equirect"):
        t_const = timed(wall_scene("constant"), args, method)
        t_var = timed(wall_scene("varying"), args, method)
        print(f"{method:8s}  {t_const:14.3f}  {t_var:12.3f}  {t_var / t_const:5.2f}")

    samples = max(args.samples, 64)
    var = capture.capture_radiance_map(wall_scene("varying"), face_size=args.face,
                                       samples=samples)
    ref = capture.capture_radiance_map(wall_scene("bands"), face_size=args.face,
                                       samples=samples)
    print(f"\nbounce error (wall lit by the driven sphere, {samples} samples): the map's bases "
          f"{var.temperatures}; warning: {[w for w in var.info['warnings'] if 'lava' in w]}")
    table = vartemp.build_planck_table()
    camera = CameraModel(128, 64, projection="EQUIRECT")
    m = np.linalg.inv(colorspaces.xyz_to_rgb_matrix("Linear Rec.709"))
    print("beta              median du'v'  p95 du'v'  median |dY/Y|  p95 |dY/Y|")
    for beta in ((0, 0, 0), (0.3, 0, 0), (0, 0.3, 0), (0, 0, 0.3), (0.9, 0, 0), (0, 0.9, 0),
                 (0, 0, 0.9), (-0.9, 0, 0)):
        d_obs = camera.world_directions()
        d_rest = optics.obs_to_rest(d_obs, beta) if any(beta) else d_obs
        x = np.maximum(d_rest[..., 0], 1e-9)
        wall = (d_rest[..., 0] > 0.3) & (np.abs(d_rest[..., 1] / x) < 1.6) & \
            (np.abs(d_rest[..., 2] / x) < 1.6)
        a = observe(var, camera, beta, table)[wall] @ m.T
        b = observe(ref, camera, beta, table)[wall] @ m.T
        ok = b[:, 1] > 1e-6 * np.abs(b[:, 1]).max()
        duv = np.linalg.norm(uv(a[ok]) - uv(b[ok]), axis=-1)
        dy = np.abs(a[ok, 1] / b[ok, 1] - 1)
        print(f"{str(beta):16s}  {np.median(duv):12.4f}  {np.percentile(duv, 95):9.4f}  "
              f"{np.median(dy):13.4f}  {np.percentile(dy, 95):10.4f}")


if __name__ == "__main__":
    main()
