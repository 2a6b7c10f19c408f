"""The report of an ``oisac design`` search: Markdown for people, JSON for programs.

The Markdown report puts the default layout's range next to the best one's (measured on the
same frames), then every finalist per view angle, then the whole front the screening stage
explored: every candidate's geometry and range.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

from oisac.experiments.design import PointCount, changed_fields
from oisac.experiments.design_search import Bisection, DesignResult, Finding
from oisac.link.layout import ScreenLayout

__all__ = ["cell_size_mm", "design_json", "format_report"]


def cell_size_mm(layout: ScreenLayout) -> tuple[float, float]:
    """Width and height of one data cell on the panel, millimetres."""
    x0, y0, x1, y1 = layout.data_rect_px
    return (
        (x1 - x0) / layout.cells_x * layout.pitch_x_m * 1e3,
        (y1 - y0) / layout.rows_total * layout.pitch_y_m * 1e3,
    )


def _range_text(run: Bisection | None, grid: Sequence[float]) -> str:
    """A range as printed: metres, ``>=`` at the grid's far end, ``<`` below its near end."""
    if run is None:
        return "-"
    if run.lo < 0:
        return f"< {grid[0]:.2f}"
    text = f"{grid[run.lo]:.2f}"
    return f">= {text}" if run.lo == len(grid) - 1 else text


def _counts(counts: tuple[PointCount, ...] | None, angles: Sequence[float], frames: int) -> str:
    """A probe's failures per angle: ``lost+wrong/in view`` (``*``: stopped early), ``-``: not measured."""
    found = list(counts or ())
    cells = [
        f"{c.lost + c.wrong}/{c.in_view}{'*' if c.frames < frames else ''}" for c in found[: len(angles)]
    ]
    return " | ".join(cells + ["-"] * (len(angles) - len(cells)))


def _geometry(f: Finding) -> str:
    """Markers, modules and cells of a candidate's layout, as one table row's cells."""
    lay = f.layout
    cw, ch = cell_size_mm(lay)
    module = lay.module_y_px * lay.pitch_y_m * 1e3
    return (
        f"{lay.marker_w_px} x {lay.marker_h_px} | {module:.1f} | {lay.cells_x} x {lay.cells_y} | "
        f"{cw:.1f} x {ch:.1f} | {lay.quiet_modules:g}"
    )


def _label(f: Finding, best: int) -> str:
    tags = [t for t, on in (("default", f.index == 0), ("best", f.index == best)) if on]
    return f"{f.index}" + (f" ({', '.join(tags)})" if tags else "")


def _summary(result: DesignResult) -> list[str]:
    grid, best, default = result.grid, result.findings[result.best], result.default
    b, d = best.range_m(grid, True), default.range_m(grid, True)
    gain = f"{(b / d - 1) * 100:+.0f}%" if d > 0 else "n/a"
    angles = ", ".join(f"{a:g}" for a in result.params.final_angles)
    lines = [
        "## Result",
        "",
        f"Range at <= {result.params.max_loss:.0%} loss at every view angle of {angles} deg, "
        f"{result.params.final_frames} frames a point, the same frames for every layout:",
        "",
        "| layout | id | range (m) |",
        "|---|---|---|",
        f"| today's default | {default.layout.layout_id} | {_range_text(default.final, grid)} |",
        f"| best found ({best.candidate.name}) | {best.layout.layout_id} | {_range_text(best.final, grid)} |",
        "",
    ]
    if best.index == 0:
        lines.append("No candidate beat today's default: it is the layout written.")
    else:
        changes = changed_fields(best.layout, default.layout)
        what = ", ".join(f"{k} {a} -> {v}" for k, (a, v) in changes.items())
        lines.append(f"The best layout's range is {gain} on the default's. It changes: {what}.")
    return [*lines, ""]


def _finals(result: DesignResult) -> list[str]:
    grid, angles, n = result.grid, result.params.final_angles, result.params.final_frames
    finals = [f for f in result.findings if f.final is not None]
    per = " | ".join(f"{a:g} deg" for a in angles)
    lines = [
        f"## Final stage: {len(finals)} layout{'s' * (len(finals) != 1)}, "
        f"{result.params.final_frames} frames a point",
        "",
        "Frames lost or wrong / frames in view, per view angle, at the range and at the next grid "
        "distance (the first failing one); angles after a failing one are not measured, and * marks "
        "a point stopped once it could not pass.",
        "",
        f"| # | candidate | id | range (m) | {per} | next (m) | {per} |",
        "|---|---|---|---|" + "---|" * len(angles) + "---|" + "---|" * len(angles),
    ]
    for f in sorted(finals, key=lambda f: f.score(grid, True), reverse=True):
        run = f.final
        if run is None:
            continue
        nxt = f"{grid[run.hi]:.2f}" if run.hi < len(grid) else "-"
        lines.append(
            f"| {_label(f, result.best)} | {f.candidate.name} | {f.layout.layout_id} | "
            f"{_range_text(run, grid)} | {_counts(run.at(run.lo), angles, n)} | {nxt} | "
            f"{_counts(run.at(run.hi), angles, n)} |"
        )
    return [*lines, ""]


