"""Closed-loop leader-follower simulation through rendered camera images.

Nothing the follower uses comes from ground truth: the leader's velocity reaches it only as
pixels on the leader's screen (through the display pipeline's delay), and its pose only as
marker points found by the receiver in camera images rendered at the true relative pose.

Time line: the robots move in steps of 1/150 s; the leader's velocity is published at
``f_pub`` into the display pipeline; the follower's camera takes a frame every ``1/fps``
and the receiver decodes it; every ``dt`` = 0.1 s the follower takes its newest decoded
frame, gates the received velocity, runs the control law and the smoother, and commands its
base, which follows with a short lag. Accelerating the base shakes the camera (yaw jitter and
motion blur that grow with the acceleration), which is what breaks the link without the
smoother (paper Sec. II.B).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from oisac.control.follower import Follower, FollowerConfig
from oisac.control.law import VelocityLimits, formation_error
from oisac.control.visibility import check_visibility
from oisac.estimation.leader import LeaderEkfSettings
from oisac.link.layout import ScreenLayout
from oisac.link.packet import SEQ_MODULUS, Mode, Packet
from oisac.link.receiver import Receiver, RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel
from oisac.sim.display import DisplayPipeline, DisplaySettings
from oisac.sim.kinematics import relative_pose, unicycle_advance, world_leader
from oisac.sim.scenario import Fault, Scenario

__all__ = ["RunLog", "simulate", "steady_errors", "summary"]

SUBSTEP = 1.0 / 150.0  # s, robot integration step (a third of the base's lag)
CONTROL_DT = 0.1  # s, the paper's control period
BASE_LAG = 0.05  # s, the follower base's velocity response time constant
SHAKE_HZ, SHAKE_DECAY = 6.0, 0.4  # body-shake frequency (Hz) and decay time (s)


@dataclass
class RunLog:
    """Everything a run recorded, one row per control step (10 Hz).

    Attributes:
        scenario: The scenario run.
        follower: ``"oisac"`` or ``"ekf"``.
        rows: Per control step: time, true poses and formation error, measurements,
            received / estimated / true leader velocity, commands and link status.
        frames: Per camera frame: time, receiver status, tracked flag, point error (px).
        display_delays: Display delay of every message the leader's screen showed, seconds.
        ekf_settings: The EKF follower's noise settings (None for oisac).
    """

    scenario: Scenario
    follower: str
    rows: list[dict[str, float]] = field(default_factory=list)
    frames: list[dict[str, float]] = field(default_factory=list)
    display_delays: list[float] = field(default_factory=list)
    ekf_settings: LeaderEkfSettings | None = None

    def column(self, name: str) -> np.ndarray:
        """One logged column as a float array."""
        return np.array([r[name] for r in self.rows], dtype=np.float64)


class _Shake:
    """Yaw jitter of the camera that grows with the follower's acceleration and decays."""

    def __init__(self, gain: float, rng: np.random.Generator) -> None:
        self.gain, self.amp, self.phase = gain, 0.0, float(rng.uniform(0, 2 * math.pi))

    def step(self, accel: float, dt: float) -> None:
        self.amp = max(self.amp * math.exp(-dt / SHAKE_DECAY), self.gain * abs(accel))
        self.phase += 2 * math.pi * SHAKE_HZ * dt

    def angle(self) -> float:
        return self.amp * math.sin(self.phase)

    def rate(self) -> float:
        return self.amp * 2 * math.pi * SHAKE_HZ * math.cos(self.phase)


def _camera_view(s: np.ndarray, yaw: float, mount: Mount) -> RelativePose:
    """The leader pose as a camera turned by ``yaw`` (rad, left positive) sees it."""
    c, sn = math.cos(-yaw), math.sin(-yaw)
    px, py = s[0] - mount.d_f, s[1]
    return RelativePose(mount.d_f + c * px - sn * py, sn * px + c * py, float(s[2]) - yaw)


def _apply_faults(
    image: np.ndarray, points: np.ndarray, active: list[Fault], layout: ScreenLayout
) -> np.ndarray:
    """Occlusion (marker B covered by a dark object) and glare (a saturated patch on the screen)."""
    if not any(f.kind in ("occlusion", "glare") for f in active):
        return image
    out = image.copy()
    span = float(np.hypot(*(points[1] - points[0])))  # A to B, image pixels
    for f in active:
        if f.kind == "occlusion":
            half = 0.7 * span * layout.marker_w_px / (layout.l1_m / layout.pitch_x_m)
            x, y = points[1]
            cv2.rectangle(
                out, (int(x - half), int(y - half)), (int(x + half), int(y + half)), (20, 20, 20), -1
            )
        elif f.kind == "glare":
            centre = points.mean(axis=0) + np.array([0.15 * span, -0.1 * span])
            axes = (max(1, int(f.level * span)), max(1, int(0.6 * f.level * span)))
            cv2.ellipse(
                out, (int(centre[0]), int(centre[1])), axes, 20, 0, 360, (255, 255, 255), -1, cv2.LINE_AA
            )
    return out


