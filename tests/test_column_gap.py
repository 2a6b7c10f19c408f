"""A column's time gap: its set-point, its feed-forward, its linear analysis and its closed loop."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from oisac.control.column import TIME_GAP, ColumnParams
from oisac.errors import InputError
from oisac.experiments.column import ColumnCase, column_summary, hop_gain, run_case
from oisac.experiments.formation import BRAKING_DRIVE_S, braking_scenario
from oisac.sim.robot import RobotModel


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, 2.5, True, "0.4"])
def test_a_time_gap_out_of_range_is_a_one_line_error_naming_it(bad):
    with pytest.raises(InputError, match=r"ColumnParams\.time_gap must lie in \[0, 2\] s"):
        ColumnParams(time_gap=bad)


def test_the_set_point_moves_back_by_the_time_gap_times_the_forward_speed():
    s_bar = np.array([0.75, 0.1, 0.2])
    np.testing.assert_allclose(ColumnParams(time_gap=0.4).spaced(s_bar, 0.3), [0.87, 0.1, 0.2], atol=1e-15)
    assert ColumnParams(time_gap=0.4).spaced(s_bar, -0.2) is s_bar  # reversing adds nothing
    assert ColumnParams().spaced(s_bar, 0.3) is s_bar  # the paper's constant distance


def test_a_constant_distance_without_delay_is_neutral_and_with_the_links_delay_amplifies():
    still = dataclasses.replace(RobotModel(), follower_tau=0.0, dead_time=0.0)
    assert hop_gain(0.0, link_delay=0.0, pose_delay=0.0, robot=still) == pytest.approx(1.0, abs=1e-12)
    # the column's delays (0.215 s link, 0.13 s pose, the Kobuki): slow errors (below 5 rad/s; a
    # braking takes 0.6 s) grow at every hop with a constant distance by 11.5%
    assert hop_gain(0.0, band=5.0) > 1.1
    # a follower that took the speed ahead as it came: with the time gap, no slow error grows
    # even with 60% more link delay, but fast ones do (7% near the control's Nyquist frequency)
    assert 1.0 - 1e-6 < hop_gain(TIME_GAP, band=5.0, headway=False) <= 1.0
    assert hop_gain(TIME_GAP, link_delay=0.35, band=5.0, headway=False) <= 1.0
    assert hop_gain(0.3, link_delay=0.35, band=5.0, headway=False) > 1.02  # a shorter gap does not do
    assert 1.07 < hop_gain(TIME_GAP, headway=False) < hop_gain(0.0)
    # with the headway filter (the design) no error grows by more than 0.2% at any frequency
    assert 1.0 < hop_gain(TIME_GAP) < 1.002
    assert hop_gain(TIME_GAP, link_delay=0.35) < 1.015


def _braking(time_gap: float) -> tuple[list[dict[str, float]], list[np.ndarray], list[np.ndarray]]:
    case = ColumnCase("braking, 3 robots", braking_scenario(0.3), 2, braking=True)
    logs = run_case(case, seed=7, design="leader", time_gap=time_gap)
    rows = column_summary(case, logs)["followers"]
    return rows, [log.column("x") for log in logs], [log.column("t") for log in logs]


def test_with_a_time_gap_every_follower_rides_further_back_and_stops_within_its_set_point():
    gap_rows, gap_x, t = _braking(TIME_GAP)
    flat_rows, flat_x, _ = _braking(0.0)
    cruise = (t[0] > BRAKING_DRIVE_S - 2.0) & (t[0] < BRAKING_DRIVE_S)
    for i in range(2):
        # ground truth: the leader 0.75 m ahead plus the gap at 0.3 m/s (the start included it)
        assert float(np.mean(gap_x[i][cruise])) == pytest.approx(0.75 + TIME_GAP * 0.3, abs=0.02)
        assert float(np.mean(flat_x[i][cruise])) == pytest.approx(0.75, abs=0.02)
        # the unannounced stop: each follower closes the gap's part and stops short of 0.75 m
        # by no more than the column's goal, and comes closer to no robot than with a constant
        # distance
        assert gap_rows[i]["braking_m"] <= 0.06
        assert gap_rows[i]["min_gap_m"] > flat_rows[i]["min_gap_m"]
    assert gap_rows[1]["braking_m"] < flat_rows[1]["braking_m"]


def test_oisac_run_column_takes_the_time_gap_and_refuses_one_out_of_range(tmp_path, capsys):
    from oisac.cli.main import main

    assert main(["run", "column3", "--out", str(tmp_path), "--time-gap", "0", "--stop", "unannounced"]) == 0
    saved = json.loads((tmp_path / "column3_unannounced_leader.json").read_text())
    assert saved["time_gap_s"] == 0.0 and saved["stop"] == "unannounced"
    capsys.readouterr()
    assert main(["run", "column3", "--out", str(tmp_path), "--time-gap", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "time_gap must lie in [0, 2] s" in err


def test_a_column_started_in_formation_shows_no_follower_slowing_down():
    # before its first control step a follower holds its start command: its screen shows it
    # neither speeding up nor slowing down, so the robot behind it does not brake at the start
    case = ColumnCase("braking, 4 robots", braking_scenario(0.3), 3, braking=True)
    logs = run_case(case, seed=1, design="predecessor")
    for log in logs:
        t, v_hat = log.column("t"), log.column("v_hat")
        start = (t > 0.15) & (t < 2.0)  # after the first packet, before any braking
        assert float(v_hat[start].min()) > 0.28, log.trial.seed
        assert float(np.abs(log.column("eps_x")[t >= 0.15][:20]).max()) < 0.03


def _lost_at_the_side(search_time: float) -> list[tuple[float, np.ndarray]]:
    """A follower sees the robot ahead standing 0.8 m ahead and 0.25 m to its left for 1 s, then
    nothing: its targets ``(t, [v, omega])`` from then on."""
    from oisac.control.follower import Follower, FollowerConfig
    from oisac.link.layout import ScreenLayout
    from oisac.link.packet import Packet
    from oisac.link.receiver import RxResult
    from oisac.sensing.camera import CameraIntrinsics
    from oisac.sensing.geometry import Mount, RelativePose, screen_points_camera

    intr, layout = CameraIntrinsics.default(), ScreenLayout()
    cfg = FollowerConfig.for_kind("oisac", column=ColumnParams(search_time=search_time), crosscheck=False)
    follower = Follower(cfg, intr, layout)
    pose = RelativePose(0.8, 0.25, 0.0)
    pts = intr.project(screen_points_camera(pose, layout, Mount(), layout.marker_centres_px))
    out = []
    for step in range(60):
        t = 0.1 * step
        if t < 1.0:
            for k in range(3):
                stamp = t - 0.1 + k / 30.0
                follower.observe(stamp, RxResult("ok", pts, Packet(0.0, 0.0, seq=3 * step + k)), received=t)
        follower.step(t, (0.75, 0.0, 0.0), own_velocity=(0.0, 0.0))
        if t >= 1.0:
            out.append((t, follower.target.copy()))
    return out


def test_a_follower_that_loses_the_robot_ahead_turns_towards_it_for_the_search_time():
    hold = 0.5  # FollowerConfig.hold_time: the pose is kept that long
    searched = 0
    for t, target in _lost_at_the_side(search_time=2.0):
        searched += target[1] != 0
        if 1.0 + hold + 0.15 < t <= 0.9 + hold + 2.0:  # lost, searching: in place, to the left
            # at the law's heading gain k3 = 0.5/s on the bearing where it was last seen
            assert target[0] == 0.0 and target[1] == pytest.approx(0.5 * math.atan2(0.25, 0.8), abs=0.01)
        elif t > 0.9 + hold + 2.0 + 0.15:  # the search is over: it stands
            assert target.tolist() == [0.0, 0.0], (t, target)
    assert searched >= 19  # 2 s of control steps, and the steps before the pose was lost
    for t, target in _lost_at_the_side(search_time=0.0):  # no search: it stands at once
        if t > 1.0 + hold + 0.15:
            assert target.tolist() == [0.0, 0.0], (t, target)
