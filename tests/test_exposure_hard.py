"""Independent, hard cases for the screen-metered exposure control (:mod:`oisac.sensing.exposure`).

Written from the feature's specification and the wild camera model only (not from the
implementation or its author's tests). Two kinds of case:

* exact ones on synthetic grey images: the gamma law towards grey 200, the 98th percentile over
  the quadrilateral A, B, D, C, the 2x cap, halving on clipping, the hold and the bracket order,
  and the input checks;
* closed loops through the real receiver and :class:`~oisac.sim.wild.WildCamera`, in scenes the
  camera's own metering gets wrong (a backlit window, a very dark room with a bright panel, a TN
  panel off-axis), one it gets right (a lit office), a scene that changes from one frame to the
  next, a leader that leaves the view for longer than the hold, and a look-alike screen that is
  found but never decodes.

The screen's brightness is always measured here from the camera's true marker centres, not
from the receiver's points the control was given.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from itertools import pairwise

import cv2
import numpy as np
import pytest

from oisac.errors import InputError
from oisac.experiments.wild_point import exposed, reported_exposure
from oisac.link.images import GrayFrame
from oisac.link.packet import Packet
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.exposure import ExposureControl, ExposureParams, ExposureRequest
from oisac.sim.wild import WildCamera, WildConditions, WildPose, random_pose
from oisac.sim.wild.pose import panel_corners_px

TARGET = 200.0
GAMMA = 2.2
HOLD = 10
BRACKET = (1.0, 0.25, 1.0, 2.5)
#: Where a screen metered on counts as well exposed (its 98th-percentile grey level).
BAND = (150.0, 235.0)

TX = FrameRenderer()
LAYOUT = TX.layout


# --------------------------------------------------------------------------- helpers


def quad_mask(shape: tuple[int, int], points: np.ndarray) -> np.ndarray:
    """Pixels inside the quadrilateral A, B, D, C of the (4, 2) marker centres A, B, C, D."""
    a, b, c, d = np.asarray(points, dtype=np.float64)
    mask = np.zeros(shape, np.uint8)
    poly = np.rint(np.array([a, b, d, c]) * 16.0).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(mask, [poly], 255, cv2.LINE_8, 4)
    return mask > 0


def screen_stats(gray: np.ndarray, points: np.ndarray) -> tuple[float, float]:
    """(98th-percentile grey level, fraction of pixels >= 250) inside the screen's quadrilateral."""
    values = gray[quad_mask(gray.shape, points)]
    return float(np.percentile(values, 98)), float(np.mean(values >= 250))


def law(p98: float, clipped: float) -> float:
    """The factor the specification asks for, given a screen's p98 and clipped fraction."""
    if clipped > 0.02:
        return 0.5
    return min(2.0, max(0.5, (TARGET / max(p98, 1.0)) ** GAMMA))


@dataclass(frozen=True)
class Shot:
    """One frame of a closed loop."""

    request: ExposureRequest | None  # what the control asked for this image (None: no control)
    used: float  # exposure time x gain the camera reports
    in_view: bool
    found: bool  # the receiver reported points
    decoded: bool  # the right packet (the one shown) was accepted
    p98: float  # of the leader's screen, from the true marker centres (NaN out of view)
    clipped: float  # fraction of the leader's screen >= 250
    rx_stats: tuple[float, float] | None  # (p98, clipped) inside the receiver's own points
    locked: bool | None  # the control's lock after its update


