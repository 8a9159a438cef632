# Sourced by the scripts in this folder: paths and the ROS environment of the workspace.
# Not executable on its own.
RBT_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
RBT_VENV="$RBT_ROOT/.venv"
RBT_INSTALL="$RBT_ROOT/install"
export RBT_ROOT RBT_VENV RBT_INSTALL

# Localhost-only discovery and a private domain, unless the caller chose one.
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  # 1..100, derived from the process id so that parallel runs rarely collide.
  ROS_DOMAIN_ID=$(( ($$ % 100) + 1 ))
  export ROS_DOMAIN_ID
fi
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
# the ROS 2 distribution of the pinned wheels (requirements.lock: ros-jazzy-*); a regular install sets it
# in its setup.bash. Bags record it as ros_distro.
export ROS_DISTRO=${ROS_DISTRO:-jazzy}
# Faster participant announcements on localhost (see the file for why); yours wins if set.
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$RBT_ROOT/config/fastdds_localhost.xml}
export PYTHONDONTWRITEBYTECODE=${PYTHONDONTWRITEBYTECODE:-}

# Activate the venv (it is also the ROS underlay) and the workspace overlay.
rbt_activate() {
  if [ ! -x "$RBT_VENV/bin/python" ]; then
    echo "rbt: no venv at $RBT_VENV; run scripts/setup.sh" >&2
    return 1
  fi
  # shellcheck disable=SC1091
  set +u
  # shellcheck source=/dev/null
  . "$RBT_VENV/bin/activate"
  if [ -f "$RBT_INSTALL/setup.bash" ]; then
    # shellcheck source=/dev/null
    . "$RBT_INSTALL/setup.bash"
  fi
  set -u
}
