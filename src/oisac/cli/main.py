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
from typing import Any, NoReturn, TextIO

import cv2
import numpy as np

from oisac.cli.checks import (
    MAX_SEED,
    LazyBar,
    StageProgress,
    check_int,
    load_key,
    output_dir,
    output_file,
    read_image,
    regular_file,
)
from oisac.cli.run import COLUMN_NAME, run, run_column, tune_ekf
from oisac.cli.tools import keygen, ros_sim
from oisac.errors import OisacError
from oisac.files import one_line
from oisac.link.auth import DEFAULT_SALT, LinkKey
from oisac.link.packet import Mode, Packet
from oisac.link.receiver import Receiver, RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose
from oisac.sensing.pose import estimate_pose

__all__ = ["decode", "demo", "frame", "link_bench", "main"]


def _points(arr: np.ndarray | None) -> list[list[float]] | None:
    return None if arr is None else [[round(float(u), 3), round(float(v), 3)] for u, v in arr]


def frame(
    v: float,
    omega: float,
    seq: int,
    mode: str,
    output: Path,
    out: TextIO | None = None,
    key: LinkKey | None = None,
) -> int:
    """Write the screen frame for one packet and print its geometry as JSON.

    Args:
        v: Leader linear velocity, m/s.
        omega: Leader angular velocity, rad/s.
        seq: Sequence number (0..4095; not sent in paper mode).
        mode: ``paper`` or ``default``.
        output: PNG file to write.
        out: Stream for the JSON line.
        key: Shared key: the frame is authenticated and ``seq`` is its counter.

    Returns:
        0 on success.
    """
    out = out or sys.stdout
    link_mode = Mode.parse(mode)
    if key is not None:
        check_int(seq, "with a key, --seq (the 64-bit frame counter)", 0, 2**64 - 2)
    if output.suffix.lower() != ".png":
        raise OisacError(f"output must be a .png file (lossless), got {output}")
    output_file(output, "-o/--output")
    renderer = FrameRenderer(mode=link_mode, key=key, counter=max(seq, 0))
    packet = Packet(v=v, omega=omega, seq=seq if link_mode is Mode.DEFAULT else None)
    image = renderer.render(packet)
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


def _result_record(name: str, result: RxResult, pose: RelativePose | None) -> dict[str, Any]:
    return {
        "file": name,
        "status": result.status,
        "points": _points(result.points),
        "packet": None if result.packet is None else result.packet.as_json(),
        "pose": None if pose is None else {"x": pose.x, "y": pose.y, "gamma": pose.gamma},
        "reason": result.reason,
        "tracked": result.tracked,
        "timings_ms": {k: round(v * 1e3, 3) for k, v in result.timings.items()},
    }


def _error_record(name: str, message: str) -> str:
    return json.dumps(
        {"file": name, "status": "error", "message": message, "points": None, "packet": None, "pose": None}
    )


def decode(
    images: Sequence[Path],
    mode: str,
    camera: Path | None,
    out: TextIO | None = None,
    key: LinkKey | None = None,
) -> int:
    """Decode image files in order, as frames of one video, one JSON line each.

    Each image must be a PNG, JPEG, BMP, TIFF, WebP or PNM file of at most 64 MiB and
    4096 x 4096 pixels (checked from its header before decoding); a file that is not gets an
    ``error`` line, and a one-line message on stderr.

    Args:
        images: Image files.
        mode: ``paper`` or ``default``.
        camera: Optional OpenCV or ROS camera_info YAML file.
        out: Stream for the JSON lines.
        key: Shared key: only authenticated, fresh packets are accepted.

    Returns:
        0 if every file was read, 1 if some could not be.
    """
    out = out or sys.stdout
    intrinsics = None
    if camera is not None:
        from oisac.sensing.camera import load_camera_info

        intrinsics = load_camera_info(camera)
    receiver = Receiver(mode=mode, intrinsics=intrinsics, key=key)
    cam = intrinsics or CameraIntrinsics.default()
    paper = receiver.mode is Mode.PAPER
    code = 0
    lay = receiver.layout
    warned = False
    for path in images:
        try:
            image = read_image(path)
            result = receiver.receive(image)
        except OisacError as err:
            why = one_line(str(err))
            print(_error_record(str(path), why), file=out)
            named = why if str(path) in why else f"{path}: {why}"
            print(f"oisac: decode: {one_line(named)}", file=sys.stderr)
            code = 1
            continue
        pose = None
        # a screen frame itself (`oisac frame`'s output) has no camera, so no pose to speak of
        screen_frame = camera is None and tuple(image.shape[:2]) == (lay.height_px, lay.width_px)
        if result.points is not None and not screen_frame:
            ideal = cam.undistort_points(result.points)
            est = estimate_pose(ideal, cam, lay, Mount(), method="paper" if paper else "planar")
            pose = None if est is None else est.pose
        record = _result_record(str(path), result, pose)
        if screen_frame:
            record["note"] = note = "a screen frame, not a camera image: no pose"
            if not warned:
                print(f"oisac: decode: {path} is {note}", file=sys.stderr)
                warned = True
        print(json.dumps(record), file=out)
    return code


