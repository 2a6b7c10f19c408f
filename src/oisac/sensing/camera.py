"""Camera intrinsics, lens distortion and camera_info files.

Image coordinates are pixels as in OpenCV: origin at the centre of the top-left pixel, x right,
y down. Camera-frame points are in the optical frame: z forward, x right, y down, metres.
"""

from __future__ import annotations

import contextlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import numpy.typing as npt
import yaml

from oisac.errors import ConfigError, InputError
from oisac.files import MAX_CONFIG_BYTES, one_line, read_bounded

__all__ = ["DISTORTION_MODELS", "CameraIntrinsics", "load_camera_info", "save_camera_info"]

_PB = (0, 4, 5, 8)
#: Allowed numbers of distortion coefficients per model.
DISTORTION_MODELS = {"plumb_bob": _PB, "rational_polynomial": _PB, "equidistant": (0, 4)}
# cv2's default is a fixed 5 iterations (~0.05 px error at strong distortion): iterate instead.
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics plus an OpenCV/ROS lens distortion model.

    ``width``/``height`` (image size), ``fx``/``fy`` (focal lengths) and ``cx``/``cy``
    (principal point) are in px. ``dist`` is in OpenCV order: ``k1, k2, p1, p2[, k3[, k4, k5,
    k6]]`` for ``plumb_bob``/``rational_polynomial``, ``k1..k4`` for ``equidistant``. Invalid
    values raise :class:`~oisac.errors.InputError` naming the field.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = ()
    distortion_model: str = "plumb_bob"

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
                raise InputError(f"{name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, _finite(getattr(self, name), name, name[0] == "f"))
        model = self.distortion_model
        allowed = DISTORTION_MODELS.get(model) if isinstance(model, str) else None
        if allowed is None:
            raise InputError(f"distortion_model must be one of {list(DISTORTION_MODELS)}")
        if not isinstance(self.dist, tuple | list | np.ndarray) or len(self.dist) not in allowed:
            raise InputError(f"dist must be a sequence of {allowed} numbers for {model}")
        object.__setattr__(self, "dist", tuple(_finite(c, "dist") for c in self.dist))

    @classmethod
    def default(cls) -> CameraIntrinsics:
        """Return a 640x480 camera with fx = fy = 500 px, centred, without distortion."""
        return cls(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)

    @property
    def matrix(self) -> FloatArray:
        """The 3x3 float64 camera matrix K, px."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], np.float64)

    @property
    def has_distortion(self) -> bool:
        """Whether any coefficient is nonzero, or the model is ``equidistant`` (never pinhole)."""
        return self.distortion_model == "equidistant" or any(c != 0.0 for c in self.dist)

    def undistort_points(self, pts: npt.ArrayLike) -> FloatArray:
        """Map (N, 2) raw (distorted) image px to (N, 2) float64 ideal pinhole px, same K.

        Raises:
            InputError: If ``pts`` is not a finite real (N, 2) array.
        """
        src = _points(pts, 2, "pts")
        if not self.has_distortion or len(src) == 0:
            return src.copy()
        fisheye = self.distortion_model == "equidistant"
        undistort = cv2.fisheye.undistortPoints if fisheye else cv2.undistortPoints
        k = self.matrix
        out = undistort(src.reshape(-1, 1, 2), k, self._coeffs(), R=None, P=k, criteria=_CRITERIA)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    def distort_points(self, pts: npt.ArrayLike) -> FloatArray:
        """Map (N, 2) ideal pinhole px to (N, 2) float64 raw image px; inverse of undistort.

        Raises:
            InputError: If ``pts`` is not a finite real (N, 2) array.
        """
        src = _points(pts, 2, "pts")
        if not self.has_distortion:
            return src.copy()
        return self._distort_normalized((src - [self.cx, self.cy]) / [self.fx, self.fy])

    def project(self, pts_cam: npt.ArrayLike) -> FloatArray:
        """Project (N, 3) optical-frame points (z forward, x right, y down; m) to (N, 2) raw px.

        The result is float64 and includes lens distortion.

        Raises:
            InputError: If ``pts_cam`` is not a finite real (N, 3) array or any z <= 0.
        """
        src = _points(pts_cam, 3, "pts_cam")
        if np.any(src[:, 2] <= 0.0):
            raise InputError("pts_cam: every point must be in front of the camera (z > 0)")
        xy = src[:, :2] / src[:, 2:3]
        if not self.has_distortion:
            return xy * [self.fx, self.fy] + [self.cx, self.cy]
        return self._distort_normalized(xy)

    def _coeffs(self) -> FloatArray:
        out = np.zeros(4 if self.distortion_model == "equidistant" else max(len(self.dist), 4))
        out[: len(self.dist)] = self.dist
        return out

    def _distort_normalized(self, xy: FloatArray) -> FloatArray:
        if len(xy) == 0:
            return np.zeros((0, 2), dtype=np.float64)
        k, d = self.matrix, self._coeffs()
        if self.distortion_model == "equidistant":
            out = cv2.fisheye.distortPoints(xy.reshape(-1, 1, 2), k, d)
        else:
            obj = np.hstack([xy, np.ones((len(xy), 1))])
            out, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), k, d)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def _finite(value: Any, name: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"{name} must be a real number, got {value!r}")
    if not math.isfinite(value) or (positive and value <= 0):
        raise InputError(f"{name} must be {'positive and ' * positive}finite, got {float(value)}")
    return float(value)


def _points(pts: npt.ArrayLike, ncols: int, name: str) -> FloatArray:
    try:
        arr = np.asarray(pts)
    except (TypeError, ValueError):  # e.g. ragged nested lists
        raise InputError(f"{name} must be a rectangular numeric array") from None
    if arr.dtype.kind not in "iuf":
        raise InputError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != ncols:
        raise InputError(f"{name} must have shape (N, {ncols}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite")
    return arr.astype(np.float64)


def _fs_to_py(node: Any) -> Any:
    """Convert a cv2.FileNode tree into plain dicts, lists, numbers and strings."""
    if node.isMap():
        return {key: _fs_to_py(node.getNode(key)) for key in node.keys()}  # noqa: SIM118
    if node.isSeq():
        return [_fs_to_py(node.at(i)) for i in range(node.size())]
    if node.isInt() or node.isReal():
        return int(node.real()) if node.isInt() else float(node.real())
    return str(node.string()) if node.isString() else None


#: Deepest nesting of lists and mappings read from a camera file (a camera_info file needs 3).
MAX_CAMERA_DEPTH = 32


# libyaml when PyYAML has it (ten times faster than the pure-Python parser), else pure Python.
_YAML_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _load_yaml(text: str) -> Any:
    """Parse YAML as plain data, refusing anchors, aliases and deep nesting.

    A first pass over the parser's events refuses anchors and aliases (no "billion laughs")
    and nesting over :data:`MAX_CAMERA_DEPTH` levels, before anything is composed.

    Raises:
        yaml.YAMLError: Not valid YAML, an anchor or alias, or nested too deeply.
    """
    depth = 0
    for event in yaml.parse(text, Loader=_YAML_LOADER):
        mark = event.start_mark
        where = "" if mark is None else f" (line {mark.line + 1}, column {mark.column + 1})"
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            raise yaml.YAMLError(f"YAML anchors and aliases are not allowed{where}")
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_CAMERA_DEPTH:
                raise yaml.YAMLError(f"nested over {MAX_CAMERA_DEPTH} levels deep{where}")
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
    return yaml.load(text, Loader=_YAML_LOADER)  # a safe loader: plain data only


def _read(path: str | os.PathLike[str]) -> dict[str, Any]:
    raw = read_bounded(path, MAX_CONFIG_BYTES, "camera file", ConfigError)
    try:
        text = raw.decode("utf-8-sig")
        if text.lstrip().startswith(("<", "%YAML")):  # OpenCV FileStorage: XML or YAML directive
            fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
            data = _fs_to_py(fs.root()) if fs.isOpened() else None
        else:
            data = _load_yaml(text)
    except RecursionError:
        raise ConfigError(f"{path}: cannot read camera info: nested too deeply") from None
    # cv2 reports some parse failures as a SystemError wrapping the cv2.error.
    except (UnicodeDecodeError, yaml.YAMLError, cv2.error, SystemError) as exc:
        why = one_line(str(exc.__cause__ or exc))
        raise ConfigError(f"{path}: cannot read camera info: {why}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of camera info fields")
    return data


def _get(data: dict[str, Any], path: object, *names: str, required: bool = True) -> Any:
    value = next((data[name] for name in names if name in data), None)
    if value is None and required:
        raise ConfigError(f"{path}: missing field {' / '.join(names)}")
    return value


def _number(value: Any, path: object, field: str) -> float:
    # str too: PyYAML (YAML 1.1) reads floats such as "1e-3" as strings.
    if isinstance(value, int | float | str) and not isinstance(value, bool):
        with contextlib.suppress(ValueError):
            return float(value)
    raise ConfigError(f"{path}: {field}: expected a number, got {value!r}")


def _matrix(value: Any, path: object, field: str) -> FloatArray:
    """Parse ``{rows, cols, data}`` or a flat list (returned as 1xN)."""
    rows, cols, values = None, None, value
    if isinstance(value, dict):
        rows, cols, values = value.get("rows"), value.get("cols"), value.get("data")
        values = [] if values is None else values  # cv2 reads an empty XML <data> as None
    if not isinstance(values, list):
        raise ConfigError(f"{path}: {field}: expected a list of numbers, got {values!r}")
    flat = np.array([_number(v, path, field) for v in values], dtype=np.float64)
    if rows is None and cols is None:
        return flat.reshape(1, -1)
    if not isinstance(rows, int) or not isinstance(cols, int) or rows * cols != flat.size:
        raise ConfigError(f"{path}: {field}: rows/cols {rows}x{cols} do not match the data")
    return flat.reshape(rows, cols)


def load_camera_info(path: str | os.PathLike[str]) -> CameraIntrinsics:
    """Load intrinsics from a ROS camera_info YAML or an OpenCV FileStorage file (YAML or XML).

    ROS files are as written by ``camera_calibration``/``camera_info_manager``. OpenCV files (a
    ``%YAML`` directive, or XML) may name nodes ``camera_matrix``/``cameraMatrix``,
    ``distortion_coefficients``/``dist_coeffs``/``distCoeffs``, ``image_width``/``width`` and
    ``image_height``/``height``. Absent distortion coefficients mean none.

    Raises:
        ConfigError: If the file is missing or unparsable, or a field is missing or malformed.
    """
    data = _read(path)
    size = _get(data, path, "image_width", "width"), _get(data, path, "image_height", "height")
    k = _matrix(_get(data, path, "camera_matrix", "cameraMatrix"), path, "camera_matrix")
    k = k.reshape(3, 3) if k.shape == (1, 9) else k  # flat list without rows/cols
    if k.shape != (3, 3):
        raise ConfigError(f"{path}: camera_matrix: expected 3x3, got {k.shape[0]}x{k.shape[1]}")
    if k[0, 1] != 0 or k[1, 0] != 0 or not np.array_equal(k[2], [0, 0, 1]):
        raise ConfigError(f"{path}: camera_matrix: skew or a last row other than 0 0 1")
    raw = _get(data, path, "distortion_coefficients", "dist_coeffs", "distCoeffs", required=False)
    dist = () if raw is None else tuple(_matrix(raw, path, "distortion_coefficients").flat)
    model = _get(data, path, "distortion_model", required=False)
    if not model:  # absent or "" (uncalibrated): infer from the coefficient count
        model = "rational_polynomial" if len(dist) == 8 else "plumb_bob"
    try:
        return CameraIntrinsics(size[0], size[1], k[0, 0], k[1, 1], k[0, 2], k[1, 2], dist, model)
    except InputError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def save_camera_info(
    intrinsics: CameraIntrinsics,
    path: str | os.PathLike[str],
    fmt: Literal["ros", "opencv"] = "ros",
    camera_name: str = "camera",
) -> None:
    """Write intrinsics to ``path`` as a ROS camera_info YAML or an OpenCV FileStorage file.

    ROS (``fmt="ros"``) files get an identity rectification and projection ``[K | 0]``. OpenCV
    (``fmt="opencv"``) files are XML if ``path`` ends in ``.xml``, else YAML.

    Raises:
        InputError: If ``fmt`` or ``camera_name`` is invalid.
        OSError: If the file cannot be written.
    """
    if fmt not in ("ros", "opencv"):
        raise InputError(f"fmt must be 'ros' or 'opencv', got {fmt!r}")
    if not isinstance(camera_name, str):
        raise InputError(f"camera_name must be a string, got {camera_name!r}")
    k = intrinsics.matrix
    doc: dict[str, Any] = {
        "image_width": intrinsics.width,
        "image_height": intrinsics.height,
        "camera_name": camera_name,
        "camera_matrix": k,
        "distortion_model": intrinsics.distortion_model,
        "distortion_coefficients": np.array(intrinsics.dist, dtype=np.float64).reshape(1, -1),
    }
    if fmt == "ros":
        doc["rectification_matrix"] = np.eye(3)
        doc["projection_matrix"] = np.hstack([k, np.zeros((3, 1))])
        for key, a in doc.items():
            if isinstance(a, np.ndarray):
                doc[key] = {"rows": a.shape[0], "cols": a.shape[1], "data": a.ravel().tolist()}
        text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    else:
        xml = os.fspath(path).lower().endswith(".xml")
        kind = cv2.FILE_STORAGE_FORMAT_XML if xml else cv2.FILE_STORAGE_FORMAT_YAML
        fs = cv2.FileStorage("", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | kind)
        for key, value in doc.items():
            fs.write(key, value)
        text = fs.releaseAndGetString()
    Path(path).write_text(text, encoding="utf-8")