def corrupt(screen: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The screen with its data matrix replaced by random blocks: found, but no packet decodes."""
    out = screen.copy()
    x0, y0, x1, y1 = (int(round(v)) for v in LAYOUT.data_rect_px)
    blocks = rng.integers(0, 2, size=(12, 16)).astype(np.uint8) * 255
    out[y0:y1, x0:x1] = cv2.resize(blocks, (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)
    return out


@dataclass(frozen=True)
class Decoy:
    """A look-alike screen (same markers and stripes, a data matrix that never decodes)."""

    pose: WildPose
    panel_nits: float


def run_clip(
    conds: list[WildConditions],
    poses: list[WildPose],
    seed: int,
    control: ExposureControl | None,
    blank: Callable[[int], bool] = lambda i: False,
    decoy: Decoy | None = None,
) -> list[Shot]:
    """One video through the wild camera and one receiver, the control (if any) in the loop.

    ``blank(i)``: the leader's panel shows black in frame ``i`` (nothing to find). A ``decoy`` is
    captured in the same room at the leader's frame's exposure and pasted into the image.
    """
    rng = np.random.default_rng(seed)
    camera = WildCamera(rng)
    receiver = Receiver()
    shots = []
    box = None
    if decoy is not None:
        corners = panel_corners_px(camera.geometry, decoy.pose)
        x0, y0 = (int(v) - 6 for v in np.floor(corners.min(axis=0)))
        x1, y1 = (int(v) + 6 for v in np.ceil(corners.max(axis=0)))
        box = (max(x0, 0), max(y0, 0), x1, y1)
    for i, (cond, pose) in enumerate(zip(conds, poses, strict=True)):
        request = None if control is None else control.request()
        if request is not None:
            cond = exposed(cond, request)
        packet = Packet(float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.15, 0.15)), i % 4096)
        screen = np.zeros((LAYOUT.height_px, LAYOUT.width_px), np.uint8) if blank(i) else TX.render(packet)
        shot = camera.capture(screen, pose, cond)
        image = shot.image
        if decoy is not None and box is not None:
            fixed = replace(
                cond,
                auto_exposure=False,
                exposure_ms=float(shot.meta["exposure_ms"]),
                analog_gain=float(shot.meta["gain"]),
                panel_nits=decoy.panel_nits,
            )
            fake = camera.capture(corrupt(TX.render(packet), rng), decoy.pose, fixed)
            image = image.copy()
            x0, y0, x1, y1 = box
            image[y0:y1, x0:x1] = fake.image[y0:y1, x0:x1]
        result = receiver.receive(image)
        gray = GrayFrame(image).full()
        used = reported_exposure(shot)
        got = result.packet
        decoded = got is not None and got.seq == packet.seq and not blank(i)
        if control is not None:
            control.update(gray, result.points, used, result.packet is not None)
        p98, clipped = screen_stats(gray, shot.points) if shot.screen_in_view else (math.nan, math.nan)
        rx = None if result.points is None else screen_stats(gray, np.asarray(result.points))
        shots.append(
            Shot(
                request=request,
                used=used,
                in_view=shot.screen_in_view,
                found=result.points is not None,
                decoded=decoded,
                p98=p98,
                clipped=clipped,
                rx_stats=rx,
                locked=None if control is None else control.locked,
            )
        )
    return shots


def decodes(shots: list[Shot]) -> int:
    return sum(s.decoded for s in shots)


def p98s(shots: list[Shot]) -> list[int]:
    return [-1 if math.isnan(s.p98) else round(s.p98) for s in shots]


def in_band(shots: list[Shot]) -> bool:
    return all(BAND[0] <= s.p98 <= BAND[1] for s in shots)


def assert_law_in_loop(shots: list[Shot]) -> int:
    """Every manual request after an image with a decoded screen follows the law from that image.

    The law is applied to the image the control saw, inside the points the receiver gave it,
    with the exposure the camera reported; returns how many steps were checked.
    """
    checked = 0
    for prev, nxt in pairwise(shots):
        req = nxt.request
        if req is None or not prev.decoded or prev.rx_stats is None:
            continue
        assert req.manual, f"an image with a decoded screen was followed by {req}"
        ratio = req.value / prev.used
        assert 0.5 - 1e-9 <= ratio <= 2.0 + 1e-9, f"exposure step {ratio:.3f}x is beyond the 2x cap"
        p98, clipped = prev.rx_stats
        if clipped > 0.03:  # clearly clipped: halved
            assert ratio == pytest.approx(0.5, rel=1e-6), (p98, clipped, ratio)
        elif clipped < 0.01 and p98 < 248:  # clearly not clipped: the gamma law, capped
            assert ratio == pytest.approx(law(p98, 0.0), rel=0.04), (p98, clipped, ratio)
        checked += 1
    return checked


def first(shots: list[Shot], pred: Callable[[Shot], bool]) -> int:
    return next(i for i, s in enumerate(shots) if pred(s))


# --------------------------------------------------------------------------- synthetic images

H, W = 480, 640
X0, Y0, X1, Y1 = 200, 150, 440, 330  # marker centres A (X0, Y0) ... D (X1, Y1)
POINTS = np.array([[X0, Y0], [X1, Y0], [X0, Y1], [X1, Y1]], dtype=np.float64)
EMPTY = np.full((H, W), 90, np.uint8)


def synthetic(level: int, background: int = 90, margin: int = 3) -> np.ndarray:
    """A grey image whose screen (the marker rectangle, ``margin`` px wider) is ``level`` flat."""
    img = np.full((H, W), background, np.uint8)
    img[Y0 - margin : Y1 + margin + 1, X0 - margin : X1 + margin + 1] = level
    return img


def with_block(img: np.ndarray, fraction: float, level: int) -> np.ndarray:
    """``img`` with a block covering ``fraction`` of the screen's quad set to ``level`` (centred)."""
    out = img.copy()
    area = quad_mask(img.shape, POINTS).sum()
    w = X1 - X0 - 20
    rows = max(1, round(fraction * area / w))
    yc = (Y0 + Y1) // 2
    out[yc - rows // 2 : yc - rows // 2 + rows, X0 + 10 : X0 + 10 + w] = level
    got = float(np.mean(out[quad_mask(img.shape, POINTS)] == level))
    assert abs(got - fraction) < 0.002, got
    return out


def locked_at(exposure: float, params: ExposureParams | None = None) -> ExposureControl:
    """A control locked on a decoded screen that was at the target (its request: ``exposure``)."""
    ctl = ExposureControl(params)
    ctl.update(synthetic(200), POINTS, exposure, True)
    assert ctl.locked
    req = ctl.request()
    assert req.manual and req.value == pytest.approx(exposure, rel=0.02)
    return ctl


def test_without_a_screen_the_camera_meters_with_the_bracket_1_then_025_then_1_then_25():
    ctl = ExposureControl()
    seen = []
    for _ in range(12):
        req = ctl.request()
        assert req == ctl.request()  # asking twice for the same image gives the same answer
        seen.append(req)
        ctl.update(EMPTY, None, 20.0, False)
    assert not ctl.locked
    assert all(not r.manual for r in seen)
    assert [r.value for r in seen] == list(BRACKET) * 3


@pytest.mark.parametrize("level", [150, 170, 185, 215, 230, 245])
def test_a_decoded_screen_is_exposed_to_grey_200_through_a_22_gamma(level):
    ctl = ExposureControl()
    ctl.update(synthetic(level, background=255), POINTS, 8.0, True)  # a white room: outside the quad
    req = ctl.request()
    assert ctl.locked and req.manual
    assert req.value == pytest.approx(8.0 * (TARGET / level) ** GAMMA, rel=0.02)


def test_the_new_exposure_is_scaled_from_the_one_the_camera_reports_not_the_one_requested():
    ctl = locked_at(10.0)
    ctl.update(synthetic(170), POINTS, 3.0, True)  # the camera could only do 3.0
    assert ctl.request().value == pytest.approx(3.0 * (TARGET / 170) ** GAMMA, rel=0.02)


@pytest.mark.parametrize("level", [5, 40, 90, 120])
def test_a_dark_screen_doubles_the_exposure_and_no_more_per_image(level):
    ctl = ExposureControl()
    exposure = 1.5
    for _ in range(5):  # the screen stays dark (a camera that can't reach it): 2x every image
        ctl.update(synthetic(level), POINTS, exposure, True)
        req = ctl.request()
        assert req.manual
        assert req.value == pytest.approx(2.0 * exposure, rel=1e-9)
        exposure = req.value


def test_the_cap_holds_downwards_too_and_follows_the_parameters():
    low = ExposureControl(ExposureParams(target_level=100.0))
    low.update(synthetic(240), POINTS, 16.0, True)  # (100 / 240) ** 2.2 = 0.146: capped at 0.5
    assert low.request().value == pytest.approx(8.0, rel=1e-9)
    wide = ExposureControl(ExposureParams(max_step=4.0))
    wide.update(synthetic(40), POINTS, 1.0, True)  # (200 / 40) ** 2.2 = 34.5: capped at 4
    assert wide.request().value == pytest.approx(4.0, rel=1e-9)


@pytest.mark.parametrize(("fraction", "clip", "rest"), [(0.05, 255, 60), (0.04, 250, 120), (1.0, 255, 255)])
def test_a_screen_clipped_over_2_percent_halves_the_exposure(fraction, clip, rest):
    ctl = ExposureControl()
    img = synthetic(rest) if fraction == 1.0 else with_block(synthetic(rest), fraction, clip)
    ctl.update(img, POINTS, 12.0, True)  # the unclipped rest alone would ask for more
    req = ctl.request()
    assert req.manual and req.value == pytest.approx(6.0, rel=1e-9)


def test_under_2_percent_clipped_is_not_halved_and_the_98th_percentile_is_unmoved():
    ctl = ExposureControl()
    ctl.update(with_block(synthetic(150), 0.015, 255), POINTS, 12.0, True)
    assert ctl.request().value == pytest.approx(12.0 * (TARGET / 150) ** GAMMA, rel=0.02)


@pytest.mark.parametrize(("fraction", "p98"), [(0.01, 150), (0.035, 240)])
def test_the_bright_end_is_the_98th_percentile(fraction, p98):
    ctl = ExposureControl()
    ctl.update(with_block(synthetic(150), fraction, 240), POINTS, 12.0, True)
    assert ctl.request().value == pytest.approx(12.0 * (TARGET / p98) ** GAMMA, rel=0.02)


def test_the_screen_is_the_quadrilateral_a_b_d_c_of_the_points():
    """Left and right strips (10 % of the quad) at 240, the rest at 100, a clipped room around it.

    Over the quad A, B, D, C the 98th percentile is 240 (a 0.67x step). Taken in the order A, B,
    C, D (a bow tie) the strips are under 1 % of the polygon and the step would be the 2x cap;
    over the whole image the room clips and the step would be 0.5x.
    """
    img = synthetic(100, background=255)
    strip = round(0.05 * (X1 - X0))
    img[Y0 - 3 : Y1 + 4, X0 - 3 : X0 + strip] = 240
    img[Y0 - 3 : Y1 + 4, X1 - strip + 1 : X1 + 4] = 240
    ctl = ExposureControl()
    ctl.update(img, POINTS, 12.0, True)
    assert ctl.request().value == pytest.approx(12.0 * (TARGET / 240) ** GAMMA, rel=0.02)
    # a trapezoid (the screen seen from below): still its own quadrilateral
    trapezoid = np.array([[X0 + 30, Y0], [X1 - 30, Y0], [X0, Y1], [X1, Y1]], dtype=np.float64)
    outline = np.rint(trapezoid[[0, 1, 3, 2]]).astype(np.int32).reshape(-1, 1, 2)
    img2 = np.full((H, W), 255, np.uint8)
    cv2.fillPoly(img2, [outline], 170)
    cv2.polylines(img2, [outline], True, 170, thickness=7)
    ctl2 = ExposureControl()
    ctl2.update(img2, trapezoid, 12.0, True)
    assert ctl2.request().value == pytest.approx(12.0 * (TARGET / 170) ** GAMMA, rel=0.02)


def test_the_lock_holds_through_the_hold_then_the_bracket_runs():
    ctl = locked_at(10.0)
    for k in range(1, HOLD):
        ctl.update(EMPTY, None, 10.0, False)
        req = ctl.request()
        assert ctl.locked, f"released after {k} images"
        assert req.manual and req.value == pytest.approx(10.0, rel=0.02)
    ctl.update(EMPTY, None, 10.0, False)
    ctl.update(EMPTY, None, 10.0, False)  # one image of slack: the exact edge is tested below
    assert not ctl.locked, f"still locked after {HOLD + 1} images without a packet"
    values = []
    for _ in range(8):
        req = ctl.request()
        assert not req.manual
        values.append(req.value)
        ctl.update(EMPTY, None, 40.0, False)
    rotations = [list(BRACKET[k:] + BRACKET[:k]) for k in range(4)]
    assert values[:4] in rotations and values[4:] == values[:4], values


@pytest.mark.parametrize("hold", [1, 3, HOLD])
def test_the_lock_is_released_after_exactly_hold_frames_images_without_a_packet(hold):
    ctl = locked_at(10.0, ExposureParams(hold_frames=hold))
    for _ in range(hold - 1):
        ctl.update(EMPTY, None, 10.0, False)
    assert ctl.locked and ctl.request().manual
    ctl.update(EMPTY, None, 10.0, False)
    assert not ctl.locked
    assert not ctl.request().manual


def test_a_decoded_packet_restarts_the_hold():
    ctl = locked_at(10.0)
    for _ in range(3):
        for _ in range(HOLD - 1):
            ctl.update(EMPTY, None, 10.0, False)
        assert ctl.locked
        ctl.update(synthetic(200), POINTS, 10.0, True)
    for _ in range(HOLD - 1):
        ctl.update(EMPTY, None, 10.0, False)
    assert ctl.locked and ctl.request().manual


def test_a_screen_that_does_not_decode_cannot_steer_a_lock_until_the_hold_runs_out():
    ctl = locked_at(10.0)
    decoys = [synthetic(60), synthetic(255), with_block(synthetic(100), 0.1, 255)]
    for k in range(HOLD - 1):  # a look-alike, dark or clipped: would ask 2x or 0.5x
        ctl.update(decoys[k % 3], POINTS, 10.0, False)
        req = ctl.request()
        assert req.manual and req.value == pytest.approx(10.0, rel=0.02), (k, req)
    for _ in range(3):
        ctl.update(synthetic(60), POINTS, 10.0, False)
    req = ctl.request()  # nothing decoded for over hold_frames images: now it is metered on
    assert req.manual and req.value == pytest.approx(20.0, rel=1e-6), req


def test_interleaved_look_alike_images_never_move_a_leader_that_decodes():
    ctl = locked_at(10.0)
    for k in range(40):
        if k % 5 == 4:
            ctl.update(synthetic(200), POINTS, 10.0, True)
        else:
            ctl.update(synthetic(30 if k % 2 else 255), POINTS, 10.0, False)
        req = ctl.request()
        assert ctl.locked and req.manual and req.value == pytest.approx(10.0, rel=0.02), (k, req)


def test_with_nothing_decoded_for_the_hold_a_found_screen_is_metered_on():
    ctl = ExposureControl()
    for _ in range(HOLD):
        ctl.update(EMPTY, None, 30.0, False)
    ctl.update(synthetic(255), POINTS, 30.0, False)  # a clipped leader that cannot decode
    req = ctl.request()
    assert req.manual and req.value == pytest.approx(15.0, rel=1e-6)


def test_custom_hold_and_bracket_are_followed():
    ctl = locked_at(10.0, ExposureParams(hold_frames=3, bracket=(1.0, 0.5)))
    ctl.update(EMPTY, None, 10.0, False)
    ctl.update(EMPTY, None, 10.0, False)
    assert ctl.locked
    for _ in range(2):  # the third image, and one of slack (see the exact test above)
        ctl.update(EMPTY, None, 10.0, False)
    assert not ctl.locked
    values = []
    for _ in range(6):
        values.append(ctl.request().value)
        ctl.update(EMPTY, None, 10.0, False)
    assert values[:2] in ([1.0, 0.5], [0.5, 1.0]) and values[2:] == values[:2] * 2, values


def test_reset_forgets_the_lock():
    ctl = locked_at(10.0)
    ctl.reset()
    assert not ctl.locked
    assert ctl.request() == ExposureRequest(manual=False, value=BRACKET[0])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"target_level": 0.0},
        {"target_level": 300.0},
        {"target_level": math.nan},
        {"percentile": 0.0},
        {"percentile": 101.0},
        {"clip_fraction": -0.1},
        {"clip_fraction": 1.5},
        {"clip_step": 0.0},
        {"clip_step": 1.5},
        {"max_step": 0.5},
        {"max_step": math.inf},
        {"gamma": 0.0},
        {"gamma": -2.2},
        {"hold_frames": -1},
        {"hold_frames": 2.5},
        {"bracket": ()},
        {"bracket": (1.0, -1.0)},
        {"bracket": (1.0, math.nan)},
        {"min_pixels": 0},
    ],
)
def test_bad_parameters_are_refused_in_one_line(kwargs):
    with pytest.raises(InputError) as err:
        ExposureControl(ExposureParams(**kwargs))
    assert "\n" not in str(err.value) and str(err.value)


