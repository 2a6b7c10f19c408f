"""A camera frame torn across a display refresh gives one of its two packets, never a mix."""

import math

import numpy as np
import pytest

from oisac.link.packet import Packet
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

TX = FrameRenderer()
LAY = TX.layout
OLD, NEW = Packet(0.31, -0.12, 100), Packet(-0.45, 0.05, 101)
TOL_V, TOL_W = 0.6 / 1023 + 1e-9, 0.2 / 1023 + 1e-9


def _same(a: Packet, b: Packet) -> bool:
    return abs(a.v - b.v) <= TOL_V and abs(a.omega - b.omega) <= TOL_W and a.seq == b.seq


def _torn(tear_row: int, band: int = 0) -> np.ndarray:
    """Screen rows above ``tear_row`` from the older frame, below from the newer; ``band`` rows
    around the tear show the average of both (an exposure that spans the refresh)."""
    old, new = TX.render(OLD), TX.render(NEW)
    screen = old.copy()
    screen[tear_row:] = new[tear_row:]
    lo, hi = max(tear_row - band // 2, 0), tear_row + band // 2
    screen[lo:hi] = ((old[lo:hi].astype(np.uint16) + new[lo:hi]) // 2).astype(np.uint8)
    return screen


def test_both_packets_differ_in_every_copy_row():
    old, new = TX.render(OLD), TX.render(NEW)
    x0, y0, x1, y1 = (round(v) for v in LAY.data_rect_px)
    rows = np.any(old[y0:y1, x0:x1] != new[y0:y1, x0:x1], axis=1)
    assert rows.mean() > 0.9  # so a mix of the two cannot pass for either


@pytest.mark.parametrize("distance", [0.8, 1.5])
@pytest.mark.parametrize("band", [0, 40])
def test_a_tear_anywhere_in_the_data_gives_one_of_the_two_packets(distance, band):
    cam = CameraModel(np.random.default_rng(3), layout=LAY)
    _, y0, _, y1 = LAY.data_rect_px
    half = (y0 + y1) / 2
    got = []
    for tear in np.linspace(y0 + 10, y1 - 10, 13):
        if abs(tear - half) < band / 2 + 2:
            continue  # a blended band across both copies leaves neither whole
        pose = RelativePose.from_screen_distance(distance, math.radians(10))
        shot = cam.capture(_torn(int(tear), band), pose, CameraEffects(defocus_sigma_px=0.7, noise_sigma=2.0))
        r = Receiver().receive(shot.image)
        assert r.status == "ok" and r.packet is not None, (tear, r.reason)
        assert _same(r.packet, OLD) or _same(r.packet, NEW)
        got.append(_same(r.packet, NEW))
    # a tear high in the matrix leaves the newer packet's copy whole, a low one the older's
    assert len(got) >= 10 and got[0] and not got[-1]


def test_copies_of_two_packets_are_never_accepted_as_a_third():
    cam = CameraModel(np.random.default_rng(4), layout=LAY)
    _, y0, _, y1 = LAY.data_rect_px
    half = round((y0 + y1) / 2)
    for k in range(30):
        rng = np.random.default_rng(k)
        a = Packet(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.2, 0.2)), int(rng.integers(4096)))
        b = Packet(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.2, 0.2)), int(rng.integers(4096)))
        screen = TX.render(a)
        screen[half:] = TX.render(b)[half:]  # top copy from one packet, bottom from another
        shot = cam.capture(screen, RelativePose.from_screen_distance(1.0, 0.0), CameraEffects())
        r = Receiver().receive(shot.image)
        assert r.packet is None or _same(r.packet, a) or _same(r.packet, b)
        assert r.points is not None


