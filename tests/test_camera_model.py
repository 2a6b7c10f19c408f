"""Tests of the simulated camera (oisac.sim.camera_model) and its backgrounds."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from oisac.errors import InputError
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Packet
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose, viewing_angle
from oisac.sim.backgrounds import BackgroundBank
from oisac.sim.camera_model import CameraEffects, CameraFrame, CameraModel

CLEAN = CameraEffects(defocus_sigma_px=0.0, noise_sigma=0.0, jpeg_quality=None)
LAYOUT = ScreenLayout()
F = 500.0


@pytest.fixture(scope="module")
def screen() -> np.ndarray:
    return FrameRenderer().render(Packet(0.3, 0.1, 5))


@pytest.fixture(scope="module")
def bank() -> BackgroundBank:
    return BackgroundBank(np.random.default_rng(7), count=4, photos=[], distractor_fraction=1.0)


def pinhole(gamma: float, distance: float = 1.0) -> np.ndarray:
    """Closed-form pixels of A, B, C, D with O on the optical axis at ``distance``.

    A marker at (u right, w up) on the panel, metres from O, sits at camera
    (u cos g, -w, distance + u sin g).
    """
    half_l1, half_l2 = LAYOUT.l1_m / 2, LAYOUT.l2_m / 2
    out = []
    for u, w in ((-half_l1, half_l2), (half_l1, half_l2), (-half_l1, -half_l2), (half_l1, -half_l2)):
        z = distance + u * math.sin(gamma)
        out.append([320.0 + F * u * math.cos(gamma) / z, 240.0 - F * w / z])
    return np.array(out)


def capture(screen: np.ndarray, pose: RelativePose, seed: int = 0, **kw: object) -> CameraFrame:
    return CameraModel(np.random.default_rng(seed)).capture(screen, pose, **kw)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ geometry


def test_points_fronto_parallel_closed_form(screen: np.ndarray) -> None:
    frame = capture(screen, RelativePose.from_screen_distance(1.0, 0.0), effects=CLEAN)
    assert frame.points.shape == (4, 2) and frame.points.dtype == np.float64
    np.testing.assert_allclose(frame.points, pinhole(0.0), atol=1e-6, rtol=0)
    # A's u = 320 - fx * (L1/2) / z, v = 240 - fy * (L2/2) / z
    assert frame.points[0, 0] == pytest.approx(320 - F * LAYOUT.l1_m / 2, abs=1e-6)
    assert frame.points[0, 1] == pytest.approx(240 - F * LAYOUT.l2_m / 2, abs=1e-6)
    assert frame.screen_in_view
    # the homography maps the marker centres to the same (ideal = raw) points
    h = frame.homography
    pts = cv2.perspectiveTransform(LAYOUT.marker_centres_px.reshape(-1, 1, 2), h).reshape(-1, 2)
    np.testing.assert_allclose(pts, frame.points, atol=1e-6)


@pytest.mark.parametrize("deg", [30.0, -30.0])
def test_points_oblique_match_closed_form_and_paper_pose(screen: np.ndarray, deg: float) -> None:
    gamma = math.radians(deg)
    pose = RelativePose.from_screen_distance(1.0, gamma)
    p = capture(screen, pose, effects=CLEAN).points
    np.testing.assert_allclose(p, pinhole(gamma), atol=1e-6, rtol=0)
    left, right = p[2, 1] - p[0, 1], p[3, 1] - p[1, 1]  # n_C - n_A, n_D - n_B
    # paper: sin(gamma) = (z_B - z_A) / L1, so for gamma > 0 the right markers B, D are farther
    if gamma > 0:
        assert right < left
    else:
        assert left < right
    # the paper's closed form recovers the pose exactly from the true points
    n_a, n_b = p[0, 1] - 240, p[1, 1] - 240
    m_a, m_b = p[0, 0] - 320, p[1, 0] - 320
    z_a = F * LAYOUT.l2_m / left
    z_b = F * LAYOUT.l2_m * n_a / (left * n_b)
    assert (z_b - z_a) / LAYOUT.l1_m == pytest.approx(math.sin(gamma), abs=1e-9)
    x_o = 0.5 * (m_a * z_a + m_b * z_b) / F
    mount = Mount()
    assert 0.5 * (z_a + z_b) + mount.d_f + mount.d_l * math.cos(gamma) == pytest.approx(pose.x)
    assert -x_o + mount.d_l * math.sin(gamma) == pytest.approx(pose.y, abs=1e-9)


@pytest.mark.parametrize("deg", [0.0, 25.0])
def test_rendered_squares_land_on_projected_centres(deg: float) -> None:
    """Sub-pixel registration: a small white square's centroid is its projected centre."""
    screen = np.zeros((LAYOUT.height_px, LAYOUT.width_px), np.uint8)
    rects = [(300, 200, 420, 290), (1501, 137, 1611, 219), (877, 611, 1000, 703), (150, 800, 260, 911)]
    for x0, y0, x1, y1 in rects:
        screen[y0:y1, x0:x1] = 255
    centres = np.array([[(x0 + x1) / 2, (y0 + y1) / 2] for x0, y0, x1, y1 in rects])
    model = CameraModel(np.random.default_rng(0))
    pose = RelativePose(x=1.123 + 0.258, y=0.0371, gamma=math.radians(deg))
    # a 1 px defocus keeps the image band-limited, so a sampled centroid is unbiased
    eff = CameraEffects(defocus_sigma_px=1.0, noise_sigma=0.0, jpeg_quality=None, black_level=0.0)
    frame = model.capture(screen, pose, effects=eff, background=np.zeros((480, 640, 3), np.uint8))
    # the green gain is 1; subtract the panel's black (lifted when seen obliquely)
    pedestal = np.rint(eff.response(viewing_angle(pose, Mount()))[0])
    grey = frame.image[..., 1].astype(np.float64) - pedestal
    for (x0, y0, x1, y1), (cx, cy) in zip(rects, model.project(pose, centres), strict=True):
        # under perspective the image-area centroid is slightly off the projected centre
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
        mom = cv2.moments(model.project(pose, corners).astype(np.float32))
        truth = np.array([mom["m10"], mom["m01"]]) / mom["m00"]
        assert np.abs(truth - [cx, cy]).max() < (1e-4 if deg == 0 else 0.05)
        u, v = round(cx), round(cy)
        win = grey[v - 9 : v + 10, u - 9 : u + 10]
        ys, xs = np.mgrid[v - 9 : v + 10, u - 9 : u + 10]
        centroid = np.array([(win * xs).sum(), (win * ys).sum()]) / win.sum()
        np.testing.assert_allclose(centroid, truth, atol=0.03 if deg == 0 else 0.06)