def test_params_of_another_type_are_refused():
    with pytest.raises(InputError) as err:
        ExposureControl({"hold_frames": 10})  # type: ignore[arg-type]
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("gray", "points", "exposure"),
    [
        (EMPTY.astype(np.float32), POINTS, 10.0),
        (np.dstack([EMPTY] * 3), POINTS, 10.0),
        (EMPTY[0], POINTS, 10.0),
        ("image", None, 10.0),
        (EMPTY, POINTS[:3], 10.0),
        (EMPTY, np.zeros((4, 3)), 10.0),
        (EMPTY, np.full((4, 2), math.nan), 10.0),
        (EMPTY, POINTS, 0.0),
        (EMPTY, POINTS, -5.0),
        (EMPTY, POINTS, math.nan),
        (EMPTY, POINTS, math.inf),
        (EMPTY, None, 0.0),
    ],
)
def test_bad_inputs_are_refused_in_one_line_and_leave_the_state_alone(gray, points, exposure):
    ctl = locked_at(10.0)
    with pytest.raises(InputError) as err:
        ctl.update(gray, points, exposure, True)
    assert "\n" not in str(err.value) and str(err.value)
    assert ctl.locked and ctl.request().value == pytest.approx(10.0, rel=0.02)


@pytest.mark.parametrize("points", [None, POINTS])
def test_an_empty_image_is_refused(points):
    with pytest.raises(InputError):
        ExposureControl().update(np.zeros((0, 0), np.uint8), points, 10.0, True)


