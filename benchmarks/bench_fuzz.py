"""Seeded fuzz campaign against the receiver: per-frame time and memory stay bounded.

Frames: cluttered backgrounds with look-alikes, the screen at random poses or absent, random
mutations (flipped data cells, patches, noise bursts, random arrays of any shape and dtype).
Reports median / p99 / p99.9 receiver time on the cluttered camera frames, the peak RSS at the
start and at the end, and any wrong packet or unexpected exception; the slowest frames and any
failure are written to ``tests/corpus/`` as regression cases (PNG), replayed by
``tests/test_corpus.py``.

Times are the CPU time of the decoding thread (OpenCV on one thread), each frame the least of
``--repeats`` decodes by copies of the receiver, as in ``bench_crafted.py``: on a shared machine,
wall times mostly measure the other processes. Back-to-back repeats share a slow spell of the
machine (a virtual machine's neighbours take its core for tens of milliseconds), which then sets
the tail: the same frame measured 20% apart in two runs. ``--passes`` makes the same frames again
(the campaign is seeded, and the receiver's state depends on no time) and keeps each frame's
least time over all passes, so that the slowest frames are those that cost most.

Run:  python benchmarks/bench_fuzz.py [--frames 20000] [--seed 1] [--repeats 3] [--passes 1]
      [--save-corpus] [--keyed]
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from bench_crafted import timed
from bench_link import machine
from oisac.errors import InputError
from oisac.link.auth import LinkKey
from oisac.link.packet import Packet
from oisac.link.receiver import MAX_KEYED_SCREENS, Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.backgrounds import BackgroundBank
from oisac.sim.camera_model import CameraEffects, CameraModel

CORPUS = Path(__file__).resolve().parent.parent / "tests" / "corpus"


def _rss_mb() -> float:
    """Resident memory now (not the peak), MB."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize() / 2**20


@dataclass
class Campaign:
    """One pass over the campaign's frames."""

    times: np.ndarray  # (frames,) seconds, NaN where not timed
    kinds: np.ndarray  # (frames,) frame kind, -1 where not timed
    wrong: int = 0
    crashes: int = 0
    worst: list[tuple[float, np.ndarray]] = field(default_factory=list)
    rss: list[tuple[int, float]] = field(default_factory=list)  # (frames done, MB)
    traced: list[float] = field(default_factory=list)  # MB held by Python and numpy objects


def campaign(args: argparse.Namespace) -> Campaign:
    """Make the frames of ``args.seed`` and time the receiver on each (cold search every time)."""
    rng = np.random.default_rng(args.seed)
    tx = FrameRenderer()
    bank = BackgroundBank(rng)
    cam = CameraModel(rng, layout=tx.layout, backgrounds=bank)
    rx = Receiver(key=LinkKey(bytes(range(32)))) if args.keyed else Receiver()
    # preallocated, so that the campaign's own bookkeeping does not grow the resident memory
    out = Campaign(np.full(args.frames, np.nan), np.full(args.frames, -1, dtype=np.int8))
    for k in range(args.frames):
        if k % max(args.frames // 10, 1) == 0 and k:
            out.rss.append((k, _rss_mb()))
            if args.trace_memory:
                out.traced.append(tracemalloc.get_traced_memory()[0] / 2**20)
        kind = k % 5
        sent = Packet(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.2, 0.2)), int(rng.integers(4096)))
        if kind == 4:  # raw random arrays of any shape and dtype
            shape = tuple(int(v) for v in rng.integers(1, 700, int(rng.integers(1, 3))))
            if rng.random() < 0.5:
                shape += (int(rng.integers(1, 6)),)
            dtype = rng.choice([np.uint8, np.uint16, np.float32, np.int32, np.bool_])
            img = (rng.random(shape) * (1 if dtype in (np.float32, np.bool_) else 255)).astype(dtype)
            try:
                rx.receive(img)
            except InputError:
                pass
            except Exception:
                out.crashes += 1
            continue
        img = _camera_frame(rng, tx, cam, sent, kind)
        rx.reset()  # cold search every time: the expensive path
        try:
            dt, r, rx = timed(rx, img, args.repeats)
        except Exception:
            out.crashes += 1
            out.worst.append((math.inf, img))
            continue
        out.times[k], out.kinds[k] = dt, kind
        if r.packet is not None and (
            args.keyed or abs(r.packet.v - sent.v) > 0.6 / 1023 + 1e-9 or r.packet.seq != sent.seq
        ):
            out.wrong += 1
            out.worst.append((math.inf, img))
        out.worst.append((dt, img))
        out.worst.sort(key=lambda w: -w[0])
        del out.worst[5:]
    out.rss.append((args.frames, _rss_mb()))
    if args.trace_memory:
        out.traced.append(tracemalloc.get_traced_memory()[0] / 2**20)
    return out


