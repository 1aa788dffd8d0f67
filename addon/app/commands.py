# SPDX-License-Identifier: GPL-3.0-or-later
"""What the ``starbow`` subcommands do, once :mod:`.cli` has parsed their arguments.

Every value is checked (:mod:`..core.settings`) before bpy is imported, so bad input fails
fast with one line and no file; the Blender modules are imported when a command first needs
them (they import bpy, which takes seconds).
"""

from __future__ import annotations

import os
import runpy
import sys

from ..core.blendfile import check_blend
from ..core.errors import StarbowError, os_reason
from ..core.frame_files import clean_stale_temporaries, plan_frame
from ..core.progress import ProgressLine
from ..core.settings import check_output, frame_list, frame_path, settings_from_args
from . import interrupt
from .session import check_scene, missing_files, open_blend, start_bpy


def run(args):
    """``starbow bake`` and ``starbow render``."""
    render = args.command == "render"
    settings = settings_from_args(args)  # every value checked here, before bpy
    blend = check_blend(args.blend)
    output = check_output(args.output, exts=(".png", ".exr") if render else (".exr",))
    frames_arg = getattr(args, "frames", None)
    if render and frames_arg and frames_arg[0] != frames_arg[1] and "#" not in output:
        raise StarbowError("rendering several frames needs #### in --output to number them, "
                           "e.g. --output out/frame_####.png")
    if render and args.scheduler:
        from . import farm  # imports Dask only for --scheduler

        interrupt.install_client()
        return farm.render_distributed(args, settings, blend, output)
    scene = open_blend(blend)
    interrupt.install()  # from here on Ctrl-C / SIGTERM stop even a render in progress, at once
    # Blender glue: imports bpy (started by open_blend).
    from ..blender import camera_bridge, pipeline, shot

    camera_bridge.camera_model(scene, camera_bridge.camera_object(scene))
    frames = frame_list(frames_arg, args.frame, scene.frame_current)
    # One plan for the shot, before anything renders: method, capture, face size (a bake
    # always makes a map).
    plan = shot.plan_shot(scene, frames, settings) if render else None
    check_scene(scene, settings, method=plan.method if render else "cubemap")  # engine, cache
    for w in missing_files():
        sys.stderr.write(f"starbow: warning: {w}\n")
    if frames_arg and (frames[0] < scene.frame_start or frames[-1] > scene.frame_end) \
            and animated(scene):
        sys.stderr.write(f"starbow: warning: frames {frames[0]}-{frames[-1]} reach outside the "
                         f"scene's frame range {scene.frame_start}-{scene.frame_end}: its "
                         "animation holds (or extrapolates) its end keys there\n")
    prog = ProgressLine(len(frames))
    if not render:
        rmap = pipeline.bake_frame(scene, frames[0], settings, progress=prog)
        try:
            os.makedirs(os.path.dirname(output), exist_ok=True)  # check_output allows a new one
            rmap.save(output)
        except OSError as e:
            raise StarbowError(f"cannot write {output} ({os_reason(e)})") from None
        for w in rmap.info.get("warnings", ()):
            sys.stderr.write(f"starbow: warning: {w}\n")
        prog.step_done(f"wrote {output} ({rmap.width}×{rmap.height}, bases "
                       f"{', '.join(f'{t:.0f} K' for t in rmap.temperatures)})")
        return 0
    prog.note(plan.describe())
    for w in plan.warnings:
        sys.stderr.write(f"starbow: warning: {w}\n")
    skip = getattr(args, "skip_existing", False) or getattr(args, "placeholders", False)
    holders = getattr(args, "placeholders", False)
    for folder in sorted({os.path.dirname(frame_path(output, f)) for f in frames}):
        for t in clean_stale_temporaries(folder):
            sys.stderr.write(f"starbow: removed the abandoned temporary {t}\n")
    for f in frames:
        path = frame_path(output, f)
        action, claim = plan_frame(path, skip_existing=skip, placeholders=holders)
        if action == "skip":
            prog.step_done(f"frame {f}: skipped, {claim} ({path})")
            continue
        try:
            res = pipeline.render_frame(scene, f, path, settings, progress=prog, plan=plan)
        finally:
            if claim is not None:
                claim.release()
        for w in res.warnings:
            sys.stderr.write(f"starbow: warning: {w}\n")
        prog.step_done(res.message())
    return 0


def animated(scene):
    """True when anything in the open file is animated or driven (see
    :func:`..blender.cache.scene_is_static`)."""
    from ..blender import cache  # Blender glue: bpy, started by open_blend

    return not cache.scene_is_static(scene)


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
    try:
        from . import demo  # imports matplotlib and PIL only for the demo
    except ModuleNotFoundError as e:
        if e.name != f"{__package__}.demo":
            raise
        # The extension's zip leaves the demo out, with the sample scenes it needs.
        raise StarbowError("the demo is not part of the extension: run it from a Starbow "
                           "checkout") from None

    return demo.main(args.output_dir, quick=args.quick)
