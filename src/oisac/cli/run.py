"""``oisac run`` (one scenario in the closed loop, its log and headline figure) and ``oisac tune-ekf``."""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np

from oisac.cli.checks import MAX_SEED, LazyBar, check_int, output_dir, output_file
from oisac.control.column import TIME_GAP
from oisac.control.preview import PLAN_HORIZON
from oisac.errors import InputError, OisacError
from oisac.link.layout import ScreenLayout
from oisac.link.receiver import RxResult

__all__ = ["resolve_scenario", "run", "run_column", "run_summary", "tune_ekf"]

_FILE_STEM = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]*")
COLUMN_NAME = re.compile(r"column(\d+)")  # ``oisac run column5``: a braking column of 5 robots


def run_column(
    name: str,
    out_dir: Path,
    seed: int | None = None,
    design: str = "leader",
    out: TextIO | None = None,
    layout: ScreenLayout | None = None,
    stop: str = "planned",
    time_gap: float | None = None,
) -> int:
    """``oisac run column<N>``: a column of N robots (3 to 6) braking from 0.3 m/s.

    ``time_gap``: every follower's, s (:attr:`~oisac.control.column.ColumnParams.time_gap`;
    None: :data:`~oisac.control.column.TIME_GAP`; 0: the paper's constant distance).

    ``stop``: ``planned`` (the leader's screen shows the stop :data:`PLAN_HORIZON` s ahead) or
    ``unannounced`` (the file is then ``<name>_unannounced_<design>.json``).

    Writes ``<name>_<design>.json``: per follower (``followers``: ``index``, ``eps_x_max_abs``,
    ``eps_y_max_abs``, ``peak_m``, ``rms_m``, ``braking_m``, ``min_gap_m``), the string-stability
    ratios and ``string_ratio_max`` (ground truth; see :mod:`oisac.experiments.column`), and
    prints it as one line of JSON. ``layout``: every screen's layout (None: the built-in one).
    """
    out = out or sys.stdout
    from oisac.experiments.column import DESIGNS, column_braking
    from oisac.experiments.report import json_ready

    match = COLUMN_NAME.fullmatch(name)
    robots = int(match.group(1)) if match else -1
    if not 3 <= robots <= 6:
        raise InputError(f"a column is column3 to column6 (robots, the leader included), got {name!r}")
    if design not in DESIGNS:
        raise InputError(f"--column-design must be one of {', '.join(DESIGNS)}, got {design!r}")
    horizon = _horizon(stop)
    if seed is not None:
        check_int(seed, "--seed", 0, MAX_SEED)
    output_dir(out_dir)
    if not horizon:
        name = f"{name}_unannounced"
    try:
        summary = column_braking(
            robots,
            design,
            1001 if seed is None else seed,
            layout=layout,
            plan_horizon=horizon,
            time_gap=TIME_GAP if time_gap is None else time_gap,
        )
        summary["stop"] = stop
        info = dict(json_ready(summary))
    except KeyboardInterrupt:
        print("interrupted; a column run keeps nothing until it ends", file=sys.stderr)
        return 130
    path = out_dir / f"{name}_{design}.json"
    try:
        path.write_text(json.dumps(info, indent=1, allow_nan=False))
    except OSError as err:
        raise OisacError(f"cannot write {path}: {err.strerror or err}") from None
    print(json.dumps(info, allow_nan=False), file=out)
    return 0


STOPS = ("planned", "unannounced")


def _horizon(stop: str) -> float:
    """The plan horizon of a braking trial whose stop is ``stop`` (planned or unannounced)."""
    if stop not in STOPS:
        raise InputError(f"--stop must be one of {', '.join(STOPS)}, got {stop!r}")
    return PLAN_HORIZON if stop == "planned" else 0.0


