#!/usr/bin/env bash
# Installs ROS 1 (Noetic-era packages from Debian 12) and the tools the tests use, by apt.
# Used by .ci/run and by the README's ROS section: the one list of Debian packages.
# Run as root (CI) or with sudo. Skips apt when everything is already there.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive

ROS_PACKAGES="python3-rospy python3-rosmaster python3-rosbag python3-rostopic python3-rosnode \
python3-rosparam python3-roslaunch python3-geometry-msgs python3-sensor-msgs python3-nav-msgs \
python3-std-msgs python3-venv python3-tk xvfb"

if command -v rosmaster >/dev/null && command -v Xvfb >/dev/null \
    && /usr/bin/python3 -c "import rospy, rosbag, nav_msgs.msg, tkinter" 2>/dev/null; then
    exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -qq
# shellcheck disable=SC2086
$SUDO apt-get install -y -qq --no-install-recommends $ROS_PACKAGES >/dev/null
