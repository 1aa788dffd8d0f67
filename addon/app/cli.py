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
import signal
import sys

from ..core.errors import StarbowError
from ..core.settings import (FACE_SIZE_MAX, RGB_MODELS, SAMPLES_MAX, check_exposure,
                             check_frame)
from ..core.settings import parse_frames as _parse_frame_range
from .interrupt import exit_status

EXIT_USAGE = 2

COMMANDS_HELP = """\
commands:
  check     print the public physics checks (docs/physics.md), computed by the optics core
  bake      render the radiance map (six cube faces → equirectangular multilayer EXR)
  render    render what the moving camera sees (one frame or an animation)
  python    run a Python script in a bpy session with the add-on enabled
  demo      the main job: render the sample scenes into out/
"""


def _whole(text):
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _positive_int(maximum):
    def parse(text):
        v = _whole(text)
        if v < 1:
            raise argparse.ArgumentTypeError(f"expected a positive number, got {v}")
        if v > maximum:
            raise argparse.ArgumentTypeError(f"expected at most {maximum}, got {v}")
        return v
    return parse


def _frame(text):
    try:
        return check_frame(_whole(text))
    except StarbowError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _finite_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def _exposure(text):
    try:
        return check_exposure(_finite_float(text))
    except StarbowError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def parse_frames(text):
    """``"7"`` → (7, 7); ``"1-48"`` → (1, 48) (:func:`..core.settings.parse_frames`)."""
    try:
        return _parse_frame_range(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


#: What argparse takes for a negative number rather than an option: its own rule (``-5``,
#: ``-.5``) plus exponent notation and the special values, so that ``--velocity -1e-1 0 0``
#: and ``--exposure -1e308`` reach the value checks (argparse would call them options).
NEGATIVE_NUMBER = re.compile(r"^-(?:(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|inf|infinity|nan)$",
                             re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER  # argparse's hook for this rule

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
        sp.add_argument("--face-size", type=_positive_int(FACE_SIZE_MAX), default=None, metavar="N",
                        help="cube-face size in pixels of a full capture (implies --capture "
                             "full; default: matched to the view, 64-2048)")
        sp.add_argument("--samples", type=_positive_int(SAMPLES_MAX), default=None, metavar="N",
                        help="render samples per pixel (default: the scene's own)")

    b = sub.add_parser("bake", help="render the radiance map of one frame")
    common(b)
    b.add_argument("--frame", type=_frame, default=None, help="frame (default: the scene's current)")

    r = sub.add_parser("render", help="render the relativistic view")
    common(r)
    g = r.add_mutually_exclusive_group()
    g.add_argument("--frame", type=_frame, default=None)
    g.add_argument("--frames", type=parse_frames, default=None, metavar="A-B")
    r.add_argument("--velocity", nargs=3, type=_finite_float, default=None,
                   metavar=("BX", "BY", "BZ"),
                   help="world-frame velocity over c, |β| at most 0.9999; overrides the "
                        "scene's (animated) velocity")
    r.add_argument("--method", choices=("auto", "cubemap", "direct"), default=None,
                   help="direct: an aberrating Cycles camera (exact); cubemap: a radiance map "
                        "and the compositor lens (any engine); auto (default, or the camera's "
                        "Method): the cheapest exact path for the shot, named on the progress "
                        "line")
    r.add_argument("--capture", choices=("auto", "adaptive", "full"), default=None,
                   help="the radiance map's capture (implies --method cubemap): adaptive: "
                        "only what the view needs; full: six cube faces, one face size for "
                        "the whole range; auto (default): chosen per shot")
    r.add_argument("--effects", choices=("geometry", "doppler", "all"), default="all")
    r.add_argument("--exposure", type=_exposure, default=None, metavar="STOPS",
                   help="exposure in stops, -126 to 127 (default: the camera's Starbow "
                        "setting)")
    r.add_argument("--rgb-model", choices=RGB_MODELS, default=None,
                   help="Doppler colour of RGB content (textures, HDRIs, RGB emission): "
                        "spectral (a smooth spectrum per colour) or tint (default: the "
                        "camera's Starbow setting)")
    r.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="hand the frames to a Dask distributed scheduler")
    r.add_argument("--skip-existing", action="store_true",
                   help="keep the frames whose file is already complete (Blender's Overwrite "
                        "off), so a re-run renders only what is missing")
    r.add_argument("--placeholders", action="store_true",
                   help="claim each frame with an empty file before rendering it, so several "
                        "machines can share one frame range on shared storage (Blender's "
                        "Placeholders; implies --skip-existing)")

    py = sub.add_parser("python", help="run a script in bpy with the add-on enabled")
    py.add_argument("script")
    py.add_argument("args", nargs=argparse.REMAINDER)

    d = sub.add_parser("demo", help="the main job: render the sample scenes into out/")
    d.add_argument("--output-dir", default="out")
    d.add_argument("--quick", action="store_true", help="smaller images, for a smoke test")
    return p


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
    except KeyboardInterrupt as e:  # the Dask client, or before a render began
        signum = getattr(e, "signum", signal.SIGINT)
        sys.stderr.write(f"starbow: interrupted ({signal.Signals(signum).name}): the frames "
                         "already written are kept\n")
        return exit_status(signum)
    except Exception as e:  # never a traceback to the user unless asked for
        if os.environ.get("STARBOW_DEBUG"):
            raise
        sys.stderr.write(f"starbow: internal error: {type(e).__name__}: {e} "
                         "(set STARBOW_DEBUG=1 for the traceback)\n")
        return 1


def _dispatch(args):
    if args.command == "check":
        from ..core import checks  # numpy: only for `starbow check`

        print(checks.format_table())
        return 0 if checks.all_pass() else 1
    # commands imports numpy and, when it runs, bpy: kept out of `starbow --help` and of
    # argument errors, which answer at once.
    from . import commands

    if args.command in ("bake", "render"):
        return commands.run(args)
    if args.command == "python":
        return commands.run_python(args.script, args.args)
    if args.command == "demo":
        return commands.run_demo(args)
    raise StarbowError(f"unknown command {args.command!r}")


if __name__ == "__main__":
    sys.exit(main())