def link_bench(
    frames: int,
    out_dir: Path,
    seed: int,
    workers: int,
    distances: Sequence[float] | None = None,
    angles: Sequence[float] | None = None,
    out: TextIO | None = None,
    camera_preset: str = "standard",
    scheduler: str | None = None,
    resume: bool = False,
) -> int:
    """Measure the link tables and write ``link_bench.json``, ``link_bench.png``, ``link_bench.md``.

    The points run on the sweep engine (``scheduler``: a running Dask cluster's, default
    ``$DASK_SCHEDULER_ADDRESS``; else ``workers`` local processes), each kept in
    ``out_dir/sweep-store/link-bench`` as it finishes; ``resume`` loads those instead of measuring
    them.

    Returns:
        0 on success, 130 if interrupted (points finished so far are kept).

    Raises:
        InputError: A bad argument or an unreachable scheduler (before anything is measured).
    """
    out = out or sys.stdout
    from oisac.experiments import link_bench as lb
    from oisac.experiments.sweep import STORE_DIR, ResultStore, Sweep
    from oisac.sim.presets import preset

    check_int(frames, "--frames", 1)
    check_int(seed, "--seed", 0, MAX_SEED)
    check_int(workers, "--workers", 1, 1024)
    cam_preset = preset(camera_preset)
    dist = tuple(distances) if distances else lb.DEFAULT_DISTANCES
    ang = tuple(angles) if angles else lb.DEFAULT_ANGLES
    n_points = len(lb.check_points(frames, dist, ang, ("paper", "default")))
    engine = Sweep.from_args(workers, scheduler)
    output_dir(out_dir)
    json_path = out_dir / "link_bench.json"
    with engine, LazyBar(total=n_points, unit="point", desc="link-bench") as bar:
        print(engine.describe(), file=sys.stderr)
        store = ResultStore(out_dir / STORE_DIR / "link-bench", resume=resume)
        try:
            points = lb.run_link_bench(
                frames,
                dist,
                ang,
                seed=seed,
                workers=engine,
                json_path=json_path,
                progress=lambda _frames: bar.update(1),
                camera_preset=cam_preset,
                store=store,
            )
        except KeyboardInterrupt:
            bar.close()
            kept = len(store)
            print(
                f"interrupted; {kept} finished point{'s' * (kept != 1)} kept in {store.directory} "
                "(--resume goes on from there)",
                file=sys.stderr,
            )
            return 130
    table = lb.format_table(points)
    (out_dir / "link_bench.md").write_text(table)
    lb.plot_link_bench(points, out_dir / "link_bench.png")
    print(table, file=out)
    print(f"wrote {json_path}, {out_dir / 'link_bench.png'}, {out_dir / 'link_bench.md'}", file=out)
    return 0


def demo(
    out_dir: Path,
    frames: int,
    seed: int,
    workers: int,
    out: TextIO | None = None,
    scheduler: str | None = None,
) -> int:
    """A quick look: one frame through camera model and receiver per mode, then a 6-point link table."""
    out = out or sys.stdout
    from oisac.sensing.geometry import RelativePose
    from oisac.sim.camera_model import CameraEffects, CameraModel

    check_int(frames, "--frames", 1)
    check_int(seed, "--seed", 0, MAX_SEED)
    check_int(workers, "--workers", 1, 1024)
    output_dir(out_dir)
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
        got = None if result.packet is None else _rounded(result.packet.as_dict())
        print(
            f"[{mode}] sent {sent.as_dict()} at 1.2 m, 20 deg -> {result.status} {got}; "
            f"point error {err if err is None else round(err, 3)} px; "
            f"{result.timings['total'] * 1e3:.2f} ms",
            file=out,
        )
    # a quick table: three distances and two view angles (`oisac link-bench` measures them all)
    return link_bench(
        frames, out_dir, seed, workers, (0.5, 1.0, 2.0), (0.0, 40.0), out=out, scheduler=scheduler
    )


