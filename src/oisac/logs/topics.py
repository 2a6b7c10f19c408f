"""The topics of a run's log: which message each control step and each camera frame gives.

Per control step (a row of the run's CSV log, 10 Hz):

| topic | type | from the row |
|---|---|---|
| ``/tf`` | tf2_msgs/TFMessage | world -> ``leader``, world -> ``follower`` |
| ``/leader/pose``, ``/follower/pose`` | geometry_msgs/PoseStamped | true world poses |
| ``/follower/cmd_vel`` | geometry_msgs/TwistStamped | ``v_f``, ``omega_f`` (the follower's command) |
| ``/leader/velocity`` | geometry_msgs/TwistStamped | ``v_l``, ``omega_l`` (true) |
| ``/leader/velocity_received`` | geometry_msgs/TwistStamped | ``v_rx``, ``omega_rx`` (steps with a packet) |
| ``/follower/leader_velocity`` | geometry_msgs/TwistStamped | ``v_hat``, ``omega_hat`` (its estimate) |
| ``/formation_error`` | oisac_msgs/FormationError | errors, true / desired / measured relative pose |
| ``/follower/status`` | oisac_msgs/FollowerStatus | flags, targets, the leader's profile command |
| ``/diagnostics`` | diagnostic_msgs/DiagnosticArray | the follower's state as a level and key-values |

Per decoded camera frame (stamped with its exposure time): ``/camera/image/compressed``
(sensor_msgs/CompressedImage, JPEG, with the detections drawn) and ``/link/packet``
(oisac_msgs/Packet: the receiver's status and packet).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from oisac.link.results import RxResult
from oisac.logs.messages import Messages, to_ns

__all__ = ["FRAME_TOPICS", "ROW_TOPICS", "TOPICS", "frame_messages", "row_messages"]

ROW_TOPICS = {
    "/tf": "tf2_msgs/msg/TFMessage",
    "/leader/pose": "geometry_msgs/msg/PoseStamped",
    "/follower/pose": "geometry_msgs/msg/PoseStamped",
    "/follower/cmd_vel": "geometry_msgs/msg/TwistStamped",
    "/leader/velocity": "geometry_msgs/msg/TwistStamped",
    "/leader/velocity_received": "geometry_msgs/msg/TwistStamped",
    "/follower/leader_velocity": "geometry_msgs/msg/TwistStamped",
    "/formation_error": "oisac_msgs/msg/FormationError",
    "/follower/status": "oisac_msgs/msg/FollowerStatus",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
FRAME_TOPICS = {
    "/camera/image/compressed": "sensor_msgs/msg/CompressedImage",
    "/link/packet": "oisac_msgs/msg/Packet",
}
TOPICS = {**ROW_TOPICS, **FRAME_TOPICS}

_DIAG_KEYS = ("markers", "trusted", "packet", "visible", "fault", "distance", "eps_x", "eps_y", "eps_gamma")


def _level(row: Mapping[str, float]) -> tuple[int, str]:
    """Diagnostic level (0 OK, 1 WARN, 2 ERROR) and message of the follower's state."""
    if not row["visible"]:
        return 2, "leader out of the camera's view"
    if not row["trusted"]:
        return 2, "source distrusted: sensing alone"
    if not row["markers"]:
        return 1, "no fresh markers"
    if not row["packet"]:
        return 1, "no packet"
    return 0, "markers and packet"


def _diagnostics(m: Messages, ns: int, row: Mapping[str, float]) -> Any:
    level, text = _level(row)
    values = [m.make("diagnostic_msgs/msg/KeyValue", key=k, value=f"{row[k]:.6g}") for k in _DIAG_KEYS]
    status = m.make(
        "diagnostic_msgs/msg/DiagnosticStatus",
        level=level,
        name="oisac/follower",
        message=text,
        hardware_id="follower",
        values=values,
    )
    return m.make("diagnostic_msgs/msg/DiagnosticArray", header=m.header(ns, ""), status=[status])


def row_messages(m: Messages, row: Mapping[str, float]) -> list[tuple[str, Any]]:
    """The ``(topic, message)`` pairs of one control step, all stamped with the row's ``t``."""
    ns = to_ns(row["t"])
    leader = (float(row["leader_x"]), float(row["leader_y"]), float(row["leader_theta"]))
    follower = (float(row["follower_x"]), float(row["follower_y"]), float(row["follower_theta"]))
    tf = m.make(
        "tf2_msgs/msg/TFMessage",
        transforms=[m.transform(ns, "leader", *leader), m.transform(ns, "follower", *follower)],
    )
    out: list[tuple[str, Any]] = [
        ("/tf", tf),
        ("/leader/pose", m.pose_stamped(ns, *leader)),
        ("/follower/pose", m.pose_stamped(ns, *follower)),
        ("/follower/cmd_vel", m.twist_stamped(ns, "follower", row["v_f"], row["omega_f"])),
        ("/leader/velocity", m.twist_stamped(ns, "leader", row["v_l"], row["omega_l"])),
    ]
    v_rx, omega_rx = float(row["v_rx"]), float(row["omega_rx"])
    if math.isfinite(v_rx) and math.isfinite(omega_rx):
        out.append(("/leader/velocity_received", m.twist_stamped(ns, "leader", v_rx, omega_rx)))
    out += [
        ("/follower/leader_velocity", m.twist_stamped(ns, "leader", row["v_hat"], row["omega_hat"])),
        ("/formation_error", m.fields_of(ROW_TOPICS["/formation_error"], row, ns, "follower")),
        ("/follower/status", m.fields_of(ROW_TOPICS["/follower/status"], row, ns, "follower")),
        ("/diagnostics", _diagnostics(m, ns, row)),
    ]
    return out


def frame_messages(
    m: Messages, t: float, jpeg: bytes, result: RxResult, stats: Mapping[str, float] | None = None
) -> list[tuple[str, Any]]:
    """The image and the packet of one decoded camera frame exposed at ``t``.

    Args:
        m: The message builders.
        t: Exposure time, seconds.
        jpeg: The image with its detections drawn, JPEG-encoded.
        result: What the receiver got from the frame.
        stats: The frame's entry in :attr:`RunLog.frames` (point error, blur, receiver time),
            or None (those fields are NaN).
    """
    ns = to_ns(t)
    stats = stats or {}
    packet = result.packet
    points = np.zeros(0) if result.points is None else np.asarray(result.points, dtype=np.float64).ravel()
    msg = m.make(
        FRAME_TOPICS["/link/packet"],
        header=m.header(ns, "camera"),
        status=str(result.status),
        reason=result.reason,
        ok=packet is not None,
        markers_found=result.points is not None,
        tracked=bool(result.tracked),
        v=math.nan if packet is None else float(packet.v),
        omega=math.nan if packet is None else float(packet.omega),
        seq=-1 if packet is None or packet.seq is None else int(packet.seq),
        accel_v=0 if packet is None else int(packet.accel[0]),
        accel_omega=0 if packet is None else int(packet.accel[1]),
        points=points,
        contrast=float(result.contrast),
        point_err_px=float(stats.get("point_err_px", math.nan)),
        blur_px=float(stats.get("blur_px", math.nan)),
        rx_ms=float(stats.get("rx_ms", math.nan)),
        sightings=len(result.sightings),
    )
    return [("/camera/image/compressed", m.compressed_image(ns, jpeg)), ("/link/packet", msg)]
