"""A braking column of 5 robots (both spacings, designs and stops), and the U-shape's search.

Run:  python benchmarks/bench_column_braking.py [--seeds 1,2,3,4,5] [--workers 2] [--out FILE.md]
      python benchmarks/bench_column_braking.py --u-shape [--seeds ...] [--out FILE.md]

Prints (and with ``--out`` writes) the README's braking table and every trial's row: each
follower's braking distance (its shortfall below the set-point it holds, after the leader's
braking), its peak formation error, the string ratios and the closest approach, from ground
truth (``oisac.experiments.column.column_braking``). With ``--u-shape``: the U-shape column of
3 robots, relaying, both spacings with and without the search for a lost robot ahead, the
frames the second follower loses in the arc, and the ratio of the two followers' errors at the
set-point's step (the control step that first holds it: what no control can avoid). Not a
timing: the trials are seeded and give the same numbers on any machine and with any number of
workers.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from oisac.control.column import SEARCH_TIME, TIME_GAP
from oisac.control.preview import PLAN_HORIZON
from oisac.experiments.column import COLUMNS, column_braking, column_summary, run_case

STOPS = ("unannounced", "planned")
GAPS = (0.0, TIME_GAP)
DESIGNS = ("predecessor", "leader")


def _trial(args: tuple[str, float, str, int]) -> dict[str, Any]:
    stop, gap, design, seed = args
    out = column_braking(
        5, design, seed, plan_horizon=PLAN_HORIZON if stop == "planned" else 0.0, time_gap=gap
    )
    rows = out["followers"]
    return {
        "stop": stop,
        "gap": gap,
        "design": design,
        "seed": seed,
        "braking": [r["braking_m"] for r in rows],
        "peak": [r["peak_m"] for r in rows],
        "closest": min(r["min_gap_m"] for r in rows),
        "ratios": out["string_ratios"],
        "deviations": out["deviation_ratios"],
    }


def _u_trial(args: tuple[float, float, int]) -> dict[str, Any]:
    gap, search, seed = args
    case = next(c for c in COLUMNS if c.name.startswith("U-shape"))
    logs = run_case(case, seed, "leader", time_gap=gap, search_time=search)
    out = column_summary(case, logs)
    arc_start = case.scenario.segments[0].duration
    arc_end = arc_start + case.scenario.segments[1].duration
    arc = [f for f in logs[1].frames if arc_start <= f["t"] < arc_end]
    at_step = []  # each follower's error at the set-point's step: what no control can avoid
    for log in logs:
        t, y_bar = log.column("t"), log.column("y_bar")
        k = int(np.nonzero((t > arc_start - 0.5) & (y_bar > 0.1))[0][0])  # the first step after it
        at_step.append(float(np.hypot(log.column("eps_x")[k], log.column("eps_y")[k])))
    return {
        "gap": gap,
        "search": search,
        "seed": seed,
        "lost": sum(1 for f in arc if not f["found"]),
        "frames": len(arc),
        "peak": [r["peak_m"] for r in out["followers"]],
        "ratio": out["string_ratio_max"],
        "floor": at_step[1] / at_step[0],
    }


def u_table(trials: list[dict[str, Any]]) -> str:
    """The U-shape's table (markdown): per spacing and search, the ranges over the seeds."""
    out = [
        "| spacing | search (s) | frames lost by follower 2 in the arc | peak error, follower 1 (m) "
        "| peak error, follower 2 (m) | string ratio | the ratio at the step |",
        "|---|---|---|---|---|---|---|",
    ]
    for gap, search in itertools.product(GAPS, (0.0, SEARCH_TIME)):
        rs = [r for r in trials if (r["gap"], r["search"]) == (gap, search)]
        lost, p1, p2, ratio, floor = (
            [r["lost"] for r in rs],
            [r["peak"][0] for r in rs],
            [r["peak"][1] for r in rs],
            [r["ratio"] for r in rs],
            [r["floor"] for r in rs],
        )
        out.append(
            f"| {_spacing(gap)} | {search:g} | {min(lost)}-{max(lost)} of {rs[0]['frames']} "
            f"| {min(p1):.3f}-{max(p1):.3f} | {min(p2):.3f}-{max(p2):.3f} "
            f"| {min(ratio):.2f}-{max(ratio):.2f} | {min(floor):.2f}-{max(floor):.2f} |"
        )
    return "\n".join(out) + "\n"


def _spacing(gap: float) -> str:
    return "constant distance" if gap == 0 else f"time gap {gap:g} s"


def _nums(values: Any) -> str:
    return ", ".join(f"{v:.3f}" for v in values)


def tables(trials: list[dict[str, Any]]) -> str:
    """The summary table and the per-trial table (markdown)."""
    out = [
        "| stop | spacing | design | braking, followers 1-4 (mean, m) | worst trial (m) "
        "| peak error, followers 1-4 (mean, m) | string ratio max, each seed | trials string stable "
        "| deviation ratio max, each seed | closest (m) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for stop, gap, design in itertools.product(STOPS, GAPS, DESIGNS):
        rs = sorted(
            (r for r in trials if (r["stop"], r["gap"], r["design"]) == (stop, gap, design)),
            key=lambda r: r["seed"],
        )
        if not rs:
            continue
        braking, peak = np.array([r["braking"] for r in rs]), np.array([r["peak"] for r in rs])
        worst = [max(r["ratios"]) for r in rs]
        dev = [max(r["deviations"]) for r in rs]
        out.append(
            f"| {stop} | {_spacing(gap)} | {design} | {_nums(braking.mean(axis=0))} | {braking.max():.3f} "
            f"| {_nums(peak.mean(axis=0))} | {', '.join(f'{w:.2f}' for w in worst)} "
            f"| {sum(w <= 1.0 for w in worst)} of {len(rs)} | {', '.join(f'{w:.2f}' for w in dev)} "
            f"| {min(r['closest'] for r in rs):.3f} |"
        )
    out += [
        "",
        "| stop | spacing | design | seed | braking (m) | peak error (m) | ratios | closest (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(
        trials, key=lambda r: (STOPS.index(r["stop"]), r["gap"], DESIGNS.index(r["design"]), r["seed"])
    ):
        out.append(
            f"| {r['stop']} | {_spacing(r['gap'])} | {r['design']} | {r['seed']} | {_nums(r['braking'])} "
            f"| {_nums(r['peak'])} | {', '.join(f'{x:.2f}' for x in r['ratios'])} | {r['closest']:.3f} |"
        )
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3,4,5", help="comma-separated trial seeds (default 1-5)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--out", type=Path, help="also write the tables to this markdown file")
    ap.add_argument("--u-shape", action="store_true", help="the U-shape's search table instead")
    args = ap.parse_args()
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        print(f"error: --seeds must be integers separated by commas, got {args.seeds!r}", file=sys.stderr)
        return 2
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        if args.u_shape:
            text = u_table(list(pool.map(_u_trial, itertools.product(GAPS, (0.0, SEARCH_TIME), seeds))))
        else:
            text = tables(list(pool.map(_trial, itertools.product(STOPS, GAPS, DESIGNS, seeds))))
    print(text, end="")
    if args.out is not None:
        title = "The U-shape column of 3 robots" if args.u_shape else "A braking column of 5 robots"
        flag = " --u-shape" if args.u_shape else ""
        command = f"python benchmarks/bench_column_braking.py{flag} --seeds {args.seeds} --out {args.out}"
        args.out.write_text(f"# {title}\n\n`{command}`\n\n" + text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
