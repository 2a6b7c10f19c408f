"""Closed-loop simulation speed: simulated seconds per wall-clock and per CPU second, one process.

Run:  python benchmarks/bench_sim.py [--seconds 30] [--rounds 3] [--frames used|all|both]

With several rounds every row reports the median (this machine's speed drifts within minutes,
so the rounds go through all rows in turn rather than repeating one row).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import cv2

from bench_link import machine
from oisac.sim.runner import simulate
from oisac.sim.scenario import builtin_scenarios

SCENARIOS = ("circle", "u_shape")
FOLLOWERS = ("oisac", "ekf")
FRAMES = {"used": (False,), "all": (True,), "both": (False, True)}


def _run(name: str, follower: str, all_frames: bool, seconds: float) -> tuple[float, float, int]:
    """Wall and CPU seconds of one run, and the frames it decoded."""
    sc = builtin_scenarios()[name].with_(duration=seconds)
    t0, c0 = time.perf_counter(), time.process_time()
    log = simulate(sc, follower, all_frames=all_frames)
    return time.perf_counter() - t0, time.process_time() - c0, len(log.frames)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rounds", type=int, default=1, help="runs of every row (medians reported)")
    ap.add_argument("--frames", choices=sorted(FRAMES), default="both", help="frames decoded")
    args = ap.parse_args()
    cv2.setNumThreads(1)  # one core
    rows = [(n, f, a) for n in SCENARIOS for f in FOLLOWERS for a in FRAMES[args.frames]]
    runs: dict[tuple[str, str, bool], list[tuple[float, float, int]]] = {row: [] for row in rows}
    for _ in range(max(1, args.rounds)):
        for row in rows:
            runs[row].append(_run(*row, args.seconds))
    print(f"Machine: {machine()}; OpenCV threads forced to 1; medians of {max(1, args.rounds)} round(s)")
    cols = ("scenario", "follower", "frames decoded", "wall (s)", "CPU (s)", "x real time (wall)", "(CPU)")
    print("| " + " | ".join(cols) + " |")
    print("|---|---|---|---|---|---|---|")
    for (name, follower, all_frames), done in runs.items():
        wall = statistics.median(r[0] for r in done)
        cpu = statistics.median(r[1] for r in done)
        what = "all 30 fps" if all_frames else "used (10 fps)"
        print(
            f"| {name} | {follower} | {what}: {done[0][2]} | {wall:.1f} | {cpu:.1f} "
            f"| {args.seconds / wall:.1f}x | {args.seconds / cpu:.1f}x |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
