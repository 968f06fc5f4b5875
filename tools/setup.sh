#!/usr/bin/env bash
# Build everything the project needs into .venv/ (idempotent; `make setup` calls this).
#   1. Debian libraries the wheels load at import (open3d needs libusb-1.0).
#   2. .venv/ with the pinned ROS 2 Jazzy wheels and the design card's libraries.
#   3. colcon build of aa_interfaces, and of the tf2_msgs/moveit_msgs subset PyPI lacks
#      (vendor_msgs/), into .venv (no sourcing needed afterwards).
#   4. the annotate_anything package (editable) with the `aa` entry point.
#   5. third-party test assets that are not Python packages (tools/fetch_assets.py).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=$ROOT/.venv

log() { printf '[setup] %s\n' "$*"; }

# --- 1. Debian packages
need_deb=()
# the cache is read once: `ldconfig -p | grep -q` under pipefail fails when grep stops early
# and ldconfig dies of SIGPIPE, which reported present libraries as missing
libs=$(ldconfig -p)
for lib in libusb-1.0.so.0 libgomp.so.1 libGL.so.1; do
  grep -qF "$lib" <<<"$libs" || need_deb+=("$lib")
done
if [ ${#need_deb[@]} -gt 0 ]; then
  log "installing Debian libraries for: ${need_deb[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libusb-1.0-0 libgomp1 libgl1 >/dev/null
fi
for tool in cmake make gcc g++; do
  command -v "$tool" >/dev/null || { echo "setup: $tool is required (apt-get install cmake build-essential)" >&2; exit 1; }
done

# --- 2. virtualenv (the ROS wheels exist for CPython 3.11 and 3.12)
if [ ! -x "$VENV/bin/python" ]; then
  PY=""
  for cand in python3.11 python3.12 python3; do
    if command -v "$cand" >/dev/null && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] not in ((3, 11), (3, 12)))'; then
      PY=$cand; break
    fi
  done
  [ -n "$PY" ] || { echo "setup: needs CPython 3.11 or 3.12" >&2; exit 1; }
  log "creating $VENV with $($PY --version)"
  "$PY" -m venv "$VENV"
fi
if ! cmp -s requirements.txt "$VENV/.requirements.installed"; then
  log "installing pinned Python packages (a few minutes the first time)"
  "$VENV/bin/pip" install -q --upgrade pip wheel
  "$VENV/bin/pip" install -q -r requirements.txt -c constraints.txt
  # scene-synthesizer asks for trimesh[easy], which brings Embree (embreex). Nothing here casts
  # rays with it, and it reserves enough address space that a child loading an untrusted asset
  # under a 500 MB limit hangs in OpenBLAS instead of failing with the limit's message.
  "$VENV/bin/pip" uninstall -q -y embreex
  cp requirements.txt "$VENV/.requirements.installed"
fi
"$VENV/bin/python" tools/patch_ros_cmake.py

# --- 3. interfaces
MSG_PKGS=(aa_interfaces vendor_msgs/tf2_msgs vendor_msgs/moveit_msgs)
iface_hash=$(cat $(find "${MSG_PKGS[@]}" -type f | sort) | sha256sum | cut -d' ' -f1)
if [ "$(cat "$VENV/.aa_interfaces.built" 2>/dev/null)" != "$iface_hash" ] || \
   ! "$VENV/bin/python" -c 'import aa_interfaces.msg, tf2_msgs.msg, moveit_msgs.msg' 2>/dev/null; then
  log "building aa_interfaces, tf2_msgs and moveit_msgs with colcon (a few minutes)"
  mkdir -p build
  export AMENT_PREFIX_PATH=$VENV CMAKE_PREFIX_PATH=$VENV PATH=$VENV/bin:$PATH
  "$VENV/bin/colcon" --log-base build/log build --base-paths "${MSG_PKGS[@]}" \
      --build-base build --install-base "$VENV" --merge-install \
      --event-handlers console_cohesion- --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" \
      -DBUILD_TESTING=OFF >build/colcon.log 2>&1 || { tail -40 build/colcon.log; exit 1; }
  echo "$iface_hash" > "$VENV/.aa_interfaces.built"
fi

# --- 4. the package and its CLI (again when setup.py changed: new console scripts)
if [ ! -x "$VENV/bin/aa" ] || ! "$VENV/bin/python" -c 'import aa_cli.main' 2>/dev/null || \
   ! cmp -s setup.py "$VENV/.setup_py.installed"; then
  log "installing annotate_anything (editable)"
  "$VENV/bin/pip" install -q --no-deps --no-build-isolation -e . 2>&1 | grep -v -i deprecat || true
  if [ -x "$VENV/bin/aa" ]; then cp setup.py "$VENV/.setup_py.installed"; fi
fi
# --- 5. test assets
"$VENV/bin/python" tools/fetch_assets.py
"$VENV/bin/python" -c 'import rclpy, aa_interfaces.msg, tf2_msgs.msg, moveit_msgs.msg, pybullet, coal, pinocchio, open3d, trimesh, mcap' \
  || { echo "setup: the environment is incomplete" >&2; exit 1; }
log "ready: $VENV/bin/aa"
