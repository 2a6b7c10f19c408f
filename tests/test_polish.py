"""Small things a new user meets: the version, and files written with ordinary modes."""

import io
import json
import os
import stat

import numpy as np
import pytest

from oisac.cli.main import main
from oisac.experiments.link_bench import _write_json_atomic
from oisac.experiments.report import _atomic_json
from oisac.files import write_text_atomic


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith("oisac ") and out != "oisac unknown"


@pytest.mark.parametrize("writer", [write_text_atomic, _atomic_json, _write_json_atomic])
def test_results_are_written_whole_with_the_umask_mode(tmp_path, writer):
    old = os.umask(0o022)
    try:
        path = tmp_path / "metrics.json"
        writer(path, {"a": 1} if writer is not write_text_atomic else '{"a": 1}')
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # not mkstemp's 0600
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]  # no temporary left


def test_a_misspelt_scenario_names_the_built_in_ones(tmp_path, capsys):
    assert main(["run", "strait", "--out", str(tmp_path)]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'strait'" in err and "straight" in err and "u_shape" in err


def test_report_plots_label_time_and_keep_close_curves_apart(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from oisac.experiments import plots
    from oisac.sim.runner import simulate
    from oisac.sim.scenario import builtin_scenarios

    figures = []
    monkeypatch.setattr(plt, "close", lambda fig: figures.append(fig))
    sc = builtin_scenarios()["straight"].with_(duration=3.0)
    logs = {"oisac": simulate(sc, "oisac"), "paper": simulate(sc, "paper")}
    plots.plot_run_pair(logs, "straight", tmp_path / "p.png", velocity=True)
    (fig,) = figures
    trajectory, *series = fig.axes
    assert series[-1].get_xlabel() == "time (s)"
    styles = {(line.get_linestyle(), line.get_linewidth()) for line in trajectory.get_lines()[:2]}
    assert len(styles) == 2  # two followers on top of each other stay visible
    x0, x1 = trajectory.get_xlim()
    xs = np.concatenate([logs["oisac"].column("follower_x"), logs["oisac"].column("leader_x")])
    assert x0 >= xs.min() - 1.0 and x1 <= xs.max() + 1.0  # fitted to where the robots went
    figures.clear()
    rows = [{"v_l": 0.6, "follower": "oisac", "braking_distance_m": 0.0004}]
    plots.plot_braking(rows, tmp_path / "b.png")
    assert any("never below" in t.get_text() for t in figures[0].axes[0].texts)  # a zero bar says why


def test_decode_of_a_screen_frame_says_so_instead_of_a_meaningless_pose(tmp_path, capsys):
    import cv2

    from oisac.cli.main import decode
    from oisac.link.packet import Packet
    from oisac.link.transmitter import FrameRenderer

    screen = FrameRenderer().render(Packet(0.2, 0.0, seq=3))
    path = tmp_path / "screen.png"
    cv2.imwrite(str(path), screen)
    out = io.StringIO()
    assert decode([path], "default", None, out) == 0
    record = json.loads(out.getvalue())
    assert record["status"] == "ok" and record["packet"]["seq"] == 3  # it still decodes
    assert record["pose"] is None and "screen frame" in record["note"]
    assert "screen frame, not a camera image" in capsys.readouterr().err


def test_demo_is_quick_writes_apart_from_the_report_and_rounds(tmp_path, capsys):
    from oisac.cli.main import demo

    assert demo(tmp_path / "demo", 5, 1, 1) == 0
    text = capsys.readouterr().out
    assert "[default] sent" in text and "-> ok" in text
    import re

    assert not re.search(r"\d\.\d{6,}", text.split("\n\n")[0])  # no unrounded floats in its lines
    data = json.loads((tmp_path / "demo" / "link_bench.json").read_text())
    assert len(data["points"]) <= 12  # a few points, not the full 66-point bench


def test_every_argument_of_every_command_has_help_text():
    import argparse

    from oisac.cli.main import _parser

    parser = _parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = [
        f"{name} {action.dest}"
        for name, command in sub.choices.items()
        for action in command._actions
        if not isinstance(action, argparse._HelpAction) and not action.help
    ]
    assert not missing


def test_the_main_jobs_progress_names_its_stages_prints_each_once_and_gives_an_eta():
    from oisac.cli.checks import StageProgress

    now = [0.0]
    sink = io.StringIO()
    progress = StageProgress({"a": 1.0, "b": 3.0}, clock=lambda: now[0], file=sink)
    for done in range(1, 5):  # stage a: 4 runs, 1 s each
        now[0] += 1.0
        progress("a", done, 4)
    assert progress.eta_s == pytest.approx(12.0)  # a is a quarter of the job and took 4 s
    now[0] += 3.0
    progress("b", 1, 2)  # half of b: 5/8 of the job in 7 s
    assert progress.eta_s == pytest.approx(7.0 * 3 / 5)
    progress("b", 2, 2)
    progress.close()
    lines = [line.strip() for line in sink.getvalue().replace("\r", "\n").splitlines() if "100%" in line]
    assert any(line.startswith("stage 1 of 2: a") for line in lines)
    assert any(line.startswith("stage 2 of 2: b") for line in lines)
    final = sink.getvalue().split("\n")
    assert sum("stage 1 of 2: a" in part and "100%" in part.split("\r")[-1] for part in final) == 1
