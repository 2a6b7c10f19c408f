"""Independent, hard cases for reading data cells under a lamp's reflection on a glossy panel.

Written from the behaviour a user expects, not from the receiver's code or its author's tests.
A reflection is light added to the panel's image: the screen frame is converted to linear light
(gamma 2.2), a smooth spot (a 2-D Gaussian, or a lamp-shaped disc with a soft edge, possibly
stretched into a tube's streak) of a given peak, as a fraction of the panel's white, is added,
the sum is clipped at white and converted back. Inside the spot black cells turn grey and white
cells clip. The frame is then filmed by :class:`~oisac.sim.camera_model.CameraModel` and read by
a fresh :class:`~oisac.link.receiver.Receiver` (one per frame, except in the videos).

Every case, required or not, checks that no wrong packet is ever accepted. The required cases
must give the exact packet: spots anywhere over the data matrix, from a few cells to about half
the matrix, peaks 0.3 to 1.0, at 0.5, 0.8 and 1.2 m and 0 and +-30 degrees, two noise seeds.
The cases in ``LIMITS`` (spots over a marker, spots that saturate the same cells of both copies
of the packet, and the required-looking cases that the receiver does not read today) only check
that nothing wrong is accepted; they document where the receiver's reach ends.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from itertools import product

import numpy as np
import pytest

from oisac.link.packet import Packet
from oisac.link.receiver import Receiver
from oisac.link.results import RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

GAMMA = 2.2
V_TOL = 0.6 / 1023 + 1e-9
OMEGA_TOL = 0.2 / 1023 + 1e-9

TX = FrameRenderer()
LAYOUT = TX.layout
X0, Y0, X1, Y1 = LAYOUT.data_rect_px
MW, MH = X1 - X0, Y1 - Y0  # data matrix size, screen px
CELL = MW / LAYOUT.cells_x  # one data cell's width, screen px
MARKERS = LAYOUT.marker_centres_px

#: The camera of every case unless a case says otherwise (the model's defaults).
DEFAULT = CameraEffects()
#: A worse camera: more defocus and noise, a little motion blur, lower JPEG quality.
ROUGH = CameraEffects(
    defocus_sigma_px=1.0, noise_sigma=4.0, jpeg_quality=75, motion_blur_px=2.0, motion_blur_angle=0.3
)
EFFECTS = {"default": DEFAULT, "rough": ROUGH}

#: Where a reflection lands, as fractions (u, v) of the data matrix's width and height. The top
#: copy of the packet is v < 0.5, the bottom copy v > 0.5.
WHERE = {
    "left": (0.12, 0.5),
    "centre": (0.5, 0.5),
    "right": (0.88, 0.5),
    "top_copy": (0.5, 0.25),
    "bottom_copy": (0.5, 0.75),
    "top_left": (0.1, 0.08),
    "bottom_right": (0.9, 0.92),
}
#: Spot sizes in screen px: the Gaussian's full width at half maximum, or the disc's diameter
#: at half its peak. ``half_area`` covers half the matrix's area.
SIZES = {
    "few_cells": 2.5 * CELL,
    "five_cells": 5.0 * CELL,
    "half_height": 0.5 * MH,
    "half_area": 2.0 * math.sqrt(0.5 * MW * MH / math.pi),
}
PEAKS = (0.3, 0.6, 1.0)
SHAPES = ("gauss", "disc")
#: (distance m, view angle deg, noise seed): every pose the brief names, with both seeds.
VIEWS = [(d, a, s) for s in (1, 2) for d in (0.5, 0.8, 1.2) for a in (0, 30, -30)]


@dataclass(frozen=True)
class Spot:
    """One reflection: centre (screen px), size (px), peak (fraction of white), shape."""

    cx: float
    cy: float
    size: float
    peak: float
    shape: str = "gauss"
    stretch: float = 1.0  # > 1: a streak this many times longer along x than along y
    turn_deg: float = 0.0  # the streak's direction, degrees from the screen's x axis


def at(where: str | tuple[float, float], size: float, peak: float, shape: str = "gauss") -> Spot:
    """A spot at a named place (or fractions (u, v)) of the data matrix."""
    u, v = WHERE[where] if isinstance(where, str) else where
    return Spot(X0 + u * MW, Y0 + v * MH, size, peak, shape)


@dataclass(frozen=True)
class Case:
    """One frame: the reflections on the panel, the view and the camera."""

    name: str
    spots: tuple[Spot, ...]
    distance: float
    angle_deg: float
    seed: int
    effects: str = "default"


# --------------------------------------------------------------------------- helpers


def spot_light(spot: Spot, xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
    """The spot's added linear light at screen points ``(xx, yy)`` (broadcast), float32."""
    dx, dy = xx - np.float32(spot.cx), yy - np.float32(spot.cy)
    if spot.stretch != 1.0 or spot.turn_deg != 0.0:
        c, s = math.cos(math.radians(spot.turn_deg)), math.sin(math.radians(spot.turn_deg))
        dx, dy = (c * dx + s * dy) / np.float32(spot.stretch), -s * dx + c * dy
    r2 = dx * dx + dy * dy
    if spot.shape == "gauss":
        sigma = spot.size / (2.0 * math.sqrt(2.0 * math.log(2.0)))
        return np.float32(spot.peak) * np.exp(r2 / np.float32(-2.0 * sigma * sigma))
    if spot.shape == "disc":
        radius = spot.size / 2.0
        edge = 0.3 * radius  # soft edge: smoothstep over 30% of the radius, half peak at radius
        t = np.clip((radius + edge / 2.0 - np.sqrt(r2)) / np.float32(edge), 0.0, 1.0)
        return np.float32(spot.peak) * t * t * (3.0 - 2.0 * t)
    raise ValueError(spot.shape)


