"""The layout space of ``oisac design``, and how one point of it is measured.

The candidate space (:class:`DesignParams`) varies what sets the range and keeps the data rate:
the markers' height (a fraction of the panel's) and aspect, the cell grid of the default mode's
96-cell codeword (``cells_x`` x ``96 / cells_x``, shown twice, one copy above the other) and the
quiet zone. Everything else follows: the marker centres are as far apart as the panel allows
with that quiet zone (``l1_m``, ``l2_m``), so the data matrix takes what the markers leave.
Every candidate is a valid :class:`~oisac.link.layout.ScreenLayout` carrying the same packet.
Today's default layout (on its own panel the built-in ``ScreenLayout()`` itself; on another
panel, its proportions) is always a candidate.

Ranges are measured on a geometric grid of distances set by the panel's apparent height in the
camera (:func:`distance_grid`), so that one grid fits any panel and camera. A point (a distance,
and view angles hardest first) renders frames through the randomised camera model (the link
bench's, :mod:`oisac.sim.presets`) with the given camera's intrinsics, decodes them with one
stateful receiver as one video, and stops as soon as it cannot pass any more
(:func:`measure_layouts`). A point's frames are drawn from the sweep's seed and the point
(distance, angle) alone, never from the layout: every layout at a point sees the same packets,
poses, camera effects and backgrounds, and the results are the same whatever ran them.

The search is :mod:`oisac.experiments.design_search`, the report
:mod:`oisac.experiments.design_report`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, fields
from itertools import product

import numpy as np

from oisac.core.camera import CameraIntrinsics
from oisac.errors import InputError
from oisac.link.layout import CODEWORD_CELLS, ScreenLayout
from oisac.link.packet import SEQ_MODULUS, Mode, Packet, VelocityLimits
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.backgrounds import BackgroundBank
from oisac.sim.camera_model import CameraModel
from oisac.sim.presets import preset

__all__ = [
    "DEFAULT_CANDIDATE",
    "Candidate",
    "DesignParams",
    "Panel",
    "PointCount",
    "build_layout",
    "candidates",
    "changed_fields",
    "distance_grid",
    "measure_layouts",
    "parse_screen",
]

#: Today's default layout's proportions: markers a third of the panel high, 405/360 wide, 12 x 8 cells.
_DEFAULT_HEIGHT = 1.0 / 3.0
_DEFAULT_ASPECT = 1.125
#: Seed entropy tag of the design's frames, and of its background bank (apart from the link bench's).
_FRAMES_TAG = 0xD5161
_BANK_TAG = 0xBA4C
#: A frame's pose jitter, as the link bench's: distance (m), view angle (deg), sideways (m).
_JITTER = (0.005, 0.5, 0.01)
_SCREEN = re.compile(r"\s*([0-9.eE+-]+)x([0-9.eE+-]+)@(\d+)x(\d+)\s*")


@dataclass(frozen=True)
class DesignParams:
    """Every tuning value of the design search (the defaults are the default budget).

    Attributes:
        marker_heights: Marker heights to try, as fractions of the panel's height.
        marker_aspects: Marker width over height, to try.
        cells_x: Cells per row to try; a copy has ``96 / cells_x`` rows (multiples of 4 whose
            quotient is even).
        quiet_modules: Quiet zones to try, marker modules between a marker and the panel's edge
            (the camera model's bezel is dark, so it cannot show what a bright wall costs a thin
            one: keep at least 0.5).
        screen_angles: View angles of the screening stage, degrees, hardest first (60).
        final_angles: View angles of the final stage, degrees, hardest first: a distance is in
            range when every one of them passes there.
        screen_frames: Frames a point in the screening stage.
        final_frames: Frames a point in the final stage.
        finalists: Candidates the screening stage passes on (the default is added if not among them).
        max_loss: Largest share of in-view frames lost or wrong at a distance within range.
        near_px: The grid's nearest distance shows the panel this tall in the camera, px.
        far_px: The grid's farthest distance shows it this tall, px.
        step: Ratio of neighbouring grid distances (> 1).
        group: Layouts measured in one screening task at one point (they share its background
            bank); a final task measures one layout.
        camera_preset: Per-frame camera effects (``standard`` or ``kinect``).
    """

    marker_heights: tuple[float, ...] = (0.30, _DEFAULT_HEIGHT, 0.37)
    marker_aspects: tuple[float, ...] = (1.0, _DEFAULT_ASPECT, 1.3, 1.5)
    cells_x: tuple[int, ...] = (8, 12, 16)
    quiet_modules: tuple[float, ...] = (0.5, 1.0)
    screen_angles: tuple[float, ...] = (60.0,)
    final_angles: tuple[float, ...] = (60.0, 45.0, 30.0, 0.0)
    screen_frames: int = 80
    final_frames: int = 300
    finalists: int = 6
    max_loss: float = 0.01
    near_px: float = 160.0
    far_px: float = 24.0
    step: float = 1.04
    group: int = 6
    camera_preset: str = "standard"

    def __post_init__(self) -> None:
        for name in (
            "marker_heights",
            "marker_aspects",
            "cells_x",
            "quiet_modules",
            "screen_angles",
            "final_angles",
        ):
            if not getattr(self, name):
                raise InputError(f"DesignParams.{name} must not be empty")
        if any(not 0.05 <= h <= 0.49 for h in self.marker_heights):
            raise InputError("DesignParams.marker_heights must lie in [0.05, 0.49]")
        if any(not 0.5 <= a <= 2.0 for a in self.marker_aspects):
            raise InputError("DesignParams.marker_aspects must lie in [0.5, 2]")
        if any(c < 4 or c % 4 or CODEWORD_CELLS % c or (CODEWORD_CELLS // c) % 2 for c in self.cells_x):
            raise InputError("DesignParams.cells_x: each must be a multiple of 4 leaving an even row count")
        if any(not 0.0 <= q <= 3.0 for q in self.quiet_modules):
            raise InputError("DesignParams.quiet_modules must lie in [0, 3]")
        if any(not 0.0 <= a <= 80.0 for a in (*self.screen_angles, *self.final_angles)):
            raise InputError("DesignParams: view angles must lie in [0, 80] degrees")
        for name in ("screen_frames", "final_frames", "finalists", "group"):
            if getattr(self, name) < 1:
                raise InputError(f"DesignParams.{name} must be at least 1")
        if not 0.0 <= self.max_loss < 1.0:
            raise InputError("DesignParams.max_loss must lie in [0, 1)")
        if not (self.near_px > self.far_px >= 4.0 and 1.0 < self.step <= 2.0):
            raise InputError("DesignParams: need near_px > far_px >= 4 and 1 < step <= 2")
        preset(self.camera_preset)


@dataclass(frozen=True)
class Panel:
    """A screen: active area in metres and resolution in pixels."""

    width_m: float
    height_m: float
    width_px: int
    height_px: int

    @classmethod
    def of(cls, layout: ScreenLayout) -> Panel:
        """The panel a layout is drawn for."""
        return cls(layout.width_m, layout.height_m, layout.width_px, layout.height_px)

    def __str__(self) -> str:
        return f"{self.width_m:g}x{self.height_m:g}@{self.width_px}x{self.height_px}"


def parse_screen(text: str) -> Panel:
    """A panel from ``WIDTHxHEIGHT_M@WxH_PX`` (e.g. ``0.3442x0.1936@1920x1080``).

    Raises:
        InputError: Not of that form, or sizes a layout cannot have (checked by building the
            scaled default layout on it: square pixels, sizes in range, room for the markers).
    """
    match = _SCREEN.fullmatch(text)
    if match is None:
        raise InputError(
            f"--screen: expected WIDTHxHEIGHT_M@WxH_PX (e.g. 0.3442x0.1936@1920x1080), got {text!r}"
        )
    try:
        panel = Panel(float(match[1]), float(match[2]), int(match[3]), int(match[4]))
    except ValueError:
        raise InputError(f"--screen: not numbers: {text!r}") from None
    try:
        build_layout(panel, DEFAULT_CANDIDATE)
    except InputError as err:
        raise InputError(f"--screen {text.strip()}: {err}") from None
    return panel


@dataclass(frozen=True, order=True)
class Candidate:
    """One point of the layout space.

    Attributes:
        marker_height: Marker height over the panel's height.
        marker_aspect: Marker width over height.
        cells_x: Cells per row (a copy has ``96 / cells_x`` rows).
        quiet_modules: Quiet zone, marker modules.
    """

    marker_height: float
    marker_aspect: float
    cells_x: int
    quiet_modules: float

    @property
    def name(self) -> str:
        """A short label: marker height and aspect, grid, quiet zone."""
        return (
            f"m{self.marker_height:.3f}/{self.marker_aspect:g} "
            f"{self.cells_x}x{CODEWORD_CELLS // self.cells_x} q{self.quiet_modules:g}"
        )


#: Today's default layout as a candidate.
DEFAULT_CANDIDATE = Candidate(_DEFAULT_HEIGHT, _DEFAULT_ASPECT, 12, 1.0)


def build_layout(panel: Panel, cand: Candidate) -> ScreenLayout:
    """The layout of a candidate on a panel: markers as far apart as its quiet zone allows.

    The default candidate on the built-in layout's panel is the built-in layout itself.

    Raises:
        InputError: The panel or the candidate gives no valid layout (the message says why).
    """
    if cand == DEFAULT_CANDIDATE and panel == Panel.of(ScreenLayout()):
        return ScreenLayout()
    if not all(math.isfinite(v) and v > 0 for v in (panel.width_m, panel.height_m)):
        raise InputError(f"the panel's size must be positive, got {panel.width_m} x {panel.height_m} m")
    mh = max(5, round(panel.height_px * cand.marker_height))
    mw = max(5, round(mh * cand.marker_aspect))
    modules = ScreenLayout().marker_modules  # every candidate keeps the default's 6-module markers
    qx, qy = cand.quiet_modules * mw / modules, cand.quiet_modules * mh / modules
    l1 = (panel.width_px - mw - 2 * qx) * panel.width_m / panel.width_px
    l2 = (panel.height_px - mh - 2 * qy) * panel.height_m / panel.height_px
    return ScreenLayout(
        width_px=panel.width_px,
        height_px=panel.height_px,
        width_m=panel.width_m,
        height_m=panel.height_m,
        l1_m=round(l1, 5) if l1 > 0 else l1,
        l2_m=round(l2, 5) if l2 > 0 else l2,
        marker_w_px=mw,
        marker_h_px=mh,
        band_px=max(1, round(2 * mw / modules)),
        quiet_modules=cand.quiet_modules,
        cells_x=cand.cells_x,
        cells_y=CODEWORD_CELLS // cand.cells_x,
    )


def candidates(panel: Panel, params: DesignParams) -> list[tuple[Candidate, ScreenLayout]]:
    """The default candidate first, then every other valid point of the space, each with its layout.

    Points that give no valid layout on this panel (markers that do not fit, no room for the
    cells) are left out, and so are points whose layout equals one already listed.
    """
    found = [(DEFAULT_CANDIDATE, build_layout(panel, DEFAULT_CANDIDATE))]
    seen = {found[0][1].layout_id}
    p = params
    for h, a, c, q in product(p.marker_heights, p.marker_aspects, p.cells_x, p.quiet_modules):
        cand = Candidate(h, a, c, q)
        if cand == DEFAULT_CANDIDATE:
            continue
        try:
            lay = build_layout(panel, cand)
        except InputError:
            continue
        if lay.layout_id not in seen:
            seen.add(lay.layout_id)
            found.append((cand, lay))
    return found


def distance_grid(panel: Panel, intrinsics: CameraIntrinsics, params: DesignParams) -> tuple[float, ...]:
    """The distances a range is measured on, metres (rounded to the millimetre), nearest first.

    From where the panel is ``near_px`` tall in the camera (or fills 80% of its width, if that
    is farther) to where it is ``far_px`` tall, in steps of ``step``.
    """
    near = max(
        intrinsics.fy * panel.height_m / params.near_px,
        intrinsics.fx * panel.width_m / (0.8 * intrinsics.width),
    )
    far = intrinsics.fy * panel.height_m / params.far_px
    n = max(1, math.floor(math.log(far / near) / math.log(params.step)) + 1)
    return tuple(round(near * params.step**i, 3) for i in range(n))


@dataclass(frozen=True)
class PointCount:
    """One layout at one point.

    Attributes:
        frames: Frames rendered (fewer than asked when the point could no longer pass).
        in_view: Of those, frames with the whole screen in the image.
        lost: In-view frames without an accepted packet.
        wrong: In-view frames whose accepted packet is not the one sent.
        passed: ``lost + wrong <= max_loss * in_view`` over all the frames asked for.
    """

    frames: int
    in_view: int
    lost: int
    wrong: int
    passed: bool


def _point_seed(seed: int, distance_m: float, angle_deg: float) -> list[int]:
    return [seed, _FRAMES_TAG, round(distance_m * 1000), round(angle_deg * 1000)]


def _wrong(sent: Packet, got: Packet, limits: VelocityLimits) -> bool:
    """The default mode's packet differs from the one sent beyond its quantisation."""
    from oisac.link.codec import DEFAULT_VALUE_BITS

    steps = (1 << DEFAULT_VALUE_BITS) - 1
    return (
        abs(got.v - sent.v) > limits.v_max / steps + 1e-9
        or abs(got.omega - sent.omega) > limits.omega_max / steps + 1e-9
        or got.seq != sent.seq
    )


