"""Closed-loop simulation speed: simulated seconds per wall-clock second, one process.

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
    print("| scenario | follower | frames decoded | wall time (s) | faster than real time |")
    print("|---|---|---|---|---|")
    for name in ("circle", "u_shape"):
        sc = builtin_scenarios()[name].with_(duration=args.seconds)
        for follower in ("oisac", "ekf"):
            for all_frames in (False, True):
                t0 = time.perf_counter()
                log = simulate(sc, follower, all_frames=all_frames)
                wall = time.perf_counter() - t0
                what = "all 30 fps" if all_frames else "used (10 fps)"
                speed = sc.duration / wall
                print(f"| {name} | {follower} | {what}: {len(log.frames)} | {wall:.1f} | {speed:.1f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
