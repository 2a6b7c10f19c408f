"""The report's Markdown, as a Markdown parser renders it: every goal row shows its value with a unit.

The report is built by the project's own code (``goals``, ``headline``, ``braking_levels``,
``_report``, ``format_table``) from a metrics dict shaped like the one ``oisac experiments``
makes; the cheap parts of it (display delay, forgery campaign, EKF tuning, robot model) are the
real ones. It is rendered by Python-Markdown with its ``tables`` extension, the parser MkDocs uses.
"""

from __future__ import annotations

import copy
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import asdict
from typing import Any

import markdown
import pytest

from oisac.experiments import ekf_tuning as et
from oisac.experiments import formation as fm
from oisac.experiments import link_bench as lb
from oisac.experiments import report
from oisac.experiments.goals import BRAKING_FOLLOWERS, braking_levels, goals, headline
from oisac.experiments.security import forgery_campaign
from oisac.sim.robot import RobotModel

NUMBER = r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?"
# the units the goal rows measure in: lengths, angles, times, ratios, shares, rates, counts
UNITS = ("m/s", "rad/s", "ms", "m", "rad", "s", "Hz", "px", "deg", "%", "x", "×", "segments", "stops")
UNIT = "(?:" + "|".join(re.escape(u) for u in UNITS) + ")"
# "0.0091 m", "80 +- 7 ms", "4 of 4 segments", "12.9%", "3.20x"
QUANTITY = re.compile(rf"{NUMBER}(?:\s*\+-\s*{NUMBER}|\s+of\s+{NUMBER})?\s*{UNIT}(?![\w/])")
LABEL = re.compile(rf"\bqueue\s+{NUMBER}\b")  # "queue 1" names a setting, it is not a measurement


def _synthetic_metrics() -> dict[str, Any]:
    """Metrics with every key the report reads, in the types ``run_experiments`` gives them."""
    followers = fm.FOLLOWERS
    m: dict[str, Any] = {
        "machine": "Intel(R) Xeon(R) CPU @ 2.20GHz, 2 cores, Python 3.11.9, numpy 2.1.0, OpenCV 4.10.0",
        "quick": True,
        "robot_model": RobotModel.turtlebot2().summary(),
        "ekf_settings": asdict(et.tuned_ekf()),
        "ekf_best_on_test_settings": asdict(et.best_on_test_ekf()),
        "ekf_tuning": et.tuned_ekf_document(),
    }

    def steady(k: float) -> dict[str, float]:
        return {
            "eps_x_max_abs": 0.006 * k,
            "eps_y_max_abs": 0.0091 * k,
            "eps_gamma_max_abs": 0.012 * k,
            "eps_x_rms": 0.003 * k,
            "eps_y_rms": 0.004 * k,
            "eps_gamma_rms": 0.005 * k,
        }

    def segments(k: float) -> list[dict[str, float]]:
        bounds = [(0.0, 10.0), (10.0, 20.0), (20.0, 30.0)]
        return [
            {
                "segment": i,
                "start": a,
                "end": b,
                "eps_x_rms": 0.01 * k,
                "eps_y_rms": 0.02 * k,
                "eps_gamma_rms": 0.03,
            }
            for i, (a, b) in enumerate(bounds)
        ]

    scale = {"oisac": 1.0, "paper": 3.0, "ekf": 2.0}
    formation: dict[str, Any] = {}
    for name in ("circle", "circle_feasible", "straight"):
        formation[name] = {f: steady(scale[f]) for f in followers}
        formation[name]["settle_s"] = 15.0
    formation["u_shape"] = {
        f: {"segments": segments(scale[f]), "info_age_v_s": [0.31, math.inf], "info_age_omega_s": [0.28]}
        for f in followers
    }
    formation["u_shape"]["received_vs_true_max_abs"] = {"v": 0.021, "omega": 0.034}
    formation["ablation_no_smoother"] = {
        label: {
            "marker_rate": rate,
            "packet_rate": rate - 0.01,
            "stops_after_moving": stops,
            "max_blur_px": 3.5,
            **steady(2.0),
        }
        for label, rate, stops in (("with_smoother", 1.0, 0), ("without_smoother", 0.995, 4))
    }
    formation["ablation_queue50"] = {
        label: {"mean_display_delay_s": delay, "info_age_v_s": [delay + 0.2], "segments": segments(1.0)}
        for label, delay in (("queue_1", 0.081), ("queue_50", 2.795))
    }
    m["formation"] = formation
    runs = [
        {
            "v_l": v,
            "follower": f,
            "seed": seed,
            # at 0.6 m/s the oisac follower trails at its cap and never falls below its set-point
            "braking_distance_m": 0.0 if (f == "oisac" and v == 0.6) else v * (0.05 if f == "oisac" else 0.3),
            "offset_m": 0.004,
            "beyond_offset_m": v * 0.02,
        }
        for v in fm.BRAKING_LEVELS
        for f in BRAKING_FOLLOWERS
        for seed in (100, 101)
    ]
    m["braking"] = {
        "trials": 2,
        "drive_s": fm.BRAKING_DRIVE_S,
        "stop_s": fm.BRAKING_STOP_S,
        "levels": braking_levels(runs),
        "runs": runs,
    }
    m["faults"] = [
        {
            "fault": name,
            "follower": f,
            "min_distance_m": 0.35,
            "collision": False,
            "max_abs_eps_x_m": 0.04,
            "max_abs_eps_y_m": 0.02,
            "recovery_s": 1.2 if f != "paper" else math.inf,
            "max_v_f": 0.4,
            "finite_commands": True,
        }
        for name, _ in (fm.FAULT_CASES[k] for k in (1, 4, 6))
        for f in ("oisac", "ekf")
    ]
    m["forgery"] = forgery_campaign(20)
    m["display_delay"] = fm.display_delay_table(seconds=10.0)
    points = [
        lb.LinkPoint("distance", mode, d, 0.0, 30, 30, 1, 0, 1 / 30, 0.8, 1.5, 30)
        for mode in ("paper", "default")
        for d in lb.DEFAULT_DISTANCES
    ] + [
        lb.LinkPoint("angle", mode, 1.0, a, 30, 30, 0, 0, 0.0, None, None, 0)
        for mode in ("paper", "default")
        for a in lb.DEFAULT_ANGLES
    ]
    m["link"] = {"frames_per_point": 30, "points": [asdict(p) for p in points]}
    m["headline"] = headline(m)
    m["goals"] = goals(m)
    m["elapsed_s"] = 123.4
    return m


