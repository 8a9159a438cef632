#!/usr/bin/env bash
# Usage: scripts/ros2run.sh <package> <executable> [args...]
# Behaves like `ros2 run <package> <executable> [args...]` (no ros2 CLI exists on PyPI): runs the
# same installed executable, install/<package>/lib/<package>/<executable>, in the workspace's
# environment (venv underlay + install/ overlay, localhost discovery, ROS_DOMAIN_ID kept if set).
# The process replaces this shell (exec), so signals reach the node directly.
set -euo pipefail
. "$(dirname "$0")/_env.sh"

if [ $# -lt 2 ]; then
  echo "usage: $0 <package> <executable> [args...]" >&2
  exit 2
fi
pkg=$1; exe=$2; shift 2
if [ ! -f "$RBT_INSTALL/setup.bash" ]; then
  echo "ros2run: the workspace is not built; run scripts/setup.sh first" >&2
  exit 1
fi
rbt_activate
path="$RBT_INSTALL/$pkg/lib/$pkg/$exe"
if [ ! -x "$path" ]; then
  if [ -d "$RBT_INSTALL/$pkg/lib/$pkg" ]; then
    echo "ros2run: no executable '$exe' in package '$pkg'. Available: $(ls "$RBT_INSTALL/$pkg/lib/$pkg" | tr '\n' ' ')" >&2
  else
    echo "ros2run: package '$pkg' not found in $RBT_INSTALL" >&2
  fi
  exit 1
fi
exec "$path" "$@"
