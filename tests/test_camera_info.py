from __future__ import annotations

import numpy as np
import pytest

from oisac.errors import ConfigError, InputError
from oisac.sensing.camera import CameraIntrinsics, load_camera_info, save_camera_info

PLUMB_BOB = CameraIntrinsics(640, 480, 610.5, 612.25, 318.4, 243.1, dist=(-0.3, 0.1, 1e-3, -1e-3, 0.0))
RATIONAL = CameraIntrinsics(
    1280,
    720,
    900.0,
    901.5,
    640.2,
    359.8,
    dist=(0.12, -0.05, 2e-4, -3e-4, 0.01, 0.3, -0.02, 0.004),
    distortion_model="rational_polynomial",
)
EQUIDISTANT = CameraIntrinsics(
    800,
    600,
    280.0,
    281.0,
    401.0,
    299.5,
    dist=(0.05, -0.01, 0.002, -3e-4),
    distortion_model="equidistant",
)
CAMERAS = {
    "default": CameraIntrinsics.default(),
    "plumb_bob": PLUMB_BOB,
    "rational": RATIONAL,
    "equidistant": EQUIDISTANT,
    "tiny_coeffs": CameraIntrinsics(64, 48, 50.0, 50.0, 32.0, 24.0, dist=(1e-20, 0.0, 0.0, 0.0)),
}

# As written by ROS camera_calibration (ost.yaml), including its "0." float spelling.
CAMERA_CALIBRATION_YAML = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [ 628.25992,    0.     ,  318.49468,
            0.     ,  628.93872,  243.02338,
            0.     ,    0.     ,    1.     ]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.131430, -0.217853, 0.001426, -0.001035, 0.000000]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.000000, 0.000000, 0.000000, 0.000000, 1.000000, 0.000000, 0.000000, 0.000000, 1.000000]
projection_matrix:
  rows: 3
  cols: 4
  data: [ 640.37988,    0.     ,  318.57236,    0.     ,
            0.     ,  640.85852,  243.14093,    0.     ,
            0.     ,    0.     ,    1.     ,    0.     ]
