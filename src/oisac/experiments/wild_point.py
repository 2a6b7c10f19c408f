"""Packet loss through the wild camera model (:mod:`oisac.sim.wild`), by distance and view angle.

Like :mod:`oisac.experiments.link_bench`, but every frame is captured by
:class:`~oisac.sim.wild.WildCamera` in randomised wild conditions: real photographs and bright
rooms, bezels, TN and IPS angular response, reflections, auto-exposure, a Bayer sensor, wide
blur and noise, and, with ``torn``, frames that catch the screen's content change (two screen
frames, a fresh random packet on each; their sequence numbers count up, as a leader's screen
counts them). One stateful receiver decodes the frames in order, as a
video of clips: every 20 frames a new room, panel and bezel (a cut), and within a clip the
leader stays near one random off-centre place with sub-millimetre jitter.

PLR counts in-view frames without an accepted packet; a *wrong* packet is an accepted packet
whose v or omega differ from the sent one beyond quantisation (10 bits over +-v_max, +-omega_max
in default mode, 8 bits in paper mode) or whose seq differs; for a torn frame either shown
packet is right.

``exposure``: ``camera`` leaves the exposure to the wild camera's own auto-exposure, metered on
the whole scene; ``screen`` has the follower meter it on the screen the receiver found
(:class:`~oisac.sensing.exposure.ExposureControl`: a manual exposure of at most 8 ms while a
screen decodes, the camera's auto-exposure with a bracket of compensations while none is), one
controller for the whole video, as a follower runs it.

Run ``python -m oisac.experiments.wild_point --frames N --seed S [--exposure screen]``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from oisac.errors import InputError
from oisac.experiments.link_bench import LinkPoint
from oisac.link.images import GrayFrame
from oisac.link.layout import ScreenLayout
from oisac.link.packet import SEQ_MODULUS, Mode, Packet, VelocityLimits
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.exposure import ExposureControl, ExposureRequest
from oisac.sim.wild import WildCamera, WildConditions, WildFrame, WildPose, random_pose
from oisac.sim.wild.pose import in_view

__all__ = [
    "DISTANCES",
    "EXPOSURES",
    "VIEW_ANGLES",
    "FrameRecord",
    "exposed",
    "is_wrong",
    "main",
    "reported_exposure",
    "run_wild_point",
]

DISTANCES = (0.5, 0.8, 1.0, 1.5, 1.8, 2.0, 2.5, 3.0)  # metres, at angle 0
VIEW_ANGLES = (0.0, 20.0, 40.0, 50.0, 60.0, -60.0)  # degrees, at 1.0 m
#: Frames per clip (one room, panel and bezel; the leader near one place).
CLIP_FRAMES = 20
#: Bits per velocity value (the brief's quantisation: 10 in default mode, 8 in paper mode).
VALUE_BITS = {Mode.DEFAULT: 10, Mode.PAPER: 8}
#: Who sets the exposure: the camera's auto-exposure, or the follower metering on the screen.
EXPOSURES = ("camera", "screen")


@dataclass(frozen=True)
class FrameRecord:
    """One captured frame's outcome and the conditions it was drawn in."""

    in_view: bool
    lost: bool
    wrong: bool
    torn: bool
    bezel_kind: str
    background_kind: str
    panel_type: str


def is_wrong(sent: Sequence[Packet], got: Packet, mode: Mode, limits: VelocityLimits) -> bool:
    """Whether ``got`` matches none of the ``sent`` packets within quantisation (and seq)."""
    levels = (1 << VALUE_BITS[mode]) - 1
    tol_v, tol_w = limits.v_max / levels + 1e-9, limits.omega_max / levels + 1e-9
    for p in sent:
        close = abs(got.v - p.v) <= tol_v and abs(got.omega - p.omega) <= tol_w
        if close and (mode is not Mode.DEFAULT or got.seq == p.seq):
            return False
    return True


def _packet(
    rng: np.random.Generator, mode: Mode, limits: VelocityLimits, after: Packet | None = None
) -> Packet:
    """A random velocity, in default mode with the sequence number after ``after``'s.

    A leader's screen counts its packets (the first number here is random). The number is drawn
    every time, so that every frame's conditions stay those drawn before the numbers counted.
    """
    v = float(rng.uniform(-limits.v_max, limits.v_max))
    omega = float(rng.uniform(-limits.omega_max, limits.omega_max))
    if mode is not Mode.DEFAULT:
        return Packet(v=v, omega=omega, seq=None)
    drawn = int(rng.integers(SEQ_MODULUS))
    seq = drawn if after is None or after.seq is None else (after.seq + 1) % SEQ_MODULUS
    return Packet(v=v, omega=omega, seq=seq)