def _build(m: dict[str, Any]) -> str:
    """The report's Markdown, as ``run_experiments`` writes it from these metrics."""
    return report._report(m, lb.format_table([lb.LinkPoint(**p) for p in m["link"]["points"]]))


def _render(text: str) -> ET.Element:
    html = markdown.markdown(text, extensions=["tables", "fenced_code"], output_format="xhtml")
    return ET.fromstring(f"<div>{html}</div>")


def _text(el: ET.Element) -> str:
    return "".join(el.itertext()).strip()


def _tables(root: ET.Element) -> list[tuple[list[str], list[list[str]]]]:
    """Each rendered table as (header cells, body rows of cells)."""
    out = []
    for table in root.iter("table"):
        header = [_text(th) for th in table.iter("th")]
        body = table.find("tbody")
        rows = [] if body is None else [[_text(td) for td in tr.iter("td")] for tr in body.iter("tr")]
        out.append((header, rows))
    return out


def _source_tables(text: str) -> list[list[str]]:
    """The report's table blocks: runs of lines that start with ``|``."""
    blocks: list[list[str]] = []
    run: list[str] = []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            run.append(line)
        elif run:
            blocks.append(run)
            run = []
    return blocks


def _squeeze(s: str) -> str:
    """The text without whitespace and pipes (escaped or not): what no rendering may lose."""
    return re.sub(r"\s|\\?\|", "", s)


def check_tables(text: str) -> None:
    """No table of the report loses a cell: each rendered row holds its whole source row."""
    rendered = _tables(_render(text))
    source = _source_tables(text)
    assert len(rendered) == len(source) >= 10, "a table did not render as a table"
    for (header, rows), lines in zip(rendered, source, strict=True):
        assert len(rows) == len(lines) - 2, f"rows lost from the table under {header}"
        for row, line in zip(rows, lines[2:], strict=True):
            assert len(row) == len(header), f"{line!r}: {len(row)} cells under {len(header)} headers"
            assert all(row), f"{line!r} renders an empty cell: {row}"
            assert _squeeze("".join(row)) == _squeeze(line), f"{line!r} lost text in rendering: {row}"


def goal_rows(text: str) -> list[list[str]]:
    """The rendered goal table's body rows (goal, measured, met), found under the Goals heading."""
    root = _render(text)
    children = list(root)
    heading = next(k for k, el in enumerate(children) if el.tag == "h2" and _text(el) == "Goals")
    table = next(el for el in children[heading + 1 :] if el.tag in ("table", "h2"))
    assert table.tag == "table", "no table under the Goals heading"
    ((header, rows),) = _tables(table)
    assert header == ["goal", "measured", "met"]
    return rows


