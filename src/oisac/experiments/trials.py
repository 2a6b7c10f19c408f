"""Monte Carlo trials of the experiments (``oisac experiments --trials N``) on the sweep engine.

Each trial of a scenario is a physically random run: its seed draws the robots' calibration,
latency jitter, slip, initial placement and (braking) the braking instant. Trial 0 is the
scenario's own seed, the run the report has always shown; trial ``k`` > 0 has the seed
:func:`trial_seed`. Braking trials keep their seeds ``BRAKING_SEED0 + k``.

A set of trials is summarised by its mean, sample standard deviation and the 95% confidence
interval of the mean from Student's t distribution (``mean +- t(0.975, n - 1) * std / sqrt(n)``):
where the mean of many more trials would lie, not where single trials fall.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from oisac.experiments import formation as fm
from oisac.experiments.sweep import ResultStore, Sweep, Task, engine_for, task_key
from oisac.sim.robot import RobotModel
from oisac.sim.runner import steady_errors
from oisac.sim.scenario import Scenario

__all__ = [
    "INTERVAL",
    "SCENARIO_METRICS",
    "braking_intervals",
    "interval",
    "scenario_numbers",
    "scenario_trials",
    "t_quantile",
    "trial_seed",
]

#: What the ``ci95`` of every summary is, in words (also written into metrics.json).
INTERVAL = "95% confidence interval of the mean, Student t with n - 1 degrees of freedom"
#: The steady errors summarised per scenario and follower.
SCENARIO_METRICS = ("eps_x_rms", "eps_y_rms", "eps_gamma_rms", "eps_x_max_abs", "eps_y_max_abs")


def trial_seed(base: int, k: int) -> int:
    """The seed of trial ``k`` of a scenario whose own seed is ``base`` (trial 0: ``base``)."""
    if k == 0:
        return base
    return int(np.random.SeedSequence([base, k]).generate_state(1)[0]) & 0x7FFFFFFF


def t_quantile(p: float, dof: int) -> float:
    """The ``p`` quantile of Student's t distribution with ``dof`` degrees of freedom."""
    from scipy.stats import t

    return float(t.ppf(p, dof))


def interval(values: Sequence[float]) -> dict[str, Any]:
    """``n``, ``mean``, ``std`` (sample, n - 1) and ``ci95`` ``[lo, hi]`` of the mean.

    ``std`` and ``ci95`` are None below two finite values.
    """
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    n = int(x.size)
    mean = float(x.mean()) if n else None
    if n < 2 or mean is None:
        return {"n": n, "mean": mean, "std": None, "ci95": None}
    std = float(x.std(ddof=1))
    half = t_quantile(0.975, n - 1) * std / math.sqrt(n)
    return {"n": n, "mean": mean, "std": std, "ci95": [mean - half, mean + half]}


def scenario_numbers(job: fm.Job, robot: RobotModel | None, settle: float) -> dict[str, float]:
    """One trial run, reduced where it ran: its steady errors after ``settle`` s (m, rad)."""
    return steady_errors(fm.run_job(job, robot), settle)


def scenario_trials(
    scenarios: dict[str, tuple[Scenario, float]],
    followers: Sequence[str],
    ekf: Any,
    trials: int,
    workers: int | Sweep = 1,
    progress: Callable[[int], object] | None = None,
    store: ResultStore | None = None,
    first: Mapping[tuple[str, str], dict[str, float]] | None = None,
) -> dict[str, Any]:
    """``trials`` runs of every scenario for every follower, summarised.

    Args:
        scenarios: Name -> (scenario, settle time in s after which its errors count).
        followers: The followers (``ekf`` gets ``ekf``'s settings).
        ekf: The EKF follower's settings.
        trials: Trials per scenario and follower (seeds :func:`trial_seed` 0 ... trials - 1).
        workers: Local worker processes, or a running sweep engine.
        progress: Called with 1 per finished run.
        store: Where each finished trial is kept (and looked for first, when resuming).
        first: The :func:`scenario_numbers` of trial 0 by ``(scenario, follower)``, where they
            were measured already (those runs are not repeated).

    Returns:
        ``{scenario: {"settle_s", "seeds", follower: {metric: interval(...)}}}``.
    """
    tasks: list[Task] = []
    where: list[tuple[str, str]] = []
    numbers0: list[dict[str, float]] = []
    where0: list[tuple[str, str]] = []
    for name, (sc, settle) in scenarios.items():
        for f in followers:
            if first is not None:
                numbers0.append(first[(name, f)])
                where0.append((name, f))
            for k in range(0 if first is None else 1, trials):
                job: fm.Job = (sc, f, ekf if f == "ekf" else None, trial_seed(sc.seed, k))
                cost = sc.duration * (3.0 if f == "ekf" else 1.0)
                key = task_key(scenario_numbers, job, None, settle)
                tasks.append(Task(key, scenario_numbers, (job, None, settle), cost=cost))
                where.append((name, f))
    step = None if progress is None else (lambda _i, _v: progress(1))
    with engine_for(workers) as engine:
        numbers = numbers0 + engine.run(tasks, store, step)
    where = where0 + where
    out: dict[str, Any] = {}
    for name, (sc, settle) in scenarios.items():
        entry: dict[str, Any] = {"settle_s": settle, "seeds": [trial_seed(sc.seed, k) for k in range(trials)]}
        for f in followers:
            got = [n for n, w in zip(numbers, where, strict=True) if w == (name, f)]
            entry[f] = {m: interval([g[m] for g in got]) for m in SCENARIO_METRICS}
        out[name] = entry
    return out


def braking_intervals(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per leader speed and follower: the braking distance's :func:`interval` over the trials (m)."""
    rows = []
    for v in sorted({r["v_l"] for r in runs}):
        row: dict[str, Any] = {"v_l": v}
        for f in dict.fromkeys(r["follower"] for r in runs):
            d = [r["braking_distance_m"] for r in runs if r["v_l"] == v and r["follower"] == f]
            row[f] = interval(d)
        rows.append(row)
    return rows
