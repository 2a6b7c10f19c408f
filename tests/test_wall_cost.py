"""A wall of look-alikes costs less: degraded mode searches a window around its moving point.

Work counters and found/not found only; the times are in ``benchmarks/bench_crafted.py``.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from oisac.link import crafted
from oisac.link.auth import LinkKey
from oisac.link.markers import find_candidates, focus_point
from oisac.link.packet import Packet
from oisac.link.params import DEFAULT_PARAMS, DetectorParams
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.link.windows import clutter_window
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

KEY = LinkKey(bytes(range(3, 35)))
P = DEFAULT_PARAMS
EFFECTS = CameraEffects(noise_sigma=1.0, jpeg_quality=None)
POSE = RelativePose.from_screen_distance(1.6, math.radians(10))


@pytest.fixture(scope="module")
def wall() -> np.ndarray:
    return crafted.shared_marker_wall(np.random.default_rng(5))


def test_the_clutter_window_is_a_fixed_share_of_the_image_inside_it():
    for focus in ([0.0, 0.0], [320.0, 240.0], [639.0, 479.0], [600.0, 10.0]):
        x0, y0, x1, y1 = clutter_window((480, 640), np.array(focus), P)
        assert 0 <= x0 < x1 <= 640 and 0 <= y0 < y1 <= 480
        assert (x1 - x0, y1 - y0) == (round(P.clutter_window * 640), round(P.clutter_window * 480))
    assert clutter_window((480, 640), np.array([5.0, 5.0]), dataclasses.replace(P, clutter_window=1.0)) == (
        0,
        0,
        640,
        480,
    )
    with pytest.raises(Exception, match="clutter_window"):
        DetectorParams(clutter_window=0.0)


def test_degraded_mode_searches_a_window_and_traces_fewer_contours(wall):
    rx = Receiver(key=KEY)  # (with a key, a look-alike found cold is not followed)
    first = rx.receive(wall).counters
    assert first["cluttered"] == 1 and "clutter_window" not in first  # a cold search: all of it
    windowed = [rx.receive(wall).counters for _ in range(6)]
    assert all(c.get("clutter_window") == 1 for c in windowed)
    assert max(c["contours"] for c in windowed) < 0.6 * first["contours"]
    # with the window at 1, degraded mode searches the whole image as before
    full = Receiver(key=KEY, params=dataclasses.replace(P, clutter_window=1.0))
    counts = [full.receive(wall).counters for _ in range(4)]
    assert all("clutter_window" not in c and c["contours"] > 0.9 * first["contours"] for c in counts)


def test_a_windowed_pass_keeps_the_candidates_gathered_at_the_focus(wall):
    gray = np.ascontiguousarray(cv2.cvtColor(wall, cv2.COLOR_BGR2GRAY))
    for rotation in range(1, 5):
        focus = focus_point(gray.shape, (0, 0), rotation)
        x0, y0, x1, y1 = clutter_window(gray.shape, focus, P)
        whole = find_candidates(gray, 33, (0, 0), P, rotation)
        part = find_candidates(gray[y0:y1, x0:x1], 33, (x0, y0), P, rotation, focus=focus)
        assert len(part) == P.max_candidates  # the wall fills the list in the window too
        key = {(round(float(c.centre[0]), 6), round(float(c.centre[1]), 6)) for c in part}
        # the disc around the focus a whole pass keeps (beyond its largest quarter) is there
        near = sorted(whole, key=lambda c: float(np.hypot(*(c.centre - focus))))[: P.max_candidates // 2]
        inside = [
            c
            for c in near
            if x0 + c.size < c.centre[0] < x1 - c.size and y0 + c.size < c.centre[1] < y1 - c.size
        ]
        assert inside and all(
            (round(float(c.centre[0]), 6), round(float(c.centre[1]), 6)) in key for c in inside
        )


@pytest.mark.parametrize("keyed", [False, True])
def test_the_leader_among_tiled_columns_is_found_within_a_few_images(keyed):
    background = crafted.tiled_screens()
    tx = FrameRenderer(key=KEY, counter=1) if keyed else FrameRenderer()
    cam = CameraModel(np.random.default_rng(1), layout=tx.layout)
    rx = Receiver(key=KEY) if keyed else Receiver()
    found = None
    for k in range(8):
        shot = cam.capture(tx.render(Packet(0.2, 0.0, k)), POSE, EFFECTS, background=background)
        r = rx.receive(shot.image)
        if r.packet is not None and float(np.abs(r.points - shot.points).max()) < 1.0:
            found = k
            break
    assert found is not None and found <= 4  # (image 11 when degraded mode searched it all)


def test_an_audit_among_the_wall_still_searches_the_whole_image(wall):
    tx = FrameRenderer(key=KEY, counter=5)
    cam = CameraModel(np.random.default_rng(1), layout=tx.layout)
    rx = Receiver(key=KEY)
    for k in range(P.audit_every + 1):
        shot = cam.capture(tx.render(Packet(0.2, 0.0, k)), POSE, EFFECTS, background=wall)
        r = rx.receive(shot.image)
        assert r.packet is not None and r.packet.seq == k + 5
        if r.counters["audit"]:
            assert r.counters["cluttered"] == 1 and "clutter_window" not in r.counters
            assert r.counters["contours"] > 1500
            break
    else:
        pytest.fail("no audit")


def test_a_spent_budget_reports_the_plain_spread_without_re_reading_blends(monkeypatch):
    from oisac.link import copies
    from oisac.link.receiver import Receiver as Rx

    rx = Rx()
    decoder = rx._copies
    means = np.random.default_rng(4).uniform(30.0, 220.0, 2 * decoder.modem.n_bits)
    decoder.last_cells = np.random.default_rng(5).random(means.size) > 0.5

    def no_unmix(*args: object) -> np.ndarray:
        raise AssertionError("a blend re-read with no decoding left")

    monkeypatch.setattr(copies, "unmix", no_unmix)
    packet, contrast, _ = decoder.decode(means, {}, [0])
    reads = means.reshape(2, -1)
    expected = max(decoder.modem.demodulate(m)[2] for m in (reads.mean(axis=0), *reads))
    assert packet is None and contrast == expected


def test_data_scores_equal_their_plain_formula():
    from oisac.link.scoring import data_scores

    rng = np.random.default_rng(6)
    gray = rng.integers(0, 256, (480, 640), dtype=np.uint8)
    hom = np.tile(np.eye(3), (9, 1, 1))
    hom[:, 0, 2], hom[:, 1, 2] = rng.uniform(-50, 400, 9), rng.uniform(-50, 300, 9)
    hom[:, 0, 0] = hom[:, 1, 1] = rng.uniform(0.1, 0.3, 9)
    hom[:, 2, 0] = rng.uniform(-1e-4, 1e-4, 9)
    pts = rng.uniform(0, 1500, (960, 2))
    alike, score = data_scores(gray, hom, pts, 2, P, None, 5)
    # the formula written out, sampling each screen with cv2.perspectiveTransform's layout
    for k in range(len(hom)):
        w = hom[k, 2, 0] * pts[:, 0] + hom[k, 2, 1] * pts[:, 1] + hom[k, 2, 2]
        u = (hom[k, 0, 0] * pts[:, 0] + hom[k, 0, 1] * pts[:, 1] + hom[k, 0, 2]) / w
        v = (hom[k, 1, 0] * pts[:, 0] + hom[k, 1, 1] * pts[:, 1] + hom[k, 1, 2]) / w
        maps = [np.ascontiguousarray(c.astype(np.float32)[None]) for c in (u, v)]
        sub = cv2.remap(gray, *maps, cv2.INTER_LINEAR, borderValue=0).ravel().astype(float).reshape(-1, 5)
        means = sub.mean(axis=1)
        ordered = np.sort(means)
        hi, lo = ordered[means.size // 2 :].mean(), ordered[: means.size // 2].mean()
        total = sub.var()
        assert score[k] == (hi - lo) * (means.var() / total if total > 0 else 0.0)
        cells = (means > 0.5 * (hi + lo)).reshape(2, -1)
        assert alike[k] == ((cells == cells[:1]).all(axis=0).mean() >= P.min_copy_agreement)
