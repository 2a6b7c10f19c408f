"""Relative pose from the four marker centres: paper closed form and planar least squares."""

import math

import numpy as np
import pytest

from oisac.errors import InputError
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Mode, Packet
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose, screen_points_camera
from oisac.sensing.pose import PoseEstimate, estimate_pose, pose_paper, pose_planar
from oisac.sim.camera_model import CameraEffects, CameraModel

K = CameraIntrinsics.default()
MOUNT = Mount()
LAYOUTS = {"paper": ScreenLayout.paper(), "default": ScreenLayout()}
METHODS = [pose_paper, pose_planar]
# (x, y, gamma in deg) of the leader in F: 0.5..3 m, lateral offsets, view angles to +-60 deg
POSES = [
    (0.8, 0.0, 0.0),
    (0.8, 0.05, 30.0),
    (1.3, -0.1, -45.0),
    (1.5, 0.2, 60.0),
    (2.0, -0.25, -60.0),
    (3.3, 0.4, 15.0),
    (3.0, -0.5, -20.0),
]


def _project(pose: RelativePose, layout: ScreenLayout) -> np.ndarray:
    return K.project(screen_points_camera(pose, layout, MOUNT, layout.marker_centres_px))


@pytest.mark.parametrize("layout", LAYOUTS.values(), ids=LAYOUTS.keys())
@pytest.mark.parametrize("x, y, gamma_deg", POSES)
@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
def test_exact_recovery_from_noise_free_points(method, layout, x, y, gamma_deg):
    true = RelativePose(x, y, math.radians(gamma_deg))
    pts = _project(true, layout)
    cam = screen_points_camera(true, layout, MOUNT, layout.marker_centres_px)
    assert 0.5 <= cam[:, 2].mean() <= 3.1  # the screen is 0.5..3 m from the camera
    est = method(pts, K, layout, MOUNT)
    assert isinstance(est, PoseEstimate)
    np.testing.assert_allclose(est.pose.as_array(), true.as_array(), rtol=0, atol=1e-9)
    assert est.reprojection_rms_px < 1e-9
    assert est.method == method.__name__.removeprefix("pose_")


def test_paper_formula_terms_match_the_true_camera_coordinates():
    """The closed form's z_A, z_B, x_A, x_B are the camera coordinates of A and B (noise-free)."""
    layout = LAYOUTS["paper"]
    true = RelativePose.from_screen_distance(1.2, math.radians(35))
    cam = screen_points_camera(true, layout, MOUNT, layout.marker_centres_px)
    (m_a, n_a), (m_b, n_b), (_, n_c), _ = _project(true, layout)
    ma, mb, na, nb = m_a - K.cx, m_b - K.cx, n_a - K.cy, n_b - K.cy
    z_a = K.fy * layout.l2_m / (n_c - n_a)
    z_b = K.fy * layout.l2_m * na / ((n_c - n_a) * nb)
    x_a = K.fy * layout.l2_m * ma / (K.fx * (n_c - n_a))
    x_b = K.fy * layout.l2_m * mb * na / (K.fx * (n_c - n_a) * nb)
    np.testing.assert_allclose([z_a, x_a, z_b, x_b], [cam[0, 2], cam[0, 0], cam[1, 2], cam[1, 0]], atol=1e-12)
    sin_g, cos_g = (z_b - z_a) / layout.l1_m, (x_b - x_a) / layout.l1_m
    np.testing.assert_allclose([sin_g, cos_g], [math.sin(true.gamma), math.cos(true.gamma)], atol=1e-12)


def test_planar_covariance_of_noise_free_points_is_the_first_order_one():
    layout = LAYOUTS["default"]
    true = RelativePose.from_screen_distance(1.5, math.radians(30))
    est = pose_planar(_project(true, layout), K, layout, MOUNT, pixel_sigma=0.5)
    assert est is not None and est.covariance is not None
    # numeric Jacobian of the projection, independent of the module's analytic one
    jac = np.empty((8, 3))
    for i in range(3):
        dp = np.zeros(3)
        dp[i] = 1e-6
        hi = _project(RelativePose(*(true.as_array() + dp)), layout).ravel()
        lo = _project(RelativePose(*(true.as_array() - dp)), layout).ravel()
        jac[:, i] = (hi - lo) / 2e-6
    np.testing.assert_allclose(est.covariance, 0.25 * np.linalg.inv(jac.T @ jac), rtol=1e-5)
    assert pose_paper(_project(true, layout), K, layout, MOUNT).covariance is None