def _measure_one(
    layout: ScreenLayout,
    camera: tuple[CameraIntrinsics, BackgroundBank],
    pose_at: tuple[float, float],
    frames: int,
    max_loss: float,
    rng: np.random.Generator,
    camera_preset: str,
) -> PointCount:
    """Frames of one layout at one point, as one video, until they can no longer pass."""
    intrinsics, bank = camera
    distance_m, angle_deg = pose_at
    cam_preset, limits = preset(camera_preset), VelocityLimits()
    renderer = FrameRenderer(layout, mode=Mode.DEFAULT, limits=limits)
    model = CameraModel(rng, intrinsics=intrinsics, layout=layout, backgrounds=bank)
    receiver = Receiver(layout, mode=Mode.DEFAULT, limits=limits, intrinsics=intrinsics)
    screen = np.empty((layout.height_px, layout.width_px), dtype=np.uint8)
    done = in_view = lost = wrong = 0
    allowed = max_loss * frames  # in_view <= frames: beyond this the point cannot pass
    while done < frames and lost + wrong <= allowed:
        sent = Packet(
            v=float(rng.uniform(-limits.v_max, limits.v_max)),
            omega=float(rng.uniform(-limits.omega_max, limits.omega_max)),
            seq=int(rng.integers(SEQ_MODULUS)),
        )
        renderer.render(sent, out=screen)
        jd, ja, jy = _JITTER
        pose0 = RelativePose.from_screen_distance(
            distance_m + float(rng.uniform(-jd, jd)), math.radians(angle_deg + float(rng.uniform(-ja, ja)))
        )
        pose = RelativePose(pose0.x, pose0.y + float(rng.uniform(-jy, jy)), pose0.gamma)
        shot = model.capture(screen, pose, cam_preset.draw(rng, distance_m))
        result = receiver.receive(shot.image)
        done += 1
        if not shot.screen_in_view:
            continue
        in_view += 1
        if result.packet is None:
            lost += 1
        elif _wrong(sent, result.packet, limits):
            wrong += 1
    passed = done == frames and in_view > 0 and lost + wrong <= max_loss * in_view
    return PointCount(done, in_view, lost, wrong, passed)


