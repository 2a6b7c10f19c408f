"""The follower's camera in the simulated world: renders what it sees and decodes it.

The world renders with the trial's true intrinsics, mounting and camera yaw; the receiver
knows none of them. An :class:`~oisac.sim.adversary.Adversary` may put a second screen into
the view (drawn first, so that the leader's screen is in front where they overlap) or change
what the leader's own screen shows.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import replace

import cv2
import numpy as np

from oisac.control.law import VelocityLimits
from oisac.core.kinematics import relative_pose
from oisac.link.auth import LinkKey
from oisac.link.layout import ScreenLayout
from oisac.link.packet import SEQ_MODULUS, Mode, Packet, Plan, Relay
from oisac.link.receiver import Receiver, RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose
from oisac.sim.adversary import Adversary
from oisac.sim.camera_effects import MAX_MOTION_BLUR_PX
from oisac.sim.camera_model import CameraEffects
from oisac.sim.display import Message
from oisac.sim.robot import TiltedCamera, Trial
from oisac.sim.scenario import Fault, Scenario

__all__ = ["Eye"]

SHAKE_HZ, SHAKE_DECAY = 6.0, 0.4  # body-shake frequency (Hz) and decay time (s)
LIAR_ACCEL = np.array([0.5, 0.2])  # m/s^2, rad/s^2: a lying screen ramps like a leader (SPEC limits)
SCREENS_KEPT = 8  # rendered screens kept for the frames that show them again
_CLEAN = CameraEffects(defocus_sigma_px=0.0, noise_sigma=0.0, jpeg_quality=None)  # a first layer


class Shake:
    """Yaw jitter of the camera that grows with the follower's acceleration and decays."""

    def __init__(self, gain: float, rng: np.random.Generator) -> None:
        self.gain, self.amp, self.phase = gain, 0.0, float(rng.uniform(0, 2 * math.pi))

    def step(self, accel: float, dt: float) -> None:
        """Advance by ``dt`` seconds with the base accelerating at ``accel`` (m/s^2)."""
        self.amp = max(self.amp * math.exp(-dt / SHAKE_DECAY), self.gain * abs(accel))
        self.phase += 2 * math.pi * SHAKE_HZ * dt

    def angle(self) -> float:
        """Yaw offset now, rad."""
        return self.amp * math.sin(self.phase)

    def rate(self) -> float:
        """Yaw rate now, rad/s."""
        return self.amp * 2 * math.pi * SHAKE_HZ * math.cos(self.phase)


def camera_view(s: np.ndarray, yaw: float, mount: Mount) -> RelativePose:
    """The leader pose as a camera turned by ``yaw`` (rad, left positive) sees it."""
    c, sn = math.cos(-yaw), math.sin(-yaw)
    px, py = s[0] - mount.d_f, s[1]
    return RelativePose(mount.d_f + c * px - sn * py, sn * px + c * py, float(s[2]) - yaw)


