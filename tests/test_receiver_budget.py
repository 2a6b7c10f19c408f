"""Decode budget: crafted clutter cannot hide the leader, and the work per image stays bounded.

Timings are measured in ``benchmarks/bench_crafted.py`` only; here the work counters the
receiver reports (``RxResult.counters``) are checked against the caps of its parameters.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from oisac.errors import InputError
from oisac.link import crafted
from oisac.link.assembly import rank_quads
from oisac.link.auth import LinkKey
from oisac.link.images import MAX_IMAGE_PIXELS, GrayFrame
from oisac.link.markers import find_candidates
from oisac.link.memory import FailedScreens, rotate
from oisac.link.packet import Packet
from oisac.link.params import DEFAULT_PARAMS, DetectorParams
from oisac.link.receiver import Receiver, RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

KEY = LinkKey(bytes(range(3, 35)))
EFFECTS = CameraEffects(noise_sigma=1.0, jpeg_quality=None)
POSE = RelativePose.from_screen_distance(1.6, math.radians(10))
P = DEFAULT_PARAMS
PASSES = 2  # the cold search's block sizes
# frames within which the leader is acquired: a wall of larger look-alikes is searched a disc
# at a time (about 0.8 s at 30 fps measured); nests and posters are passed at once or in turn
# at a fresh start; a leader among a wall of smaller screens sharing markers is found at once
WITHIN = {"tiled": 45, "nested": 2, "posters": 4, "wall": 2}


def _background(name: str) -> np.ndarray:
    if name == "tiled":
        return crafted.tiled_screens()
    if name == "wall":
        return crafted.shared_marker_wall(np.random.default_rng(5))
    if name == "nested":
        return crafted.nested_squares()
    return crafted.posters(np.random.default_rng(2))


def _check_bounded(r: RxResult, keyed: bool) -> None:
    c = r.counters
    passes = PASSES + 1  # and the tracking window's
    assert c.get("candidates", 0) <= passes * P.max_candidates
    assert c.get("nests", 0) <= passes * (P.max_candidates + P.max_candidates // 4)
    assert c.get("edge_pairs", 0) <= passes * P.max_short_edges * (P.max_short_edges - 1) // 2
    assert c.get("screens", 0) <= passes * P.max_screen_pairs
    assert c.get("duplicate_checks", 0) == c.get("screens", 0)  # one sort, no pairs of screens
    assert c.get("quads", 0) <= passes * P.max_stripe_checks
    assert c.get("refines", 0) <= passes * P.max_quads
    assert c.get("data_checks", 0) <= passes * P.max_data_checks
    assert c.get("decoded", 0) <= P.max_screens
    assert c["copy_decodes"] <= (P.max_keyed_decodes if keyed else P.max_decodes)
    if c.get("cluttered"):
        assert c["copy_decodes"] <= P.max_decodes_cluttered
        # a cluttered pass scores few data areas (a tracking window's pass is not cluttered)
        assert c.get("data_checks", 0) <= 2 * P.max_data_checks_cluttered


@pytest.mark.parametrize("keyed", [False, True])
@pytest.mark.parametrize("name", ["tiled", "nested", "posters", "wall"])
def test_the_leader_is_found_among_crafted_clutter(name, keyed):
    background = _background(name)
    tx = FrameRenderer(key=KEY, counter=20) if keyed else FrameRenderer()
    cam = CameraModel(np.random.default_rng(1), layout=tx.layout)
    rx = Receiver(key=KEY) if keyed else Receiver()
    found_at = None
    for k in range(WITHIN[name]):
        shot = cam.capture(tx.render(Packet(0.2, 0.0, k)), POSE, EFFECTS, background=background)
        r = rx.receive(shot.image)
        _check_bounded(r, keyed)
        if r.packet is not None:
            assert abs(r.packet.v - 0.2) <= 0.6 / 1023 + 1e-9
            assert float(np.abs(r.points - shot.points).max()) < 1.0
            found_at = k
            break
    assert found_at is not None, f"leader not found in {WITHIN[name]} frames of {name}"
    # then it is tracked, cheaply
    shot = cam.capture(tx.render(Packet(0.2, 0.0, 99)), POSE, EFFECTS, background=background)
    r = rx.receive(shot.image)
    assert r.status == "ok" and r.tracked and float(np.abs(r.points - shot.points).max()) < 1.0
    assert r.counters.get("candidates", 0) == 0  # re-fitted in place: no contour pass


def test_nests_of_squares_keep_few_candidates_each():
    img = crafted.nested_squares(count=39, levels=6, keep_out=None)[:, :, 0].copy()
    cands = find_candidates(img, 31)
    # 39 nests: at most two candidates each, however deep
    assert 0 < len(cands) <= 2 * 39
    centres = np.array([c.centre for c in cands])
    per_nest = np.unique(np.floor(centres / 70.0), axis=0, return_counts=True)[1]  # the grid pitch
    assert per_nest.max() <= P.max_per_nest


def test_screens_made_of_the_same_markers_are_one():
    # 3 markers' worth of candidate pairs (outer and inner of each): 16 quadruples, 1 screen
    rng = np.random.default_rng(4)
    base = np.array([[100.0, 100.0], [300.0, 100.0], [100.0, 180.0], [300.0, 180.0]])
    centres = np.concatenate([base, base + rng.uniform(-1, 1, (4, 2))])
    sizes = np.concatenate([np.full(4, 40.0), np.full(4, 25.0)])
    shorts = {(a, c) for a in (0, 4) for c in (2, 6)} | {(b, d) for b in (1, 5) for d in (3, 7)}
    matchings = np.array(
        [[a, c, b, d] for a, c in sorted(shorts) if a in (0, 4) for b, d in sorted(shorts) if b in (1, 5)]
    )
    counters: dict[str, int] = {}
    quads = rank_quads(centres, sizes, matchings, shorts, None, P, counters)
    assert len(matchings) == 16 and len(quads) == 1 and counters["duplicate_checks"] == 16
    a, b, c, d = quads[0]  # one of each marker, in A, B, C, D order
    assert {a % 4, b % 4, c % 4, d % 4} == {0, 1, 2, 3} and (a % 4, b % 4) == (0, 1)


def test_failed_screens_go_last_and_the_overflow_rotates():
    memory = FailedScreens(frames=3)
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 5.0], [10.0, 5.0]])
    memory.add(pts, 4.0, frame=1)
    centres = np.array([[5.0, 2.5], [100.0, 100.0]])
    assert memory.order(centres, np.array([4.0, 4.0])).tolist() == [1, 0]
    memory.forget(frame=4)
    assert memory.order(centres, np.array([4.0, 4.0])).tolist() == [0, 1]
    ranked = list(range(20))
    seen = set()
    for k in range(8):
        kept = rotate(ranked, 8, k)
        assert kept[:4] == [0, 1, 2, 3] and len(kept) == 8
        seen.update(kept)
    assert seen == set(ranked)  # every item gets its turn


def test_images_over_the_pixel_limit_are_refused_before_conversion():
    huge = np.broadcast_to(np.zeros(1, np.uint8), (30000, 30000, 3))  # no memory behind it
    with pytest.raises(InputError, match="30000x30000") as err:
        GrayFrame(huge)
    assert "\n" not in str(err.value) and f"{MAX_IMAGE_PIXELS}" in str(err.value)
    with pytest.raises(InputError, match="too large"):
        Receiver().receive(np.broadcast_to(np.zeros(1, np.float64), (5000, 4000)))
    small = Receiver(params=DetectorParams(max_image_pixels=640 * 480))
    with pytest.raises(InputError, match="641x480"):
        small.receive(np.zeros((480, 641), np.uint8))
    assert small.receive(np.zeros((480, 640), np.uint8)).status == "no_markers"


def test_parameters_are_checked():
    with pytest.raises(InputError, match="max_candidates"):
        DetectorParams(max_candidates=0)
    with pytest.raises(InputError, match="audit_every"):
        DetectorParams(audit_every=True)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="params"):
        Receiver(params={"max_candidates": 4})  # type: ignore[arg-type]


def test_screen_ordering_one_by_one_matches_the_batched_one(monkeypatch):
    from oisac.link import assembly

    rng = np.random.default_rng(11)
    centres = rng.uniform(0, 640, (12, 2))
    shorts = {(int(a), int(b)) for a, b in rng.integers(0, 12, (40, 2)) if a < b}
    matchings = rng.integers(0, 12, (30, 4))
    few = assembly._short_sided(centres, matchings, shorts)
    monkeypatch.setattr(assembly, "_FEW", 0)
    assert np.array_equal(assembly._short_sided(centres, matchings, shorts), few)


@pytest.mark.parametrize("keyed", [False, True])
def test_a_wall_of_screens_sharing_markers_stays_within_the_caps(keyed):
    wall = crafted.shared_marker_wall(np.random.default_rng(5))
    rx = Receiver(key=KEY) if keyed else Receiver()
    for _ in range(4):
        r = rx.receive(wall)
        _check_bounded(r, keyed)
        assert r.packet is None
        if "candidates" in r.counters:  # every contour pass over the wall is over the cap
            assert r.counters.get("cluttered") == 1
