"""A wall of whole screens sharing their markers: few edges, few data areas, the leader first.

Work counters and found/not found only; the times are in ``benchmarks/bench_crafted.py``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from oisac.link import crafted, markers
from oisac.link.auth import LinkKey
from oisac.link.edges import pair_kinds
from oisac.link.layout import ScreenLayout
from oisac.link.markers import find_candidates
from oisac.link.packet import Packet
from oisac.link.params import DEFAULT_PARAMS
from oisac.link.ranking import shared_markers
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

KEY = LinkKey(bytes(range(7, 39)))
P = DEFAULT_PARAMS
EFFECTS = CameraEffects(noise_sigma=1.0, jpeg_quality=None)
POSE = RelativePose.from_screen_distance(1.6, math.radians(10))
CORPUS = sorted((Path(__file__).parent / "corpus").glob("*.png"))


@pytest.fixture(scope="module")
def wall() -> np.ndarray:
    return crafted.shared_marker_wall(np.random.default_rng(5))


def _grey(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))


def test_a_walls_short_edges_stay_under_the_cap(wall):
    gray, layout = _grey(wall), ScreenLayout()
    loose = dataclasses.replace(P, short_edge_extent=(0.0, math.inf))
    for rotation in range(4):
        cands = find_candidates(gray, 33, (0, 0), P, rotation)
        assert len(cands) == P.max_candidates  # the wall fills the candidate list
        edges = pair_kinds(gray, cands, layout, P)
        # the wall repeats its pattern two rows on: without the extent test those pair too
        assert 0 < len(edges) <= P.max_short_edges < len(pair_kinds(gray, cands, layout, loose))


def test_screens_sharing_a_marker_are_marked():
    ids = np.array([[0, 1, 2, 3], [1, 4, 3, 5], [6, 7, 8, 9]])
    assert shared_markers(ids).tolist() == [True, True, False]
    assert shared_markers(ids[2:]).tolist() == [False]


def test_a_cluttered_pass_scores_few_data_areas(wall):
    for keyed in (False, True):
        r = (Receiver(key=KEY) if keyed else Receiver()).receive(wall)
        c = r.counters
        assert r.packet is None and c["cluttered"] == 1
        assert 0 < c["data_checks"] <= P.max_data_checks_cluttered < c["quads"]


@pytest.mark.parametrize("keyed", [False, True])
def test_the_leader_among_the_wall_is_found_at_once_and_kept_through_audits(wall, keyed):
    tx = FrameRenderer(key=KEY, counter=5) if keyed else FrameRenderer()
    cam = CameraModel(np.random.default_rng(1), layout=tx.layout)
    rx = Receiver(key=KEY) if keyed else Receiver()
    for k in range(P.audit_every + 2):  # with a key, one audit of the whole wall on the way
        shot = cam.capture(tx.render(Packet(0.2, 0.0, k)), POSE, EFFECTS, background=wall)
        r = rx.receive(shot.image)
        assert r.packet is not None, f"image {k}: {r.status} {r.reason}"
        assert r.packet.seq == k + (5 if keyed else 0)  # with a key, the counter
        assert float(np.abs(r.points - shot.points).max()) < 1.0
        assert len(r.sightings) == 1  # no look-alike of the wall decodes
        assert r.tracked == (k > 0)
        if keyed and k == P.audit_every:
            assert r.counters["audit"] == 1 and r.counters["cluttered"] == 1


@pytest.mark.parametrize(
    "image",
    [
        pytest.param(lambda: crafted.shared_marker_wall(np.random.default_rng(5)), id="wall"),
        pytest.param(crafted.tiled_screens, id="tiled"),
        pytest.param(crafted.nested_squares, id="nested"),
        *[pytest.param(lambda p=p: cv2.imread(str(p)), id=p.name) for p in CORPUS[:3]],
    ],
)
def test_areas_of_deep_nests_only_give_the_same_candidates(image, monkeypatch):
    gray = _grey(image())
    for block in (33, 9):
        fast = find_candidates(gray, block, (0, 0), P, 3)
        with monkeypatch.context() as m:  # every contour's area, as before
            m.setattr(markers, "_in_deep_nests", lambda parent: np.ones(len(parent), dtype=bool))
            full = find_candidates(gray, block, (0, 0), P, 3)
        assert len(fast) == len(full) > 0
        for a, b in zip(fast, full, strict=True):
            assert np.array_equal(a.centre, b.centre) and a.size == b.size
