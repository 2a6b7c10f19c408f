"""How a follower decides: the settings that define the ``oisac``, ``paper`` and ``ekf`` followers."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from oisac.control.column import ColumnParams
from oisac.control.freshness import FreshnessParams
from oisac.control.law import Gains, HeadingWeight, VelocityLimits
from oisac.errors import InputError
from oisac.estimation.camera_yaw import YawCalibrationParams, check_calibration
from oisac.estimation.leader import LeaderEkfSettings
from oisac.estimation.track import TrackParams

__all__ = ["FollowerConfig"]

KINDS = ("oisac", "paper", "ekf")
GATES = ("oisac", "paper")
LINK_MODES = ("default", "paper")


@dataclass(frozen=True)
class FollowerConfig:
    """How the follower decides.

    Attributes:
        kind: ``"oisac"`` or ``"paper"`` (received leader velocity) or ``"ekf"``
            (EKF-estimated). Build a follower with :meth:`for_kind` (or :meth:`paper`) to get
            the settings that define it.
        period: Control period, seconds (the paper's 0.1 s).
        hold_time: Seconds to keep the last pose measurement before commanding a stop.
        packet_hold_time: Seconds the ``oisac`` follower keeps the last received velocity
            without a fresh packet (a packet whose sequence number did not advance is not
            fresh) before commanding a stop.
        smoother: Apply the acceleration smoother.
        brake_decel: The smoother's braking limit, m/s^2 (>= the acceleration limit).
        predict: Carry the received velocity forward over ``link_latency`` plus the command's
            delay at the leader's transmitted acceleration state.
        link_latency: Expected age of a packet when its frame is captured, seconds (display
            pipeline: T_tx plus half a publication period).
        actuation_delay: From the control step to the base moving, seconds (half a period plus
            the base's response time).
        estimator: Pose estimator, ``"planar"`` or ``"paper"``.
        gate: ``"oisac"`` (:class:`PlausibilityGate`: widens after gaps, slowing always
            plausible) or ``"paper"`` (:class:`PaperGate`: the paper's fixed bound).
        link_mode: The screen link's mode, ``"default"`` or ``"paper"`` (both robots use it).
        authenticated: The link has a key: take the pose only from frames whose packet was
            accepted, so that a look-alike screen never becomes the pose measurement.
        gains: Control gains.
        heading_weight: The law's heading weight near the set-point (our law); None: the
            paper's law, all three rows weighed alike (:func:`~oisac.control.law.control_law`).
        camera_yaw: The camera's yaw on the robot, rad, as a calibration drive estimated it
            (:mod:`oisac.estimation.camera_yaw`); every pose measurement is turned back by it.
        camera_yaw_weight: How many samples ``camera_yaw`` was estimated from (0: it is used
            only until the follower's own estimate has ``yaw.min_samples`` samples).
        learn_yaw: Keep estimating the camera's yaw while driving (from the leader's straight
            stretches) and correct the poses by the estimate.
        yaw: When a stretch of the leader's track counts as a sample of the yaw.
        limits: Velocity and acceleration limits.
        ekf: Noise settings of the EKF follower.
        crosscheck: Check sensing against communication (:mod:`oisac.control.sources`): each
            screen against the leader's track, its packets' velocity against its measured
            motion; sequence numbers must advance within their window, and a packet without
            one is fresh only while its content changes or the motion agrees.
        safety: Cap the speed towards the leader by the measured gap
            (:mod:`oisac.control.safety`), whatever the link says.
        min_distance: The safety filter's closest centre-to-centre distance, m.
        leader_rate: The leader's publication rate, Hz (SPEC 20 Hz): how fast its sequence
            numbers and counters advance.
        track: Error budget of the cross-checks.
        freshness: Clock, stamp and sequence-number rules.
        column: The column design (:mod:`oisac.control.column`): whether this follower's
            screen relays the column leader's speed behind it, and uses the relays of the robot
            ahead (default: predecessor-only, no relays).
        plans: Take the leader's plan packets (:mod:`oisac.control.preview`): a planned
            slow-down caps the velocity feed-forward from the moment it is due. Only a leader
            whose planner shows its plans sends them (default mode only).
    """

    kind: str = "oisac"
    period: float = 0.1
    hold_time: float = 0.5
    packet_hold_time: float = 1.0
    smoother: bool = True
    brake_decel: float = 1.0
    predict: bool = True
    link_latency: float = 0.085
    actuation_delay: float = 0.1
    estimator: str = "planar"
    gate: str = "oisac"
    link_mode: str = "default"
    authenticated: bool = False
    gains: Gains = field(default_factory=Gains)
    heading_weight: HeadingWeight | None = field(default_factory=HeadingWeight)
    camera_yaw: float = 0.0
    camera_yaw_weight: int = 0
    learn_yaw: bool = True
    yaw: YawCalibrationParams = field(default_factory=YawCalibrationParams)
    limits: VelocityLimits = field(default_factory=VelocityLimits)
    ekf: LeaderEkfSettings = field(default_factory=LeaderEkfSettings)
    crosscheck: bool = True
    safety: bool = True
    min_distance: float = 0.40
    leader_rate: float = 20.0
    track: TrackParams = field(default_factory=TrackParams)
    freshness: FreshnessParams = field(default_factory=FreshnessParams)
    column: ColumnParams = field(default_factory=ColumnParams)
    plans: bool = True

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"follower must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.gate not in GATES:
            raise InputError(f"FollowerConfig.gate must be one of {', '.join(GATES)}, got {self.gate!r}")
        if self.link_mode not in LINK_MODES:
            raise InputError(
                f"FollowerConfig.link_mode must be one of {', '.join(LINK_MODES)}, got {self.link_mode!r}"
            )
        if self.column.relays and self.link_mode != "default":
            raise InputError("FollowerConfig.column relays need the default link mode")
        if self.predict and self.link_mode != "default":
            raise InputError("FollowerConfig.predict needs the default link mode (the acceleration state)")
        numbers = ("period", "hold_time", "packet_hold_time", "link_latency", "actuation_delay")
        for name in (*numbers, "min_distance", "leader_rate"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise InputError(f"FollowerConfig.{name} must be a non-negative number, got {value!r}")
        if self.period <= 0:
            raise InputError("FollowerConfig.period must be positive")
        check_calibration(
            self.camera_yaw,
            self.camera_yaw_weight,
            self.yaw,
            ("FollowerConfig.camera_yaw", "FollowerConfig.camera_yaw_weight"),
        )

    @classmethod
    def paper(cls, **common: Any) -> FollowerConfig:
        """The paper's follower: paper link mode, closed-form pose, symmetric smoother, its gate.

        As written in the paper, it has neither the cross-checks nor the safety filter, weighs
        the law's three rows alike and learns no camera yaw (a ``camera_yaw`` from a
        calibration may still be given to it).

        Args:
            common: Settings shared by all followers (period, hold_time, smoother, limits,
                gains, link_latency, actuation_delay, authenticated). The fields that define
                the paper's follower (kind, link_mode, estimator, brake_decel, predict, gate)
                cannot be overridden.

        Raises:
            InputError: ``common`` names a defining field.
        """
        fixed = {"kind", "link_mode", "estimator", "brake_decel", "predict", "gate", "crosscheck", "safety"}
        fixed |= {"plans", "heading_weight", "learn_yaw"}
        clash = sorted(fixed & set(common))
        if clash:
            raise InputError(f"the paper follower fixes {', '.join(clash)}")
        limits = common.get("limits", VelocityLimits())
        return cls(
            kind="paper",
            link_mode="paper",
            estimator="paper",
            brake_decel=limits.dv_max,  # symmetric: braking no harder than accelerating
            predict=False,
            gate="paper",
            crosscheck=False,
            safety=False,
            plans=False,
            heading_weight=None,  # the paper's law
            learn_yaw=False,  # the paper calibrates nothing on the move
            **common,
        )

    @classmethod
    def for_kind(cls, kind: str, **settings: Any) -> FollowerConfig:
        """The follower named ``kind`` (``oisac``, ``paper`` or ``ekf``).

        Args:
            kind: Which follower.
            settings: Further fields. For ``paper`` only the shared ones (see :meth:`paper`);
                ``oisac`` and ``ekf`` take any field (their defaults are our design).

        Raises:
            InputError: Unknown kind or a field the kind does not allow.
        """
        if kind == "paper":
            return cls.paper(**settings)
        if kind not in KINDS:
            raise InputError(f"follower must be one of {', '.join(KINDS)}, got {kind!r}")
        return cls(kind=kind, **settings)