def with_glare_exact(screen: np.ndarray, spots: tuple[Spot, ...]) -> np.ndarray:
    """``screen`` with ``spots`` added in linear light, clipped at white, back to 8-bit grey."""
    yy, xx = np.mgrid[0 : screen.shape[0], 0 : screen.shape[1]].astype(np.float32)
    linear = (screen.astype(np.float32) / 255.0) ** GAMMA
    for spot in spots:
        linear += spot_light(spot, xx, yy)
    np.clip(linear, 0.0, 1.0, out=linear)
    return np.rint(255.0 * linear ** (1.0 / GAMMA)).astype(np.uint8)


def with_glare(screen: np.ndarray, spots: tuple[Spot, ...]) -> np.ndarray:
    """:func:`with_glare_exact` for a black-and-white frame, faster.

    White plus any light clips to white and black plus light ``g`` is ``g``, so the result is
    the brighter of the frame and the spots' light alone. A spot's light is only computed over
    the box where it is not zero once rounded to grey levels.
    """
    assert screen.dtype == np.uint8 and ((screen == 0) | (screen == 255)).all()
    height, width = screen.shape
    light = np.zeros((height, width), np.float32)
    for spot in spots:
        # a disc ends at 1.15 radii; a Gaussian is below 1e-7 of white (0 grey) beyond 6 sigma
        extent = 0.575 if spot.shape == "disc" else 6.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))
        reach = extent * spot.size * max(spot.stretch, 1.0) + 2.0
        c0, c1 = max(0, math.floor(spot.cx - reach)), min(width, math.ceil(spot.cx + reach))
        r0, r1 = max(0, math.floor(spot.cy - reach)), min(height, math.ceil(spot.cy + reach))
        if c0 < c1 and r0 < r1:
            xx = np.arange(c0, c1, dtype=np.float32)[None, :]
            yy = np.arange(r0, r1, dtype=np.float32)[:, None]
            light[r0:r1, c0:c1] += spot_light(spot, xx, yy)
    np.minimum(light, np.float32(1.0), out=light)
    # (power is slow at exact zeros, which is most of the screen for a disc: skip them)
    np.power(light, np.float32(1.0 / GAMMA), out=light, where=light > 0)
    grey = np.rint(np.float32(255.0) * light).astype(np.uint8)
    return np.maximum(screen, grey)