def test_clean_capture_levels_at_marker(screen: np.ndarray) -> None:
    eff = CameraEffects(defocus_sigma_px=0.0, noise_sigma=0.0, jpeg_quality=None)
    frame = capture(screen, RelativePose.from_screen_distance(0.8, 0.0), effects=eff)
    mx, my = LAYOUT.module_x_px, LAYOUT.module_y_px
    for centre in LAYOUT.marker_centres_px:
        probes = centre + np.array([[0.0, 0.0], [1.5 * mx, 0.0], [0.0, -1.5 * my]])
        px = cv2.perspectiveTransform(probes.reshape(-1, 1, 2), frame.homography).reshape(-1, 2)
        (u0, v0), *ring = np.rint(px).astype(int)
        assert frame.image[v0, u0].min() >= eff.white_level - 10
        for u, v in ring:
            assert frame.image[v, u].max() <= eff.black_level + 10


def test_oblique_response_keeps_contrast() -> None:
    eff = CameraEffects()
    normal, sixty = eff.response(0.0), eff.response(math.radians(60))
    assert normal[0] == pytest.approx(eff.black_level) and normal[255] == pytest.approx(eff.white_level)
    ratio = (sixty[255] - sixty[0]) / (normal[255] - normal[0])
    assert 0.55 <= ratio < 1.0
    assert np.all(np.diff(sixty) >= 0)
    flat = CameraEffects(oblique=False).response(math.radians(60))
    np.testing.assert_allclose(flat, normal)


def test_distorted_points_and_image(screen: np.ndarray) -> None:
    k = CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0, (-0.3, 0.1, 0.0, 0.0, 0.0))
    model = CameraModel(np.random.default_rng(1), intrinsics=k)
    pose = RelativePose.from_screen_distance(0.6, math.radians(15))
    frame = model.capture(screen, pose, effects=CLEAN, background=np.zeros((480, 640, 3), np.uint8))
    ideal = pinhole(math.radians(15), 0.6)
    np.testing.assert_allclose(frame.points, k.distort_points(ideal), atol=1e-6)
    assert np.abs(frame.points - ideal).max() > 1.0  # the distortion is not negligible here
    grey = frame.image[..., 1].astype(np.float64)
    for cx, cy in frame.points:
        u, v = round(cx), round(cy)
        assert grey[v, u] >= CLEAN.white_level - 15
        win = np.clip(grey[v - 10 : v + 11, u - 10 : u + 11] - 60.0, 0, None)  # to mid-ring
        ys, xs = np.mgrid[v - 10 : v + 11, u - 10 : u + 11]
        centroid = np.array([(win * xs).sum(), (win * ys).sum()]) / win.sum()
        np.testing.assert_allclose(centroid, [cx, cy], atol=0.35)