def check_measured(value: str) -> None:
    """A measured cell: numbers, each with its unit (or a setting's label), nothing unmeasured."""
    assert value, "empty measured cell"
    assert not re.search(r"\b(nan|inf|n/a|None|True|False)\b", value, re.I), f"no value: {value!r}"
    assert QUANTITY.search(value), f"no number with a unit in {value!r}"
    rest = LABEL.sub("", QUANTITY.sub("", value))
    assert not re.search(r"\d", rest), f"a number without its unit in {value!r} (left: {rest!r})"
    assert "{" not in value and "[" not in value, f"a raw Python value in {value!r}"


def check_goals(text: str, expected: list[dict[str, Any]] | None = None) -> list[list[str]]:
    """Every goal row: three cells, the measured value with its unit, a yes/no verdict."""
    rows = goal_rows(text)
    assert rows, "empty goal table"
    for goal, measured, met in rows:
        assert goal and re.search(r"[a-z]", goal), f"goal cell {goal!r}"
        check_measured(measured)
        assert met in ("yes", "no", "-"), f"verdict {met!r} for {goal!r}"
    if expected is not None:
        assert [r[0] for r in rows] == [g["goal"] for g in expected]  # the goal text whole, | and all
        assert [r[1] for r in rows] == [g["measured"] for g in expected]
        verdicts = {True: "yes", False: "no", None: "-"}  # "-": a figure reported without a target
        assert [r[2] for r in rows] == [verdicts[g["met"]] for g in expected]
    return rows


@pytest.fixture(scope="module")
def metrics() -> dict[str, Any]:
    return _synthetic_metrics()


def test_every_goal_row_renders_its_value_with_a_unit_and_a_verdict(metrics):
    text = _build(metrics)
    rows = check_goals(text, metrics["goals"])
    assert len(rows) == len(metrics["goals"]) >= 10
    assert sum(r[2] in ("yes", "no") for r in rows) >= 8  # most goals have a target
    assert any("|eps_x|" in r[0] for r in rows)  # the escaped pipes show as pipes


def test_no_table_in_the_report_loses_a_cell(metrics):
    check_tables(_build(metrics))


def test_goal_rows_with_a_missing_figure_still_render(metrics):
    m = copy.deepcopy(metrics)
    m["headline"]["braking_ratio_vs_best_ekf_min"] = None  # every level's oisac mean 0
    m["goals"] = goals(m)
    rows = goal_rows(_build(m))
    (row,) = [r for r in rows if "best EKF" in r[0]]
    assert row[1] == "n/a" and row[2] == "-"
    with pytest.raises(AssertionError, match="no value"):
        check_measured(row[1])


def _break_first_goal_escape(m: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(report, "cell", lambda x: "-" if x is None else str(x))  # no \| escape


def _drop_a_unit(m: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    m["goals"][1]["measured"] = m["goals"][1]["measured"].replace(" m (worst level)", " (worst level)")


def _raw_python_value(m: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    m["goals"][9]["measured"] = str({"stops": 0, "marker_rate": 0.995})


def _boolean_value(m: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    m["goals"][10]["measured"] = "False"


def _unitless_secondary(m: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    m["goals"][0]["measured"] += ", rate 0.995"


@pytest.mark.parametrize(
    ("breakage", "message"),
    [
        (_break_first_goal_escape, "no number with a unit in 'eps_x'"),
        (_drop_a_unit, r"no number with a unit in '0\.0250 \(worst level\)'"),
        (_raw_python_value, "no number with a unit in \"{'stops'"),
        (_boolean_value, "no value: 'False'"),
        (_unitless_secondary, "a number without its unit in .*rate 0.995"),
    ],
)
def test_the_checks_catch_a_broken_goal_row(metrics, monkeypatch, breakage, message):
    m = copy.deepcopy(metrics)
    breakage(m, monkeypatch)
    with pytest.raises(AssertionError, match=message):
        check_goals(_build(m))


def test_an_unescaped_pipe_in_any_table_is_caught(metrics, monkeypatch):
    monkeypatch.setattr(report, "cell", lambda x: "-" if x is None else str(x))
    with pytest.raises(AssertionError, match=r"circle .holdable set-point.* lost text"):
        check_tables(_build(metrics))
    monkeypatch.undo()
    m = copy.deepcopy(metrics)
    m["faults"][0]["fault"] = "dropout | 1 s"
    with pytest.raises(AssertionError, match=r"dropout .* lost text"):
        check_tables(_build(m))


def test_a_row_short_of_a_cell_is_caught(metrics):
    text = _build(metrics)
    line = next(x for x in text.splitlines() if x.startswith("| marker B occluded 2 s | oisac |"))
    short = line[: line.rindex(" | ")] + " |"  # the last cell gone
    with pytest.raises(AssertionError, match="empty cell"):
        check_tables(text.replace(line, short))
