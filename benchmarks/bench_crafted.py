"""Decode time of crafted clutter against the median of normal frames (issue 13's goal: <= 3x).

Normal frames: the leader at random poses (0.5 to 3 m, +-60 degrees) over the camera model's
cluttered backgrounds (photographs and look-alike distractors) with randomised effects, cold
search each (the receiver's expensive path), as ``bench_fuzz.py``'s kind-0 frames.

Crafted frames (:mod:`oisac.link.crafted`), each with the real leader in view at 1.6 m and
alone: tiled columns of markers (any two make a screen), a wall of whole screens sharing their
markers, 39 nests of squares, four posters. Each is a
video of ``--frames`` images (the receiver keeps its state: rotation and look-alike memory);
the table gives the median and the worst image, the frame the leader was first decoded in,
and the worst image with a cold receiver (a new one for each image).

Times are the CPU time of the decoding thread (OpenCV runs on one thread, so all the work is
in it), not wall time: other processes on a shared machine do not count. Each image is timed
``--repeats`` times on copies of the receiver (garbage collection off during the call) and
the least time is kept; a video's timings are taken in ``--repeats`` sweeps over the whole
video, not back to back, so that a slow spell of the machine does not hold all of an image's.
Each video's ratios are against normal frames timed between its images
(``NORMAL_PER_IMAGE`` each), in the same minutes.

Run:  python benchmarks/bench_crafted.py [--normal 300] [--frames 30] [--repeats 5] [--markdown FILE]
"""

from __future__ import annotations

import argparse
import copy
import gc
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from bench_link import machine
from oisac.link import crafted
from oisac.link.auth import LinkKey
from oisac.link.packet import Packet
from oisac.link.receiver import Receiver, RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.backgrounds import BackgroundBank
from oisac.sim.camera_model import CameraEffects, CameraModel

KEY = LinkKey(bytes(range(32)))
#: Normal frames timed between two images of a crafted video.
NORMAL_PER_IMAGE = 2


def timed(rx: Receiver, img: np.ndarray, repeats: int) -> tuple[float, RxResult, Receiver]:
    """Least time of ``repeats`` decodes of ``img`` by copies of ``rx``; the state after one."""
    best, result, after = math.inf, None, rx
    for _ in range(repeats):
        trial = copy.deepcopy(rx)
        gc.collect()  # the copies' garbage must not be collected inside the timed call
        gc.disable()
        try:
            t0 = time.thread_time()
            r = trial.receive(img)
            dt = time.thread_time() - t0
        finally:
            gc.enable()
        if dt < best:
            best, result, after = dt, r, trial
    assert result is not None
    return best, result, after


def normal_frames(frames: int, seed: int, keyed: bool) -> list[np.ndarray]:
    """Camera images of the leader at random poses over cluttered backgrounds."""
    rng = np.random.default_rng(seed)
    tx = FrameRenderer(key=KEY, counter=1) if keyed else FrameRenderer()
    cam = CameraModel(rng, layout=tx.layout, backgrounds=BackgroundBank(rng))
    images = []
    for k in range(frames):
        sent = Packet(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.2, 0.2)), k % 4096)
        pose = RelativePose.from_screen_distance(
            float(rng.uniform(0.5, 3.0)), math.radians(float(rng.uniform(-60, 60)))
        )
        images.append(cam.capture(tx.render(sent), pose, CameraEffects.randomised(rng)).image)
    return images


def cold_time(image: np.ndarray, repeats: int, keyed: bool) -> float:
    """Least decode time of ``image`` by a new receiver, seconds."""
    return timed(Receiver(key=KEY) if keyed else Receiver(), image, repeats)[0]


