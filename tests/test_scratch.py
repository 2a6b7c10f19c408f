"""Work images kept by the receiver: reused, bounded, and never changing a result."""

from __future__ import annotations

import copy

import numpy as np

from oisac.link.binary import binarise, binarise_low_contrast
from oisac.link.packet import Packet
from oisac.link.params import DEFAULT_PARAMS
from oisac.link.receiver import Receiver
from oisac.link.scratch import Scratch
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.backgrounds import BackgroundBank
from oisac.sim.camera_model import CameraEffects, CameraModel


def test_a_slot_gives_its_image_back_and_small_images_are_not_held():
    s = Scratch(min_elements=100)
    a = s.take("a", (20, 30), np.float32)
    assert s.take("a", (20, 30), np.float32) is a
    assert s.take("b", (20, 30), np.float32) is not a
    assert s.take("a", (20, 30), np.uint8) is not a  # another dtype, another image
    assert s.take("tiny", (5, 5), np.uint8) is not s.take("tiny", (5, 5), np.uint8)
    assert s.held_bytes() == 2 * 20 * 30 * 4 + 20 * 30


def test_the_store_stays_bounded_and_drops_the_shape_used_least_recently():
    s = Scratch(max_shapes=2, min_elements=1)
    kept = s.take("frame", (20, 50), np.uint8)  # used every time
    for side in range(10, 60):
        s.take("other", (side, side), np.float32)
        s.take("other too", (side, side), np.uint8)
        assert s.take("frame", (20, 50), np.uint8) is kept
        assert s.held_bytes() == 1000 + 5 * side * side
    s.take("third", (3, 3), np.uint8)
    s.take("fourth", (4, 4), np.uint8)
    assert s.take("frame", (20, 50), np.uint8) is not kept  # two other shapes came since
    assert s.held_bytes() == 16 + 1000  # (the 3 x 3 made way for it)


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(12)
    tx = FrameRenderer()
    cam = CameraModel(rng, layout=tx.layout, backgrounds=BackgroundBank(rng))
    images = []
    for k in range(n):
        # near, far, dim and absent screens, so that every pass (and its work images) runs
        pose = RelativePose.from_screen_distance(float(rng.uniform(0.5, 3.0)), float(rng.uniform(-1, 1)))
        if k % 4 == 3:
            pose = RelativePose(1.0, 5.0, 0.0)
        effects = CameraEffects.randomised(rng)
        images.append(cam.capture(tx.render(Packet(0.1 * (k % 5), 0.02, k)), pose, effects).image)
    return images


def test_binary_images_are_the_same_with_a_reused_scratch():
    s = Scratch()
    for image in _frames(6):
        gray = np.ascontiguousarray(image[..., 1])
        for block in (9, 33):
            for binarisation in (binarise, binarise_low_contrast):
                reused = binarisation(gray, block, DEFAULT_PARAMS, s)
                np.testing.assert_array_equal(reused, binarisation(gray, block, DEFAULT_PARAMS))


def test_a_receiver_decodes_the_same_with_its_work_images_kept_or_new():
    images = _frames(16)
    kept, fresh = Receiver(), Receiver()
    for image in images:
        fresh._scratch = Scratch()  # as if every image were the receiver's first
        a, b = kept.receive(image), fresh.receive(image)
        assert a.status == b.status
        assert a.packet == b.packet
        assert (a.points is None) == (b.points is None)
        if a.points is not None and b.points is not None:
            np.testing.assert_array_equal(a.points, b.points)
        assert a.counters == b.counters
    assert kept._scratch.held_bytes() > 4 * 640 * 480 * 4  # the low-contrast pass's floats are held
    twin = copy.deepcopy(kept)  # a copy has images of its own
    assert twin._scratch.held_bytes() == kept._scratch.held_bytes()
