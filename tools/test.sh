#!/usr/bin/env bash
# The README's test command: installs what the tests need (Debian's ROS 1 packages, a venv
# that sees them, the package with its test extras), then runs the whole suite on every core
# (pytest-xdist; pass -n 0 to run it in one process).
set -euo pipefail
cd "$(dirname "$0")/.."

ROS_PACKAGES=(ros-core python3-rospy python3-std-msgs python3-geometry-msgs python3-nav-msgs
              python3-sensor-msgs python3-visualization-msgs python3-tf2-msgs python3-rosbag)
missing=()
for pkg in "${ROS_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

VENV=${TESTBED_VENV:-.venv-test}
if [ ! -x "$VENV/bin/python" ]; then
  /usr/bin/python3 -m venv --system-site-packages "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e '.[test,dask]'

set +e
"$VENV/bin/python" -m pytest -q -n auto "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests"
  exit 0
fi
exit "$rc"