def resolve_scenario(name: str, stop: str = "planned") -> Any:
    """A built-in scenario, ``braking_v<v>`` (the experiments' braking trial at v m/s), or a TOML file.

    ``stop``: a ``braking_v<v>`` trial's stop is planned (shown :data:`PLAN_HORIZON` s ahead) or
    unannounced (named ``braking_v<v>_unannounced``).

    Raises:
        InputError: A ``braking_v<v>`` speed out of range.
        ConfigError: The TOML file cannot be read or is invalid.
    """
    from oisac.experiments import formation as fm
    from oisac.sim.scenario import builtin_scenarios, load_scenario

    known = builtin_scenarios()
    if name in known:
        return known[name]
    if name.startswith("braking_v"):
        try:
            level = float(name.removeprefix("braking_v"))
        except ValueError:
            level = math.nan
        if not 0.0 < level <= 0.6:
            raise InputError(f"braking_v<v> needs a leader speed 0 < v <= 0.6 m/s, got {name!r}")
        horizon = _horizon(stop)
        sc = fm.braking_scenario(level, plan_horizon=horizon)
        return sc if horizon else sc.with_(name=f"{sc.name}_unannounced")
    if not name.endswith(".toml") and "/" not in name and not Path(name).exists():
        names = ", ".join(sorted(known))
        raise InputError(f"no scenario {name!r}: a built-in one ({names}, braking_v<v>) or a .toml file")
    return load_scenario(name)


def _is_braking(sc: Any) -> bool:
    segs = sc.segments
    return len(segs) >= 2 and segs[-1].v == 0.0 and segs[-2].v > 0.0


def run_summary(log: Any, settle: float = 20.0) -> dict[str, Any]:
    """What ``oisac run`` prints: the scenario's headline figure and the run's summary (valid JSON).

    A braking scenario (its last segment stops the leader) reports ``braking_distance_m``
    (and the standing offset before braking); every run reports the steady formation errors
    after ``settle`` s (or after half the run if shorter), None where fewer than two control
    steps remain (no statistics over one sample).
    """
    from oisac.experiments import formation as fm
    from oisac.experiments.report import json_ready
    from oisac.sim.runner import summary

    info: dict[str, Any] = {"scenario": log.scenario.name, "follower": log.follower}
    if not log.rows:
        return dict(json_ready(info))
    duration = float(log.rows[-1]["t"])
    after = settle if settle < duration else duration / 2
    if _is_braking(log.scenario):
        info["headline"] = {
            "braking_distance_m": fm.braking_distance(log),
            "offset_before_braking_m": fm.braking_offset(log),
        }
    rest = summary(log, after)
    if sum(1 for r in log.rows if r["t"] >= after) < 2:
        rest = {k: (None if k.startswith("eps_") else v) for k, v in rest.items()}
    rest["settle_s"] = after
    info.update({k: v for k, v in rest.items() if k not in info})
    if "headline" not in info:
        info["headline"] = {k: info.get(k) for k in ("eps_x_max_abs", "eps_y_max_abs", "eps_gamma_max_abs")}
    info["robot"] = log.robot.name if log.robot is not None else None
    if log.ekf_settings is not None:
        from dataclasses import asdict

        info["ekf_settings"] = asdict(log.ekf_settings)
    return dict(json_ready(info))


