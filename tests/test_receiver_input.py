import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from oisac.errors import InputError
from oisac.link.receiver import Receiver
from oisac.sensing.camera import CameraIntrinsics


@pytest.mark.parametrize(
    "image, match",
    [
        (None, "numpy array"),
        ([[0, 1], [2, 3]], "numpy array"),
        (np.zeros((0, 0), np.uint8), "shape|small"),
        (np.zeros((480,), np.uint8), "shape"),
        (np.zeros((480, 640, 2), np.uint8), "shape"),
        (np.zeros((4, 4), np.uint8), "small"),
        (np.zeros((480, 640), np.int32), "dtype"),
        (np.zeros((480, 640), bool), "dtype"),
        (np.full((48, 64), np.nan, np.float32), "NaN"),
        (np.full((48, 64), 3.0), r"\[0, 1\]"),
    ],
)
def test_bad_images_raise_input_error(image, match):
    with pytest.raises(InputError, match=match):
        Receiver().receive(image)


def test_image_size_must_match_given_intrinsics():
    rx = Receiver(intrinsics=CameraIntrinsics.default())
    with pytest.raises(InputError, match="640x480"):
        rx.receive(np.zeros((720, 1280), np.uint8))


@pytest.mark.parametrize(
    "image",
    [
        np.zeros((480, 640), np.uint8),
        np.full((480, 640, 3), 255, np.uint8),
        np.full((480, 640), 0.5, np.float32),
        (np.arange(480 * 640, dtype=np.uint16).reshape(480, 640) * 7),
    ],
)
def test_blank_and_flat_images_have_no_markers(image):
    r = Receiver().receive(image)
    assert r.status == "no_markers" and r.points is None and r.packet is None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    hnp.arrays(
        dtype=st.sampled_from([np.uint8, np.uint16]),
        shape=st.tuples(st.integers(16, 120), st.integers(16, 160)),
    )
)
def test_any_uint_image_never_crashes(image):
    r = Receiver().receive(image)
    assert r.status in ("ok", "no_markers", "bad_packet")


def test_noise_images_accept_no_packet():
    rng = np.random.default_rng(11)
    rx = Receiver()
    for _ in range(30):
        r = rx.receive(rng.integers(0, 256, (480, 640), dtype=np.uint8))
        assert r.packet is None