def _front(result: DesignResult) -> list[str]:
    grid, p = result.grid, result.params
    angles = ", ".join(f"{a:g}" for a in p.screen_angles)
    lines = [
        f"## The front explored: {len(result.findings)} candidates, {p.screen_frames} frames a point "
        f"at {angles} deg",
        "",
        "Ranked by the screening range (ties: by how many frames the first failing distance held).",
        "",
        "| # | marker h / aspect | marker (px) | module (mm) | cells | cell (mm) | quiet | "
        "screening range (m) | final range (m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for f in sorted(result.findings, key=lambda f: f.score(grid, False), reverse=True):
        c = f.candidate
        lines.append(
            f"| {_label(f, result.best)} | {c.marker_height:.3f} / {c.marker_aspect:g} | {_geometry(f)} | "
            f"{_range_text(f.screening, grid)} | {_range_text(f.final, grid)} |"
        )
    return [*lines, ""]


def format_report(result: DesignResult, camera: str, timing: str = "") -> str:
    """The Markdown report of a search.

    Args:
        result: The search.
        camera: Where the camera came from (a file name, or "the default camera").
        timing: A line on the run's time and load, or empty.

    Returns:
        The report's text.
    """
    p, cam, grid = result.params, result.intrinsics, result.grid
    lines = [
        f"# oisac design: {result.panel} with a {cam.width}x{cam.height} camera",
        "",
        f"- Screen: {result.panel.width_m:g} x {result.panel.height_m:g} m, "
        f"{result.panel.width_px} x {result.panel.height_px} px.",
        f"- Camera: {camera}: {cam.width} x {cam.height} px, fx = {cam.fx:g}, fy = {cam.fy:g} px "
        f"({cam.distortion_model}{', distorted' if cam.has_distortion else ''}); camera preset "
        f"{p.camera_preset}.",
        f"- Distances: {len(grid)} from {grid[0]:.2f} to {grid[-1]:.2f} m, x{p.step:g} a step; a range "
        f"is the farthest at which at most {p.max_loss:.0%} of in-view frames are lost or wrong "
        "(bisection on the grid).",
        f"- Data rate kept: every candidate carries the default mode's 96-cell codeword, twice. "
        f"Seed {result.seed}; {result.tasks} sweep tasks, {result.frames} frames rendered.",
    ]
    if timing:
        lines.append(f"- {timing}")
    lines.append("")
    return "\n".join([*lines, *_summary(result), *_finals(result), *_front(result)])


def _run_json(run: Bisection | None, grid: Sequence[float], angles: Sequence[float]) -> dict[str, Any] | None:
    if run is None:
        return None
    return {
        "range_m": run.range_m(grid),
        "probes": [
            {
                "distance_m": grid[i],
                "angles": [{"angle_deg": a, **asdict(c)} for a, c in zip(angles, counts, strict=False)],
            }
            for i, counts in run.probes
        ],
    }


def design_json(result: DesignResult) -> dict[str, Any]:
    """The search as JSON-ready data: every candidate's layout and every probe's counts."""
    grid, p = result.grid, result.params
    return {
        "panel": asdict(result.panel),
        "camera": asdict(result.intrinsics),
        "params": asdict(p),
        "seed": result.seed,
        "grid_m": list(grid),
        "best": result.best,
        "best_layout_id": result.findings[result.best].layout.layout_id,
        "default_range_m": result.default.range_m(grid, True),
        "best_range_m": result.findings[result.best].range_m(grid, True),
        "tasks": result.tasks,
        "frames": result.frames,
        "candidates": [
            {
                "index": f.index,
                "candidate": asdict(f.candidate),
                "layout": {"id": f.layout.layout_id, **asdict(f.layout)},
                "screening": _run_json(f.screening, grid, p.screen_angles),
                "final": _run_json(f.final, grid, p.final_angles),
            }
            for f in result.findings
        ],
    }
