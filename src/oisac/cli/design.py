"""``oisac design``: search the screen-layout space for a panel and a camera, write the best layout.

See :mod:`oisac.experiments.design` for the search and :mod:`oisac.experiments.design_report`
for the report.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from oisac.cli.checks import MAX_SEED, LazyBar, check_int, output_dir, regular_file
from oisac.errors import OisacError
from oisac.files import write_text_atomic

if TYPE_CHECKING:
    from oisac.experiments.design import DesignParams
    from oisac.experiments.design_search import DesignResult

__all__ = ["LAYOUT_FILE", "REPORT_FILE", "RESULTS_FILE", "design"]

#: What ``oisac design`` writes into its output folder.
LAYOUT_FILE = "design_layout.toml"
REPORT_FILE = "design_report.md"
RESULTS_FILE = "design.json"


def _cpu_s() -> float:
    """CPU time of this process and of its finished children (the local cluster's workers), s."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _write(result: DesignResult, out_dir: Path, where: str, timing: str, out: TextIO) -> None:
    """Write the best layout, the report and the results into ``out_dir``; print a summary.

    Raises:
        OisacError: A file cannot be written.
    """
    from oisac.experiments.design_report import design_json, format_report
    from oisac.link.layout_file import save_layout

    best = result.findings[result.best]
    title = f"oisac design --screen {result.panel} ({where}), seed {result.seed}"
    try:
        save_layout(best.layout, out_dir / LAYOUT_FILE, title)
        write_text_atomic(out_dir / REPORT_FILE, format_report(result, where, timing))
        write_text_atomic(out_dir / RESULTS_FILE, json.dumps(design_json(result), indent=1))
    except OSError as err:
        raise OisacError(f"cannot write into {out_dir}: {err.strerror or err}") from None
    grid = result.grid
    ours, theirs = best.range_m(grid, True), result.default.range_m(grid, True)
    print(
        f"best layout {best.layout.layout_id} ({best.candidate.name}): range {ours:.2f} m; "
        f"today's default {theirs:.2f} m on the same frames",
        file=out,
    )
    print(f"wrote {out_dir / LAYOUT_FILE}, {out_dir / REPORT_FILE}, {out_dir / RESULTS_FILE}", file=out)
    print(timing, file=out)


def design(
    screen: str,
    camera: Path | None,
    out_dir: Path,
    seed: int = 1,
    workers: int = 1,
    out: TextIO | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    frames: int | None = None,
    screen_frames: int | None = None,
    finalists: int | None = None,
    params: DesignParams | None = None,
) -> int:
    """Find the layout with the longest range at <= 1% loss; write it, a report and the results.

    Writes ``design_layout.toml`` (the best layout, for ``--layout``), ``design_report.md`` (the
    default's range next to the best's, every finalist per view angle, the front explored) and
    ``design.json`` into ``out_dir``; every task's result is kept in
    ``out_dir/sweep-store/design`` as it finishes, and ``resume`` loads those instead.

    Args:
        screen: The panel, ``WIDTHxHEIGHT_M@WxH_PX``.
        camera: The follower camera's OpenCV or ROS camera_info YAML (None: the default camera).
        out_dir: The output folder.
        seed: The sweep's seed.
        workers: Local worker processes (ignored with a scheduler).
        out: Stream for the summary.
        scheduler: A running Dask scheduler's ``tcp://HOST:PORT`` (default ``$DASK_SCHEDULER_ADDRESS``).
        resume: Keep the tasks an interrupted search into ``out_dir`` finished.
        frames: Frames a point in the final stage (None: the default budget's).
        screen_frames: Frames a point in the screening stage (None: the default budget's).
        finalists: Candidates passed on to the final stage (None: the default budget's).
        params: A whole :class:`~oisac.experiments.design.DesignParams` to start from (tests).

    Returns:
        0 on success, 130 if interrupted (finished tasks are kept).

    Raises:
        InputError: A bad screen, camera file, number or scheduler (before anything is measured).
    """
    out = out or sys.stdout
    from oisac.experiments.design import DesignParams, parse_screen
    from oisac.experiments.design_search import run_design
    from oisac.experiments.sweep import STORE_DIR, ResultStore, Sweep
    from oisac.sensing.camera import load_camera_info

    panel = parse_screen(screen)
    intrinsics = None
    if camera is not None:
        intrinsics = load_camera_info(regular_file(camera, "--camera"))
    check_int(seed, "--seed", 0, MAX_SEED)
    check_int(workers, "--workers", 1, 1024)
    base = params or DesignParams()
    chosen = replace(
        base,
        final_frames=base.final_frames if frames is None else check_int(frames, "--frames", 1, 100_000),
        screen_frames=base.screen_frames
        if screen_frames is None
        else check_int(screen_frames, "--screen-frames", 1, 100_000),
        finalists=base.finalists if finalists is None else check_int(finalists, "--finalists", 1, 1000),
    )
    engine = Sweep.from_args(workers, scheduler)
    output_dir(out_dir)
    store = ResultStore(out_dir / STORE_DIR / "design", resume=resume)
    load0, wall0, cpu0 = os.getloadavg()[0], time.monotonic(), _cpu_s()
    bars: list[LazyBar] = []

    def round_bar(name: str, total: int) -> Callable[[], object]:
        for old in bars:
            old.close()
        bars[:] = [LazyBar(total=total, desc=f"design {name}", unit="task")]
        return bars[0].update

    try:
        with engine:
            print(engine.describe(), file=sys.stderr)
            result = run_design(panel, intrinsics, chosen, seed, engine, store, round_bar)
    except KeyboardInterrupt:
        for bar in bars:
            bar.close()
        print(
            f"interrupted; {len(store)} finished tasks kept in {store.directory} "
            "(--resume goes on from there)",
            file=sys.stderr,
        )
        return 130
    for bar in bars:
        bar.close()
    wall, cpu = time.monotonic() - wall0, _cpu_s() - cpu0
    timing = (
        f"Run: {wall:.0f} s wall, {cpu:.0f} s CPU ({engine.kind}, {engine.workers} worker(s), "
        f"{store.loaded} tasks resumed); load average {load0:.1f} at the start, "
        f"{os.getloadavg()[0]:.1f} at the end, {os.cpu_count()} cores."
    )
    _write(result, out_dir, "the default camera" if camera is None else str(camera), timing, out)
    return 0
