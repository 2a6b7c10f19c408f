"""Closed-loop simulation through rendered images: short runs against ground truth."""

import json
import math

import numpy as np
import pytest

from oisac.cli.main import main
from oisac.control.follower import _extrapolate
from oisac.errors import ConfigError, InputError
from oisac.experiments.ekf_tuning import tuned_ekf
from oisac.experiments.formation import (
    braking_distance,
    braking_scenario,
    display_delay_table,
    information_age,
)
from oisac.sensing.geometry import Mount
from oisac.sim.eye import camera_view as _camera_view
from oisac.sim.robot import RobotModel
from oisac.sim.runner import simulate
from oisac.sim.scenario import Segment, builtin_scenarios, load_scenario, parse_scenario


@pytest.fixture(scope="module")
def straight():
    return builtin_scenarios()["straight"].with_(duration=20.0)


@pytest.mark.parametrize("follower", ["oisac", "ekf"])
def test_short_closed_loop_run_converges(straight, follower):
    # the loop's logic: without calibration errors (which the follower cannot see, so they
    # bias the formation by up to a few cm) it converges to the set-point
    log = simulate(straight, follower, robot=RobotModel.ideal())
    last = log.rows[-1]
    # ground-truth formation error after 20 s from s0 = [1.0, 0.1, 0] to s_bar = [0.75, 0, 0]
    assert abs(last["eps_x"]) < 0.01
    assert abs(last["eps_y"]) < 0.02
    assert abs(last["eps_gamma"]) < 0.03
    assert np.mean([f["found"] for f in log.frames]) > 0.98
    if follower == "oisac":
        got = ~np.isnan(log.column("v_rx"))
        assert got.mean() > 0.95
        # the received velocity is the leader's, within quantisation plus the pipeline's delay
        late = log.column("t") > 5
        assert np.abs(log.column("v_rx")[got & late] - 0.2).max() < 0.6 / 1023 + 1e-9


def test_runs_are_deterministic_for_a_seed(straight):
    a = simulate(straight.with_(duration=3.0), "oisac", seed=5)
    b = simulate(straight.with_(duration=3.0), "oisac", seed=5)
    assert a.rows == b.rows


def test_oisac_brakes_shorter_than_ekf_and_within_four_cm():
    base = builtin_scenarios()["braking"]
    first = base.segments[0]
    sc = base.with_(segments=(Segment(first.duration, 0.3, 0.0, first.s_bar), *base.segments[1:]))
    d_oisac = braking_distance(simulate(sc, "oisac"))
    d_ekf = braking_distance(simulate(sc, "ekf"))  # the EKF at the control rate, untuned
    assert d_oisac < 0.04
    assert d_ekf > 2 * d_oisac
    # the fair EKF (tuned, every frame) in a trial that starts in formation
    trial = braking_scenario(0.3)
    fair = braking_distance(simulate(trial, "ekf", ekf_settings=tuned_ekf(), all_frames=True, seed=1000))
    assert fair > 2 * braking_distance(simulate(trial, "oisac", seed=1000))


def test_information_age_of_the_u_shape_changes():
    sc = builtin_scenarios()["u_shape"].with_(duration=14.0)
    log = simulate(sc, "oisac")
    ages = information_age(log, "v_hat")
    assert len(ages) == 1 and 0.0 < ages[0] <= 0.2


def test_camera_view_yaw():
    mount = Mount()
    s = np.array([1.0, 0.2, 0.1])
    p = _camera_view(s, 0.0, mount)
    assert (p.x, p.y, p.gamma) == pytest.approx((1.0, 0.2, 0.1))
    # turning the camera left by the leader's bearing centres it in the image
    bearing = math.atan2(0.2, 1.0 - mount.d_f)
    q = _camera_view(s, bearing, mount)
    assert q.y == pytest.approx(0.0, abs=1e-12)
    assert q.gamma == pytest.approx(0.1 - bearing)


def test_extrapolation_stops_at_zero_when_braking():
    step = np.array([0.1, 0.05])
    assert _extrapolate(np.array([0.3, 0.0]), (-1, 1), step).tolist() == pytest.approx([0.2, 0.05])
    assert _extrapolate(np.array([0.05, -0.02]), (-1, 1), step).tolist() == [0.0, 0.0]


def test_display_delay_table_rows():
    rows = display_delay_table((1, 10), seconds=30)
    assert [r["queue_size"] for r in rows] == [1, 10]
    assert 0.06 <= rows[0]["mean_delay_s"] <= 0.12 and rows[1]["mean_delay_s"] > 0.5


def test_unknown_follower():
    with pytest.raises(InputError, match="follower"):
        simulate(builtin_scenarios()["straight"], "magic")


BASE = """
name = "t"
duration = 5.0
s0 = [1.0, 0.0, 0.0]
[[segment]]
duration = 5.0
v = 0.2
omega = 0.0
s_bar = [0.75, 0.0, 0.0]
"""


