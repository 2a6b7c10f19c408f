"""A column's cost: CPU time of a simulated second with 1 to 4 followers, one process.

Run:  python benchmarks/bench_column.py [--seconds 20] [--design leader|predecessor ...] [--repeat 3]

Issue 11's goal: a 5-robot column (4 followers) takes at most 5x a 2-robot run (1 follower).
Two 2-robot references: the standard pair (predecessor-only: nothing to relay, so it decodes only
the frames its control steps use), and a 2-robot column of the same design. In the
predecessor-plus-leader design a follower with a robot behind it also decodes the newest frame
before each publication of its own screen (about 20 a second), what a follower node that decodes
every frame would relay; the last follower, and so a 2-robot column's, only those of its control.
CPU time of this process (OpenCV on one thread), so that other load on the machine does not count;
a loaded machine still slows a run's CPU time (shared caches), so ``--repeat N`` takes the shortest
of N runs of each row.
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2

from bench_link import machine
from oisac.experiments.column import DESIGNS
from oisac.sim.runner import simulate_column
from oisac.sim.scenario import builtin_scenarios


def _cpu(sc, followers: int, design: str, repeat: int = 1) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        simulate_column(sc, followers, seed=1001, column=DESIGNS[design])
        best = min(best, time.process_time() - t0)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--design", choices=sorted(DESIGNS), action="append")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each row, the shortest counts (default 1)")
    args = ap.parse_args()
    rep = max(1, args.repeat)
    cv2.setNumThreads(1)  # one core
    sc = builtin_scenarios()["straight"].with_(duration=args.seconds)
    print(
        f"Machine: {machine()}; OpenCV threads forced to 1; straight, {args.seconds:g} s simulated; "
        f"CPU time, shortest of {rep} run(s)"
    )
    base = _cpu(sc, 1, "predecessor", rep)
    print(f"\n2 robots (the standard pair): {base:.1f} s, {base / sc.duration:.3f} s per simulated second\n")
    print(
        "| design | robots | followers | CPU time (s) | per simulated second (s) | against the standard pair "
        "| against 2 robots of this design |"
    )
    print("|---|---|---|---|---|---|---|")
    for design in args.design or ["predecessor", "leader"]:
        # a 2-robot column of the design (its one follower is the last: its control's frames)
        own = base if design == "predecessor" else _cpu(sc, 1, design, rep)
        for followers in (1, 2, 3, 4):
            cpu = own if followers == 1 else _cpu(sc, followers, design, rep)
            per = cpu / sc.duration
            print(
                f"| {design} | {followers + 1} | {followers} | {cpu:.1f} | {per:.3f} | {cpu / base:.2f}x "
                f"| {cpu / own:.2f}x |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
