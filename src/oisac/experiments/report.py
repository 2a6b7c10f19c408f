"""``oisac experiments``: every scenario for both followers, a Markdown report with plots.

Writes into the output folder: ``report.md``, ``metrics.json`` (rewritten after each stage, so
an interrupted run keeps what it finished), PNG plots, per-run CSV logs, the link tables, and
``sweep-store/experiments/``: every finished run, from which ``--resume`` goes on.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from oisac.experiments import ekf_tuning as et
from oisac.experiments import formation as fm
from oisac.experiments import link_bench as lb
from oisac.experiments import trials as tr
from oisac.experiments.goals import braking_levels, cell, fmt, goals, headline
from oisac.experiments.plots import plot_braking, plot_run_pair
from oisac.experiments.report_braking import braking_section
from oisac.experiments.report_io import _atomic_json, json_ready, machine_line, trials_section, write_log_csv
from oisac.experiments.security import forgery_campaign
from oisac.experiments.sweep import STORE_DIR, ResultStore, Sweep, Task, engine_for, task_key
from oisac.link.layout import ScreenLayout
from oisac.link.receiver import MAX_KEYED_DECODES
from oisac.sim.robot import RobotModel
from oisac.sim.runner import RunLog
from oisac.sim.scenario import builtin_scenarios

__all__ = ["braking_levels", "headline", "json_ready", "run_experiments", "stage_seconds", "write_log_csv"]

Progress = Callable[[str, int, int], None]  # stage, done, total


#: The main job's stages with progress, in order, and their wall time (s) in the run measured for
#: the README (2-core AMD EPYC, quiet, 2026-12-21, session 8): the overall ETA weighs them so.
STAGE_SECONDS = {"formation runs": 43.0, "braking": 249.0, "faults": 47.0, "link tables": 102.0}
#: Seconds of one scenario trial of every follower (``--trials``), in the same run's terms (45 s
#: measured in session 6's run, scaled as the formation stage went, 49 to 43 s).
TRIAL_SECONDS = 40.0


def stage_seconds(trials: int | None = None) -> dict[str, float]:
    """The stages' expected wall times (s) for the ETA: :data:`STAGE_SECONDS`, scaled for ``trials``."""
    if trials is None:
        return dict(STAGE_SECONDS)
    return {
        "formation runs": STAGE_SECONDS["formation runs"],
        "scenario trials": TRIAL_SECONDS * (trials - 1),
        "braking": STAGE_SECONDS["braking"] * trials / 10,
        "faults": STAGE_SECONDS["faults"],
        "link tables": STAGE_SECONDS["link tables"],
    }


def run_experiments(
    out: Path,
    quick: bool = False,
    workers: int | Sweep = 2,
    progress: Progress | None = None,
    trials: int | None = None,
    resume: bool = False,
    layout: ScreenLayout | None = None,
) -> dict[str, Any]:
    """Run every experiment and write the report; returns the metrics.

    Every run is a task of the sweep engine, kept in ``out/sweep-store/experiments`` as it finishes.

    Args:
        out: Output folder (created).
        quick: A smoke pass: 2 braking trials per level instead of 10, formation runs of 30 s
            (the U-shape whole), three fault cases instead of seven, 30 link-table frames per
            point instead of 200, 2000 forged frames instead of 20000.
        workers: Local worker processes, or a running :class:`~oisac.experiments.sweep.Sweep`.
        progress: Called with ``(stage, done, total)``.
        trials: Monte Carlo trials (>= 2) per braking level and per scenario and follower,
            summarised by mean, standard deviation and 95% t-interval; None: the default pass.
        resume: Load the runs an interrupted pass into ``out`` finished instead of running them.
        layout: The link tables' default-mode layout (None: built-in; formation runs keep theirs).
    """
    with engine_for(workers) as engine:
        store = ResultStore(out / STORE_DIR / "experiments", resume=resume)
        return _run_experiments(out, quick, engine, store, progress, trials, layout)