@pytest.mark.parametrize("decoded", ["yes", None, 1])
def test_decoded_must_be_a_bool(decoded):
    with pytest.raises(InputError):
        ExposureControl().update(synthetic(200), POINTS, 10.0, decoded)


@pytest.mark.parametrize(("manual", "value"), [(True, -1.0), (True, 0.0), (False, math.nan)])
def test_a_request_for_no_exposure_is_refused(manual, value):
    with pytest.raises(InputError):
        ExposureRequest(manual=manual, value=value)


# --------------------------------------------------------------------------- closed loops


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_backlit_window_darkens_the_screen_for_the_camera_and_the_control_brings_it_to_200(seed):
    """A window filling the view and one right behind the leader at 2 m; JPEG and some shake."""
    cond = WildConditions(
        background_kind="window",
        window_cover=0.99,
        window_nits=20000.0,
        behind_panel=True,
        room_lux=300.0,
        panel_nits=150.0,
        jpeg_quality=60,
        motion_px=3.0,
        tear_at=None,
        scene_seed=3,
    )
    n = 30
    pose = WildPose(2.0, 0.0, 0.0)
    cam = run_clip([cond] * n, [pose] * n, seed, None)
    ctl = run_clip([cond] * n, [pose] * n, seed, ExposureControl())
    assert np.median([s.p98 for s in cam]) < 60, p98s(cam)  # the camera's own metering: dark
    # the bracket's 2.5 is far from the ~60x the screen needs: the lock comes when the camera's
    # metering happens to read the screen once
    lock = first(ctl, lambda s: bool(s.locked))
    assert lock <= 19, p98s(ctl)
    # from 0.2 ms x gain to ~38 is 2 ** 7.6: eight doubling steps, then in the band to the end
    assert in_band(ctl[lock + 10 :]), (lock, p98s(ctl))
    assert decodes(ctl) >= decodes(cam) + 5, (decodes(cam), decodes(ctl))
    assert decodes(ctl[lock:]) >= len(ctl) - lock - 1, (lock, [s.decoded for s in ctl])
    assert assert_law_in_loop(ctl) >= n - lock - 2