# ------------------------------------------------------------------------------ visibility


def test_screen_in_view_flags(screen: np.ndarray) -> None:
    model = CameraModel(np.random.default_rng(0))
    assert model.capture(screen, RelativePose.from_screen_distance(1.2, 0.5)).screen_in_view
    assert not model.capture(screen, RelativePose(x=1.3, y=1.0, gamma=0.0)).screen_in_view
    assert not model.capture(screen, RelativePose(x=1.3, y=0.55, gamma=0.0)).screen_in_view  # partly
    assert not model.capture(screen, RelativePose.from_screen_distance(0.15, 0.0)).screen_in_view
    back = model.capture(screen, RelativePose(x=1.0, y=0.0, gamma=math.pi))  # sees the back
    assert not back.screen_in_view


@pytest.mark.parametrize(
    "pose", [RelativePose(x=-1.0, y=0.0, gamma=0.0), RelativePose(x=0.2, y=0.0, gamma=0.0)]
)
def test_screen_behind_camera_shows_background_only(screen: np.ndarray, pose: RelativePose) -> None:
    bg = np.random.default_rng(3).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    frame = capture(screen, pose, effects=CLEAN, background=bg)
    assert not frame.screen_in_view
    np.testing.assert_array_equal(frame.image, bg)
    assert np.all(np.isnan(frame.points))


def test_screen_straddling_camera_plane_is_clipped(screen: np.ndarray) -> None:
    pose = RelativePose.from_screen_distance(0.05, math.radians(75))
    frame = capture(screen, pose, effects=CLEAN)
    assert not frame.screen_in_view
    assert frame.image.shape == (480, 640, 3)


# ------------------------------------------------------------------------------ randomness


def test_same_seed_same_image_different_seed_different(screen: np.ndarray, bank: BackgroundBank) -> None:
    pose = RelativePose.from_screen_distance(1.0, math.radians(20))
    effects = CameraEffects(motion_blur_px=1.5, motion_blur_angle=0.7)
    images = []
    for seed in (5, 5, 6):
        model = CameraModel(np.random.default_rng(seed), backgrounds=bank)
        images.append([model.capture(screen, pose, effects).image for _ in range(2)])
    for a, b in zip(images[0], images[1], strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(images[0][0], images[2][0])
    assert not np.array_equal(images[0][0], images[0][1])  # noise differs frame to frame


def test_randomised_effects() -> None:
    a = CameraEffects.randomised(np.random.default_rng(1))
    assert a == CameraEffects.randomised(np.random.default_rng(1))
    assert a != CameraEffects.randomised(np.random.default_rng(2))
    for e in (CameraEffects.randomised(np.random.default_rng(s)) for s in range(50)):
        assert 0.3 <= e.defocus_sigma_px <= 1.1 and 0 <= e.motion_blur_px <= 3
        assert 1 <= e.noise_sigma <= 4 and e.jpeg_quality is not None and 70 <= e.jpeg_quality <= 95
        assert 15 <= e.black_level <= 40 and 190 <= e.white_level <= 245


def test_default_effects_frame_is_plausible(screen: np.ndarray) -> None:
    model = CameraModel(np.random.default_rng(0))
    frame = model.capture(
        screen,
        RelativePose.from_screen_distance(1.0, 0.3),
        CameraEffects.randomised(np.random.default_rng(0)),
    )
    assert frame.image.shape == (480, 640, 3) and frame.image.dtype == np.uint8
    assert frame.homography.shape == (3, 3)
    assert frame.screen_in_view


# ------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((1080, 1920, 3), np.uint8),
        np.zeros((1080, 1920), np.float32),
        np.zeros((540, 960), np.uint8),
        np.zeros((1920, 1080), np.uint8),
        [[0] * 1920] * 1080,
    ],
)
def test_bad_screen_raises(bad: object) -> None:
    model = CameraModel(np.random.default_rng(0))
    with pytest.raises(InputError, match="screen"):
        model.capture(bad, RelativePose.from_screen_distance(1.0))  # type: ignore[arg-type]


