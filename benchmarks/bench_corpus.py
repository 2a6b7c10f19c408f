"""The fuzz corpus against normal frames: each kept frame's decode time over the normal median.

The frames in ``tests/corpus/`` are the fuzz campaigns' slowest (``bench_fuzz.py
--save-corpus``); ``--frames`` adds others (PNG). Each is decoded cold by a copy of one
long-lived receiver, as in the campaign, interleaved with normal frames (the leader at random
poses over clutter, ``bench_crafted.normal_frames``), after a sweep of 64 MB of memory each time
(the campaign's rendering flushes the caches between decodes). CPU time of the decoding thread,
OpenCV on one thread, each frame the least over ``--rounds``.

Run:  python benchmarks/bench_corpus.py [--normal 150] [--rounds 5] [--frames a.png b.png ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from bench_crafted import normal_frames, timed
from bench_link import machine
from oisac.link.receiver import Receiver

CORPUS = Path(__file__).resolve().parent.parent / "tests" / "corpus"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--normal", type=int, default=150, help="normal frames for the median")
    ap.add_argument("--rounds", type=int, default=5, help="timings of each frame (the least is kept)")
    ap.add_argument("--frames", type=Path, nargs="*", default=[], help="more frames to time (PNG)")
    args = ap.parse_args()
    paths = sorted(CORPUS.glob("*.png")) + list(args.frames)
    kept = [(p.name, cv2.imread(str(p), cv2.IMREAD_COLOR)) for p in paths]
    if args.normal < len(kept) or args.rounds < 1 or any(img is None for _, img in kept):
        print(
            "bench_corpus: --normal must be at least the frames timed, --rounds at least 1, and "
            "every frame a readable image",
            file=sys.stderr,
        )
        return 2
    cv2.setNumThreads(1)
    normal = normal_frames(args.normal, 3, False)
    rx = Receiver()
    rx.receive(normal[0])  # a receiver with its work images made, as the campaign's
    rx.reset()  # and each frame a cold search
    sweep = np.zeros(64 << 20, np.uint8)

    def decode(img: np.ndarray) -> float:
        sweep[::64] += 1
        return timed(rx, img, 1)[0]

    every = args.normal // len(kept) if kept else args.normal + 1
    t_normal = np.full((args.rounds, args.normal), np.inf)
    t_kept = np.full((args.rounds, len(kept)), np.inf)
    for r in range(args.rounds):
        for i, img in enumerate(normal):
            t_normal[r, i] = decode(img)
            if i % every == 0 and i // every < len(kept):
                t_kept[r, i // every] = decode(kept[i // every][1])
    med = float(np.median(t_normal.min(axis=0))) * 1e3
    print(f"Machine: {machine()}; normal median {med:.2f} ms ({args.normal} frames, least of {args.rounds})")
    print("\n| frame | ms | over the normal median |\n|---|---|---|")
    for (name, _), t in sorted(zip(kept, t_kept.min(axis=0) * 1e3, strict=True), key=lambda x: -x[1]):
        print(f"| {name} | {t:.2f} | {t / med:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
