"""Plots of the experiments' report (matplotlib, loaded only when a plot is drawn)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from oisac.sim.runner import RunLog

__all__ = ["plot_braking", "plot_run_pair"]

# followers that agree closely would hide each other: each gets its own dash and width
_STYLES = ({"ls": "-", "lw": 2.2}, {"ls": "--", "lw": 1.4}, {"ls": ":", "lw": 1.8}, {"ls": "-.", "lw": 1.2})


def _fit(ax: Any, xs: list[np.ndarray], ys: list[np.ndarray], margin: float = 0.3) -> None:
    """Limit a trajectory panel to where the robots went (plus ``margin`` m), equal scales."""
    x, y = np.concatenate(xs), np.concatenate(ys)
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    if x.size == 0:
        return
    cx, cy = (x.max() + x.min()) / 2, (y.max() + y.min()) / 2
    half = max(x.max() - x.min(), y.max() - y.min()) / 2 + margin
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_run_pair(logs: dict[str, RunLog], title: str, path: Path, velocity: bool = False) -> None:
    """Formation errors (and, with ``velocity``, the leader's velocities) of several followers."""
    plt = _plt()
    rows = 5 if velocity else 3
    fig = plt.figure(figsize=(12, 2.6 * rows), constrained_layout=True)
    grid = fig.add_gridspec(rows, 2)
    ax = fig.add_subplot(grid[:, 0])
    xs, ys = [], []
    for k, (name, log) in enumerate(logs.items()):
        xs.append(log.column("follower_x"))
        ys.append(log.column("follower_y"))
        ax.plot(xs[-1], ys[-1], label=f"{name} follower", **_STYLES[k % len(_STYLES)])
    first = next(iter(logs.values()))
    xs.append(first.column("leader_x"))
    ys.append(first.column("leader_y"))
    ax.plot(xs[-1], ys[-1], "k", lw=0.8, alpha=0.6, label="leader")
    ax.set_aspect("equal", adjustable="box")
    _fit(ax, xs, ys)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{title}: trajectories")
    ax.legend()
    labels = [("eps_x", "eps_x (m)"), ("eps_y", "eps_y (m)"), ("eps_gamma", "eps_gamma (rad)")]
    if velocity:
        labels += [("v", "v_l (m/s)"), ("omega", "omega_l (rad/s)")]
    for i, (col, label) in enumerate(labels):
        a = fig.add_subplot(grid[i, 1])
        for k, (name, log) in enumerate(logs.items()):
            t = log.column("t")
            if col in ("v", "omega"):
                if name == next(iter(logs)):
                    a.plot(t, log.column(f"{col}_l"), "k", lw=2, label="actual")
                if log.follower == "ekf":
                    a.plot(t, log.column(f"{col}_hat"), label="EKF estimate")
                else:
                    a.plot(t, log.column(f"{col}_rx"), ".", ms=2, label=f"received ({name})")
            else:
                a.plot(t, log.column(col), label=name, **_STYLES[k % len(_STYLES)])
        a.set_ylabel(label)
        if i == len(labels) - 1:
            a.set_xlabel("time (s)")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_braking(rows: list[dict[str, Any]], path: Path) -> None:
    """Braking distance per leader speed and follower, mean and standard deviation."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    followers = list(dict.fromkeys(r["follower"] for r in rows))
    width = 0.08 / len(followers)
    for k, follower in enumerate(followers):
        levels = sorted({r["v_l"] for r in rows})
        means = [
            np.mean([r["braking_distance_m"] for r in rows if r["v_l"] == v and r["follower"] == follower])
            for v in levels
        ]
        stds = [
            np.std([r["braking_distance_m"] for r in rows if r["v_l"] == v and r["follower"] == follower])
            for v in levels
        ]
        xs = np.array(levels) + (k - (len(followers) - 1) / 2) * width
        for x, mean in zip(xs, means, strict=True):
            if mean < 0.002:  # a bar of nothing needs a word
                ax.annotate(
                    "~0: never below\nits set-point",
                    (x, 0.0),
                    xytext=(x, 0.03),
                    fontsize=6,
                    ha="center",
                    arrowprops={"arrowstyle": "->", "lw": 0.5},
                )
        ax.bar(
            xs,
            means,
            width,
            yerr=stds,
            capsize=3,
            label=f"{follower} follower",
        )
    ax.axhline(0.08, color="k", ls=":", label="paper's oisac bound (0.08 m)")
    ax.set_xlabel("leader speed before braking (m/s)")
    ax.set_ylabel("braking distance (m)")
    ax.legend()
    fig.savefig(path, dpi=100)
    plt.close(fig)