def _camera_frame(
    rng: np.random.Generator, tx: FrameRenderer, cam: CameraModel, sent: Packet, kind: int
) -> np.ndarray:
    """A camera frame of kind 0 to 3: plain, flipped cells, patches and bursts, no screen."""
    screen = tx.render(sent)
    if kind == 1:  # flipped cells
        x0, y0, x1, y1 = (round(v) for v in tx.layout.data_rect_px)
        for _ in range(int(rng.integers(1, 30))):
            cx, cy = int(rng.integers(x0, x1 - 40)), int(rng.integers(y0, y1 - 40))
            screen[cy : cy + 80, cx : cx + 80] = 255 - screen[cy : cy + 80, cx : cx + 80]
    d = float(rng.uniform(0.5, 3.0))
    pose = RelativePose.from_screen_distance(d, math.radians(float(rng.uniform(-60, 60))))
    if kind == 3:  # no screen in view at all: clutter only
        pose = RelativePose(1.0, 5.0, 0.0)
    img = cam.capture(screen, pose, CameraEffects.randomised(rng)).image
    if kind == 2:  # patches and noise bursts
        for _ in range(int(rng.integers(1, 6))):
            s = int(rng.integers(5, 120))
            x, y = int(rng.integers(0, 640 - s)), int(rng.integers(0, 480 - s))
            img[y : y + s, x : x + s] = rng.integers(0, 256, (s, s, 3), dtype=np.uint8)
    return img


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3, help="timings of each frame (the least is kept)")
    ap.add_argument(
        "--passes",
        type=int,
        default=1,
        help="passes over the same frames (each frame's least time over all of them is kept)",
    )
    ap.add_argument("--save-corpus", action="store_true")
    ap.add_argument("--times", type=Path, help="also save each frame's time and kind (.npz) to compare runs")
    ap.add_argument(
        "--trace-memory",
        action="store_true",
        help="also trace Python and numpy allocations (slower: read memory, not times, from such a run)",
    )
    ap.add_argument(
        "--keyed",
        action="store_true",
        help=f"a receiver with a key: it tries up to {MAX_KEYED_SCREENS} screens, accepts none",
    )
    args = ap.parse_args()
    if args.frames < 1 or args.repeats < 1 or args.passes < 1:
        print("bench_fuzz: --frames, --repeats and --passes must be at least 1", file=sys.stderr)
        return 2
    cv2.setNumThreads(1)
    if args.trace_memory:
        tracemalloc.start()
    first = campaign(args)
    times = first.times
    for _ in range(args.passes - 1):
        again = campaign(args)
        times = np.fmin(times, again.times)
        first.wrong, first.crashes = max(first.wrong, again.wrong), max(first.crashes, again.crashes)
    kinds = first.kinds
    t = times[~np.isnan(times)] * 1e3
    clutter = times[np.isin(kinds, (0, 2, 3)) & ~np.isnan(times)] * 1e3
    print(f"Machine: {machine()}")
    keyed = ", keyed receiver" if args.keyed else ""
    passes = f", least of {args.passes} passes" if args.passes > 1 else ""
    timed_on = f"receiver timed on {t.size} camera frames, cold search each{keyed}{passes}"
    print(f"frames: {args.frames} ({timed_on})")
    med, p99, p999 = np.median(clutter), np.percentile(clutter, 99), np.percentile(clutter, 99.9)
    print(
        f"cluttered frames: median {med:.2f} ms, p99 {p99:.2f} ms, p99.9 {p999:.2f} ms"
        f" ({p999 / med:.1f}x median); slowest camera frame {t.max():.2f} ms ({t.max() / med:.2f}x)"
    )
    print("resident memory (frames: MB): " + ", ".join(f"{n}: {mb:.0f}" for n, mb in first.rss))
    half = [mb for n, mb in first.rss if n >= args.frames // 2]
    print(f"growth over the second half: {half[-1] - half[0]:+.1f} MB")
    if first.traced:
        print("traced Python/numpy memory (MB): " + ", ".join(f"{mb:.1f}" for mb in first.traced))
    print(f"wrong packets accepted: {first.wrong}; unexpected exceptions: {first.crashes}")
    if args.times:
        np.savez(args.times, times=times, kinds=kinds)
    if args.save_corpus:
        CORPUS.mkdir(exist_ok=True)
        for i, (_, img) in enumerate(first.worst):
            cv2.imwrite(str(CORPUS / f"fuzz_{'keyed_' if args.keyed else ''}{args.seed}_{i}.png"), img)
        print(f"wrote {len(first.worst)} frames to {CORPUS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