def _jitter(rng: np.random.Generator, pose: WildPose, distance_m: float, camera: WildCamera) -> WildPose:
    """The clip's pose moved by up to 0.3 % of the distance (a new sub-pixel phase), kept in view."""
    d = 0.003 * distance_m
    moved = replace(
        pose, y=pose.y + float(rng.uniform(-d, d)), height=pose.height + float(rng.uniform(-d, d))
    )
    return moved if in_view(camera.geometry, moved) or not in_view(camera.geometry, pose) else pose


def run_frames(
    mode: str,
    distance_m: float,
    angle_deg: float,
    frames: int,
    seed: Sequence[int],
    layout: ScreenLayout | None = None,
    torn: bool = True,
    exposure: str = "camera",
    on_image: Callable[[np.ndarray], None] | None = None,
) -> tuple[LinkPoint, list[FrameRecord]]:
    """:func:`run_wild_point` with every frame's record; ``on_image`` is given every image taken."""
    if exposure not in EXPOSURES:
        raise InputError(f"exposure must be one of {', '.join(EXPOSURES)}, got {exposure!r}")
    control = ExposureControl() if exposure == "screen" else None
    link_mode = Mode.parse(mode)
    lay = layout or ScreenLayout.for_mode(link_mode)
    rng = np.random.default_rng(np.random.SeedSequence(list(seed)))
    limits = VelocityLimits()
    renderer = FrameRenderer(layout=lay, mode=link_mode, limits=limits)
    camera = WildCamera(rng, layout=lay)
    receiver = Receiver(mode=link_mode, layout=lay, limits=limits)
    old_packet = _packet(rng, link_mode, limits)
    old_screen = renderer.render(old_packet)
    records: list[FrameRecord] = []
    errors: list[float] = []
    scene = WildConditions.randomised(rng)
    pose = random_pose(rng, distance_m, angle_deg, 0.1, camera.geometry)
    for i in range(frames):
        if i > 0 and i % CLIP_FRAMES == 0:
            scene = WildConditions.randomised(rng)
            pose = random_pose(rng, distance_m, angle_deg, 0.1, camera.geometry)
        cond = WildConditions.randomised(rng, base=scene)
        if not torn:
            cond = replace(cond, tear_at=None)
        if control is not None:
            cond = exposed(cond, control.request())
        packet = _packet(rng, link_mode, limits, after=old_packet)
        screen = renderer.render(packet)
        pose = _jitter(rng, pose, distance_m, camera)
        shot = camera.capture((old_screen, screen) if torn else (screen,), pose, cond)
        if on_image is not None:
            on_image(shot.image)
        result = receiver.receive(shot.image)
        if control is not None:
            used = reported_exposure(shot)
            control.update(GrayFrame(shot.image).full(), result.points, used, result.packet is not None)
        is_torn = shot.tear_row is not None
        if result.points is not None:
            errors.append(float(np.abs(np.asarray(result.points) - shot.points).max()))
        sent = (old_packet, packet) if is_torn else (packet,)
        got = result.packet
        records.append(
            FrameRecord(
                in_view=shot.screen_in_view,
                lost=got is None,
                wrong=got is not None and is_wrong(sent, got, link_mode, limits),
                torn=is_torn,
                bezel_kind=cond.bezel_kind,
                background_kind=cond.background_kind,
                panel_type=cond.panel_type,
            )
        )
        old_packet, old_screen = packet, screen
    return _point(link_mode, distance_m, angle_deg, frames, records, errors), records


def reported_exposure(shot: WildFrame) -> float:
    """The exposure the wild camera reports it used for ``shot``: time (ms) x gain."""
    return float(shot.meta["exposure_ms"]) * float(shot.meta["gain"])


def exposed(cond: WildConditions, request: ExposureRequest) -> WildConditions:
    """The wild camera's conditions for an image taken as ``request`` asks.

    A manual request (exposure time x gain, ms) sets the exposure time it asks for (all of the
    exposure if it names none), longer where the camera's highest gain cannot make up the rest,
    and up to the camera's longest; the gain makes up the rest. An automatic one scales the
    auto-exposure's target (exposure compensation), up to the clipping level.
    """
    if not request.manual:
        return replace(cond, ae_target=min(1.0, cond.ae_target * request.value))
    asked = request.value if request.time_ms is None else request.time_ms
    t = min(cond.max_exposure_ms, max(0.02, asked, request.value / cond.max_gain))
    gain = min(cond.max_gain, max(1.0, request.value / t))
    return replace(cond, auto_exposure=False, exposure_ms=t, analog_gain=gain)


def _point(
    mode: Mode,
    distance_m: float,
    angle_deg: float,
    frames: int,
    records: list[FrameRecord],
    errors: list[float],
) -> LinkPoint:
    seen = [r for r in records if r.in_view]
    counts = (frames, len(seen), sum(r.lost for r in seen), sum(r.wrong for r in records))
    table = "distance" if angle_deg == 0 else "angle"
    return LinkPoint.measured(table, mode, distance_m, angle_deg, counts, errors)


