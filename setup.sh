#!/usr/bin/env bash
# Starbow's one set-up command: system libraries, a virtual environment with pinned packages for
# one supported Blender, the `starbow` command, then the main job (the sample renders in out/).
# Re-running it is cheap.
#   bash setup.sh                      Blender 5.3 (the newest supported; Python 3.13) in .venv,
#                                      then the main job
#   bash setup.sh --no-run             set up only (what CI does before the tests)
#   bash setup.sh --blender 5.0        Blender 5.0 (the oldest supported; Python 3.11) in .venv-5.0
#   bash setup.sh --blender 5.2        Blender 5.2 LTS (Python 3.13) in .venv-5.2
# The Python interpreter is found as PYTHON=/path/to/python, else python3.X on PATH, else
# pyenv's, else uv's; none found is one clear error.
set -euo pipefail
cd "$(dirname "$0")"

BLENDER=5.3
RUN=1
while [ $# -gt 0 ]; do
  case "$1" in
    --no-run) RUN=0 ;;
    --blender) shift; BLENDER="${1:-}" ;;
    --blender=*) BLENDER="${1#--blender=}" ;;
    -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
    *) echo "starbow setup: unknown option $1 (see bash setup.sh --help)" >&2; exit 2 ;;
  esac
  shift
done
case "$BLENDER" in
  5.3) PYVER=3.13; VENV=.venv ;;
  5.2) PYVER=3.13; VENV=.venv-5.2 ;;
  5.0) PYVER=3.11; VENV=.venv-5.0 ;;
  *) echo "starbow setup: supported Blender versions are 5.0, 5.2 and 5.3, not '$BLENDER'" >&2
     exit 2 ;;
esac
CONSTRAINTS="constraints/blender-$BLENDER.txt"

# A Python interpreter of exactly version $PYVER: $PYTHON, pythonX.Y on PATH, pyenv, uv.
is_version() { "$1" -c "import sys; sys.exit(sys.version_info[:2] != tuple(map(int, '$PYVER'.split('.'))))" 2>/dev/null; }
find_python() {
  local c
  if [ -n "${PYTHON:-}" ]; then
    is_version "$PYTHON" && { echo "$PYTHON"; return 0; }
    echo "starbow setup: PYTHON=$PYTHON is not Python $PYVER (Blender $BLENDER needs $PYVER)" >&2
    return 1
  fi
  for c in "python$PYVER" python3 python; do
    c=$(command -v "$c" 2>/dev/null) || continue
    is_version "$c" && { echo "$c"; return 0; }
  done
  if command -v pyenv >/dev/null 2>&1; then
    for c in "$(pyenv root)"/versions/"$PYVER"*/bin/python"$PYVER"; do
      [ -x "$c" ] && is_version "$c" && { echo "$c"; return 0; }
    done
  fi
  for c in "$HOME"/.pyenv/versions/"$PYVER"*/bin/python"$PYVER" /usr/local/bin/python"$PYVER" \
           /usr/bin/python"$PYVER"; do
    [ -x "$c" ] && is_version "$c" && { echo "$c"; return 0; }
  done
  if command -v uv >/dev/null 2>&1; then
    c=$(uv python find "$PYVER" 2>/dev/null) && is_version "$c" && { echo "$c"; return 0; }
  fi
  local hint=""
  [ "$PYVER" = 3.11 ] || hint="; bash setup.sh --blender 5.0 uses Python 3.11 instead"
  echo "starbow setup: Blender $BLENDER (bpy) needs Python $PYVER and none was found: install it" \
       "(pyenv install $PYVER, uv python install $PYVER, or your system's python$PYVER)" \
       "or point PYTHON at it$hint" >&2
  return 1
}
PY=$(find_python) || exit 1

# System libraries bpy links against, Mesa's EGL for Eevee, and venv for Debian's Python.
APT_PKGS="libgl1 libglx0 libx11-6 libxi6 libxkbcommon0 libsm6 libxext6 libxfixes3 libxrender1
          libegl1 libegl-mesa0 libgl1-mesa-dri"
if ! "$PY" -c "import ensurepip, venv" 2>/dev/null; then
  APT_PKGS="$APT_PKGS python$PYVER-venv"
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

if [ ! -x "$VENV/bin/python" ] || ! is_version "$VENV/bin/python"; then
  echo "starbow setup: creating $VENV with $PY (Python $PYVER, for Blender $BLENDER)"
  rm -rf "$VENV"
  "$PY" -m venv "$VENV"
fi
# pip -q still shows its warnings and errors.  An editable install of this layout (the repository
# root is the package `starbow`) always gets setuptools' informational "Editable installation."
# notice (be careful with folders named like the package); that one notice is filtered, nothing else.
pip_() { "$VENV/bin/python" -m pip --disable-pip-version-check "$@"; }
pip_ install -q --upgrade pip
echo "starbow setup: installing Blender $BLENDER's pinned packages from $CONSTRAINTS" \
     "(bpy is a ~400 MB download the first time)"
PYTHONWARNINGS="${PYTHONWARNINGS:+$PYTHONWARNINGS,}ignore:Editable installation" pip_ install -q -c "$CONSTRAINTS" -e ".[dev]"
"$VENV/bin/starbow" check >/dev/null
echo "starbow setup: ready: $VENV (Blender $("$VENV/bin/python" -c 'import bpy; print(bpy.app.version_string)' 2>/dev/null | tail -n 1))"

if [ "$RUN" = 1 ]; then
  exec "$VENV/bin/starbow" demo
fi
