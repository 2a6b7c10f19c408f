"""Closed-loop leader-follower simulation through rendered camera images.

Nothing the follower uses comes from ground truth: the leader's velocity reaches it only as
pixels on the leader's screen (through the display pipeline's delay), and its pose only as
marker points found by the receiver in camera images rendered at the true relative pose.

Time line: the robots move in steps of 1/150 s; the leader's commanded velocity is published
at ``f_pub`` into the display pipeline and its base follows the command; the follower's camera
takes a frame every ``1/fps`` (rendered with the trial's true calibration), the receiver decodes
it, and the frame reaches the follower, stamped with its exposure time, after the camera's
latency; every ``dt`` = 0.1 s the follower takes its newest arrived frame, gates the received
velocity (the EKF follower: estimates it, with odometry for its own motion), runs the control
law and the smoother, and commands its base. The physics of both robots is in
:mod:`oisac.sim.robot`. Accelerating the base shakes the camera (yaw jitter and motion blur that
grow with the acceleration), which is what breaks the link without the smoother (paper Sec. II.B).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from oisac.control.follower import Follower, FollowerConfig
from oisac.control.law import VelocityLimits, control_law, formation_error
from oisac.control.visibility import check_visibility
from oisac.estimation.leader import LeaderEkfSettings
from oisac.link.auth import LinkKey
from oisac.link.packet import Mode
from oisac.link.receiver import RxResult
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount
from oisac.sim.adversary import Adversary
from oisac.sim.display import DisplayPipeline, DisplaySettings
from oisac.sim.eye import Eye
from oisac.core.kinematics import relative_pose, unicycle_advance, world_leader
from oisac.sim.robot import FrameLatency, KobukiBase, Odometry, RobotModel, Trial
from oisac.sim.scenario import Scenario

__all__ = ["RunLog", "simulate", "steady_errors", "summary"]

SUBSTEP = 1.0 / 150.0  # s, robot integration step (a third of the ideal base's lag)
CONTROL_DT = 0.1  # s, the paper's control period


@dataclass
class RunLog:
    """Everything a run recorded, one row per control step (10 Hz).

    Attributes:
        scenario: The scenario run.
        follower: ``"oisac"``, ``"paper"`` or ``"ekf"``.
        rows: Per control step: time, true poses and formation error, measurements,
            received / estimated / true leader velocity, commands and link status.
        frames: Per camera frame: time, receiver status, tracked flag, point error (px).
        display_delays: Display delay of every message the leader's screen showed, seconds.
        ekf_settings: The EKF follower's noise settings (None for oisac).
        robot: The physical robots the run used (latency, bases, slip, odometry, calibration).
        trial: What the run's seed drew from ``robot`` (calibration errors, slip, gyro bias,
            braking-instant shift, initial offset).
    """

    scenario: Scenario
    follower: str
    rows: list[dict[str, float]] = field(default_factory=list)
    frames: list[dict[str, float]] = field(default_factory=list)
    display_delays: list[float] = field(default_factory=list)
    ekf_settings: LeaderEkfSettings | None = None
    robot: RobotModel | None = None
    trial: Trial | None = None

    def column(self, name: str) -> np.ndarray:
        """One logged column as a float array."""
        return np.array([r[name] for r in self.rows], dtype=np.float64)


def _profile_target(scenario: Scenario, t: float) -> tuple[float, float, np.ndarray]:
    _, seg = scenario.segment_at(t)
    return seg.v, seg.omega, np.array(seg.s_bar, dtype=np.float64)


def _control_after(t: float, next_control: float) -> float:
    """The first control instant at or after ``t`` (control steps every CONTROL_DT from next_control)."""
    if t <= next_control + 1e-9:
        return next_control
    return next_control + CONTROL_DT * math.ceil((t - next_control - 1e-9) / CONTROL_DT)


def _row(
    t: float, leader: np.ndarray, follower: np.ndarray, s_bar: np.ndarray, brain: Follower
) -> dict[str, float]:
    """The logged row of one control step (poses, errors, measurement, link, commands)."""
    s_true = relative_pose(leader, follower)
    eps = formation_error(s_true, s_bar)
    meas = brain.s_meas if brain.s_meas is not None else (math.nan, math.nan, math.nan)
    u_rx = brain.u_rx
    return {
        "t": t,
        "leader_x": leader[0],
        "leader_y": leader[1],
        "leader_theta": leader[2],
        "follower_x": follower[0],
        "follower_y": follower[1],
        "follower_theta": follower[2],
        "x": s_true[0],
        "y": s_true[1],
        "gamma": s_true[2],
        "x_bar": s_bar[0],
        "y_bar": s_bar[1],
        "gamma_bar": s_bar[2],
        "eps_x": eps[0],
        "eps_y": eps[1],
        "eps_gamma": eps[2],
        "x_meas": meas[0],
        "y_meas": meas[1],
        "gamma_meas": meas[2],
        "v_hat": brain.u_hat[0],
        "omega_hat": brain.u_hat[1],
        "v_rx": math.nan if u_rx is None else u_rx[0],
        "omega_rx": math.nan if u_rx is None else u_rx[1],
        "v_f_target": brain.target[0],
        "omega_f_target": brain.target[1],
        "v_f": brain.command[0],
        "omega_f": brain.command[1],
        "markers": float(brain.fresh),
        "trusted": float(brain.trusted),
        "packet": float(u_rx is not None),
        "visible": float(check_visibility(s_true).ok),
        "distance": float(np.hypot(*(leader[:2] - follower[:2]))),
    }


_ROW_ORDER = (
    *("t", "leader_x", "leader_y", "leader_theta", "follower_x", "follower_y", "follower_theta"),
    *("x", "y", "gamma", "x_bar", "y_bar", "gamma_bar", "eps_x", "eps_y", "eps_gamma"),
    *("x_meas", "y_meas", "gamma_meas", "v_l", "omega_l", "v_l_cmd", "omega_l_cmd"),
    *("v_hat", "omega_hat", "v_rx", "omega_rx", "v_f_target", "omega_f_target", "v_f", "omega_f"),
    *("markers", "trusted", "packet", "visible", "distance", "fault"),
)


def _start_moving(base: KobukiBase, u: np.ndarray) -> None:
    """A base already driving steadily at command ``u`` (its dead-time queue full of ``u``)."""
    base.wheel = u.astype(np.float64).copy()
    base.body = base.wheel * base.ratio
    base._queue.extend(base.wheel.copy() for _ in range(base._delay))


def simulate(
    scenario: Scenario,
    follower: str = "oisac",
    *,
    ekf_settings: LeaderEkfSettings | None = None,
    seed: int | None = None,
    all_frames: bool = False,
    frame_hook: Callable[[float, np.ndarray, RxResult], None] | None = None,
    log: RunLog | None = None,
    robot: RobotModel | None = None,
    adversary: Adversary | None = None,
    key: LinkKey | None = None,
) -> RunLog:
    """Run one scenario in closed loop.

    Args:
        scenario: What the leader does and how the follower is set up.
        follower: ``"oisac"`` (our design), ``"paper"`` (the paper's follower: paper link mode,
            closed-form pose, symmetric smoother, its gate, no prediction; the scenario's
            ``[follower]`` options do not apply to it) or ``"ekf"`` (EKF-estimated velocity).
            :meth:`FollowerConfig.for_kind` defines each.
        ekf_settings: Noise settings of the EKF follower (the untuned defaults if None; the
            experiments and ``oisac run`` pass the tuned ones, see
            :func:`oisac.experiments.ekf_tuning.tuned_ekf`).
        seed: Overrides the scenario's seed (camera noise and every physical draw of the trial).
        all_frames: Render and decode every camera frame. By default only the frames the
            controller uses are: the newest one to arrive before each control step (the
            follower acts on its newest frame, so the others change nothing but the receiver's
            tracking history), which makes a run three times faster at 30 fps. The EKF
            follower updates on every frame it gets: give it ``all_frames=True`` (the
            experiments and ``oisac run`` do) or it updates at the control rate only.
        frame_hook: Called with ``(t, image, result)`` for every decoded frame (videos), ``t``
            the exposure time.
        log: A log to fill (the caller keeps what was recorded if the run is interrupted).
        robot: The physical robots (:meth:`RobotModel.turtlebot2` if None). The log's
            ``scenario`` is the scenario as the trial ran it (braking instant and start moved).
        adversary: An attack staged in the world (a relay, a pasted matrix, a lying, looping
            or frozen display), or None.
        key: A link key shared by leader and follower (default mode): keyed frames, and the
            follower takes poses only from authenticated screens.

    Returns:
        The run's log.

    Raises:
        InputError: Unknown follower.
    """
    robot = robot or RobotModel.turtlebot2()
    trial = robot.draw(scenario.seed if seed is None else seed)
    applied = trial.apply(scenario)
    if scenario.start == "formation":  # already in formation: no hand placement of the start
        applied = applied.with_(s0=scenario.s0)
    scenario = applied
    fs = scenario.follower
    rng = np.random.default_rng(np.random.SeedSequence([trial.seed, 7]))
    log = log or RunLog(scenario, follower)
    log.scenario, log.robot, log.trial = scenario, robot, trial
    limits = VelocityLimits()
    accel = np.array([limits.dv_max, limits.domega_max])
    ekf_settings = ekf_settings or LeaderEkfSettings()
    common: dict[str, Any] = {
        "period": CONTROL_DT,
        "hold_time": fs.hold_time,
        "smoother": fs.smoother,
        "link_latency": scenario.t_tx + 0.5 / scenario.f_pub,
        "leader_rate": scenario.f_pub,
        "authenticated": key is not None,
        "actuation_delay": 0.5 * CONTROL_DT + robot.follower_tau + robot.dead_time,
        "limits": limits,
    }
    if follower == "paper":
        config = FollowerConfig.paper(**common)  # the scenario's follower options are ours, not the paper's
    else:
        config = FollowerConfig.for_kind(
            follower,
            brake_decel=fs.brake_decel,
            predict=fs.predict and Mode.parse(fs.mode) is Mode.DEFAULT,
            estimator=fs.estimator,
            crosscheck=fs.crosscheck,
            safety=fs.safety,
            link_mode=fs.mode,
            ekf=ekf_settings,
            **common,
        )
    mode = Mode.parse(config.link_mode)
    eye = Eye(scenario, mode, rng, trial, log.frames, adversary, key)
    pipeline = DisplayPipeline(DisplaySettings(scenario.f_pub, scenario.t_tx, scenario.queue_size))
    brain = Follower(
        config,
        CameraIntrinsics.default(),  # the follower knows the nominal calibration only
        eye.renderer.layout,
        Mount(),
    )
    log.ekf_settings = ekf_settings if follower == "ekf" else None
    base_limits = (robot.accel_max_v, robot.accel_max_w)
    base = KobukiBase(robot.follower_tau, robot.dead_time, base_limits, trial.follower_ratio, SUBSTEP)
    leader_base = KobukiBase(robot.leader_tau, robot.dead_time, base_limits, trial.leader_ratio, SUBSTEP)
    odometry = Odometry(robot, trial.gyro_bias, trial.rng(2), SUBSTEP)
    latency = FrameLatency(robot.latency_mean, robot.latency_std, robot.latency_min, trial.rng(1))

    follower_pose = np.zeros(3)
    leader_pose = world_leader(follower_pose, scenario.s0)
    u_lcmd = np.zeros(2)  # the leader's command (what its screen shows)
    u_leader = np.zeros(2)  # actual leader velocity
    u_base = np.zeros(2)  # actual follower velocity
    u_cmd = np.zeros(2)  # commanded follower velocity
    pipe_t0 = 0.0  # the display pipeline's clock runs ahead by this much (its history before t = 0)
    if scenario.start == "formation":
        # already driving: the leader at its first segment's velocity, the follower at the
        # velocity that holds s0 (the control law with no formation error)
        first = scenario.segments[0]
        u_lcmd = np.array([first.v, first.omega])
        s0 = np.array(scenario.s0, dtype=np.float64)
        u_cmd = control_law(s0, s0, u_lcmd, config.gains, limits)
        _start_moving(leader_base, u_lcmd)
        _start_moving(base, u_cmd)
        u_leader, u_base = leader_base.body.copy(), base.body.copy()
        brain.start_moving(u_cmd)
        # the leader's screen has been showing its velocity for a while
        pipe_t0 = 1.0
        for k in range(int(round(pipe_t0 * scenario.f_pub))):
            pipeline.publish(k / scenario.f_pub, float(u_lcmd[0]), float(u_lcmd[1]), (0, 0))
    n_steps = int(round(scenario.duration / SUBSTEP))
    pub_every = 1.0 / scenario.f_pub
    frame_every = 1.0 / scenario.camera.fps
    next_pub = next_frame = next_control = 0.0

    for k in range(n_steps + 1):
        t = k * SUBSTEP
        stopped = any(f.kind == "leader_stop" and f.active(t) for f in scenario.faults)
        if t >= next_pub - 1e-9:
            gap = (np.zeros(2) if stopped else np.array(_profile_target(scenario, t)[:2])) - u_lcmd
            state = (
                int(np.sign(gap[0])) if abs(gap[0]) > 1e-6 else 0,
                int(np.sign(gap[1])) if abs(gap[1]) > 1e-6 else 0,
            )
            pipeline.publish(t + pipe_t0, float(u_lcmd[0]), float(u_lcmd[1]), state)
            next_pub += pub_every
        if t >= next_frame - 1e-9:
            next_frame += frame_every
            shown = eye.record(t, pipeline.shown(t + pipe_t0))  # what the leader's screen shows
            # decode a frame if the control step that first sees it comes before the next one arrives
            seen_at = _control_after(latency.arrival(t), next_control)
            if all_frames or latency.arrival(next_frame, 1) > seen_at + 1e-9:
                result = eye.shoot(
                    t, shown, (leader_pose, follower_pose), float(u_base[1]), limits, frame_hook
                )
                if result is None:
                    latency.skip(t)
                else:
                    latency.push(t, result)
            else:
                latency.skip(t)
        for stamp, result in latency.pop(t):  # frames keep their exposure stamps
            brain.observe(stamp, result, received=t)
        if t >= next_control - 1e-9:
            next_control += CONTROL_DT
            v_t, w_t, s_bar = _profile_target(scenario, t)
            u_cmd = brain.step(t, s_bar, own_velocity=odometry.velocity(CONTROL_DT))
            row = _row(t, leader_pose, follower_pose, s_bar, brain)
            row.update(v_l=u_leader[0], omega_l=u_leader[1], v_l_cmd=v_t, omega_l_cmd=w_t)
            row["fault"] = float(any(f.active(t) for f in scenario.faults))
            log.rows.append({name: row[name] for name in _ROW_ORDER})
        # leader: its own acceleration limits toward the profile's command (or a dead stop),
        # then its base; follower base: the command through the Kobuki model; its
        # acceleration shakes the camera
        v_t, w_t, _ = _profile_target(scenario, t)
        step = accel * SUBSTEP
        u_lcmd = u_lcmd + np.clip(np.array([v_t, w_t]) - u_lcmd, -step, step)
        if stopped:
            u_lcmd = np.zeros(2)
            leader_base.stop()
        u_leader = leader_base.step(u_lcmd)
        u_base = base.step(u_cmd)
        eye.shake.step(float(base.accel[0]), SUBSTEP)
        odometry.advance(base.wheel, u_base)
        lx, ly, lt = unicycle_advance(
            leader_pose[0], leader_pose[1], leader_pose[2], u_leader[0], u_leader[1], SUBSTEP
        )
        fx, fy, ft = unicycle_advance(
            follower_pose[0], follower_pose[1], follower_pose[2], u_base[0], u_base[1], SUBSTEP
        )
        leader_pose = np.array([lx, ly, lt])
        follower_pose = np.array([fx, fy, ft])
    log.display_delays = list(pipeline.delays)
    return log


def steady_errors(log: RunLog, after: float) -> dict[str, float]:
    """Largest and RMS true formation errors from ``after`` seconds on (NaN if no rows)."""
    sel = log.column("t") >= after
    out = {}
    for name in ("eps_x", "eps_y", "eps_gamma"):
        col = log.column(name)[sel]
        out[f"{name}_max_abs"] = float(np.abs(col).max()) if col.size else math.nan
        out[f"{name}_rms"] = float(np.sqrt(np.mean(col**2))) if col.size else math.nan
    return out


def summary(log: RunLog, settle: float = 20.0) -> dict[str, Any]:
    """Headline numbers of a run: steady formation errors after ``settle`` seconds, link rates."""
    out: dict[str, Any] = {"follower": log.follower, "scenario": log.scenario.name}
    out.update(steady_errors(log, settle))
    frames = log.frames
    out["frames"] = len(frames)
    out["packet_rate"] = float(np.mean([f["ok"] for f in frames])) if frames else math.nan
    out["marker_rate"] = float(np.mean([f["found"] for f in frames])) if frames else math.nan
    return out
