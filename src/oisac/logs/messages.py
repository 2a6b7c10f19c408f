"""ROS messages of a run, built with rosbags' typestores (no ROS install needed).

One :class:`Messages` object wraps a typestore (ROS 1 Noetic by default, or a ROS 2 one) with
oisac's own message types registered, and builds the messages of the run's topics from a log
row (one control step) or a decoded camera frame. Times are the simulated seconds, as integer
nanoseconds (:func:`to_ns`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = ["CUSTOM_TYPES", "WORLD", "Messages", "to_ns"]

WORLD = "world"  # the fixed frame both robots' poses are in

# oisac's own message types (ROS 1 .msg syntax; they need no ROS package to be read: the MCAP
# file and the bags carry their definitions)
CUSTOM_TYPES = {
    "oisac_msgs/msg/FormationError": """std_msgs/Header header
float64 eps_x
float64 eps_y
float64 eps_gamma
float64 x
float64 y
float64 gamma
float64 x_bar
float64 y_bar
float64 gamma_bar
float64 x_meas
float64 y_meas
float64 gamma_meas
float64 distance
""",
    "oisac_msgs/msg/FollowerStatus": """std_msgs/Header header
bool markers
bool trusted
bool packet
bool visible
bool fault
float64 v_f_target
float64 omega_f_target
float64 v_l_cmd
float64 omega_l_cmd
""",
    "oisac_msgs/msg/Packet": """std_msgs/Header header
string status
string reason
bool ok
bool markers_found
bool tracked
float64 v
float64 omega
int32 seq
int8 accel_v
int8 accel_omega
float64[] points
float64 contrast
float64 point_err_px
float64 blur_px
float64 rx_ms
int32 sightings
""",
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
}


def to_ns(t: float) -> int:
    """Seconds as integer nanoseconds (the stamps of every message)."""
    return round(t * 1e9)


class Messages:
    """Message builders over one typestore.

    Args:
        store: ``Stores.ROS1_NOETIC`` (default) or a ROS 2 store.
    """

    def __init__(self, store: Stores = Stores.ROS1_NOETIC) -> None:
        self.typestore: Typestore = get_typestore(store)
        self.ros1 = store is Stores.ROS1_NOETIC
        types: dict[str, Any] = {}
        for name, text in CUSTOM_TYPES.items():
            if name not in self.typestore.types:
                types.update(get_types_from_msg(text, name))
        self.typestore.register(types)

    def make(self, msgtype: str, **fields: Any) -> Any:
        """A message of type ``msgtype`` (e.g. ``geometry_msgs/msg/Pose2D``) from its fields."""
        return self.typestore.types[msgtype](**fields)

    def serialize(self, msg: Any) -> bytes:
        """``msg`` in the store's wire format (ROS 1, or CDR for ROS 2)."""
        if self.ros1:
            return bytes(self.typestore.serialize_ros1(msg, msg.__msgtype__))
        return bytes(self.typestore.serialize_cdr(msg, msg.__msgtype__))

    def header(self, ns: int, frame_id: str) -> Any:
        """A ``std_msgs/Header`` stamped ``ns`` (ROS 1: ``seq`` 0, as the recorder leaves it to the bag)."""
        stamp = self.make("builtin_interfaces/msg/Time", sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        if not self.ros1:
            return self.make("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)
        return self.make("std_msgs/msg/Header", seq=0, stamp=stamp, frame_id=frame_id)

    def pose2d(self, x: float, y: float, theta: float) -> Any:
        """A ``geometry_msgs/Pose2D``."""
        return self.make("geometry_msgs/msg/Pose2D", x=x, y=y, theta=theta)

    def twist(self, v: float, omega: float) -> Any:
        """A ``geometry_msgs/Twist``: ``v`` forward, ``omega`` about z."""
        zero = self.make("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0)
        return self.make(
            "geometry_msgs/msg/Twist",
            linear=self.make("geometry_msgs/msg/Vector3", x=float(v), y=0.0, z=0.0),
            angular=dataclasses.replace(zero, z=float(omega)),
        )

    def twist_stamped(self, ns: int, frame_id: str, v: float, omega: float) -> Any:
        """A ``geometry_msgs/TwistStamped``."""
        return self.make(
            "geometry_msgs/msg/TwistStamped", header=self.header(ns, frame_id), twist=self.twist(v, omega)
        )

    def _quaternion(self, theta: float) -> Any:
        return self.make(
            "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2)
        )

    def pose_stamped(self, ns: int, x: float, y: float, theta: float) -> Any:
        """A ``geometry_msgs/PoseStamped`` of a planar pose in the world frame."""
        pose = self.make(
            "geometry_msgs/msg/Pose",
            position=self.make("geometry_msgs/msg/Point", x=x, y=y, z=0.0),
            orientation=self._quaternion(theta),
        )
        return self.make("geometry_msgs/msg/PoseStamped", header=self.header(ns, WORLD), pose=pose)

    def transform(self, ns: int, child: str, x: float, y: float, theta: float) -> Any:
        """A ``geometry_msgs/TransformStamped`` from the world frame to ``child``."""
        transform = self.make(
            "geometry_msgs/msg/Transform",
            translation=self.make("geometry_msgs/msg/Vector3", x=x, y=y, z=0.0),
            rotation=self._quaternion(theta),
        )
        return self.make(
            "geometry_msgs/msg/TransformStamped",
            header=self.header(ns, WORLD),
            child_frame_id=child,
            transform=transform,
        )

    def compressed_image(self, ns: int, jpeg: bytes) -> Any:
        """A ``sensor_msgs/CompressedImage`` holding a JPEG."""
        return self.make(
            "sensor_msgs/msg/CompressedImage",
            header=self.header(ns, "camera"),
            format="jpeg",
            data=np.frombuffer(jpeg, dtype=np.uint8),
        )

    def fields_of(self, msgtype: str, row: Mapping[str, float], ns: int, frame_id: str) -> Any:
        """A message of one of oisac's types, every field but the header taken from ``row``."""
        cls: Any = self.typestore.types[msgtype]
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name == "__msgtype__":
                continue
            if f.name == "header":
                values["header"] = self.header(ns, frame_id)
            elif f.type == "bool":
                values[f.name] = bool(row[f.name])
            else:
                values[f.name] = float(row[f.name])
        return cls(**values)
