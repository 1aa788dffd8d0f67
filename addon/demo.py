# SPDX-License-Identifier: GPL-3.0-or-later
"""The main job (``starbow demo``): the sample scenes rendered into ``out/``.

Development-side only (it needs the repository's ``sample_scenes/`` and matplotlib); the
extension itself never runs it.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
import time
from pathlib import Path

from .core.errors import StarbowError
from .progress import ProgressLine

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "sample_scenes"

FIG3_PANELS = (
    ("a", "(a) at rest, β = 0", dict(velocity=(0.0, 0.0, 0.0), effects="geometry")),
    ("b", "(b) aberration only, β = 0.6", dict(effects="geometry")),
    ("c", "(c) + Doppler shift", dict(effects="doppler")),
    ("d", "(d) + searchlight, intensity × 0.1", dict(effects="all", exposure=math.log2(0.1))),
)


def load_scene_module(name):
    path = SCENES / f"{name}.py"
    if not path.is_file():
        raise StarbowError(f"sample scene script not found: {path} (run from a Starbow checkout)")
    spec = importlib.util.spec_from_file_location(f"starbow_sample_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def fig3(out_dir, *, quick=False, progress=None):
    """Render the seed's Fig. 3 on the tunnel scene; return the paths written."""
    from .blender import pipeline
    from .commands import start_bpy

    start_bpy()
    tunnel = load_scene_module("tunnel")
    res = (320, 180) if quick else (640, 360)
    face = 256 if quick else 512
    blend = out_dir / "tunnel.blend"
    scene = tunnel.build(str(blend), resolution=res, samples=4 if quick else 8)
    paths = []
    for key, _, kw in FIG3_PANELS:
        path = str(out_dir / f"fig3_{key}.png")
        settings = pipeline.FrameSettings(face_size=face, cache_dir=str(out_dir / "cache"), **kw)
        pipeline.render_frame(scene, scene.frame_current, path, settings, progress=progress)
        paths.append(path)
        if progress:
            progress.step_done(f"tunnel Fig. 3{key} → {path}")
    sheet = out_dir / "fig3_tunnel.png"
    contact_sheet(paths, [p[1] for p in FIG3_PANELS], sheet,
                  "The tunnel (3 500 K, 5 900 K, 10 000 K) seen moving toward its end at β = 0.6")
    return [*paths, str(sheet)]


def contact_sheet(paths, captions, output, title):
    """Lay out images in a 2-column grid with captions (matplotlib), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    imgs = [mpimg.imread(p) for p in paths]
    h, w = imgs[0].shape[:2]
    cols = 2
    rows = math.ceil(len(imgs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * w / 100, rows * h / 100 + 0.6),
                             dpi=100, squeeze=False, layout="constrained")
    for ax in axes.flat:
        ax.axis("off")
    for ax, img, cap in zip(axes.flat, imgs, captions):
        ax.imshow(img)
        ax.set_title(cap, fontsize=10)
    fig.suptitle(title, fontsize=11)
    tmp = str(output) + ".tmp.png"
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, output)


def main(out_dir="out", *, quick=False):
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    prog = ProgressLine(len(FIG3_PANELS))
    written = fig3(out, quick=quick, progress=prog)
    sys.stderr.write(f"starbow: demo done in {time.perf_counter() - t0:.0f} s; wrote\n")
    for p in written:
        sys.stderr.write(f"  {p}\n")
    return 0
