"""Sightings: every screen of an image whose packet decodes, verified against the state before it."""

from __future__ import annotations

import numpy as np
import pytest

from oisac.link.auth import FreshnessVerifier, LinkKey
from oisac.link.codec import decode_default, encode_default
from oisac.link.packet import Packet, VelocityLimits
from oisac.link.receiver import Receiver, Sighting
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraFrame, CameraModel

KEY = LinkKey(bytes(range(7, 39)))
CLEAN = CameraEffects(defocus_sigma_px=0.4, noise_sigma=0.0, jpeg_quality=None)
NEAR = RelativePose(1.05, 0.28, 0.0)  # left in the image, larger
FAR = RelativePose(1.6, -0.3, 0.0)  # right, smaller
V = 0.6 / 1023 + 1e-9  # one quantisation step


def _two(
    cam: CameraModel, first: tuple[FrameRenderer, Packet], second: tuple[FrameRenderer, Packet]
) -> tuple[np.ndarray, CameraFrame, CameraFrame]:
    """One image of two screens: the first captured cleanly, the second over it."""
    a = cam.capture(first[0].render(first[1]), NEAR, CLEAN)
    b = cam.capture(second[0].render(second[1]), FAR, CLEAN, background=a.image)
    return b.image, a, b


def _near(points: np.ndarray, truth: np.ndarray) -> bool:
    return float(np.abs(points - truth).max()) < 1.0


def test_two_keyed_screens_are_two_sightings_and_the_newest_is_primary():
    cam = CameraModel(np.random.default_rng(3))
    near_tx, far_tx = FrameRenderer(key=KEY, counter=100), FrameRenderer(key=KEY, counter=103)
    img, a, b = _two(cam, (near_tx, Packet(0.1, 0.0)), (far_tx, Packet(0.3, 0.05)))
    rx = Receiver(key=KEY)
    r = rx.receive(img)
    assert r.status == "ok" and len(r.sightings) == 2
    assert all(isinstance(s, Sighting) for s in r.sightings)
    primary, other = r.sightings
    # the newest counter is primary though the other screen is larger and was found first
    assert primary.counter == 103 and other.counter == 100
    assert r.packet is primary.packet and np.array_equal(r.points, primary.points)
    assert abs(primary.packet.v - 0.3) <= V and abs(other.packet.v - 0.1) <= V
    assert _near(primary.points, b.points) and _near(other.points, a.points)
    assert rx.verifier is not None and rx.verifier.last == 103
    assert r.counters["decoded"] >= 2 and r.counters["copy_decodes"] <= 4


def test_two_screens_showing_one_counter_are_both_fresh():
    cam = CameraModel(np.random.default_rng(4))
    img, a, _ = _two(
        cam,
        (FrameRenderer(key=KEY, counter=50), Packet(0.2, 0.0)),
        (FrameRenderer(key=KEY, counter=50), Packet(0.2, 0.0)),
    )
    r = Receiver(key=KEY).receive(img)
    assert [s.counter for s in r.sightings] == [50, 50]
    assert _near(r.points, a.points)  # a tie: the first found (no screen was tracked)


def test_a_replayed_older_counter_is_not_a_sighting():
    cam = CameraModel(np.random.default_rng(5))
    rx = Receiver(key=KEY)
    img, _, _ = _two(
        cam,
        (FrameRenderer(key=KEY, counter=200), Packet(0.1, 0.0)),
        (FrameRenderer(key=KEY, counter=203), Packet(0.1, 0.0)),
    )
    assert sorted(s.counter or 0 for s in rx.receive(img).sightings) == [200, 203]
    rx.reset()
    # next image: one screen replays 202 (older than the 203 accepted), the other shows 204
    img, _, b = _two(
        cam,
        (FrameRenderer(key=KEY, counter=202), Packet(0.1, 0.0)),
        (FrameRenderer(key=KEY, counter=204), Packet(0.2, 0.0)),
    )
    r = rx.receive(img)
    assert [s.counter for s in r.sightings] == [204] and _near(r.points, b.points)
    assert rx.verifier is not None and rx.verifier.last == 204


def test_an_audit_finds_a_second_screen_that_appears_while_tracking():
    cam = CameraModel(np.random.default_rng(6))
    tracked_tx, other_tx = FrameRenderer(key=KEY, counter=10), FrameRenderer(key=KEY, counter=10)
    rx = Receiver(key=KEY)
    for _ in range(3):  # one screen, tracked
        other_tx.data_matrix(Packet(0.0, 0.0))  # the second screen's counter keeps pace
        r = rx.receive(cam.capture(tracked_tx.render(Packet(0.1, 0.0)), NEAR, CLEAN).image)
        assert r.status == "ok" and len(r.sightings) == 1
    audit_every = rx.params.audit_every
    seen_at = None
    for k in range(audit_every + 1):
        # the second screen shows the same counters, one frame ahead: it is the real leader
        other_tx.counter = tracked_tx.counter + 1
        img, _, b = _two(cam, (tracked_tx, Packet(0.1, 0.0)), (other_tx, Packet(0.4, 0.0)))
        r = rx.receive(img)
        if len(r.sightings) == 2:
            seen_at = k
            assert r.counters["audit"] == 1
            assert r.sightings[0].counter == r.sightings[1].counter + 1
            assert _near(r.points, b.points) and not r.sightings[0].tracked and r.sightings[1].tracked
            break
        assert len(r.sightings) == 1 and r.sightings[0].tracked and r.counters["audit"] == 0
    assert seen_at is not None and seen_at < audit_every
    # the receiver now tracks the primary, the newer screen
    other_tx.counter = tracked_tx.counter + 1
    img, _, b = _two(cam, (tracked_tx, Packet(0.1, 0.0)), (other_tx, Packet(0.4, 0.0)))
    r = rx.receive(img)
    assert r.tracked and _near(r.points, b.points)


@pytest.mark.parametrize("keyed", [True, False])
def test_write_read_round_trip(keyed):
    cam = CameraModel(np.random.default_rng(7))
    tx = FrameRenderer(key=KEY, counter=4000) if keyed else FrameRenderer()
    rx = Receiver(key=KEY) if keyed else Receiver()
    for k in range(3):
        sent = Packet(0.05 * k, -0.02 * k, 17 + k)
        shot = cam.capture(tx.render(sent), RelativePose(1.2, 0.05, 0.1), CLEAN)
        r = rx.receive(shot.image)
        assert r.status == "ok" and len(r.sightings) == 1
        (s,) = r.sightings
        assert s.packet == r.packet and abs(s.packet.v - sent.v) <= V and _near(s.points, shot.points)
        assert s.counter == (4000 + k if keyed else None)
        assert s.packet.seq == ((4000 + k) % 4096 if keyed else sent.seq)
        assert s.tracked == (k > 0)


def test_verifier_checks_an_image_against_the_state_before_it():
    limits = VelocityLimits()
    ver = FreshnessVerifier(KEY, last=10)
    ver.begin_image()
    for counter in (12, 11, 12):  # all newer than 10: all accepted, in any order
        decode_default(encode_default(Packet(0.1, 0.0, 0), limits, KEY, counter), None, limits, ver)
    assert ver.pending == (12, 11, 12) and ver.last == 10
    assert ver.end_image() == 12 and ver.last == 12 and ver.pending == ()
    assert ver.end_image() is None  # outside an image: nothing pending
