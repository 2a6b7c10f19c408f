"""The two Turtlebot2s as physical systems: camera latency, Kobuki bases, odometry, calibration.

Small blocks with named inputs and outputs, each stepped by the simulator (in the spirit of
python-control's I/O systems): :class:`FrameLatency` (camera exposure -> decoded frame available
to the controller), :class:`KobukiBase` (velocity command -> wheel and body velocity),
:class:`Odometry` (wheel speed and body yaw rate -> the follower's own velocity as its EKF sees
it) and :class:`Calibration` (the true camera and mounting geometry of one trial, against which
the world is rendered while the follower keeps the nominal values).

Every physical figure lives in one frozen :class:`RobotModel`, with its source. Where no
published measurement was found the figure is marked ASSUMED and the reasoning is given.
``RobotModel.turtlebot2()`` is the default; ``RobotModel.ideal()`` reproduces the simulator as it
was before this module (no latency, a 50 ms first-order follower base, a leader that follows its
rate-limited profile exactly, perfect odometry, no calibration error, no trial randomness).

Units: seconds, metres, radians, m/s, rad/s, pixels. Velocities are ``[v, omega]``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount
from oisac.sim.camera_model import CameraModel
from oisac.sim.scenario import Scenario

__all__ = ["Calibration", "FrameLatency", "KobukiBase", "Odometry", "RobotModel", "TiltedCamera", "Trial"]

FloatArray = npt.NDArray[np.float64]
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class RobotModel:
    """Every physical parameter of the simulated Turtlebot2 pair, with its source.

    Camera-to-decode latency (Kinect v1 RGB, USB 2, ``openni_camera``, ROS transport, decoder):

    * ``latency_mean`` = 0.080 s. The Kinect v1 reads its 640x480 Bayer frame out over one frame
      period (33 ms at 30 fps) and streams it over USB 2 isochronous transfers; the driver
      delivers a frame once it is complete (a second frame period of buffering), then debayers
      and publishes it (a few ms, nodelet or TCPROS) and our receiver decodes it (about 10 ms).
      Microsoft quoted 102 ms *minimum* latency for the Kinect v1 including skeleton processing
      (Xbox One reveal, 2013, e.g. k-visor.com/kinect2.html); Digital Foundry (eurogamer.net,
      "Tech Analysis: Kinect") names acquisition and USB transfer as its fixed costs. The camera
      part alone is therefore well under 102 ms; 80 ms sits in the 60-100 ms range.
    * ``latency_std`` = 0.007 s. ``rostopic hz /camera/rgb/image_rect_color`` on a Kinect gives
      inter-frame intervals of 33-62 ms with a standard deviation of 6.9 ms (srv/fovis issue 7).
    * ``latency_min`` = 0.060 s: no frame is complete before its readout and transfer (2 x 30 ms).

    Kobuki base (both robots):

    * ``follower_tau`` = ``leader_tau`` = 0.10 s, first-order response of the wheel-speed loop.
      ASSUMED: Kobuki's firmware PID is not documented; a Turtlebot2 motor identification
      (jafma.net, "Turtlebot 2 movement analysis", first-order plus delay) exists but its figures
      were not accessible. 0.1 s is the issue's middle ground (50 ms was too kind, 0.2 s slow).
    * ``dead_time`` = 0.020 s: Kobuki runs its control and feedback cycle at 50 Hz (protocol
      specification, yujinrobot.github.io/kobuki), so a command waits up to one cycle.
    * ``accel_max_v`` = 2.0 m/s^2: "maximum is actually 2.0" (turtlebot_bringup
      param/defaults/smoother.yaml, next to ``accel_lim_v: 1.0``). ``accel_max_w`` = 3.5 rad/s^2:
      kobuki_driver AccelerationLimiter default ``angular_acceleration_max_ = 3.5``. The driver's
      limiter itself (0.5 / 0.6 m/s^2) is off by default (``enable_acceleration_limiter``) and not
      modelled; ``yocs_velocity_smoother`` (accel 1.0, decel 1.5 m/s^2 on the Turtlebot) is looser
      than the follower's own smoother and not modelled either.
    * ``slip_std`` = 0.01, ``yaw_slip_std`` = 0.01: per-trial ratio error between what the base
      does and what its encoders say (wheel radius hard-coded in the firmware, yujinrobot/kobuki
      issue 80; tyre wear; slip). ASSUMED 1 %: no Kobuki measurement found.

    Odometry (the EKF follower's only knowledge of its own motion):

    * ``odom_rate_hz`` = 50 (Kobuki feedback rate, protocol specification).
    * ``odom_tick_m`` = 8.5292e-5 m per encoder tick (kobuki_driver "Kobuki Parameters": 11.724
      ticks/mm).
    * ``gyro_bias_std`` = 1 deg/min: Kobuki's maintainer on gyro drift, "a couple of degrees a
      minute at worst" (yujinrobot/kobuki issue 371). kobuki_node takes the heading from the gyro.
    * ``gyro_noise_density`` = 0.03 deg/s/sqrt(Hz): ASSUMED, typical MEMS rate-gyro datasheet
      figure; Kobuki does not document its part.
    * ``heading_resolution`` = 0.01 deg (Kobuki inertial sensor packet unit).

    Calibration of one trial (drawn per seed; the follower uses the nominal values):

    * ``focal_std`` = 0.5 % (fx and fy together), ``principal_std_px`` = 2 px: ASSUMED residual
      errors of a checkerboard (Zhang) calibration of a 640x480 camera. For scale: Kinect v1 RGB
      units differ from the factory 525 px by up to 2 % (TUM RGB-D benchmark, fr1/fr2/fr3:
      fx 517.3 / 520.9 / 535.4 px), which a per-unit calibration removes.
    * ``mount_std_m`` = 5 mm on d_l and d_f: ASSUMED tape-measure accuracy of the mounting.
    * ``pitch_std`` = ``yaw_std`` = 0.5 deg: ASSUMED mounting error of a screwed camera bracket
      (the Kinect placement "is not exact either", yujinrobot/kobuki issue 80).

    Trial protocol:

    * ``brake_jitter_s`` = 0.5 s: the braking instant of a run is moved by U(-0.5, 0.5) s.
    * ``s0_std`` = (0.02 m, 0.02 m, 0.02 rad): initial placement of the robots by hand.
    """

    name: str = "turtlebot2"
    latency_mean: float = 0.080  # s, Kinect v1 -> USB 2 -> openni_camera -> ROS -> decoder
    latency_std: float = 0.007  # s, Kinect image topic interval jitter (srv/fovis#7: 6.9 ms)
    latency_min: float = 0.060  # s, readout plus transfer of a frame (2 frame periods)
    follower_tau: float = 0.10  # s, ASSUMED Kobuki wheel-speed loop time constant
    leader_tau: float = 0.10  # s, the same base under the leader
    dead_time: float = 0.020  # s, one Kobuki 50 Hz control cycle (protocol specification)
    accel_max_v: float = 2.0  # m/s^2, turtlebot_bringup smoother.yaml "maximum is actually 2.0"
    accel_max_w: float = 3.5  # rad/s^2, kobuki_driver AccelerationLimiter default
    slip_std: float = 0.01  # 1, ASSUMED per-trial body/encoder speed ratio error
    yaw_slip_std: float = 0.01  # 1, ASSUMED per-trial body/commanded yaw-rate ratio error
    odom_rate_hz: float = 50.0  # Hz, Kobuki feedback rate; 0 = perfect odometry
    odom_tick_m: float = 8.5292090497737556e-5  # m/tick, kobuki_driver Kobuki Parameters
    gyro_bias_std: float = 1.0 * _DEG / 60.0  # rad/s, yujinrobot/kobuki#371 "couple of deg a minute"
    gyro_noise_density: float = 0.03 * _DEG  # rad/s/sqrt(Hz), ASSUMED MEMS gyro figure
    heading_resolution: float = 0.01 * _DEG  # rad, Kobuki inertial packet unit
    focal_std: float = 0.005  # 1, ASSUMED checkerboard residual focal error
    principal_std_px: float = 2.0  # px, ASSUMED checkerboard residual principal point error
    mount_std_m: float = 0.005  # m, ASSUMED d_l / d_f measurement error
    pitch_std: float = 0.5 * _DEG  # rad, ASSUMED bracket error
    yaw_std: float = 0.5 * _DEG  # rad, ASSUMED bracket error
    brake_jitter_s: float = 0.5  # s, half-width of the braking-instant jitter
    s0_std: tuple[float, float, float] = (0.02, 0.02, 0.02)  # m, m, rad, hand placement

    @classmethod
    def turtlebot2(cls) -> RobotModel:
        """The paper's platform (the default)."""
        return cls()

    @classmethod
    def ideal(cls) -> RobotModel:
        """The simulator before the robot model: for comparison only, never the default."""
        return cls(
            name="ideal",
            latency_mean=0.0,
            latency_std=0.0,
            latency_min=0.0,
            follower_tau=0.05,
            leader_tau=0.0,
            dead_time=0.0,
            accel_max_v=math.inf,
            accel_max_w=math.inf,
            slip_std=0.0,
            yaw_slip_std=0.0,
            odom_rate_hz=0.0,
            gyro_bias_std=0.0,
            gyro_noise_density=0.0,
            heading_resolution=0.0,
            focal_std=0.0,
            principal_std_px=0.0,
            mount_std_m=0.0,
            pitch_std=0.0,
            yaw_std=0.0,
            brake_jitter_s=0.0,
            s0_std=(0.0, 0.0, 0.0),
        )

    def with_(self, **changes: Any) -> RobotModel:
        """A copy with some parameters replaced."""
        return replace(self, **changes)

    def summary(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict (for reports: latency, base time constant, slip)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    def draw(self, seed: int) -> Trial:
        """The physical randomness of one trial, from its seed alone."""
        return Trial.draw(self, seed)


@dataclass(frozen=True)
class Calibration:
    """The true camera and mounting of one trial, as errors against the nominal values.

    Attributes:
        focal_scale: True focal lengths are the nominal ones times this (1).
        dcx: Principal point error along x, px.
        dcy: Principal point error along y, px.
        dd_l: Error of d_l (screen centre behind the leader's origin), m.
        dd_f: Error of d_f (camera ahead of the follower's origin), m.
        pitch: Camera pitch, rad, positive nose down (REP 103: about the left axis).
        yaw: Camera yaw, rad, positive to the left.
    """

    focal_scale: float = 1.0
    dcx: float = 0.0
    dcy: float = 0.0
    dd_l: float = 0.0
    dd_f: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    @classmethod
    def draw(cls, model: RobotModel, rng: np.random.Generator) -> Calibration:
        """Gaussian errors with the model's standard deviations (7 draws, in field order)."""
        e = rng.standard_normal(7)
        return cls(
            focal_scale=1.0 + model.focal_std * float(e[0]),
            dcx=model.principal_std_px * float(e[1]),
            dcy=model.principal_std_px * float(e[2]),
            dd_l=model.mount_std_m * float(e[3]),
            dd_f=model.mount_std_m * float(e[4]),
            pitch=model.pitch_std * float(e[5]),
            yaw=model.yaw_std * float(e[6]),
        )

    @property
    def is_zero(self) -> bool:
        """No error at all (the world uses the nominal objects themselves)."""
        return self == Calibration()

    def intrinsics(self, nominal: CameraIntrinsics) -> CameraIntrinsics:
        """The true intrinsics."""
        if self.is_zero:
            return nominal
        return replace(
            nominal,
            fx=nominal.fx * self.focal_scale,
            fy=nominal.fy * self.focal_scale,
            cx=nominal.cx + self.dcx,
            cy=nominal.cy + self.dcy,
        )

    def mount(self, nominal: Mount) -> Mount:
        """The true mounting offsets."""
        if self.is_zero:
            return nominal
        return Mount(d_l=nominal.d_l + self.dd_l, d_f=nominal.d_f + self.dd_f)


class TiltedCamera(CameraModel):
    """A :class:`CameraModel` whose optical axis is pitched by ``pitch`` rad (positive nose down).

    The camera frame is rotated about its x axis (right): a point ahead of a camera pitched
    down appears higher in the image. Yaw is applied by the simulator to the relative pose.
    """

    def __init__(self, rng: np.random.Generator, *, pitch: float = 0.0, **kwargs: Any) -> None:
        super().__init__(rng, **kwargs)
        c, s = math.cos(pitch), math.sin(pitch)
        self._tilt = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
        self.pitch = pitch

    def _plane(self, pose: Any) -> FloatArray:
        plane = super()._plane(pose)
        return plane if self.pitch == 0.0 else np.asarray(self._tilt @ plane, dtype=np.float64)


@dataclass(frozen=True)
class Trial:
    """What one seed draws: calibration, base ratios, odometry errors and the trial protocol.

    Attributes:
        seed: The trial's seed.
        calibration: True camera and mounting errors.
        follower_ratio: Follower body / encoder velocity ratios ``[v, omega]``.
        leader_ratio: Leader body / commanded velocity ratios ``[v, omega]``.
        gyro_bias: The follower's gyro bias, rad/s.
        brake_shift: Seconds added to the start of the last segment (the braking instant).
        s0_offset: Added to the initial relative pose (m, m, rad).
    """

    seed: int
    calibration: Calibration
    follower_ratio: tuple[float, float]
    leader_ratio: tuple[float, float]
    gyro_bias: float
    brake_shift: float
    s0_offset: tuple[float, float, float]

    @classmethod
    def draw(cls, model: RobotModel, seed: int) -> Trial:
        """All of a trial's per-run constants from ``SeedSequence([seed, 13])``'s first child."""
        rng = np.random.default_rng(_children(seed)[0])
        calib = Calibration.draw(model, rng)
        e = rng.standard_normal(5)
        u = float(rng.uniform(-1.0, 1.0))
        s0 = rng.standard_normal(3) * np.array(model.s0_std)
        return cls(
            seed=seed,
            calibration=calib,
            follower_ratio=(1.0 + model.slip_std * float(e[0]), 1.0 + model.yaw_slip_std * float(e[1])),
            leader_ratio=(1.0 + model.slip_std * float(e[2]), 1.0 + model.yaw_slip_std * float(e[3])),
            gyro_bias=model.gyro_bias_std * float(e[4]),
            brake_shift=model.brake_jitter_s * u,
            s0_offset=(float(s0[0]), float(s0[1]), float(s0[2])),
        )

    def rng(self, stream: int) -> np.random.Generator:
        """The trial's random stream ``stream`` (1: latency jitter, 2: odometry noise)."""
        return np.random.default_rng(_children(self.seed)[stream])

    def apply(self, scenario: Scenario) -> Scenario:
        """The scenario as this trial runs it: braking instant moved, initial pose offset."""
        if self.brake_shift == 0.0 and not any(self.s0_offset):
            return scenario
        segs = list(scenario.segments)
        if len(segs) >= 2:
            shift = min(max(self.brake_shift, -0.5 * segs[-2].duration), 0.5 * segs[-1].duration)
            segs[-2] = replace(segs[-2], duration=segs[-2].duration + shift)
            segs[-1] = replace(segs[-1], duration=segs[-1].duration - shift)
        s0 = tuple(float(a + b) for a, b in zip(scenario.s0, self.s0_offset, strict=True))
        return replace(scenario, segments=tuple(segs), s0=(s0[0], s0[1], s0[2]))

    def summary(self) -> dict[str, Any]:
        """The draws as a JSON-ready dict."""
        out = asdict(self)
        out["follower_ratio"], out["leader_ratio"] = list(self.follower_ratio), list(self.leader_ratio)
        out["s0_offset"] = list(self.s0_offset)
        return out


def _children(seed: int) -> list[np.random.SeedSequence]:
    return np.random.SeedSequence([seed, 13]).spawn(3)


class FrameLatency:
    """Camera exposure -> decoded frame available to the controller, a FIFO with jittered delay.

    Input: a frame stamped at its exposure time (as a ROS image header is). Output: the frame,
    with that stamp, once its latency has elapsed. Latencies are drawn per frame, Gaussian
    ``N(mean, std)`` truncated below at ``minimum``; frames leave in the order they were taken.

    Args:
        mean: Mean latency, s.
        std: Standard deviation of the latency, s.
        minimum: Shortest latency, s.
        rng: Source of the jitter (not used when ``std`` is 0).
    """

    def __init__(self, mean: float, std: float, minimum: float, rng: np.random.Generator) -> None:
        self.mean, self.std, self.minimum = mean, std, minimum
        self._rng = rng
        self._draws: deque[float] = deque()
        self._last = -math.inf  # release time of the last frame (FIFO)
        self._pending: deque[tuple[float, float, Any]] = deque()

    def _latency(self, ahead: int) -> float:
        while len(self._draws) <= ahead:
            extra = self.std * float(self._rng.standard_normal()) if self.std > 0 else 0.0
            self._draws.append(max(self.minimum, self.mean + extra))
        return self._draws[ahead]

    def arrival(self, stamp: float, ahead: int = 0) -> float:
        """When the next frame (``ahead`` = 0) or the one after (1), exposed at ``stamp``, arrives."""
        return max(stamp + self._latency(ahead), self._last)

    def push(self, stamp: float, item: Any) -> float:
        """Enter a frame exposed at ``stamp``; returns its release time."""
        release = self.skip(stamp)
        self._pending.append((release, stamp, item))
        return release

    def skip(self, stamp: float) -> float:
        """A frame exposed at ``stamp`` that goes through the pipeline but is not decoded."""
        release = self.arrival(stamp)
        self._draws.popleft()
        self._last = release
        return release

    def pop(self, t: float) -> list[tuple[float, Any]]:
        """Frames released by time ``t``: ``(exposure stamp, item)``, oldest first."""
        out = []
        while self._pending and self._pending[0][0] <= t + 1e-9:
            _, stamp, item = self._pending.popleft()
            out.append((stamp, item))
        return out


class KobukiBase:
    """Velocity command -> wheel velocity (what the encoders see) -> body velocity.

    A command waits ``dead_time`` (whole steps), the wheel-speed loop follows it to first order
    with time constant ``tau`` within the acceleration limits, and the body moves at the wheel
    velocity times ``ratio`` (slip and wheel-radius error). ``tau`` = 0 follows the command at
    once (no lag, no limit).

    Args:
        tau: Time constant, s.
        dead_time: Command delay, s.
        accel_max: Acceleration limits ``[m/s^2, rad/s^2]``.
        ratio: Body / wheel velocity ratios ``[v, omega]``.
        dt: The step the simulator calls :meth:`step` with, s.
    """

    def __init__(
        self, tau: float, dead_time: float, accel_max: npt.ArrayLike, ratio: npt.ArrayLike, dt: float
    ) -> None:
        self.tau, self.dt = tau, dt
        self.accel_max = np.asarray(accel_max, dtype=np.float64)
        self.ratio = np.asarray(ratio, dtype=np.float64)
        self._delay = int(round(dead_time / dt))
        self._queue: deque[FloatArray] = deque()
        self.wheel = np.zeros(2)  # wheel velocity in command units, m/s and rad/s
        self.body = np.zeros(2)  # true body velocity
        self.accel = np.zeros(2)  # wheel acceleration over the last step
        # the step in Python floats (a two-element step costs more in numpy calls than in sums)
        self._limits = (float(self.accel_max[0]), float(self.accel_max[1]))
        self._limited = bool(np.isfinite(self.accel_max).any())
        self._ratios = (float(self.ratio[0]), float(self.ratio[1]))
        self._slips = bool((self.ratio != 1.0).any())

    def step(self, command: npt.ArrayLike) -> FloatArray:
        """Advance one step ``dt`` with ``command`` ``[v, omega]``; returns the body velocity."""
        cmd = np.asarray(command, dtype=np.float64)
        if self._delay:
            self._queue.append(cmd)
            cmd = self._queue.popleft() if len(self._queue) > self._delay else np.zeros(2)
        c0, c1 = float(cmd[0]), float(cmd[1])
        w0, w1 = float(self.wheel[0]), float(self.wheel[1])
        if self.tau > 0:
            a0, a1 = (c0 - w0) / self.tau, (c1 - w1) / self.tau
            if self._limited:  # np.clip's min(max(a, -limit), limit)
                m0, m1 = self._limits
                a0, a1 = min(max(a0, -m0), m0), min(max(a1, -m1), m1)
            self.accel = np.array([a0, a1])
            self.wheel = np.array([w0 + a0 * self.dt, w1 + a1 * self.dt])
        else:
            self.accel = np.array([(c0 - w0) / self.dt, (c1 - w1) / self.dt])
            self.wheel = cmd.copy()
        if self._slips:
            r0, r1 = self._ratios
            self.body = np.array([float(self.wheel[0]) * r0, float(self.wheel[1]) * r1])
        else:
            self.body = self.wheel
        return self.body

    def stop(self) -> None:
        """Stop dead (a collision-like stop): no motion, no pending command."""
        self._queue.clear()
        self.wheel, self.body, self.accel = np.zeros(2), np.zeros(2), np.zeros(2)


class Odometry:
    """Encoders and gyro -> the follower's own velocity, as Kobuki's odometry reports it.

    Inputs per step: the wheel velocity (encoders: distance in ticks) and the body yaw rate
    (gyro, with bias and white rate noise, heading quantised). Every ``1/rate`` s a sample
    ``(t, distance, heading)`` is published; :meth:`velocity` is the mean velocity over the
    last control period from the published samples. ``rate`` = 0 is perfect odometry: the true
    body velocity of the moment.

    Args:
        model: Odometry parameters (rate, tick, noise density, heading resolution).
        bias: This trial's gyro bias, rad/s.
        rng: Source of the gyro's white noise.
        dt: The step the simulator calls :meth:`advance` with, s.
    """

    def __init__(self, model: RobotModel, bias: float, rng: np.random.Generator, dt: float) -> None:
        self.rate, self.tick, self.res = model.odom_rate_hz, model.odom_tick_m, model.heading_resolution
        self.bias, self.dt, self._rng = bias, dt, rng
        self.noise_std = model.gyro_noise_density / math.sqrt(dt)  # per-step rate noise, rad/s
        self.distance = 0.0  # true wheel distance, m
        self.heading = 0.0  # gyro-integrated heading, rad (before quantisation)
        self.t = 0.0
        self._next = 0.0
        self._truth = np.zeros(2)
        self.samples: deque[tuple[float, float, float]] = deque(maxlen=64)

    def advance(self, wheel: npt.ArrayLike, body: npt.ArrayLike) -> None:
        """One step: ``wheel`` velocity ``[v, omega]`` (encoders) and true ``body`` velocity."""
        w, b = np.asarray(wheel, dtype=np.float64), np.asarray(body, dtype=np.float64)
        self._truth = b.copy()
        if self.rate <= 0:
            return
        if self.t >= self._next - 1e-9:
            self._publish()
        noise = self.noise_std * float(self._rng.standard_normal()) if self.noise_std > 0 else 0.0
        self.distance += float(w[0]) * self.dt
        self.heading += (float(b[1]) + self.bias + noise) * self.dt
        self.t += self.dt

    def _publish(self) -> None:
        ticks = math.floor(self.distance / self.tick) if self.tick > 0 else self.distance
        dist = ticks * self.tick if self.tick > 0 else self.distance
        head = round(self.heading / self.res) * self.res if self.res > 0 else self.heading
        self.samples.append((self.t, dist, head))
        self._next += 1.0 / self.rate

    def velocity(self, period: float) -> FloatArray:
        """Mean ``[v, omega]`` over the last ``period`` s of published samples (the truth if perfect)."""
        if self.rate <= 0:
            return self._truth.copy()
        if self.t >= self._next - 1e-9:
            self._publish()
        if len(self.samples) < 2:
            return np.zeros(2)
        t1, d1, h1 = self.samples[-1]
        t0, d0, h0 = self.samples[0]
        for s in reversed(self.samples):
            if s[0] <= t1 - period + 1e-9:
                t0, d0, h0 = s
                break
        span = t1 - t0
        return np.array([(d1 - d0) / span, (h1 - h0) / span]) if span > 0 else np.zeros(2)