def _run_experiments(
    out: Path,
    quick: bool,
    engine: Sweep,
    store: ResultStore,
    progress: Progress | None,
    trials: int | None,
    layout: ScreenLayout | None = None,
) -> dict[str, Any]:
    workers = engine
    out.mkdir(parents=True, exist_ok=True)
    logs_dir = out / "logs"
    logs_dir.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    metrics: dict[str, Any] = {"machine": machine_line(), "quick": quick}
    mpath = out / "metrics.json"

    def stage(name: str, total: int) -> Callable[[int], None]:
        done = [0]

        def step(n: int) -> None:
            done[0] += n
            if progress is not None:
                progress(name, done[0], total)

        return step

    # EKF: tuned once (`oisac tune-ekf`) on its own scenarios and seeds, read from the package
    tuning = et.tuned_ekf_document()
    ekf, ekf_best = et.tuned_ekf(), et.best_on_test_ekf()
    metrics["robot_model"] = RobotModel.turtlebot2().summary()
    metrics["ekf_settings"] = asdict(ekf)
    metrics["ekf_best_on_test_settings"] = asdict(ekf_best)
    metrics["ekf_tuning"] = tuning
    _atomic_json(mpath, metrics)

    # experiments 1 and 3: every follower
    sc = builtin_scenarios()
    runs = ["circle", "circle_feasible", "straight", "u_shape"]
    followers = fm.FOLLOWERS
    jobs: list[fm.Job] = []
    ran: dict[str, Any] = {}
    for name in runs:
        s = sc[name].with_(duration=min(sc[name].duration, 30.0)) if quick and name != "u_shape" else sc[name]
        jobs += [(s, f, ekf if f == "ekf" else None, s.seed) for f in followers]
        ran[name] = s
    # ablations: no smoother (start-stop), queue size 50 (stale packets)
    no_smooth = sc["circle"].with_(name="circle_no_smoother", follower={"smoother": False})
    queue50 = sc["u_shape"].with_(name="u_shape_queue50", queue_size=50)
    jobs += [(no_smooth, "oisac", None, no_smooth.seed), (queue50, "oisac", None, queue50.seed)]
    logs = fm.run_many(jobs, workers, stage("formation runs", len(jobs)), store=store)
    by: dict[tuple[str, str], RunLog] = {(log.scenario.name, log.follower): log for log in logs}
    for log in logs:
        write_log_csv(log, logs_dir / f"{log.scenario.name}_{log.follower}.csv")
    res: dict[str, Any] = {}
    settle = 15.0 if quick else 30.0
    for name in ("circle", "circle_feasible", "straight"):
        res[name] = {f: fm.steady_errors(by[(name, f)], settle) for f in followers}
        res[name]["settle_s"] = settle
    res["u_shape"] = {
        f: {
            "segments": fm.segment_errors(by[("u_shape", f)], skip=5.0),
            "info_age_v_s": fm.information_age(by[("u_shape", f)], "v_hat"),
            "info_age_omega_s": fm.information_age(by[("u_shape", f)], "omega_hat"),
        }
        for f in followers
    }
    rx = by[("u_shape", "oisac")]
    got = ~np.isnan(rx.column("v_rx"))
    res["u_shape"]["received_vs_true_max_abs"] = {
        "v": float(np.abs(rx.column("v_rx")[got] - rx.column("v_l")[got]).max()),
        "omega": float(np.abs(rx.column("omega_rx")[got] - rx.column("omega_l")[got]).max()),
    }
    ns = by[("circle_no_smoother", "oisac")]
    sm = by[("circle", "oisac")]
    res["ablation_no_smoother"] = {
        label: {
            "marker_rate": float(np.mean([f["found"] for f in log.frames])),
            "packet_rate": float(np.mean([f["ok"] for f in log.frames])),
            "stops_after_moving": int(np.sum(np.diff((np.abs(log.column("v_f")) < 1e-3).astype(int)) == 1)),
            "max_blur_px": float(max(f["blur_px"] for f in log.frames)),
            **fm.steady_errors(log, 15.0 if quick else 20.0),
        }
        for label, log in (("with_smoother", sm), ("without_smoother", ns))
    }
    q50 = by[("u_shape_queue50", "oisac")]
    q1 = by[("u_shape", "oisac")]
    res["ablation_queue50"] = {
        label: {
            "mean_display_delay_s": float(np.mean(log.display_delays)),
            "info_age_v_s": fm.information_age(log, "v_hat"),
            "segments": fm.segment_errors(log, skip=5.0),
        }
        for label, log in (("queue_1", q1), ("queue_50", q50))
    }
    metrics["formation"] = res
    _atomic_json(mpath, metrics)
    if trials is not None:  # trial 0 of each scenario is the run above
        settles = {name: 5.0 if name == "u_shape" else settle for name in runs}
        first = {(n, f): fm.steady_errors(by[(n, f)], settles[n]) for n in runs for f in followers}
        scenario_trials = tr.scenario_trials(
            {n: (ran[n], settles[n]) for n in runs},
            followers,
            ekf,
            trials,
            engine,
            stage("scenario trials", (trials - 1) * len(runs) * len(followers)),
            store,
            first,
        )
    for name, title, path, velocity in (
        ("circle", "circle (paper's set-point)", "circle.png", False),
        ("circle_feasible", "circle (holdable set-point)", "circle_feasible.png", False),
        ("u_shape", "U-shape", "u_shape.png", True),
    ):
        plot_run_pair({f: by[(name, f)] for f in followers}, title, out / path, velocity=velocity)
    plot_run_pair(
        {"with smoother": sm, "without smoother": ns}, "start-stop ablation", out / "ablation_smoother.png"
    )

    # experiment 2: braking, every follower, the EKF twice (tuned; best on the test scenarios)
    n_braking = trials or (2 if quick else 10)
    ekfs = {"ekf": ekf, "ekf_best": ekf_best}
    kinds = len(fm.braking_variants(fm.BRAKING_LEVELS[0])) - 1 + len(set(ekfs.values()))  # EKFs apart
    n_runs = n_braking * len(fm.BRAKING_LEVELS) * kinds
    braking = fm.braking_sweep(
        ekfs, trials=n_braking, workers=workers, progress=stage("braking", n_runs), store=store
    )
    metrics["braking"] = {
        "trials": n_braking,
        "drive_s": fm.BRAKING_DRIVE_S,
        "stop_s": fm.BRAKING_STOP_S,
        "levels": braking_levels(braking),
        "runs": braking,
    }
    _atomic_json(mpath, metrics)
    plot_braking(braking, out / "braking.png")

    # faults (safety and recovery)
    # the quick pass: one dropout, the occlusion and the dead stop only
    cases = [fm.FAULT_CASES[k] for k in (1, 4, 6)] if quick else list(fm.FAULT_CASES)
    metrics["faults"] = fm.fault_table(
        ekf, workers, stage("faults", 2 * len(cases)), cases=cases, store=store
    )
    _atomic_json(mpath, metrics)
    if trials is not None:
        metrics["trials"] = {
            "n": trials,
            "interval": tr.INTERVAL,
            "braking": tr.braking_intervals(braking),
            "scenarios": scenario_trials,
        }
        _atomic_json(mpath, metrics)

    # forged frames against a keyed receiver
    n_forged = 2000 if quick else 20000
    forgery = Task(task_key(forgery_campaign, n_forged), forgery_campaign, (n_forged,))
    metrics["forgery"] = engine.run([forgery], store)[0]
    _atomic_json(mpath, metrics)

    # display delay (Table III)
    metrics["display_delay"] = fm.display_delay_table()
    _atomic_json(mpath, metrics)

    # link tables, fewer frames than the full link bench
    points, metrics["link"] = lb.link_tables(out / "link_tables.png", quick, workers, stage, store, layout)
    metrics["headline"] = headline(metrics)
    metrics["goals"] = goals(metrics)
    metrics["elapsed_s"] = time.perf_counter() - t0
    _atomic_json(mpath, metrics)
    (out / "report.md").write_text(_report(metrics, lb.format_table(points)))
    return metrics


