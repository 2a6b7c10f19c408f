"""Export a simulator run log (the CSV of ``oisac run`` / ``oisac experiments``) as a ROS bag.

ROS 1 bags and ROS 2 bags (sqlite3 or MCAP storage) are written with rosbags: no ROS install is
needed. Messages are standard ``geometry_msgs`` types, stamped with the simulated time.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
from pathlib import Path
from typing import Literal

from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores

from oisac.errors import ConfigError
from oisac.logs.csvlog import read_log_csv
from oisac.logs.messages import Messages, to_ns

__all__ = ["ROS2_STORE", "TOPICS", "export_bag"]

ROS2_STORE = Stores.ROS2_JAZZY  # the message definitions of the ROS 2 bags (same in Humble)
_POSE2D, _TWIST, _TWIST_STAMPED = (
    "geometry_msgs/msg/Pose2D",
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
)

# topic -> (message type, CSV columns)
TOPICS = {
    "/truth/relative_pose": (_POSE2D, ("x", "y", "gamma")),
    "/truth/formation_error": (_POSE2D, ("eps_x", "eps_y", "eps_gamma")),
    "/truth/leader_pose": (_POSE2D, ("leader_x", "leader_y", "leader_theta")),
    "/truth/follower_pose": (_POSE2D, ("follower_x", "follower_y", "follower_theta")),
    "/follower/pose": (_POSE2D, ("x_meas", "y_meas", "gamma_meas")),
    "/leader/velocity": (_TWIST_STAMPED, ("v_l", "omega_l")),
    "/leader/velocity_received": (_TWIST_STAMPED, ("v_rx", "omega_rx")),
    "/follower/leader_velocity": (_TWIST_STAMPED, ("v_hat", "omega_hat")),
    "/mobile_base/commands/velocity": (_TWIST, ("v_f", "omega_f")),
}


def _message(m: Messages, kind: str, values: list[float], ns: int) -> object:
    if kind == _POSE2D:
        return m.pose2d(*values)
    if kind == _TWIST:
        return m.twist(*values)
    return m.twist_stamped(ns, "", *values)


def export_bag(
    csv_path: Path,
    bag_path: Path,
    t0: float = 0.0,
    *,
    ros2: bool = False,
    storage: Literal["sqlite3", "mcap"] = "sqlite3",
) -> int:
    """Write the log's rows as messages on :data:`TOPICS`, stamped ``t0 + t``.

    Rows whose values for a topic are NaN (no measurement, no packet) are left out of that topic.

    Args:
        csv_path: The run's CSV log.
        bag_path: The ROS 1 bag file to write (replaced if it exists), or with ``ros2`` the ROS 2
            bag folder (which must not exist).
        t0: Time of the log's ``t = 0``, seconds.
        ros2: Write a ROS 2 bag (format version 8) instead of a ROS 1 bag.
        storage: The ROS 2 bag's storage, ``sqlite3`` or ``mcap``.

    Returns:
        The number of messages written.

    Raises:
        ConfigError: The CSV is missing, empty, malformed or lacks a column; the ROS 2 bag's
            folder exists; ``storage`` is unknown.
    """
    if storage not in ("sqlite3", "mcap"):
        raise ConfigError(f"bag storage must be sqlite3 or mcap, got {storage!r}")
    needed = {"t", *(c for _, cols in TOPICS.values() for c in cols)}
    rows = read_log_csv(csv_path, needed)
    if ros2 and os.path.lexists(bag_path):
        raise ConfigError(f"{bag_path} exists: a ROS 2 bag is a new folder, give another name")
    m = Messages(ROS2_STORE if ros2 else Stores.ROS1_NOETIC)
    target = bag_path if ros2 else bag_path.with_name(f".{bag_path.name}.{os.getpid()}.tmp")
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer2(target, version=8, storage_plugin=plugin) if ros2 else Writer1(target)
    count = 0
    try:
        with writer:
            conns = {
                topic: writer.add_connection(topic, kind, typestore=m.typestore)
                for topic, (kind, _) in TOPICS.items()
            }
            for row in rows:
                ns = to_ns(t0 + row["t"])
                for topic, (kind, cols) in TOPICS.items():
                    values = [row[c] for c in cols]
                    if any(math.isnan(v) for v in values):
                        continue
                    writer.write(conns[topic], ns, m.serialize(_message(m, kind, values, ns)))
                    count += 1
        if not ros2:
            os.replace(target, bag_path)
    except BaseException:  # nothing half-written stays behind (the ROS 2 folder is new: ours)
        with contextlib.suppress(OSError):
            if ros2:
                shutil.rmtree(target)
            else:
                target.unlink()
        raise
    return count
