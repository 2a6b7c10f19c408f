"""Camera intrinsics: a pinhole with an OpenCV/ROS lens distortion model (the core's camera type).

Every layer uses it (the receiver undoes the lens with it, the pose estimator projects with it),
so it lives in the core; :mod:`oisac.sensing.camera` reads and writes it as camera_info files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from oisac.errors import InputError

__all__ = ["DISTORTION_MODELS", "CameraIntrinsics"]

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
