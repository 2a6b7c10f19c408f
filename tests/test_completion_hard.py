"""Independent, hard cases of completing a screen from one edge.

Written from the feature's specification, not from the receiver's code. When the receiver's
normal search finds no screen of four markers, it takes a short edge it did find (A-C or B-D,
with the layout's rings and bar along it) and looks for the other side's two markers by their
ring pattern, at the sizes a panel turned about that edge would show, near where the edge
predicts. The completed screen must pass the stripe check and its packet the CRC-24.

Every frame is filmed by :class:`~oisac.sim.camera_model.CameraModel` (default effects: defocus
0.5 px, noise 2, JPEG 90, black 25, white 230), placed on the image by the camera's principal
point (an exact sub-pixel shift), or by the wild camera, and read by a fresh
:class:`~oisac.link.receiver.Receiver` (one per frame, except in the wild videos).

What is expected, and why:

* A marker whose black ring is cut by a gap (one or two modules wide) still shows its rings to a
  person: 34 or 35 of its 36 modules are right. The screen must decode to the exact packet
  (``v``, ``omega`` within one quantisation step, ``seq`` equal).
* Points, against the camera model's projections of the marker centres: an intact marker's rings
  are fitted to a fraction of a pixel (four sharp edges tens of pixels long), so ``TOL_FIT_PX``
  = 1 px. A damaged marker's centre may be the pattern match's, "good to a pixel or so" by the
  specification: ``TOL_PATTERN_PX`` = 2 px. The follower's pose comes from these points: 2 px
  is 1 % of A-B's 206 px at 0.6 m (a 1 % range error) and 2.4 % of its 82 px at 1.5 m.
* Traps: where no marker pattern is present (a filled black ring, a look-alike of another ring
  order, markers outside the image) no screen can be assembled: status ``no_markers``. Where a
  screen-like thing is present but its data is not a packet (a poster of markers or of an edge in
  front of a screen, clutter), no packet may come out; ``no_markers`` or ``bad_packet`` are both
  right. Nothing accepted may ever differ from a packet that was shown: that raises
  :class:`WrongPacketError`, which no expected failure covers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cache

import cv2
import numpy as np
import pytest

from oisac.core.camera import CameraIntrinsics
from oisac.link.packet import SEQ_MODULUS, Packet
from oisac.link.receiver import Receiver
from oisac.link.results import RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel
from oisac.sim.wild import WildCamera, WildConditions, random_pose

V_TOL = 0.6 / 1023 + 1e-9
OMEGA_TOL = 0.2 / 1023 + 1e-9
TOL_FIT_PX = 1.0
TOL_PATTERN_PX = 2.0

TX = FrameRenderer()
LAY = TX.layout
MX, MY = LAY.module_x_px, LAY.module_y_px  # one marker module, screen px (67.5 x 60)
CENTRES = LAY.marker_centres_px  # A, B, C, D
IMG_W, IMG_H = 640, 480
PANEL = np.array([[0, 0], [LAY.width_px, 0], [LAY.width_px, LAY.height_px], [0, LAY.height_px]], float)
NAMES = "ABCD"
SIDES = {"left": (0, 2), "right": (1, 3)}  # the short edges: A-C and B-D
WHITE, BLACK = 255, 0


def packet(k: int) -> Packet:
    """A packet of its own for case ``k``: values away from zero and from the range's ends."""
    rng = np.random.default_rng([k, 91])
    return Packet(
        float(rng.uniform(-0.55, 0.55)), float(rng.uniform(-0.18, 0.18)), int(rng.integers(SEQ_MODULUS))
    )


def same(got: Packet | None, sent: Packet) -> bool:
    return (
        got is not None
        and abs(got.v - sent.v) <= V_TOL
        and abs(got.omega - sent.omega) <= OMEGA_TOL
        and got.seq == sent.seq
    )


class WrongPacketError(Exception):
    """A packet that was not shown was accepted: never expected, so no expected failure hides it."""


def assert_nothing_wrong(r: RxResult, shown: tuple[Packet, ...]) -> None:
    """Every packet the result holds was shown (the primary and every sighting)."""
    got = [r.packet] + [s.packet for s in r.sightings]
    for p in got:
        if p is not None and not any(same(p, s) for s in shown):
            raise WrongPacketError(f"WRONG PACKET accepted: {p} (shown: {shown})")


# --------------------------------------------------------------------------- the screen's damage


def nested(screen: np.ndarray, centre, halves, values, sx: float = 1.0, sy: float = 1.0) -> None:
    """Nested rectangles about ``centre``: half-sizes in modules (outermost first) and values.

    ``sx`` and ``sy`` scale the modules across and down (1: a real marker's).
    """
    cx, cy = centre
    for half, value in zip(halves, values, strict=True):
        hx, hy = half * MX * sx, half * MY * sy
        screen[round(cy - hy) : round(cy + hy), round(cx - hx) : round(cx + hx)] = value


def cut_gap(screen: np.ndarray, k: int, side: str, width: float, offset: float) -> None:
    """Cut a gap through marker ``k``'s black ring: its centre joins its outer ring.

    ``side`` is where the gap is (left, right, top, bottom of the marker), ``width`` its size
    along that side and ``offset`` its centre's offset along it, both in modules; the centre
    spans [-1, 1] modules, so a gap with ``|offset| - width / 2 < 1`` touches it.
    """
    cx, cy = CENTRES[k]
    lo, hi = offset - width / 2, offset + width / 2
    if side in ("left", "right"):
        sgn = 1 if side == "right" else -1
        xs = sorted((cx + sgn * MX, cx + sgn * 2 * MX))
        ys = (cy + lo * MY, cy + hi * MY)
    else:
        sgn = 1 if side == "bottom" else -1
        ys = tuple(sorted((cy + sgn * MY, cy + sgn * 2 * MY)))
        xs = [cx + lo * MX, cx + hi * MX]
    screen[round(ys[0]) : round(ys[1]), round(xs[0]) : round(xs[1])] = WHITE


