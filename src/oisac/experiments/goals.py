"""The experiments' headline figures and goal table, from the metrics of ``oisac experiments``."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from oisac.control.preview import PLAN_HORIZON

__all__ = ["BRAKING_FOLLOWERS", "braking_levels", "cell", "fmt", "goals", "headline", "num"]

BRAKING_FOLLOWERS = ("oisac", "oisac_unplanned", "oisac_command", "paper", "ekf", "ekf_best")


def _ratio(num: float | None, den: float | None) -> float | None:
    if num is None or den is None or not den > 0:
        return None
    return num / den


def braking_levels(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per leader speed: mean and spread of every follower's braking distance and the ratios.

    ``<follower>_std_m`` is None with one trial (no spread over one sample). Ratios are the
    EKF's mean over the follower's (None when the follower's mean is 0): ``ratio_vs_tuned_ekf``
    and ``ratio_vs_best_ekf`` for oisac, ``paper_ratio_vs_tuned_ekf`` and
    ``paper_ratio_vs_best_ekf`` for the paper's follower, ``unplanned_ratio_vs_tuned_ekf`` and
    ``unplanned_ratio_vs_best_ekf`` for oisac on an unannounced stop.
    """
    rows = []
    for v in sorted({r["v_l"] for r in runs}):
        row: dict[str, Any] = {"v_l": v}
        for f in BRAKING_FOLLOWERS:
            d = [r["braking_distance_m"] for r in runs if r["v_l"] == v and r["follower"] == f]
            off = [r["offset_m"] for r in runs if r["v_l"] == v and r["follower"] == f]
            row[f"{f}_mean_m"] = float(np.mean(d)) if d else None
            row[f"{f}_std_m"] = float(np.std(d, ddof=1)) if len(d) > 1 else None
            row[f"{f}_offset_mean_m"] = float(np.mean(off)) if off else None
            rel = [
                r["beyond_offset_m"]
                for r in runs
                if r["v_l"] == v and r["follower"] == f and "beyond_offset_m" in r
            ]
            row[f"{f}_beyond_offset_mean_m"] = float(np.mean(rel)) if rel else None
        row["ratio_vs_tuned_ekf"] = _ratio(row["ekf_mean_m"], row["oisac_mean_m"])
        row["ratio_vs_best_ekf"] = _ratio(row["ekf_best_mean_m"], row["oisac_mean_m"])
        row["paper_ratio_vs_tuned_ekf"] = _ratio(row["ekf_mean_m"], row["paper_mean_m"])
        row["paper_ratio_vs_best_ekf"] = _ratio(row["ekf_best_mean_m"], row["paper_mean_m"])
        row["unplanned_ratio_vs_tuned_ekf"] = _ratio(row["ekf_mean_m"], row["oisac_unplanned_mean_m"])
        row["unplanned_ratio_vs_best_ekf"] = _ratio(row["ekf_best_mean_m"], row["oisac_unplanned_mean_m"])
        rows.append(row)
    return rows


def _min(values: list[float | None]) -> float | None:
    got = [v for v in values if v is not None]
    return min(got) if got else None


def _max(values: list[float | None]) -> float | None:
    got = [v for v in values if v is not None]
    return max(got) if got else None


def headline(m: dict[str, Any]) -> dict[str, Any]:
    """The figures issue 10 asks for, in one object (None where a figure cannot be formed)."""
    br = m["braking"]["levels"]
    stds = [r[f"{f}_std_m"] for r in br for f in BRAKING_FOLLOWERS if r.get(f"{f}_std_m") is not None]
    cf = m["formation"]["circle_feasible"]["oisac"]
    return {
        "braking_max_m": _max([r["oisac_mean_m"] for r in br]),
        "braking_ratio_vs_tuned_ekf_min": _min([r["ratio_vs_tuned_ekf"] for r in br]),
        "braking_ratio_vs_best_ekf_min": _min([r["ratio_vs_best_ekf"] for r in br]),
        "braking_unplanned_max_m": _max([r["oisac_unplanned_mean_m"] for r in br]),
        "braking_unplanned_ratio_vs_tuned_ekf_min": _min([r["unplanned_ratio_vs_tuned_ekf"] for r in br]),
        "paper_follower_braking_max_m": _max([r["paper_mean_m"] for r in br]),
        "paper_follower_ratio_vs_tuned_ekf_min": _min([r["paper_ratio_vs_tuned_ekf"] for r in br]),
        "braking_trial_std_m_median": float(np.median(stds)) if stds else None,
        "circle_position_max_abs_m": max(cf["eps_x_max_abs"], cf["eps_y_max_abs"]),
        "circle_heading_max_abs_rad": cf["eps_gamma_max_abs"],
        "robot_model": m["robot_model"],
    }


def num(x: float | None, fmt: str, unit: str = "") -> str:
    """``x`` formatted with ``fmt`` and ``unit``, or ``n/a`` for None."""
    return "n/a" if x is None else f"{x:{fmt}}{unit}"


