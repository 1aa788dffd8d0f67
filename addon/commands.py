# SPDX-License-Identifier: GPL-3.0-or-later
"""What the ``starbow`` subcommands do, once :mod:`.cli` has checked their arguments."""

from __future__ import annotations

import os
import runpy
import sys

from .cli import check_blend, check_method, check_output, check_velocity
from .core.errors import StarbowError
from .progress import ProgressLine


def start_bpy():
    """Import bpy, keep Blender's console chatter quiet, and register the add-on (idempotent)."""
    import bpy  # noqa: F401

    from .. import register
    from .blender import quiet

    quiet.ENABLED[0] = True
    if not hasattr(bpy.types.Object, "starbow"):
        register()
    return bpy


def open_blend(path):
    """Load ``path`` as the current file (the add-on registered first, so drivers see it)."""
    bpy = start_bpy()
    from .blender.quiet import quiet_blender

    from .blender import capture

    try:
        with quiet_blender():
            bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
    except RuntimeError as e:
        msg = str(e).strip().splitlines()[-1] if str(e).strip() else "unknown error"
        raise StarbowError(f"cannot open {path}: {msg}") from None
    # Nothing but Starbow changes this file's content from here on: key the cache by the file.
    capture.FILE_BACKED[0] = os.path.abspath(bpy.data.filepath)
    return bpy.context.scene


def _settings(args):
    from .blender.pipeline import FrameSettings

    return FrameSettings(
        velocity=tuple(args.velocity) if getattr(args, "velocity", None) else None,
        method=getattr(args, "method", "cubemap"),
        capture=getattr(args, "capture", None),
        engine=args.engine,
        face_size=args.face_size,
        samples=args.samples,
        effects=getattr(args, "effects", None),
        exposure=getattr(args, "exposure", None),
    )


def _frames(args, scene):
    if getattr(args, "frames", None):
        return list(range(args.frames[0], args.frames[1] + 1))
    if args.frame is not None:
        return [args.frame]
    return [scene.frame_current]


def run(args):
    """``starbow bake`` and ``starbow render``."""
    render = args.command == "render"
    if render:
        args.velocity = check_velocity(args.velocity)
        check_method(args.method, args.capture, args.face_size)
    blend = check_blend(args.blend)
    output = check_output(args.output, exts=(".png", ".exr") if render else (".exr",))
    if render and getattr(args, "frames", None) and args.frames[0] != args.frames[1] \
            and "#" not in output:
        raise StarbowError("rendering several frames needs #### in --output to number them, "
                           "e.g. --output out/frame_####.png")
    if render and args.scheduler:
        from . import farm

        return farm.render_distributed(args, blend, output)
    scene = open_blend(blend)
    from .blender import camera_bridge, pipeline

    camera_bridge.camera_object(scene)
    pipeline.resolve_engine(scene, _settings(args))
    frames = _frames(args, scene)
    settings = _settings(args)
    prog = ProgressLine(len(frames))
    if not render:
        rmap = pipeline.bake_frame(scene, frames[0], settings, progress=prog)
        try:
            rmap.save(output)
        except OSError as e:
            raise StarbowError(f"cannot write {output}: {e.strerror or e}") from None
        prog.step_done(f"wrote {output} ({rmap.width}×{rmap.height}, bases "
                       f"{', '.join(f'{t:.0f} K' for t in rmap.temperatures)})")
        return 0
    for f in frames:
        path = pipeline.frame_path(output, f)
        res = pipeline.render_frame(scene, f, path, settings, progress=prog)
        for w in res.warnings:
            sys.stderr.write(f"starbow: warning: {w}\n")
        prog.step_done(f"frame {f}: β = ({', '.join(f'{b + 0.0:.4f}' for b in res.beta)}), "
                       f"γ = {res.gamma:.4f} → {path} ({res.timings['total']:.1f} s"
                       f"{', cached map' if res.cache_hit else ''})")
    return 0


def run_python(script, argv):
    """``starbow python SCRIPT [ARGS…]``: the bpy-module twin of ``blender -b --python``."""
    if not os.path.isfile(script):
        raise StarbowError(f"no such script: {script}")
    start_bpy()
    if argv and argv[0] == "--":
        argv = argv[1:]
    old = sys.argv
    sys.argv = [script, *argv]
    sys.path.insert(0, os.path.dirname(os.path.abspath(script)))
    try:
        runpy.run_path(script, run_name="__main__")
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = old
    return 0


def run_demo(args):
    """The main job: the sample scenes' renders in ``out/`` (see sample_scenes/)."""
    from . import demo

    return demo.main(args.output_dir, quick=args.quick)
