"""A screen completed from one edge: markers whose centre merged with their ring, found by their pattern."""

import math

import cv2
import numpy as np
import pytest

from oisac.errors import InputError
from oisac.estimation.track import LeaderTrack, TrackParams
from oisac.link.completion import locate_marker, turned
from oisac.link.packet import Packet
from oisac.link.params import DetectorParams
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

TX = FrameRenderer()
LAY = TX.layout
SENT = Packet(0.21, 0.07, 1717)
SCREEN = TX.render(SENT)
OFF = DetectorParams(max_completions=0)
TOL_V, TOL_W = 0.6 / 1023 + 1e-9, 0.2 / 1023 + 1e-9


def _same(p: Packet | None) -> bool:
    return (
        p is not None
        and abs(p.v - SENT.v) <= TOL_V
        and abs(p.omega - SENT.omega) <= TOL_W
        and p.seq == SENT.seq
    )


def _broken(markers: tuple[int, ...]) -> np.ndarray:
    """The screen with a one-module gap cut through the black ring of each marker, centre to ring.

    The centre then joins the outer ring: the marker is no longer three levels deep, as blur
    or glare leaves a far marker seen obliquely.
    """
    screen = SCREEN.copy()
    mx, my = LAY.module_x_px, LAY.module_y_px
    for k in markers:
        cx, cy = LAY.marker_centres_px[k]
        # from the centre rightwards through the black ring, one module high
        screen[round(cy - my / 2) : round(cy + my / 2), round(cx) : round(cx + 2.5 * mx)] = 255
    return screen


def _shot(screen: np.ndarray, distance: float, angle: float, seed: int = 3):
    cam = CameraModel(np.random.default_rng(seed), layout=LAY)
    return cam.capture(
        screen, RelativePose.from_screen_distance(distance, math.radians(angle)), CameraEffects()
    )


@pytest.mark.parametrize("broken", [(3,), (1, 3), (0, 2)], ids=["D", "B and D", "A and C"])
@pytest.mark.parametrize(("distance", "angle"), [(0.8, 0.0), (1.0, 30.0), (1.0, -40.0), (1.3, 45.0)])
def test_a_screen_whose_markers_broke_is_completed_from_its_other_edge(broken, distance, angle):
    shot = _shot(_broken(broken), distance, angle)
    assert Receiver(params=OFF).receive(shot.image).status == "no_markers"  # the gap is real
    r = Receiver().receive(shot.image)
    assert _same(r.packet)
    assert r.points is not None
    # the unbroken markers' ring fits, the broken ones' pattern: to within a pixel and a half
    assert np.abs(r.points - shot.points).max() < 1.5
    assert r.counters["completions"] >= 1


def test_an_intact_screen_is_never_completed():
    shot = _shot(SCREEN, 1.0, 30.0)
    r = Receiver().receive(shot.image)
    assert _same(r.packet)
    assert "completions" not in r.counters


def test_a_filled_marker_is_not_taken_for_one():
    screen = SCREEN.copy()
    cx, cy = LAY.marker_centres_px[3]
    hw, hh = LAY.marker_w_px / 2 - LAY.module_x_px, LAY.marker_h_px / 2 - LAY.module_y_px
    screen[round(cy - hh) : round(cy + hh), round(cx - hw) : round(cx + hw)] = 255  # a white square
    for angle in (0.0, 25.0, -35.0):
        r = Receiver().receive(_shot(screen, 1.0, angle).image)
        assert r.status == "no_markers"
        assert r.counters["completions"] >= 1  # the edge B-D was tried, and refused


