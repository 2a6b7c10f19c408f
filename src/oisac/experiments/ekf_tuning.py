"""Tuning the EKF benchmark fairly: on scenarios and seeds that are not the test set.

The tuned settings are written to ``oisac/scenarios/ekf_tuned.json`` (``oisac tune-ekf``) and read
by the experiments and ``oisac run --follower ekf``; the setting best on the test braking trials
themselves is kept beside them, labelled as such.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from oisac.estimation.leader import LeaderEkfSettings
from oisac.estimation.tuned import best_on_test_ekf, load_tuned, tuned_ekf, tuned_path
from oisac.experiments.formation import (
    BRAKING_LEVELS,
    BRAKING_SEED0,
    Job,
    braking_distance,
    braking_scenario,
    run_many,
)
from oisac.experiments.sweep import Sweep
from oisac.sim.robot import RobotModel
from oisac.sim.runner import RunLog
from oisac.sim.scenario import builtin_scenarios

__all__ = [
    "TUNE_SCENARIOS",
    "TUNE_SEEDS",
    "best_on_test_ekf",
    "ekf_grid",
    "tune_ekf",
    "tuned_ekf",
    "tuned_ekf_document",
    "write_tuned_ekf",
]

EKF_GRID_Q = (1e-2, 3e-2, 1e-1, 3e-1, 1.0)  # q_v = q_omega candidates, (m/s^2)^2/Hz and (rad/s^2)^2/Hz
EKF_GRID_R = ((0.002, 0.005), (0.005, 0.01), (0.02, 0.04))  # (r_xy m, r_gamma rad) candidates
TUNE_SCENARIOS = ("tune_speeds", "tune_arc")  # holdable set-points, not in the test set
TUNE_SEEDS = (2000, 2001)  # distinct from every test trial's seed
BEST_ON_TEST_SEEDS = (BRAKING_SEED0, BRAKING_SEED0 + 1)  # test trials, for the labelled best-on-test


def ekf_grid() -> list[LeaderEkfSettings]:
    """The EKF settings the tuning tries: q (= q_v = q_omega) by (r_xy, r_gamma)."""
    return [
        LeaderEkfSettings(q_v=q, q_omega=q, r_xy=r_xy, r_gamma=r_g)
        for q in EKF_GRID_Q
        for r_xy, r_g in EKF_GRID_R
    ]


def decel_shortfalls(log: RunLog, window: float = 4.0) -> list[float]:
    """Braking-like score of a run: the largest shortfall per slow-down of the leader.

    For each segment slower than the one before: the largest shortfall of the true x below its
    set-point within ``window`` s after the segment starts (m).
    """
    t = log.column("t")
    short = log.column("x_bar") - log.column("x")
    out = []
    start = 0.0
    for prev, seg in itertools.pairwise(log.scenario.segments):
        start += prev.duration
        if seg.v < prev.v - 1e-9:
            sel = (t >= start) & (t <= start + window)
            if sel.any():
                out.append(float(max(0.0, short[sel].max())))
    return out


def tuning_cost(log: RunLog, skip: float = 3.0) -> dict[str, float]:
    """What a tuning run scores: tracking error and braking-like shortfall.

    ``rms``: RMS of eps_x plus eps_y (m) plus eps_gamma (rad) after ``skip`` s;
    ``decel_shortfall``: mean of :func:`decel_shortfalls` (m); ``cost``: their sum.
    """
    sel = log.column("t") >= skip
    rms = sum(float(np.sqrt(np.mean(log.column(c)[sel] ** 2))) for c in ("eps_x", "eps_y", "eps_gamma"))
    dec = decel_shortfalls(log)
    decel = float(np.mean(dec)) if dec else 0.0
    return {"rms": rms, "decel_shortfall": decel, "cost": rms + decel}


def _settings_dict(s: LeaderEkfSettings) -> dict[str, float]:
    return {k: float(v) for k, v in asdict(s).items()}


def tune_ekf(
    workers: int | Sweep = 1,
    progress: Callable[[int], object] | None = None,
    robot: RobotModel | None = None,
    *,
    best_on_test: bool = True,
) -> dict[str, Any]:
    """Grid search of the EKF follower's noise settings (the contents of ``ekf_tuned.json``).

    ``tuned``: the grid point with the lowest mean :func:`tuning_cost` over the tuning
    scenarios (``TUNE_SCENARIOS``, holdable set-points, not in the test set) and the tuning
    seeds (``TUNE_SEEDS``, distinct from the test trials). ``best_on_test`` (labelled as such,
    not a fair benchmark): the grid point with the shortest mean braking distance over every
    braking level of the test scenarios, on two of the test trials (``BEST_ON_TEST_SEEDS``).

    Returns:
        A JSON-ready dict: ``tuned`` and ``best_on_test`` settings, the grid rows, how each was
        chosen.
    """
    scenarios = builtin_scenarios()
    grid = ekf_grid()
    jobs: list[Job] = [
        (scenarios[name], "ekf", g, seed) for g in grid for name in TUNE_SCENARIOS for seed in TUNE_SEEDS
    ]
    per = len(TUNE_SCENARIOS) * len(TUNE_SEEDS)
    if best_on_test:
        jobs += [
            (braking_scenario(v), "ekf", g, seed)
            for g in grid
            for v in BRAKING_LEVELS
            for seed in BEST_ON_TEST_SEEDS
        ]
    logs = run_many(jobs, workers, progress, robot)
    rows = []
    n_tune = len(grid) * per
    per_test = len(BRAKING_LEVELS) * len(BEST_ON_TEST_SEEDS)
    for k, g in enumerate(grid):
        costs = [tuning_cost(log) for log in logs[k * per : (k + 1) * per]]
        row: dict[str, Any] = {
            **_settings_dict(g),
            "tuning_rms": float(np.mean([c["rms"] for c in costs])),
            "tuning_decel_shortfall_m": float(np.mean([c["decel_shortfall"] for c in costs])),
            "tuning_cost": float(np.mean([c["cost"] for c in costs])),
        }
        if best_on_test:
            test_logs = logs[n_tune + k * per_test : n_tune + (k + 1) * per_test]
            row["test_braking_mean_m"] = float(np.mean([braking_distance(log) for log in test_logs]))
        rows.append(row)
    tuned = grid[int(np.argmin([r["tuning_cost"] for r in rows]))]
    out: dict[str, Any] = {
        "tuned": _settings_dict(tuned),
        "tuned_chosen_by": (
            f"lowest mean tuning cost (RMS eps_x + eps_y + eps_gamma after 3 s, plus the mean shortfall "
            f"after each slow-down of the leader) over {', '.join(TUNE_SCENARIOS)} x seeds "
            f"{', '.join(map(str, TUNE_SEEDS))}; every camera frame, Kobuki odometry"
        ),
        "robot_model": (robot or RobotModel.turtlebot2()).name,
        "grid": rows,
    }
    if best_on_test:
        best = grid[int(np.argmin([r["test_braking_mean_m"] for r in rows]))]
        out["best_on_test"] = _settings_dict(best)
        out["best_on_test_chosen_by"] = (
            "ON THE TEST SCENARIOS (not a fair benchmark): shortest mean braking distance over the braking "
            f"levels {', '.join(f'{v:g}' for v in BRAKING_LEVELS)} m/s, test seeds "
            f"{', '.join(map(str, BEST_ON_TEST_SEEDS))}"
        )
    return out


def write_tuned_ekf(
    path: Path | None = None, workers: int | Sweep = 1, progress: Callable[[int], object] | None = None
) -> dict[str, Any]:
    """Run :func:`tune_ekf` and write its result (default: the package's ``ekf_tuned.json``)."""
    doc = tune_ekf(workers, progress)
    target = path or tuned_path()
    target.write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def tuned_ekf_document(path: Path | None = None) -> dict[str, Any]:
    """The whole tuned-settings file (settings, grid, how each was chosen)."""
    return load_tuned(path)
