"""Packet loss of the screen-camera link against distance and view angle (paper Tables I, II).

Every point renders random packets, captures them through the camera model with randomised
blur, noise, JPEG quality, display levels and background (drawn per frame by a camera preset,
:mod:`oisac.sim.presets`: ``standard`` or ``kinect``), and decodes them with one stateful
receiver, as frames of one video. Reported per point (SPEC "Measurements"): packet loss rate
over frames with the whole screen in view, wrong packets accepted (counted apart from loss),
and the error of the detected marker centres against the camera model's truth.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oisac.errors import InputError
from oisac.experiments.sweep import ResultStore, Sweep, Task, engine_for, task_key
from oisac.files import write_text_atomic
from oisac.link.codec import DEFAULT_VALUE_BITS, PAPER_VALUE_BITS
from oisac.link.layout import ScreenLayout
from oisac.link.packet import SEQ_MODULUS, Mode, Packet, VelocityLimits
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.backgrounds import BackgroundBank
from oisac.sim.camera_model import CameraModel
from oisac.sim.presets import CameraPreset, preset

__all__ = [
    "PAPER_TABLE_I",
    "PAPER_TABLE_II",
    "LinkPoint",
    "check_points",
    "format_table",
    "layout_json",
    "link_tables",
    "plot_link_bench",
    "run_link_bench",
    "run_point",
]

PAPER_TABLE_I = {
    0.5: 0.005, 0.6: 0.006, 0.7: 0.007, 0.8: 0.008, 0.9: 0.010, 1.0: 0.011,
    1.1: 0.017, 1.2: 0.028, 1.3: 0.057, 1.4: 0.102, 1.5: 0.357,
}  # fmt: skip
PAPER_TABLE_II = {0: 0.007, 10: 0.008, 20: 0.010, 30: 0.010, 40: 0.011, 50: 0.013}

DEFAULT_DISTANCES = tuple(round(0.5 + 0.1 * k, 1) for k in range(26))  # 0.5 ... 3.0 m
DEFAULT_ANGLES = (0, 10, 20, 30, 40, 50, 60)  # degrees, at 1.0 m


@dataclass(frozen=True)
class LinkPoint:
    """Result of one table point.

    Attributes:
        table: ``"distance"`` (Table I) or ``"angle"`` (Table II).
        mode: Link mode.
        distance_m: Camera to screen centre along the optical axis, metres.
        angle_deg: View angle gamma, degrees.
        frames: Frames captured.
        in_view: Frames with the whole screen inside the image.
        lost: In-view frames that gave no accepted packet.
        wrong: Accepted packets whose value differs from the sent one beyond quantisation.
        plr: ``lost / in_view``.
        point_err_median_px: Median over detections of the largest of the four point errors.
        point_err_p95_px: 95th percentile of the same.
        detected: Frames whose four markers were found.
        camera_preset: Name of the camera preset the frames were drawn with.
    """

    table: str
    mode: str
    distance_m: float
    angle_deg: float
    frames: int
    in_view: int
    lost: int
    wrong: int
    plr: float
    point_err_median_px: float | None
    point_err_p95_px: float | None
    detected: int
    camera_preset: str = "standard"

    @classmethod
    def measured(
        cls,
        table: str,
        mode: Mode,
        distance_m: float,
        angle_deg: float,
        counts: tuple[int, int, int, int],
        errors: Sequence[float],
        camera_preset: str = "standard",
    ) -> LinkPoint:
        """A point from its counts ``(frames, in_view, lost, wrong)`` and the point errors, px."""
        frames, in_view, lost, wrong = counts
        err = np.asarray(errors, dtype=np.float64)
        return cls(
            table=table,
            mode=mode.value,
            distance_m=distance_m,
            angle_deg=angle_deg,
            frames=frames,
            in_view=in_view,
            lost=lost,
            wrong=wrong,
            plr=lost / in_view if in_view else float("nan"),
            point_err_median_px=float(np.median(err)) if err.size else None,
            point_err_p95_px=float(np.percentile(err, 95)) if err.size else None,
            detected=int(err.size),
            camera_preset=camera_preset,
        )


def _is_wrong(sent: Packet, got: Packet, mode: Mode, limits: VelocityLimits) -> bool:
    bits = DEFAULT_VALUE_BITS if mode is Mode.DEFAULT else PAPER_VALUE_BITS
    tol_v = limits.v_max / ((1 << bits) - 1) + 1e-9
    tol_w = limits.omega_max / ((1 << bits) - 1) + 1e-9
    if abs(got.v - sent.v) > tol_v or abs(got.omega - sent.omega) > tol_w:
        return True
    return mode is Mode.DEFAULT and got.seq != sent.seq


def _preset(camera_preset: str | CameraPreset) -> CameraPreset:
    return camera_preset if isinstance(camera_preset, CameraPreset) else preset(camera_preset)


def run_point(
    table: str,
    mode: str,
    distance_m: float,
    angle_deg: float,
    frames: int,
    seed: Sequence[int],
    camera_preset: str | CameraPreset = "standard",
    layout: ScreenLayout | None = None,
) -> LinkPoint:
    """Measure one table point.

    Args:
        table: ``"distance"`` or ``"angle"`` (a label only).
        mode: Link mode.
        distance_m: Screen distance, metres.
        angle_deg: View angle, degrees.
        frames: Number of frames.
        seed: Entropy for this point's ``numpy.random.SeedSequence``.
        camera_preset: Camera preset (or its name) that draws each frame's effects.
        layout: The screen layout of renderer, camera model and receiver (None: the mode's
            built-in one).

    Returns:
        The measured point.

    Raises:
        InputError: Unknown mode or preset name.
    """
    link_mode = Mode.parse(mode)
    cam_preset = _preset(camera_preset)
    rng = np.random.default_rng(np.random.SeedSequence(list(seed)))
    limits = VelocityLimits()
    renderer = FrameRenderer(layout, mode=link_mode, limits=limits)
    bank = BackgroundBank(rng)
    camera = CameraModel(rng, layout=renderer.layout, backgrounds=bank)
    receiver = Receiver(renderer.layout, mode=link_mode, limits=limits)
    screen = np.empty((renderer.layout.height_px, renderer.layout.width_px), dtype=np.uint8)
    in_view = lost = wrong = 0
    errors: list[float] = []  # one per detection
    for _ in range(frames):
        sent = Packet(
            v=float(rng.uniform(-limits.v_max, limits.v_max)),
            omega=float(rng.uniform(-limits.omega_max, limits.omega_max)),
            seq=int(rng.integers(SEQ_MODULUS)) if link_mode is Mode.DEFAULT else None,
        )
        renderer.render(sent, out=screen)
        # a little jitter so that frames do not sample identical pixel grids
        pose0 = RelativePose.from_screen_distance(
            distance_m + float(rng.uniform(-0.005, 0.005)),
            math.radians(angle_deg + float(rng.uniform(-0.5, 0.5))),
        )
        pose = RelativePose(pose0.x, pose0.y + float(rng.uniform(-0.01, 0.01)), pose0.gamma)
        shot = camera.capture(screen, pose, cam_preset.draw(rng, distance_m))
        result = receiver.receive(shot.image)
        if result.points is not None:
            errors.append(float(np.abs(result.points - shot.points).max()))
        if not shot.screen_in_view:
            continue
        in_view += 1
        if result.packet is None:
            lost += 1
        elif _is_wrong(sent, result.packet, link_mode, limits):
            wrong += 1
    return LinkPoint.measured(
        table, link_mode, distance_m, angle_deg, (frames, in_view, lost, wrong), errors, cam_preset.name
    )


def _tasks(
    distances: Iterable[float], angles: Iterable[float], modes: Iterable[str]
) -> list[tuple[str, str, float, float]]:
    tasks = []
    for mode in modes:
        Mode.parse(mode)
        tasks += [("distance", mode, float(d), 0.0) for d in distances]
        tasks += [("angle", mode, 1.0, float(a)) for a in angles]
    return tasks


def check_points(
    frames: int, distances: Iterable[float], angles: Iterable[float], modes: Iterable[str]
) -> list[tuple[str, str, float, float]]:
    """The table points ``(table, mode, distance, angle)`` of a link bench, its arguments checked.

    Raises:
        InputError: ``frames`` < 1, a distance outside [0.2, 10] m, an angle outside [0, 80]
            degrees, or an unknown mode.
    """
    if frames < 1:
        raise InputError(f"frames must be at least 1, got {frames}")
    distances, angles = list(distances), list(angles)
    if any(not 0.2 <= d <= 10 for d in distances):
        raise InputError("distances must lie in [0.2, 10] m")
    if any(not 0 <= a <= 80 for a in angles):
        raise InputError("angles must lie in [0, 80] degrees")
    return _tasks(distances, angles, modes)


def _point_seed(seed: int, task: tuple[str, str, float, float], preset_name: str = "standard") -> list[int]:
    table, mode, d, a = task
    entropy = [
        seed,
        0 if table == "distance" else 1,
        0 if mode == "paper" else 1,
        round(d * 1000),
        round(a * 1000),
    ]
    if preset_name != "standard":  # the standard preset keeps the original streams
        entropy.append(zlib.crc32(preset_name.encode()))
    return entropy


def _write_json_atomic(path: Path, data: Any) -> None:
    write_text_atomic(path, json.dumps(data, indent=1, allow_nan=True))


def run_link_bench(
    frames: int = 1000,
    distances: Sequence[float] = DEFAULT_DISTANCES,
    angles: Sequence[float] = DEFAULT_ANGLES,
    modes: Sequence[str] = ("paper", "default"),
    seed: int = 1,
    workers: int | Sweep = 1,
    json_path: Path | None = None,
    progress: Callable[[int], object] | None = None,
    camera_preset: str | CameraPreset = "standard",
    store: ResultStore | None = None,
    layout: ScreenLayout | None = None,
) -> list[LinkPoint]:
    """Run every table point on the sweep engine; the JSON file is rewritten after each finished point.

    Args:
        frames: Frames per point (>= 1).
        distances: Table I distances, metres (0.2 ... 10).
        angles: Table II view angles at 1.0 m, degrees (0 ... 80).
        modes: Link modes to measure side by side.
        seed: Base seed; each point derives its own stream from it.
        workers: Local worker processes, or a running :class:`~oisac.experiments.sweep.Sweep`
            (results do not depend on either).
        json_path: Where to keep the results so far (written atomically), or None.
        progress: Called with the number of frames each finished point adds.
        camera_preset: Camera preset (or its name, ``standard`` or ``kinect``) for every point;
            its name enters the point seeds unless it is ``standard``.
        store: Where each finished point is kept (and looked for first, when resuming).
        layout: The default mode's screen layout (None: the built-in one); the paper mode keeps
            the paper's layout. A layout enters the points' task keys (not their seeds: every
            layout sees the same draws), so a store holds the points of several layouts apart.

    Returns:
        Points in table order (by table, mode, distance/angle).
    """
    if not isinstance(workers, Sweep) and workers < 1:
        raise InputError(f"workers must be at least 1, got {workers}")
    points = check_points(frames, distances, angles, modes)
    cam_preset = _preset(camera_preset)
    tasks = []
    for t in points:
        point_seed = _point_seed(seed, t, cam_preset.name)
        kwargs: dict[str, Any] = {"frames": frames, "seed": point_seed, "camera_preset": cam_preset}
        if layout is not None and t[1] == Mode.DEFAULT.value:  # the built-in layout keeps its keys
            kwargs["layout"] = layout
        tasks.append(Task(task_key(run_point, t, kwargs), run_point, t, kwargs))
    done: dict[tuple[str, str, float, float], LinkPoint] = {}

    def record(index: int, point: LinkPoint) -> None:
        done[points[index]] = point
        if json_path is not None:
            found = results_json(sorted_points(done), frames, seed, cam_preset.name, layout)
            _write_json_atomic(json_path, found)
        if progress is not None:
            progress(frames)

    with engine_for(workers) as engine:
        engine.run(tasks, store, record)
    return sorted_points(done)


def layout_json(layout: ScreenLayout | None) -> dict[str, Any]:
    """``{"layout": {"id": ..., fields...}}`` for a layout given, ``{}`` for the built-in one."""
    return {} if layout is None else {"layout": {"id": layout.layout_id, **asdict(layout)}}


def link_tables(
    plot: Path,
    quick: bool,
    workers: int | Sweep,
    stage: Callable[[str, int], Callable[[int], object]],
    store: ResultStore | None,
    layout: ScreenLayout | None = None,
) -> tuple[list[LinkPoint], dict[str, Any]]:
    """The main job's link tables: 200 frames a point (30 when ``quick``), both modes, plotted.

    Args:
        plot: The PNG to plot them to.
        quick: The smoke pass's fewer frames.
        workers: Local worker processes, or a running sweep engine.
        stage: Makes the progress callback from a stage's name and its frames in all.
        store: Where each finished point is kept.
        layout: The default mode's layout (None: the built-in one).

    Returns:
        The points, and the metrics' ``link`` entry.
    """
    frames = 30 if quick else 200
    step = stage("link tables", frames * 2 * (len(DEFAULT_DISTANCES) + len(DEFAULT_ANGLES)))
    points = run_link_bench(frames, workers=workers, progress=step, store=store, layout=layout)
    plot_link_bench(points, plot)
    return points, {"frames_per_point": frames, "points": [asdict(p) for p in points], **layout_json(layout)}


def sorted_points(done: dict[tuple[str, str, float, float], LinkPoint]) -> list[LinkPoint]:
    """Points ordered by table, mode, distance, angle."""
    return [done[k] for k in sorted(done)]


def results_json(
    points: Sequence[LinkPoint],
    frames: int,
    seed: int,
    camera_preset: str = "standard",
    layout: ScreenLayout | None = None,
) -> dict[str, Any]:
    """JSON-ready results with the paper's reference tables (and ``layout``'s fields and id, if given)."""
    return {
        "frames_per_point": frames,
        "seed": seed,
        "camera_preset": camera_preset,
        **layout_json(layout),
        "paper_table_i": {str(k): v for k, v in PAPER_TABLE_I.items()},
        "paper_table_ii": {str(k): v for k, v in PAPER_TABLE_II.items()},
        "points": [asdict(p) for p in points],
    }


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def format_table(points: Sequence[LinkPoint]) -> str:
    """Markdown tables (one per link table) with both modes side by side."""
    lines: list[str] = []
    presets = sorted({p.camera_preset for p in points})
    if presets:
        lines += [f"Camera preset: {', '.join(presets)}", ""]
    modes = sorted({p.mode for p in points}, key=lambda m: m != "paper")
    for table, key, label, ref in (
        ("distance", "distance_m", "distance (m)", PAPER_TABLE_I),
        ("angle", "angle_deg", "view angle (deg)", PAPER_TABLE_II),
    ):
        rows = [p for p in points if p.table == table]
        if not rows:
            continue
        header = f"| {label} | paper's PLR |"
        rule = "|---|---|"
        for m in modes:
            header += f" {m} PLR | {m} wrong | {m} err p95 (px) |"
            rule += "---|---|---|"
        lines += [header, rule]
        for value in sorted({getattr(p, key) for p in rows}):
            paper_ref = ref.get(round(value, 1) if table == "distance" else int(value))
            line = f"| {value:g} | {_fmt(paper_ref, '.3f')} |"
            for m in modes:
                hit = [p for p in rows if p.mode == m and getattr(p, key) == value]
                if hit:
                    p = hit[0]
                    line += f" {_fmt(p.plr, '.4f')} | {p.wrong} | {_fmt(p.point_err_p95_px, '.2f')} |"
                else:
                    line += " - | - | - |"
            lines.append(line)
        lines.append("")
    return "\n".join(lines)


def plot_link_bench(points: Sequence[LinkPoint], path: Path) -> None:
    """PNG plot of packet loss against distance and view angle, both modes and the paper."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for ax, table, key, label, ref in (
        (axes[0], "distance", "distance_m", "distance (m)", PAPER_TABLE_I),
        (axes[1], "angle", "angle_deg", "view angle (deg)", PAPER_TABLE_II),
    ):
        ax.plot(list(ref), list(ref.values()), "k:o", label="paper (measured)", ms=4)
        for mode, style in (("paper", "s-"), ("default", "o-")):
            rows = sorted(
                (p for p in points if p.table == table and p.mode == mode),
                key=lambda p: getattr(p, key),
            )
            if rows:
                ax.plot(
                    [getattr(p, key) for p in rows],
                    [p.plr for p in rows],
                    style,
                    label=f"oisac {mode} mode",
                    ms=4,
                )
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_ylim(0, 1.05)
        ax.set_xlabel(label)
        ax.set_ylabel("packet loss rate")
        ax.grid(True, alpha=0.3)
        ax.legend()
    axes[0].set_title("Table I: packet loss vs distance")
    axes[1].set_title("Table II: packet loss vs view angle (1.0 m)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