def goals(m: dict[str, Any]) -> list[dict[str, Any]]:
    """The report's goal table: per goal the measured value (with its unit) and whether it is met.

    ``met`` is None for a figure reported without a target.
    """
    h = m["headline"]
    f = m["formation"]
    pos, head = h["circle_position_max_abs_m"], h["circle_heading_max_abs_rad"]
    worst, ratio, ratio_best = (
        h["braking_max_m"],
        h["braking_ratio_vs_tuned_ekf_min"],
        h["braking_ratio_vs_best_ekf_min"],
    )
    paper, paper_ratio = h["paper_follower_braking_max_m"], h["paper_follower_ratio_vs_tuned_ekf_min"]
    segs_o = f["u_shape"]["oisac"]["segments"]
    segs_e = f["u_shape"]["ekf"]["segments"]
    better = sum(
        sum(o[f"{c}_rms"] for c in ("eps_x", "eps_y")) < sum(e[f"{c}_rms"] for c in ("eps_x", "eps_y"))
        for o, e in zip(segs_o, segs_e, strict=True)
    )
    worst_dd = max(
        abs(r["rel_diff"])
        for r in m["display_delay"]
        if r["rel_diff"] is not None and math.isfinite(r["rel_diff"])
    )
    ab = f["ablation_no_smoother"]
    q = f["ablation_queue50"]
    oisac_faults = [r for r in m["faults"] if r["follower"] == "oisac"]
    closest = min(r["min_distance_m"] for r in oisac_faults)
    recovered = all(
        not r["collision"] and r["recovery_s"] is not None and math.isfinite(r["recovery_s"])
        for r in oisac_faults
    )
    rm = h["robot_model"]
    return [
        {"goal": "circle (holdable set-point), oisac, after convergence: |eps_x|, |eps_y| <= 0.01 m and |eps_gamma| <= 0.02 rad "
                 "(the trial's calibration errors, its camera yaw calibrated on a 20 s straight drive first)",
         "measured": f"{pos:.4f} m, {head:.4f} rad", "met": pos <= 0.01 and head <= 0.02},
        {"goal": f"braking: oisac's mean <= 0.04 m at every level 0.1-0.6 m/s (paper: 0.08 m); the stop planned and shown {PLAN_HORIZON:g} s ahead",
         "measured": num(worst, ".4f", " m (worst level)"), "met": worst is not None and worst <= 0.04},
        {"goal": "braking: oisac >= 3x shorter than the tuned EKF at every level",
         "measured": num(ratio, ".2f", "x (smallest ratio)"), "met": ratio is not None and ratio >= 3.0},
        {"goal": "braking: oisac against the best EKF setting found ON THE TEST scenarios (reported, no target)",
         "measured": num(ratio_best, ".2f", "x (smallest ratio)"), "met": None},
        {"goal": "braking, the stop unannounced (no plan): oisac's worst mean and its smallest ratio to the tuned EKF (reported, no target)",
         "measured": num(h["braking_unplanned_max_m"], ".4f", " m, ") + num(h["braking_unplanned_ratio_vs_tuned_ekf_min"], ".2f", "x"),
         "met": None},
        {"goal": "braking: the paper's follower <= 0.08 m at every level (paper Fig. 4)",
         "measured": num(paper, ".4f", " m (worst level)"), "met": paper is not None and paper <= 0.08},
        {"goal": "braking: the paper's follower 3-5x shorter than the tuned EKF (paper Fig. 4)",
         "measured": num(paper_ratio, ".2f", "x (smallest ratio)"), "met": paper_ratio is not None and paper_ratio >= 3.0},
        {"goal": "braking: spread of the trials of a level (median standard deviation over levels and followers)",
         "measured": num(h["braking_trial_std_m_median"], ".4f", " m"), "met": None},
        {"goal": "U-shape: oisac formation RMS (x + y) below the EKF's in every segment",
         "measured": f"{better} of {len(segs_o)} segments", "met": better == len(segs_o)},
        {"goal": "display delay within 20% of paper Table III, N_q = 1..50",
         "measured": f"{worst_dd:.1%} largest difference", "met": worst_dd <= 0.2},
        {"goal": "ablation: start-stop failure without the smoother",
         "measured": f"{ab['without_smoother']['stops_after_moving']} stops without the smoother, {ab['with_smoother']['stops_after_moving']} stops with it; "
                     f"markers found in {ab['without_smoother']['marker_rate']:.1%} of frames without it",
         "met": ab["without_smoother"]["stops_after_moving"] > ab["with_smoother"]["stops_after_moving"]},
        {"goal": "faults: the oisac follower never comes closer than the collision radius and recovers",
         "measured": f"{closest:.3f} m closest", "met": recovered},
        {"goal": "ablation: queue 50 grows the display delay more than 10x",
         "measured": f"{q['queue_50']['mean_display_delay_s']:.3f} s mean delay (queue 1: {q['queue_1']['mean_display_delay_s']:.3f} s)",
         "met": q["queue_50"]["mean_display_delay_s"] > 10 * q["queue_1"]["mean_display_delay_s"]},
        {"goal": f"robot model in force: {rm['name']}",
         "measured": f"latency {rm['latency_mean'] * 1e3:.0f} +- {rm['latency_std'] * 1e3:.0f} ms, base time constant "
                     f"{rm['follower_tau'] * 1e3:.0f} ms + {rm['dead_time'] * 1e3:.0f} ms dead time, slip {rm['slip_std']:.1%} (standard deviation)",
         "met": None},
    ]  # fmt: skip


def cell(x: Any) -> str:
    """A Markdown table cell: ``|`` escaped, booleans as yes/no, None as a dash."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    return str(x).replace("|", "\\|")


def fmt(x: Any) -> str:
    """A table value: ``-`` for None or NaN, four significant digits for floats."""
    if x is None:
        return "-"
    if isinstance(x, float):
        return "-" if math.isnan(x) else f"{x:.4g}"
    return str(x)
