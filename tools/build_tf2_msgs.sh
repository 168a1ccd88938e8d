#!/usr/bin/env bash
# Build tf2_msgs/TFMessage into VENV with rosidl when no ROS 2 install provides it (the PyPI wheels do not):
# the localizer's map -> odom broadcast publishes it and its TF listener reads it (docs/node.md, "map -> odom").
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
V=$(cd "$VENV" && pwd)
if "$V/bin/python" -c "import tf2_msgs.msg" 2>/dev/null; then
  exit 0
fi
for tool in cmake cc make; do
  if ! command -v "$tool" >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
      echo "bootstrap: installing cmake and a C compiler (to build tf2_msgs)"
      apt-get install -y -q cmake build-essential >/dev/null 2>&1 || \
        { apt-get update -q >/dev/null && apt-get install -y -q cmake build-essential >/dev/null; }
      break
    fi
    echo "bootstrap: $tool is missing; install cmake and a C compiler to build tf2_msgs" >&2
    exit 1
  fi
done
echo "bootstrap: building tf2_msgs/TFMessage with rosidl (about half a minute)"
build=$(mktemp -d)
trap 'rm -rf "$build"' EXIT
(cd "$build" && PATH="$V/bin:$PATH" cmake "$OLDPWD/tools/tf2_msgs" -DCMAKE_PREFIX_PATH="$V" -DCMAKE_INSTALL_PREFIX="$V" \
   -DPython3_EXECUTABLE="$V/bin/python" -DBUILD_TESTING=OFF >build.log 2>&1 \
   && PATH="$V/bin:$PATH" make -j2 >>build.log 2>&1 && make install >>build.log 2>&1) \
  || { tail -20 "$build/build.log" >&2; echo "bootstrap: building tf2_msgs failed" >&2; exit 1; }
"$V/bin/python" -c "import tf2_msgs.msg"
