# Source this file (bash) to put pam-pogo and the node executables on PATH:
#   source ./setup.bash
# It activates the project's .venv, the colcon install/ overlay and the local DDS settings.
_pp_root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if [ ! -f "$_pp_root/install/setup.bash" ]; then
  echo "pam-pogo: not built yet; run 'make test' or 'make demo' first" >&2
  return 1 2>/dev/null || exit 1
fi
export VIRTUAL_ENV="$_pp_root/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# shellcheck disable=SC1091
COLCON_TRACE= . "$_pp_root/install/setup.bash"
for _pp_pkg in pam_pogo_sim pam_pogo_control pam_pogo_safety; do
  PATH="$_pp_root/install/$_pp_pkg/lib/$_pp_pkg:$PATH"
done
export PATH="$_pp_root:$PATH"
export PAM_POGO_ROOT="$_pp_root"
# Reachable from this host only unless the user opens it explicitly.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# The workcell's DDS participant settings (a 3 s lease: a killed node leaves the graph in 3 s).
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_pp_root/config/fastdds.xml}"
# Small-matrix numpy in the 500 Hz nodes is far slower with threaded BLAS on a 2-core machine
# under load (measured: an 8 ms SVD took 150 ms): one BLAS thread per process.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
unset _pp_pkg