def measure_layouts(
    layouts: Sequence[ScreenLayout],
    intrinsics: CameraIntrinsics,
    distance_m: float,
    angles_deg: Sequence[float],
    frames: int,
    max_loss: float,
    seed: int,
    camera_preset: str = "standard",
) -> tuple[tuple[PointCount, ...], ...]:
    """Measure layouts at one distance (a sweep task), at each view angle in turn, on the same frames.

    A layout's angles are measured in the order given until one fails (the later ones are then
    not measured). Every ``(layout, angle)`` gets a generator seeded from ``seed`` and the
    point alone, so the packets, poses and camera effects are the same for every layout; the
    background bank is seeded from ``seed`` and the camera's size, the same at every point.

    Args:
        layouts: The layouts.
        intrinsics: The follower camera's intrinsics.
        distance_m: Camera to screen centre, metres.
        angles_deg: View angles, degrees, hardest first.
        frames: Frames asked for a layout at an angle (fewer are rendered once it cannot pass).
        max_loss: Largest share of in-view frames lost or wrong for a point to pass.
        seed: The sweep's seed.
        camera_preset: Name of the camera preset drawing each frame's effects.

    Returns:
        For each layout, in order, its counts at the angles measured.
    """
    size = (intrinsics.width, intrinsics.height)
    bank_rng = np.random.default_rng(np.random.SeedSequence([seed, _BANK_TAG, *size]))
    bank = BackgroundBank(bank_rng, size=size)
    found = []
    for layout in layouts:
        counts: list[PointCount] = []
        for angle in angles_deg:
            rng = np.random.default_rng(np.random.SeedSequence(_point_seed(seed, distance_m, angle)))
            at = (distance_m, float(angle))
            counts.append(_measure_one(layout, (intrinsics, bank), at, frames, max_loss, rng, camera_preset))
            if not counts[-1].passed:
                break
        found.append(tuple(counts))
    return tuple(found)


def changed_fields(layout: ScreenLayout, reference: ScreenLayout) -> dict[str, tuple[object, object]]:
    """Fields where ``layout`` differs from ``reference``: ``{name: (reference's, layout's)}``."""
    return {
        f.name: (getattr(reference, f.name), getattr(layout, f.name))
        for f in fields(layout)
        if getattr(layout, f.name) != getattr(reference, f.name)
    }
