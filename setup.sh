#!/usr/bin/env bash
# Starbow's one set-up command: system libraries, the .venv with pinned packages, the `starbow`
# command, then the main job (the sample renders in out/).  Re-running it is cheap.
#   bash setup.sh            set up and run the main job
#   bash setup.sh --no-run   set up only (what CI does before the tests)
set -euo pipefail
cd "$(dirname "$0")"

PY=${PYTHON:-python3}
# System libraries bpy links against, Mesa's EGL for Eevee, and venv for Debian's Python.
APT_PKGS="libgl1 libglx0 libx11-6 libxi6 libxkbcommon0 libsm6 libxext6 libxfixes3 libxrender1
          libegl1 libegl-mesa0 libgl1-mesa-dri"
if ! "$PY" -c "import ensurepip, venv" 2>/dev/null; then
  APT_PKGS="$APT_PKGS python3-venv"
fi
missing=""
if command -v dpkg-query >/dev/null 2>&1; then
  for p in $APT_PKGS; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
  done
fi
if [ -n "$missing" ]; then
  echo "starbow setup: installing system packages:$missing"
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing
fi

"$PY" - <<'PYV'
import sys
if sys.version_info[:2] != (3, 11):
    sys.exit(f"starbow setup: bpy 5.0.1 needs Python 3.11, this is {sys.version.split()[0]}"
             " (set PYTHON=python3.11)")
PYV

if [ ! -x .venv/bin/python ]; then
  echo "starbow setup: creating .venv"
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
echo "starbow setup: installing pinned packages (bpy 5.0.1 is a 374 MB download the first time)"
.venv/bin/python -m pip install -q -c constraints.txt -e ".[dev]"
.venv/bin/starbow check >/dev/null

if [ "${1:-}" != "--no-run" ]; then
  exec .venv/bin/starbow demo
fi