def run(
    scenario: str,
    follower: str,
    out_dir: Path,
    seed: int | None = None,
    video: Path | None = None,
    out: TextIO | None = None,
    robot: str = "turtlebot2",
    layout: ScreenLayout | None = None,
    stop: str = "planned",
    calibrate: bool = True,
) -> int:
    """Run one scenario (a TOML file, a built-in name or ``braking_v<v>``) and write its log.

    Writes ``<name>_<follower>.csv`` (10 Hz: truth, measurements, packets, commands),
    ``<name>_<follower>_frames.csv``, ``<name>_<follower>.json`` (summary) and
    ``<name>_<follower>.mcap`` (for Foxglove: every decoded camera frame with its detections,
    the poses, commands, packets, formation error and diagnostics; see :mod:`oisac.logs`,
    written as the run goes), and with ``video`` an MP4 of the follower's camera with the
    detected points drawn. ``layout`` is every screen's layout (None: the built-in one). The EKF follower
    uses the tuned settings (``oisac tune-ekf``) and every camera frame. With ``calibrate``
    the ``oisac`` and ``ekf`` followers first estimate their camera's yaw on the calibration
    drive with the same seed, as in the experiments
    (:mod:`oisac.experiments.camera_calibration`). Prints the summary, with the scenario's
    headline figure, as one line of JSON.
    """
    out = out or sys.stdout
    from oisac.experiments import ekf_tuning as et
    from oisac.experiments.camera_calibration import calibrated
    from oisac.experiments.report import write_log_csv
    from oisac.logs.draw import annotate
    from oisac.logs.mcap_log import McapLog
    from oisac.sim.robot import RobotModel
    from oisac.sim.runner import RunLog, simulate

    models = {"turtlebot2": RobotModel.turtlebot2, "ideal": RobotModel.ideal}
    if robot not in models:
        raise InputError(f"--robot must be one of {', '.join(models)}, got {robot!r}")
    if seed is not None:
        check_int(seed, "--seed", 0, MAX_SEED)
    sc = resolve_scenario(scenario, stop)
    if calibrate:
        sc = calibrated(sc, follower, sc.seed if seed is None else seed, models[robot]())
    ekf = et.tuned_ekf() if follower == "ekf" else None
    output_dir(out_dir)
    stem = f"{sc.name}_{follower}"  # names keep their dots (braking_v0.3_oisac.csv)
    if not _FILE_STEM.fullmatch(stem):  # a scenario built in code, not parsed from a file
        raise InputError(f"scenario name {sc.name[:80]!r} is not a plain file name")
    writer = None
    if video is not None:
        output_file(video, "--video")
        fourcc = cv2.VideoWriter.fourcc(*"mp4v")
        writer = cv2.VideoWriter(str(video), fourcc, sc.camera.fps, (640, 480))
        if not writer.isOpened():
            raise OisacError(f"cannot write video {video}")
    log = RunLog(sc, follower)
    mcap_path = out_dir / f"{stem}.mcap"
    meta = {"scenario": sc.name, "follower": follower, "robot": robot, "seed": str(seed)}
    try:
        mcap = McapLog(mcap_path, meta)
    except OSError as err:
        if writer is not None:
            writer.release()
        raise OisacError(f"cannot write {mcap_path}: {err.strerror or err}") from None

    def hook(t: float, image: np.ndarray, result: RxResult) -> None:
        mcap.add_rows(log.rows)  # the control steps so far, then the frame: the file in time order
        mcap.add_frame(t, image, result, log.frames[-1] if log.frames else None)
        if writer is not None:
            writer.write(annotate(t, image, result))

    try:
        log = simulate(
            sc,
            follower,
            ekf_settings=ekf,
            seed=seed,
            all_frames=video is not None or follower == "ekf",
            frame_hook=hook,
            log=log,
            robot=models[robot](),
            layout=layout,
        )
    except KeyboardInterrupt:
        print("interrupted; writing the log so far", file=sys.stderr)
        return_code = 130
    else:
        return_code = 0
    finally:
        if writer is not None:
            writer.release()
        try:
            mcap.add_rows(log.rows)
        finally:
            mcap.close()
    info = run_summary(log)
    try:
        write_log_csv(log, out_dir / f"{stem}.csv")
        with open(out_dir / f"{stem}_frames.csv", "w") as fh:
            if log.frames:
                fh.write(",".join(log.frames[0]) + "\n")
                for fr in log.frames:
                    fh.write(",".join(f"{v:.6g}" for v in fr.values()) + "\n")
        (out_dir / f"{stem}.json").write_text(json.dumps(info, indent=1, allow_nan=False))
    except OSError as err:
        raise OisacError(f"cannot write the run's files in {out_dir}: {err.strerror or err}") from None
    print(json.dumps(info, allow_nan=False), file=out)
    return return_code


def tune_ekf(
    out_path: Path | None, workers: int, out: TextIO | None = None, scheduler: str | None = None
) -> int:
    """Tune the EKF follower (off the test set) and write the settings file the others read.

    The grid's runs go through the sweep engine: ``workers`` local processes, or the Dask
    cluster at ``scheduler`` (see :mod:`oisac.experiments.sweep`).
    """
    out = out or sys.stdout
    from oisac.experiments import ekf_tuning as et
    from oisac.experiments import formation as fm
    from oisac.experiments.sweep import Sweep

    check_int(workers, "--workers", 1, 1024)
    engine = Sweep.from_args(workers, scheduler)
    from oisac.estimation.tuned import tuned_path

    output_file(out_path or tuned_path(), "--out")
    n = len(et.ekf_grid()) * (
        len(et.TUNE_SCENARIOS) * len(et.TUNE_SEEDS) + len(fm.BRAKING_LEVELS) * len(et.BEST_ON_TEST_SEEDS)
    )
    with engine, LazyBar(total=n, desc="EKF tuning", unit="run") as bar:
        print(engine.describe(), file=sys.stderr)
        try:
            doc = et.write_tuned_ekf(out_path, workers=engine, progress=bar.update)
        except OSError as err:
            raise OisacError(f"cannot write {out_path}: {err.strerror or err}") from None
    print(
        json.dumps({"tuned": doc["tuned"], "best_on_test": doc.get("best_on_test")}, allow_nan=False),
        file=out,
    )
    return 0
