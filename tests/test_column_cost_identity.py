"""The column's cheaper rendering gives the images, and so the logs, of the plain one (issue 11)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from oisac.experiments.column import DESIGNS
from oisac.sim.camera_effects import CameraEffects
from oisac.sim.raster import blend, fixed_point
from oisac.sim.runner import simulate, simulate_column
from oisac.sim.scenario import builtin_scenarios
from oisac.sim.sensor import Flat, Sensor

W, H = 640, 480  # the simulated camera's image


@pytest.mark.parametrize("motion", [0.0, 3.3])
@pytest.mark.parametrize("grey", [128, 3])
def test_blurring_only_around_the_panel_is_blurring_the_whole_image(motion: float, grey: int) -> None:
    """Defocus filters only the columns around the panel; the values are those of the whole image."""
    rng = np.random.default_rng(int(motion) + grey)
    eff = CameraEffects(motion_blur_px=motion, jpeg_quality=None)
    boxes = [(100, 330, 137, 505), (0, 480, 1, 639), (200, 210, 600, 640), (50, 60, 0, 9)]
    for _ in range(6):
        y0, x0 = (int(v) for v in rng.integers(0, [H - 20, W - 20]))
        boxes.append((y0, y0 + int(rng.integers(1, 240)), x0, x0 + int(rng.integers(1, 400))))
    for y0, y1, x0, x1 in boxes:
        y1, x1 = min(y1, H), min(x1, W)
        img = np.full((H, W, 3), grey, dtype=np.uint8)
        img[y0:y1, x0:x1] = rng.integers(0, 256, (y1 - y0, x1 - x0, 3), dtype=np.uint8)
        whole, part = Sensor(np.random.default_rng(1), W, H), Sensor(np.random.default_rng(1), W, H)
        a, _ = whole.blur(img.copy(), eff, None)
        b, known = part.blur(img.copy(), eff, Flat(grey, (y0, y1, x0, x1)))
        assert np.array_equal(a, b)
        assert np.array_equal(whole.add_noise(a, eff), part.add_noise(b, eff, None, known))


def test_blend_of_an_anti_aliased_panel_is_blend_linear() -> None:
    """The edge pixels mixed in one row give ``cv2.blendLinear``'s values over the whole part."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        h, w = (int(v) for v in rng.integers(8, 240, 2))
        alpha = np.zeros((h, w), dtype=np.uint8)
        corners = rng.uniform(-4.0, 4.0, (4, 2)) + np.array([[0, 0], [w, 0], [w, h], [0, h]])
        cv2.fillConvexPoly(alpha, fixed_point(corners), 255, cv2.LINE_AA, 4)
        big = rng.integers(0, 256, (h + 11, w + 5, 3), dtype=np.uint8)
        src = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        expected, got = big.copy(), big.copy()
        a = alpha.astype(np.float32) * np.float32(1.0 / 255.0)
        view = expected[6 : 6 + h, 2 : 2 + w]
        view[...] = cv2.blendLinear(src, view.copy(), a, 1.0 - a)
        blend(got[6 : 6 + h, 2 : 2 + w], src, alpha)
        assert np.array_equal(expected, got)


def test_a_short_column_keeps_its_known_facts() -> None:
    """A relaying follower decodes the frames its control steps or its screen's publications use;
    a 2-robot column is :func:`simulate`'s pair."""
    sc = builtin_scenarios()["straight"].with_(duration=1.0)
    logs = simulate_column(sc, 2, seed=1001, column=DESIGNS["leader"])
    plain = simulate_column(sc, 2, seed=1001, column=DESIGNS["predecessor"])
    stamps = [[f["t"] for f in log.frames] for log in logs]
    used = [[f["t"] for f in log.frames] for log in plain]  # the frames the control steps use
    # the last follower has no one behind it to relay to: the frames its control uses
    assert stamps[1] == used[1]
    # the first: those too, and the newest before each of its screen's 20 publications a second
    assert set(used[0]) < set(stamps[0])
    assert 20 <= len(stamps[0]) < 31  # of 31 frames at 30 fps, t = 0 included
    pair = simulate(sc, seed=1001)
    column = simulate_column(sc, 1, seed=1001, column=DESIGNS["predecessor"])[0]
    assert len(pair.frames) < 31  # the pair decodes only the frames its control steps use
    assert len(simulate_column(sc, 2, seed=1001, column=DESIGNS["leader"], all_frames=True)[0].frames) == 31
    names = pair.rows[0].keys()
    for a, b in zip(pair.rows, column.rows, strict=True):
        assert np.array_equal([a[k] for k in names], [b[k] for k in names], equal_nan=True)


def test_a_relaying_column_brakes_as_if_every_follower_decoded_every_frame() -> None:
    """Decoding only the frames a control step or a publication uses changes no braking by 2 mm."""
    from oisac.experiments.column import ColumnCase, column_summary
    from oisac.experiments.formation import braking_scenario

    case = ColumnCase("braking, 4 robots", braking_scenario(0.3), 3, braking=True)
    column = DESIGNS["leader"]
    few = column_summary(case, simulate_column(case.scenario, 3, seed=2, column=column))
    every = column_summary(case, simulate_column(case.scenario, 3, seed=2, column=column, all_frames=True))
    for a, b in zip(few["followers"], every["followers"], strict=True):
        assert a["braking_m"] == pytest.approx(b["braking_m"], abs=0.002)
        assert a["min_gap_m"] == pytest.approx(b["min_gap_m"], abs=0.002)
