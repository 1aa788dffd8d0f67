# SPDX-License-Identifier: GPL-3.0-or-later
"""What the moving-object model approximates, measured (docs/physics.md, "Objects that move").

    .venv/bin/python benchmarks/moving_approximations.py [--bounce-only] [--json OUT]

1. **Light a moving emitter casts on others** keeps the emitter's rest spectrum (its shift is
   applied to what the camera sees of the emitter itself, not to its light on other surfaces).
   Exactly, the light leaving toward a surface along k is Planck(T/D_e(k)), D_e = γ(1 − β·k),
   brightness included.  Printed per speed and direction of k (toward the motion, abeam in S,
   against it): the error of the rest spectrum against the exact one, Δu'v' and the luminance
   ratio (pure numpy: Planck integrated at 1 nm against the CIE 1931 2° functions).
2. **Antialiased edges** (Blender, Cycles): the mean ln D_e of the moving objects in a pixel is
   applied to all of that pixel's light.  Exact where the moving object covers the pixel or
   what it leaves uncovered is dark; against a bright static background the background's share
   of an edge pixel is shifted too.  Measured on a 6000 K sphere passing abeam at β = 0.9 in
   front of a 6000 K backdrop (camera at rest, the default 1.5 px pixel filter): the exact edge
   pixel is the static part (a render with the sphere as a holdout) plus the moving part
   shifted alone; printed: the edge pixels' median and worst relative error, and how many
   pixels are edges.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile

import numpy as np

from starbow.addon.core import spectra

T = 6000.0


def uv(xyz):
    d = xyz[..., 0] + 15 * xyz[..., 1] + 3 * xyz[..., 2]
    return np.stack([4 * xyz[..., 0] / d, 9 * xyz[..., 1] / d], axis=-1)


def bounce_table():
    rows = []
    for beta in (0.1, 0.3, 0.5, 0.9):
        g = 1 / math.sqrt(1 - beta * beta)
        for name, cos in (("toward the motion", 1.0), ("abeam in S", 0.0),
                          ("against the motion", -1.0)):
            d_e = g * (1 - beta * cos)
            rest = spectra.planck_xyz(T)
            exact = spectra.planck_xyz(T / d_e)
            rows.append(dict(beta=beta, direction=name, d_e=d_e,
                             duv=float(np.linalg.norm(uv(rest) - uv(exact))),
                             luminance_ratio=float(rest[1] / exact[1])))
    return rows


def edge_error(tmp):
    import bpy

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir,
                                    "sample_scenes"))
    import scene_kit
    from starbow.addon import registration
    from starbow.addon.blender import moving, scene_state
    from starbow.addon.core import lut as lut_mod
    from starbow.addon.core import exr

    registration.register()
    w, h = 96, 64
    sc = scene_kit.fresh_scene(engine="CYCLES", samples=16, resolution=(w, h),
                               adaptive_sampling=False, factory_settings=True)
    cam = scene_kit.add_camera(rotation=(math.pi / 2, 0.0, -math.pi / 2))
    cam.data.lens, cam.data.sensor_width = 30.0, 36.0

    def emitter(ob):
        ob.data.materials.append(scene_kit.emission_material(ob.name, T))

    beta = (0.0, 0.9, 0.0)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=1.0,
                                         location=(6.0, 5.4, 0.0))
    ball = bpy.context.active_object
    ball.name = "Ball"
    emitter(ball)
    ball.starbow.velocity = beta
    bpy.ops.mesh.primitive_plane_add(size=40.0, location=(12.0, 0.0, 0.0),
                                     rotation=(0.0, math.pi / 2, 0.0))
    wall = bpy.context.active_object
    wall.name = "Backdrop"
    emitter(wall)
    vl = sc.view_layers[0]
    movers, warnings = moving.moving_objects(sc, vl, 1)

    def render(name, holdout=False, border=None):
        path = os.path.join(tmp, f"{name}.exr")
        with scene_state.Changes() as ch:
            mc = moving.MotionCapture(ch, sc, vl, movers, (0, 0, 0), 1e-3, warnings)
            scene_state.render_settings(ch, sc, "CYCLES", 16, w, h, path)
            if holdout:
                ch.set(ball, "is_holdout", True)
            if border is not None:
                r = sc.render
                ch.set(r, "use_border", True)
                ch.set(r, "use_crop_to_border", False)
                for k, v in zip(("border_min_x", "border_max_x", "border_min_y", "border_max_y"),
                                border):
                    ch.set(r, k, v)
            assert "FINISHED" in bpy.ops.render.render(write_still=True, scene=sc.name)
            names = mc.aov_names
        channels, _ = exr.read_exr(path)
        passes = exr.group_passes(channels)
        rgb = passes[f"{vl.name}.Combined"][..., :3].astype(np.float64)
        ld = [passes[f"{vl.name}.{n}"][..., 0].astype(np.float64) for n in names]
        return rgb, ld

    full, (a, m) = render("full")
    static, _ = render("holdout", holdout=True)
    moving_part = full - static
    lut = lut_mod.build_lut([T])
    mean = np.where(m > 1e-4, a / np.maximum(m, 1e-4), 0.0)
    d_e = np.exp(mean)
    ratio = lut.lookup(d_e, 0)  # X(T/D)/X(T), the Planck ratio of the 6000 K basis
    exact = static + moving_part * ratio
    starbow = full * ratio
    edge = (m > 0.02) & (m < 0.98)
    rel = np.abs(starbow - exact).sum(-1) / np.maximum(np.abs(exact).sum(-1), 1e-9)
    inner = m >= 0.98
    return dict(edge_pixels=int(edge.sum()), covered_pixels=int(inner.sum()),
                edge_median=float(np.median(rel[edge])), edge_worst=float(rel[edge].max()),
                inner_worst=float(rel[inner].max()))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bounce-only", action="store_true")
    p.add_argument("--json")
    args = p.parse_args(argv)
    out = {"bounce": bounce_table()}
    print("1. light a moving 6000 K emitter casts on others: rest spectrum vs exact")
    print(f"{'β':>5} {'direction':<20} {'D_e':>6} {'Δu′v′':>8} {'Y rest/exact':>13}")
    for r in out["bounce"]:
        print(f"{r['beta']:>5} {r['direction']:<20} {r['d_e']:6.3f} {r['duv']:8.4f} "
              f"{r['luminance_ratio']:13.3f}")
    if not args.bounce_only:
        with tempfile.TemporaryDirectory() as tmp:
            out["edges"] = edge_error(tmp)
        e = out["edges"]
        print("2. antialiased edges against a bright backdrop (β = 0.9 abeam, 6000 K both):")
        print(f"   {e['edge_pixels']} edge pixels: median {e['edge_median']:.3f}, worst "
              f"{e['edge_worst']:.3f} relative error; covered pixels worst {e['inner_worst']:.2e}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