"""

# As written by OpenCV's calibration sample (old "%YAML:1.0" directive, camelCase-free names).
OPENCV_SAMPLE_YAML = """\
%YAML:1.0
---
calibration_time: "Mon Jan  1 00:00:00 2024"
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.0e+02, 0., 6.4e+02, 0., 9.0e+02, 3.6e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.25, 0.07, 1.0e-03, -2.0e-03, 0. ]
avg_reprojection_error: 0.21
"""


def grid(cam: CameraIntrinsics, margin: float = 0.0, n: int = 15) -> np.ndarray:
    u, v = np.meshgrid(
        np.linspace(margin, cam.width - 1 - margin, n),
        np.linspace(margin, cam.height - 1 - margin, n),
    )
    return np.column_stack([u.ravel(), v.ravel()])


@pytest.mark.parametrize("name", sorted(CAMERAS))
@pytest.mark.parametrize("fmt,suffix", [("ros", ".yaml"), ("opencv", ".yaml"), ("opencv", ".xml")])
def test_round_trip(tmp_path, name: str, fmt: str, suffix: str) -> None:
    cam = CAMERAS[name]
    path = tmp_path / f"cam{suffix}"
    save_camera_info(cam, path, fmt=fmt, camera_name="front")  # type: ignore[arg-type]
    assert load_camera_info(path) == cam
    assert load_camera_info(str(path)) == cam


def test_ros_file_layout(tmp_path) -> None:
    path = tmp_path / "cam.yaml"
    save_camera_info(PLUMB_BOB, path, camera_name="front")
    text = path.read_text()
    for key in ("image_width", "camera_name: front", "rectification_matrix", "projection_matrix"):
        assert key in text
    assert not text.startswith("%YAML")


def test_opencv_file_layout(tmp_path) -> None:
    save_camera_info(RATIONAL, tmp_path / "a.yaml", fmt="opencv")
    save_camera_info(RATIONAL, tmp_path / "a.xml", fmt="opencv")
    assert "!!opencv-matrix" in (tmp_path / "a.yaml").read_text()
    assert (tmp_path / "a.xml").read_text().startswith("<?xml")


def test_empty_distortion_round_trip_keeps_empty(tmp_path) -> None:
    for fmt, name in (("ros", "a.yaml"), ("opencv", "b.yaml"), ("opencv", "c.xml")):
        save_camera_info(CameraIntrinsics.default(), tmp_path / name, fmt=fmt)  # type: ignore[arg-type]
        assert load_camera_info(tmp_path / name).dist == ()


def test_camera_calibration_yaml(tmp_path) -> None:
    path = tmp_path / "ost.yaml"
    path.write_text(CAMERA_CALIBRATION_YAML)
    cam = load_camera_info(path)
    assert (cam.width, cam.height) == (640, 480)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (628.25992, 628.93872, 318.49468, 243.02338)
    assert cam.dist == (0.131430, -0.217853, 0.001426, -0.001035, 0.0)
    assert cam.distortion_model == "plumb_bob"
    np.testing.assert_array_equal(cam.matrix[2], [0.0, 0.0, 1.0])


def test_opencv_calibration_sample_yaml(tmp_path) -> None:
    path = tmp_path / "out_camera_data.yml"
    path.write_text(OPENCV_SAMPLE_YAML)
    cam = load_camera_info(path)
    assert (cam.width, cam.height, cam.fx, cam.cy) == (1280, 720, 900.0, 360.0)
    assert cam.dist == (-0.25, 0.07, 1e-3, -2e-3, 0.0)
    assert cam.distortion_model == "plumb_bob"


def test_opencv_aliases_xml(tmp_path) -> None:
    path = tmp_path / "cam.xml"
    path.write_text(
        '<?xml version="1.0"?>\n<opencv_storage>\n<width>320</width><height>240</height>\n'
        '<cameraMatrix type_id="opencv-matrix"><rows>3</rows><cols>3</cols><dt>d</dt>\n'
        "<data>250. 0. 160. 0. 251. 120. 0. 0. 1.</data></cameraMatrix>\n"
        '<distCoeffs type_id="opencv-matrix"><rows>1</rows><cols>8</cols><dt>d</dt>\n'
        "<data>0.1 0.01 0. 0. 0. 0.2 0.02 0.</data></distCoeffs>\n</opencv_storage>\n"
    )
    cam = load_camera_info(path)
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (320, 240, 250, 251, 160, 120)
    assert cam.distortion_model == "rational_polynomial"
    assert len(cam.dist) == 8


def test_yaml_11_exponent_strings_are_numbers(tmp_path) -> None:
    # PyYAML reads "1e-3" (no dot) as a string; camera_info_manager can write such values.
    path = tmp_path / "cam.yaml"
    path.write_text(CAMERA_CALIBRATION_YAML.replace("-0.001035", "-1e-3").replace("0.001426", "1.5E-3"))
    assert load_camera_info(path).dist[2:4] == (1.5e-3, -1e-3)


@pytest.mark.parametrize("cam", [PLUMB_BOB, RATIONAL, EQUIDISTANT], ids=["pb", "rat", "equi"])
def test_distort_undistort_round_trip(cam: CameraIntrinsics) -> None:
    ideal = grid(cam, margin=20.0)
    raw = cam.distort_points(ideal)
    assert raw.shape == ideal.shape and raw.dtype == np.float64
    assert np.abs(raw - ideal).max() > 1.0  # the distortion is not a no-op
    np.testing.assert_allclose(cam.undistort_points(raw), ideal, rtol=0, atol=1e-6)


def test_undistort_distort_round_trip_realistic_plumb_bob() -> None:
    raw = grid(PLUMB_BOB)  # every raw pixel of the image, corners included
    np.testing.assert_allclose(
        PLUMB_BOB.distort_points(PLUMB_BOB.undistort_points(raw)), raw, rtol=0, atol=1e-6
    )


def test_undistort_matches_closed_form_radial() -> None:
    cam = CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0, dist=(-0.3, 0.0, 0.0, 0.0))
    x = 0.4  # normalised ideal point on the x axis
    raw = np.array([[320.0 + 500.0 * x * (1 - 0.3 * x**2), 240.0]])
    np.testing.assert_allclose(cam.undistort_points(raw), [[320.0 + 500.0 * x, 240.0]], atol=1e-9)


def test_project_zero_distortion_is_pinhole() -> None:
    cam = CameraIntrinsics(640, 480, 510.0, 505.0, 321.0, 239.0)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-1, 1, 50), rng.uniform(0.5, 10, 50)])
    expected = np.column_stack([510.0 * pts[:, 0] / pts[:, 2] + 321.0, 505.0 * pts[:, 1] / pts[:, 2] + 239.0])
    np.testing.assert_allclose(cam.project(pts), expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.project([[0.0, 0.0, 3.0]]), [[321.0, 239.0]])


@pytest.mark.parametrize("cam", [PLUMB_BOB, EQUIDISTANT], ids=["pb", "equi"])
def test_project_with_distortion_is_pinhole_then_distort(cam: CameraIntrinsics) -> None:
    pts = np.array([[0.3, -0.2, 2.0], [-1.0, 0.5, 4.0], [0.0, 0.0, 1.0]])
    pinhole = pts[:, :2] / pts[:, 2:] * [cam.fx, cam.fy] + [cam.cx, cam.cy]
    np.testing.assert_allclose(cam.project(pts), cam.distort_points(pinhole), atol=1e-9)


def test_no_distortion_points_are_copied() -> None:
    cam = CameraIntrinsics.default()
    pts = np.array([[1.0, 2.0], [3.0, 4.0]])
    out = cam.undistort_points(pts)
    np.testing.assert_array_equal(out, pts)
    assert out is not pts
    np.testing.assert_array_equal(cam.distort_points(np.array([[1, 2]])), [[1.0, 2.0]])
    assert cam.undistort_points(np.zeros((0, 2))).shape == (0, 2)
    assert PLUMB_BOB.undistort_points(np.zeros((0, 2))).shape == (0, 2)
    assert PLUMB_BOB.project(np.zeros((0, 3))).shape == (0, 2)


def test_default_and_matrix() -> None:
    cam = CameraIntrinsics.default()
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (640, 480, 500, 500, 320, 240)
    assert not cam.has_distortion
    k = cam.matrix
    assert k.dtype == np.float64 and k.shape == (3, 3)
    np.testing.assert_array_equal(k, [[500, 0, 320], [0, 500, 240], [0, 0, 1]])
    assert PLUMB_BOB.has_distortion
    assert not CameraIntrinsics(64, 48, 50.0, 50.0, 32.0, 24.0, dist=(0.0,) * 5).has_distortion
    # A fisheye lens with zero coefficients is still not a pinhole.
    assert CameraIntrinsics(64, 48, 50.0, 50.0, 32.0, 24.0, distortion_model="equidistant").has_distortion


# --- bad files -------------------------------------------------------------------------------


def write(tmp_path, text: str, name: str = "cam.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_missing_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.yaml"):
        load_camera_info(tmp_path / "nope.yaml")


def test_directory_is_not_a_file(tmp_path) -> None:
    with pytest.raises(ConfigError):
        load_camera_info(tmp_path)


@pytest.mark.parametrize(
    "data",
    [
        bytes(range(256)) * 4,
        b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR",
        b"%YAML:1.0\n\x00\x01\x02garbage: [",
        b"<?xml version='1.0'?><opencv_storage><a>",
        b"just a string",
        b"",
        b"- 1\n- 2\n",
        b"key: [unclosed",
    ],
)
def test_garbage_bytes(tmp_path, data: bytes) -> None:
    path = tmp_path / "cam.yaml"
    path.write_bytes(data)
    with pytest.raises(ConfigError, match=r"cam\.yaml"):
        load_camera_info(path)


def test_random_garbage(tmp_path) -> None:
    rng = np.random.default_rng(1)
    for i in range(20):
        path = tmp_path / f"g{i}.yaml"
        path.write_bytes(rng.integers(0, 256, 300, dtype=np.uint8).tobytes())
        with pytest.raises(ConfigError):
            load_camera_info(path)


def _ros_without(line_start: str) -> str:
    lines = CAMERA_CALIBRATION_YAML.splitlines()
    i = next(i for i, line in enumerate(lines) if line.startswith(line_start))
    return "\n".join(lines[:i] + lines[i + 4 :]) + "\n"


@pytest.mark.parametrize(
    "text,field",
    [
        (_ros_without("camera_matrix:"), "camera_matrix"),
        (CAMERA_CALIBRATION_YAML.replace("image_width: 640\n", ""), "image_width"),
        (CAMERA_CALIBRATION_YAML.replace("image_height: 480", "image_height: tall"), "height"),
        (CAMERA_CALIBRATION_YAML.replace("image_width: 640", "image_width: -640"), "width"),
        (
            CAMERA_CALIBRATION_YAML.replace(
                "rows: 3\n  cols: 3\n  data: [ 628.25992,    0.     ,  318.49468,\n"
                "            0.     ,  628.93872,  243.02338,\n"
                "            0.     ,    0.     ,    1.     ]",
                "rows: 2\n  cols: 2\n  data: [628.0, 0.0, 0.0, 628.0]",
            ),
            "camera_matrix",
        ),
        (CAMERA_CALIBRATION_YAML.replace("628.93872", "abc"), "camera_matrix"),
        (CAMERA_CALIBRATION_YAML.replace("628.93872", "[1, 2]"), "camera_matrix"),
        (CAMERA_CALIBRATION_YAML.replace("-0.217853", "oops"), "distortion_coefficients"),
        (CAMERA_CALIBRATION_YAML.replace("-0.217853", ".nan"), "dist"),
        (CAMERA_CALIBRATION_YAML.replace("-0.217853", "true"), "distortion_coefficients"),
        (CAMERA_CALIBRATION_YAML.replace("cols: 5", "cols: 4"), "distortion_coefficients"),
        (CAMERA_CALIBRATION_YAML.replace("model: plumb_bob", "model: unicorn"), "distortion_model"),
        (CAMERA_CALIBRATION_YAML.replace("0.131430, ", ""), "distortion_coefficients"),
        (CAMERA_CALIBRATION_YAML.replace("628.25992", "-628.25992"), "fx"),
        (CAMERA_CALIBRATION_YAML.replace("0.     ,  318.49468", "0.5    ,  318.49468"), "skew"),
        ("camera_matrix: 7\nimage_width: 1\nimage_height: 1\n", "camera_matrix"),
    ],
    ids=lambda v: v if len(v) < 30 else None,
)
def test_bad_ros_fields(tmp_path, text: str, field: str) -> None:
    assert text != CAMERA_CALIBRATION_YAML
    with pytest.raises(ConfigError, match=field) as info:
        load_camera_info(write(tmp_path, text))
    assert "cam.yaml" in str(info.value)


def test_opencv_2x2_matrix_and_text(tmp_path) -> None:
    bad_size = OPENCV_SAMPLE_YAML.replace(
        "rows: 3\n   cols: 3\n   dt: d\n   data: [ 9.0e+02, 0., 6.4e+02, 0., 9.0e+02, 3.6e+02, 0., 0., 1. ]",
        "rows: 2\n   cols: 2\n   dt: d\n   data: [ 9.0e+02, 0., 0., 9.0e+02 ]",
    )
    assert bad_size != OPENCV_SAMPLE_YAML
    with pytest.raises(ConfigError, match="camera_matrix"):
        load_camera_info(write(tmp_path, bad_size, "a.yml"))
    with pytest.raises(ConfigError, match="camera_matrix"):
        load_camera_info(write(tmp_path, OPENCV_SAMPLE_YAML.replace("6.4e+02", "abc"), "b.yml"))
    with pytest.raises(ConfigError, match="camera_matrix"):
        load_camera_info(write(tmp_path, OPENCV_SAMPLE_YAML.replace("camera_matrix", "K"), "c.yml"))
    xml = (
        '<?xml version="1.0"?>\n<opencv_storage><width>4</width><height>4</height>'
        '<camera_matrix type_id="opencv-matrix"><rows>3</rows><cols>3</cols><dt>d</dt>'
        "<data>1. 0. abc 0. 1. 0. 0. 0. 1.</data></camera_matrix></opencv_storage>\n"
    )
    with pytest.raises(ConfigError, match="camera_matrix"):
        load_camera_info(write(tmp_path, xml, "d.xml"))


# --- bad arguments ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"width": 0}, "width"),
        ({"height": -1}, "height"),
        ({"width": 640.0}, "width"),
        ({"width": True}, "width"),
        ({"fx": 0.0}, "fx"),
        ({"fy": -5.0}, "fy"),
        ({"cx": float("nan")}, "cx"),
        ({"cy": float("inf")}, "cy"),
        ({"fx": "500"}, "fx"),
        ({"dist": (0.1, 0.2, 0.3)}, "dist"),
        ({"dist": (0.1,) * 14}, "dist"),
        ({"dist": (0.1, 0.0, 0.0, float("nan"))}, "dist"),
        ({"dist": 0.1}, "dist"),
        ({"dist": "abcd"}, "dist"),
        ({"dist": (0.1,) * 5, "distortion_model": "equidistant"}, "dist"),
        ({"distortion_model": "fisheye"}, "distortion_model"),
        ({"distortion_model": ["plumb_bob"]}, "distortion_model"),
    ],
)
def test_bad_intrinsics(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {
        "width": 640,
        "height": 480,
        "fx": 500.0,
        "fy": 500.0,
        "cx": 320.0,
        "cy": 240.0,
    }
    args.update(kwargs)
    with pytest.raises(InputError, match=field):
        CameraIntrinsics(**args)  # type: ignore[arg-type]


def test_numpy_scalars_and_lists_are_normalised() -> None:
    cam = CameraIntrinsics(
        np.int64(640),
        np.int32(480),
        np.float32(500.0),
        500,
        320,
        240,
        dist=[0.1, 0, 0, 0],  # type: ignore[arg-type]
    )
    assert type(cam.width) is int and type(cam.fy) is float
    assert cam.dist == (0.1, 0.0, 0.0, 0.0)
    assert hash(cam) == hash(CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0, (0.1, 0, 0, 0)))


@pytest.mark.parametrize("method", ["undistort_points", "distort_points"])
@pytest.mark.parametrize(
    "pts",
    [
        np.zeros((5, 3)),
        np.zeros(2),
        np.zeros((2, 2, 2)),
        np.array([[1.0, np.nan]]),
        np.array([[1.0, np.inf]]),
        np.array([["a", "b"]]),
        np.array([[True, False]]),
        np.array([[1 + 1j, 2]]),
        [[1.0, 2.0], [3.0]],
    ],
    ids=range(9),
)
def test_bad_points(method: str, pts: object) -> None:
    for cam in (CameraIntrinsics.default(), PLUMB_BOB, EQUIDISTANT):
        with pytest.raises(InputError, match="pts"):
            getattr(cam, method)(pts)


@pytest.mark.parametrize(
    "pts",
    [
        np.zeros((4, 2)),
        np.array([[0.0, 0.0, np.nan]]),
        np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]),
        np.array([[0.0, 0.0, -1.0]]),
    ],
    ids=["shape", "nan", "z0", "behind"],
)
def test_bad_project(pts: np.ndarray) -> None:
    for cam in (CameraIntrinsics.default(), PLUMB_BOB):
        with pytest.raises(InputError, match="pts_cam"):
            cam.project(pts)


def test_bad_save_args(tmp_path) -> None:
    with pytest.raises(InputError, match="fmt"):
        save_camera_info(PLUMB_BOB, tmp_path / "a.yaml", fmt="json")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="camera_name"):
        save_camera_info(PLUMB_BOB, tmp_path / "a.yaml", camera_name=3)  # type: ignore[arg-type]
    assert not (tmp_path / "a.yaml").exists()
