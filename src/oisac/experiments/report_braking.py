"""The report's braking section (paper experiment 2): every follower, and what each piece of the link buys."""

from __future__ import annotations

from typing import Any

from oisac.control.preview import PLAN_HORIZON
from oisac.experiments import formation as fm
from oisac.experiments.goals import num

__all__ = ["braking_section"]

#: The followers of the main table, in its column order, with their headers.
_MAIN = (
    ("oisac", "oisac, stop planned (m)"),
    ("oisac_unplanned", "oisac, stop unannounced (m)"),
    ("paper", "paper (m)"),
    ("ekf", "EKF tuned (m)"),
    ("ekf_best", "EKF best-on-test (m)"),
)
_RATIOS = (
    ("ratio_vs_tuned_ekf", "EKF / oisac"),
    ("ratio_vs_best_ekf", "EKF best / oisac"),
    ("unplanned_ratio_vs_tuned_ekf", "EKF / oisac unannounced"),
    ("unplanned_ratio_vs_best_ekf", "EKF best / oisac unannounced"),
    ("paper_ratio_vs_tuned_ekf", "EKF / paper"),
    ("paper_ratio_vs_best_ekf", "EKF best / paper"),
)
#: What the leader tells, piece by piece: (follower label, what it uses).
_PIECES = (
    ("oisac_command", "the leader's velocity command only (no prediction)"),
    (
        "oisac_unplanned",
        "+ its acceleration state: the velocity predicted over the link's and the base's delay",
    ),
    ("oisac", f"+ its planner's next step: the stop shown {PLAN_HORIZON:g} s ahead"),
)


def _mean_sd(r: dict[str, Any], fol: str) -> str:
    sd = r.get(f"{fol}_std_m")
    return num(r.get(f"{fol}_mean_m"), ".4f") + ("" if sd is None else f" +- {sd:.4f}")


def _main_table(b: dict[str, Any]) -> list[str]:
    head = ["v_l (m/s)", *(h for _, h in _MAIN), "oisac offset (m)", *(h for _, h in _RATIOS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in b["levels"]:
        cells = [f"{r['v_l']:.1f}", *(_mean_sd(r, fol) for fol, _ in _MAIN)]
        cells.append(num(r.get("oisac_offset_mean_m"), "+.4f"))
        cells += [num(r.get(key), ".2f", "x") for key, _ in _RATIOS]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _pieces_table(b: dict[str, Any]) -> list[str]:
    levels = b["levels"]
    head = ["what the follower uses", *(f"{r['v_l']:.1f} m/s" for r in levels)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for fol, what in _PIECES:
        lines.append("| " + " | ".join([what, *(num(r.get(f"{fol}_mean_m"), ".4f") for r in levels)]) + " |")
    return lines


def braking_section(m: dict[str, Any]) -> list[str]:
    """The braking section's Markdown lines, from the metrics of ``oisac experiments``."""
    b = m["braking"]
    rm = m["robot_model"]
    display_s = float(m["display_delay"][0]["mean_delay_s"]) + 0.025  # plus the wait for the next publication
    cam_s = float(rm["latency_mean"])
    base_s = float(rm["follower_tau"]) + float(rm["dead_time"])
    tau_s = display_s + cam_s + 0.05 + base_s
    lines = [
        "## Experiment 2: braking distance",
        "",
        f"{b['trials']} trials per level (seeds {fm.BRAKING_SEED0}...), mean +- standard deviation over the trials. Each trial",
        f"starts in formation (both robots driving at v_l, the follower at its set-point), drives {b['drive_s']:.0f} s, and",
        f"the leader brakes at 0.5 m/s^2 to a stop ({b['stop_s']:.0f} s). Braking distance: the largest shortfall of the true",
        "x below its set-point after the braking moment (SPEC), including the standing offset that calibration",
        "errors leave before braking (its mean is the `offset` column). `ekf_best` is the EKF setting best on these",
        "test trials themselves. Ratios: EKF mean / follower mean.",
        "",
        f"*Stop planned*: the leader's planner scheduled the stop, and its screen shows it {PLAN_HORIZON:g} s ahead",
        "(plan packets, on every fourth screen update, twice in a row); the oisac follower starts braking when the",
        "stop is due. *Stop unannounced*: the same follower and trials, the leader's screen shows no plan (an emergency",
        "stop, or a leader without a planner). The paper's and the EKF followers read no plans (the paper's link cannot",
        "carry them; the EKF reads no packets).",
        "",
        *_main_table(b),
        "",
        "What each piece of what the leader tells buys (oisac's mean braking distance, m):",
        "",
        *_pieces_table(b),
        "",
        "What braking adds beyond the standing offset (mean of the braking distance minus the mean shortfall in the",
        "2 s before braking, per trial, floored at 0; at 0.6 m/s a follower whose base is slower than the leader's",
        "trails behind at its own 0.6 m/s cap, and the oisac and EKF followers hold the gap their safety filter",
        "needs to survive a dead stop (0.40 m + 0.6 m/s x 0.27 s + 0.6^2 / 2 m = 0.74 m, plus the pose errors),",
        "none of which the SPEC's braking distance counts):",
        "",
        "| v_l (m/s) | " + " | ".join(h for _, h in _MAIN) + " |",
        "|---|" + "---|" * len(_MAIN),
    ]
    lines += [
        f"| {r['v_l']:.1f} | "
        + " | ".join(num(r.get(f"{fol}_beyond_offset_mean_m"), ".4f") for fol, _ in _MAIN)
        + " |"
        for r in b["levels"]
    ]
    lines += [
        "",
        "The paper (Fig. 4): its follower brakes within 0.08 m at every level, 3-5x shorter than its EKF benchmark.",
        "Where the paper follower here does not reach that, the reason is arithmetic: a follower that brakes no harder",
        "than the leader (the symmetric 0.5 m/s^2 smoother) and learns of the braking tau seconds late falls v_l * tau",
        f"behind. Here tau = display ({display_s:.3f} s) + camera latency ({cam_s:.3f} s) + half a control period",
        f"(0.05 s) + base dead time and lag ({base_s:.3f} s) = {tau_s:.2f} s, i.e. {tau_s * 0.3:.3f} m at 0.3 m/s and",
        f"{tau_s * 0.6:.3f} m at 0.6 m/s. The paper's <= 0.08 m at 0.6 m/s needs tau <= 0.13 s, or braking harder than",
        "the leader, which oisac does (1.0 m/s^2) together with predicting the leader's velocity over the delay, or",
        "knowing of the stop before it starts, which only the leader's plan can tell.",
        "",
        "![braking](braking.png)",
        "",
    ]
    return lines
