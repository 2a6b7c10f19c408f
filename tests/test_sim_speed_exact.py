"""The simulator's fast paths give the values of the plain ones, to the bit."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from oisac.sim.camera_effects import CameraEffects
from oisac.sim.raster import ScreenScaler, blend, downscale
from oisac.sim.sensor import Flat, Sensor

W, H = 160, 120  # a small camera image


def _reference_blend(dst: np.ndarray, src: np.ndarray, alpha: np.ndarray) -> None:
    a = alpha.astype(np.float32) * np.float32(1.0 / 255.0)
    dst[...] = cv2.blendLinear(src, dst, a, 1.0 - a)


def test_blend_is_blend_linear_on_a_view() -> None:
    rng = np.random.default_rng(0)
    for _ in range(10):
        h, w = (int(v) for v in rng.integers(1, 60, 2))
        big = rng.integers(0, 256, (h + 9, w + 7, 3), dtype=np.uint8)
        src = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        alpha = rng.choice(np.array([0, 255, 1, 100, 254], np.uint8), (h, w))
        expected, got = big.copy(), big.copy()
        _reference_blend(expected[4 : 4 + h, 3 : 3 + w], src, alpha)
        blend(got[4 : 4 + h, 3 : 3 + w], src, alpha)
        assert np.array_equal(expected, got)


@pytest.mark.parametrize("motion", [0.0, 0.6, 7.5])
@pytest.mark.parametrize("grey", [128, 0, 255])
def test_sensor_on_a_flat_image_is_the_whole_image_path(motion: float, grey: int) -> None:
    rng = np.random.default_rng(int(motion * 10) + grey)
    eff = CameraEffects(motion_blur_px=motion, jpeg_quality=None)
    for box in ((30, 80, 40, 150), (0, 120, 0, 160), (5, 5, 10, 20), (118, 120, 0, 3)):
        img = np.full((H, W, 3), grey, dtype=np.uint8)
        y0, y1, x0, x1 = box
        img[y0:y1, x0:x1] = rng.integers(0, 256, (y1 - y0, x1 - x0, 3), dtype=np.uint8)
        whole, part = Sensor(np.random.default_rng(1), W, H), Sensor(np.random.default_rng(1), W, H)
        for _ in range(2):
            a, _ = whole.blur(img.copy(), eff, None)
            b, known = part.blur(img.copy(), eff, Flat(grey, box))
            assert np.array_equal(whole.add_noise(a, eff), part.add_noise(b, eff, None, known))


@pytest.mark.parametrize("black_white", [False, True])
def test_screen_scaler_reuses_only_what_screens_share(black_white: bool) -> None:
    rng = np.random.default_rng(2)

    def pixels(shape: tuple[int, int]) -> np.ndarray:
        if black_white:  # the default link mode's screens
            return (rng.random(shape) < 0.5).astype(np.uint8) * 255
        return rng.integers(0, 256, shape, dtype=np.uint8)

    static = pixels((216, 384))
    box = (97, 23, 290, 191)
    scaler = ScreenScaler(box)
    response = np.clip(np.rint(20.0 + 0.8 * np.arange(256) ** 1.01), 0, 255).astype(np.uint8)
    for k in range(9):
        screen = static.copy()
        screen[23:191, 97:290] = pixels((168, 193))
        if black_white and k == 4:
            screen[30, 100] = 77  # one grey pixel: the shortcut does not apply
        scale = (0.09, 0.3, 1.0, 0.45)[k % 4]
        expected, got = downscale(screen, scale, scale, response), scaler(screen, scale, scale, response)
        assert expected[1:] == got[1:]
        assert np.array_equal(expected[0], got[0])