def test_a_very_dark_room_with_a_bright_blurred_panel_is_unclipped_by_halving():
    """4 lux, a 480 cd/m^2 panel, 2.5 px defocus: the camera's metering floods the black cells."""
    cond = WildConditions(
        background_kind="wall",
        room_lux=4.0,
        panel_nits=480.0,
        defocus_px=2.5,
        tear_at=None,
        scene_seed=5,
    )
    n = 20
    pose = WildPose(1.0, 0.02, 0.0, height=-0.02)
    cam = run_clip([cond] * n, [pose] * n, 2, None)
    ctl = run_clip([cond] * n, [pose] * n, 2, ExposureControl())
    assert all(s.clipped > 0.2 for s in cam), [round(s.clipped, 2) for s in cam]
    assert decodes(cam) <= 2, decodes(cam)
    assert in_band(ctl[6:]), p98s(ctl)
    assert decodes(ctl) >= n - 4 and decodes(ctl[6:]) == n - 6, [s.decoded for s in ctl]
    halvings = [
        (a.used, b.request.value)
        for a, b in pairwise(ctl)
        if a.decoded and a.clipped > 0.05 and b.request is not None
    ]
    for used, value in halvings:
        assert value == pytest.approx(0.5 * used, rel=1e-6)
    assert assert_law_in_loop(ctl) >= 12


