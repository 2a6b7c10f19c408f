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
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from oisac.control.column import ColumnParams
from oisac.control.follower import Follower, FollowerConfig
from oisac.control.law import HeadingWeight, VelocityLimits, formation_error
from oisac.control.visibility import check_visibility
from oisac.core.kinematics import relative_pose
from oisac.errors import InputError
from oisac.estimation.leader import LeaderEkfSettings
from oisac.estimation.tuned import tuned_ekf
from oisac.link.auth import LinkKey
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Mode
from oisac.link.receiver import RxResult
from oisac.sim.adversary import Adversary
from oisac.sim.robot import RobotModel, Trial
from oisac.sim.scenario import Fault, Scenario
from oisac.sim.world import CONTROL_DT, Hop, World, hop_seed

__all__ = ["RunLog", "simulate", "simulate_column", "steady_errors", "summary"]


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
        camera_yaw: The follower's camera-yaw estimate at the end of the run, rad.
        camera_yaw_samples: How many samples of its own that estimate had.
    """

    scenario: Scenario
    follower: str
    rows: list[dict[str, float]] = field(default_factory=list)
    frames: list[dict[str, float]] = field(default_factory=list)
    display_delays: list[float] = field(default_factory=list)
    ekf_settings: LeaderEkfSettings | None = None
    robot: RobotModel | None = None
    trial: Trial | None = None
    camera_yaw: float = 0.0
    camera_yaw_samples: int = 0

    def column(self, name: str) -> np.ndarray:
        """One logged column as a float array."""
        return np.array([r[name] for r in self.rows], dtype=np.float64)


def _row(
    t: float, leader: np.ndarray, follower: np.ndarray, s_bar: np.ndarray, brain: Follower
) -> dict[str, float]:
    """The logged row of one control step (poses, errors, measurement, link, commands)."""
    if brain.set_point is not None:
        s_bar = brain.set_point  # the set-point the follower held, a column's time gap included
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
        "camera_yaw": brain.yaw.estimate,
    }


_ROW_ORDER = (
    *("t", "leader_x", "leader_y", "leader_theta", "follower_x", "follower_y", "follower_theta"),
    *("x", "y", "gamma", "x_bar", "y_bar", "gamma_bar", "eps_x", "eps_y", "eps_gamma"),
    *("x_meas", "y_meas", "gamma_meas", "v_l", "omega_l", "v_l_cmd", "omega_l_cmd"),
    *("v_hat", "omega_hat", "v_rx", "omega_rx", "v_f_target", "omega_f_target", "v_f", "omega_f"),
    *("markers", "trusted", "packet", "visible", "distance", "fault", "camera_yaw"),
)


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
    layout: ScreenLayout | None = None,
) -> RunLog:
    """Run one scenario in closed loop.

    Args:
        scenario: What the leader does and how the follower is set up.
        follower: ``"oisac"`` (our design), ``"paper"`` (the paper's follower: paper link mode,
            closed-form pose, symmetric smoother, its gate, no prediction; the scenario's
            ``[follower]`` options do not apply to it) or ``"ekf"`` (EKF-estimated velocity).
            :meth:`FollowerConfig.for_kind` defines each.
        ekf_settings: Noise settings of the EKF follower (the tuned ones if None:
            :func:`oisac.estimation.tuned.tuned_ekf`, as ``oisac tune-ekf`` wrote them).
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
        layout: The screens' layout, both robots' (None: the link mode's built-in one).

    Returns:
        The run's log.

    Raises:
        InputError: Unknown follower.
    """
    robot = robot or RobotModel.turtlebot2()
    log = log or RunLog(scenario, follower)
    return _run(
        scenario,
        follower,
        1,
        seed,
        all_frames,
        frame_hook,
        [log],
        robot,
        ekf_settings,
        adversary,
        key,
        layout=layout,
    )[0]


def simulate_column(
    scenario: Scenario,
    followers: int,
    follower: str = "oisac",
    *,
    seed: int | None = None,
    all_frames: bool = False,
    robot: RobotModel | None = None,
    ekf_settings: LeaderEkfSettings | None = None,
    key: LinkKey | None = None,
    faults_at: dict[int, tuple[Fault, ...]] | None = None,
    column: ColumnParams | None = None,
    layout: ScreenLayout | None = None,
) -> list[RunLog]:
    """Run a column: the leader and ``followers`` robots, each following the one ahead.

    Every follower holds the scenario's set-point to the robot ahead and starts at its ``s0``
    behind it; each one's screen shows its own velocity command, and with ``column`` relaying
    (:class:`~oisac.control.column.ColumnParams`), on some frames the column leader's speed
    (the predecessor-plus-leader design; by default predecessor-only).
    The first follower is the one :func:`simulate` runs (the same seed draws the same trial);
    the others draw their own robots from ``SeedSequence([seed, index])``.

    ``faults_at`` gives camera faults per follower (1 = first behind the leader; by default
    the scenario's faults are the first follower's).

    Returns:
        One log per follower, first behind the leader first; in each, ``leader_*``, ``v_l`` and
        the relative pose are those of the robot ahead of it.

    Raises:
        InputError: Unknown follower, or ``followers`` not in 1..16.
    """
    if isinstance(followers, bool) or not isinstance(followers, int) or not 1 <= followers <= 16:
        raise InputError(f"followers must be an integer in [1, 16], got {followers!r}")
    logs = [RunLog(scenario, follower) for _ in range(followers)]
    return _run(
        scenario,
        follower,
        followers,
        seed,
        all_frames,
        None,
        logs,
        robot,
        ekf_settings,
        None,
        key,
        faults_at,
        column,
        layout,
    )


def _run(
    scenario: Scenario,
    follower: str,
    followers: int,
    seed: int | None,
    all_frames: bool,
    frame_hook: Callable[[float, np.ndarray, RxResult], None] | None,
    logs: list[RunLog],
    robot: RobotModel | None,
    ekf_settings: LeaderEkfSettings | None,
    adversary: Adversary | None,
    key: LinkKey | None,
    faults_at: dict[int, tuple[Fault, ...]] | None = None,
    column: ColumnParams | None = None,
    layout: ScreenLayout | None = None,
) -> list[RunLog]:
    robot = robot or RobotModel.turtlebot2()
    base_seed = scenario.seed if seed is None else seed
    trial = robot.draw(base_seed)
    applied = trial.apply(scenario)
    if scenario.start == "formation":  # already in formation: no hand placement of the start
        applied = applied.with_(s0=scenario.s0)
    scenario = applied
    trials = [trial, *(robot.draw(hop_seed(base_seed, i)) for i in range(2, followers + 1))]
    for log, hop_trial in zip(logs, trials, strict=True):
        log.scenario, log.robot, log.trial = scenario, robot, hop_trial
    config, ekf_settings = _config(scenario, follower, robot, ekf_settings, key)
    if column is not None:
        config = replace(config, column=column)
    for log in logs:
        log.ekf_settings = ekf_settings if follower == "ekf" else None
    world = World(scenario, config, robot, trials, logs[0].frames, adversary, key, faults_at, layout)
    for log, hop in zip(logs[1:], world.hops[1:], strict=True):
        hop.eye.frames = log.frames

    def on_row(i: int, t: float, hop: Hop, leader_cmd: tuple[float, float], s_bar: np.ndarray) -> None:
        if i == 0:
            ahead, u_ahead, cmd = world.leader_pose, world.u_leader, leader_cmd
        else:
            front = world.hops[i - 1]
            ahead, u_ahead, cmd = front.pose, front.u_base, (float(front.u_cmd[0]), float(front.u_cmd[1]))
        row = _row(t, ahead, hop.pose, s_bar, hop.brain)
        row.update(v_l=u_ahead[0], omega_l=u_ahead[1], v_l_cmd=cmd[0], omega_l_cmd=cmd[1])
        row["fault"] = float(any(f.active(t) for f in world.hops[i].eye.faults))
        logs[i].rows.append({name: row[name] for name in _ROW_ORDER})

    world.run(all_frames, on_row, frame_hook)
    for log, hop in zip(logs, world.hops, strict=True):
        log.display_delays = list(hop.ahead.delays)
        log.camera_yaw, log.camera_yaw_samples = hop.brain.yaw.estimate, hop.brain.yaw.samples
    return logs


def _config(
    scenario: Scenario,
    follower: str,
    robot: RobotModel,
    ekf_settings: LeaderEkfSettings | None,
    key: LinkKey | None,
) -> tuple[FollowerConfig, LeaderEkfSettings]:
    """The follower's settings for a run (the scenario's options, the robot's delays)."""
    fs = scenario.follower
    limits = VelocityLimits()
    if ekf_settings is None:  # the tuned benchmark (the defaults only where the EKF does not run)
        ekf_settings = tuned_ekf() if follower == "ekf" else LeaderEkfSettings()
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
            camera_yaw=fs.camera_yaw,
            camera_yaw_weight=fs.camera_yaw_weight,
            learn_yaw=fs.learn_yaw,
            heading_weight=HeadingWeight() if fs.law == "weighted" else None,
            link_mode=fs.mode,
            ekf=ekf_settings,
            **common,
        )
    return config, ekf_settings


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
