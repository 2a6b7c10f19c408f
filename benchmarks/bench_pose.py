"""Pose error of the paper's closed form and oisac's planar fit vs distance, view angle and pixel noise.

Run:  python benchmarks/bench_pose.py [--trials 200] [--mode default|paper] [--images N] [--seed 1]

Default: the true marker centres (pinhole projection of the layout's A, B, C, D) plus seeded
Gaussian pixel noise. ``--images N`` also runs N rendered frames per pose through
FrameRenderer -> CameraModel (``CameraEffects.randomised``) -> Receiver, and estimates the pose
from the receiver's points. Errors are |dx|, |dy| in mm and |dgamma| in degrees of the leader
pose in the follower frame; "ok" is the fraction of trials that gave an estimate.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Iterator

import numpy as np

from bench_link import machine
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Mode, Packet
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose, screen_points_camera
from oisac.sensing.pose import PoseEstimate, pose_paper, pose_planar
from oisac.sim.camera_model import CameraEffects, CameraModel

K = CameraIntrinsics.default()
MOUNT = Mount()
DISTANCES = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
ANGLES = (0.0, 15.0, 30.0, 45.0, 60.0)
NOISES = (0.1, 0.3, 1.0)
METHODS = {"paper": pose_paper, "planar": pose_planar}


def conditions(images: bool) -> Iterator[tuple[str, str, RelativePose, float]]:
    """(sweep, label, true pose, pixel sigma) of every row; images have their own noise."""
    px = "" if images else ", 0.3 px"
    for d in DISTANCES:
        yield f"distance (gamma 0{px})", f"{d:.1f} m", RelativePose.from_screen_distance(d, 0.0), 0.3
    for a in ANGLES:
        pose = RelativePose.from_screen_distance(1.0, math.radians(a))
        yield f"view angle (1.0 m{px})", f"{a:.0f} deg", pose, 0.3
    if not images:
        pose = RelativePose.from_screen_distance(1.5, math.radians(30))
        for s in NOISES:
            yield "pixel noise (1.5 m, 30 deg)", f"{s} px", pose, s


def projected(
    layout: ScreenLayout, pose: RelativePose, sigma: float, n: int, rng: np.random.Generator
) -> list[np.ndarray | None]:
    """``n`` noisy copies of the true ideal-pixel marker centres."""
    pts = K.project(screen_points_camera(pose, layout, MOUNT, layout.marker_centres_px))
    return [pts + rng.normal(0.0, sigma, pts.shape) for _ in range(n)]


def rendered(mode: Mode, pose: RelativePose, n: int, rng: np.random.Generator) -> list[np.ndarray | None]:
    """Receiver points (None where it found no markers) of ``n`` randomised captures."""
    tx = FrameRenderer(mode=mode)
    cam = CameraModel(rng, layout=tx.layout)
    rx = Receiver(layout=tx.layout, mode=mode, intrinsics=K)
    out: list[np.ndarray | None] = []
    for i in range(n):
        packet = Packet(
            float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.2, 0.2)), i if mode is Mode.DEFAULT else None
        )
        shot = cam.capture(tx.render(packet), pose, CameraEffects.randomised(rng))
        rx.reset()  # every frame is an independent cold search
        pts = rx.receive(shot.image).points
        out.append(None if pts is None else K.undistort_points(pts))
    return out


def row(
    sweep: str,
    label: str,
    name: str,
    pose: RelativePose,
    samples: list[np.ndarray | None],
    estimate: Callable[[np.ndarray], PoseEstimate | None],
) -> str:
    """One table row: success rate, median and p95 of each absolute error."""
    errs = []
    for pts in samples:
        est = None if pts is None else estimate(pts)
        if est is not None:
            errs.append(np.abs(est.pose.as_array() - pose.as_array()))
    ok = len(errs) / max(len(samples), 1)
    if not errs:
        return f"| {sweep} | {label} | {name} | {ok:.0%} |" + " - |" * 6
    e = np.array(errs) * [1e3, 1e3, 180.0 / math.pi]
    med, p95 = np.median(e, axis=0), np.percentile(e, 95, axis=0)
    cells = " | ".join(f"{med[i]:.2f} | {p95[i]:.2f}" for i in range(3))
    return f"| {sweep} | {label} | {name} | {ok:.0%} | {cells} |"


def table(title: str, rows: list[str]) -> list[str]:
    head = (
        "| sweep | condition | method | ok | abs(dx) med mm | p95 | abs(dy) med mm | p95 "
        "| abs(dgamma) med deg | p95 |"
    )
    return [f"### {title}", "", head, "|---|---|---|---|---|---|---|---|---|---|", *rows, ""]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200, help="noisy point sets per condition")
    ap.add_argument("--mode", choices=[m.value for m in Mode], default="default", help="screen layout")
    ap.add_argument("--images", type=int, default=0, help="rendered frames per condition (0: none)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    mode = Mode.parse(args.mode)
    layout = ScreenLayout.for_mode(mode)
    print(f"Machine: {machine()}")
    geometry = f"L1 {layout.l1_m} m, L2 {layout.l2_m} m, d_l {MOUNT.d_l} m, d_f {MOUNT.d_f} m"
    print(
        f"Layout: {mode.value} ({geometry}); camera {K.width}x{K.height}, f {K.fx:.0f} px; seed {args.seed}"
    )
    print()
    t0 = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    rows = []
    for sweep, label, pose, sigma in conditions(images=False):
        samples = projected(layout, pose, sigma, args.trials, rng)
        for name, method in METHODS.items():
            rows.append(row(sweep, label, name, pose, samples, lambda p, m=method: m(p, K, layout, MOUNT)))
    print("\n".join(table(f"Projected points + Gaussian noise, {args.trials} trials per row", rows)))
    print(f"({time.perf_counter() - t0:.1f} s)\n")
    if args.images > 0:
        t0 = time.perf_counter()
        rows = []
        for sweep, label, pose, _ in conditions(images=True):
            samples = rendered(mode, pose, args.images, rng)
            for name, method in METHODS.items():
                rows.append(
                    row(sweep, label, name, pose, samples, lambda p, m=method: m(p, K, layout, MOUNT))
                )
        title = f"Rendered frames -> CameraModel (randomised effects) -> Receiver, {args.images} per row"
        print("\n".join(table(title, rows)))
        print(f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