def test_a_tn_panel_seen_off_axis_and_from_below_before_a_dark_photo():
    rng = np.random.default_rng(1)
    base = random_pose(rng, 1.0, 35.0, 0.0)
    pose = WildPose(base.x, base.y, base.gamma, height=0.15)
    cond = WildConditions(
        background_kind="photo",
        room_lux=400.0,
        panel_type="TN",
        contrast_ratio=450.0,
        panel_nits=220.0,
        tear_at=None,
        scene_seed=7,
    )
    n = 20
    cam = run_clip([cond] * n, [pose] * n, 3, None)
    ctl = run_clip([cond] * n, [pose] * n, 3, ExposureControl())
    assert decodes(cam) <= 4, decodes(cam)
    lock = first(ctl, lambda s: bool(s.locked))
    assert lock <= 10, p98s(ctl)
    assert in_band(ctl[lock + 3 :]), (lock, p98s(ctl))
    assert decodes(ctl) >= decodes(cam) + 8, (decodes(cam), decodes(ctl))
    assert decodes(ctl[lock + 3 :]) >= n - lock - 4
    assert_law_in_loop(ctl)


@pytest.mark.parametrize(
    ("kind", "lux", "distance", "seed"),
    [("wall", 450.0, 1.0, 4), ("shelf", 500.0, 1.5, 7), ("photo", 500.0, 1.6, 5)],
)
def test_in_a_lit_office_the_control_loses_at_most_one_frame_in_20_against_the_camera(
    kind, lux, distance, seed
):
    """Random blur, shake, JPEG and metering weight per frame (no tears), the same for both runs.

    The camera's metering reads the first two well (40/40, 36/40 measured); before the photo its
    metering clips the screen (16/40) and the control reads more (30/40).
    """
    office = WildConditions(background_kind=kind, room_lux=lux, tear_at=None, scene_seed=11 + seed)
    frames = np.random.default_rng(100 + seed)  # the same blur, shake and JPEG for both runs
    n = 40
    conds = [replace(WildConditions.randomised(frames, base=office), tear_at=None) for _ in range(n)]
    poses = [WildPose(distance, 0.04, 0.0, height=0.02)] * n
    cam = run_clip(conds, poses, seed, None)
    ctl = run_clip(conds, poses, seed, ExposureControl())
    assert decodes(ctl) >= decodes(cam) - n // 20, (decodes(cam), decodes(ctl))
    assert sum(BAND[0] <= s.p98 <= BAND[1] for s in ctl[3:]) >= 0.9 * (n - 3), p98s(ctl)
    assert_law_in_loop(ctl)


