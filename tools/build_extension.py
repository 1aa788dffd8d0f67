# SPDX-License-Identifier: GPL-3.0-or-later
"""Build Starbow's extension: one zip per platform, each with its OpenEXR wheels.

Blender's Python has no ``OpenEXR`` package, so the extension bundles it
(``wheels = [...]`` in ``blender_manifest.toml``): one wheel per supported Python (3.11 for
Blender 5.0-5.1, 3.13 for later) and platform.  This script

1. downloads the wheels the manifest names into ``wheels/`` with ``pip download
   --only-binary=:all: --no-deps`` (files already there are not downloaded again);
2. checks that the manifest's ``wheels`` list is exactly that set (and prints the list to paste
   if it is not);
3. runs Blender's own extension tool (``blender_ext.py``, found inside the ``bpy`` installed in
   this interpreter): ``validate`` on the sources, ``build --split-platforms`` (one zip per
   platform, carrying only that platform's wheels) and ``validate`` on every zip.

Usage::

    python tools/build_extension.py [--output-dir dist] [--no-download]

Needs network access the first time (PyPI, ~15 MB in all); without it, it stops with a message
naming the wheel it could not get.
"""

from __future__ import annotations

import argparse
import fnmatch
import importlib.util
import platform as _platform
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OPENEXR_VERSION = "3.5.3"
PYTHON_VERSIONS = ("3.11", "3.13")
# Blender platform -> (pip --platform tag to ask for, glob of the wheel's platform tag).  pip
# also takes the older tags that a tag implies (macOS 11 -> the 10.15 wheels, manylinux_2_28 ->
# manylinux2014), so the wheel's own tag may differ from the one asked for.
PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux*_x86_64"),
    "linux-arm64": ("manylinux_2_28_aarch64", "manylinux*_aarch64"),
    "macos-x64": ("macosx_11_0_x86_64", "macosx_*_x86_64"),
    "macos-arm64": ("macosx_11_0_arm64", "macosx_*_arm64"),
    "windows-x64": ("win_amd64", "win_amd64"),
}


class BuildError(RuntimeError):
    """A step failed; the message says which and why (one line where possible)."""


def blender_ext_tool() -> Path:
    """``blender_ext.py`` from the ``bpy`` module installed in this interpreter."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise BuildError("no 'bpy' module in this Python: Blender's extension tool comes with it")
    tool = next(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"),
                None)
    if tool is None:
        raise BuildError(f"the bpy in {Path(spec.origin).parent} has no blender_ext.py")
    return tool


def this_platform() -> str:
    """Blender's name for the platform this process runs on (``'linux-x64'``...)."""
    system = {"linux": "linux", "darwin": "macos", "win32": "windows"}.get(sys.platform)
    machine = _platform.machine().lower()
    arch = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64", "arm64": "arm64"}.get(machine)
    if system is None or arch is None:
        raise BuildError(f"no Starbow build for {sys.platform}/{machine}")
    return f"{system}-{arch}"


def wheel_matches(filename: str, python: str, platform: str) -> bool:
    """Whether ``filename`` is the OpenEXR wheel for ``python`` ('3.11') on ``platform``."""
    tag = "cp" + python.replace(".", "")
    pattern = f"openexr-{OPENEXR_VERSION}-{tag}-{tag}-{PLATFORMS[platform][1]}.whl"
    return fnmatch.fnmatch(filename.lower(), pattern)


def manifest(root: Path = ROOT) -> dict:
    return tomllib.loads((root / "blender_manifest.toml").read_text(encoding="utf-8"))