@pytest.mark.parametrize(
    "patch, match",
    [
        ("duration = 5.0\ns0", "duration"),
        ("v = 0.2", "segment\\[0\\].v"),
        ("omega = 0.0", "segment\\[0\\].omega"),
        ("s0 = [1.0, 0.0, 0.0]", "s0"),
        ('name = "t"', "name"),
    ],
)
def test_bad_scenarios_name_the_field(patch, match):
    bad = {
        "duration = 5.0\ns0": "duration = -1.0\ns0",
        "v = 0.2": "v = 0.9",
        "omega = 0.0": 'omega = "fast"',
        "s0 = [1.0, 0.0, 0.0]": "s0 = [1.0, 0.0]",
        'name = "t"': "name = 3",
    }[patch]
    with pytest.raises(ConfigError, match=match):
        import tomllib

        parse_scenario(tomllib.loads(BASE.replace(patch, bad, 1)), "x.toml")


def test_scenario_files_errors(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(BASE + "\n[display]\nqueue_size = 0\n")
    with pytest.raises(ConfigError, match=r"display.queue_size = 0 is outside the allowed range \[1, 1000\]"):
        load_scenario(p)
    p.write_text("speed = 3\n" + BASE)
    with pytest.raises(ConfigError, match="unknown field speed"):
        load_scenario(p)
    p.write_text("not = [toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(p)
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    p.write_text(BASE)
    assert load_scenario(p).segments[0].v == 0.2


def test_cli_run_writes_log(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(BASE.replace("duration = 5.0\ns0", "duration = 2.0\ns0"))
    assert main(["run", str(p), "--follower", "oisac", "--out", str(tmp_path)]) == 0
    rows = (tmp_path / "t_oisac.csv").read_text().splitlines()
    assert rows[0].startswith("t,leader_x") and len(rows) == 1 + 21
    info = json.loads((tmp_path / "t_oisac.json").read_text())
    assert info["follower"] == "oisac" and info["frames"] > 0
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "cannot read scenario" in capsys.readouterr().err


def test_cli_run_video_has_a_frame_per_camera_frame(tmp_path):
    import cv2

    p = tmp_path / "s.toml"
    p.write_text(BASE.replace("duration = 5.0\ns0", "duration = 1.0\ns0"))
    video = tmp_path / "cam.mp4"
    assert main(["run", str(p), "--out", str(tmp_path), "--video", str(video)]) == 0
    cap = cv2.VideoCapture(str(video))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, first = cap.read()
    cap.release()
    assert frames == 31 and ok and first.shape == (480, 640, 3)  # 30 fps for 1 s, both ends


def test_fault_dropout_stops_the_follower_and_it_recovers():
    from oisac.experiments.formation import fault_row
    from oisac.sim.scenario import Fault

    base = builtin_scenarios()["faults"].with_(duration=16.0)
    fault = Fault("dropout", 8.0, 1.5)
    log = simulate(base.with_(faults=(fault,)), "oisac")
    t, v = log.column("t"), log.column("v_f")
    blind = (t > fault.start + 0.5 + 0.4) & (t < fault.start + fault.duration)
    assert np.all(v[blind] == 0.0)  # held 0.5 s, then braked to a stop while blind
    row = fault_row("dropout", fault, log)
    assert not row["collision"] and row["finite_commands"]
    assert 0.0 <= row["recovery_s"] < 6.0


def test_fault_tables_in_scenario_files(tmp_path):
    import tomllib

    text = BASE + '\n[[fault]]\nkind = "glare"\nstart = 1.0\nduration = 2.0\nlevel = 0.4\n'
    sc = parse_scenario(tomllib.loads(text), "x.toml")
    assert sc.faults[0].kind == "glare" and sc.faults[0].active(2.0) and not sc.faults[0].active(3.5)
    with pytest.raises(ConfigError, match=r"fault\[0\].kind must be one of"):
        parse_scenario(tomllib.loads(BASE + '\n[[fault]]\nkind = "meteor"\nstart = 1.0\n'), "x.toml")
    with pytest.raises(ConfigError, match=r"fault\[0\].level = 2"):
        parse_scenario(
            tomllib.loads(BASE + '\n[[fault]]\nkind = "glare"\nstart = 1.0\nlevel = 2\n'), "x.toml"
        )


def test_scenario_start_field():
    import tomllib

    sc = parse_scenario(tomllib.loads('start = "formation"\n' + BASE), "x.toml")
    assert sc.start == "formation" and parse_scenario(tomllib.loads(BASE), "x.toml").start == "rest"
    with pytest.raises(ConfigError, match="start must be one of"):
        parse_scenario(tomllib.loads('start = "flying"\n' + BASE), "x.toml")
    # a formation start: both robots driving at the first segment's speed from t = 0 (ground truth)
    log = simulate(sc.with_(s0=(0.75, 0.0, 0.0), duration=1.0), "oisac", robot=RobotModel.ideal())
    assert log.rows[0]["v_l"] == pytest.approx(0.2) and log.rows[0]["v_f"] == pytest.approx(0.2, rel=0.03)
    assert np.abs(log.column("eps_x")).max() < 0.01