def _rounded(values: dict[str, Any]) -> dict[str, Any]:
    """A packet's values as printed: floats to 4 decimals."""
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in values.items()}


def experiments(
    out_dir: Path,
    quick: bool,
    workers: int,
    out: TextIO | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    trials: int | None = None,
) -> int:
    """Run every scenario for both followers and write the report (the main job).

    Every run is a task of the sweep engine (see :func:`link_bench`), kept in
    ``out_dir/sweep-store/experiments``; ``resume`` loads those instead of running them again. ``trials``:
    Monte Carlo trials per braking level and per scenario and follower.

    Returns:
        0 on success, 130 if interrupted (finished runs are kept, finished stages in ``metrics.json``).
    """
    out = out or sys.stdout
    from oisac.experiments.report import run_experiments, stage_seconds
    from oisac.experiments.sweep import STORE_DIR, Sweep

    check_int(workers, "--workers", 1, 1024)
    if trials is not None:
        check_int(trials, "--trials", 2, 100_000)
    engine = Sweep.from_args(workers, scheduler)
    output_dir(out_dir)
    progress = StageProgress(stage_seconds(trials))
    try:
        with engine:
            print(engine.describe(), file=sys.stderr)
            metrics = run_experiments(out_dir, quick, engine, progress, trials=trials, resume=resume)
    except KeyboardInterrupt:
        progress.close()
        store = out_dir / STORE_DIR / "experiments"
        print(
            f"interrupted; finished runs are kept in {store} and finished stages in "
            f"{out_dir / 'metrics.json'} (--resume goes on from there)",
            file=sys.stderr,
        )
        return 130
    finally:
        progress.close()
    for goal in metrics["goals"]:
        verdict = "INFO" if goal["met"] is None else "MET " if goal["met"] else "NOT "
        print(f"{verdict} {goal['goal']}: {goal['measured']}", file=out)
    print(
        f"wrote {out_dir / 'report.md'} and {out_dir / 'metrics.json'} in {metrics['elapsed_s']:.0f} s",
        file=out,
    )
    return 0


def _export_bag(log: Path, out: Path | None, output: Path | None, ros2: bool, storage: str) -> int:
    """``oisac export-bag``: the run's CSV log as a ROS 1 bag, or with ``ros2`` a ROS 2 bag."""
    from oisac.errors import InputError

    target = out or output
    if target is None or (out is not None and output is not None):
        raise InputError("export-bag needs the bag to write: OUT or -o/--output, not both")
    regular_file(log, "log")
    if ros2:
        if os.path.lexists(target):
            raise InputError(f"OUT {target}: exists (a ROS 2 bag is a new folder)")
        if not target.parent.is_dir():
            raise InputError(f"OUT {target}: the folder {target.parent} does not exist")
    else:
        output_file(target, "OUT")
    if storage != "sqlite3" and not ros2:
        raise InputError("--storage is for ROS 2 bags (--ros2)")
    from oisac.ros.bag import export_bag

    n = export_bag(log, target, ros2=ros2, storage="mcap" if storage == "mcap" else "sqlite3")
    print(f"wrote {n} messages to {target}")
    return 0


def _version() -> str:
    """The installed package's version (``unknown`` when run from a source tree not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("oisac")
    except PackageNotFoundError:
        return "unknown"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``oisac run: error: ...``), exit code 2."""

    def error(self, message: str) -> NoReturn:
        """Print one bounded line naming the problem, and exit with code 2."""
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def _add_mode(parser: argparse.ArgumentParser) -> None:
    """The ``--mode`` option every link command takes."""
    parser.add_argument(
        "--mode",
        default="default",
        choices=[m.value for m in Mode],
        help="link mode: default (oisac's: sequence numbers, CRC or MAC, Reed-Solomon) or paper",
    )