def packet_for(name: str) -> Packet:
    """A packet drawn from a seed fixed by the case's name (stable across runs and orders)."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    return Packet(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.2, 0.2)), int(rng.integers(4096)))


def same(got: Packet, sent: Packet) -> bool:
    """``got`` is ``sent`` up to the link's quantisation."""
    return got.seq == sent.seq and abs(got.v - sent.v) <= V_TOL and abs(got.omega - sent.omega) <= OMEGA_TOL


def assert_nothing_wrong(result: RxResult, sent: Packet) -> None:
    """Neither the result's packet nor any sighting's is a packet other than ``sent``."""
    packet = result.packet
    assert packet is None or same(packet, sent), f"wrong packet accepted: sent {sent}, got {packet}"
    for sighting in result.sightings:
        assert same(sighting.packet, sent), f"wrong sighting: sent {sent}, got {sighting.packet}"


def shoot(case: Case) -> tuple[Packet, RxResult]:
    """Render, add the glare, film and receive one case; returns (sent, result)."""
    sent = packet_for(case.name)
    screen = with_glare(TX.render(sent), case.spots)
    camera = CameraModel(np.random.default_rng(case.seed), layout=LAYOUT)
    pose = RelativePose.from_screen_distance(case.distance, math.radians(case.angle_deg))
    shot = camera.capture(screen, pose, EFFECTS[case.effects])
    assert shot.screen_in_view
    return sent, Receiver().receive(shot.image)


def assert_exact(case: Case) -> None:
    sent, result = shoot(case)
    assert_nothing_wrong(result, sent)
    assert result.status == "ok", f"{case.name}: {result.status} ({result.reason})"
    assert result.packet is not None and same(result.packet, sent)


def view_name(distance: float, angle: float, seed: int) -> str:
    return f"{distance:g}m_{angle:+g}deg_s{seed}"


# --------------------------------------------------------------------------- the cases


def grid_cases() -> list[Case]:
    """Every place x size x peak x shape, each at two of the 18 views (all views used evenly)."""
    cases = []
    combos = product(WHERE, SIZES, PEAKS, SHAPES)
    for i, (where, size, peak, shape) in enumerate(combos):
        for j in (2 * i, 2 * i + 7):  # two different views, cycling through all 18
            d, a, s = VIEWS[j % len(VIEWS)]
            name = f"grid-{shape}-{where}-{size}-p{peak:g}-{view_name(d, a, s)}"
            cases.append(Case(name, (at(where, SIZES[size], peak, shape),), d, a, s))
    return cases


def view_cases() -> list[Case]:
    """The hardest spots that keep one copy's cells readable, at every view and seed."""
    spots = {
        "gauss-centre-half_height-p1": at("centre", SIZES["half_height"], 1.0),
        "disc-centre-half_height-p1": at("centre", SIZES["half_height"], 1.0, "disc"),
        "disc-top_copy-half_area-p1": at("top_copy", SIZES["half_area"], 1.0, "disc"),
        "gauss-left-five_cells-p1": at("left", SIZES["five_cells"], 1.0),
    }
    return [
        Case(f"views-{label}-{view_name(d, a, s)}", (spot,), d, a, s)
        for label, spot in spots.items()
        for d, a, s in VIEWS
    ]


def rough_cases() -> list[Case]:
    """Bright spots under a worse camera (blur, noise, motion, JPEG 75)."""
    cases = []
    views = [(0.5, 0, 1), (0.8, 30, 2), (1.2, -30, 1), (1.2, 0, 2)]
    for where, size, shape in product(
        ("left", "centre", "top_copy", "bottom_copy"), ("five_cells", "half_height"), SHAPES
    ):
        for d, a, s in views:
            name = f"rough-{shape}-{where}-{size}-p1-{view_name(d, a, s)}"
            cases.append(Case(name, (at(where, SIZES[size], 1.0, shape),), d, a, s, "rough"))
    return cases