def _profile_target(scenario: Scenario, t: float) -> tuple[float, float, np.ndarray]:
    _, seg = scenario.segment_at(t)
    return seg.v, seg.omega, np.array(seg.s_bar, dtype=np.float64)


def simulate(
    scenario: Scenario,
    follower: str = "oisac",
    *,
    ekf_settings: LeaderEkfSettings | None = None,
    seed: int | None = None,
    all_frames: bool = False,
    frame_hook: Callable[[float, np.ndarray, RxResult], None] | None = None,
    log: RunLog | None = None,
) -> RunLog:
    """Run one scenario in closed loop.

    Args:
        scenario: What the leader does and how the follower is set up.
        follower: ``"oisac"`` (received velocity) or ``"ekf"`` (EKF-estimated velocity).
        ekf_settings: Noise settings of the EKF follower (its defaults if None).
        seed: Overrides the scenario's seed.
        all_frames: Render and decode every camera frame. By default only the frames the
            controller uses are: the newest one before each control step (the follower acts
            on its newest frame, so the others change nothing but the receiver's tracking
            history), which makes a run three times faster at 30 fps.
        frame_hook: Called with ``(t, image, result)`` for every decoded frame (videos).
        log: A log to fill (the caller keeps what was recorded if the run is interrupted).

    Returns:
        The run's log.

    Raises:
        InputError: Unknown follower.
    """
    fs = scenario.follower
    rng = np.random.default_rng(np.random.SeedSequence([scenario.seed if seed is None else seed, 7]))
    mode = Mode.parse(fs.mode)
    renderer = FrameRenderer(mode=mode)
    intrinsics = CameraIntrinsics.default()
    mount = Mount()
    camera = CameraModel(rng, intrinsics=intrinsics, layout=renderer.layout, mount=mount)
    receiver = Receiver(mode=mode)
    pipeline = DisplayPipeline(DisplaySettings(scenario.f_pub, scenario.t_tx, scenario.queue_size))
    limits = VelocityLimits()
    accel = np.array([limits.dv_max, limits.domega_max])
    ekf_settings = ekf_settings or LeaderEkfSettings()
    brain = Follower(
        FollowerConfig(
            kind=follower,
            period=CONTROL_DT,
            hold_time=fs.hold_time,
            smoother=fs.smoother,
            brake_decel=fs.brake_decel,
            predict=fs.predict and mode is Mode.DEFAULT,
            link_latency=scenario.t_tx + 0.5 / scenario.f_pub,
            actuation_delay=0.5 * CONTROL_DT + BASE_LAG,
            estimator=fs.estimator,
            limits=limits,
            ekf=ekf_settings,
        ),
        intrinsics,
        renderer.layout,
        mount,
    )
    shake = _Shake(scenario.camera.shake, rng)
    fault_rng = np.random.default_rng(np.random.SeedSequence([scenario.seed if seed is None else seed, 11]))
    lost = True
    log = log or RunLog(scenario, follower)
    log.ekf_settings = ekf_settings if follower == "ekf" else None

    follower_pose = np.zeros(3)
    leader_pose = world_leader(follower_pose, scenario.s0)
    u_leader = np.zeros(2)  # actual leader velocity
    u_base = np.zeros(2)  # actual follower velocity
    u_cmd = np.zeros(2)  # commanded follower velocity
    screens: dict[int, np.ndarray] = {}
    blank = renderer.static_frame.copy()
    n_steps = int(round(scenario.duration / SUBSTEP))
    pub_every = 1.0 / scenario.f_pub
    frame_every = 1.0 / scenario.camera.fps
    next_pub = next_frame = next_control = 0.0

    for k in range(n_steps + 1):
        t = k * SUBSTEP
        if t >= next_pub - 1e-9:
            stopped = any(f.kind == "leader_stop" and f.active(t) for f in scenario.faults)
            gap = (np.zeros(2) if stopped else np.array(_profile_target(scenario, t)[:2])) - u_leader
            state = (
                int(np.sign(gap[0])) if abs(gap[0]) > 1e-6 else 0,
                int(np.sign(gap[1])) if abs(gap[1]) > 1e-6 else 0,
            )
            pipeline.publish(t, float(u_leader[0]), float(u_leader[1]), state)
            next_pub += pub_every
        frame_now = t >= next_frame - 1e-9
        if frame_now:
            next_frame += frame_every
        # a frame is used if the next one comes after the next control step
        use_frame = frame_now and (all_frames or next_frame > next_control + 1e-9)
        if use_frame:
            msg = pipeline.shown(t)
            msg_id = -1 if msg is None else msg.seq
            if msg is None:
                screen = blank
            else:
                if msg.seq not in screens:
                    packet = Packet(
                        v=float(np.clip(msg.v, -limits.v_max, limits.v_max)),
                        omega=float(np.clip(msg.omega, -limits.omega_max, limits.omega_max)),
                        seq=msg.seq % SEQ_MODULUS if mode is Mode.DEFAULT else None,
                        accel=msg.accel if mode is Mode.DEFAULT else (0, 0),
                    )
                    screens = {msg.seq: renderer.render(packet)}
                screen = screens[msg.seq]
            s_true = relative_pose(leader_pose, follower_pose)
            yaw_rate = float(u_base[1]) + shake.rate()
            blur = intrinsics.fx * abs(yaw_rate) * scenario.camera.exposure
            effects = CameraEffects(
                defocus_sigma_px=0.5,
                motion_blur_px=min(blur, 60.0),
                motion_blur_angle=0.0,
                noise_sigma=2.0,
                jpeg_quality=90 if scenario.camera.jpeg else None,
            )
            shot = camera.capture(
                screen, _camera_view(s_true, shake.angle(), mount), effects, screen_id=msg_id
            )
            active = [f for f in scenario.faults if f.active(t)]
            lost = any(f.kind == "dropout" for f in active) or any(
                f.kind == "frame_drop" and fault_rng.random() < f.level for f in active
            )
        if use_frame and not lost:  # a camera dropout or a dropped frame gives the follower nothing
            image = _apply_faults(shot.image, shot.points, active, renderer.layout)
            result = receiver.receive(image)
            brain.observe(t, result)
            err = float(np.abs(result.points - shot.points).max()) if result.points is not None else math.nan
            log.frames.append(
                {
                    "t": t,
                    "ok": float(result.packet is not None),
                    "found": float(result.points is not None),
                    "tracked": float(result.tracked),
                    "point_err_px": err,
                    "blur_px": blur,
                    "rx_ms": result.timings.get("total", 0.0) * 1e3,
                }
            )
            if frame_hook is not None:
                frame_hook(t, image, result)
        if t >= next_control - 1e-9:
            next_control += CONTROL_DT
            v_t, w_t, s_bar = _profile_target(scenario, t)
            u_cmd = brain.step(t, s_bar, own_velocity=u_base)
            target, u_hat, u_hat_meas = brain.target, brain.u_hat, brain.u_rx
            s_meas, frame_ok = brain.s_meas, brain.fresh
            s_true = relative_pose(leader_pose, follower_pose)
            eps = formation_error(s_true, s_bar)
            vis = check_visibility(s_true)
            meas = s_meas if s_meas is not None else np.full(3, math.nan)
            log.rows.append(
                {
                    "t": t,
                    "leader_x": leader_pose[0],
                    "leader_y": leader_pose[1],
                    "leader_theta": leader_pose[2],
                    "follower_x": follower_pose[0],
                    "follower_y": follower_pose[1],
                    "follower_theta": follower_pose[2],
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
                    "v_l": u_leader[0],
                    "omega_l": u_leader[1],
                    "v_l_cmd": v_t,
                    "omega_l_cmd": w_t,
                    "v_hat": u_hat[0],
                    "omega_hat": u_hat[1],
                    "v_rx": math.nan if u_hat_meas is None else u_hat_meas[0],
                    "omega_rx": math.nan if u_hat_meas is None else u_hat_meas[1],
                    "v_f_target": target[0],
                    "omega_f_target": target[1],
                    "v_f": u_cmd[0],
                    "omega_f": u_cmd[1],
                    "markers": float(frame_ok),
                    "packet": float(u_hat_meas is not None),
                    "visible": float(vis.ok),
                    "distance": float(np.hypot(*(leader_pose[:2] - follower_pose[:2]))),
                    "fault": float(any(f.active(t) for f in scenario.faults)),
                }
            )
        # leader: its own acceleration limits toward the profile's command (or a dead stop)
        v_t, w_t, _ = _profile_target(scenario, t)
        step = accel * SUBSTEP
        u_leader = u_leader + np.clip(np.array([v_t, w_t]) - u_leader, -step, step)
        if any(f.kind == "leader_stop" and f.active(t) for f in scenario.faults):
            u_leader = np.zeros(2)
        # follower base: first-order response to the command; acceleration shakes the camera
        a = (u_cmd - u_base) / BASE_LAG
        u_base = u_base + a * SUBSTEP
        shake.step(float(a[0]), SUBSTEP)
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
