"""Export a simulator run log (the CSV of ``oisac run`` / ``oisac experiments``) as a ROS 1 bag."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import rosbag
import rospy
from geometry_msgs.msg import Pose2D, Twist, TwistStamped

from oisac.errors import ConfigError

__all__ = ["TOPICS", "export_bag"]

# topic -> (message type, CSV columns)
TOPICS = {
    "/truth/relative_pose": (Pose2D, ("x", "y", "gamma")),
    "/truth/formation_error": (Pose2D, ("eps_x", "eps_y", "eps_gamma")),
    "/follower/pose": (Pose2D, ("x_meas", "y_meas", "gamma_meas")),
    "/leader/velocity": (TwistStamped, ("v_l", "omega_l")),
    "/follower/leader_velocity": (TwistStamped, ("v_hat", "omega_hat")),
    "/mobile_base/commands/velocity": (Twist, ("v_f", "omega_f")),
}


def export_bag(csv_path: Path, bag_path: Path, t0: float = 0.0) -> int:
    """Write the log's rows as messages on :data:`TOPICS`, stamped ``t0 + t``.

    Rows whose values for a topic are NaN (no measurement) are left out of that topic.

    Returns:
        The number of messages written.

    Raises:
        ConfigError: The CSV is missing, empty or lacks a column.
    """
    try:
        with csv_path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as err:
        raise ConfigError(f"cannot read {csv_path}: {err}") from None
    if not rows:
        raise ConfigError(f"{csv_path}: no rows")
    needed = {"t", *(c for _, cols in TOPICS.values() for c in cols)}
    missing = sorted(needed - set(rows[0]))
    if missing:
        raise ConfigError(f"{csv_path}: missing column(s) {', '.join(missing)}")
    count = 0
    with rosbag.Bag(str(bag_path), "w") as bag:
        for row in rows:
            stamp = rospy.Time.from_sec(t0 + float(row["t"]))
            for topic, (kind, cols) in TOPICS.items():
                values = [float(row[c]) for c in cols]
                if any(math.isnan(v) for v in values):
                    continue
                if kind is Pose2D:
                    msg = Pose2D(x=values[0], y=values[1], theta=values[2])
                else:
                    twist = Twist()
                    twist.linear.x, twist.angular.z = values
                    if kind is TwistStamped:
                        msg = TwistStamped()
                        msg.header.stamp = stamp
                        msg.twist = twist
                    else:
                        msg = twist
                bag.write(topic, msg, stamp)
                count += 1
    return count
