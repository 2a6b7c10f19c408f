"""The follower's control step, shared by the simulator and the ROS node.

Each frame that arrives is checked by sensing against communication
(:mod:`oisac.control.sources`): of the screens in it, the one where the leader's track expects
it, whose packets' motion agrees with what the camera sees. Each period the follower takes the
newest such measurement, gates the leader velocity (received over the screen link for the
``oisac`` and ``paper`` followers, estimated by the EKF for the ``ekf`` benchmark; a fresh packet
must advance its sequence number, :mod:`oisac.control.freshness`), limits it to what sensing
corroborates, runs the control law, caps the speed towards the leader by the measured gap
(:mod:`oisac.control.safety`) and smooths the command for the base.

The three followers, all defined here (:meth:`FollowerConfig.for_kind`):

* ``oisac``: our design. Default link mode (sequence numbers, the leader's acceleration state),
  the planar pose estimator, velocity prediction over the link's and the actuation's delay,
  braking at up to 1.0 m/s^2, a gate that widens after gaps and always lets a slowing leader
  through, the cross-checks and the safety filter.
* ``paper``: the paper as written. Paper link mode (8-bit velocities, no sequence number, no
  acceleration state), the paper's closed-form pose, no prediction, the paper's symmetric
  smoother (braking limit = acceleration limit, 0.5 m/s^2) and its gate (a fixed bound
  ``|u(t) - u(t - dt)| <= N a dt``); neither cross-checks nor the safety filter.
* ``ekf``: the benchmark. The same law, smoother and gate as ``oisac``, with the leader's
  velocity estimated by an EKF from the pose of *every* decoded frame (each at its exposure
  stamp) and the follower's own odometry, instead of received; the screen chosen by the same
  track, and the same safety filter.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from oisac.control.column import ColumnLink, Headway
from oisac.control.config import FollowerConfig
from oisac.control.ekf_runner import EkfRunner
from oisac.control.freshness import PacketFreshness, StepClock
from oisac.control.gate import PaperGate, PlausibilityGate
from oisac.control.law import control_law
from oisac.control.preview import PlanLink
from oisac.control.safety import SafetyFilter, SafetyParams
from oisac.control.smoother import VelocitySmoother
from oisac.control.sources import Selected, SourceMonitor
from oisac.core.kinematics import check_vector, wrap_angle
from oisac.estimation.camera_yaw import CameraYawEstimator
from oisac.estimation.leader import LeaderEkf
from oisac.estimation.track import OwnPath, compose
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Plan, Relay
from oisac.link.receiver import RxResult
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount

__all__ = ["Follower", "FollowerConfig"]


def _extrapolate(u: np.ndarray, state: tuple[int, int], step: np.ndarray) -> np.ndarray:
    """Move ``u`` by ``state * step`` per component, not past zero when slowing down."""
    out = u + np.array(state, dtype=np.float64) * step
    slowing = np.array(state) * np.sign(u) < 0
    crossed = np.sign(out) != np.sign(u)
    return np.asarray(np.where(slowing & crossed, 0.0, out), dtype=np.float64)


class Follower:
    """One follower's state: gate, smoother, EKF, cross-checks and last measurements.

    Args:
        config: Decision settings.
        intrinsics: The follower camera's intrinsics (points are raw pixels).
        layout: The leader screen's layout.
        mount: Mounting geometry.
    """

    def __init__(
        self,
        config: FollowerConfig,
        intrinsics: CameraIntrinsics,
        layout: ScreenLayout,
        mount: Mount | None = None,
    ) -> None:
        self.config = config
        self.intrinsics = intrinsics
        self.layout = layout
        self.mount = mount or Mount()
        lim = config.limits
        accel = np.array([lim.dv_max, lim.domega_max])
        self._accel = accel
        brake = max(config.brake_decel, lim.dv_max)
        self._smoother = VelocitySmoother(accel, config.period, decel=(brake, lim.domega_max))
        self._gate: PlausibilityGate | PaperGate = (
            PaperGate(5, accel, config.period, lim)
            if config.gate == "paper"
            else PlausibilityGate(5, accel, config.period, lim)
        )
        # the follower's own velocity per control interval: (interval end, [v, omega])
        self._own: deque[tuple[float, np.ndarray]] = deque(maxlen=32)
        self._path = OwnPath()
        self._ekf = EkfRunner(config.ekf, config.period, self._own) if config.kind == "ekf" else None
        self._sources = SourceMonitor(
            intrinsics,
            layout,
            self.mount,
            config.estimator,
            config.authenticated,
            self._path,
            replace(config.track, counter_rate=config.leader_rate),
            link_latency=config.link_latency,
        )
        self._safety = (
            SafetyFilter(SafetyParams(config.min_distance, brake, config.period + config.actuation_delay))
            if config.safety
            else None
        )
        self._column = ColumnLink(config.column, config.link_latency, lim.dv_max)
        # a plan is due a link delay after its frame was shown; taking the delay at its longest
        # (a whole publication period, not half, after the render) errs early, never late
        self._plan = PlanLink(config.link_latency + 0.5 / max(config.leader_rate, 1e-3), lim.dv_max)
        self.yaw = CameraYawEstimator(config.yaw, config.camera_yaw, config.camera_yaw_weight)
        self._clock = StepClock(config.freshness)
        self._packets = PacketFreshness(replace(config.freshness, counter_rate=config.leader_rate))
        self._coast: tuple[float, np.ndarray] | None = None  # (since, command) of a moving start
        self._newest: tuple[float, Selected | None, float] | None = None  # (exposure, measurement, arrival)
        self._selected: tuple[RxResult, Selected | None] | None = None
        self._seen_stamp = -math.inf  # exposure stamp of the last pose measurement
        self._headway = Headway(config.column.time_gap) if config.column.time_gap > 0 else None
        # when the speed received held, and the limit it ramped at (carried forward by its state)
        self._valid: tuple[float, float | None] = (-math.inf, None)
        self.s_meas: np.ndarray | None = None  # last pose measurement [x, y, gamma]
        self.u_rx: np.ndarray | None = None  # leader velocity received this step (after prediction)
        self.u_hat = np.zeros(2)  # leader velocity the law used
        self.target = np.zeros(2)  # control law output before the smoother and the safety filter
        self.set_point: np.ndarray | None = None  # the set-point of the last step, time gap included
        self.command = np.zeros(2)
        self.fresh = False  # this step had a new pose measurement
        self.trusted = True  # the cross-checks let the follower act on its source this step
        self.future_frames = 0  # frames refused for a stamp after their arrival
        self._last_seen = -math.inf
        self._last_packet = -math.inf  # time of the last fresh packet
        self._last_seq: int | None = None

    def observe(self, t: float, result: RxResult, received: float | None = None) -> None:
        """Take in a decoded camera frame (the newest is kept for the control step).

        Args:
            t: The frame's exposure time stamp (its ROS header stamp), seconds.
            result: What the receiver decoded from it.
            received: When the decoded frame reached the follower, seconds (``t`` if None).
                A frame is fresh for the control step within one period of its arrival; its
                age since exposure extends the velocity prediction. A frame stamped after it
                arrived (beyond ``freshness.future_slack``) is refused.
        """
        arrival = t if received is None else received
        slack = self.config.freshness.future_slack
        if not (math.isfinite(t) and math.isfinite(arrival)) or t > arrival + slack:
            self.future_frames += 1
            return
        if self._newest is not None and t < self._newest[0]:
            return  # an older exposure arriving late changes nothing
        selected = self._select(t, result)
        self._newest = (t, selected, arrival)
        if self.config.column.relays and selected is not None and selected.packet is not None:
            self._column.heard(t, selected.packet)  # what it relays comes from every frame, at once
            if self.config.plans and selected.packet.plan is not None:
                self._plan.heard(t, selected.packet.plan, float(self.u_hat[0]))
        if self._ekf is not None and selected is not None:
            self._ekf.add(t, selected.pose)  # the EKF updates on every frame

    def _select(self, t: float, result: RxResult) -> Selected | None:
        """The leader measurement of a frame (cached: the same frame may be observed twice)."""
        cached = self._selected
        if cached is not None and cached[0] is result:
            return cached[1]
        if self.config.crosscheck:
            selected = self._sources.select(t, result)
        else:
            selected = self._sources.plain(t, result)
        self._selected = (result, selected)
        return selected

    @property
    def ekf(self) -> LeaderEkf | None:
        """The EKF follower's filter (None for the others, or before the first measurement)."""
        return None if self._ekf is None else self._ekf.ekf

    @property
    def ekf_time(self) -> float:
        """Exposure stamp of the last frame the EKF took in, seconds (-inf before any)."""
        return -math.inf if self._ekf is None else self._ekf.time

    def start_moving(self, command: npt.ArrayLike, t: float = 0.0) -> None:
        """The follower is already driving at ``command`` ``[v, omega]`` at time ``t`` (in formation).

        Until its first measurement, for at most ``hold_time``, it keeps driving at ``command``
        instead of stopping (it was following before ``t``).
        """
        u = np.asarray(command, dtype=np.float64).copy()
        self._smoother.reset(u)
        self.command = u.copy()
        self.target = u.copy()  # what its screen shows as still to go is nothing: it holds u
        self._coast = (t, u.copy())
        if self._headway is not None:
            self._headway.reset(t + self.config.actuation_delay, float(u[0]))

    def diagnostics(self) -> dict[str, float | int | bool | None]:
        """Counters of the cross-checks, freshness rules and safety filter (for a diagnostics topic)."""
        out: dict[str, float | int | bool | None] = dict(self._sources.counts)
        out.update(
            motion_consistent=self._sources.verdict,
            trusted=self._sources.trusted(self._clock.last) if math.isfinite(self._clock.last) else None,
            packets_not_fresh=self._packets.refused,
            future_frames=self.future_frames,
            clock_faults=self._clock.faults,
            safety_engaged=0 if self._safety is None else self._safety.engaged,
            camera_yaw=self.yaw.estimate,
            camera_yaw_samples=self.yaw.samples,
        )
        return out

    def relay(self, t: float) -> Relay | None:
        """What this follower's screen relays of the column's leader at time ``t`` (s), or None.

        None also in the predecessor-only design (:attr:`FollowerConfig.column`).
        """
        return self._column.known(t) if self.config.column.relays else None

    def relay_plan(self, t: float) -> Plan | None:
        """The planned slow-down of the robot ahead that this follower's screen passes on at ``t`` (s).

        None when none is still to come, without plans, and in the predecessor-only design.
        """
        if not (self.config.plans and self.config.column.relays):
            return None
        return self._plan.ahead(t)

    def _clock_fault(self) -> np.ndarray:
        """The control clock is not usable: drop everything timed by it and brake."""
        self._newest, self._coast = None, None
        if self._headway is not None:
            self._headway.reset()
        self._valid = (-math.inf, None)
        self._last_seen = self._last_packet = -math.inf
        self._packets.reset()
        self._sources.reset()
        self._column.reset()
        self._plan.reset()
        self.yaw.reset_window()
        if self._ekf is not None:
            self._ekf.reset()
        self.u_rx, self.fresh, self.target = None, False, np.zeros(2)
        command = self._smoother.step(self.target) if self.config.smoother else self.target.copy()
        self.command = command if np.isfinite(command).all() else np.zeros(2)
        return self.command.copy()

    def step(self, t: float, s_bar: npt.ArrayLike, own_velocity: npt.ArrayLike | None = None) -> np.ndarray:
        """One control period at time ``t``.

        Args:
            t: Time, seconds. A time that is not finite, or that runs backwards, drops every
                measurement stamped in the old time base and brakes.
            s_bar: Desired leader pose in F ``[x, y, gamma]``; a column's time gap adds to its
                distance (:meth:`oisac.control.column.ColumnParams.spaced`).
            own_velocity: The follower's measured velocity (odometry: its mean over the last
                period) for the EKF's prediction and the track; the last command if None.

        Returns:
            The velocity command ``[v, omega]`` (m/s, rad/s).
        """
        cfg = self.config
        if not self._clock.check(t):
            return self._clock_fault()
        own = np.asarray(self.command if own_velocity is None else own_velocity, dtype=np.float64)
        if not np.isfinite(own).all():
            own = self.command.copy()
        self._own.append((t, own.copy()))  # the follower's motion over [t - period, t]
        self._path.advance(t, own)
        self.u_rx, self.fresh = None, False
        newest = self._newest
        if newest is not None and newest[2] > t + cfg.freshness.future_slack:
            self._newest, newest = None, None  # arrived "after" now: a clock error
            self.future_frames += 1
        if newest is not None and newest[2] > t - cfg.period - 1e-9 and newest[1] is not None:
            self._take(t, newest[1])
        # the leader's velocity as the camera sees it (its track's fit), for corroboration and
        # for sensing alone
        seen = (
            self._sources.track.observed_velocity(self._sources.params.fit_span) if cfg.crosscheck else None
        )
        if self._ekf is not None:
            self._ekf.run()
            if self._ekf.ekf is not None:
                # no leader drives beyond its limits: an estimate past them is noise (and the
                # gate would refuse it as a first value, leaving the follower without any)
                lim = cfg.limits.velocity
                self.u_hat = self._gate.step(np.clip(self._ekf.ekf.leader_velocity, -lim, lim))
        else:
            self.u_hat = self._feed_forward(t, self._corroborated(self._gate.step(self.u_rx), seen))
        self.set_point = cfg.column.spaced(check_vector("s_bar", s_bar, 3), float(own[0]))
        self.target = self._target(t, self.set_point, seen)
        command = self._smoother.step(self.target) if cfg.smoother else self.target.copy()
        if not np.isfinite(command).all():  # never let NaN or inf reach the base
            command = np.zeros(2)
            self._smoother.reset(command)
        self.command = command
        return self.command.copy()

    def _feed_forward(self, t: float, u: np.ndarray) -> np.ndarray:
        """The robot ahead's velocity ``u`` as the law takes it.

        Capped by the leader's relayed or planned braking; with a time gap, through the
        :class:`~oisac.control.column.Headway`.
        """
        cfg = self.config
        due = t + cfg.actuation_delay
        v_plan = self._plan.speed_cap(due) if cfg.plans else None
        v = float(u[0])
        if self._headway is None:
            v_lead = self._column.leader_speed(t, cfg.actuation_delay)
            for cap in (v_lead, v_plan):  # the leader's braking, relayed or planned, caps the speed
                if cap is not None and v > 0:
                    v = min(v, cap)
            return np.array([v, u[1]])
        # the leader's speed, relayed and planned, through one low-pass a hop (None for the
        # first follower, whose robot ahead is the leader, and without relays)
        planned = self._plan.planned_speed if cfg.plans else None
        v_lead = self._column.leader_profile(t, cfg.actuation_delay, planned)
        valid, rate = self._valid
        if not math.isfinite(valid):  # no packet yet
            valid, rate = due, None
        if v_lead is None and v_plan is not None and v > v_plan:  # the leader's own plan
            v, valid, rate = v_plan, due, float(self._accel[0])
        self._headway.advance(valid, v, rate)
        v = self._headway.output(due)
        if v_lead is not None and v > 0:
            v = min(v, v_lead)
        return np.array([v, u[1]])

    def _take(self, t: float, got: Selected) -> None:
        """Use a frame's measurement at control time ``t``: its pose, and its packet if fresh."""
        cfg = self.config
        if cfg.learn_yaw and (not cfg.crosscheck or self._sources.trusted(t)):
            # only a source the cross-checks trust teaches the camera's yaw (a screen that lies
            # about its motion must not turn the follower's view of the real leader)
            self.yaw.add(got.stamp, compose(self._path.at(got.stamp), got.pose))
        self.s_meas, self._seen_stamp = self.yaw.correct(got.pose), got.stamp
        self._last_seen = t
        self.fresh = True
        packet = got.packet
        relayed = packet is not None and not packet.own_velocity
        if packet is None or not (relayed or (math.isfinite(packet.v) and math.isfinite(packet.omega))):
            return
        if cfg.crosscheck:
            # agreement counts only from a source that is trusted (a distrusted one may agree
            # by chance while its claims are being re-checked)
            agrees = self._sources.verdict if self._sources.trusted(t) else False
            if not self._packets.fresh(t, packet, cfg.packet_hold_time, agrees):
                return
        elif packet.seq is not None and packet.seq == self._last_seq:
            return  # the same frame again: nothing new from the leader
        self._last_seq = packet.seq
        if packet.plan is not None:
            self._plan.heard(got.stamp, packet.plan, float(self.u_hat[0]))  # the leader's speed as last used
            return  # the leader's next steps: no velocity of its own
        if relayed:
            return  # the column's leader, not the robot ahead (taken in observe): no velocity of its own
        self._last_packet = t
        u = np.array([packet.v, packet.omega])
        if cfg.predict:
            lead = cfg.link_latency + (t - got.stamp) + cfg.actuation_delay
            u = _extrapolate(u, packet.accel, self._accel * lead)
        if not cfg.predict or packet.accel[0] == 0:  # the speed the robot ahead held at its step
            self._valid = (got.stamp - cfg.link_latency, None)
        else:  # carried forward to when it is due, at the limit it changes at
            self._valid = (t + cfg.actuation_delay, float(self._accel[0]))
        self.u_rx = u

    def _corroborated(self, u: np.ndarray, seen: np.ndarray | None) -> np.ndarray:
        """The received velocity limited to what sensing corroborates (with the cross-checks).

        Its speed may exceed the leader's observed one by ``track.corroboration[0]`` at most
        (more would close the gap on a leader that is not going that fast); its yaw rate may
        differ from the observed one by ``corroboration[1]``. No limit before sensing has a fit
        (``seen`` None), nor without the cross-checks.
        """
        if seen is None:
            return u
        prm = self._sources.params
        out = u.copy()
        out[0] = min(out[0], seen[0] + prm.corroboration[0])
        out[1] = float(np.clip(out[1], seen[1] - prm.corroboration[1], seen[1] + prm.corroboration[1]))
        return out

    def _target(self, t: float, s_bar: npt.ArrayLike, seen: np.ndarray | None) -> np.ndarray:
        """The control law's output, or a stop, then the safety filter (``seen``: the observed velocity)."""
        cfg = self.config
        stale_link = cfg.kind != "ekf" and t - self._last_packet > cfg.packet_hold_time
        coast = self._coast
        if coast is not None and (self.s_meas is not None or t - coast[0] > cfg.hold_time):
            coast = self._coast = None  # measuring now (or never): the usual rules
        if coast is not None:
            return coast[1].copy()  # a moving start before the first frame: keep going
        distrusted = cfg.crosscheck and not self._sources.trusted(t)
        self.trusted = not distrusted
        if self.s_meas is None or t - self._last_seen > cfg.hold_time or stale_link:
            # no fresh measurement (or, for oisac, no fresh packet): in a column, turn towards
            # where the robot ahead was last seen for the search time; then stop within the
            # smoother's limits
            if self.s_meas is not None and cfg.kind != "ekf" and self._searching(t):
                target = self._search(t, self.s_meas)
            else:
                target = np.zeros(2)
        elif distrusted:
            # the packets contradict the leader's measured motion: sensing alone, the leader's
            # velocity as the camera sees it (standing, until a fit exists)
            lim = cfg.limits.velocity
            u_seen = np.zeros(2) if seen is None else np.clip(seen, -lim, lim)
            target = control_law(self.s_meas, s_bar, u_seen, cfg.gains, cfg.limits, cfg.heading_weight)
        else:
            target = control_law(self.s_meas, s_bar, self.u_hat, cfg.gains, cfg.limits, cfg.heading_weight)
        if self._safety is not None and self.s_meas is not None:
            rel = self._leader_now(t, self.s_meas)
            target = self._safety.apply(target, rel)
        return target

    def _searching(self, t: float) -> bool:
        """The follower, which has lost the robot ahead, lost it no longer than the search time ago."""
        cfg = self.config
        since = min(self._last_seen + cfg.hold_time, self._last_packet + cfg.packet_hold_time)
        return t - since <= cfg.column.search_time

    def _search(self, t: float, s_meas: np.ndarray) -> np.ndarray:
        """Turn in place towards the robot ahead where it was last seen (:attr:`ColumnParams.search_time`)."""
        rel = self._leader_now(t, s_meas)
        lim = self.config.limits.omega_max
        bearing = math.atan2(float(rel[1]), float(rel[0]))
        return np.array([0.0, float(np.clip(self.config.gains.k3 * bearing, -lim, lim))])

    def _leader_now(self, t: float, s_meas: np.ndarray) -> np.ndarray:
        """``s_meas`` carried to ``t`` by the follower's own motion (the leader standing)."""
        then, now = self._path.at(self._seen_stamp), self._path.at(t)
        leader_o = compose(then, s_meas)
        c, s = math.cos(now[2]), math.sin(now[2])
        dx, dy = leader_o[0] - now[0], leader_o[1] - now[1]
        return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(float(leader_o[2] - now[2]))])