def run_wild_point(
    mode: str,
    distance_m: float,
    angle_deg: float,
    frames: int,
    seed: Sequence[int],
    layout: ScreenLayout | None = None,
    torn: bool = True,
    exposure: str = "camera",
) -> LinkPoint:
    """Measure one point through the wild camera.

    Args:
        mode: Link mode.
        distance_m: Camera to screen centre along the optical axis, metres.
        angle_deg: View angle gamma, degrees.
        frames: Camera frames.
        seed: Entropy of this point's ``numpy.random.SeedSequence``.
        layout: Screen layout (the mode's default if None).
        torn: Give the camera two screen frames (older, newer), so that ~30 % of the frames
            catch the change; else one.
        exposure: ``camera`` (the camera's auto-exposure) or ``screen`` (the follower meters
            the exposure on the screen it found; see the module doc).

    Returns:
        The point (``LinkPoint`` of :mod:`oisac.experiments.link_bench`, same meanings).

    Raises:
        InputError: An unknown ``exposure``.
    """
    return run_frames(mode, distance_m, angle_deg, frames, seed, layout, torn, exposure)[0]


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def format_points(points: Sequence[LinkPoint], torn_counts: Sequence[int]) -> str:
    """Markdown table of the points."""
    lines = [
        "| distance (m) | view angle (deg) | frames | in view | torn | lost | PLR | wrong | err p95 (px) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for p, n_torn in zip(points, torn_counts, strict=True):
        lines.append(
            f"| {p.distance_m:g} | {p.angle_deg:g} | {p.frames} | {p.in_view} | {n_torn} | {p.lost} | "
            f"{_fmt(p.plr, '.4f')} | {p.wrong} | {_fmt(p.point_err_p95_px, '.2f')} |"
        )
    return "\n".join(lines)


def format_breakdown(records: Sequence[FrameRecord]) -> str:
    """Markdown table of in-view frames, losses and wrong packets by each condition."""
    lines = ["| condition | value | in view | lost | PLR | wrong |", "|---|---|---|---|---|---|"]
    for name in ("bezel_kind", "background_kind", "torn", "panel_type"):
        values = sorted({str(getattr(r, name)) for r in records})
        for value in values:
            group = [r for r in records if r.in_view and str(getattr(r, name)) == value]
            lost = sum(r.lost for r in group)
            wrong = sum(r.wrong for r in group)
            plr = lost / len(group) if group else float("nan")
            lines.append(f"| {name} | {value} | {len(group)} | {lost} | {_fmt(plr, '.4f')} | {wrong} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """Print the wild PLR tables (default mode unless ``--mode``), serially."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mode", default="default", choices=[m.value for m in Mode])
    ap.add_argument("--no-torn", action="store_true", help="one screen frame per camera frame")
    ap.add_argument(
        "--exposure",
        default="camera",
        choices=EXPOSURES,
        help="camera: the camera's auto-exposure (default); screen: the follower meters it on the screen",
    )
    ap.add_argument(
        "--points",
        nargs="+",
        metavar="D,A",
        help="only these points, each distance (m) and view angle (deg), e.g. 0.5,0 1,20 "
        "(default: the distance and angle tables); same frames as in the full run",
    )
    args = ap.parse_args(argv)
    tasks = [(d, 0.0) for d in DISTANCES] + [(1.0, a) for a in VIEW_ANGLES]
    if args.points:
        try:
            tasks = [(float(d), float(a)) for d, a in (p.split(",") for p in args.points)]
        except ValueError:
            ap.error(f"--points takes DISTANCE,ANGLE pairs, got {' '.join(args.points)}")
    points, torn_counts, records = [], [], []
    done: dict[tuple[float, float], tuple[LinkPoint, list[FrameRecord]]] = {}
    for d, a in tasks:
        if (d, a) not in done:  # 1.0 m, 0 deg heads both tables: measured once
            seed = [args.seed, round(d * 1000), round(a * 1000) + 100000]
            done[d, a] = run_frames(
                args.mode, d, a, args.frames, seed, torn=not args.no_torn, exposure=args.exposure
            )
            records += done[d, a][1]
        point, recs = done[d, a]
        points.append(point)
        torn_counts.append(sum(r.torn for r in recs))
    print(
        f"## Wild camera, {args.mode} mode, {args.frames} frames a point, seed {args.seed}, "
        f"exposure by the {args.exposure}\n"
    )
    print(format_points(points, torn_counts))
    print("\n### Lost frames by condition (all points)\n")
    print(format_breakdown(records))


if __name__ == "__main__":
    main()
