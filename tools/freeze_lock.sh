#!/usr/bin/env bash
# Rewrite requirements/lock.txt from what .venv holds now. The ROS wheels embed
# egg-info metadata of their inner packages (rclpy, sensor_msgs, ...) that pip
# cannot install by name, so those entries are dropped.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
site=$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
embedded=$(find "$site" -maxdepth 1 -name '*.egg-info' -printf '%f\n' | sed -E 's/-[0-9].*//' | paste -sd'|')
{
  echo "# Exact versions verified on the 2-core Debian 12 / Python 3.11 build machine."
  echo "# pip constraints for tools/bootstrap.sh; setup.py declares the real ranges."
  echo "# Regenerate with 'make lock' (drops the egg-info metadata the ROS wheels embed)."
  "$VENV/bin/pip" freeze --all | grep -v -E '^(-e |eposenet)' | grep -v -E "^(${embedded:-^})==" \
    | sed -e 's/^torch==\([0-9.]*\)+cpu$/torch==\1/'
} > requirements/lock.txt
echo "wrote requirements/lock.txt ($(grep -vc '^#' requirements/lock.txt) pins)"