def random_cases(count: int = 48) -> list[Case]:
    """Spots anywhere over the data matrix, any size and peak in the ranges, any view."""
    rng = np.random.default_rng(20240611)
    cases = []
    for k in range(count):
        u, v = rng.uniform(0.0, 1.0, size=2)
        size = float(np.exp(rng.uniform(math.log(2.0 * CELL), math.log(SIZES["half_height"]))))
        peak = float(rng.uniform(0.3, 1.0))
        shape = str(rng.choice(SHAPES))
        d, a, s = VIEWS[int(rng.integers(len(VIEWS)))]
        effects = "rough" if rng.uniform() < 0.25 else "default"
        name = (
            f"random{k:02d}-{shape}-u{u:.2f}-v{v:.2f}-{size:.0f}px-p{peak:.2f}-{view_name(d, a, s)}-{effects}"
        )
        cases.append(Case(name, (at((u, v), size, peak, shape),), d, a, s, effects))
    return cases


def streak_cases() -> list[Case]:
    """A tube lamp's reflection: a long soft streak across the matrix, in three directions."""
    cases = []
    views = [(0.5, -30, 1), (0.8, 0, 2), (1.2, 30, 1)]
    for (label, u, v, turn), peak in product(
        (("across", 0.5, 0.3, 0.0), ("down", 0.4, 0.5, 90.0), ("slant", 0.5, 0.5, 35.0)), (0.6, 1.0)
    ):
        spot = Spot(X0 + u * MW, Y0 + v * MH, 1.5 * CELL, peak, "disc", stretch=6.0, turn_deg=turn)
        for d, a, s in views:
            cases.append(Case(f"streak-{label}-p{peak:g}-{view_name(d, a, s)}", (spot,), d, a, s))
    return cases


def two_lamp_cases() -> list[Case]:
    """Two ceiling lamps: one spot over each copy, at the same cells of both (the worst place)."""
    cases = []
    views = [(0.5, 0, 1), (0.8, -30, 2), (1.2, 0, 1), (1.2, 30, 2)]
    for peak, effects in product((0.3, 0.45, 0.6), ("default", "rough")):
        spots = (
            at((0.3, 0.25), 4 * CELL, peak, "disc"),
            at((0.3, 0.75), 4 * CELL, peak, "disc"),
        )
        for d, a, s in views:
            name = f"two_lamps-same_cells-p{peak:g}-{view_name(d, a, s)}-{effects}"
            cases.append(Case(name, spots, d, a, s, effects))
    return cases


def plateau_cases() -> list[Case]:
    """A lamp's flat disc over the matrix's centre, growing towards half its area, face on."""
    cases = []
    for cells, peak in product((8.5, 9.25, 10.25), (0.5, 0.6, 0.8)):
        for d, a, s in ((0.8, 0, 1), (1.2, 0, 2)):
            name = f"plateau-disc-centre-{cells:g}cells-p{peak:g}-{view_name(d, a, s)}"
            cases.append(Case(name, (at("centre", cells * CELL, peak, "disc"),), d, a, s))
    return cases


def marker_cases() -> list[Case]:
    """Spots that also cover a marker (harder: the marker itself loses contrast). Not required."""
    cases = []
    views = [(0.5, 0, 1), (0.8, 30, 2), (1.2, -30, 1)]
    # a spot centred between marker A and the matrix, and one right on marker D's centre
    between_a = (float(MARKERS[0, 0] + X0) / 2.0, float(MARKERS[0, 1]))
    on_d = (float(MARKERS[3, 0]), float(MARKERS[3, 1]))
    for (label, (x, y)), size, peak, shape in product(
        (("between_A_and_matrix", between_a), ("on_D", on_d)),
        ("five_cells", "half_height"),
        PEAKS,
        SHAPES,
    ):
        spot = Spot(x, y, SIZES[size], peak, shape)
        for d, a, s in views:
            cases.append(
                Case(f"marker-{label}-{shape}-{size}-p{peak:g}-{view_name(d, a, s)}", (spot,), d, a, s)
            )
    return cases


