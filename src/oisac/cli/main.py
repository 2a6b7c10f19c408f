"""The ``oisac`` command line.

Each command is a typed function returning an exit code, so tests call them directly;
:func:`main` only parses arguments. User errors print one line ``oisac: error: ...`` and exit 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn, TextIO

from oisac.cli.checks import (
    StageProgress,
    check_int,
    load_key,
    load_layout_arg,
    output_dir,
    output_file,
    regular_file,
)
from oisac.cli.link import decode, demo, frame, layout, link_bench
from oisac.cli.run import COLUMN_NAME, STOPS, run, run_column, tune_ekf
from oisac.cli.tools import keygen, ros_sim
from oisac.control.column import TIME_GAP
from oisac.errors import OisacError
from oisac.files import one_line
from oisac.link.auth import DEFAULT_SALT
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Mode

__all__ = ["decode", "demo", "experiments", "frame", "keygen", "layout", "link_bench", "main"]


def experiments(
    out_dir: Path,
    quick: bool,
    workers: int,
    out: TextIO | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    trials: int | None = None,
    layout: ScreenLayout | None = None,
) -> int:
    """Run every scenario for both followers and write the report (the main job).

    Every run is a task of the sweep engine (see :func:`link_bench`), kept in
    ``out_dir/sweep-store/experiments``; ``resume`` loads those instead of running them again. ``trials``:
    Monte Carlo trials per braking level and per scenario and follower. ``layout``: the default
    mode's screen layout in the link tables (None: the built-in one).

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
            metrics = run_experiments(
                out_dir, quick, engine, progress, trials=trials, resume=resume, layout=layout
            )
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


def _add_layout(parser: argparse.ArgumentParser, what: str = "") -> None:
    """The ``--layout FILE`` option: a screen layout file (``oisac layout`` writes one)."""
    parser.add_argument(
        "--layout",
        type=Path,
        metavar="FILE",
        help=f"screen layout TOML file (`oisac layout` writes one){what}; default: the mode's built-in; "
        "both robots must hold the same",
    )


