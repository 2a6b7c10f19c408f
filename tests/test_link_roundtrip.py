"""Frame -> camera model -> receiver, in both modes."""

import math

import cv2
import numpy as np
import pytest

from oisac.link.codec import DEFAULT_VALUE_BITS, PAPER_VALUE_BITS
from oisac.link.packet import Mode, Packet, VelocityLimits, quantise
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

LIM = VelocityLimits()
CLEAN = CameraEffects(defocus_sigma_px=0.4, noise_sigma=0.0, jpeg_quality=None)
POSES = [(0.5, 0), (1.0, 0), (1.5, 0), (2.0, 0), (1.0, 20), (1.0, 40), (1.0, 60)]


def _levels(p: Packet, mode: Mode) -> tuple[int, int]:
    bits = DEFAULT_VALUE_BITS if mode is Mode.DEFAULT else PAPER_VALUE_BITS
    return quantise(p.v, LIM.v_max, bits), quantise(p.omega, LIM.omega_max, bits)


@pytest.mark.parametrize("mode", [Mode.DEFAULT, Mode.PAPER])
@pytest.mark.parametrize("distance, angle", POSES)
def test_clean_round_trip_exact_packet_and_subpixel_points(mode, distance, angle):
    rng = np.random.default_rng(int(distance * 10 + angle))
    tx = FrameRenderer(mode=mode)
    cam = CameraModel(rng, layout=tx.layout)
    sent = Packet(
        v=float(rng.uniform(-0.6, 0.6)),
        omega=float(rng.uniform(-0.2, 0.2)),
        seq=int(rng.integers(4096)) if mode is Mode.DEFAULT else None,
    )
    shot = cam.capture(
        tx.render(sent), RelativePose.from_screen_distance(distance, math.radians(angle)), CLEAN
    )
    r = Receiver(mode=mode).receive(shot.image)
    assert r.status == "ok", r.reason
    assert r.packet is not None
    assert _levels(r.packet, mode) == _levels(sent, mode)  # exact quantised bits
    assert r.packet.seq == sent.seq
    assert np.abs(r.points - shot.points).max() < 0.5


@pytest.mark.parametrize("mode", [Mode.DEFAULT, Mode.PAPER])
def test_video_tracks_and_decodes_every_frame_with_default_effects(mode):
    rng = np.random.default_rng(21)
    tx = FrameRenderer(mode=mode)
    cam = CameraModel(rng, layout=tx.layout)
    rx = Receiver(mode=mode)
    tracked = 0
    for k in range(15):
        sent = Packet(0.02 * k, -0.01 * k, k if mode is Mode.DEFAULT else None)
        pose = RelativePose.from_screen_distance(1.2 + 0.01 * k, math.radians(2 * k))
        shot = cam.capture(tx.render(sent), pose, CameraEffects())
        r = rx.receive(shot.image)
        assert r.packet is not None and _levels(r.packet, mode) == _levels(sent, mode)
        assert np.abs(r.points - shot.points).max() < 0.5
        tracked += r.tracked
    assert tracked == 14  # all but the first frame found in the tracking window


def test_large_camera_and_lens_distortion():
    intr = CameraIntrinsics(1280, 720, 1000.0, 1000.0, 641.5, 358.0, (-0.25, 0.08, 0.001, -0.0005, 0.0))
    rng = np.random.default_rng(2)
    tx = FrameRenderer()
    cam = CameraModel(rng, intrinsics=intr, layout=tx.layout)
    sent = Packet(0.3, 0.1, 77)
    pose = RelativePose(x=1.6, y=0.25, gamma=math.radians(15))
    shot = cam.capture(tx.render(sent), pose, CLEAN)
    r = Receiver(intrinsics=intr).receive(shot.image)
    assert r.status == "ok" and r.packet is not None and r.packet.seq == 77
    assert np.abs(r.points - shot.points).max() < 0.5
    # ignoring the distortion bends the sampling grid: points are found, bits may be lost,
    # but nothing wrong is accepted
    r2 = Receiver().receive(shot.image)
    assert r2.packet is None or r2.packet.seq == 77


def test_corrupted_data_matrix_is_rejected_in_default_mode_only():
    rng = np.random.default_rng(5)
    for mode, expect in ((Mode.DEFAULT, "bad_packet"), (Mode.PAPER, "ok")):
        tx = FrameRenderer(mode=mode)
        screen = tx.render(Packet(0.2, 0.1, 9))
        x0, y0, x1, y1 = (round(v) for v in tx.layout.data_rect_px)
        # overwrite 6 of the 12 columns of cells with random cells
        w = (x1 - x0) // 2
        noise = rng.integers(0, 2, (8, 6), dtype=np.uint8) * 255
        screen[y0:y1, x0 : x0 + w] = cv2.resize(noise, (w, y1 - y0), interpolation=cv2.INTER_NEAREST)
        shot = CameraModel(rng, layout=tx.layout).capture(
            screen, RelativePose.from_screen_distance(1.0), CLEAN
        )
        r = Receiver(mode=mode).receive(shot.image)
        assert r.status == expect
        assert r.points is not None  # the markers were still found


def test_screen_without_stripes_is_not_accepted():
    tx = FrameRenderer()
    screen = tx.render(Packet(0.2, 0.1, 9))
    lay = tx.layout
    # blank the stripe bands but keep the four markers and the data: a look-alike
    for i, j, count in lay.edges:
        for rect in lay.stripe_rects_px(lay.marker_centres_px[i], lay.marker_centres_px[j], count):
            x0, y0, x1, y1 = (round(v) for v in rect)
            screen[y0:y1, x0:x1] = 0
    shot = CameraModel(np.random.default_rng(1), layout=lay).capture(
        screen, RelativePose.from_screen_distance(1.0), CLEAN
    )
    assert Receiver().receive(shot.image).status == "no_markers"


def test_paper_layout_frame_not_decoded_by_default_receiver():
    paper = FrameRenderer(mode="paper")
    shot = CameraModel(np.random.default_rng(3), layout=paper.layout).capture(
        paper.render(Packet(0.2, 0.1)), RelativePose.from_screen_distance(1.0), CLEAN
    )
    r = Receiver(mode="default").receive(shot.image)
    assert r.packet is None


def test_screen_out_of_view_gives_no_markers():
    tx = FrameRenderer()
    cam = CameraModel(np.random.default_rng(4), layout=tx.layout)
    shot = cam.capture(tx.render(Packet(0.0, 0.0, 1)), RelativePose(x=1.0, y=1.5, gamma=0.0), CLEAN)
    assert not shot.screen_in_view
    assert Receiver().receive(shot.image).status == "no_markers"
