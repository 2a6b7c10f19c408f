"""Pieces of ``oisac experiments``' output: valid JSON, CSV logs, the machine line, the trials' section."""

from __future__ import annotations

import csv
import json
import math
import os
import platform
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from oisac.experiments import trials as tr
from oisac.files import write_text_atomic
from oisac.sim.runner import RunLog

__all__ = ["json_ready", "machine_line", "trials_section", "write_log_csv"]


def json_ready(data: Any) -> Any:
    """``data`` with NaN and infinities as None and numpy scalars as Python numbers (valid JSON)."""
    if isinstance(data, dict):
        return {str(k): json_ready(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [json_ready(v) for v in data]
    if isinstance(data, bool | np.bool_):
        return bool(data)
    if isinstance(data, int | np.integer):
        return int(data)
    if isinstance(data, float | np.floating):
        return float(data) if math.isfinite(data) else None
    return data


def _spread(s: dict[str, Any], spec: str = ".4f") -> str:
    """A trial summary as ``mean +- std [lo, hi]``."""
    if s.get("mean") is None:
        return "n/a"
    text = format(s["mean"], spec)
    if s.get("std") is not None:
        lo, hi = s["ci95"]
        text += f" +- {format(s['std'], spec)} [{format(lo, spec)}, {format(hi, spec)}]"
    return text


def trials_section(t: dict[str, Any]) -> list[str]:
    """The report's Markdown section of the trials (``metrics["trials"]``)."""
    lines = [
        "## Monte Carlo trials",
        "",
        f"{t['n']} physically random trials per scenario and follower, and per braking level and",
        "follower: each trial's seed draws the calibration, latency jitter, slip, initial placement",
        f"and braking instant. Cells: mean +- standard deviation [{t['interval']}].",
        "",
        "| scenario | follower | RMS eps_x (m) | RMS eps_y (m) | RMS eps_gamma (rad) "
        "| max abs eps_x (m) | max abs eps_y (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, entry in t["scenarios"].items():
        for fol, stats in entry.items():
            if isinstance(stats, dict):
                cells = " | ".join(_spread(stats[k]) for k in tr.SCENARIO_METRICS)
                lines.append(f"| {name} (after {entry['settle_s']:g} s) | {fol} | {cells} |")
    followers = [k for k in t["braking"][0] if k != "v_l"] if t["braking"] else []
    lines += [
        "",
        "Braking distance (m):",
        "",
        "| v_l (m/s) | " + " | ".join(followers) + " |",
        "|---|" + "---|" * len(followers),
    ]
    lines += [
        f"| {r['v_l']:.1f} | " + " | ".join(_spread(r[f]) for f in followers) + " |" for r in t["braking"]
    ]
    return [*lines, ""]


def write_log_csv(log: RunLog, path: Path) -> None:
    """One CSV row per control step (10 Hz), columns as in :class:`~oisac.sim.runner.RunLog`."""
    if not log.rows:
        path.write_text("")
        return
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(log.rows[0]))
        writer.writeheader()
        for row in log.rows:
            writer.writerow({k: f"{v:.6g}" for k, v in row.items()})


def _atomic_json(path: Path, data: Any) -> None:
    write_text_atomic(path, json.dumps(json_ready(data), indent=1, allow_nan=False))


def machine_line() -> str:
    """One line naming this machine's CPU, its cores, and the Python, numpy and OpenCV versions."""
    cpu = platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}, "
        f"OpenCV {cv2.__version__}"
    )
