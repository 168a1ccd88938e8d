#!/usr/bin/env bash
# Create .venv with the pinned dependencies and the project installed editable.
# Re-running with nothing changed returns in about a second: the install is
# skipped when the stamp matches the hash of the files that define it.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
STAMP="$VENV/.eposenet-install-stamp"
want=$(cat requirements/lock.txt setup.py setup.cfg package.xml tools/bootstrap.sh tools/build_tf2_msgs.sh \
  tools/tf2_msgs/CMakeLists.txt | sha256sum | cut -d' ' -f1)

if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ] && [ -x "$VENV/bin/python" ]; then
  exit 0
fi

# escnn needs py3nj, which compiles Fortran when no wheel is cached.
if ! command -v gfortran >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "bootstrap: installing gfortran (needed to build py3nj for escnn)"
    apt-get install -y -q gfortran >/dev/null 2>&1 || { apt-get update -q >/dev/null && apt-get install -y -q gfortran >/dev/null; }
  else
    echo "bootstrap: gfortran is missing; install it (Debian/Ubuntu: sudo apt-get install gfortran) and rerun" >&2
    exit 1
  fi
fi

# The camera-like worlds render with OpenGL through EGL, headless, on Mesa's llvmpipe.
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa.so'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "bootstrap: installing Mesa's EGL (needed to render the camera-like worlds headless)"
    EGL=(libegl1 libegl-mesa0 libgl1-mesa-dri)
    apt-get install -y -q "${EGL[@]}" >/dev/null 2>&1 || { apt-get update -q >/dev/null && apt-get install -y -q "${EGL[@]}" >/dev/null; }
  else
    echo "bootstrap: Mesa's EGL is missing; eposenet-synth --world will not render until it is installed" \
         "(Debian/Ubuntu: sudo apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri)" >&2
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "bootstrap: creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)
echo "bootstrap: installing pinned dependencies (requirements/lock.txt); the first run takes a minute or two"
"${PIP[@]}" install -c requirements/lock.txt uv  # then uv installs the pinned pip, setuptools and wheel too
# uv installs the same pinned wheels several times faster than pip; it reads no pip configuration, so it
# gets pip's sources. Bytecode is compiled at install: with PYTHONDONTWRITEBYTECODE set (as on the build
# machine) nothing would cache it later, and every test process would recompile torch.
mapfile -t SOURCES < <("$VENV/bin/python" tools/pip_sources.py "$VENV/bin/python")
UV=("$VENV/bin/uv" pip install -q --python "$VENV/bin/python" --index-strategy unsafe-best-match "${SOURCES[@]}")
"${UV[@]}" --compile-bytecode -c requirements/lock.txt -r requirements/lock.txt
echo "bootstrap: installing eposenet_ros (editable)"
"${UV[@]}" -c requirements/lock.txt --no-build-isolation --no-deps -e '.[ros,test,worlds]'
"$VENV/bin/python" tools/ament_layout.py "$VENV"
VENV="$VENV" bash tools/build_tf2_msgs.sh
echo "$want" > "$STAMP"
echo "bootstrap: ready ($VENV)"