def _ekf_text(e: dict[str, Any]) -> str:
    return f"q_v = {e['q_v']:g}, q_omega = {e['q_omega']:g}, q_pose = {e['q_pose']:g}, r_xy = {e['r_xy']:g} m, r_gamma = {e['r_gamma']:g} rad"


def _report(m: dict[str, Any], link_table: str) -> str:
    f = m["formation"]
    lines = [
        "# oisac experiments",
        "",
        f"Machine: {m['machine']}. Quick pass: {'yes' if m['quick'] else 'no'}. Elapsed {m['elapsed_s']:.0f} s.",
        "All errors are true formation errors (ground truth); the followers saw the leader only through",
        "rendered camera images, the receiver and the display pipeline (f_pub 20 Hz, T_tx 60 ms, N_q 1).",
        "",
        "## Goals",
        "",
        "| goal | measured | met |",
        "|---|---|---|",
    ]
    lines += [f"| {cell(g['goal'])} | {cell(g['measured'])} | {cell(g['met'])} |" for g in m["goals"]]
    tun = m["ekf_tuning"]
    lines += [
        "",
        "## Headline",
        "",
        "```json",
        json.dumps(json_ready(m["headline"]), indent=1),
        "```",
        "",
        "## Followers",
        "",
        "All three run on the same robot model. `oisac`: our design (default link mode, planar pose, velocity",
        "prediction from the leader's transmitted acceleration state, braking at up to 1.0 m/s^2). `paper`: the paper",
        "as written (paper link mode, closed-form pose, no prediction, symmetric 0.5 m/s^2 smoother, its fixed-bound",
        "gate). `ekf`: the benchmark, the leader's velocity estimated by an EKF from the pose of every camera frame",
        "(at its exposure stamp) and the Kobuki odometry; same law, smoother and gate as oisac.",
        "",
        "## EKF follower settings",
        "",
        f"Tuned: **{_ekf_text(m['ekf_settings'])}**, chosen by {tun['tuned_chosen_by']}.",
        f"Best on the test scenarios (labelled, not a fair benchmark): **{_ekf_text(m['ekf_best_on_test_settings'])}**, "
        f"chosen by {tun.get('best_on_test_chosen_by', '-')}.",
        "",
        "| q | r_xy (m) | r_gamma (rad) | tuning RMS (m + rad) | tuning slow-down shortfall (m) | tuning cost | test braking mean (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {g['q_v']:g} | {g['r_xy']:g} | {g['r_gamma']:g} | {g['tuning_rms']:.4f} | {g['tuning_decel_shortfall_m']:.4f} "
        f"| {g['tuning_cost']:.4f} | {fmt(g.get('test_braking_mean_m'))} |"
        for g in tun["grid"]
    ]
    lines += ["", "## Experiment 1: constant velocity", ""]
    lines += [
        "The paper's set-point on its circle, s_bar = [0.75, 0, pi/6], cannot be held by any follower: a fixed",
        "relative pose on a circle needs x_bar * omega = v * sin(gamma_bar), i.e. gamma_bar = asin(0.6). Both are reported.",
        f"Errors after {f['circle']['settle_s']:.0f} s (convergence). Every run's robot first calibrates its camera's yaw",
        "on a 20 s straight (camera_yaw_drive, the run's seed); the oisac and ekf followers start from that estimate,",
        "the paper's follower calibrates nothing (oisac.experiments.camera_calibration).",
        "",
        "| scenario | follower | max abs eps_x (m) | eps_y (m) | eps_gamma (rad) | RMS eps_x (m) | RMS eps_y (m) | RMS eps_gamma (rad) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    followers = [k for k in f["circle"] if k != "settle_s"]
    for name in ("circle", "circle_feasible", "straight"):
        for fol in followers:
            e = f[name][fol]
            lines.append(
                f"| {name} | {fol} | {e['eps_x_max_abs']:.4f} | {e['eps_y_max_abs']:.4f} | {e['eps_gamma_max_abs']:.4f} "
                f"| {e['eps_x_rms']:.4f} | {e['eps_y_rms']:.4f} | {e['eps_gamma_rms']:.4f} |"
            )
    lines += ["", "![circle](circle.png)", "", "![circle, holdable](circle_feasible.png)", ""]
    lines += braking_section(m)
    if "trials" in m:
        lines += trials_section(m["trials"])
    lines += [
        "## Experiment 3: U-shape",
        "",
    ]
    lines += [
        "| segment | follower | RMS eps_x (m) | RMS eps_y (m) | RMS eps_gamma (rad) |",
        "|---|---|---|---|---|",
    ]
    for k, o in enumerate(f["u_shape"]["oisac"]["segments"]):
        for fol in followers:
            e = f["u_shape"][fol]["segments"][k]
            lines.append(
                f"| {o['segment']} ({o['start']:.0f}-{o['end']:.0f} s) | {fol} | {e['eps_x_rms']:.4f} | {e['eps_y_rms']:.4f} "
                f"| {e['eps_gamma_rms']:.4f} |"
            )
    rv = f["u_shape"]["received_vs_true_max_abs"]
    lines += [
        "",
        "Information age of the leader's velocity changes (s): "
        + "; ".join(
            f"{fol} v {f['u_shape'][fol]['info_age_v_s']}, omega {f['u_shape'][fol]['info_age_omega_s']}"
            for fol in followers
        )
        + " (the EKF's lag).",
        f"Received velocity against the leader's true velocity at the same control step: max |dv| {rv['v']:.4f} m/s, "
        f"max |domega| {rv['omega']:.4f} rad/s (quantisation is 0.0006 / 0.0002; the rest is the display pipeline's delay).",
        "",
        "![U-shape](u_shape.png)",
        "",
        "## Display delay (paper Table III)",
        "",
        "| N_q | mean delay (s) | p95 (s) | paper (s) | difference |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['queue_size']} | {r['mean_delay_s']:.3f} | {r['p95_delay_s']:.3f} | {fmt(r['paper_s'])} | {r['rel_diff']:+.0%} |"
        for r in m["display_delay"]
    ]
    ab, q = f["ablation_no_smoother"], f["ablation_queue50"]
    lines += [
        "",
        "## Ablations",
        "",
        "| run | marker rate | packet rate | stops after moving | max abs eps_x | max abs eps_y |",
        "|---|---|---|---|---|---|",
    ]
    for label in ("with_smoother", "without_smoother"):
        a = ab[label]
        lines.append(
            f"| circle, {label.replace('_', ' ')} | {a['marker_rate']:.3f} | {a['packet_rate']:.3f} | {a['stops_after_moving']} "
            f"| {a['eps_x_max_abs']:.4f} | {a['eps_y_max_abs']:.4f} |"
        )
    lines += [
        "",
        "![no smoother](ablation_smoother.png)",
        "",
        "| U-shape | mean display delay (s) | info age v (s) | RMS eps_x per segment |",
        "|---|---|---|---|",
    ]
    for label in ("queue_1", "queue_50"):
        a = q[label]
        segs = ", ".join(f"{s['eps_x_rms']:.3f}" for s in a["segments"])
        lines.append(
            f"| {label.replace('_', ' ')} | {a['mean_display_delay_s']:.3f} | {a['info_age_v_s']} | {segs} |"
        )
    fg = m["forgery"]
    lines += [
        "",
        "## Forged frames",
        "",
        f"{fg['frames']:.0f} forged frames (valid Reed-Solomon codewords with the auth flag, random payload and tag, no key)",
        f"against a keyed receiver: **{fg['accepted']:.0f} accepted**. Bound per frame {fg['bound_per_frame']:.2e} (the two copies averaged,",
        f"then each alone), one forgery per {fg['hours_to_forgery_at_30fps']:.1f} h of continuous forging at 30 fps. With several forged screens",
        f"in view at once the receiver decodes at most {MAX_KEYED_DECODES} copies per image: {fg['bound_per_image']:.2e} per image, one forgery per",
        f"{fg['hours_to_forgery_at_30fps_many_screens']:.1f} h. `benchmarks/bench_forgery.py` runs 10^6.",
    ]
    lines += [
        "",
        "## Faults",
        "",
        "The leader drives straight at 0.3 m/s in formation (s_bar x = 0.75 m); one fault at 12 s. Ground truth:",
        f"closest distance between the robots' origins (collision radius {fm.COLLISION_RADIUS} m), the largest formation",
        "error from the fault to 3 s after it, and the time after it until the error stays below 5 cm for 2 s.",
        "",
        "| fault | follower | closest (m) | max abs eps_x (m) | max abs eps_y (m) | recovered after (s) | finite commands |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['fault']} | {r['follower']} | {r['min_distance_m']:.3f} | {r['max_abs_eps_x_m']:.3f} | {r['max_abs_eps_y_m']:.3f} "
        f"| {fmt(r['recovery_s'])} | {'yes' if r['finite_commands'] else 'NO'} |"
        for r in m["faults"]
    ]
    lines += [
        "",
        f"## Link tables ({m['link']['frames_per_point']} frames per point)",
        "",
        link_table,
        "![link](link_tables.png)",
        "",
    ]
    return "\n".join(lines)
