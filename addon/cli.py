# SPDX-License-Identifier: GPL-3.0-or-later
"""The ``starbow`` command line.

Arguments are checked before bpy is imported, so bad input fails fast with one line on stderr
and exit status 2, and no output file is created.  Blender's own console chatter is kept out of
the way; Starbow prints one progress line per step on stderr.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys

from .core.errors import StarbowError

EXIT_USAGE = 2

COMMANDS_HELP = """\
commands:
  check     print the public physics checks of DESIGN.md, computed by the optics core
  bake      render the radiance map (six cube faces → equirectangular multilayer EXR)
  render    render what the moving camera sees (one frame or an animation)
  python    run a Python script in a bpy session with the add-on enabled
  demo      the main job: render the sample scenes into out/
"""


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {v}")
    return v


def _finite_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def parse_frames(text):
    """``"7"`` → (7, 7); ``"1-48"`` → (1, 48)."""
    m = re.fullmatch(r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?", text)
    if not m:
        raise argparse.ArgumentTypeError(f"frames must look like N or A-B, got {text!r}")
    a = int(m.group(1))
    b = int(m.group(2)) if m.group(2) is not None else a
    if b < a:
        raise argparse.ArgumentTypeError(f"frame range {text!r} ends before it starts")
    return a, b


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own default prints usage too)
        sys.stderr.write(f"starbow: error: {message}\n")
        sys.exit(EXIT_USAGE)


def build_parser():
    p = _Parser(
        prog="starbow",
        description="Render what a camera moving at a large fraction of the speed of light sees.",
        epilog=COMMANDS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    sub.add_parser("check", help="print the public physics checks")

    def common(sp):
        sp.add_argument("blend", metavar="SCENE.blend", help="the scene to render")
        sp.add_argument("--output", "-o", required=True, metavar="PATH")
        sp.add_argument("--engine", choices=("cycles", "eevee"), default=None,
                        help="render engine for the capture (default: the scene's own)")
        sp.add_argument("--face-size", type=_positive_int, default=None, metavar="N",
                        help="cube-face size in pixels of a full capture (implies --capture "
                             "full; default: matched to the view, 64-2048)")
        sp.add_argument("--samples", type=_positive_int, default=None, metavar="N",
                        help="render samples per pixel (default: the scene's own)")

    b = sub.add_parser("bake", help="render the radiance map of one frame")
    common(b)
    b.add_argument("--frame", type=int, default=None, help="frame (default: the scene's current)")

    r = sub.add_parser("render", help="render the relativistic view")
    common(r)
    g = r.add_mutually_exclusive_group()
    g.add_argument("--frame", type=int, default=None)
    g.add_argument("--frames", type=parse_frames, default=None, metavar="A-B")
    r.add_argument("--velocity", nargs=3, type=_finite_float, default=None,
                   metavar=("BX", "BY", "BZ"),
                   help="world-frame velocity over c; overrides the scene's (animated) velocity")
    r.add_argument("--method", choices=("cubemap", "direct"), default="cubemap")
    r.add_argument("--capture", choices=("auto", "adaptive", "full"), default=None,
                   help="adaptive: render only what the view needs; full: six cube faces; "
                        "auto (default): adaptive with Cycles, full with Eevee or with "
                        "--face-size")
    r.add_argument("--effects", choices=("geometry", "doppler", "all"), default="all")
    r.add_argument("--exposure", type=_finite_float, default=None,
                   help="exposure in stops (default: the camera's Starbow setting)")
    r.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="hand the frames to a Dask distributed scheduler")

    py = sub.add_parser("python", help="run a script in bpy with the add-on enabled")
    py.add_argument("script")
    py.add_argument("args", nargs=argparse.REMAINDER)

    d = sub.add_parser("demo", help="the main job: render the sample scenes into out/")
    d.add_argument("--output-dir", default="out")
    d.add_argument("--quick", action="store_true", help="smaller images, for a smoke test")
    return p


def check_velocity(v):
    """Refuse |β| ≥ 1 (and NaN) before anything is rendered."""
    if v is None:
        return None
    from .core import optics, velocity

    try:
        b = optics.validate_beta(v, name="velocity")
    except ValueError as e:
        raise StarbowError(str(e)) from None
    speed = float(sum(x * x for x in b) ** 0.5)
    if speed > velocity.BETA_LIMIT:
        # The Doppler LUT covers |β| ≤ 0.9999; beyond it colours would be silently clamped.
        raise StarbowError(f"|velocity| = {speed!r} is above the supported {velocity.BETA_LIMIT} "
                           "(γ ≈ 70.7): the Doppler–searchlight table ends there")
    return b.tolist()


def check_method(method, capture, face_size=None):
    """Refuse rendering methods this version cannot run, before anything is loaded.

    ``capture`` None is the default (``'auto'``: adaptive with Cycles, full with Eevee or a
    face size).
    """
    if method not in ("cubemap", "direct"):
        raise StarbowError(f"unknown method {method!r}: use cubemap or direct")
    if capture not in (None, "auto", "full", "adaptive"):
        raise StarbowError(f"unknown capture {capture!r}: use auto, adaptive or full")
    if capture == "adaptive" and face_size:
        raise StarbowError("--face-size sets the cube faces of --capture full; the adaptive "
                           "capture chooses its own resolution (drop one of them)")


def check_blend(path):
    if not os.path.exists(path):
        raise StarbowError(f"no such .blend file: {path}")
    if not os.path.isfile(path):
        raise StarbowError(f"not a file: {path}")
    try:
        with open(path, "rb") as f:
            head = f.read(12)
    except OSError as e:
        raise StarbowError(f"cannot read {path}: {e.strerror}") from None
    # .blend files start with "BLENDER" (uncompressed) or are gzip / zstd compressed.
    if not (head.startswith(b"BLENDER") or head.startswith(b"\x1f\x8b")
            or head.startswith(b"\x28\xb5\x2f\xfd")):
        raise StarbowError(f"not a .blend file: {path}")
    return os.path.abspath(path)


def check_output(path, *, exts):
    """The output's folder must exist (or be creatable) and be writable; the type is by extension."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in exts:
        raise StarbowError(
            f"output must end in {' or '.join(exts)}, got {os.path.basename(path) or path!r}")
    folder = os.path.dirname(os.path.abspath(path))
    probe = folder
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe) or not os.access(probe, os.W_OK | os.X_OK):
        raise StarbowError(f"cannot write to {folder}: permission denied or not a folder")
    return os.path.abspath(path)


def main(argv=None):
    """Entry point of the ``starbow`` console command; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.command is None:
        build_parser().print_help()
        return EXIT_USAGE
    try:
        return _dispatch(args)
    except StarbowError as e:
        sys.stderr.write(f"starbow: error: {e}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("starbow: interrupted; finished frames are kept\n")
        return 130
    except Exception as e:  # never a traceback to the user unless asked for
        if os.environ.get("STARBOW_DEBUG"):
            raise
        sys.stderr.write(f"starbow: internal error: {type(e).__name__}: {e} "
                         "(set STARBOW_DEBUG=1 for the traceback)\n")
        return 1


def _dispatch(args):
    if args.command == "check":
        from .core import checks

        print(checks.format_table())
        return 0 if checks.all_pass() else 1
    if args.command in ("bake", "render"):
        from . import commands

        return commands.run(args)
    if args.command == "python":
        from . import commands

        return commands.run_python(args.script, args.args)
    if args.command == "demo":
        from . import commands

        return commands.run_demo(args)
    raise StarbowError(f"unknown command {args.command!r}")


if __name__ == "__main__":
    sys.exit(main())
