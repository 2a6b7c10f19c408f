"""The three followers (oisac, paper, ekf): their definitions, the paper's gate, the EKF's
every-frame updates, braking trials that start in formation, and the tuned EKF file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from oisac.control.follower import Follower, FollowerConfig
from oisac.control.gate import PaperGate
from oisac.control.law import VelocityLimits
from oisac.errors import InputError
from oisac.experiments import ekf_tuning as et
from oisac.experiments import formation as fm
from oisac.experiments.goals import braking_levels, cell, headline
from oisac.experiments.report import json_ready
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Packet
from oisac.link.receiver import RxResult
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose, screen_points_camera
from oisac.sim.robot import RobotModel
from oisac.sim.runner import simulate
from oisac.sim.scenario import builtin_scenarios

INTR = CameraIntrinsics.default()
LAYOUT = ScreenLayout()


def _seen(pose: RelativePose, packet: Packet | None = None) -> RxResult:
    pts = INTR.project(screen_points_camera(pose, LAYOUT, Mount(), LAYOUT.marker_centres_px))
    return RxResult("ok" if packet else "bad_packet", pts, packet)


def test_the_paper_follower_is_defined_in_one_place():
    cfg = FollowerConfig.for_kind("paper", hold_time=0.7)
    lim = VelocityLimits()
    assert (cfg.kind, cfg.link_mode, cfg.estimator, cfg.gate) == ("paper", "paper", "paper", "paper")
    assert cfg.brake_decel == lim.dv_max and not cfg.predict and cfg.hold_time == 0.7
    with pytest.raises(InputError, match="fixes"):
        FollowerConfig.paper(brake_decel=1.0)
    ours = FollowerConfig.for_kind("oisac")
    assert (ours.link_mode, ours.estimator, ours.gate, ours.predict) == ("default", "planar", "oisac", True)
    with pytest.raises(InputError, match="follower"):
        FollowerConfig.for_kind("magic")
    with pytest.raises(InputError, match="predict"):
        FollowerConfig(link_mode="paper", predict=True)


def test_paper_gate_has_a_fixed_bound():
    lim = VelocityLimits()
    gate = PaperGate(5, (0.5, 0.2), 0.1, lim)  # bound 0.25 m/s, 0.1 rad/s per measurement
    assert gate.step((0.7, 0.0)).tolist() == [0.0, 0.0]  # first: beyond v_max
    assert gate.step((0.3, 0.0)).tolist() == [0.3, 0.0]
    for _ in range(5):  # a gap does not widen the bound
        gate.step(None)
    assert gate.step((0.0, 0.0)).tolist() == [0.3, 0.0]  # a stop beyond the bound is gated out
    assert gate.step((0.1, 0.0)).tolist() == [0.1, 0.0]  # 0.2 m/s is within it
    assert gate.rejected == 2 and gate.accepted == 2


def test_ekf_takes_in_every_frame_at_its_exposure_stamp():
    # leader 1 m ahead driving away at 0.3 m/s, follower standing: frames at 30 Hz arrive 80 ms
    # after exposure; the control step runs at 10 Hz
    cfg = FollowerConfig.for_kind("ekf")
    f = Follower(cfg, INTR, LAYOUT)
    frames = [k / 30.0 for k in range(120)]
    k = 0
    for step in range(40):
        t = 0.1 * step
        while k < len(frames) and frames[k] + 0.08 <= t + 1e-9:
            f.observe(
                frames[k], _seen(RelativePose(1.0 + 0.3 * frames[k], 0.0, 0.0)), received=frames[k] + 0.08
            )
            k += 1
        f.step(t, (0.75, 0.0, 0.0), own_velocity=(0.0, 0.0))
        if k:
            assert f.ekf_time == pytest.approx(frames[k - 1])  # every frame up to the newest
    assert f.ekf is not None
    v, omega = f.ekf.leader_velocity
    assert v == pytest.approx(0.3, abs=0.01) and abs(omega) < 0.01
    # the pose is the one at the newest exposure (not at the control step)
    assert f.ekf.pose[0] == pytest.approx(1.0 + 0.3 * f.ekf_time, abs=2e-3)


def test_a_moving_start_keeps_driving_until_the_first_frame():
    f = Follower(FollowerConfig.for_kind("oisac"), INTR, LAYOUT)
    f.start_moving((0.3, 0.0))
    assert f.step(0.0, (0.75, 0.0, 0.0)).tolist() == [0.3, 0.0]  # no frame yet: keeps going
    f2 = Follower(FollowerConfig.for_kind("oisac"), INTR, LAYOUT)
    assert f2.step(0.0, (0.75, 0.0, 0.0)).tolist() == [0.0, 0.0]  # a standing start does not move


@pytest.fixture(scope="module")
def fast_trials():
    """The 0.6 m/s braking trial for every follower on the Turtlebot2 model (seed 1001)."""
    sc = fm.braking_scenario(0.6)
    return {f: fm._run((sc, f, None, 1001)) for f in fm.FOLLOWERS}


def test_braking_trials_start_in_formation_and_brake_at_0p6(fast_trials):
    for follower, log in fast_trials.items():
        assert log.follower == follower
        first = log.rows[0]
        # at the set-point, both robots already driving at 0.6 m/s (ground truth)
        assert first["x"] == pytest.approx(0.75, abs=1e-3) and abs(first["y"]) < 1e-3
        assert first["v_l"] == pytest.approx(0.6, rel=0.03) and first["v_f"] == pytest.approx(0.6, rel=0.03)
        # before braking the follower is near its set-point: the trailing a capped follower can
        # build up is its base's speed deficit against the leader's over the drive
        t = log.column("t")
        t_brake = sum(s.duration for s in log.scenario.segments[:-1])
        trial = log.trial
        assert trial is not None
        deficit = max(0.0, 0.6 * (trial.leader_ratio[0] - trial.follower_ratio[0]))
        before = (t > t_brake - 1.0) & (t < t_brake)
        # ours also keep the gap their safety filter needs to survive a dead stop at 0.6 m/s
        # (0.40 m + 0.6 m/s x 0.27 s + 0.6^2 / 2 m = 0.74 m, as measured: a few cm behind 0.75 m)
        safety = 0.02 if follower != "paper" else 0.0
        assert np.abs(log.column("eps_x")[before]).max() < 0.03 + safety + deficit * t_brake
        # braking shows: x falls below its set-point after the leader brakes (ours less: the
        # safety filter kept the gap a dead stop needs, and the robots never come nearer than
        # its 0.40 m, less the pose error)
        least = 0.0 if follower != "paper" else 0.005
        assert fm.braking_distance(log) > least
        assert fm.braking_distance(log) - fm.braking_offset(log) > least
        if follower != "paper":
            assert log.column("distance").min() > 0.40 - 0.02
    # the EKF got every frame (30 fps), the others the ones their control steps use
    assert len(fast_trials["ekf"].frames) > 2.5 * len(fast_trials["oisac"].frames)


def test_paper_follower_runs_the_paper_link():
    sc = builtin_scenarios()["straight"].with_(duration=4.0)
    log = simulate(sc, "paper", seed=3, robot=RobotModel.ideal())
    got = ~np.isnan(log.column("v_rx"))
    assert got.mean() > 0.8
    # paper mode: 8 bits over [-v_max, v_max], so within v_max / 256 of the leader's velocity
    late = log.column("t") > 2.0
    assert np.abs(log.column("v_rx")[got & late] - 0.2).max() <= 0.6 / 255 + 1e-9


def test_tuned_ekf_file_is_read_and_was_chosen_off_the_test_set():
    doc = et.tuned_ekf_document()
    tuned = et.tuned_ekf()
    assert tuned.q_v == doc["tuned"]["q_v"] and tuned.r_xy == doc["tuned"]["r_xy"]
    tests = {"braking", "circle", "circle_feasible", "straight", "u_shape"}
    assert not set(et.TUNE_SCENARIOS) & tests
    assert not set(et.TUNE_SEEDS) & {fm.BRAKING_SEED0 + k for k in range(10)}
    scenarios = builtin_scenarios()
    assert {builtin_scenarios()[n].seed for n in tests}.isdisjoint(et.TUNE_SEEDS)
    for name in et.TUNE_SCENARIOS:  # holdable: the arc's set-point satisfies x_bar omega = v sin(gamma_bar)
        for seg in scenarios[name].segments:
            assert seg.s_bar[0] * seg.omega == pytest.approx(seg.v * math.sin(seg.s_bar[2]), abs=1e-6)
    best = min(doc["grid"], key=lambda r: r["tuning_cost"])
    assert best["q_v"] == tuned.q_v and best["r_xy"] == tuned.r_xy
    on_test = min(doc["grid"], key=lambda r: r["test_braking_mean_m"])
    assert on_test["q_v"] == et.best_on_test_ekf().q_v
    json.dumps(doc, allow_nan=False)


def test_braking_summary_headline_and_markdown():
    runs = [
        {"v_l": v, "follower": f, "seed": s, "braking_distance_m": d * v + 0.001 * s, "offset_m": 0.0}
        for v in (0.3, 0.6)
        for f, d in (
            ("oisac", 0.05),
            ("oisac_unplanned", 0.08),
            ("paper", 0.1),
            ("ekf", 0.3),
            ("ekf_best", 0.2),
        )
        for s in (0, 1)
    ]
    levels = braking_levels(runs)
    r = levels[1]
    assert r["oisac_mean_m"] == pytest.approx(0.03 + 0.0005)
    assert r["ratio_vs_tuned_ekf"] == pytest.approx(r["ekf_mean_m"] / r["oisac_mean_m"])
    assert r["oisac_std_m"] == pytest.approx(np.std([0.03, 0.031], ddof=1))
    assert r["unplanned_ratio_vs_tuned_ekf"] == pytest.approx(r["ekf_mean_m"] / r["oisac_unplanned_mean_m"])
    assert r["oisac_command_mean_m"] is None  # a follower with no runs: no figure
    one = braking_levels([run for run in runs if run["seed"] == 0])
    assert one[0]["oisac_std_m"] is None  # no spread over one sample
    m = {
        "braking": {"levels": levels},
        "formation": {
            "circle_feasible": {
                "oisac": {"eps_x_max_abs": 0.004, "eps_y_max_abs": 0.006, "eps_gamma_max_abs": 0.01}
            }
        },
        "robot_model": RobotModel.turtlebot2().summary(),
    }
    h = headline(m)
    assert set(h) == {
        "braking_max_m",
        "braking_ratio_vs_tuned_ekf_min",
        "braking_ratio_vs_best_ekf_min",
        "braking_unplanned_max_m",
        "braking_unplanned_ratio_vs_tuned_ekf_min",
        "paper_follower_braking_max_m",
        "paper_follower_ratio_vs_tuned_ekf_min",
        "braking_trial_std_m_median",
        "circle_position_max_abs_m",
        "circle_heading_max_abs_rad",
        "robot_model",
    }
    assert h["braking_max_m"] == pytest.approx(r["oisac_mean_m"]) and h["circle_position_max_abs_m"] == 0.006
    assert h["braking_unplanned_max_m"] == pytest.approx(r["oisac_unplanned_mean_m"])
    assert h["robot_model"]["latency_mean"] == RobotModel.turtlebot2().latency_mean
    assert json_ready({"a": math.nan, "b": [math.inf, np.float64(1.5)], "c": np.int64(2)}) == {
        "a": None,
        "b": [None, 1.5],
        "c": 2,
    }
    assert cell("max |eps|") == "max \\|eps\\|" and cell(True) == "yes" and cell(None) == "-"


def test_braking_sweep_labels_every_follower_and_shares_identical_ekf_runs():
    tuned = et.tuned_ekf()
    rows = fm.braking_sweep({"ekf": tuned, "ekf_best": tuned}, levels=(0.2,), trials=1)
    by = {r["follower"]: r for r in rows}
    assert set(by) == {"oisac", "oisac_unplanned", "oisac_command", "paper", "ekf", "ekf_best"}
    assert by["ekf_best"]["braking_distance_m"] == by["ekf"]["braking_distance_m"]
    assert all(r["v_l"] == 0.2 and r["seed"] == fm.BRAKING_SEED0 for r in rows)
    assert by["oisac"]["braking_distance_m"] < by["ekf"]["braking_distance_m"]
