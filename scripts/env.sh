# Source this file (bash): sets the workspace up if needed, then activates it in this shell.
#   source scripts/env.sh
# Afterwards `python`, `colcon`, the uam_* packages and their executables are available.
_uam_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
UAM_SETUP_QUIET="${UAM_SETUP_QUIET:-1}" bash "$_uam_root/scripts/setup.sh" || return 1 2>/dev/null || exit 1
_uam_venv="${UAM_VENV:-$_uam_root/.venv}"
set +u
if [ "$(cat "$_uam_venv/.uam-stamps/ros-mode" 2>/dev/null)" = system ] && [ -z "${AMENT_PREFIX_PATH:-}" ]; then
  source /opt/ros/jazzy/setup.bash
fi
source "$_uam_venv/bin/activate"
if [ "$(cat "$_uam_venv/.uam-stamps/ros-mode" 2>/dev/null)" = wheels ]; then
  export CMAKE_PREFIX_PATH="$_uam_venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export AMENT_PREFIX_PATH="$_uam_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
fi
source "$_uam_root/install/setup.bash"
set -u 2>/dev/null || true
# Keep DDS discovery on this machine (no multicast onto other networks) unless told otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export UAM_ROOT="$_uam_root"
unset _uam_root _uam_venv
