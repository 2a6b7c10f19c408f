"""The paper's formation experiments in the closed-loop simulator, the followers side by side.

Each function runs scenarios through :func:`oisac.sim.runner.simulate` and reduces the logs to
the numbers SPEC defines (formation error from ground truth, braking distance, information
age, display delay).

The EKF benchmark is tuned in :mod:`oisac.experiments.ekf_tuning` (``oisac tune-ekf``) on
scenarios that are not in the test set and whose set-points can be held.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from oisac.control.preview import PLAN_HORIZON
from oisac.estimation.leader import LeaderEkfSettings
from oisac.experiments.camera_calibration import calibrated
from oisac.experiments.sweep import ResultStore, Sweep, Task, engine_for, task_key
from oisac.sim.display import DisplayPipeline, DisplaySettings
from oisac.sim.robot import RobotModel
from oisac.sim.runner import RunLog, simulate, steady_errors
from oisac.sim.scenario import Fault, Scenario, Segment, builtin_scenarios

__all__ = [
    "FAULT_CASES",
    "FOLLOWERS",
    "PAPER_TABLE_III",
    "braking_distance",
    "braking_scenario",
    "braking_sweep",
    "display_delay_table",
    "fault_table",
    "information_age",
    "run_job",
    "run_jobs",
    "run_many",
    "segment_errors",
    "steady_errors",
]

PAPER_TABLE_III = {1: 0.06, 10: 0.67, 20: 1.38, 30: 2.03, 40: 2.55, 50: 3.21}
BRAKING_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
BRAKING_DRIVE_S, BRAKING_STOP_S = 4.0, 4.0  # s, driving in formation, then braking to a stop
BRAKING_SEED0 = 1000  # test trials of the braking sweep: seeds 1000, 1001, ...
FOLLOWERS = ("oisac", "paper", "ekf")


def segment_errors(log: RunLog, skip: float = 0.0) -> list[dict[str, float]]:
    """RMS of the true formation error per leader segment (first ``skip`` seconds left out)."""
    t = log.column("t")
    start = 0.0
    out = []
    for k, seg in enumerate(log.scenario.segments):
        end = start + seg.duration
        sel = (t >= start + (skip if k == 0 else 0.0)) & (t < end)
        row: dict[str, float] = {"segment": k, "start": start, "end": end}
        for name in ("eps_x", "eps_y", "eps_gamma"):
            col = log.column(name)[sel]
            row[f"{name}_rms"] = float(np.sqrt(np.mean(col**2))) if col.size else math.nan
        out.append(row)
        start = end
    return out


def braking_distance(log: RunLog) -> float:
    """Largest shortfall of the true x below its set-point after the leader's braking moment.

    The braking moment is the start of the last segment (the leader's command drops to 0).
    """
    t = log.column("t")
    t_brake = sum(seg.duration for seg in log.scenario.segments[:-1])
    sel = t >= t_brake
    shortfall = log.column("x_bar")[sel] - log.column("x")[sel]
    return float(max(0.0, shortfall.max()))


def information_age(log: RunLog, column: str = "v_hat") -> list[float]:
    """Seconds from each change of the leader's command to the first control step using it.

    The leader starts changing its velocity at the segment boundary; a control step "uses"
    the change when the follower's leader velocity (``v_hat`` or ``omega_hat``) has moved
    by more than a quarter of the change towards the new value. The resolution is the
    control period (0.1 s).
    """
    t = log.column("t")
    used = log.column(column)
    ages = []
    start = 0.0
    for prev, seg in itertools.pairwise(log.scenario.segments):
        start += prev.duration
        old = prev.v if column == "v_hat" else prev.omega
        new = seg.v if column == "v_hat" else seg.omega
        if abs(new - old) < 1e-9 or start > t[-1]:
            continue
        seen = np.nonzero((t >= start) & (np.sign(new - old) * (used - old) > 0.25 * abs(new - old)))[0]
        ages.append(round(float(t[seen[0]] - start), 3) if seen.size else math.inf)
    return ages


def display_delay_table(
    queue_sizes: Sequence[int] = (1, 10, 20, 30, 40, 50), seconds: float = 120.0
) -> list[dict[str, float]]:
    """Mean display delay against queue size (paper Table III: f_pub 20 Hz, T_tx 60 ms)."""
    rows = []
    for n in queue_sizes:
        settings = DisplaySettings(f_pub=20.0, t_tx=0.060, queue_size=n)
        pipe = DisplayPipeline(settings)
        for k in range(int(seconds * settings.f_pub)):
            pipe.publish(k / settings.f_pub, 0.0, 0.0)
        delays = np.array(pipe.delays[len(pipe.delays) // 4 :])
        paper = PAPER_TABLE_III.get(n)
        rows.append(
            {
                "queue_size": n,
                "mean_delay_s": float(delays.mean()),
                "p95_delay_s": float(np.percentile(delays, 95)),
                "paper_s": math.nan if paper is None else paper,
                "rel_diff": math.nan if paper is None else float(delays.mean() / paper - 1),
            }
        )
    return rows


def _largest_shortfall(log: RunLog) -> float:
    """Largest (signed) x_bar - x after the braking moment: :func:`braking_distance` before flooring."""
    t = log.column("t")
    t_brake = sum(seg.duration for seg in log.scenario.segments[:-1])
    sel = t >= t_brake
    return float((log.column("x_bar")[sel] - log.column("x")[sel]).max())


def braking_offset(log: RunLog, window: float = 2.0) -> float:
    """Mean shortfall of x below its set-point over ``window`` s before braking (the standing bias).

    With calibration errors the follower holds its formation a little off the set-point; this
    part of :func:`braking_distance` is there before the leader brakes.
    """
    t = log.column("t")
    t_brake = sum(seg.duration for seg in log.scenario.segments[:-1])
    sel = (t >= t_brake - window) & (t < t_brake)
    return float(np.mean(log.column("x_bar")[sel] - log.column("x")[sel])) if sel.any() else math.nan


def braking_scenario(v: float, base: Scenario | None = None, plan_horizon: float = 0.0) -> Scenario:
    """A braking trial at leader speed ``v`` (m/s): in formation at the start, then a stop.

    Both robots start driving at ``v`` with the follower at the set-point (the paper's trials
    drive "until the formation stabilizes"), drive ``BRAKING_DRIVE_S`` s, and the leader brakes
    at 0.5 m/s^2 to a stop held for ``BRAKING_STOP_S`` s. Named ``braking_v<v>``. With a
    ``plan_horizon`` (s) the leader's screen shows its planned stop that long ahead (a stop its
    planner scheduled, :mod:`oisac.control.preview`); with 0 the stop comes unannounced.
    """
    base = base or builtin_scenarios()["braking"]
    s_bar = base.segments[0].s_bar
    return base.with_(
        name=f"braking_v{v:g}",
        duration=BRAKING_DRIVE_S + BRAKING_STOP_S,
        s0=s_bar,
        start="formation",
        segments=(Segment(BRAKING_DRIVE_S, v, 0.0, s_bar), Segment(BRAKING_STOP_S, 0.0, 0.0, s_bar)),
        plan_horizon=plan_horizon,
    )


def braking_variants(v: float) -> list[tuple[str, Scenario, str]]:
    """The followers of a braking level: ``(label, scenario, follower kind)``.

    ``oisac``: a planned stop, shown :data:`~oisac.control.preview.PLAN_HORIZON` s ahead;
    ``oisac_unplanned``: the same follower, the stop unannounced (it learns of it from the
    leader's acceleration state and velocity); ``oisac_command``: unannounced and without
    prediction (the leader's velocity command alone). ``paper`` and ``ekf``: the planned stop's
    scenario (neither reads plans: the paper's link cannot carry them, the EKF reads no packets).
    """
    planned = braking_scenario(v, plan_horizon=PLAN_HORIZON)
    unplanned = braking_scenario(v)
    return [
        ("oisac", planned, "oisac"),
        ("oisac_unplanned", unplanned, "oisac"),
        ("oisac_command", unplanned.with_(follower={"predict": False}), "oisac"),
        ("paper", planned, "paper"),
        ("ekf", planned, "ekf"),
    ]


Job = tuple[Scenario, str, LeaderEkfSettings | None, int]


def run_job(args: Job, robot: RobotModel | None = None) -> RunLog:
    """One simulation of a job ``(scenario, follower, EKF settings or None, seed)``."""
    scenario, follower, ekf, seed = args
    scenario = calibrated(scenario, follower, seed, robot)  # the trial's robot calibrates first
    # the EKF updates on every camera frame (the others act on the newest one per step)
    return simulate(
        scenario, follower, ekf_settings=ekf, seed=seed, robot=robot, all_frames=follower == "ekf"
    )


_run = run_job  # the name the tests know


def braking_numbers(job: Job, robot: RobotModel | None = None) -> dict[str, float]:
    """One braking trial, reduced where it ran: braking distance, standing offset, what braking adds (m)."""
    log = run_job(job, robot)
    offset = braking_offset(log)
    return {
        "braking_distance_m": braking_distance(log),
        "offset_m": offset,
        "beyond_offset_m": max(0.0, _largest_shortfall(log) - offset),
    }


def job_task(fn: Callable[[Job, RobotModel | None], Any], job: Job, robot: RobotModel | None) -> Task:
    """The sweep task ``fn(job, robot)``; its cost is the scenario's duration (three times for the EKF)."""
    scenario, follower = job[0], job[1]
    cost = scenario.duration * (3.0 if follower == "ekf" else 1.0)  # the EKF renders every frame
    return Task(task_key(fn, job, robot), fn, (job, robot), cost=cost)


def run_jobs(
    fn: Callable[[Job, RobotModel | None], Any],
    jobs: Sequence[Job],
    workers: int | Sweep = 1,
    progress: Callable[[int], object] | None = None,
    robot: RobotModel | None = None,
    store: ResultStore | None = None,
) -> list[Any]:
    """``fn(job, robot)`` for every job on the sweep engine; results in job order."""
    tasks = [job_task(fn, job, robot) for job in jobs]
    step = None if progress is None else (lambda _i, _v: progress(1))
    with engine_for(workers) as engine:
        return engine.run(tasks, store, step)


def run_many(
    jobs: Sequence[Job],
    workers: int | Sweep = 1,
    progress: Callable[[int], object] | None = None,
    robot: RobotModel | None = None,
    store: ResultStore | None = None,
) -> list[RunLog]:
    """Run simulations on the sweep engine (``workers`` local processes, or a running engine).

    Each job's seed draws the trial's physical randomness from ``robot`` (the Turtlebot2
    model if None): braking instant, initial offset, latency jitter, slip, calibration. The
    logs come back in job order; with a ``store`` each is kept as it finishes.
    """
    return run_jobs(run_job, jobs, workers, progress, robot, store)


FAULT_CASES: tuple[tuple[str, Fault], ...] = (
    ("camera dropout 0.5 s", Fault("dropout", 12.0, 0.5)),
    ("camera dropout 1 s", Fault("dropout", 12.0, 1.0)),
    ("camera dropout 2 s", Fault("dropout", 12.0, 2.0)),
    ("30% frames dropped for 4 s", Fault("frame_drop", 12.0, 4.0, 0.3)),
    ("marker B occluded 2 s", Fault("occlusion", 12.0, 2.0)),
    ("glare 2 s", Fault("glare", 12.0, 2.0, 0.3)),
    ("leader stops dead", Fault("leader_stop", 12.0)),
)
COLLISION_RADIUS = 0.2  # m, the paper's mu


def fault_row(name: str, fault: Fault, log: RunLog) -> dict[str, Any]:
    """Safety and recovery numbers of one faulted run (from ground truth)."""
    t = log.column("t")
    end = fault.start + (0.0 if fault.kind == "leader_stop" else fault.duration)
    ex, ey = np.abs(log.column("eps_x")), np.abs(log.column("eps_y"))
    during = (t >= fault.start) & (t <= end + 3.0)
    ok = (ex < 0.05) & (ey < 0.05)
    recovered = math.nan
    after = np.nonzero(t >= end)[0]
    for i in after:  # first time from which the error stays small for 2 s
        window = (t >= t[i]) & (t <= t[i] + 2.0)
        if t[i] + 2.0 <= t[-1] and ok[window].all():
            recovered = float(t[i] - end)
            break
    return {
        "fault": name,
        "follower": log.follower,
        "min_distance_m": float(log.column("distance").min()),
        "collision": bool(log.column("distance").min() < COLLISION_RADIUS),
        "max_abs_eps_x_m": float(ex[during].max()),
        "max_abs_eps_y_m": float(ey[during].max()),
        "recovery_s": recovered,
        "max_v_f": float(np.abs(log.column("v_f")).max()),
        "finite_commands": bool(
            np.isfinite(log.column("v_f")).all() and np.isfinite(log.column("omega_f")).all()
        ),
    }


def fault_table(
    ekf: LeaderEkfSettings,
    workers: int | Sweep = 1,
    progress: Callable[[int], object] | None = None,
    robot: RobotModel | None = None,
    cases: Sequence[tuple[str, Fault]] = FAULT_CASES,
    store: ResultStore | None = None,
) -> list[dict[str, Any]]:
    """The fault ``cases`` (every one by default) for oisac and the EKF on the ``faults`` scenario."""
    base = builtin_scenarios()["faults"]
    jobs = []
    names = []
    for name, fault in cases:
        sc = base.with_(name=f"faults_{fault.kind}", faults=(fault,))
        for follower in ("oisac", "ekf"):
            jobs.append((sc, follower, ekf if follower == "ekf" else None, sc.seed))
            names.append((name, fault))
    logs = run_many(jobs, workers, progress, robot, store)
    return [fault_row(name, fault, log) for (name, fault), log in zip(names, logs, strict=True)]


def braking_sweep(
    ekf: LeaderEkfSettings | dict[str, LeaderEkfSettings],
    levels: Sequence[float] = BRAKING_LEVELS,
    trials: int = 10,
    workers: int | Sweep = 1,
    progress: Callable[[int], object] | None = None,
    robot: RobotModel | None = None,
    store: ResultStore | None = None,
) -> list[dict[str, Any]]:
    """Braking distance per leader speed, ``trials`` seeds each, every follower.

    Each trial (:func:`braking_scenario`) starts in formation; its seed draws the braking
    instant, start offset, latency jitter, slip and calibration from ``robot`` (the Turtlebot2
    model if None), so the trials of a level spread.

    Args:
        ekf: The EKF settings, or several by label (e.g. ``{"ekf": tuned, "ekf_best": best}``):
            each label is an EKF follower of its own in the rows.
        levels: Leader speeds, m/s.
        trials: Seeds per level and follower (``BRAKING_SEED0``, ...).
        workers: Local worker processes, or a running sweep engine.
        progress: Called with 1 per finished run.
        robot: The physical robots (Turtlebot2 if None).
        store: Where each finished trial is kept (and looked for first, when resuming).

    Returns:
        One row per run: ``v_l``, ``follower`` (a label of :func:`braking_variants`, or an EKF
        label), ``seed``,
        ``braking_distance_m``, ``offset_m`` (:func:`braking_offset`) and ``beyond_offset_m``
        (how much further below the set-point the follower came than it stood before braking:
        what braking adds, also for a follower that trails behind a leader at its own speed cap).
    """
    ekfs = ekf if isinstance(ekf, dict) else {"ekf": ekf}
    # EKF labels with the same settings share their runs (a run is a function of its job)
    first_label: dict[LeaderEkfSettings, str] = {}
    for name, setting in ekfs.items():
        first_label.setdefault(setting, name)
    labels: list[str] = []
    jobs: list[Job] = []
    for v in levels:
        variants = braking_variants(v)
        ekf_sc = variants[-1][1]
        runs: list[tuple[str, Scenario, str, LeaderEkfSettings | None]] = [
            (label, sc, kind, None) for label, sc, kind in variants[:-1]
        ]
        runs += [(label, ekf_sc, "ekf", s) for label, s in ekfs.items() if first_label[s] == label]
        for label, sc, kind, settings in runs:
            for k in range(trials):
                jobs.append((sc, kind, settings, BRAKING_SEED0 + k))
                labels.append(label)
    numbers = run_jobs(braking_numbers, jobs, workers, progress, robot, store)
    rows = []
    for (sc, _, used, seed), label, got in zip(jobs, labels, numbers, strict=True):
        row = {"v_l": sc.segments[0].v, "follower": label, "seed": seed, **got}
        rows.append(row)
        for other, same in ekfs.items():
            if used is not None and same == used and other != label:
                rows.append({**row, "follower": other})
    return rows