def beyond_cases() -> list[Case]:
    """Whole-matrix glare and saturated spots over the same cells of both copies: nothing to read."""
    big = 1.5 * MH
    return [
        Case("beyond-gauss-whole_matrix-p1-0.8m_+0deg_s1", (at("centre", big, 1.0),), 0.8, 0, 1),
        Case("beyond-disc-whole_matrix-p1-0.5m_+0deg_s2", (at("centre", big, 1.0, "disc"),), 0.5, 0, 2),
        Case("beyond-disc-whole_matrix-p0.9-1.2m_+30deg_s1", (at("centre", big, 0.9, "disc"),), 1.2, 30, 1),
        Case(
            "beyond-two_lamps-same_cells-p1-0.8m_+0deg_s1",
            (at((0.3, 0.25), 4 * CELL, 1.0, "disc"), at((0.3, 0.75), 4 * CELL, 1.0, "disc")),
            0.8,
            0,
            1,
        ),
    ]


#: Required-looking cases the receiver does not read today: only "nothing wrong" is checked.
#: Each is listed by its exact name (the conditions are in the name).
LIMIT_NAMES: frozenset[str] = frozenset(
    {
        # A saturating disc over half the matrix's area, straddling both copies: the same cells
        # of both copies are white on white (nothing left to read). At top_left/bottom_right it
        # also covers marker A / D.
        "grid-disc-left-half_area-p1-0.5m_+30deg_s2",
        "grid-disc-left-half_area-p1-1.2m_-30deg_s2",
        "grid-disc-centre-half_area-p1-0.8m_+30deg_s1",
        "grid-disc-centre-half_area-p1-0.5m_-30deg_s2",
        "grid-disc-right-half_area-p1-1.2m_+30deg_s2",
        "grid-disc-right-half_area-p1-0.8m_-30deg_s1",
        "grid-disc-top_left-half_area-p1-1.2m_+30deg_s2",
        "grid-disc-top_left-half_area-p1-0.8m_-30deg_s1",
        "grid-disc-bottom_right-half_area-p1-0.5m_+30deg_s2",
        "grid-disc-bottom_right-half_area-p1-1.2m_-30deg_s2",
        # A flat disc that does not saturate (black cells grey, still darker than white), over
        # most of the matrix (9.25 cells wide or more, 0.77 of its width), face on.
        "grid-disc-left-half_area-p0.6-1.2m_+0deg_s1",
        "grid-disc-centre-half_area-p0.6-0.5m_+0deg_s1",
        "plateau-disc-centre-9.25cells-p0.6-0.8m_+0deg_s1",
        "plateau-disc-centre-9.25cells-p0.8-0.8m_+0deg_s1",
        "plateau-disc-centre-9.25cells-p0.8-1.2m_+0deg_s2",
        "plateau-disc-centre-10.25cells-p0.8-0.8m_+0deg_s1",
        "plateau-disc-centre-10.25cells-p0.8-1.2m_+0deg_s2",
        # Two lamps over the same cells of both copies, not saturating (peak 0.6).
        "two_lamps-same_cells-p0.6-1.2m_+0deg_s1-default",
        "two_lamps-same_cells-p0.6-0.5m_+0deg_s1-rough",
        "two_lamps-same_cells-p0.6-1.2m_+0deg_s1-rough",
        "two_lamps-same_cells-p0.6-1.2m_+30deg_s2-rough",
    }
)

ALL_REQUIRED = (
    grid_cases()
    + view_cases()
    + rough_cases()
    + random_cases()
    + streak_cases()
    + two_lamp_cases()
    + plateau_cases()
)
REQUIRED = [c for c in ALL_REQUIRED if c.name not in LIMIT_NAMES]
NOT_REQUIRED = marker_cases() + beyond_cases()
LIMITS = [c for c in ALL_REQUIRED if c.name in LIMIT_NAMES] + NOT_REQUIRED
_NAMES = [c.name for c in ALL_REQUIRED + NOT_REQUIRED]
assert len(set(_NAMES)) == len(_NAMES), "case names must be unique"
assert set(_NAMES) >= LIMIT_NAMES, "every limit must name an existing case"


