"""Screens of low contrast: a dim or backlit panel, a TN panel off-axis, beside a bright scene.

The auto-exposure of a camera that sees a window or a lit wall sets the leader's panel a few
tens of grey levels deep; the receiver's standard binarisation (a fixed offset above the local
mean) blanks its markers' rings, and a bright background beside the panel lifts the local
mean over the panel's white. The low-contrast passes
(:func:`oisac.link.binary.binarise_low_contrast`) find them; the packet's check still
decides what is accepted.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from oisac.errors import InputError
from oisac.link.binary import binarise_low_contrast
from oisac.link.codec import encode_default
from oisac.link.low_turns import LowContrastTurns
from oisac.link.markers import find_candidates
from oisac.link.packet import Packet, VelocityLimits
from oisac.link.params import DEFAULT_PARAMS, DetectorParams
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

TX = FrameRenderer()
PACKET = Packet(0.25, -0.08, 321)
MAX_POINT_ERROR_PX = 0.5


def _blinds(level: int = 210, period: int = 24) -> np.ndarray:
    """A bright, striped scene (window blinds) around the panel: (480, 640, 3) BGR."""
    bg = np.full((480, 640, 3), 60, np.uint8)
    bg[(np.arange(480) // (period // 2)) % 2 == 0] = level
    return bg


def _shot(distance: float, angle_deg: float, black: float, white: float, blur: float, seed: int):
    cam = CameraModel(np.random.default_rng(seed))
    pose = RelativePose.from_screen_distance(distance, math.radians(angle_deg))
    effects = CameraEffects(
        defocus_sigma_px=blur,
        noise_sigma=1.5,
        jpeg_quality=90,
        black_level=black,
        white_level=white,
        bezel_m=0.004,
    )
    return cam.capture(TX.render(PACKET), pose, effects, background=_blinds())


def _bits(packet: Packet) -> np.ndarray:
    return encode_default(packet, VelocityLimits(), layout_mask=TX.layout.check_mask)


# (distance m, view angle deg, black level, white level, defocus px): every one of these was
# lost by the receiver before the low-contrast passes (no markers), with every seed below
LOW_CONTRAST = [(0.8, 30.0, 20.0, 50.0, 1.5), (1.2, 0.0, 15.0, 45.0, 1.0), (1.0, 40.0, 30.0, 70.0, 1.0)]


@pytest.mark.parametrize("case", LOW_CONTRAST)
@pytest.mark.parametrize("seed", [0, 2])
def test_a_dim_screen_before_a_bright_scene_gives_its_exact_packet(case, seed):
    shot = _shot(*case, seed)
    r = Receiver().receive(shot.image)
    assert r.status == "ok" and r.packet is not None, r.reason
    assert np.array_equal(_bits(r.packet), _bits(PACKET))
    assert r.points is not None
    assert np.abs(r.points - shot.points).max() < MAX_POINT_ERROR_PX


def _found(gray: np.ndarray, points: np.ndarray, fractions: tuple[int, ...], low: bool) -> int:
    """How many of the true marker centres some pass finds a candidate within 2 px of."""
    found = np.zeros(len(points), dtype=bool)
    for f in fractions:
        block = max(DEFAULT_PARAMS.min_block_far, gray.shape[1] // f | 1)
        cands = find_candidates(gray, block, low_contrast=low, modules=TX.layout.marker_modules)
        for c in cands:
            found |= np.hypot(*(points - c.centre).T) < 2.0
    return int(found.sum())


def test_the_standard_passes_miss_the_dim_markers_and_the_low_contrast_ones_find_them():
    shot = _shot(0.8, 30.0, 20.0, 50.0, 1.5, 0)
    gray = np.asarray(cv2.cvtColor(shot.image, cv2.COLOR_BGR2GRAY))
    p = DEFAULT_PARAMS
    assert _found(gray, shot.points, (p.block_fraction_near, p.block_fraction_far), False) < 4
    assert _found(gray, shot.points, p.low_contrast_fractions, True) == 4


def test_a_dim_screen_is_tracked_on_with_the_exact_packets():
    rx = Receiver()
    cam = CameraModel(np.random.default_rng(4))
    effects = CameraEffects(defocus_sigma_px=1.2, noise_sigma=1.5, black_level=20.0, white_level=50.0)
    for n in range(6):
        packet = Packet(0.1 + 0.02 * n, 0.05, 100 + n)
        pose = RelativePose.from_screen_distance(0.9 + 0.002 * n, math.radians(25))
        shot = cam.capture(TX.render(packet), pose, effects, background=_blinds())
        r = rx.receive(shot.image)
        assert r.packet is not None, (n, r.reason)
        assert np.array_equal(_bits(r.packet), _bits(packet))
        assert r.points is not None and np.abs(r.points - shot.points).max() < MAX_POINT_ERROR_PX


def test_low_contrast_parameters_are_checked():
    with pytest.raises(InputError):
        DetectorParams(low_contrast_fractions=(20, 0))
    with pytest.raises(InputError):
        DetectorParams(low_contrast_fractions=(True,))  # type: ignore[arg-type]


def test_a_dim_screen_whose_packet_fails_is_not_reported():
    # the low-contrast passes' checks are weaker: their screens count only if they decode
    screen = TX.render(PACKET)
    x0, y0, x1, y1 = (round(v) for v in TX.layout.data_rect_px)
    cells = np.random.default_rng(8).integers(0, 2, size=(16, 12)).astype(np.uint8) * 255
    screen[y0:y1, x0:x1] = cv2.resize(cells, (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)
    cam = CameraModel(np.random.default_rng(0))
    pose = RelativePose.from_screen_distance(0.8, math.radians(30))
    effects = CameraEffects(
        defocus_sigma_px=1.5, noise_sigma=1.5, black_level=20.0, white_level=50.0, bezel_m=0.004
    )
    shot = cam.capture(screen, pose, effects, background=_blinds())
    rx = Receiver()
    tried = 0
    for _ in range(2 * len(DEFAULT_PARAMS.low_contrast_fractions)):  # every pass's turn twice
        r = rx.receive(shot.image)
        assert r.packet is None and r.points is None and r.status == "no_markers"
        tried += r.counters.get("decoded", 0)
    assert tried >= 2  # it was found, and its packet tried


def test_the_low_contrast_passes_take_turns_and_all_run_while_the_link_is_in_low_contrast():
    turns = LowContrastTurns(DetectorParams(low_contrast_fractions=(80, 40, 20), low_contrast_hold=3))
    assert [turns.due(k) for k in (1, 2, 3, 4)] == [(80,), (40,), (20,), (80,)]
    turns.decoded(5)
    assert [turns.due(k) for k in (6, 7, 8)] == [(80, 40, 20)] * 3
    assert turns.due(9) == (20,)  # the turns go on as if never held: image 9 is the third's
    two = LowContrastTurns(DetectorParams(low_contrast_fractions=(80, 40, 20), low_contrast_per_image=2))
    assert [two.due(k) for k in (1, 2)] == [(80, 40), (20, 80)]
    with pytest.raises(InputError):
        DetectorParams(low_contrast_per_image=0)
    with pytest.raises(InputError):
        DetectorParams(low_contrast_majority=4)


def test_an_image_with_no_screen_costs_one_low_contrast_pass():
    # nothing decodes, so every image is a cold search: two standard passes and one low one
    rx = Receiver()
    for _ in range(4):
        r = rx.receive(_blinds())
        assert r.packet is None and r.counters["low_passes"] == 1


def test_a_dim_screen_that_needs_the_large_window_is_found_on_its_turn():
    # near and blurred: only the large window's low-contrast pass finds it, on the second image
    # (without completing a screen from one edge: with it, the first image decodes already)
    shot = _shot(0.4, 30.0, 15.0, 45.0, 3.0, 0)
    completed = Receiver().receive(shot.image)
    assert completed.packet is not None and np.array_equal(_bits(completed.packet), _bits(PACKET))
    assert completed.counters["completed_edges"] >= 1
    assert completed.points is not None and np.abs(completed.points - shot.points).max() < MAX_POINT_ERROR_PX
    rx = Receiver(params=DetectorParams(max_completions=0))
    first = rx.receive(shot.image)
    assert first.packet is None and first.counters["low_passes"] == 1
    second = rx.receive(shot.image)
    assert second.packet is not None and np.array_equal(_bits(second.packet), _bits(PACKET))
    assert second.points is not None and np.abs(second.points - shot.points).max() < MAX_POINT_ERROR_PX
    # the link is in low contrast now: a cold search runs every low-contrast pass
    rx.reset()
    assert rx.receive(_blinds()).counters["low_passes"] == len(DEFAULT_PARAMS.low_contrast_fractions)


def _corner_pixels(binary: np.ndarray) -> int:
    flips_right = binary[:-1, 1:] != binary[:-1, :-1]
    flips_down = binary[1:, :-1] != binary[:-1, :-1]
    return int((flips_right & flips_down).sum())


def test_coarse_noise_raises_the_low_contrast_margin_until_its_corners_fit_the_budget():
    # a flat grey wall seen through blurred sensor noise: at a margin of one grey level, its
    # binary image is a field of blobs, thousands of contours to trace
    rng = np.random.default_rng(3)
    noise = cv2.GaussianBlur(rng.normal(0.0, 4.0, (480, 640)), (0, 0), 1.2)
    wall = np.clip(120.0 + noise, 0, 255).astype(np.uint8)
    p = DEFAULT_PARAMS
    unraised = binarise_low_contrast(wall, 9, DetectorParams(low_contrast_raises=0))
    assert _corner_pixels(unraised) > p.low_contrast_max_corners
    raised = binarise_low_contrast(wall, 9, p)
    assert _corner_pixels(raised) <= p.low_contrast_max_corners
    # a dim screen's frame is under the budget: its binary image is the unraised one
    gray = np.asarray(cv2.cvtColor(_shot(0.8, 30.0, 20.0, 50.0, 1.5, 0).image, cv2.COLOR_BGR2GRAY))
    assert np.array_equal(
        binarise_low_contrast(gray, 9, p), binarise_low_contrast(gray, 9, replace(p, low_contrast_raises=0))
    )
    with pytest.raises(InputError):
        DetectorParams(low_contrast_raises=-1)
    with pytest.raises(InputError):
        DetectorParams(low_contrast_floor_step=0.0)


@pytest.mark.parametrize("distance", [0.5, 0.6])  # (dim screens from 0.8 m on: the far pass's)
def test_the_near_pass_clears_noise_with_a_wider_majority_and_keeps_every_dim_marker(distance):
    p = DEFAULT_PARAMS
    near = max(p.min_block_near, (640 // p.block_fraction_near) | 1)
    assert near >= p.low_contrast_near_block and p.low_contrast_majority_near > p.low_contrast_majority
    # a dim screen near enough for the near window: all four markers, as with the 3 x 3 filter
    shot = _shot(distance, 20.0, 20.0, 50.0, 1.2, 1)
    gray = np.asarray(cv2.cvtColor(shot.image, cv2.COLOR_BGR2GRAY))
    narrow = replace(p, low_contrast_majority_near=p.low_contrast_majority)
    for q in (p, narrow):
        cands = find_candidates(gray, near, params=q, low_contrast=True, modules=TX.layout.marker_modules)
        found = np.zeros(4, dtype=bool)
        for c in cands:
            found |= np.hypot(*(shot.points - c.centre).T) < 2.0
        assert found.all()
    # a grey wall seen through blurred noise: the wider filter leaves far fewer blobs to trace
    rng = np.random.default_rng(5)
    wall = np.clip(120.0 + cv2.GaussianBlur(rng.normal(0.0, 3.0, (480, 640)), (0, 0), 1.0), 0, 255)
    wall = wall.astype(np.uint8)
    traced = [
        len(cv2.findContours(binarise_low_contrast(wall, near, q), cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE)[0])
        for q in (p, narrow)
    ]
    assert traced[0] < traced[1] / 2, traced
    # the far pass keeps the 3 x 3 filter: its modules can be 2 pixels
    far = max(p.min_block_far, (640 // p.block_fraction_far) | 1)
    assert np.array_equal(binarise_low_contrast(wall, far, p), binarise_low_contrast(wall, far, narrow))
    with pytest.raises(InputError):
        DetectorParams(low_contrast_majority_near=4)
    with pytest.raises(InputError):
        DetectorParams(low_contrast_near_block=0)
