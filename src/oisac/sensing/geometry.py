"""Where the leader's screen is in the follower's camera frame (SPEC, paper Sec. III).

Frames: follower frame F is x forward, y left, z up; the camera optical frame is z along the
optical axis (= F's x), x right, y down, with its centre ``d_f`` ahead of F's origin and level
with the screen centre O. The screen faces backwards, perpendicular to the leader's heading,
and O lies ``d_l`` behind the leader's origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from oisac.errors import InputError
from oisac.link.layout import ScreenLayout

__all__ = ["Mount", "RelativePose", "screen_points_camera", "viewing_angle"]


@dataclass(frozen=True)
class Mount:
    """Mounting geometry both robots know (SPEC defaults).

    Attributes:
        d_l: Distance of the screen centre O behind the leader's origin, metres.
        d_f: Distance of the camera centre ahead of the follower's origin, metres.
    """

    d_l: float = 0.275
    d_f: float = -0.017

    def __post_init__(self) -> None:
        for name in ("d_l", "d_f"):
            if not math.isfinite(getattr(self, name)):
                raise InputError(f"Mount.{name} must be finite")


@dataclass(frozen=True)
class RelativePose:
    """Leader pose in the follower frame F.

    Attributes:
        x: Leader origin ahead of the follower, metres.
        y: Leader origin to the follower's left, metres.
        gamma: Leader heading minus follower heading, radians.
    """

    x: float
    y: float
    gamma: float

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.x, self.y, self.gamma)):
            raise InputError(f"RelativePose must be finite, got {self}")

    def as_array(self) -> np.ndarray:
        """``[x, y, gamma]`` as a float64 array."""
        return np.array([self.x, self.y, self.gamma], dtype=np.float64)

    @classmethod
    def from_screen_distance(
        cls, distance: float, gamma: float = 0.0, mount: Mount | None = None
    ) -> RelativePose:
        """Pose with the screen centre O on the optical axis at ``distance`` (SPEC's "distance").

        Args:
            distance: Camera centre to O along the optical axis, metres.
            gamma: View angle, radians.
            mount: Mounting geometry (SPEC default if None).
        """
        m = mount or Mount()
        return cls(
            x=m.d_f + distance + m.d_l * math.cos(gamma),
            y=m.d_l * math.sin(gamma),
            gamma=gamma,
        )


def screen_points_camera(
    pose: RelativePose, layout: ScreenLayout, mount: Mount, pts_px: np.ndarray
) -> np.ndarray:
    """3-D positions of screen pixels in the camera optical frame.

    Args:
        pose: Leader pose in F.
        layout: Screen layout (panel size and pitch).
        mount: Mounting geometry.
        pts_px: (N, 2) screen pixel coordinates.

    Returns:
        (N, 3) points in the camera optical frame, metres.
    """
    pts = np.asarray(pts_px, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"pts_px must have shape (N, 2), got {pts.shape}")
    uv = layout.screen_to_metric(pts)
    c, s = math.cos(pose.gamma), math.sin(pose.gamma)
    ox = pose.x - mount.d_l * c
    oy = pose.y - mount.d_l * s
    # screen "right" as seen from behind the leader is its heading turned by -90 deg
    fx = ox + uv[:, 0] * s
    fy = oy - uv[:, 0] * c
    return np.stack([-fy, -uv[:, 1], fx - mount.d_f], axis=1)


def viewing_angle(pose: RelativePose, mount: Mount) -> float:
    """Angle between the screen's normal and the line from O to the camera, radians."""
    c, s = math.cos(pose.gamma), math.sin(pose.gamma)
    ox = pose.x - mount.d_l * c - mount.d_f
    oy = pose.y - mount.d_l * s
    norm = math.hypot(ox, oy)
    if norm == 0:
        return 0.0
    cosang = (ox * c + oy * s) / norm
    return math.acos(max(-1.0, min(1.0, cosang)))
