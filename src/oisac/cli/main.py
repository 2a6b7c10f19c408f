"""The ``oisac`` command line.

Each command is a typed function returning an exit code, so tests call them directly;
:func:`main` only parses arguments. User errors print one line ``oisac: error: ...`` and exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np

from oisac.errors import OisacError
from oisac.link.packet import Mode, Packet
from oisac.link.receiver import Receiver, RxResult
from oisac.link.transmitter import FrameRenderer

__all__ = ["decode", "demo", "frame", "link_bench", "main"]


def _points(arr: np.ndarray | None) -> list[list[float]] | None:
    return None if arr is None else [[round(float(u), 3), round(float(v), 3)] for u, v in arr]


def frame(v: float, omega: float, seq: int, mode: str, output: Path, out: TextIO | None = None) -> int:
    """Write the screen frame for one packet and print its geometry as JSON.

    Args:
        v: Leader linear velocity, m/s.
        omega: Leader angular velocity, rad/s.
        seq: Sequence number (0..4095; not sent in paper mode).
        mode: ``paper`` or ``default``.
        output: PNG file to write.
        out: Stream for the JSON line.

    Returns:
        0 on success.
    """
    out = out or sys.stdout
    link_mode = Mode.parse(mode)
    renderer = FrameRenderer(mode=link_mode)
    packet = Packet(v=v, omega=omega, seq=seq if link_mode is Mode.DEFAULT else None)
    image = renderer.render(packet)
    if output.suffix.lower() != ".png":
        raise OisacError(f"output must be a .png file (lossless), got {output}")
    try:
        ok = cv2.imwrite(str(output), image)
    except cv2.error as err:
        raise OisacError(f"cannot write {output}: {err}") from None
    if not ok:
        raise OisacError(f"cannot write {output}")
    lay = renderer.layout
    record = {
        "file": str(output),
        "mode": link_mode.value,
        "screen_px": [lay.width_px, lay.height_px],
        "screen_m": [lay.width_m, lay.height_m],
        "points_px": _points(lay.marker_centres_px),
        "packet": packet.as_dict(),
    }
    print(json.dumps(record), file=out)
    return 0


def _result_record(name: str, result: RxResult) -> dict[str, Any]:
    return {
        "file": name,
        "status": result.status,
        "points": _points(result.points),
        "packet": None if result.packet is None else result.packet.as_dict(),
        "reason": result.reason,
        "tracked": result.tracked,
        "timings_ms": {k: round(v * 1e3, 3) for k, v in result.timings.items()},
    }


def decode(images: Sequence[Path], mode: str, camera: Path | None, out: TextIO | None = None) -> int:
    """Decode image files in order, as frames of one video, one JSON line each.

    Args:
        images: Image files (anything OpenCV reads).
        mode: ``paper`` or ``default``.
        camera: Optional OpenCV or ROS camera_info YAML file.
        out: Stream for the JSON lines.

    Returns:
        0 if every file was read, 1 if some could not be.
    """
    out = out or sys.stdout
    intrinsics = None
    if camera is not None:
        from oisac.sensing.camera import load_camera_info

        intrinsics = load_camera_info(camera)
    receiver = Receiver(mode=mode, intrinsics=intrinsics)
    code = 0
    for path in images:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR) if os.path.isfile(path) else None
        if image is None:
            why = "no such file" if not os.path.exists(path) else "not a readable image"
            print(
                json.dumps(
                    {
                        "file": str(path),
                        "status": "error",
                        "message": why,
                        "points": None,
                        "packet": None,
                    }
                ),
                file=out,
            )
            code = 1
            continue
        try:
            result = receiver.receive(image)
        except OisacError as err:
            print(
                json.dumps(
                    {
                        "file": str(path),
                        "status": "error",
                        "message": str(err),
                        "points": None,
                        "packet": None,
                    }
                ),
                file=out,
            )
            code = 1
            continue
        print(json.dumps(_result_record(str(path), result)), file=out)
    return code


def link_bench(
    frames: int,
    out_dir: Path,
    seed: int,
    workers: int,
    distances: Sequence[float] | None = None,
    angles: Sequence[float] | None = None,
    out: TextIO | None = None,
) -> int:
    """Measure the link tables and write ``link_bench.json``, ``link_bench.png``, ``link_bench.md``.

    Returns:
        0 on success, 130 if interrupted (points finished so far are kept in the JSON).
    """
    out = out or sys.stdout
    from tqdm import tqdm

    from oisac.experiments import link_bench as lb

    out_dir.mkdir(parents=True, exist_ok=True)
    dist = tuple(distances) if distances else lb.DEFAULT_DISTANCES
    ang = tuple(angles) if angles else lb.DEFAULT_ANGLES
    total = frames * 2 * (len(dist) + len(ang))
    json_path = out_dir / "link_bench.json"
    with tqdm(total=total, unit="frame", desc="link-bench", file=sys.stderr) as bar:
        try:
            points = lb.run_link_bench(
                frames,
                dist,
                ang,
                seed=seed,
                workers=workers,
                json_path=json_path,
                progress=bar.update,
            )
        except KeyboardInterrupt:
            print(f"interrupted; finished points are in {json_path}", file=sys.stderr)
            return 130
    table = lb.format_table(points)
    (out_dir / "link_bench.md").write_text(table)
    lb.plot_link_bench(points, out_dir / "link_bench.png")
    print(table, file=out)
    print(f"wrote {json_path}, {out_dir / 'link_bench.png'}, {out_dir / 'link_bench.md'}", file=out)
    return 0


def demo(out_dir: Path, frames: int, seed: int, workers: int, out: TextIO | None = None) -> int:
    """The main job for now: one frame through camera model and receiver, then the link table."""
    out = out or sys.stdout
    from oisac.sensing.geometry import RelativePose
    from oisac.sim.camera_model import CameraEffects, CameraModel

    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for mode in ("paper", "default"):
        renderer = FrameRenderer(mode=mode)
        sent = Packet(v=0.25, omega=-0.05, seq=42 if mode == "default" else None)
        screen = renderer.render(sent)
        shot = CameraModel(rng, layout=renderer.layout).capture(
            screen, RelativePose.from_screen_distance(1.2, math.radians(20)), CameraEffects()
        )
        cv2.imwrite(str(out_dir / f"demo_{mode}_screen.png"), screen)
        cv2.imwrite(str(out_dir / f"demo_{mode}_camera.png"), shot.image)
        result = Receiver(mode=mode).receive(shot.image)
        err = None if result.points is None else float(np.abs(result.points - shot.points).max())
        got = None if result.packet is None else result.packet.as_dict()
        print(
            f"[{mode}] sent {sent.as_dict()} at 1.2 m, 20 deg -> {result.status} {got}; "
            f"point error {err if err is None else round(err, 3)} px; "
            f"{result.timings['total'] * 1e3:.2f} ms",
            file=out,
        )
    return link_bench(frames, out_dir, seed, workers, out=out)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="oisac", description=__doc__.splitlines()[0] if __doc__ else None)
    sub = p.add_subparsers(dest="command", required=True)

    f = sub.add_parser("frame", help="render the screen frame for one packet")
    f.add_argument("--v", type=float, required=True, help="linear velocity, m/s")
    f.add_argument("--omega", type=float, required=True, help="angular velocity, rad/s")
    f.add_argument("--seq", type=int, default=0, help="sequence number 0..4095 (default mode)")
    f.add_argument("--mode", default="default", choices=[m.value for m in Mode])
    f.add_argument("-o", "--output", type=Path, required=True, help="PNG file to write")

    d = sub.add_parser("decode", help="decode camera images (in order, as one video)")
    d.add_argument("images", nargs="+", type=Path)
    d.add_argument("--mode", default="default", choices=[m.value for m in Mode])
    d.add_argument("--camera", type=Path, help="OpenCV or ROS camera_info YAML")

    for name, helptext, frames in (
        ("link-bench", "packet loss vs distance and view angle (paper Tables I, II)", 1000),
        ("demo", "frame -> camera model -> decode, then a quick link table", 100),
    ):
        b = sub.add_parser(name, help=helptext)
        b.add_argument("--frames", type=int, default=frames, help=f"frames per point (default {frames})")
        b.add_argument("--out", type=Path, default=Path("out"), help="output folder (default ./out)")
        b.add_argument("--seed", type=int, default=1)
        b.add_argument("--workers", type=int, default=os.cpu_count() or 1)
        if name == "link-bench":
            b.add_argument("--distances", type=float, nargs="+", help="metres (default 0.5 ... 3.0)")
            b.add_argument("--angles", type=float, nargs="+", help="degrees (default 0 ... 60)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``oisac`` console script."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "frame":
            return frame(args.v, args.omega, args.seq, args.mode, args.output)
        if args.command == "decode":
            return decode(args.images, args.mode, args.camera)
        if args.command == "link-bench":
            return link_bench(args.frames, args.out, args.seed, args.workers, args.distances, args.angles)
        return demo(args.out, args.frames, args.seed, args.workers)
    except OisacError as err:
        print(f"oisac: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