#: Look-alikes of a marker, by value from the outside in at half-sizes 3, 2, 1 modules (a marker
#: is white, black, white), or at half-module rings.
LOOKALIKES = {
    "filled": ([3, 2, 1], [WHITE, WHITE, WHITE]),  # the black ring filled: a white square
    "black-white-black": ([3, 2, 1], [BLACK, WHITE, BLACK]),
    "white-white-black": ([3, 2, 1], [WHITE, WHITE, BLACK]),
    "white-black-black": ([3, 2, 1], [WHITE, BLACK, BLACK]),
    "half-module-rings": ([3, 2.5, 2, 1.5, 1, 0.5], [WHITE, BLACK, WHITE, BLACK, WHITE, BLACK]),
}


def lookalike(screen: np.ndarray, k: int, kind: str) -> None:
    halves, values = LOOKALIKES[kind]
    nested(screen, CENTRES[k], halves, values)


# --------------------------------------------------------------------------------- the camera


def pose_at(distance: float, angle_deg: float) -> RelativePose:
    return RelativePose.from_screen_distance(distance, math.radians(angle_deg))


@cache
def _geometry() -> CameraModel:
    return CameraModel(np.random.default_rng(0), layout=LAY)


def placed(pose: RelativePose, where: tuple, seed: int) -> CameraModel:
    """A camera whose principal point puts the panel where ``where`` says (an exact image shift).

    ``("at", u, v)``: the panel's centre at image (u, v), kept 2 px inside the image;
    ``("edge", side, margin)``: the panel's bounding box ``margin`` px from that image border;
    ``("out", side, fraction)``: that fraction of the panel's width beyond that border.
    """
    geo = _geometry()
    corners = geo.project(pose, PANEL)
    centre = geo.project(pose, np.array([[LAY.width_px / 2, LAY.height_px / 2]]))[0]
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    kind = where[0]
    if kind == "at":
        shift = np.array(where[1:3], float) - centre
        shift = np.clip(shift, 2.0 - lo, [IMG_W - 3.0, IMG_H - 3.0] - hi)
    elif kind == "edge":
        side, margin = where[1], where[2]
        shift = np.array([IMG_W / 2, IMG_H / 2]) - (lo + hi) / 2
        if side == "left":
            shift[0] = margin - lo[0]
        elif side == "right":
            shift[0] = IMG_W - 1 - margin - hi[0]
        elif side == "top":
            shift[1] = margin - lo[1]
        else:
            shift[1] = IMG_H - 1 - margin - hi[1]
    else:  # "out"
        side, fraction = where[1], where[2]
        shift = np.array([IMG_W / 2, IMG_H / 2]) - (lo + hi) / 2
        width = hi[0] - lo[0]
        if side == "right":
            shift[0] = IMG_W - 1 - (hi[0] - fraction * width)
        else:
            shift[0] = -(lo[0] + fraction * width)
    intr = CameraIntrinsics(IMG_W, IMG_H, 500.0, 500.0, 320.0 + float(shift[0]), 240.0 + float(shift[1]))
    return CameraModel(np.random.default_rng([seed, 5]), intrinsics=intr, layout=LAY)


@dataclass(frozen=True)
class View:
    distance: float
    angle: float
    where: tuple = ("at", 320.0, 240.0)

    @property
    def pose(self) -> RelativePose:
        return pose_at(self.distance, self.angle)

    def label(self) -> str:
        w = "-".join(f"{x:g}" if isinstance(x, float | int) else str(x) for x in self.where)
        return f"{self.distance:g}m-{self.angle:+g}deg-{w}"


def film(screen: np.ndarray, view: View, seed: int, effects: CameraEffects | None = None, background=None):
    cam = placed(view.pose, view.where, seed)
    shot = cam.capture(screen, view.pose, effects or CameraEffects(), background=background)
    return cam, shot


def module_px(cam: CameraModel, pose: RelativePose, k: int) -> float:
    """Marker ``k``'s smaller module side in the image, px."""
    c = CENTRES[k]
    p = cam.project(pose, np.array([c, c + np.array([MX, 0.0]), c + np.array([0.0, MY])]))
    return float(min(np.hypot(*(p[1] - p[0])), np.hypot(*(p[2] - p[0]))))


class PointsOffError(AssertionError):
    """The packet is right but a point is outside its tolerance (what the expected failures raise)."""


def check_decoded(r: RxResult, shot, sent: Packet, damaged: tuple[int, ...]) -> None:
    assert_nothing_wrong(r, (sent,))
    assert r.status == "ok", f"{r.status}: {r.reason}"
    assert same(r.packet, sent), r.packet
    assert r.points is not None
    err = np.hypot(*(np.asarray(r.points) - shot.points).T)
    for k in range(4):
        tol = TOL_PATTERN_PX if k in damaged else TOL_FIT_PX
        if err[k] > tol:
            raise PointsOffError(
                f"marker {NAMES[k]} off by {err[k]:.2f} px (tolerance {tol} px): {err.round(2)}"
            )


def points_off(reason: str):
    """An expected failure of the points alone: a wrong or missing packet still fails the case."""
    return pytest.mark.xfail(raises=PointsOffError, strict=True, reason=reason)


def not_decoded(reason: str):
    """An expected failure to decode (an assertion); a wrong packet still fails the case."""
    return pytest.mark.xfail(raises=AssertionError, strict=True, reason=reason)


# ------------------------------------------------------------- 1. markers cut through their ring

DISTANCES = (0.6, 1.0, 1.5)
ANGLES = (0.0, 20.0, -20.0, 40.0, -40.0, 55.0, -55.0)
#: (side of the marker, width in modules, offset along the side in modules)
GAPS = (
    ("right", 1.0, 0.0),
    ("left", 1.0, 0.5),
    ("top", 2.0, 0.0),
    ("bottom", 1.0, -0.5),
    ("right", 2.0, 0.5),
    ("top", 1.0, 0.5),
    ("left", 2.0, -0.5),
    ("bottom", 2.0, 0.0),
    ("top", 1.0, -0.5),
)
#: Where the panel falls: sub-pixel phases, across the image, against each border (3 px off).
PLACES = (
    ("at", 320.0, 240.0),
    ("at", 320.25, 240.5),
    ("at", 180.5, 150.75),
    ("at", 470.75, 330.25),
    ("edge", "left", 3.0),
    ("at", 460.5, 140.5),
    ("edge", "right", 3.0),
    ("at", 170.25, 340.75),
    ("edge", "top", 3.0),
    ("at", 321.5, 239.25),
    ("edge", "bottom", 3.0),
)