def test_an_abrupt_change_of_room_and_panel_is_followed_within_a_few_frames():
    """A bright office, then a dimmed panel before a window, then a bright panel in a dark room."""
    pose = WildPose(1.2, -0.05, 0.0, height=0.03)
    scenes = [
        WildConditions(
            background_kind="shelf", room_lux=350.0, panel_nits=450.0, tear_at=None, scene_seed=21
        ),
        WildConditions(
            background_kind="window",
            window_cover=0.6,
            behind_panel=True,
            window_nits=6000.0,
            room_lux=800.0,
            panel_nits=60.0,
            tear_at=None,
            scene_seed=22,
        ),
        WildConditions(
            background_kind="clutter", room_lux=8.0, panel_nits=450.0, tear_at=None, scene_seed=23
        ),
    ]
    length = 15
    conds = [s for s in scenes for _ in range(length)]
    ctl = run_clip(conds, [pose] * len(conds), 6, ExposureControl())
    assert in_band(ctl[6:length]), p98s(ctl)
    for k in (1, 2):
        start = k * length
        clip = ctl[start : start + length]
        assert not in_band(clip[:1]), p98s(clip)  # the change really moves the locked screen
        assert in_band(clip[4:]), (k, p98s(clip))
        assert decodes(clip[4:]) == length - 4, (k, [s.decoded for s in clip])
        assert all(s.locked for s in clip), (k, [s.locked for s in clip])
    assert assert_law_in_loop(ctl) >= 35