def _add_sweep(parser: argparse.ArgumentParser, resume: bool, workers: int | None = None) -> None:
    """The sweep engine's options: ``--workers`` (default ``workers``, else one a core), ``--scheduler``."""
    default = workers or os.cpu_count() or 1
    what = "one a core" if workers is None else str(workers)
    parser.add_argument(
        "--workers",
        type=int,
        default=default,
        help=f"local worker processes (default: {what}; 1: in this process)",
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
    _add_layout(f)
    f.add_argument("-o", "--output", type=Path, required=True, help="PNG file to write")
    f.add_argument(
        "--key-file",
        type=Path,
        help="shared key file (see keygen); default $OISAC_KEY; --seq is then the counter",
    )

    d = sub.add_parser("decode", help="decode camera images (in order, as one video)")
    d.add_argument("images", nargs="+", type=Path, help="camera images, decoded in order as one video")
    _add_mode(d)
    _add_layout(d)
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
        # the demo's 6 points take less than a local cluster's start-up (3-4 s): in this process
        _add_sweep(b, resume=name == "link-bench", workers=None if name == "link-bench" else 1)
        if name == "link-bench":
            b.add_argument("--distances", type=float, nargs="+", help="metres (default 0.5 ... 3.0)")
            b.add_argument("--angles", type=float, nargs="+", help="degrees (default 0 ... 60)")
            b.add_argument(
                "--camera-preset",
                default="standard",
                metavar="standard|kinect",
                help="per-frame camera effects (default standard; kinect: fitted to the paper's Kinect)",
            )
            _add_layout(b, " for the default mode (paper mode keeps the paper's)")
    e = sub.add_parser(
        "experiments", help="every scenario, both followers: report, plots, metrics (the main job)"
    )
    e.add_argument("--out", type=Path, default=Path("out"), help="output folder (default ./out)")
    e.add_argument("--quick", action="store_true", help="a faster, smaller pass")
    _add_sweep(e, resume=True)
    _add_layout(e, " for the link tables' default mode")
    e.add_argument(
        "--trials",
        type=int,
        help="Monte Carlo: N random trials per braking level and per scenario and follower, with mean, "
        "standard deviation and 95%% t-interval (default: 10 braking trials, 2 with --quick; one run "
        "a scenario)",
    )

    t = sub.add_parser("tx", help="show frames full-screen for velocities on stdin or a UDP port")
    _add_mode(t)
    _add_layout(t)
    t.add_argument("--udp", type=int, help="read 'v omega' datagrams on 127.0.0.1:PORT instead of stdin")
    t.add_argument("--windowed", action="store_true", help="a normal window instead of full screen")
    t.add_argument(
        "--key-file", type=Path, help="shared key: clock-counter authenticated frames; default $OISAC_KEY"
    )

    x = sub.add_parser("rx", help="decode a live camera or a video file, JSON lines")
    x.add_argument("--camera", dest="source", required=True, help="camera index (0, 1, ...) or video file")
    _add_mode(x)
    _add_layout(x)
    x.add_argument("--camera-info", type=Path, help="OpenCV or ROS camera_info YAML")
    x.add_argument("--frames", type=int, help="stop after this many frames")
    x.add_argument(
        "--key-file", type=Path, help="shared key: accept only authenticated frames; default $OISAC_KEY"
    )

    lo = sub.add_parser(
        "layout",
        help="write a mode's built-in screen layout as a TOML file to start from, or check one",
        description="Write the built-in screen layout of --mode as a TOML layout file (every key, with "
        "its range checked on reading; edit it, then give it to frame, decode, tx, rx, link-bench and "
        "experiments with --layout, and to the ROS nodes as ~layout), or --check a file and print its "
        "layout id. Both robots must hold the same layout: in default mode a receiver with another "
        "layout refuses every packet; paper mode has no check.",
    )
    _add_mode(lo)
    lo.add_argument("-o", "--output", type=Path, help="TOML file to write (default: print it)")
    lo.add_argument("--check", type=Path, metavar="FILE", help="read and check a layout file, print its id")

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

    de = sub.add_parser(
        "design",
        help="search screen layouts for a panel and a camera: the longest range at <= 1%% loss",
        description="Search the screen-layout space (marker size and aspect, cell grid, quiet zone; the "
        "data rate kept) for the longest range at <= 1% packet loss at view angles up to 60 deg, on the "
        "randomised camera model and the sweep engine. Writes OUT/design_layout.toml (give it to the "
        "other commands with --layout), OUT/design_report.md (today's default layout's range next to "
        "the best's, on the same frames, and the front explored) and OUT/design.json.",
    )
    de.add_argument(
        "--screen",
        required=True,
        metavar="WIDTHxHEIGHT_M@WxH_PX",
        help="the leader's panel: active area in metres and resolution, e.g. 0.3442x0.1936@1920x1080",
    )
    de.add_argument(
        "--camera",
        type=Path,
        help="the follower's OpenCV or ROS camera_info YAML (default 640x480, f 500 px)",
    )
    de.add_argument(
        "--out", type=Path, default=Path("out") / "design", help="output folder (default out/design)"
    )
    de.add_argument("--seed", type=int, default=1, help="seed of every random draw (default 1)")
    de.add_argument("--frames", type=int, help="frames a point in the final stage (default 300)")
    de.add_argument("--screen-frames", type=int, help="frames a point in the screening stage (default 80)")
    de.add_argument("--finalists", type=int, help="candidates the screening stage passes on (default 6)")
    _add_sweep(de, resume=True)

    te = sub.add_parser("tune-ekf", help="tune the EKF follower off the test set; writes ekf_tuned.json")
    te.add_argument("--out", type=Path, help="file to write (default: the package's ekf_tuned.json)")
    _add_sweep(te, resume=False, workers=2)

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
        "--no-calibration",
        action="store_true",
        help="skip the camera-yaw calibration drive (camera_yaw_drive, 20 s, the run's seed) that the oisac "
        "and ekf followers drive first, as in the experiments",
    )
    _add_layout(r, " for every screen of the run")
    r.add_argument(
        "--column-design",
        choices=["leader", "predecessor"],
        default="leader",
        help="for column<N>: screens relay the leader's speed too (leader, default) or not (predecessor)",
    )
    r.add_argument(
        "--time-gap",
        type=float,
        default=None,
        metavar="S",
        help=f"for column<N>: every follower rides S seconds of its own speed further back than its "
        f"set-point (default {TIME_GAP:g}; 0: the paper's constant distance)",
    )
    r.add_argument(
        "--stop",
        choices=list(STOPS),
        default="planned",
        help="for braking_v<v> and column<N>: the leader's stop planned and shown 1.7 s ahead on its "
        "screen (planned, default, as the experiments' headline) or unannounced (files named "
        "<name>_unannounced)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``oisac`` console script."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "layout":
            return layout(args.mode, args.output, args.check)
        lay = load_layout_arg(getattr(args, "layout", None))
        if args.command == "frame":
            key = load_key(args.key_file)
            return frame(args.v, args.omega, args.seq, args.mode, args.output, key=key, layout=lay)
        if args.command == "decode":
            return decode(args.images, args.mode, args.camera, key=load_key(args.key_file), layout=lay)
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
                layout=lay,
            )
        if args.command == "experiments":
            return experiments(
                args.out, args.quick, args.workers, None, args.scheduler, args.resume, args.trials, lay
            )
        if args.command in ("tx", "rx"):
            from oisac.cli import live

            key = load_key(args.key_file)
            if args.command == "tx":
                return live.tx(args.mode, args.udp, args.windowed, key=key, layout=lay)
            return live.rx(args.source, args.mode, args.camera_info, args.frames, key=key, layout=lay)
        if args.command == "export-bag":
            return _export_bag(args.log, args.out, args.output, args.ros2, args.storage)
        if args.command == "ros-sim":
            return ros_sim(args.scenario, args.follower, speed=args.speed)
        if args.command == "run":
            if COLUMN_NAME.fullmatch(args.scenario):
                return run_column(
                    args.scenario,
                    args.out,
                    args.seed,
                    args.column_design,
                    layout=lay,
                    stop=args.stop,
                    time_gap=args.time_gap,
                )
            return run(
                args.scenario,
                args.follower,
                args.out,
                args.seed,
                args.video,
                robot=args.robot,
                layout=lay,
                stop=args.stop,
                calibrate=not args.no_calibration,
            )
        if args.command == "tune-ekf":
            return tune_ekf(args.out, args.workers, scheduler=args.scheduler)
        if args.command == "design":
            from oisac.cli.design import design

            return design(
                args.screen,
                args.camera,
                args.out,
                args.seed,
                args.workers,
                scheduler=args.scheduler,
                resume=args.resume,
                frames=args.frames,
                screen_frames=args.screen_frames,
                finalists=args.finalists,
            )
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
