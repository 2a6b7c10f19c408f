"""A column of robots: string stability of its two designs (issue 11).

Each follower sees only the robot ahead and shows the robot behind its own velocity command
(:func:`oisac.sim.runner.simulate_column`): the *predecessor-only* design. In the
*predecessor-plus-leader* design its screen also relays, every fourth frame and at once when it
changes, the column leader's speed and acceleration state with their age
(:mod:`oisac.control.column`). Per follower, from ground truth: its peak and RMS
formation error to the robot ahead, its braking distance, its closest approach; for the column,
the string-stability ratio (peak error of follower i+1 over that of follower i; above 1, errors
grow down the column).

Run ``python -m oisac.experiments.column`` for the table (markdown).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from oisac.control.column import RELAY_EVERY, SEARCH_TIME, TIME_GAP, ColumnParams
from oisac.control.law import Gains
from oisac.control.preview import PLAN_HORIZON
from oisac.errors import InputError
from oisac.experiments.formation import braking_distance, braking_scenario
from oisac.link.layout import ScreenLayout
from oisac.sim.robot import RobotModel
from oisac.sim.runner import RunLog, simulate_column
from oisac.sim.scenario import Fault, Scenario, builtin_scenarios
from oisac.sim.world import CONTROL_DT

__all__ = ["COLUMNS", "DESIGNS", "ColumnCase", "column_braking", "column_summary", "hop_gain", "run_case"]

SETTLE_S = 2.0  # s, the start-up transient left out of the peak errors
DESIGNS = {  # both search for the robot ahead when they lose it (SEARCH_TIME)
    "predecessor": ColumnParams(search_time=SEARCH_TIME),  # each screen shows its own velocity only
    # and relays the leader's speed (5 Hz, and on change)
    "leader": ColumnParams(relay_every=RELAY_EVERY, search_time=SEARCH_TIME),
}


@dataclass(frozen=True)
class ColumnCase:
    """One column experiment.

    Attributes:
        name: Short name.
        scenario: The leader's profile (and every hop's set-point and start).
        followers: Robots behind the leader.
        blind: ``(hop index, start, duration)``: that follower's camera delivers nothing for a
            while, or None.
        braking: The scenario ends in a leader braking to a stop (braking distances reported).
    """

    name: str
    scenario: Scenario
    followers: int
    blind: tuple[int, float, float] | None = None
    braking: bool = False


def _straight() -> Scenario:
    return builtin_scenarios()["straight"].with_(duration=20.0)


def _u_shape() -> Scenario:
    return builtin_scenarios()["u_shape"]


COLUMNS: tuple[ColumnCase, ...] = (
    ColumnCase("braking from 0.3 m/s, 5 robots", braking_scenario(0.3), 4, braking=True),
    ColumnCase(
        "braking from 0.3 m/s, 5 robots, the stop planned",
        braking_scenario(0.3, plan_horizon=PLAN_HORIZON),
        4,
        braking=True,
    ),
    ColumnCase("straight, 4 robots", _straight(), 3),
    ColumnCase("U-shape, 3 robots", _u_shape(), 2),
    ColumnCase("straight, middle follower blind 1 s, 5 robots", _straight(), 4, blind=(2, 8.0, 1.0)),
)


def hop_gain(
    time_gap: float,
    link_delay: float = 0.215,
    pose_delay: float = 0.13,
    band: float = math.pi / CONTROL_DT,
    robot: RobotModel | None = None,
    k1: float = Gains().k1,
    headway: bool = True,
) -> float:
    """Largest gain from one follower's spacing error to the next's, up to ``band`` rad/s.

    The linearisation of one hop of a straight column (python-control's view of a column: one
    transfer function per hop, ``E_{i+1}(s) = H(s) E_i(s)``; above 1 an error grows as it
    travels). The follower commands ``v_i = v_{i-1}(t - T_l) + k1 e_i``: the speed ahead seen
    ``T_l = link_delay`` late, and the spacing error ``e_i = gap - d - h v_i`` with a time gap
    ``h``, the gap seen ``T_p = pose_delay`` late and its own speed from odometry (its mean over
    a control period ``T``: half a period late). The base follows its command after
    ``robot.dead_time`` (``T_d``) to first order with ``robot.follower_tau``. Then, with
    ``P = e^{-T_d s} / (tau s + 1)``,
    ``H = (s e^{-T_l s} + k1 e^{-T_p s} P) / (s + k1 e^{-T_p s} P + k1 h s P e^{-T s / 2})``.
    With no delay, lag or gap, ``H = 1``: a constant distance is at best neutrally string
    stable, and with any delay it amplifies slow errors.

    With a time gap the follower takes the speed ahead through its
    :class:`~oisac.control.column.Headway` (``headway``): the low-pass ``F = 1 / (1 + h s)``
    run on the speed's own time line and carried over ``T_l`` as if the speed held, which
    multiplies the first term's ``e^{-T_l s}`` by ``G = (1 - c) + c F`` with
    ``c = e^{-T_l / h}``. Without it (``headway`` False) the speed ahead is taken as it comes.

    Args:
        time_gap: ``h``, s (:attr:`ColumnParams.time_gap`).
        link_delay: Seconds from the robot ahead's command to its use (publication, the
            screen's 60 ms, the camera's 80 ms, the control step: about 0.2 s).
        pose_delay: Seconds from the pose's exposure to its use (80 ms and half a control step).
        band: Highest angular frequency, rad/s (default the 10 Hz control's Nyquist).
        robot: The base model (None: the realistic one).
        k1: The law's gain on ``eps_x``, 1/s.
        headway: The follower low-passes the speed ahead (the design; False: the follower
            before session 14, which took it as it came).

    Returns:
        ``max |H(j w)|`` over ``0 < w <= band``.
    """
    rob = robot or RobotModel()
    w = np.logspace(-4.0, math.log10(band), 4000)
    s = 1j * w
    plant = np.exp(-rob.dead_time * s) / (rob.follower_tau * s + 1.0)
    fed = k1 * np.exp(-pose_delay * s) * plant
    odometry = np.exp(-0.5 * CONTROL_DT * s)
    ahead = s * np.exp(-link_delay * s)
    if headway and time_gap > 0:
        c = math.exp(-link_delay / time_gap)
        ahead = ahead * ((1.0 - c) + c / (1.0 + time_gap * s))
    h = (ahead + fed) / (s + fed + k1 * time_gap * s * plant * odometry)
    return float(np.abs(h).max())


def _design(name: str) -> ColumnParams:
    if name not in DESIGNS:
        raise InputError(f"column design must be one of {', '.join(DESIGNS)}, got {name!r}")
    return DESIGNS[name]


def run_case(
    case: ColumnCase,
    seed: int = 1001,
    design: str = "predecessor",
    layout: ScreenLayout | None = None,
    time_gap: float = 0.0,
    search_time: float | None = None,
) -> list[RunLog]:
    """Run one column experiment (the oisac follower on every robot) in ``design`` (see DESIGNS).

    ``layout``: every screen's layout (None: the built-in one). ``time_gap``: every follower's
    (s, :attr:`ColumnParams.time_gap`; 0: the paper's constant distance). ``search_time``:
    every follower's (s, :attr:`ColumnParams.search_time`; None: the design's).
    """
    column = replace(_design(design), time_gap=time_gap)
    if search_time is not None:
        column = replace(column, search_time=search_time)
    faults: dict[int, tuple[Fault, ...]] | None = None
    if case.blind is not None:
        hop, start, duration = case.blind
        faults = {hop: (Fault("dropout", start, duration),)}
    return simulate_column(
        case.scenario, case.followers, seed=seed, faults_at=faults, column=column, layout=layout
    )


def column_braking(
    robots: int,
    design: str = "leader",
    seed: int = 1001,
    speed: float = 0.3,
    layout: ScreenLayout | None = None,
    plan_horizon: float = 0.0,
    time_gap: float = 0.0,
) -> dict[str, Any]:
    """A column of ``robots`` (3 to 6, the leader included) braking from ``speed`` m/s: its summary.

    The summary is :func:`column_summary`'s, with the design, robots, seed and speed, the time
    gap and the layout's id (``layout``: every screen's; None: the built-in one). With a
    ``plan_horizon`` (s) the leader's stop is planned and shown that long ahead
    (:mod:`oisac.control.preview`). ``time_gap``: every follower's, s (0: a constant distance).

    Raises:
        InputError: ``robots`` outside 3..6, an unknown design, or a time gap out of range.
    """
    if isinstance(robots, bool) or not isinstance(robots, int) or not 3 <= robots <= 6:
        raise InputError(f"a column has 3 to 6 robots, got {robots!r}")
    case = ColumnCase(
        f"braking from {speed} m/s, {robots} robots",
        braking_scenario(speed, plan_horizon=plan_horizon),
        robots - 1,
        braking=True,
    )
    out = column_summary(case, run_case(case, seed, design, layout, time_gap))
    lay = layout or ScreenLayout()
    out.update(
        design=design,
        robots=robots,
        seed=seed,
        speed_mps=speed,
        layout_id=lay.layout_id,
        plan_horizon_s=plan_horizon,
        time_gap_s=time_gap,
    )
    return out


def standing_deviation(log: RunLog) -> np.ndarray:
    """``(eps_x, eps_y)`` less the robot's standing offset: the median of each leader segment (m).

    A robot's calibration errors (mounting, focal length, principal point) hold it at an offset
    of its own, which does not travel down the column; what a manoeuvre adds to it does. Rows
    before ``SETTLE_S`` count neither for the medians nor after.
    """
    t = log.column("t")
    eps = np.stack([log.column("eps_x"), log.column("eps_y")], axis=1)
    out = np.full_like(eps, np.nan)
    start = 0.0
    segments = log.scenario.segments
    for k, seg in enumerate(segments):
        end = math.inf if k == len(segments) - 1 else start + seg.duration
        sel = (t >= max(start, SETTLE_S)) & (t < end)
        if sel.any():
            out[sel] = eps[sel] - np.median(eps[sel], axis=0)
        start = end
    return out[t >= SETTLE_S]


def manoeuvre_start(log: RunLog) -> float:
    """When the leader's first segment ends (s): the start of its first manoeuvre.

    A scenario of one segment has none (``inf``). Before it, every follower converges from its
    start pose, a transient of its own, not one that travels down the column.
    """
    segments = log.scenario.segments
    return segments[0].duration if len(segments) > 1 else math.inf


def _ratios(values: list[float]) -> list[float]:
    return [
        math.nan if math.isnan(a) or math.isnan(b) else b / a if a > 0 else math.inf
        for a, b in itertools.pairwise(values)
    ]


def _largest(values: list[float]) -> float:
    return max(values) if values and not any(math.isnan(v) for v in values) else math.nan


def column_summary(case: ColumnCase, logs: list[RunLog]) -> dict[str, Any]:
    """Per-follower errors and the string-stability ratios of one column run (ground truth).

    ``string_ratios`` divide the peak formation errors, standing offsets included;
    ``deviation_ratios`` the peaks of the errors less each robot's standing offset
    (:func:`standing_deviation`), which is what a manoeuvre adds as it travels down the column;
    ``manoeuvre_ratios`` the peaks from the leader's first manoeuvre on (:func:`manoeuvre_start`;
    or the blind follower's fault, whichever is first; NaN if neither), leaving out how each
    follower converged from its start pose.
    """
    rows = []
    for i, log in enumerate(logs):
        t, eps_x, eps_y = log.column("t"), np.abs(log.column("eps_x")), np.abs(log.column("eps_y"))
        after = t >= SETTLE_S
        ex, ey = eps_x[after], eps_y[after]
        err = np.hypot(ex, ey)
        dev = standing_deviation(log)
        start = manoeuvre_start(log) if case.blind is None else min(manoeuvre_start(log), case.blind[1])
        after_start = np.hypot(eps_x, eps_y)[t >= start]
        rows.append(
            {
                "index": i + 1,
                "eps_x_max_abs": float(ex.max()),
                "eps_y_max_abs": float(ey.max()),
                "peak_m": float(err.max()),
                "rms_m": float(np.sqrt(np.mean(err**2))),
                "peak_deviation_m": float(np.nanmax(np.hypot(dev[:, 0], dev[:, 1]))),
                "manoeuvre_peak_m": float(after_start.max()) if after_start.size else math.nan,
                "braking_m": braking_distance(log) if case.braking else math.nan,
                "min_gap_m": float(log.column("distance").min()),
            }
        )
    ratios = _ratios([r["peak_m"] for r in rows])
    deviations = _ratios([r["peak_deviation_m"] for r in rows])
    manoeuvres = _ratios([r["manoeuvre_peak_m"] for r in rows])
    return {
        "case": case.name,
        "followers": rows,
        "string_ratios": ratios,
        "string_ratio_max": max(ratios) if ratios else math.nan,
        "deviation_ratios": deviations,
        "deviation_ratio_max": max(deviations) if deviations else math.nan,
        "manoeuvre_ratios": manoeuvres,
        "manoeuvre_ratio_max": _largest(manoeuvres),
        "min_gap_m": min(r["min_gap_m"] for r in rows),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Run every column case and print the tables."""
    parser = argparse.ArgumentParser(prog="python -m oisac.experiments.column", description=__doc__)
    parser.add_argument("--seed", type=int, default=1001, help="trial seed (default 1001)")
    parser.add_argument(
        "--design", choices=sorted(DESIGNS), action="append", help="column design (default: both, in turn)"
    )
    parser.add_argument(
        "--time-gap",
        type=float,
        default=0.0,
        help=f"every follower's time gap, s (default 0, a constant distance; the columns' is {TIME_GAP:g})",
    )
    args = parser.parse_args(argv)
    for case, design in itertools.product(COLUMNS, args.design or list(DESIGNS)):
        try:
            out = column_summary(case, run_case(case, args.seed, design, time_gap=args.time_gap))
        except InputError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        worst, closest = out["string_ratio_max"], out["min_gap_m"]
        dev, man = out["deviation_ratio_max"], out["manoeuvre_ratio_max"]
        print(
            f"\n{case.name}, {design}: string ratio max {worst:.2f} (of deviations {dev:.2f}, "
            f"from the first manoeuvre {man:.2f}), closest {closest:.3f} m\n"
        )
        print(
            "| follower | peak error (m) | RMS (m) | peak deviation from its offset (m) | braking (m) "
            "| closest (m) | ratio to the one ahead | of deviations | peak from the first manoeuvre (m) "
            "| its ratio |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        for k, r in enumerate(out["followers"]):
            ratio = "-" if k == 0 else f"{out['string_ratios'][k - 1]:.2f}"
            dratio = "-" if k == 0 else f"{out['deviation_ratios'][k - 1]:.2f}"
            mratio = "-" if k == 0 else f"{out['manoeuvre_ratios'][k - 1]:.2f}"
            print(
                f"| {r['index']} | {r['peak_m']:.3f} | {r['rms_m']:.3f} | {r['peak_deviation_m']:.3f} "
                f"| {r['braking_m']:.3f} | {r['min_gap_m']:.3f} | {ratio} | {dratio} "
                f"| {r['manoeuvre_peak_m']:.3f} | {mratio} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