def test_bad_arguments_raise(screen: np.ndarray) -> None:
    model = CameraModel(np.random.default_rng(0))
    pose = RelativePose.from_screen_distance(1.0)
    with pytest.raises(InputError, match="background"):
        model.capture(screen, pose, background=np.zeros((480, 640), np.uint8))
    with pytest.raises(InputError, match="pose"):
        model.capture(screen, (1.0, 0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="rng"):
        CameraModel(0)  # type: ignore[arg-type]
    small = BackgroundBank(np.random.default_rng(0), size=(320, 240), count=1, photos=[])
    with pytest.raises(InputError, match="320x240"):
        CameraModel(np.random.default_rng(0), backgrounds=small)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("defocus_sigma_px", -0.1),
        ("motion_blur_px", 60.0),
        ("noise_sigma", float("nan")),
        ("jpeg_quality", 0),
        ("jpeg_quality", 101),
        ("jpeg_quality", 90.5),
        ("black_level", -1.0),
        ("white_level", 256.0),
        ("display_gamma", 0.0),
        ("bezel_m", 1.0),
        ("oblique", "yes"),
    ],
)
def test_bad_effects_raise_naming_field(field: str, value: object) -> None:
    with pytest.raises(InputError, match=f"CameraEffects.{field}"):
        CameraEffects(**{field: value})  # type: ignore[arg-type]


def test_white_below_black_raises() -> None:
    with pytest.raises(InputError, match="white_level"):
        CameraEffects(black_level=100.0, white_level=90.0)


# ------------------------------------------------------------------------------ backgrounds


def nested_square_candidates(img: np.ndarray) -> int:
    """Quadrilateral contours with a grandchild (white, black ring, white centre)."""
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    _, binary = cv2.threshold(grey, 128, 255, cv2.THRESH_BINARY)
    contours, hierarchy = cv2.findContours(binary, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return 0
    tree = hierarchy[0]
    count = 0
    for i, c in enumerate(contours):
        child = tree[i][2]
        if child < 0 or tree[child][2] < 0 or cv2.contourArea(c) < 100:
            continue
        approx = cv2.approxPolyDP(c, 0.05 * cv2.arcLength(c, True), True)
        count += len(approx) == 4
    return count


def test_backgrounds_deterministic_shape_and_distractors(bank: BackgroundBank) -> None:
    again = BackgroundBank(np.random.default_rng(7), count=4, photos=[], distractor_fraction=1.0)
    for a, b in zip(bank.images, again.images, strict=True):
        np.testing.assert_array_equal(a, b)
    s1, s2 = bank.sample(np.random.default_rng(3)), again.sample(np.random.default_rng(3))
    assert s1.shape == (480, 640, 3) and s1.dtype == np.uint8 and s1.flags.c_contiguous
    np.testing.assert_array_equal(s1, s2)
    assert not np.array_equal(s1, bank.sample(np.random.default_rng(4)))
    s1[:] = 0  # a sample is the caller's own copy
    assert bank.images[0].any()
    assert all(bank.has_distractors)
    for img in bank.images:
        assert nested_square_candidates(img) > 0


def test_backgrounds_photos_and_mix() -> None:
    bank = BackgroundBank(np.random.default_rng(2), size=(320, 240), count=6)  # matplotlib photos
    assert len(bank.images) == 6 and bank.images[0].shape == (240 + 64, 320 + 64, 3)
    assert sum(bank.has_distractors) == 3
    assert not any(np.array_equal(bank.images[0], im) for im in bank.images[1:])


def test_backgrounds_bad_photo_named(tmp_path: Path) -> None:
    bad = tmp_path / "not_a_photo.png"
    bad.write_bytes(b"this is not an image")
    with pytest.raises(InputError, match=r"not_a_photo\.png"):
        BackgroundBank(np.random.default_rng(0), count=1, photos=[bad])
    with pytest.raises(InputError, match=r"missing\.jpg"):
        BackgroundBank(np.random.default_rng(0), count=1, photos=["/nonexistent/missing.jpg"])
    with pytest.raises(InputError):
        BackgroundBank(np.random.default_rng(0), size=(8, 8))
    with pytest.raises(InputError):
        BackgroundBank(np.random.default_rng(0), distractor_fraction=2.0)
