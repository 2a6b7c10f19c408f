"""Receiver, renderer and camera-model timings, side by side with OpenCV's detectors.

Run:  python benchmarks/bench_link.py [--frames 300] [--markdown benchmarks/RESULTS.md]

Every reference gets equivalent frames: the same panel, pose, background, blur, noise and
JPEG, with the oisac frame replaced by an ArUco marker (DICT_4X4_50) or a QR code carrying the
same packet, drawn at the panel's height on a white quiet zone. Medians over all frames.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from oisac.experiments.report_io import machine_line
from oisac.link.packet import Packet
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import RelativePose
from oisac.sim.backgrounds import BackgroundBank
from oisac.sim.camera_model import CameraEffects, CameraModel

CAMERAS = {
    "640x480": CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0),
    "1280x720": CameraIntrinsics(1280, 720, 1000.0, 1000.0, 640.0, 360.0),
}


def _centred(symbol: np.ndarray, height: int = 1080, width: int = 1920) -> np.ndarray:
    screen = np.full((height, width), 255, np.uint8)
    side = height - 60
    sym = cv2.resize(symbol, (side, side), interpolation=cv2.INTER_NEAREST)
    y0, x0 = (height - side) // 2, (width - side) // 2
    screen[y0 : y0 + side, x0 : x0 + side] = sym
    return screen


def reference_screens() -> dict[str, np.ndarray]:
    """ArUco and QR screens at the oisac panel's resolution."""
    aruco_dict = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(aruco_dict, 7, 600)
    marker = cv2.copyMakeBorder(marker, 100, 100, 100, 100, cv2.BORDER_CONSTANT, value=255)
    qr = cv2.QRCodeEncoder.create().encode("v=+0.300 w=-0.100 s=0042")
    return {"aruco": _centred(marker), "qr": _centred(qr)}


def _median_ms(samples: list[float]) -> float:
    return statistics.median(samples) * 1e3


def bench_size(size: str, frames: int, seed: int) -> dict[str, float]:
    """Median times (ms) for one camera size."""
    intr = CAMERAS[size]
    rng = np.random.default_rng(seed)
    bank = BackgroundBank(rng, size=(intr.width, intr.height))
    renderer = FrameRenderer(mode="default")
    cam = CameraModel(rng, intrinsics=intr, layout=renderer.layout, backgrounds=bank)
    screens = {"oisac": renderer.render(Packet(0.3, -0.1, 42)), **reference_screens()}
    shots: dict[str, list[np.ndarray]] = {k: [] for k in screens}
    ok = {k: 0 for k in screens}
    for k in range(frames):
        # a slow drift like a follower's video; same pose, effects and background for all screens
        d = 0.8 + 0.6 * (0.5 + 0.5 * math.sin(k / 40))
        pose = RelativePose.from_screen_distance(d, math.radians(25 * math.sin(k / 60)))
        effects = CameraEffects.randomised(rng)
        background = bank.sample(rng)
        state = rng.bit_generator.state
        for name, screen in screens.items():
            rng.bit_generator.state = state  # identical noise draws for every screen
            shots[name].append(cam.capture(screen, pose, effects, background=background).image)
    rx = Receiver(mode="default")
    cold, tracked = [], []
    for img in shots["oisac"]:
        rx.reset()
        t = time.perf_counter()
        r = rx.receive(img)
        cold.append(time.perf_counter() - t)
        ok["oisac"] += r.packet is not None
    rx.reset()
    for img in shots["oisac"]:
        t = time.perf_counter()
        rx.receive(img)
        tracked.append(time.perf_counter() - t)
    aruco = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    qr = cv2.QRCodeDetector()
    times: dict[str, list[float]] = {"aruco": [], "qr": []}
    for name, fn in (("aruco", lambda im: aruco.detectMarkers(im)[1] is not None),
                     ("qr", lambda im: bool(qr.detectAndDecode(im)[0]))):  # fmt: skip
        for img in shots[name]:
            t = time.perf_counter()
            found = fn(img)
            times[name].append(time.perf_counter() - t)
            ok[name] += bool(found)
    return {
        "oisac_cold": _median_ms(cold),
        "oisac_tracked": _median_ms(tracked),
        "aruco": _median_ms(times["aruco"]),
        "qr": _median_ms(times["qr"]),
        "oisac_decoded": ok["oisac"] / frames,
        "aruco_found": ok["aruco"] / frames,
        "qr_decoded": ok["qr"] / frames,
    }


def _time(fn: Callable[[], object], n: int) -> float:
    samples = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    return _median_ms(samples)


def bench_tx_and_camera(n: int, seed: int) -> dict[str, float]:
    """Median render and camera-model times (ms)."""
    out: dict[str, float] = {}
    for mode in ("paper", "default"):
        r = FrameRenderer(mode=mode)
        buf = np.empty((1080, 1920), np.uint8)
        p = Packet(0.3, -0.1, 42 if mode == "default" else None)
        out[f"render_{mode}"] = _time(lambda r=r, p=p, buf=buf: r.render(p, out=buf), n)
    rng = np.random.default_rng(seed)
    tx = FrameRenderer()
    cam = CameraModel(rng, layout=tx.layout)
    screen = tx.render(Packet(0.3, -0.1, 42))
    pose = RelativePose.from_screen_distance(1.2, math.radians(20))
    fx = CameraEffects()
    out["camera_jpeg"] = _time(lambda: cam.capture(screen, pose, fx), n)
    fx_raw = CameraEffects(jpeg_quality=None)
    out["camera_no_jpeg"] = _time(lambda: cam.capture(screen, pose, fx_raw), n)
    return out


def machine() -> str:
    """One line naming the machine and versions, and OpenCV's thread count."""
    return f"{machine_line()}; cv2 threads {cv2.getNumThreads()}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--markdown", type=Path, help="write the results table to this file")
    args = ap.parse_args()
    lines = [f"Machine: {machine()}", f"Frames per size: {args.frames}; medians in ms.", ""]
    lines += [
        "| camera | oisac cold | oisac tracked | ArucoDetector 4x4_50 | QRCodeDetector detect+decode "
        "| oisac decoded | ArUco found | QR decoded |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for size in CAMERAS:
        r = bench_size(size, args.frames, args.seed)
        lines.append(
            f"| {size} | {r['oisac_cold']:.2f} | {r['oisac_tracked']:.2f} | {r['aruco']:.2f} | {r['qr']:.2f} "
            f"| {r['oisac_decoded']:.1%} | {r['aruco_found']:.1%} | {r['qr_decoded']:.1%} |"
        )
    t = bench_tx_and_camera(max(50, args.frames // 2), args.seed)
    lines += [
        "",
        "| renderer paper (1920x1080) | renderer default (1920x1080) "
        "| camera model 640x480 (JPEG) | camera model (no JPEG) |",
        "|---|---|---|---|",
        f"| {t['render_paper']:.2f} | {t['render_default']:.2f} "
        f"| {t['camera_jpeg']:.2f} | {t['camera_no_jpeg']:.2f} |",
    ]
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        head = (
            "# Link benchmark results\n\nRe-run: `python benchmarks/bench_link.py --frames 300 "
            "--markdown benchmarks/RESULTS.md`\n\n" + text + "\n"
        )
        # the file's later sections belong to the other benchmarks: keep them
        old = args.markdown.read_text() if args.markdown.exists() else ""
        rest = old[old.index("\n## ") :] if "\n## " in old else ""
        args.markdown.write_text(head + rest)
    return 0


if __name__ == "__main__":
    sys.exit(main())