@pytest.fixture(scope="module")
def noisy_trials():
    """500 seeded trials at 1.5 m, gamma = 30 deg, sigma = 0.3 px: errors of both methods."""
    layout, sigma = LAYOUTS["default"], 0.3
    true = RelativePose.from_screen_distance(1.5, math.radians(30))
    pts = _project(true, layout)
    rng = np.random.default_rng(20240601)
    err = {"paper": [], "planar": []}
    covs = []
    for _ in range(500):
        obs = pts + rng.normal(0.0, sigma, pts.shape)
        paper = pose_paper(obs, K, layout, MOUNT)
        planar = pose_planar(obs, K, layout, MOUNT, pixel_sigma=sigma)
        assert paper is not None and planar is not None
        err["paper"].append(paper.pose.as_array() - true.as_array())
        err["planar"].append(planar.pose.as_array() - true.as_array())
        covs.append(planar.covariance)
    return {k: np.array(v) for k, v in err.items()}, np.array(covs)


def test_planar_is_more_accurate_than_paper_under_noise(noisy_trials):
    err, _ = noisy_trials
    rms = {k: np.sqrt(np.mean(v**2, axis=0)) for k, v in err.items()}
    assert rms["planar"][0] < rms["paper"][0]  # x
    assert rms["planar"][2] < 0.5 * rms["paper"][2]  # gamma: the paper's L1 baseline is in depth
    assert rms["planar"][1] < rms["paper"][1]  # y


def test_planar_covariance_is_calibrated(noisy_trials):
    err, covs = noisy_trials
    e = err["planar"]
    empirical = np.cov(e.T)
    predicted = covs.mean(axis=0)
    np.testing.assert_allclose(np.diag(empirical), np.diag(predicted), rtol=0.3)
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(covs), e)
    assert 2.4 <= nees.mean() <= 3.6  # chi-square, 3 dof


def test_end_to_end_rendered_frame_to_pose():
    rng = np.random.default_rng(7)
    tx = FrameRenderer(mode=Mode.DEFAULT)
    cam = CameraModel(rng, layout=tx.layout)
    true = RelativePose.from_screen_distance(1.0, math.radians(20))
    clean = CameraEffects(defocus_sigma_px=0.4, noise_sigma=0.0, jpeg_quality=None)
    shot = cam.capture(tx.render(Packet(v=0.3, omega=-0.1, seq=42)), true, clean)
    rx = Receiver(mode=Mode.DEFAULT).receive(shot.image)
    assert rx.points is not None
    est = pose_planar(rx.points, cam.intrinsics, tx.layout, cam.mount)
    assert est is not None
    dx, dy, dg = est.pose.as_array() - true.as_array()
    assert math.hypot(dx, dy) < 0.01
    assert abs(math.degrees(dg)) < 0.5
    assert est.reprojection_rms_px < 0.5


@pytest.mark.parametrize("distance", [2.0, 3.0])
def test_planar_converges_head_on_at_long_range(distance):
    """Near gamma = 0 at range, plain Gauss-Newton oscillates; the fit must still converge."""
    layout = LAYOUTS["default"]
    true = RelativePose.from_screen_distance(distance, 0.0)
    pts = _project(true, layout)
    rng = np.random.default_rng(int(distance * 100))
    for _ in range(100):
        obs = pts + rng.normal(0.0, 0.3, pts.shape)
        planar = pose_planar(obs, K, layout, MOUNT)
        assert planar is not None
        assert planar.reprojection_rms_px <= pose_paper(obs, K, layout, MOUNT).reprojection_rms_px + 1e-12