def crafted_video(
    background: np.ndarray,
    leader: bool,
    frames: int,
    repeats: int,
    keyed: bool,
    normal: list[np.ndarray],
    offset: int,
) -> dict[str, float]:
    """Times of a video of one crafted background, with or without the leader in view.

    Between the video's images, ``NORMAL_PER_IMAGE`` normal frames (from ``offset`` on in
    ``normal``) are timed cold, so that the video's ratios are against normal frames timed
    in the same minutes: on a shared machine the speed drifts by 1.5x within minutes. The
    ``repeats`` timings of each image (video, cold, normal) are taken in as many sweeps over the
    whole video, each image's video timing on a copy of the receiver as it was before that
    image in the first sweep: the least of them is the image's time, so that a slow spell of a
    few seconds, which would hold all the timings of an image taken back to back, holds one.
    """
    tx = FrameRenderer(key=KEY, counter=1) if keyed else FrameRenderer()
    cam = CameraModel(np.random.default_rng(1), layout=tx.layout)
    pose = RelativePose.from_screen_distance(1.6, math.radians(10))
    effects = CameraEffects(noise_sigma=1.0, jpeg_quality=None)
    rx = Receiver(key=KEY) if keyed else Receiver()
    images, before, first = [], [], math.nan
    times = np.full(frames, math.inf)
    cold = np.full(frames, math.inf)
    around = np.full(frames * NORMAL_PER_IMAGE, math.inf)
    for sweep in range(repeats):
        for k in range(frames):
            if sweep == 0:
                if leader:
                    shot = cam.capture(
                        tx.render(Packet(0.2, 0.0, k % 4096)), pose, effects, background=background
                    )
                    img, truth = shot.image, shot.points
                else:
                    img, truth = background, None
                images.append(img)
                before.append(rx)
                dt, r, rx = timed(rx, img, 1)
                ok = r.packet is not None and truth is not None
                if ok and float(np.abs(r.points - truth).max()) < 1.0 and math.isnan(first):
                    first = k
            else:
                dt = timed(before[k], images[k], 1)[0]
            times[k] = min(times[k], dt)
            cold[k] = min(cold[k], cold_time(images[k], 1, keyed))
            for j in range(NORMAL_PER_IMAGE):
                n = NORMAL_PER_IMAGE * k + j
                around[n] = min(around[n], cold_time(normal[(offset + n) % len(normal)], 1, keyed))
    return {
        "median": float(np.median(times)),
        "worst": float(times.max()),
        "cold_worst": float(cold.max()),
        "first": first,
        "normal": float(np.median(around)),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--normal", type=int, default=300, help="normal frames for the median")
    ap.add_argument("--frames", type=int, default=30, help="images per crafted video")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--markdown", type=Path, help="also write the table to this file")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    scenes: dict[str, Callable[[], np.ndarray]] = {
        "tiled columns of markers": crafted.tiled_screens,
        "wall of screens sharing markers": lambda: crafted.shared_marker_wall(np.random.default_rng(5)),
        "39 nests of squares": crafted.nested_squares,
        "4 posters with random data": lambda: crafted.posters(np.random.default_rng(2)),
    }
    lines = [
        f"Machine: {machine()} (set to 1 for this run)",
        f"Normal frames: {args.normal}; crafted videos: {args.frames} images; each image the least of "
        f"{args.repeats} timings (a video's in {args.repeats} sweeps over it); CPU ms of the decoding "
        "thread.",
        "",
        "| receiver | frame | with the leader | median | worst | normal median, interleaved "
        "| worst / normal median (goal <= 3) | cold worst / normal median | leader decoded from image |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for keyed in (False, True):
        name = "keyed" if keyed else "no key"
        normal = normal_frames(args.normal, args.seed, keyed)
        med = float(np.median([cold_time(img, args.repeats, keyed) for img in normal]))
        lines.append(f"| {name} | normal (median of {args.normal}) | yes | {med * 1e3:.2f} | | 1.0 | | | |")
        offset = 0
        for scene, make in scenes.items():
            for leader in (True, False):
                res = crafted_video(make(), leader, args.frames, args.repeats, keyed, normal, offset)
                offset += NORMAL_PER_IMAGE * args.frames
                first = "-" if math.isnan(res["first"]) else f"{int(res['first'])}"
                near = res["normal"]
                lines.append(
                    f"| {name} | {scene} | {'yes' if leader else 'no'} | {res['median'] * 1e3:.2f} "
                    f"| {res['worst'] * 1e3:.2f} | {near * 1e3:.2f} | {res['worst'] / near:.1f} "
                    f"| {res['cold_worst'] / near:.1f} | {first if leader else 'n/a'} |"
                )
            print("\n".join(lines[-2:]), flush=True)
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
