"""What a receiver's step costs: the same wild frames through two receivers, one without it.

Run:  python benchmarks/bench_completion.py [--frames 200] [--seed 2] [--points 1,0 1,40 1,60 2,0]
          [--compare completion|second-read]

The frames of :func:`oisac.experiments.wild_point.run_frames` (the wild camera, the exposure
metered on the screen by that run's own receiver) are decoded again by two receivers in turn,
image by image (each keeps its own tracking state): one with the defaults and one without the
step compared. ``completion``: completing a screen from one edge, off with
``DetectorParams(max_completions=0)``. ``second-read``: a decoded blend read once more for its
other packet (:class:`~oisac.link.copies.CopyDecoder`), off with
``DetectorParams(blend_second_read=False)``. Prints, per point, the frames each decoded
and its time per image (mean, median, 90th percentile, most), ms.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from oisac.experiments.wild_point import run_frames
from oisac.link.params import DetectorParams
from oisac.link.receiver import Receiver

DEFAULT_POINTS = ("1,0", "1,40", "1,60", "2,0")
COMPARED = ("completion", "second-read")


def _without(step: str) -> Receiver:
    """A receiver with the defaults but for ``step``."""
    if step == "completion":
        return Receiver(params=DetectorParams(max_completions=0))
    return Receiver(params=DetectorParams(blend_second_read=False))


def point(
    distance: float, angle: float, frames: int, seed: int, step: str = "completion"
) -> dict[str, tuple[int, np.ndarray]]:
    """Frames decoded and seconds an image, without and with ``step``, at one point."""
    images: list[np.ndarray] = []
    entropy = [seed, round(distance * 1000), round(angle * 1000) + 100000]  # wild_point's own
    run_frames("default", distance, angle, frames, entropy, exposure="screen", on_image=images.append)
    receivers = {"without": _without(step), "with": Receiver()}
    times: dict[str, list[float]] = {k: [] for k in receivers}
    decoded = dict.fromkeys(receivers, 0)
    for image in images:
        for name, rx in receivers.items():
            t = time.perf_counter()
            result = rx.receive(image)
            times[name].append(time.perf_counter() - t)
            decoded[name] += result.packet is not None
    return {k: (decoded[k], np.array(times[k])) for k in receivers}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--points", nargs="+", default=list(DEFAULT_POINTS), metavar="D,A")
    parser.add_argument("--compare", choices=COMPARED, default="completion", help="the step timed")
    args = parser.parse_args(argv)
    if args.frames < 1:
        print("bench_completion: --frames must be at least 1", file=sys.stderr)
        return 2
    print(f"| point | without {args.compare}: decoded, mean / median / p90 / max ms | with it |")
    print("|---|---|---|")
    for text in args.points:
        try:
            d, a = (float(x) for x in text.split(","))
        except ValueError:
            print(f"bench_completion: a point is distance,angle (e.g. 1,40), got {text!r}", file=sys.stderr)
            return 2
        cells = []
        for decoded, secs in point(d, a, args.frames, args.seed, args.compare).values():
            ms = secs * 1e3
            stats = f"{np.mean(ms):.2f} / {np.median(ms):.2f} / {np.percentile(ms, 90):.2f} / {ms.max():.2f}"
            cells.append(f"{decoded}, {stats}")
        print(f"| {d:g} m, {a:g}° | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