#: Cases whose packet decodes but whose points miss the tolerance today, by id.
GAP_POINTS_OFF = {
    "two-left-left2-right1-0.6m--40deg-at-180.5-150.75": (
        "A, with a 2-module gap on its outer side reaching its black ring's corner, is placed 2.06 px "
        "(0.34 module) from its centre at 0.6 m and -40 deg; the same cut gives 1.9-2.3 px over 20 "
        "seeds and three places there, and 1.9-2.0 px at 0.6 and 0.8 m face on: a steady pull of about "
        "a third of a module, beyond the specification's 'pixel or so'"
    ),
}


def _mark(case_id: str, table: dict[str, str], mark) -> list:
    return [mark(table[case_id])] if case_id in table else []


def _gap_cases() -> list:
    cases = []
    i = 0
    for d in DISTANCES:
        for a in ANGLES:
            # one marker: A, B, C, D in turn
            k = i % 4
            gap = GAPS[i % len(GAPS)]
            where = PLACES[(3 * i) % len(PLACES)]
            view = View(d, a, where)
            cases.append(
                pytest.param(view, ((k, gap),), i, id=f"one-{NAMES[k]}-{gap[0]}{gap[1]:g}-{view.label()}")
            )
            # two markers of one side, cut at different places
            side = "left" if i % 2 == 0 else "right"
            k1, k2 = SIDES[side]
            g1, g2 = GAPS[(i + 2) % len(GAPS)], GAPS[(i + 5) % len(GAPS)]
            where = PLACES[(3 * i + 1) % len(PLACES)]
            view = View(d, a, where)
            cid = f"two-{side}-{g1[0]}{g1[1]:g}-{g2[0]}{g2[1]:g}-{view.label()}"
            marks = _mark(cid, GAP_POINTS_OFF, points_off)
            cases.append(pytest.param(view, ((k1, g1), (k2, g2)), 100 + i, id=cid, marks=marks))
            i += 1
    return cases


@pytest.mark.parametrize(("view", "gaps", "seed"), _gap_cases())
def test_cut_markers_complete_to_the_exact_packet(view, gaps, seed):
    sent = packet(seed)
    screen = TX.render(sent)
    for k, (side, width, offset) in gaps:
        cut_gap(screen, k, side, width, offset)
    _, shot = film(screen, view, seed)
    assert shot.screen_in_view
    r = Receiver().receive(shot.image)
    check_decoded(r, shot, sent, tuple(k for k, _ in gaps))


# ------------------------------------------------- 2. glare, cover and low contrast over a marker


def marker_quad(cam: CameraModel, pose: RelativePose, k: int, grow: float = 0.0, part=None) -> np.ndarray:
    """Image polygon of marker ``k`` (``grow`` modules larger all round), or of a part of it.

    ``part``: None, or ``(x0, y0, x1, y1)`` as fractions of the marker's box (0..1 across).
    """
    cx, cy = CENTRES[k]
    hw, hh = LAY.marker_w_px / 2 + grow * MX, LAY.marker_h_px / 2 + grow * MY
    x0, y0, x1, y1 = (0.0, 0.0, 1.0, 1.0) if part is None else part
    xa, xb = cx - hw + 2 * hw * x0, cx - hw + 2 * hw * x1
    ya, yb = cy - hh + 2 * hh * y0, cy - hh + 2 * hh * y1
    return cam.project(pose, np.array([[xa, ya], [xb, ya], [xb, yb], [xa, yb]]))


def soft_mask(quad: np.ndarray, feather_px: float) -> np.ndarray:
    """1 inside ``quad``, 0 outside, with an edge blurred over about ``feather_px``."""
    m = np.zeros((IMG_H, IMG_W), np.float32)
    cv2.fillConvexPoly(m, np.round(quad * 16).astype(np.int32), 1.0, cv2.LINE_AA, 4)
    if feather_px > 0:
        m = cv2.GaussianBlur(m, (0, 0), feather_px)
    return m[..., None]