def test_estimate_pose_dispatches():
    layout = LAYOUTS["default"]
    true = RelativePose(1.2, 0.1, 0.3)
    pts = _project(true, layout)
    assert estimate_pose(pts, K, layout, MOUNT).method == "planar"
    assert estimate_pose(pts, K, layout, MOUNT, method="paper").method == "paper"
    est = estimate_pose(pts, K, layout, MOUNT, pixel_sigma=1.0, initial=RelativePose(1.0, 0.0, 0.0))
    np.testing.assert_allclose(est.pose.as_array(), true.as_array(), atol=1e-9)
    with pytest.raises(InputError, match="method"):
        estimate_pose(pts, K, layout, MOUNT, method="pnp")
    with pytest.raises(InputError, match="pixel_sigma"):
        estimate_pose(pts, K, layout, MOUNT, method="paper", pixel_sigma=1.0)
    with pytest.raises(InputError, match="bogus"):
        estimate_pose(pts, K, layout, MOUNT, bogus=1)


def test_planar_converges_from_poor_starts():
    layout = LAYOUTS["default"]
    true = RelativePose(2.0, -0.3, math.radians(-50))
    pts = _project(true, layout)
    for start in (RelativePose(1.0, 0.0, 0.0), RelativePose(3.0, 0.5, 0.8)):
        est = pose_planar(pts, K, layout, MOUNT, initial=start)
        assert est is not None
        np.testing.assert_allclose(est.pose.as_array(), true.as_array(), atol=1e-9)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((3, 2)),
        np.zeros((4, 3)),
        np.zeros(8),
        [[1, 2], [3, 4], [5, 6], [7]],
        np.array([["a", "b"]] * 4),
        np.full((4, 2), 1 + 1j),
        np.ones((4, 2), dtype=bool),
        None,
    ],
    ids=["3x2", "4x3", "flat", "ragged", "strings", "complex", "bool", "none"],
)
@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
def test_bad_shapes_and_dtypes_raise(method, bad):
    with pytest.raises(InputError, match="points_px"):
        method(bad, K, LAYOUTS["default"], MOUNT)


@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_points_raise(method, value):
    pts = _project(RelativePose(1.0, 0.0, 0.0), LAYOUTS["default"])
    pts[2, 1] = value
    with pytest.raises(InputError, match="finite"):
        method(pts, K, LAYOUTS["default"], MOUNT)


@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
def test_wrong_order_gives_none(method):
    layout = LAYOUTS["default"]
    pts = _project(RelativePose(1.2, 0.1, 0.2), layout)
    assert method(pts[[2, 3, 0, 1]], K, layout, MOUNT) is None  # C above A (upside down)
    same_row = pts.copy()
    same_row[2, 1] = same_row[0, 1]
    assert method(same_row, K, layout, MOUNT) is None  # n_C == n_A


def test_planar_rejects_mirrored_points():
    layout = LAYOUTS["default"]
    pts = _project(RelativePose(1.2, 0.1, 0.2), layout)
    assert pose_planar(pts[[1, 0, 3, 2]], K, layout, MOUNT) is None  # B left of A: seen from behind


def test_paper_degenerate_principal_row():
    layout = LAYOUTS["default"]
    pts = _project(RelativePose(1.2, 0.0, 0.0), layout)
    pts[1, 1] = K.cy  # ~n_B == 0
    assert pose_paper(pts, K, layout, MOUNT) is None
    pts[1, 1] = K.cy + 5.0  # B below the principal row: z_B < 0
    assert pose_paper(pts, K, layout, MOUNT) is None


def test_other_bad_arguments_raise():
    layout = LAYOUTS["default"]
    pts = _project(RelativePose(1.0, 0.0, 0.0), layout)
    for sigma in (0.0, -1.0, math.nan, math.inf, True, "0.3"):
        with pytest.raises(InputError, match="pixel_sigma"):
            pose_planar(pts, K, layout, MOUNT, pixel_sigma=sigma)
    with pytest.raises(InputError, match="initial"):
        pose_planar(pts, K, layout, MOUNT, initial=(1.0, 0.0, 0.0))
    with pytest.raises(InputError, match="CameraIntrinsics"):
        pose_paper(pts, K.matrix, layout, MOUNT)
    with pytest.raises(InputError, match="ScreenLayout"):
        pose_planar(pts, K, None, MOUNT)
    with pytest.raises(InputError, match="Mount"):
        pose_planar(pts, K, layout, (0.275, -0.017))
