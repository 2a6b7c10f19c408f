"""A column's cost: wall time of a simulated second with 1 to 4 followers, one process.

Run:  python benchmarks/bench_column.py [--seconds 20]

Issue 11's goal: a 5-robot column (4 followers) takes at most 5x a 2-robot run (1 follower).
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2

from bench_link import machine
from oisac.sim.runner import simulate_column
from oisac.sim.scenario import builtin_scenarios


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    cv2.setNumThreads(1)  # one core
    sc = builtin_scenarios()["straight"].with_(duration=args.seconds)
    print(f"Machine: {machine()}; OpenCV threads forced to 1; straight, {args.seconds:g} s simulated")
    print("| robots | followers | wall time (s) | per simulated second (s) | against 2 robots |")
    print("|---|---|---|---|---|")
    base = None
    for followers in (1, 2, 3, 4):
        t0 = time.perf_counter()
        simulate_column(sc, followers, seed=1001)
        wall = time.perf_counter() - t0
        base = base or wall
        per = wall / sc.duration
        print(f"| {followers + 1} | {followers} | {wall:.1f} | {per:.3f} | {wall / base:.2f}x |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