def glare(img: np.ndarray, centre: np.ndarray, sigma: float, peak: float) -> np.ndarray:
    ys, xs = np.mgrid[0:IMG_H, 0:IMG_W]
    spot = peak * np.exp(-((xs - centre[0]) ** 2 + (ys - centre[1]) ** 2) / (2 * sigma**2))
    return np.clip(img + spot[..., None], 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class Spoil:
    """What is done to marker ``k``'s image: ``kind`` and its strength."""

    kind: str  # glare, dark-cover, bright-cover, low-contrast
    k: int
    amount: float = 0.0  # glare peak (grey levels) or contrast kept
    part: tuple[float, float, float, float] | None = None  # the covered third


def _outer_third(k: int) -> tuple[float, float, float, float]:
    return (0.0, 0.0, 1 / 3, 1.0) if k in (0, 2) else (2 / 3, 0.0, 1.0, 1.0)


def _inner_third(k: int) -> tuple[float, float, float, float]:
    return (2 / 3, 0.0, 1.0, 1.0) if k in (0, 2) else (0.0, 0.0, 1 / 3, 1.0)


def spoil(img: np.ndarray, cam: CameraModel, pose: RelativePose, s: Spoil) -> np.ndarray:
    out = img.astype(np.float32)
    if s.kind == "glare":
        quad = marker_quad(cam, pose, s.k)
        sigma = 0.5 * float(np.ptp(quad[:, 0]))  # the spot spans the marker
        return glare(out, quad.mean(axis=0), sigma, s.amount)
    if s.kind in ("dark-cover", "bright-cover"):
        m = soft_mask(marker_quad(cam, pose, s.k, part=s.part), 0.5)
        value = 12.0 if s.kind == "dark-cover" else 245.0
        out = out * (1 - m) + value * m
    elif s.kind == "low-contrast":
        # the marker and its quiet zone scaled towards mid-grey, with a soft edge (a shadow or haze)
        m = soft_mask(marker_quad(cam, pose, s.k, grow=0.5), 0.5 * module_px(cam, pose, s.k))
        out = out * (1 - m) + (128 + (out - 128) * s.amount) * m
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


#: (what is done to one marker, the view, the other marker of its side cut through its ring or
#: None). Alone, the spoilt marker may still be found by the normal search; with its partner cut,
#: the normal search finds no screen and the pattern search must find both markers of that side.
#: Glare: a Gaussian spot (sigma half the marker's width) of the given peak added and clipped; at
#: 220 the black ring's sides are still ~35 grey levels below the clipped white. Low contrast: the
#: marker and half a module round it scaled towards grey, keeping 5-30 % of its 205 levels (at
#: 5 %, 10 levels against noise sigma 2: a matched filter over the marker's ~10^3 px sees it).
#: Covers: a dark (12) or bright (245) board over a third of the marker: 24 of 36 modules show.
OTHER = {0: 2, 2: 0, 1: 3, 3: 1}
SPOILS = (
    (Spoil("glare", 0, 120.0), View(1.0, 0.0), None),
    (Spoil("glare", 3, 160.0), View(0.8, 30.0, ("at", 300.5, 250.25)), None),
    (Spoil("glare", 1, 220.0), View(1.3, -45.0, ("at", 350.25, 220.5)), None),
    (Spoil("glare", 0, 160.0), View(1.0, 0.0), 2),
    (Spoil("glare", 3, 220.0), View(0.8, 30.0, ("at", 300.5, 250.25)), 1),
    (Spoil("glare", 2, 220.0), View(1.3, -45.0, ("at", 350.25, 220.5)), 0),
    (Spoil("glare", 1, 160.0), View(0.6, 15.0), 3),
    (Spoil("glare", 0, 220.0), View(1.5, 50.0), 2),
    (Spoil("dark-cover", 0, part=(0.0, 0.0, 1.0, 1 / 3)), View(1.0, 0.0), None),  # top third
    (Spoil("dark-cover", 3, part=(0.0, 2 / 3, 1.0, 1.0)), View(0.8, -30.0), None),  # bottom third
    (Spoil("dark-cover", 1, part=_inner_third(1)), View(1.2, 40.0), None),
    (Spoil("dark-cover", 2, part=_outer_third(2)), View(0.9, 20.0), None),
    (Spoil("dark-cover", 1, part=(0.0, 0.0, 1.0, 1 / 3)), View(1.0, 20.0), 3),
    (Spoil("dark-cover", 2, part=_inner_third(2)), View(0.8, -40.0, ("at", 250.5, 200.25)), 0),
    (Spoil("dark-cover", 2, part=_outer_third(2)), View(0.6, 0.0, ("at", 300.25, 250.5)), 0),
    (Spoil("bright-cover", 1, part=(0.0, 0.0, 1.0, 1 / 3)), View(1.0, -20.0), None),
    (Spoil("bright-cover", 2, part=_inner_third(2)), View(0.7, 0.0), None),
    (Spoil("bright-cover", 0, part=_outer_third(0)), View(1.2, 35.0), None),
    (Spoil("bright-cover", 3, part=(0.0, 2 / 3, 1.0, 1.0)), View(1.1, 10.0), 1),
    (Spoil("bright-cover", 0, part=_outer_third(0)), View(0.9, -30.0, ("at", 380.25, 260.75)), 2),
    (Spoil("low-contrast", 0, 0.3), View(1.0, 0.0), None),
    (Spoil("low-contrast", 3, 0.1), View(0.8, 40.0), None),
    (Spoil("low-contrast", 1, 0.05), View(1.2, -30.0), None),
    (Spoil("low-contrast", 0, 0.2), View(1.0, 0.0), 2),
    (Spoil("low-contrast", 3, 0.1), View(0.8, 30.0, ("at", 300.5, 250.25)), 1),
    (Spoil("low-contrast", 2, 0.05), View(1.3, -45.0, ("at", 350.25, 220.5)), 0),
    (Spoil("low-contrast", 1, 0.1), View(1.5, 50.0), 3),
    # the marker A cut as in the first gap (right side, one module)
    (Spoil("dark-cover", 2, part=_outer_third(2)), View(0.6, 0.0), (0, GAPS[0])),
    (Spoil("dark-cover", 2, part=_outer_third(2)), View(0.6, 0.0, ("at", 330.5, 235.25)), (0, GAPS[0])),
)
#: Cases whose packet decodes but whose points miss the tolerance today.
SPOILS_POINTS_OFF: dict[int, str] = {
    27: "a dark board over C's outer third (A cut) at 0.6 m face on: the packet decodes but C is placed "
    "2.9 px (a third of its 9 px module) from its centre, though C's whole white centre and the rest of "
    "its rings show (2.8-3.0 px over three seeds; under 2 px with the panel at (330.5, 235.25)); at 0.9 m "
    "and 20 deg, without the cut, the board gives 1.9-2.5 px on 10 of 15 seeds",
}


def _spoil_id(s: Spoil, v: View, cut) -> str:
    part = "" if s.part is None else "-" + "_".join(f"{p:.2f}" for p in s.part)
    other = "" if cut is None else f"-cut{NAMES[cut if isinstance(cut, int) else cut[0]]}"
    if isinstance(cut, tuple):
        other += f"{cut[1][0]}{cut[1][1]:g}"
    return f"{s.kind}-{NAMES[s.k]}-{s.amount:g}{part}{other}-{v.label()}"


@pytest.mark.parametrize(
    ("spoilt", "view", "cut", "seed"),
    [
        pytest.param(
            s,
            v,
            c,
            200 + i,
            id=_spoil_id(s, v, c),
            marks=[points_off(SPOILS_POINTS_OFF[i])] if i in SPOILS_POINTS_OFF else [],
        )
        for i, (s, v, c) in enumerate(SPOILS)
    ],
)
def test_spoilt_marker_still_decodes(spoilt, view, cut, seed):
    sent = packet(seed)
    screen = TX.render(sent)
    if isinstance(cut, int):
        cut = (cut, GAPS[seed % len(GAPS)])
    if cut is not None:
        cut_gap(screen, cut[0], *cut[1])
    cam, shot = film(screen, view, seed)
    assert shot.screen_in_view
    img = spoil(shot.image, cam, view.pose, spoilt)
    r = Receiver().receive(img)
    check_decoded(r, shot, sent, (spoilt.k,) if cut is None else (spoilt.k, cut[0]))


@pytest.mark.parametrize(
    ("k", "view", "seed"),
    [
        pytest.param(0, View(1.0, 0.0), 280, id="A-1m"),
        pytest.param(3, View(0.8, 30.0), 281, id="D-0.8m-30deg"),
        pytest.param(1, View(1.3, -45.0), 282, id="B-1.3m--45deg"),
    ],
)
def test_glare_that_wipes_the_black_ring_never_gives_a_wrong_packet(k, view, seed):
    """A spot of peak 300 clips the black ring to white within ~2.2 modules of the centre.

    The ring pattern is mostly gone (only its corners show), so no status is required; nothing
    wrong may come out.
    """
    sent = packet(seed)
    screen = TX.render(sent)
    cut_gap(screen, OTHER[k], "right", 1.0, 0.0)
    cam, shot = film(screen, view, seed)
    img = spoil(shot.image, cam, view.pose, Spoil("glare", k, 300.0))
    r = Receiver().receive(img)
    assert_nothing_wrong(r, (sent,))
    if r.packet is not None:  # if it is read, it is read right
        err = np.hypot(*(np.asarray(r.points) - shot.points).T)
        assert err.max() <= TOL_PATTERN_PX, err


# ------------------------------------------------------------------------------------- 3. traps

FILLED = (
    ((0,), (), View(1.0, 0.0)),
    ((3,), (), View(0.7, 40.0, ("at", 330.5, 235.25))),
    ((1,), (), View(1.4, -55.0)),
    ((2,), (), View(0.9, 20.0, ("edge", "left", 3.0))),
    # filled, and the other marker of its side cut: no short edge with both ends a marker
    ((0,), ((2, ("right", 1.0, 0.0)),), View(1.0, 10.0)),
    # filled, and the other side's marker cut: only the pattern search could find B
    ((2,), ((1, ("left", 1.0, 0.0)),), View(0.8, -25.0)),
)


@pytest.mark.parametrize(
    ("filled", "gaps", "view", "seed"),
    [
        pytest.param(f, g, v, 300 + i, id=f"filled-{''.join(NAMES[k] for k in f)}-cut{len(g)}-{v.label()}")
        for i, (f, g, v) in enumerate(FILLED)
    ],
)
def test_filled_marker_is_no_marker(filled, gaps, view, seed):
    """A white square has no ring pattern: no screen, so ``no_markers`` (and no packet)."""
    sent = packet(seed)
    screen = TX.render(sent)
    for k in filled:
        lookalike(screen, k, "filled")
    for k, (side, width, offset) in gaps:
        cut_gap(screen, k, side, width, offset)
    _, shot = film(screen, view, seed)
    r = Receiver().receive(shot.image)
    assert_nothing_wrong(r, (sent,))
    assert r.status == "no_markers", (r.status, r.reason, r.packet)


LOOKS = (
    ("left", "black-white-black", View(1.0, 0.0)),
    ("right", "white-white-black", View(0.8, 30.0)),
    ("left", "white-black-black", View(1.2, -40.0)),
    ("right", "half-module-rings", View(0.7, 0.0)),
    ("left", "half-module-rings", View(1.0, 50.0)),
    ("right", "black-white-black", View(1.3, -20.0)),
)


@pytest.mark.parametrize(
    ("side", "kind", "view", "seed"),
    [pytest.param(s, k, v, 400 + i, id=f"{s}-{k}-{v.label()}") for i, (s, k, v) in enumerate(LOOKS)],
)
def test_lookalikes_of_another_ring_order_are_no_markers(side, kind, view, seed):
    """One side's markers replaced by squares of another ring order: only two markers remain."""
    sent = packet(seed)
    screen = TX.render(sent)
    for k in SIDES[side]:
        lookalike(screen, k, kind)
    _, shot = film(screen, view, seed)
    r = Receiver().receive(shot.image)
    assert_nothing_wrong(r, (sent,))
    assert r.status == "no_markers", (r.status, r.reason, r.packet)


# A second screen half hidden behind the first: only one edge of it shows (A-C with the bar when
# it is on the left, B-D when on the right), and the first screen's markers lie where a panel
# turned about that edge would put its other side. The first screen has one marker cut, so that
# no screen of four markers is found and the completion runs from both screens' edges; only the
# first screen's packet can be read.
BESIDE = (
    # (back screen's side, cut marker of the front screen, front and back distances, the front
    # screen's near edge offset from the back screen's lone edge in L1s, view angle)
    ("left", 1, 1.2, 1.25, 0.7, 0.0),
    ("left", 0, 1.2, 1.25, 0.6, 0.0),
    ("left", 3, 1.0, 1.1, 0.8, 15.0),
    ("left", 2, 1.3, 1.3, 0.5, -10.0),
    ("right", 0, 1.2, 1.25, 0.7, 0.0),
    ("right", 3, 1.0, 1.05, 0.6, -20.0),
    ("right", 1, 1.0, 1.05, 0.6, -10.0),
)


#: Cases a person reads that the receiver does not decode today, by id.
BESIDE_LOST: dict[str, str] = {}


def _beside_id(c: tuple) -> str:
    return f"back-{c[0]}-cut{NAMES[c[1]]}-{c[2]:g}m-behind{c[3]:g}m-at{c[4]:g}L1-{c[5]:+g}deg"


def _edge_x(pose: RelativePose, k: int) -> float:
    """Marker ``k``'s x minus the panel centre's x in the image (the same under any image shift)."""
    geo = _geometry()
    pts = geo.project(pose, np.array([CENTRES[k], [LAY.width_px / 2, LAY.height_px / 2]]))
    return float(pts[0, 0] - pts[1, 0])


def _beside(side: str, cut: int, d_front: float, d_back: float, offset: float, angle: float, seed: int):
    back_sent, front_sent = packet(seed), packet(seed + 1)
    l1_img = 500.0 * LAY.l1_m / d_front
    back = View(d_back, angle, ("at", 230.0 if side == "left" else 410.0, 240.0))
    _, back_shot = film(TX.render(back_sent), back, seed)
    front_pose = pose_at(d_front, angle)
    if side == "left":  # the front's A-C edge `offset` L1 right of the back's A-C edge
        u = back_shot.points[0, 0] + offset * l1_img - _edge_x(front_pose, 0)
    else:  # the front's B-D edge `offset` L1 left of the back's B-D edge
        u = back_shot.points[1, 0] - offset * l1_img - _edge_x(front_pose, 1)
    front = View(d_front, angle, ("at", float(u), 241.5))
    screen = TX.render(front_sent)
    cut_gap(screen, cut, "right" if cut in (1, 3) else "left", 1.0, 0.0)
    cam, shot = film(screen, front, seed + 1, background=back_shot.image)
    near = 0.0 if side == "left" else float(LAY.width_px)  # the front panel's edge over the back
    front_edge = cam.project(front_pose, np.array([[near, LAY.height_px / 2]]))[0, 0]
    return back_sent, front_sent, back_shot, shot, front_edge


@pytest.mark.parametrize(
    ("side", "cut", "d_front", "d_back", "offset", "angle"),
    [
        pytest.param(*c, id=_beside_id(c), marks=_mark(_beside_id(c), BESIDE_LOST, not_decoded))
        for c in BESIDE
    ],
)
def test_second_screens_edge_beside_the_first(side, cut, d_front, d_back, offset, angle):
    seed = 500 + 10 * BESIDE.index((side, cut, d_front, d_back, offset, angle))
    back_sent, front_sent, back_shot, shot, front_edge = _beside(
        side, cut, d_front, d_back, offset, angle, seed
    )
    # the back screen's far side is hidden: those markers lie wholly behind the front panel
    half_marker = 0.5 * 500.0 * LAY.marker_w_px * LAY.pitch_x_m / d_back
    if side == "left":
        assert back_shot.points[[1, 3], 0].min() - half_marker > front_edge
    else:
        assert back_shot.points[[0, 2], 0].max() + half_marker < front_edge
    r = Receiver().receive(shot.image)
    assert_nothing_wrong(r, (back_sent, front_sent))
    for s in r.sightings:  # a sighting's packet is the screen its points are on
        err = np.hypot(*(np.asarray(s.points) - shot.points).T).max()
        assert same(s.packet, front_sent) and err <= TOL_PATTERN_PX, (s.packet, err)
    check_decoded(r, shot, front_sent, (cut,))


PAIRS = (
    # (left screen's cut marker, right screen's cut marker, distance, angle, gap between panels in m)
    (1, 0, 1.4, 0.0, 0.01),
    (3, 2, 1.5, 20.0, 0.0),
    (0, 3, 1.4, -15.0, 0.02),
)


@pytest.mark.parametrize(
    ("cut_left", "cut_right", "distance", "angle", "gap_m"),
    [
        pytest.param(*c, id=f"cut{NAMES[c[0]]}-cut{NAMES[c[1]]}-{c[2]:g}m-{c[3]:+g}deg-gap{c[4]:g}m")
        for c in PAIRS
    ],
)
def test_two_screens_side_by_side_never_mix(cut_left, cut_right, distance, angle, gap_m):
    """Two whole screens, each with one marker cut, side by side: both are readable.

    Whatever decodes must be one of the two, with the points of the screen it is on (no screen
    made of one's edge and the other's markers). At least one must decode.
    """
    seed = 560 + PAIRS.index((cut_left, cut_right, distance, angle, gap_m))
    sent = (packet(seed), packet(seed + 50))
    pose = pose_at(distance, angle)
    width_img = float(np.ptp(_geometry().project(pose, PANEL)[:, 0]))
    step = width_img * (1 + (gap_m + 2 * 0.008) / LAY.width_m)  # panel, bezels and gap
    shots = []
    background = None
    for j, (u, cut) in enumerate(((320.0 - step / 2, cut_left), (320.0 + step / 2, cut_right))):
        screen = TX.render(sent[j])
        cut_gap(screen, cut, "top", 1.0, 0.0)
        _, shot = film(
            screen, View(distance, angle, ("at", u, 240.0 + 0.5 * j)), seed + j, background=background
        )
        background = shot.image
        shots.append(shot)
    r = Receiver().receive(shots[-1].image)
    assert_nothing_wrong(r, sent)
    found = [(r.packet, r.points)] + [(s.packet, s.points) for s in r.sightings]
    for p, pts in found:
        if p is None:
            continue
        j = 0 if same(p, sent[0]) else 1
        err = np.hypot(*(np.asarray(pts) - shots[j].points).T).max()
        assert err <= TOL_PATTERN_PX, (j, err)
    print(f"pair {NAMES[cut_left]}/{NAMES[cut_right]}: {r.status}, {len(r.sightings)} sighting(s)")
    assert r.status == "ok", (r.status, r.reason)


HALF_OUT = (
    (View(1.0, 0.0, ("out", "right", 0.5)), "B-D outside on the right"),
    (View(0.8, 30.0, ("out", "left", 0.55)), "A-C outside on the left"),
    (View(1.2, -30.0, ("out", "right", 0.45)), "B-D outside on the right"),
    (View(0.7, 0.0, ("out", "left", 0.4)), "A-C outside on the left"),
)


@pytest.mark.parametrize(
    ("view", "what", "seed"), [pytest.param(v, w, 600 + i, id=v.label()) for i, (v, w) in enumerate(HALF_OUT)]
)
def test_screen_half_out_of_the_image_gives_nothing(view, what, seed):
    """Two markers are outside the image: no screen of four markers, ``no_markers``."""
    sent = packet(seed)
    _, shot = film(TX.render(sent), view, seed)
    assert not shot.screen_in_view
    inside = [(0 <= p[0] <= IMG_W - 1) and (0 <= p[1] <= IMG_H - 1) for p in shot.points]
    assert sum(inside) == 2, (what, shot.points)
    r = Receiver().receive(shot.image)
    assert_nothing_wrong(r, (sent,))
    assert r.status == "no_markers", (r.status, r.reason, r.packet)


def _poster_canvas(kind: str, seed: int, targets: np.ndarray, size: np.ndarray, squeeze: float) -> np.ndarray:
    """A poster (drawn as a panel's frame) with marker patterns.

    ``targets`` are poster pixels where an edge predicts the other side's two markers, ``size``
    the scale of a real marker on the poster, ``squeeze`` the foreshortening across.
    """
    rng = np.random.default_rng([seed, 3])
    canvas = np.full((LAY.height_px, LAY.width_px), 200, np.uint8)  # a light grey poster
    if kind == "markers":
        # two rows of markers (each in its black quiet zone) on the targets' rows, of several
        # widths, the first centred on the target at the predicted foreshortening
        for tx, ty in targets:
            x = tx
            for scale in (squeeze, 0.5, 1.0, 0.65, 0.85):
                sx = scale * size[0]
                nested(canvas, (x, ty), [4, 3, 2, 1], [BLACK, WHITE, BLACK, WHITE], sx, size[1])
                x += 9 * MX * sx
    else:  # an edge look-alike: a squeezed copy of a screen's B-D edge, random cells to its left
        static = np.asarray(TX.static_frame)
        x0 = int(LAY.data_rect_px[2])
        crop = static[:, x0:]
        new_w = max(1, round(crop.shape[1] * squeeze * size[0]))
        new_h = round(crop.shape[0] * size[1])
        part = cv2.resize(crop, (new_w, new_h), interpolation=cv2.INTER_AREA)
        # the crop's B on the first target
        ox = round(targets[0, 0] - (CENTRES[1, 0] - x0) * squeeze * size[0])
        oy = round(targets[0, 1] - CENTRES[1, 1] * size[1])
        if ox > 0:
            cells = rng.integers(0, 2, size=(16, 24)).astype(np.uint8) * 255
            canvas[:, :ox] = cv2.resize(cells, (ox, LAY.height_px), interpolation=cv2.INTER_NEAREST)
        ys = slice(max(oy, 0), min(oy + new_h, LAY.height_px))
        xs = slice(max(ox, 0), min(ox + new_w, LAY.width_px))
        canvas[ys, xs] = part[ys.start - oy : ys.stop - oy, xs.start - ox : xs.stop - ox]
    return canvas


POSTERS = (
    ("markers", View(1.0, 0.0, ("at", 250.0, 240.0)), 0.7),
    ("edge", View(1.0, 0.0, ("at", 250.0, 240.0)), 0.7),
    ("edge", View(0.8, 20.0, ("at", 260.5, 235.5)), 0.6),
    ("markers", View(1.2, -25.0, ("at", 280.25, 245.0)), 0.8),
    ("edge", View(1.2, -25.0, ("at", 280.25, 245.0)), 0.85),
)


@pytest.mark.parametrize(
    ("kind", "view", "squeeze", "seed"),
    [pytest.param(k, v, s, 700 + i, id=f"{k}-{v.label()}-x{s:g}") for i, (k, v, s) in enumerate(POSTERS)],
)
def test_poster_in_front_of_a_lone_edge_gives_no_packet(kind, view, squeeze, seed):
    """A poster covers all of a screen but its A-C edge, and shows markers where B-D would be.

    What is between the edge and the poster's markers is not a packet (the poster's grey, or
    random cells): nothing may be accepted; ``no_markers`` or ``bad_packet`` are both right.
    """
    sent = packet(seed)
    cam, shot = film(TX.render(sent), view, seed)
    pose = view.pose
    a, c = shot.points[0], shot.points[2]
    # the poster: a panel-sized board 3 cm in front, its left edge a module right of the bar
    poster_pose = pose_at(view.distance - 0.03, view.angle)
    hom_screen = cam.screen_homography(pose)
    left_px = CENTRES[0, 0] + LAY.marker_w_px / 2 + 2 * MX  # screen px: right of A's quiet zone
    mid = hom_screen @ np.array([left_px, LAY.height_px / 2, 1.0])
    mid = mid[:2] / mid[2]
    hom_poster = cam.screen_homography(poster_pose)
    # move the poster sideways so that its left edge lands on `mid`
    edge = hom_poster @ np.array([0.0, LAY.height_px / 2, 1.0])
    shift = mid[0] - edge[0] / edge[2]
    intr = replace(cam.intrinsics, cx=cam.intrinsics.cx + shift)
    poster_cam = CameraModel(np.random.default_rng([seed, 9]), intrinsics=intr, layout=LAY)
    hom_poster = poster_cam.screen_homography(poster_pose)
    inv = np.linalg.inv(hom_poster)
    l1_img = float(shot.points[1, 0] - shot.points[0, 0])
    goal = np.array([a, c]) + np.array([squeeze * l1_img, 0.0])
    targets = np.array([(inv @ [*g, 1.0])[:2] / (inv @ [*g, 1.0])[2] for g in goal])
    # one real marker's scale on the poster: screen px per poster px (about 1)
    size = np.array([1.0, 1.0]) * (view.distance - 0.03) / view.distance
    canvas = _poster_canvas(kind, seed, targets, size, squeeze)
    shot2 = poster_cam.capture(canvas, poster_pose, CameraEffects(bezel_m=0.0), background=shot.image)
    r = Receiver().receive(shot2.image)
    assert_nothing_wrong(r, (sent,))
    assert r.packet is None, (r.status, r.packet)
    assert r.status in ("no_markers", "bad_packet")


def _clutter(seed: int, lone_edge: bool) -> tuple[np.ndarray, Packet]:
    """Random boxes, nested squares of random ring orders and marker-like squares.

    With ``lone_edge``, a screen's A-C edge (markers, bar and quiet zone) stays in view at the
    image's right, the rest of it outside the image or under the clutter.
    """
    rng = np.random.default_rng([seed, 17])
    sent = packet(seed)
    if lone_edge:
        view = View(float(rng.uniform(0.7, 1.3)), float(rng.uniform(-30, 30)), ("out", "right", 0.5))
        cam, shot = film(TX.render(sent), view, seed)
        img = shot.image
        right = CENTRES[0, 0] + LAY.marker_w_px / 2 + 1.5 * MX  # screen px: A-C and its quiet zone
        keep = soft_mask(cam.project(view.pose, np.array([[0, 0], [right, 0], [right, 1080], [0, 1080]])), 0)
    else:
        img = np.full((IMG_H, IMG_W, 3), 128, np.uint8)
        keep = np.zeros((IMG_H, IMG_W, 1), np.float32)
    canvas = img.copy()
    for _ in range(int(rng.integers(40, 90))):
        x, y = int(rng.integers(-30, IMG_W)), int(rng.integers(-30, IMG_H))
        s = int(rng.integers(6, 80))
        kind = rng.integers(0, 3)
        if kind == 0:  # a plain box
            grey = (int(rng.integers(0, 256)),) * 3
            cv2.rectangle(canvas, (x, y), (x + s, y + int(rng.integers(4, 80))), grey, -1)
        else:  # nested squares: 3 to 5 levels, of random values or in a marker's order
            levels = int(rng.integers(3, 6))
            vals = rng.integers(0, 256, size=levels) if kind == 1 else [20, 235, 20, 235, 235][:levels]
            for j, v in enumerate(vals):
                d = round(j * s / (2 * levels))
                cv2.rectangle(canvas, (x + d, y + d), (x + s - d, y + s - d), (int(v),) * 3, -1)
    canvas = cv2.GaussianBlur(canvas, (0, 0), 0.7).astype(np.float32) + rng.normal(0, 2.0, canvas.shape)
    out = keep * img + (1 - keep) * canvas
    return np.clip(np.rint(out), 0, 255).astype(np.uint8), sent


@pytest.mark.parametrize(("seed", "lone_edge"), [(800 + i, i % 3 == 2) for i in range(9)])
def test_random_clutter_gives_no_packet(seed, lone_edge):
    """No screen (or only one edge of one, the rest outside the image): no packet is right."""
    img, sent = _clutter(seed, lone_edge)
    r = Receiver().receive(img)
    assert_nothing_wrong(r, (sent,))
    assert r.packet is None, (r.status, r.packet)
    assert r.status in ("no_markers", "bad_packet")


# ------------------------------------------------------------------------------ 4. wild camera

WILD_SEEDS = (31, 47, 59)
WILD_CLIPS = 12  # clips of each seed
WILD_CLIP_FRAMES = 10  # frames of a clip (one room, panel, pose and damage)
DAMAGES = ("none", "one", "side")


def _damaged(screen: np.ndarray, damage: str, rng: np.random.Generator) -> np.ndarray:
    out = screen.copy()
    if damage == "one":
        ks = (int(rng.integers(4)),)
    elif damage == "side":
        ks = SIDES["left" if rng.integers(2) else "right"]
    else:
        return out
    for k in ks:
        gap = GAPS[int(rng.integers(len(GAPS)))]
        cut_gap(out, k, *gap)
    return out


@cache
def _wild_run() -> dict[str, list[int]]:
    """Frames, in view, lost and wrong, by damage, over every seed (module-level cache)."""
    tally = {d: [0, 0, 0, 0, 0] for d in DAMAGES}  # frames, in view, lost, wrong, completed
    errors: list[float] = []
    for seed in WILD_SEEDS:
        rng = np.random.default_rng([seed, 2024])
        cam = WildCamera(rng, layout=LAY)
        for clip in range(WILD_CLIPS):
            damage = DAMAGES[clip % len(DAMAGES)]
            scene = WildConditions.randomised(rng)
            distance = float(rng.uniform(0.6, 1.5))
            angle = float(rng.uniform(40.0, 60.0)) * (1 if rng.integers(2) else -1)
            pose = random_pose(rng, distance, angle, 0.1, cam.geometry)
            receiver = Receiver()
            old = packet(int(rng.integers(1 << 30)))
            old_screen = _damaged(TX.render(old), damage, np.random.default_rng([seed, clip]))
            for _ in range(WILD_CLIP_FRAMES):
                cond = WildConditions.randomised(rng, base=scene)
                new = packet(int(rng.integers(1 << 30)))
                screen = _damaged(TX.render(new), damage, np.random.default_rng([seed, clip]))
                shot = cam.capture((old_screen, screen), pose, cond)
                r = receiver.receive(shot.image)
                shown = (old, new) if shot.tear_row is not None else (new,)
                got = [r.packet] + [s.packet for s in r.sightings]
                wrong = any(p is not None and not any(same(p, s) for s in shown) for p in got)
                t = tally[damage]
                t[0] += 1
                t[1] += shot.screen_in_view
                t[2] += shot.screen_in_view and r.packet is None
                t[3] += wrong
                t[4] += r.packet is not None and r.counters.get("completions", 0) > 0
                if r.points is not None and r.packet is not None:
                    errors.append(float(np.abs(np.asarray(r.points) - shot.points).max()))
                old, old_screen = new, screen
    lines = [f"wild camera, 40-60 deg, 0.6-1.5 m, seeds {WILD_SEEDS}:"]
    for d, (n, seen, lost, wrong, completed) in tally.items():
        plr = lost / seen if seen else float("nan")
        lines.append(
            f"  damage={d:5s} frames={n:3d} in_view={seen:3d} lost={lost:3d} PLR={plr:.3f} wrong={wrong} "
            f"(decoded after a completion ran: {completed})"
        )
    if errors:
        lines.append(
            f"  point error of accepted frames: median {np.median(errors):.2f} px, "
            f"p95 {np.percentile(errors, 95):.2f} px"
        )
    print("\n".join(lines))
    return tally


def test_wild_camera_at_steep_angles_never_accepts_a_wrong_packet():
    tally = _wild_run()
    assert sum(t[0] for t in tally.values()) == len(WILD_SEEDS) * WILD_CLIPS * WILD_CLIP_FRAMES
    assert all(t[3] == 0 for t in tally.values()), f"WRONG PACKETS in the wild: {tally}"
