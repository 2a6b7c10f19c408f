"""The follower fails safe: no motion without the leader, a bounded stop when it is lost."""

from __future__ import annotations

import math

import numpy as np

from oisac.control.follower import Follower, FollowerConfig
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Packet
from oisac.link.receiver import RxResult
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose, screen_points_camera

INTR = CameraIntrinsics.default()
LAYOUT = ScreenLayout()
S_BAR = np.array([0.75, 0.0, 0.0])


def _seen(pose: RelativePose, packet: Packet | None) -> RxResult:
    pts = INTR.project(screen_points_camera(pose, LAYOUT, Mount(), LAYOUT.marker_centres_px))
    return RxResult("ok" if packet else "bad_packet", pts, packet)


def _blind() -> RxResult:
    return RxResult("no_markers", None, None)


def test_leader_out_of_view_at_start_never_moves():
    f = Follower(FollowerConfig(), INTR, LAYOUT)
    for k in range(50):
        f.observe(0.1 * k, _blind())
        assert f.step(0.1 * k, S_BAR).tolist() == [0.0, 0.0]


def test_marker_loss_holds_then_stops_within_the_smoother_limits():
    cfg = FollowerConfig(hold_time=0.5)
    f = Follower(cfg, INTR, LAYOUT)
    gap, cmd = 1.1, np.zeros(2)
    t = 0.0
    for k in range(30):  # driving after a leader 0.35 m too far that drives at 0.3 m/s, packets fresh
        t = 0.1 * k
        gap += (0.3 - cmd[0]) * 0.1  # the leader's motion less the follower's (its odometry: its command)
        f.observe(t, _seen(RelativePose(gap, 0.0, 0.0), Packet(0.3, 0.0, 2 * k)))
        cmd = f.step(t, S_BAR)
    assert cmd[0] > 0.3
    moving = cmd[0]
    held, stopping = [], []
    for k in range(30, 60):  # the markers are gone
        t = 0.1 * k
        f.observe(t, _blind())
        out = f.step(t, S_BAR)
        (held if t - 2.9 <= cfg.hold_time + 1e-9 else stopping).append(out[0])
    assert all(abs(v - moving) < 0.2 for v in held)  # still driving on the last measurement
    steps = np.abs(np.diff([held[-1], *stopping]))
    assert steps.max() <= cfg.brake_decel * cfg.period + 1e-12  # braking within the limit
    assert stopping[-1] == 0.0


def test_a_frozen_screen_is_a_lost_link():
    cfg = FollowerConfig(packet_hold_time=1.0)
    f = Follower(cfg, INTR, LAYOUT)
    pose = RelativePose(0.75, 0.0, 0.0)
    outs = []
    for k in range(60):
        t = 0.1 * k
        seq = min(k, 10)  # the leader's screen stops changing after 1 s
        f.observe(t, _seen(pose, Packet(0.2, 0.0, seq)))
        outs.append(f.step(t, S_BAR)[0])
    assert outs[15] > 0.15  # held
    assert outs[-1] == 0.0  # then stopped


def test_nan_never_reaches_the_command():
    f = Follower(FollowerConfig(), INTR, LAYOUT)
    pose = RelativePose(0.9, 0.05, 0.1)
    for k in range(20):
        pkt = Packet(math.nan if k % 3 else 0.1, math.inf if k % 5 == 0 else 0.0, k)
        f.observe(0.1 * k, _seen(pose, pkt))
        out = f.step(0.1 * k, S_BAR)
        assert np.isfinite(out).all()