def _add_sweep(parser: argparse.ArgumentParser, resume: bool) -> None:
    """The sweep engine's options: ``--workers``, ``--scheduler`` and (``resume``) ``--resume``."""
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="local worker processes (default: one a core; 1: in this process)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run on this Dask scheduler's cluster (`dask scheduler`, `dask worker`) instead; "
        "default $DASK_SCHEDULER_ADDRESS",
    )
    if resume:
        parser.add_argument(
            "--resume", action="store_true", help="keep the runs an interrupted sweep into --out finished"
        )


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="oisac", description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--version", action="version", version=f"oisac {_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    f = sub.add_parser("frame", help="render the screen frame for one packet")
    f.add_argument("--v", type=float, required=True, help="linear velocity, m/s")
    f.add_argument("--omega", type=float, required=True, help="angular velocity, rad/s")
    f.add_argument("--seq", type=int, default=0, help="sequence number 0..4095 (default mode)")
    _add_mode(f)
    f.add_argument("-o", "--output", type=Path, required=True, help="PNG file to write")
    f.add_argument(
        "--key-file",
        type=Path,
        help="shared key file (see keygen); default $OISAC_KEY; --seq is then the counter",
    )

    d = sub.add_parser("decode", help="decode camera images (in order, as one video)")
    d.add_argument("images", nargs="+", type=Path, help="camera images, decoded in order as one video")
    _add_mode(d)
    d.add_argument("--camera", type=Path, help="OpenCV or ROS camera_info YAML")
    d.add_argument("--key-file", type=Path, help="shared key file (see keygen); default $OISAC_KEY")

    for name, helptext, frames in (
        ("link-bench", "packet loss vs distance and view angle (paper Tables I, II)", 1000),
        ("demo", "frame -> camera model -> decode, then a quick link table (6 points)", 50),
    ):
        b = sub.add_parser(name, help=helptext)
        default_out = Path("out") if name == "link-bench" else Path("out") / "demo"
        b.add_argument("--frames", type=int, default=frames, help=f"frames per point (default {frames})")
        b.add_argument("--out", type=Path, default=default_out, help=f"output folder (default {default_out})")
        b.add_argument("--seed", type=int, default=1, help="seed of every random draw (default 1)")
        _add_sweep(b, resume=name == "link-bench")
        if name == "link-bench":
            b.add_argument("--distances", type=float, nargs="+", help="metres (default 0.5 ... 3.0)")
            b.add_argument("--angles", type=float, nargs="+", help="degrees (default 0 ... 60)")
            b.add_argument(
                "--camera-preset",
                default="standard",
                metavar="standard|kinect",
                help="per-frame camera effects (default standard; kinect: fitted to the paper's Kinect)",
            )
    e = sub.add_parser(
        "experiments", help="every scenario, both followers: report, plots, metrics (the main job)"
    )
    e.add_argument("--out", type=Path, default=Path("out"), help="output folder (default ./out)")
    e.add_argument("--quick", action="store_true", help="a faster, smaller pass")
    _add_sweep(e, resume=True)
    e.add_argument(
        "--trials",
        type=int,
        help="Monte Carlo: N random trials per braking level and per scenario and follower, with mean, "
        "standard deviation and 95%% t-interval (default: 10 braking trials, 2 with --quick; one run "
        "a scenario)",
    )

    t = sub.add_parser("tx", help="show frames full-screen for velocities on stdin or a UDP port")
    _add_mode(t)
    t.add_argument("--udp", type=int, help="read 'v omega' datagrams on 127.0.0.1:PORT instead of stdin")
    t.add_argument("--windowed", action="store_true", help="a normal window instead of full screen")
    t.add_argument(
        "--key-file", type=Path, help="shared key: clock-counter authenticated frames; default $OISAC_KEY"
    )

    x = sub.add_parser("rx", help="decode a live camera or a video file, JSON lines")
    x.add_argument("--camera", dest="source", required=True, help="camera index (0, 1, ...) or video file")
    _add_mode(x)
    x.add_argument("--camera-info", type=Path, help="OpenCV or ROS camera_info YAML")
    x.add_argument("--frames", type=int, help="stop after this many frames")
    x.add_argument(
        "--key-file", type=Path, help="shared key: accept only authenticated frames; default $OISAC_KEY"
    )

    eb = sub.add_parser("export-bag", help="a run's CSV log as a ROS 1 bag, or a ROS 2 bag (no ROS needed)")
    eb.add_argument("log", type=Path, help="CSV written by oisac run / experiments")
    eb.add_argument("out", type=Path, nargs="?", help="bag to write (a file; with --ros2 a new folder)")
    eb.add_argument("-o", "--output", type=Path, help="the same as OUT")
    eb.add_argument("--ros2", action="store_true", help="write a ROS 2 bag instead of a ROS 1 bag")
    eb.add_argument("--storage", choices=["sqlite3", "mcap"], default="sqlite3", help="ROS 2 bag storage")

    rs = sub.add_parser(
        "ros-sim", help="the simulated loop over ROS topics (roslaunch oisac sim_loop.launch)"
    )
    rs.add_argument("--scenario", default="straight", help="built-in name or TOML file")
    rs.add_argument("--follower", choices=["oisac", "ekf"], default="oisac", help="the follower node's kind")
    rs.add_argument(
        "--speed",
        type=float,
        help="run on simulated time (/clock, /use_sim_time) at this many times real time (default: wall)",
    )

    te = sub.add_parser("tune-ekf", help="tune the EKF follower off the test set; writes ekf_tuned.json")
    te.add_argument("--out", type=Path, help="file to write (default: the package's ekf_tuned.json)")
    te.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")

    kg = sub.add_parser("keygen", help="make a link key file: random, or derived from a passphrase (scrypt)")
    kg.add_argument("-o", "--output", type=Path, help="key file to write (mode 0600); stdout if not given")
    kg.add_argument(
        "--passphrase", action="store_true", help="derive the key from a passphrase read from stdin"
    )
    kg.add_argument(
        "--salt", default=DEFAULT_SALT, help="scrypt salt for --passphrase (use your fleet's own)"
    )
    r = sub.add_parser(
        "run",
        help="run one scenario and write its log",
        description="Run one scenario in closed loop; write its CSV log, its MCAP log (Foxglove) and a "
        "summary JSON. The summary's steady errors are taken after 20 s (after half the run if it is "
        "shorter); the experiments' report takes them after 30 s.",
    )
    r.add_argument(
        "scenario",
        help="a scenario TOML file, a built-in name (circle, braking, u_shape, ...), braking_v<v> "
        "(the experiments' braking trial at v m/s, starting in formation) or column<N> (N = 3..6 robots "
        "braking from 0.3 m/s in a column; writes column<N>_<design>.json)",
    )
    r.add_argument(
        "--follower",
        choices=["oisac", "paper", "ekf"],
        default="oisac",
        help="oisac (ours), paper (the paper's as written) or ekf (the benchmark)",
    )
    r.add_argument("--out", type=Path, default=Path("out"), help="output folder (default out)")
    r.add_argument("--seed", type=int, help="trial seed (default: the scenario's)")
    r.add_argument(
        "--robot",
        choices=["turtlebot2", "ideal"],
        default="turtlebot2",
        help="physical model (default turtlebot2)",
    )
    r.add_argument("--video", type=Path, help="MP4 of the follower's camera with detections")
    r.add_argument(
        "--column-design",
        choices=["leader", "predecessor"],
        default="leader",
        help="for column<N>: screens relay the leader's speed too (leader, default) or not (predecessor)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``oisac`` console script."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "frame":
            return frame(args.v, args.omega, args.seq, args.mode, args.output, key=load_key(args.key_file))
        if args.command == "decode":
            return decode(args.images, args.mode, args.camera, key=load_key(args.key_file))
        if args.command == "link-bench":
            return link_bench(
                args.frames,
                args.out,
                args.seed,
                args.workers,
                args.distances,
                args.angles,
                camera_preset=args.camera_preset,
                scheduler=args.scheduler,
                resume=args.resume,
            )
        if args.command == "experiments":
            return experiments(
                args.out, args.quick, args.workers, None, args.scheduler, args.resume, args.trials
            )
        if args.command in ("tx", "rx"):
            from oisac.cli import live

            key = load_key(args.key_file)
            if args.command == "tx":
                return live.tx(args.mode, args.udp, args.windowed, key=key)
            return live.rx(args.source, args.mode, args.camera_info, args.frames, key=key)
        if args.command == "export-bag":
            return _export_bag(args.log, args.out, args.output, args.ros2, args.storage)
        if args.command == "ros-sim":
            return ros_sim(args.scenario, args.follower, speed=args.speed)
        if args.command == "run":
            if COLUMN_NAME.fullmatch(args.scenario):
                return run_column(args.scenario, args.out, args.seed, args.column_design)
            return run(args.scenario, args.follower, args.out, args.seed, args.video, robot=args.robot)
        if args.command == "tune-ekf":
            return tune_ekf(args.out, args.workers)
        if args.command == "keygen":
            return keygen(args.output, args.passphrase, args.salt)
        return demo(args.out, args.frames, args.seed, args.workers, scheduler=args.scheduler)
    except OisacError as err:
        print(f"oisac: error: {one_line(str(err))}", file=sys.stderr)
        return 2
    except OSError as err:  # an input or output failing after the checks (a full disk, ...)
        where = f"{err.filename}: " if err.filename else ""
        print(f"oisac: error: {one_line(where + (err.strerror or str(err)))}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
