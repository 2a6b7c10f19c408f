"""Closed-loop simulation speed: simulated seconds per wall-clock and per CPU second, one process.

Run:  python benchmarks/bench_sim.py [--seconds 30]
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2

from bench_link import machine
from oisac.sim.runner import simulate
from oisac.sim.scenario import builtin_scenarios


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    cv2.setNumThreads(1)  # one core
    print(f"Machine: {machine()}; OpenCV threads forced to 1")
    cols = ("scenario", "follower", "frames decoded", "wall (s)", "CPU (s)", "x real time (wall)", "(CPU)")
    print("| " + " | ".join(cols) + " |")
    print("|---|---|---|---|---|---|---|")
    for name in ("circle", "u_shape"):
        sc = builtin_scenarios()[name].with_(duration=args.seconds)
        for follower in ("oisac", "ekf"):
            for all_frames in (False, True):
                t0, c0 = time.perf_counter(), time.process_time()
                log = simulate(sc, follower, all_frames=all_frames)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                what = "all 30 fps" if all_frames else "used (10 fps)"
                print(
                    f"| {name} | {follower} | {what}: {len(log.frames)} | {wall:.1f} | {cpu:.1f} "
                    f"| {sc.duration / wall:.1f}x | {sc.duration / cpu:.1f}x |"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