def _blend(old: np.ndarray, new: np.ndarray, w_top: float, w_bottom: float) -> np.ndarray:
    """Every screen row a blend: weight ``w`` of the older frame, drifting from top to bottom."""
    w = np.linspace(w_top, w_bottom, old.shape[0])[:, None]
    return np.clip(np.rint(w * old + (1 - w) * new), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("weights", [(0.62, 0.42), (0.45, 0.6), (0.55, 0.55)])
def test_a_frame_blended_over_the_whole_matrix_gives_the_newer_packet_after_the_older(weights):
    cam = CameraModel(np.random.default_rng(5), layout=LAY)
    pose = RelativePose.from_screen_distance(0.8, math.radians(5))
    effects = CameraEffects(defocus_sigma_px=0.7, noise_sigma=2.0)
    rx = Receiver()
    first = rx.receive(cam.capture(TX.render(OLD), pose, effects).image)
    assert first.packet is not None and _same(first.packet, OLD)
    blended = _blend(TX.render(OLD), TX.render(NEW), *weights)
    assert Receiver().receive(cam.capture(blended, pose, effects).image).packet is None  # no plain read
    r = rx.receive(cam.capture(blended, pose, effects).image)
    assert r.packet is not None and _same(r.packet, NEW)


def _flared(screen: np.ndarray, left: float, gain: float = 0.6) -> np.ndarray:
    """The screen at ``gain`` of its contrast under a flare: ``left`` grey levels added at the data
    matrix's left edge, falling to none at its right edge."""
    x0, _, x1, _ = LAY.data_rect_px
    ramp = np.interp(np.arange(screen.shape[1]), [x0, x1], [left, 0.0])
    ramp = ramp.reshape(1, -1, *([1] * (screen.ndim - 2)))
    return np.clip(gain * screen.astype(np.float64) + ramp, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("weights", [(0.55, 0.5), (0.5, 0.45)])
def test_a_blend_under_a_flare_across_the_panel_gives_the_newer_packet(weights):
    # the light added on one side lifts that side's black above the other side's blends: one
    # threshold per band cannot tell them; each cell between its neighbourhood's black and white can
    cam = CameraModel(np.random.default_rng(6), layout=LAY)
    pose = RelativePose.from_screen_distance(0.6, math.radians(3))
    effects = CameraEffects(defocus_sigma_px=0.7, noise_sigma=2.0)
    rx = Receiver()
    first = rx.receive(cam.capture(_flared(TX.render(OLD), 100.0), pose, effects).image)
    assert first.packet is not None and _same(first.packet, OLD)
    blended = _flared(_blend(TX.render(OLD), TX.render(NEW), *weights), 100.0)
    r = rx.receive(cam.capture(blended, pose, effects).image)
    assert r.packet is not None and _same(r.packet, NEW), r.reason


@pytest.mark.parametrize("w_old", [0.72, 0.8])
def test_a_blend_mostly_of_the_older_packet_gives_the_newer_and_the_next_blend_reads_against_it(w_old):
    cam = CameraModel(np.random.default_rng(7), layout=LAY)
    pose = RelativePose.from_screen_distance(0.7, math.radians(-4))
    effects = CameraEffects(defocus_sigma_px=0.7, noise_sigma=2.0)
    newest = Packet(0.12, 0.18, 102)
    rx = Receiver()  # it has seen neither packet before
    mostly_old = _blend(TX.render(OLD), TX.render(NEW), w_old, w_old - 0.05)
    assert _same(Receiver().receive(cam.capture(TX.render(OLD), pose, effects).image).packet, OLD)
    r = rx.receive(cam.capture(mostly_old, pose, effects).image)
    assert r.packet is not None and _same(r.packet, NEW), r.reason
    # the next frame blends NEW and the one after it evenly: read against NEW's cells
    even = _blend(TX.render(NEW), TX.render(newest), 0.52, 0.48)
    nxt = rx.receive(cam.capture(even, pose, effects).image)
    assert nxt.packet is not None and _same(nxt.packet, newest), nxt.reason


def test_a_blend_mostly_of_the_newer_packet_gives_the_newer_one():
    cam = CameraModel(np.random.default_rng(8), layout=LAY)
    pose = RelativePose.from_screen_distance(0.7, 0.0)
    effects = CameraEffects(defocus_sigma_px=0.7, noise_sigma=2.0)
    mostly_new = _blend(TX.render(OLD), TX.render(NEW), 0.25, 0.3)
    r = Receiver().receive(cam.capture(mostly_new, pose, effects).image)
    assert r.packet is not None and _same(r.packet, NEW), r.reason


def test_a_keyed_follower_takes_the_newer_packet_of_a_blend_mostly_of_the_older():
    from oisac.link.auth import LinkKey

    key = LinkKey(bytes(range(32)))
    tx = FrameRenderer(key=key, counter=40)
    old_screen, new_screen = tx.render(OLD), tx.render(NEW)  # counters 40 and 41
    cam = CameraModel(np.random.default_rng(9), layout=LAY)
    pose = RelativePose.from_screen_distance(0.7, math.radians(2))
    effects = CameraEffects(defocus_sigma_px=0.7, noise_sigma=2.0)
    rx = Receiver(key=key)
    r = rx.receive(cam.capture(_blend(old_screen, new_screen, 0.75, 0.7), pose, effects).image)
    assert r.packet is not None and r.packet.seq == 41 and abs(r.packet.v - NEW.v) <= TOL_V, r.reason
    # the older packet, shown again, is a replay now
    again = rx.receive(cam.capture(old_screen, pose, effects).image)
    assert again.packet is None and "replay" in again.reason


@pytest.mark.parametrize("distance", [0.6, 1.0])
def test_a_frame_torn_between_its_copies_gives_the_newer_packet_whichever_copy_shows_it(distance):
    # close to the camera the LCD's scan outruns the readout and the older frame is on top
    cam = CameraModel(np.random.default_rng(10), layout=LAY)
    pose = RelativePose.from_screen_distance(distance, math.radians(4))
    effects = CameraEffects(defocus_sigma_px=0.7, noise_sigma=2.0)
    _, y0, _, y1 = LAY.data_rect_px
    half = round((y0 + y1) / 2)
    old, new = TX.render(OLD), TX.render(NEW)
    for top, bottom in ((old, new), (new, old)):
        screen = top.copy()
        screen[half:] = bottom[half:]
        r = Receiver().receive(cam.capture(screen, pose, effects).image)
        assert r.packet is not None and _same(r.packet, NEW), r.reason