def apply_faults(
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


class Eye:
    """The follower's camera: renders the leader's screen (and any second screen) and decodes it.

    Args:
        scenario: The run's scenario.
        mode: Link mode.
        rng: The camera's random stream.
        trial: What the seed drew (true calibration).
        frames: The run log's per-frame list to append to.
        adversary: An attack, or None.
        key: The link key both robots share, or None.
        layout: The screen's layout (the mode's built-in one if None); both robots hold it.
    """

    def __init__(
        self,
        scenario: Scenario,
        mode: Mode,
        rng: np.random.Generator,
        trial: Trial,
        frames: list[dict[str, float]],
        adversary: Adversary | None = None,
        key: LinkKey | None = None,
        layout: ScreenLayout | None = None,
    ) -> None:
        self.scenario, self.mode, self.frames = scenario, mode, frames
        self.adversary = adversary
        self.faults = scenario.faults  # the camera's faults (a column's other hops: their own)
        self.renderer = FrameRenderer(layout, mode=mode, key=key)
        calib = trial.calibration
        self.mount = calib.mount(Mount())
        self.yaw = calib.yaw
        x0, y0, x1, y1 = self.renderer.layout.data_rect_px  # where the renderer's frames differ
        self.camera = TiltedCamera(
            rng,
            pitch=calib.pitch,
            intrinsics=calib.intrinsics(CameraIntrinsics.default()),
            layout=self.renderer.layout,
            mount=self.mount,
            varying=(math.floor(x0), math.floor(y0), math.ceil(x1), math.ceil(y1)),
        )
        self.receiver = Receiver(self.renderer.layout, mode=mode, key=key)
        self.shake = Shake(scenario.camera.shake, rng)
        self.fault_rng = np.random.default_rng(np.random.SeedSequence([trial.seed, 11]))
        self.screens: dict[tuple[int, float, float, Relay | None, Plan | None], np.ndarray] = {}
        self.blank = self.renderer.static_frame.copy()
        # what the leader's screen showed at each camera frame, newest last (for a relay)
        depth = 2 + (adversary.delay_frames if adversary is not None else 0)
        self.history: deque[Message | None] = deque(maxlen=depth)
        self._held: list[Message] = []  # loop / freeze: the frames the screen keeps showing

    def record(self, t: float, msg: Message | None) -> Message | None:
        """What the leader's screen shows at frame time ``t`` (after the attack); kept for a relay."""
        adv = self.adversary
        shown = msg
        if adv is not None and adv.active(t) and msg is not None:
            if adv.kind == "liar":
                # a liar that gets through the plausibility gate: it claims to accelerate at
                # the leader's limit up to its claim, as a real leader would
                ramp = LIAR_ACCEL * (t - adv.start)
                v = float(np.clip(adv.claim[0], -ramp[0], ramp[0]))
                omega = float(np.clip(adv.claim[1], -ramp[1], ramp[1]))
                state = (int(abs(v) < abs(adv.claim[0])), int(abs(omega) < abs(adv.claim[1])))
                shown = replace(msg, v=v, omega=omega, accel=state)
            elif adv.kind in ("loop", "freeze"):
                if not self._held:
                    distinct = [m for m in self.history if m is not None]
                    self._held = distinct[-2:] if adv.kind == "loop" else distinct[-1:]
                    self._held = self._held or [msg]
                k = int((t - adv.start) * self.scenario.f_pub) % len(self._held)
                shown = self._held[k]
        self.history.append(shown)
        return shown

    def _screen(self, msg: Message | None, limits: VelocityLimits) -> tuple[np.ndarray, int]:
        if msg is None:
            return self.blank, -1
        key = (msg.seq, msg.v, msg.omega, msg.relay, msg.plan)
        if key not in self.screens:
            default = self.mode is Mode.DEFAULT
            if msg.relay is not None and default:
                packet = Packet.relayed(msg.relay, msg.seq % SEQ_MODULUS)
            elif msg.plan is not None and default:
                packet = Packet.planned(msg.plan, msg.seq % SEQ_MODULUS)
            else:
                packet = Packet(
                    v=float(np.clip(msg.v, -limits.v_max, limits.v_max)),
                    omega=float(np.clip(msg.omega, -limits.omega_max, limits.omega_max)),
                    seq=msg.seq % SEQ_MODULUS if default else None,
                    accel=msg.accel if default else (0, 0),
                )
            self.renderer.counter = msg.seq  # a keyed leader counts its published messages
            if len(self.screens) > SCREENS_KEPT:
                # the oldest goes: its memory takes the next screen (letting all go at once hands
                # the pages back to the system, to be faulted in again)
                self.screens.pop(next(iter(self.screens)))
            self.screens[key] = self.renderer.render(packet)
        return self.screens[key], hash(key) & 0x7FFFFFFF

    def _second(
        self, t: float, follower: np.ndarray, yaw: float, limits: VelocityLimits
    ) -> np.ndarray | None:
        """The second screen drawn on a clean background, or None if no attack shows one now."""
        adv = self.adversary
        if adv is None or not adv.second_screen or not adv.active(t):
            return None
        history = list(self.history)
        delay = adv.delay_frames if adv.kind == "relay" else 0
        msg = history[-1 - delay] if len(history) > delay else None
        screen, _ = self._screen(msg, limits)
        s = relative_pose(np.array(adv.pose, dtype=np.float64), follower)
        view = camera_view(s, yaw, self.mount)
        return self.camera.capture(screen, view, _CLEAN).image

    def shoot(
        self,
        t: float,
        msg: Message | None,
        poses: tuple[np.ndarray, np.ndarray],
        yaw_rate: float,
        limits: VelocityLimits,
        hook: Callable[[float, np.ndarray, RxResult], None] | None,
    ) -> RxResult | None:
        """Expose a frame at ``t`` and decode it; None if a fault took the frame away.

        Args:
            t: Exposure time, seconds.
            msg: What the leader's screen shows (after :meth:`record`).
            poses: World poses ``(leader, follower)``.
            yaw_rate: The follower's yaw rate, rad/s (motion blur).
            limits: Velocity range of the link.
            hook: Called with ``(t, image, result)``.
        """
        leader, follower = poses
        sc = self.scenario
        yaw_rate += self.shake.rate()
        blur = self.camera.intrinsics.fx * abs(yaw_rate) * sc.camera.exposure
        effects = CameraEffects(
            defocus_sigma_px=0.5,
            motion_blur_px=min(blur, MAX_MOTION_BLUR_PX),  # a faster turn smears no more
            motion_blur_angle=0.0,
            noise_sigma=2.0,
            jpeg_quality=90 if sc.camera.jpeg else None,
        )
        yaw = self.shake.angle() + self.yaw if self.yaw else self.shake.angle()
        background = self._second(t, follower, yaw, limits)
        adv = self.adversary
        if adv is not None and adv.leader_hidden(t):
            shot = None
            image = self._expose(background, effects)
        else:
            screen, msg_id = self._screen(msg, limits)
            s_true = relative_pose(leader, follower)
            view = camera_view(s_true, yaw, self.mount)
            shot = self.camera.capture(screen, view, effects, background=background, screen_id=msg_id)
            image = shot.image
        active = [f for f in self.faults if f.active(t)]
        if any(f.kind == "dropout" for f in active) or any(
            f.kind == "frame_drop" and self.fault_rng.random() < f.level for f in active
        ):
            return None  # a camera dropout or a dropped frame gives the follower nothing
        if shot is not None:
            image = apply_faults(image, shot.points, active, self.renderer.layout)
        result = self.receiver.receive(image)
        err = math.nan
        if result.points is not None and shot is not None:
            err = float(np.abs(result.points - shot.points).max())
        self.frames.append(
            {
                "t": t,
                "ok": float(result.packet is not None),
                "found": float(result.points is not None),
                "tracked": float(result.tracked),
                "point_err_px": err,
                "blur_px": blur,
                "rx_ms": result.timings.get("total", 0.0) * 1e3,
                "sightings": float(len(result.sightings)),
            }
        )
        if hook is not None:
            hook(t, image, result)
        return result

    def _expose(self, scene: np.ndarray | None, effects: CameraEffects) -> np.ndarray:
        """A frame without the leader: ``scene`` (or the plain background), blurred and noisy."""
        far = RelativePose(-5.0, 0.0, 0.0)  # behind the camera: draws nothing
        return self.camera.capture(self.blank, far, effects, background=scene).image
