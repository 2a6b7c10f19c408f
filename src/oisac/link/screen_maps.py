"""The maps between a screen's pixels and a camera image's, from the four marker centres."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from oisac.core.camera import CameraIntrinsics
from oisac.link.layout import ScreenLayout
from oisac.link.scoring import homographies

__all__ = ["ScreenMaps"]

Points = Callable[[np.ndarray], np.ndarray]


class ScreenMaps:
    """Screen pixels to a camera's ideal (undistorted) pixels, and its lens distortion.

    Args:
        layout: Screen layout (the marker centres the maps are fitted to).
        intrinsics: Camera model, or None (no distortion).
    """

    def __init__(self, layout: ScreenLayout, intrinsics: CameraIntrinsics | None) -> None:
        self.layout = layout
        distorted = intrinsics is not None and intrinsics.has_distortion
        #: Ideal to raw image pixels (the lens distortion), None without any.
        self.warp: Points | None = intrinsics.distort_points if distorted and intrinsics else None
        #: Raw to ideal image pixels, None without intrinsics.
        self.unwarp: Points | None = None if intrinsics is None else intrinsics.undistort_points

    def homography(self, points: np.ndarray) -> np.ndarray:
        """(3, 3) screen pixels to ideal image pixels, from (4, 2) raw marker centres A, B, C, D."""
        ideal = points if self.unwarp is None else self.unwarp(points)
        return np.asarray(
            cv2.getPerspectiveTransform(
                self.layout.marker_centres_px.astype(np.float32), ideal.astype(np.float32)
            )
        )

    def homographies(self, points: np.ndarray) -> np.ndarray:
        """(M, 3, 3) homographies of (M, 4, 2) raw marker centres (see :meth:`homography`)."""
        ideal = points
        if self.unwarp is not None:
            ideal = self.unwarp(points.reshape(-1, 2)).reshape(points.shape)
        return homographies(self.layout.marker_centres_px, ideal)
