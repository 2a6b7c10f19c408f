"""Marker candidates: vectorised contour bookkeeping and the speckle clearing before tracing."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from oisac.link.binary import clear_speckle
from oisac.link.markers import _contour_areas, _largest_children, find_candidates
from oisac.link.packet import Mode, Packet
from oisac.link.receiver import Receiver
from oisac.link.refine import ring_sides
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

CLEAN = CameraEffects(defocus_sigma_px=0.4, noise_sigma=0.0, jpeg_quality=None)


def _busy_binary(rng: np.random.Generator) -> np.ndarray:
    img = np.zeros((240, 320), np.uint8)
    img[10:60, 10:60] = 255
    img[20:50, 20:50] = 0
    img[30:40, 30:40] = 255
    img[100:220, 80:300] = (rng.random((120, 220)) < 0.4) * 255
    return img


def test_contour_areas_match_opencv():
    binary = _busy_binary(np.random.default_rng(0))
    contours, _ = cv2.findContours(binary, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE)
    assert len(contours) > 100
    expected = np.array([cv2.contourArea(c) for c in contours])
    np.testing.assert_allclose(_contour_areas(contours), expected, atol=1e-9)


def test_largest_children_match_a_direct_search():
    binary = _busy_binary(np.random.default_rng(1))
    contours, hierarchy = cv2.findContours(binary, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE)
    parent = hierarchy[0][:, 3]
    areas = _contour_areas(contours)
    got = _largest_children(parent, areas)
    for i in range(len(contours)):
        kids = np.flatnonzero(parent == i)
        if kids.size == 0:
            assert got[i] == -1
        else:
            assert areas[got[i]] == areas[kids].max()


def test_speckle_is_cleared_and_bars_are_kept():
    binary = _busy_binary(np.random.default_rng(2))
    before = binary.copy()
    clear_speckle(binary)
    inside = binary[105:215, 85:295]
    assert np.count_nonzero(inside) < 0.02 * inside.size  # the noise burst's inside is blank
    np.testing.assert_array_equal(binary[:65, :65], before[:65, :65])  # the nested squares stay
    n_before = len(cv2.findContours(before, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE)[0])
    n_after = len(cv2.findContours(binary, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE)[0])
    assert n_after < n_before / 3  # only the burst's ragged rim is left to trace


@pytest.mark.parametrize("mode", [Mode.DEFAULT, Mode.PAPER])
@pytest.mark.parametrize("distance", [0.6, 1.5, 2.4])
def test_clearing_keeps_every_marker_of_a_screen(mode, distance, monkeypatch):
    rng = np.random.default_rng(int(10 * distance))
    tx = FrameRenderer(mode=mode)
    shot = CameraModel(rng, layout=tx.layout).capture(
        tx.render(Packet(0.3, 0.1, 5 if mode is Mode.DEFAULT else None)),
        RelativePose.from_screen_distance(distance, math.radians(30)),
        CLEAN,
    )
    gray = cv2.cvtColor(shot.image, cv2.COLOR_BGR2GRAY)
    block = max(7, (gray.shape[1] // 80) | 1)
    with_clearing = find_candidates(gray, block)
    monkeypatch.setattr("oisac.link.binary.clear_speckle", lambda binary, *args: None)
    without = find_candidates(gray, block)
    assert len(with_clearing) == len(without) >= 4
    for a, b in zip(with_clearing, without, strict=True):
        np.testing.assert_allclose(a.centre, b.centre)


def test_screen_beside_noise_bursts_is_decoded():
    rng = np.random.default_rng(3)
    tx = FrameRenderer()
    sent = Packet(-0.25, 0.05, 77)
    shot = CameraModel(rng, layout=tx.layout).capture(
        tx.render(sent), RelativePose.from_screen_distance(1.5, 0.0), CLEAN
    )
    img = shot.image.copy()
    lo, hi = shot.points.min(axis=0).astype(int), shot.points.max(axis=0).astype(int)
    # noise right against the screen's left and right edges, and a block elsewhere
    img[lo[1] : hi[1], max(lo[0] - 90, 0) : lo[0] - 25] = rng.integers(0, 256, (hi[1] - lo[1], 65, 3))
    img[lo[1] : hi[1], hi[0] + 25 : hi[0] + 90] = rng.integers(0, 256, (hi[1] - lo[1], 65, 3))
    img[380:470, 20:200] = rng.integers(0, 256, (90, 180, 3))
    r = Receiver().receive(img)
    assert r.packet is not None and r.packet.seq == 77
    assert abs(r.packet.v - sent.v) < 0.6 / 1023 + 1e-9
    assert r.points is not None and np.abs(r.points - shot.points).max() < 0.5


def test_sample_reads_long_point_lists_beyond_remaps_map_limit():
    from oisac.link.refine import sample

    gray = np.tile(np.arange(200, dtype=np.uint8), (100, 1))  # grey level = column
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(0, 199, 40_000), rng.uniform(0, 99, 40_000)])
    pts[-1] = (-50.0, 10.0)  # outside reads 0
    got = sample(gray, pts)
    assert got.shape == (40_000,)
    assert np.abs(got[:-1] - pts[:-1, 0]).max() <= 0.51
    assert got[-1] == 0
    assert sample(gray, np.zeros((0, 2))).shape == (0,)


def test_ring_sides_are_the_norms_of_the_sides_to_the_bit():
    rings = np.random.default_rng(4).normal(300.0, 80.0, (6, 4, 2))
    expected = np.linalg.norm(rings - np.roll(rings, 1, axis=1), axis=2)
    assert np.array_equal(ring_sides(rings), expected)
    square = np.array([[[0.0, 0.0], [3.0, 0.0], [3.0, 4.0], [0.0, 4.0]]])
    assert ring_sides(square).tolist() == [[4.0, 3.0, 4.0, 3.0]]  # side k runs from corner k-1