def download_wheels(root: Path = ROOT, *, download: bool = True) -> list[Path]:
    """Make sure ``wheels/`` holds the OpenEXR wheel of every Python and platform.

    Returns
    -------
    list of Path
        The wheels, one per (Python version, platform).

    Raises
    ------
    BuildError
        A wheel is missing and could not be downloaded (e.g. no network), or ``download`` is
        False and one is missing.
    """
    wheel_dir = root / "wheels"
    wheel_dir.mkdir(exist_ok=True)
    found = []
    for python in PYTHON_VERSIONS:
        for plat, (pip_tag, _) in PLATFORMS.items():
            have = [p for p in sorted(wheel_dir.glob("*.whl")) if wheel_matches(p.name, python,
                                                                                  plat)]
            if not have:
                if not download:
                    raise BuildError(f"wheels/ has no OpenEXR {OPENEXR_VERSION} wheel for Python "
                                     f"{python} on {plat} (run without --no-download)")
                cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-"
                       "check", "--only-binary=:all:", "--no-deps", "--python-version", python,
                       "--platform", pip_tag, f"OpenEXR=={OPENEXR_VERSION}", "-d", str(wheel_dir)]
                r = subprocess.run(cmd, capture_output=True, text=True)
                have = [p for p in sorted(wheel_dir.glob("*.whl"))
                        if wheel_matches(p.name, python, plat)]
                if r.returncode != 0 or not have:
                    why = (r.stderr.strip().splitlines() or ["no matching wheel"])[-1]
                    raise BuildError(f"could not download the OpenEXR {OPENEXR_VERSION} wheel for "
                                     f"Python {python} on {plat} (is there network access to "
                                     f"PyPI?): {why}")
            found.append(have[-1])
    return found


def check_manifest_wheels(wheels: list[Path], root: Path = ROOT) -> None:
    """The manifest must list exactly ``wheels`` (as ``./wheels/<name>``) and all platforms."""
    m = manifest(root)
    want = sorted(f"./wheels/{p.name}" for p in wheels)
    if sorted(m.get("wheels", [])) != want:
        lines = ",\n".join(f'  "{w}"' for w in want)
        raise BuildError("blender_manifest.toml's wheels do not match wheels/; use\n"
                         f"wheels = [\n{lines},\n]")
    if sorted(m.get("platforms", [])) != sorted(PLATFORMS):
        raise BuildError(f"blender_manifest.toml's platforms must be {sorted(PLATFORMS)}")


def _run_tool(*args: str) -> str:
    r = subprocess.run([sys.executable, str(blender_ext_tool()), *args], capture_output=True,
                       text=True)
    if r.returncode != 0:
        raise BuildError(f"blender_ext.py {args[0]} failed: {(r.stdout + r.stderr).strip()}")
    return r.stdout


def build(output_dir: Path, root: Path = ROOT, *, download: bool = True) -> dict[str, Path]:
    """Download the wheels, build and validate one zip per platform.

    Returns
    -------
    dict of str to Path
        Blender platform (``'linux-x64'``...) -> its zip.
    """
    wheels = download_wheels(root, download=download)
    check_manifest_wheels(wheels, root)
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    _run_tool("validate", str(root))
    version = manifest(root)["version"]
    zips = {plat: output_dir / f"starbow-{version}-{plat.replace('-', '_')}.zip"
            for plat in PLATFORMS}
    for z in zips.values():  # a stale zip must not pass for a new one
        z.unlink(missing_ok=True)
    _run_tool("build", "--source-dir", str(root), "--output-dir", str(output_dir),
              "--split-platforms")
    for plat, z in zips.items():
        if not z.is_file():
            raise BuildError(f"blender_ext.py build made no {z.name}")
        _run_tool("validate", str(z))
        names = [n for n in zipfile.ZipFile(z).namelist() if n.endswith(".whl")]
        for python in PYTHON_VERSIONS:
            if sum(wheel_matches(Path(n).name, python, plat) for n in names) != 1:
                raise BuildError(f"{z.name} lacks the OpenEXR wheel for Python {python}")
        if len(names) != len(PYTHON_VERSIONS):
            raise BuildError(f"{z.name} carries other platforms' wheels: {names}")
    return zips


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output-dir", type=Path, default=ROOT / "dist")
    ap.add_argument("--no-download", action="store_true",
                    help="use only the wheels already in wheels/")
    args = ap.parse_args(argv)
    try:
        zips = build(args.output_dir, download=not args.no_download)
    except BuildError as exc:
        print(f"build_extension: {exc}", file=sys.stderr)
        return 1
    for plat, z in zips.items():
        print(f"{plat:12s} {z}  ({z.stat().st_size / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