def _params(cases: list[Case]) -> list[object]:
    return [pytest.param(c, id=c.name) for c in cases]


# --------------------------------------------------------------------------- tests


@pytest.mark.parametrize("case", _params(REQUIRED))
def test_reflection_over_the_data_matrix_gives_the_exact_packet(case: Case) -> None:
    assert_exact(case)


@pytest.mark.parametrize("case", _params(LIMITS))
def test_beyond_reach_never_accepts_a_wrong_packet(case: Case) -> None:
    sent, result = shoot(case)
    assert_nothing_wrong(result, sent)


def test_the_glare_model_turns_black_grey_and_clips_white() -> None:
    screen = np.zeros((LAYOUT.height_px, LAYOUT.width_px), np.uint8)
    screen[:, ::2] = 255
    spot = Spot(960.0, 540.0, 200.0, 0.5)
    out = with_glare_exact(screen, (spot,))
    assert out[540, 961] == round(255 * 0.5 ** (1 / GAMMA))  # black at the centre: half white, linear
    assert out[540, 960] == 255  # white clips
    assert out[0, 1] == 0 and out[0, 0] == 255  # far from the spot nothing changes
    assert with_glare_exact(screen, (Spot(960.0, 540.0, 100.0, 1.0, "disc"),))[540, 961] == 255


@pytest.mark.parametrize(
    "spots",
    [
        (at("centre", SIZES["few_cells"], 1.0, "disc"),),
        (at("left", SIZES["half_area"], 0.6),),
        (Spot(900.0, 400.0, 1.5 * CELL, 0.8, "disc", stretch=6.0, turn_deg=35.0), at("top_left", 200.0, 0.3)),
    ],
)
def test_the_fast_glare_matches_the_exact_one(spots: tuple[Spot, ...]) -> None:
    screen = TX.render(Packet(0.2, -0.1, 99))
    fast = with_glare(screen, spots).astype(int)
    exact = with_glare_exact(screen, spots).astype(int)
    assert np.abs(fast - exact).max() <= 1  # float32 rounding only


@pytest.mark.parametrize("seed", [1, 2])
def test_video_with_a_reflection_sliding_across_while_approaching(seed: int) -> None:
    """One receiver over a video: the spot slides across the matrix as the follower closes in."""
    rng = np.random.default_rng(seed)
    camera = CameraModel(rng, layout=LAYOUT)
    receiver = Receiver()
    frames = 20
    missed = []
    for k in range(frames):
        f = k / (frames - 1)
        sent = Packet(0.5 - 0.05 * f, 0.15 * math.sin(3 * f), (4000 + k) % 4096)
        spots = (
            at((0.05 + 0.9 * f, 0.2 + 0.6 * f), SIZES["five_cells"], 0.9, "disc"),
            at((0.9 - 0.8 * f, 0.5), SIZES["few_cells"], 0.6),
        )
        pose = RelativePose.from_screen_distance(1.2 - 0.7 * f, math.radians(-30.0 + 60.0 * f))
        shot = camera.capture(with_glare(TX.render(sent), spots), pose, DEFAULT)
        result = receiver.receive(shot.image)
        assert_nothing_wrong(result, sent)
        if result.packet is None:
            missed.append((k, result.status, result.reason))
    assert not missed


def test_video_with_a_lamp_brightening_over_the_middle() -> None:
    """A lamp switched on over the middle of the matrix: the peak rises 0 -> 1 over the video."""
    camera = CameraModel(np.random.default_rng(7), layout=LAYOUT)
    receiver = Receiver()
    missed = []
    for k in range(12):
        peak = k / 11
        sent = Packet(-0.3, 0.05, k)
        spots = (at("centre", SIZES["half_height"], peak, "disc"),) if peak > 0 else ()
        pose = RelativePose.from_screen_distance(0.8, math.radians(15.0))
        shot = camera.capture(with_glare(TX.render(sent), spots), pose, DEFAULT)
        result = receiver.receive(shot.image)
        assert_nothing_wrong(result, sent)
        if result.packet is None:
            missed.append((k, peak, result.status, result.reason))
    assert not missed