def test_a_leader_out_of_view_beyond_the_hold_hands_back_to_auto_exposure_and_relocks():
    """The dark room with a bright blurred panel: the camera alone never reads it."""
    cond = WildConditions(
        background_kind="wall", room_lux=5.0, panel_nits=450.0, defocus_px=2.5, tear_at=None, scene_seed=31
    )
    here, away = WildPose(1.0, 0.0, 0.0), WildPose(1.0, 3.0, 0.0)
    plan = [here] * 12 + [away] * 20 + [here] * 18
    ctl = run_clip([cond] * len(plan), plan, 7, ExposureControl())
    out = ctl[12:32]
    assert not any(s.in_view or s.found for s in out)
    assert in_band(ctl[6:12]), p98s(ctl)
    locks = [s.locked for s in out]
    assert all(locks[: HOLD - 1]) and not any(locks[HOLD + 1 :]), locks  # one image of slack
    auto = [s.request for s in out[HOLD + 2 :] if s.request is not None]
    assert all(not r.manual for r in auto), auto
    values = [r.value for r in auto]
    assert values[:4] in [list(BRACKET[k:] + BRACKET[:k]) for k in range(4)] and values[4:8] == values[:4]
    # the camera's own metering (factor 1.0) really runs: the same exposure as without a control
    ref = run_clip([cond] * 2, [away] * 2, 8, None)[0].used
    for s in out[HOLD + 2 :]:
        assert s.request is not None
        if s.request.value == 1.0:
            assert s.used == pytest.approx(ref, rel=1e-9)
    back = ctl[32:]
    relock = first(back, lambda s: bool(s.locked))
    assert relock <= 5, [s.locked for s in back]
    assert in_band(back[relock + 4 :]), p98s(back)
    assert decodes(back[relock + 4 :]) == len(back) - relock - 4
    assert_law_in_loop(ctl)


def test_a_bright_look_alike_that_never_decodes_does_not_steer_the_leaders_exposure():
    """A 500 cd/m^2 look-alike beside a 150 cd/m^2 leader; the leader blanks for 8 frames (under
    the hold: the look-alike is what the receiver reports, and must be ignored), later for 16
    (over it: the control may meter on the look-alike, and must go back to the leader)."""
    cond = WildConditions(
        background_kind="shelf", room_lux=200.0, panel_nits=150.0, tear_at=None, scene_seed=9
    )
    leader = WildPose(1.5, 0.40, 0.0, height=0.05)
    decoy = Decoy(WildPose(1.5, -0.40, 0.0, height=-0.05), 500.0)
    short, long_ = range(10, 18), range(28, 44)
    n = 56

    def blank(i: int) -> bool:
        return i in short or i in long_

    ctl = run_clip([cond] * n, [leader] * n, 9, ExposureControl(), blank, decoy)
    reported = [s.found for s in ctl]
    assert sum(reported[i] for i in short) >= 6, reported  # the look-alike is found, not decoded
    assert not any(ctl[i].decoded for i in short)
    for i in short:  # and what the receiver reports is the bright look-alike, not the black leader
        stats = ctl[i].rx_stats
        assert stats is None or stats[0] > 240, (i, stats)
    assert in_band(ctl[4:10]), p98s(ctl)
    held = ctl[short.start].request  # metered on the leader's last decoded image
    assert held is not None and held.manual
    for i in range(short.start, short.stop + 1):  # the requests for the blank images and after
        assert ctl[i].request == held, (i, ctl[i].request, held)
    assert in_band(ctl[18:28]), p98s(ctl)
    assert decodes(ctl[18:28]) >= 9
    # past the hold the look-alike is metered on: clipped, it halves the exposure, then lands
    # near grey 200 itself (inside the receiver's points)
    late = ctl[long_.start + HOLD + 4]
    assert late.request is not None and late.request.value < 0.6 * held.value, late.request
    assert late.rx_stats is not None and BAND[0] <= late.rx_stats[0] <= BAND[1], late.rx_stats
    back = ctl[44:]
    assert in_band(back[4:]), p98s(back)
    assert decodes(back[4:]) == len(back) - 4, [s.decoded for s in back]
