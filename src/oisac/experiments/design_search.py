"""The search of ``oisac design``: two-stage successive halving over the layout space.

A layout's range is the farthest distance of the grid (:func:`~oisac.experiments.design.distance_grid`)
at which every view angle of the stage passes (at most ``max_loss`` of the in-view frames lost
or wrong), found by bisection on the grid; the loss is taken to grow with distance, so the
range is also the least over the angles of each angle's own range.

1. Screening: every candidate (:func:`~oisac.experiments.design.candidates`) at the screening
   angles (60 deg, the hardest), ``screen_frames`` a point, bisection over the whole grid.
2. Final: the ``finalists`` best, and today's default whatever its rank, at every final angle,
   ``final_frames`` a point. The bisection starts at the screening range and gallops (steps of
   1, 2, 4, ... grid points) until it has a passing and a failing distance, then bisects.

Each round of a stage is one sweep on the engine (:mod:`oisac.experiments.sweep`): the probes
of every open bisection, each a task; tasks are kept in the store as they finish, so an
interrupted search resumes. The best layout is the finalist with the longest range (ties: the
larger margin at the first failing distance, then the default).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from oisac.core.camera import CameraIntrinsics
from oisac.experiments.design import (
    Candidate,
    DesignParams,
    Panel,
    PointCount,
    candidates,
    distance_grid,
    measure_layouts,
)
from oisac.experiments.sweep import ResultStore, Sweep, Task, engine_for, task_key
from oisac.link.layout import ScreenLayout

__all__ = ["Bisection", "DesignResult", "Finding", "Progress", "run_design"]

#: A round's progress: called with the round's name and its task count, it returns what is
#: called as each task finishes.
Progress = Callable[[str, int], Callable[[], object]]


@dataclass
class Bisection:
    """The search for one layout's range, over grid indices.

    Attributes:
        size: Points in the grid.
        guess: Where to start (None: the grid's middle, plain bisection).
        lo: The farthest index known to pass (-1: none yet).
        hi: The nearest index known to fail (``size``: none yet).
        stride: The next galloping step.
        probes: Every probe: ``(grid index, counts at the angles measured)``, in order.
    """

    size: int
    guess: int | None = None
    lo: int = -1
    hi: int = -1
    stride: int = 1
    probes: list[tuple[int, tuple[PointCount, ...]]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.hi = self.size
        if self.guess is not None:
            self.guess = min(max(self.guess, 0), self.size - 1)

    @property
    def done(self) -> bool:
        """Nothing is left between the passing and the failing index."""
        return self.hi - self.lo <= 1

    def next_probe(self) -> int:
        """The grid index to measure next."""
        if self.guess is not None and not self.probes:
            return self.guess
        if self.guess is not None and self.hi == self.size:  # galloping out
            return min(self.size - 1, self.lo + self.stride)
        if self.guess is not None and self.lo < 0:  # galloping in
            return max(0, self.hi - self.stride)
        return (self.lo + self.hi) // 2

    def record(self, index: int, counts: tuple[PointCount, ...]) -> None:
        """Take a probe's counts: it passed if every angle measured did (a failure ends them)."""
        galloping = self.guess is not None and (self.hi == self.size or self.lo < 0)
        self.probes.append((index, counts))
        if all(c.passed for c in counts):
            self.lo = index
        else:
            self.hi = index
        self.stride = self.stride * 2 if galloping and self.probes[1:] else self.stride

    def range_m(self, grid: Sequence[float]) -> float:
        """The range: the farthest passing grid distance, 0 if even the nearest fails."""
        return grid[self.lo] if self.lo >= 0 else 0.0

    def margin(self) -> int:
        """Frames the first failing distance held before it failed (more: nearer to passing)."""
        return sum(c.frames for i, counts in self.probes if i == self.hi for c in counts)

    def at(self, index: int) -> tuple[PointCount, ...] | None:
        """The counts of the probe at ``index``, if there was one."""
        return next((counts for i, counts in self.probes if i == index), None)


@dataclass
class Finding:
    """What the search knows of one candidate.

    Attributes:
        index: The candidate's place in the candidate list (0: the default).
        candidate: The candidate.
        layout: Its layout.
        screening: Its screening bisection (None before the stage).
        final: Its final bisection (None if it was not a finalist).
    """

    index: int
    candidate: Candidate
    layout: ScreenLayout
    screening: Bisection | None = None
    final: Bisection | None = None

    def stage(self, final: bool) -> Bisection | None:
        """The bisection of a stage."""
        return self.final if final else self.screening

    def range_m(self, grid: Sequence[float], final: bool) -> float:
        """The range a stage found, metres (0 if the stage did not run for it)."""
        run = self.stage(final)
        return 0.0 if run is None else run.range_m(grid)

    def score(self, grid: Sequence[float], final: bool) -> tuple[float, int, bool, int]:
        """Sort key, best first when descending: range, margin, the default, the earlier candidate."""
        run = self.stage(final)
        margin = 0 if run is None else run.margin()
        return (self.range_m(grid, final), margin, self.index == 0, -self.index)


@dataclass(frozen=True)
class DesignResult:
    """A finished search.

    Attributes:
        panel: The panel.
        intrinsics: The camera.
        params: The tuning values.
        seed: The sweep's seed.
        grid: The distance grid, metres.
        findings: Every candidate, in candidate order (the default first).
        best: Index into ``findings`` of the best finalist.
        tasks: Sweep tasks run or loaded.
        frames: Frames rendered by all tasks.
    """

    panel: Panel
    intrinsics: CameraIntrinsics
    params: DesignParams
    seed: int
    grid: tuple[float, ...]
    findings: tuple[Finding, ...]
    best: int
    tasks: int
    frames: int

    @property
    def default(self) -> Finding:
        """The default layout's finding."""
        return self.findings[0]


@dataclass(frozen=True)
class _Stage:
    """One stage's settings: which, its angles, frames a point, layouts a task."""

    final: bool
    angles: tuple[float, ...]
    frames: int
    group: int


def _round_tasks(
    runs: Sequence[tuple[Finding, Bisection]],
    stage: _Stage,
    context: tuple[CameraIntrinsics, tuple[float, ...], DesignParams, int],
) -> tuple[list[Task], list[tuple[int, list[Bisection]]]]:
    """The tasks of one round: the open bisections' probes, grouped by grid index."""
    intrinsics, grid, params, seed = context
    groups: dict[int, list[tuple[Finding, Bisection]]] = {}
    for f, run in runs:
        groups.setdefault(run.next_probe(), []).append((f, run))
    tasks, members = [], []
    for i, group in sorted(groups.items()):
        for k in range(0, len(group), stage.group):
            chunk = group[k : k + stage.group]
            lays = tuple(f.layout for f, _ in chunk)
            rest = (
                intrinsics,
                grid[i],
                stage.angles,
                stage.frames,
                params.max_loss,
                seed,
                params.camera_preset,
            )
            key = task_key(measure_layouts, tuple(lay.layout_id for lay in lays), *rest)
            tasks.append(
                Task(key, measure_layouts, (lays, *rest), cost=float(len(chunk) * len(stage.angles)))
            )
            members.append((i, [run for _, run in chunk]))
    return tasks, members


def _per_task(tick: Callable[[], object]) -> Callable[[int, Any], object]:
    """The sweep engine's ``on_result`` that calls ``tick`` once a task."""
    return lambda _index, _value: tick()


def _run_stage(
    findings: Sequence[Finding],
    stage: _Stage,
    context: tuple[CameraIntrinsics, tuple[float, ...], DesignParams, int],
    engine: Sweep,
    store: ResultStore | None,
    progress: Progress | None,
) -> tuple[int, int]:
    """Run one stage's bisections to the end, one sweep a round; returns (tasks, frames)."""
    n_tasks = n_frames = rounds = 0
    while True:
        runs = [(f, r) for f in findings if (r := f.stage(stage.final)) is not None and not r.done]
        if not runs:
            return n_tasks, n_frames
        tasks, members = _round_tasks(runs, stage, context)
        rounds += 1
        tick = None
        if progress is not None:
            name = "final" if stage.final else "screening"
            tick = progress(f"{name} round {rounds} ({len(runs)} open)", len(tasks))
        results = engine.run(tasks, store, None if tick is None else _per_task(tick))
        for (i, chunk), counts in zip(members, results, strict=True):
            for run, mine in zip(chunk, counts, strict=True):
                run.record(i, mine)
                n_frames += sum(c.frames for c in mine)
        n_tasks += len(tasks)


def run_design(
    panel: Panel,
    intrinsics: CameraIntrinsics | None = None,
    params: DesignParams | None = None,
    seed: int = 1,
    workers: int | Sweep = 1,
    store: ResultStore | None = None,
    progress: Progress | None = None,
) -> DesignResult:
    """Search the layout space for the longest range at <= ``max_loss`` packet loss.

    Args:
        panel: The leader's screen.
        intrinsics: The follower's camera (None: the project's default 640x480, f = 500 px).
        params: The search's tuning values (None: the default budget).
        seed: The sweep's seed; every frame is drawn from it and its point.
        workers: Local worker processes, or a running sweep engine (results do not depend on it).
        store: Where each finished task is kept (and looked for first, when resuming).
        progress: Called at the start of every round with its name and its number of tasks;
            what it returns is called as each of them finishes.

    Returns:
        The search's findings and the best finalist.

    Raises:
        InputError: A panel that gives no valid layout.
    """
    params = params or DesignParams()
    cam = intrinsics or CameraIntrinsics.default()
    grid = distance_grid(panel, cam, params)
    findings = [Finding(i, c, lay) for i, (c, lay) in enumerate(candidates(panel, params))]
    context = (cam, grid, params, seed)
    with engine_for(workers) as engine:
        for f in findings:
            f.screening = Bisection(len(grid))
        screen = _Stage(False, params.screen_angles, params.screen_frames, params.group)
        tasks, frames = _run_stage(findings, screen, context, engine, store, progress)
        ranked = sorted(findings, key=lambda f: f.score(grid, False), reverse=True)
        chosen = ranked[: params.finalists]
        if findings[0] not in chosen:
            chosen.append(findings[0])
        chosen.sort(key=lambda f: f.index)
        for f in chosen:
            f.final = Bisection(len(grid), guess=f.screening.lo if f.screening else 0)
        final = _Stage(True, params.final_angles, params.final_frames, 1)
        more_tasks, more_frames = _run_stage(chosen, final, context, engine, store, progress)
    best = max(chosen, key=lambda f: f.score(grid, True))
    return DesignResult(
        panel, cam, params, seed, grid, tuple(findings), best.index, tasks + more_tasks, frames + more_frames
    )