def _marker_image(scale: float, offset: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """A marker of ``scale`` px a module in black, at ``offset`` px from (40, 40); its affine map."""
    m = LAY.marker_modules
    big = np.zeros((8 * 16, 8 * 16), np.uint8)
    grid = np.zeros((8, 8), np.uint8)
    grid[1:7, 1:7], grid[2:6, 2:6], grid[3:5, 3:5] = 255, 0, 255
    big[:] = np.kron(grid, np.ones((16, 16), np.uint8))
    # screen pixels (module_x, module_y a module) -> image: the marker's centre at 40 + offset
    ax, ay = scale / LAY.module_x_px, scale / LAY.module_y_px
    cx, cy = LAY.marker_centres_px[1]
    affine = np.array([[ax, 0.0, 40 + offset[0] - ax * cx], [0.0, ay, 40 + offset[1] - ay * cy]])
    # draw it: template pixels (16 a module, centre at 64) -> image
    s = scale / 16
    warp = np.array([[s, 0.0, 40 + offset[0] - 64 * s], [0.0, s, 40 + offset[1] - 64 * s]])
    image = cv2.warpAffine(big, warp, (80, 80), flags=cv2.INTER_AREA)
    image = cv2.GaussianBlur(image, (0, 0), 0.8)
    assert m == 6
    return image, affine


@pytest.mark.parametrize("offset", [(0.0, 0.0), (3.3, -1.7), (-4.6, 2.2)])
def test_locate_marker_finds_a_marker_to_a_tenth_of_a_module(offset):
    scale = 5.0  # px a module
    image, affine = _marker_image(scale, offset)
    h = np.vstack([affine, [0.0, 0.0, 1.0]])
    module = np.array([LAY.module_x_px, LAY.module_y_px])
    # predicted where the marker would be without the offset
    guess = LAY.marker_centres_px[1] - np.array(offset) / scale * module
    shift, score = locate_marker(image, h, guess, module, LAY.marker_modules, 8, 2.0)
    found = (guess + shift - LAY.marker_centres_px[1]) / module  # modules from the truth
    assert np.abs(found).max() < 0.1
    assert score > 0.8  # blurred by 0.8 px against 5 px modules


def test_turned_puts_the_other_edge_where_a_pinhole_sees_a_turned_panel():
    # a pinhole camera (f = 500 px) 1 m in front of a panel turned about its left edge by 40 deg
    f, depth, theta = 500.0, 1.0, math.radians(40.0)
    metres = LAY.pitch_x_m  # screen px -> m
    cx0 = LAY.marker_centres_px[0, 0]

    def project(pts: np.ndarray) -> np.ndarray:
        x = (pts[:, 0] - cx0) * metres
        y = (pts[:, 1] - LAY.height_px / 2) * LAY.pitch_y_m
        z = depth + x * math.sin(theta)
        return np.stack([f * x * math.cos(theta) / z + 320, f * y / z + 240], axis=1)

    # the affine map the left edge's corners give: exact at x = 0 (its Jacobian there)
    jac = np.array([[f * metres * math.cos(theta) / depth, 0.0], [0.0, f * LAY.pitch_y_m / depth]])
    origin = np.array([cx0, LAY.height_px / 2])
    affine = np.hstack([jac, (project(origin[None])[0] - jac @ origin)[:, None]])
    far = LAY.marker_centres_px[[1, 3]]
    z_far = depth + (far[0, 0] - cx0) * metres * math.sin(theta)
    h = turned(affine, LAY, (0, 2), depth / z_far)
    got = cv2.perspectiveTransform(far[None].astype(np.float64), h)[0]
    # exact in x; in y the turn about the edge's middle row, the panel's own middle here
    assert np.abs(got - project(far)).max() < 0.5
    # at ratio 1 it is the affine map
    h1 = turned(affine, LAY, (0, 2), 1.0)
    assert np.allclose(
        cv2.perspectiveTransform(far[None].astype(np.float64), h1)[0], far @ jac.T + affine[:, 2]
    )


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_completions", -1),
        ("max_completions", 1.5),
        ("completion_ratios", ()),
        ("completion_ratios", (0.8, -1.0)),
        ("completion_sampling", 1),
        ("completion_search", 0.0),
        ("completion_match", 1.5),
        ("completion_stripe_score", -0.1),
        ("completion_fit", 0.0),
        ("completion_reach", 0.0),
    ],
)
def test_completion_values_are_checked(field, value):
    with pytest.raises(InputError, match=f"DetectorParams.{field}"):
        DetectorParams(**{field: value})


def test_the_gate_refuses_a_screen_farther_than_the_leader_could_have_got():
    # no claims: the leader may have driven anywhere within v_max (0.6 m/s) of its last pose
    track = LeaderTrack(TrackParams())
    rel = np.array([1.0, 0.0, 0.0])
    track.add(0.0, np.array([1.0, 0.0, 0.0]), rel, None)
    prm = track.params
    noise = math.hypot(*np.hypot(prm.pose_sigma(rel)[:2], prm.pose_sigma(rel)[:2]))
    reach = prm.v_max * 1.0 + math.sqrt(prm.gate_nis) * noise  # after 1 s
    inside = track.pose_residual(1.0, np.array([1.0 + reach - 0.01, 0.0, 0.0]), rel)
    assert inside < prm.gate_nis  # the NIS alone: (0.65 / 0.61)^2, about 1.1
    assert track.pose_residual(1.0, np.array([1.0 + reach + 0.01, 0.0, 0.0]), rel) == math.inf
    assert track.pose_residual(1.0, np.array([1.0, 0.8, 0.0]), rel) == math.inf  # 0.8 m aside
