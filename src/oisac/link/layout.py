"""Geometry of the leader's screen frame: markers, stripes and the data matrix.

All positions are in screen pixels: origin at the top-left pixel corner of the panel, ``x`` to
the right, ``y`` down, as the follower's camera sees the screen (SPEC: A top-left, B top-right,
C bottom-left, D bottom-right). The four marker centres form the ``L1 x L2`` rectangle centred
on the panel.

The screen background is black, like the panel's bezel: a marker is a white square, a black
ring and a white centre, so its outermost contour never merges with the bezel and the markers
can fill the panel's height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from oisac.errors import InputError

__all__ = ["ScreenLayout"]


@dataclass(frozen=True)
class ScreenLayout:
    """Panel size and the frame layout both robots agree on.

    Attributes:
        width_px: Panel width in pixels.
        height_px: Panel height in pixels.
        width_m: Panel width in metres.
        height_m: Panel height in metres.
        l1_m: Horizontal distance between marker centres (A to B), metres.
        l2_m: Vertical distance between marker centres (A to C), metres.
        marker_modules: Marker side in modules; rings are one module, the centre the rest.
        marker_px: Marker side in screen pixels.
        stripes_long: Number of stripes between A-B and C-D (odd: starts and ends white).
        stripes_short: Number of stripes between A-C and B-D (odd).
        band_px: Stripe band thickness in screen pixels.
        gap_px: Black gap between a marker and the first stripe, screen pixels.
        data_margin_px: Black margin between the stripe bands/markers and the data matrix.
        cells_x: Data cells per row (default mode).
        cells_y: Data cell rows (default mode).
    """

    width_px: int = 1920
    height_px: int = 1080
    width_m: float = 0.3442
    height_m: float = 0.1936
    l1_m: float = 0.232
    l2_m: float = 0.145
    marker_modules: int = 6
    marker_px: int = 270
    stripes_long: int = 15
    stripes_short: int = 7
    band_px: int = 90
    gap_px: int = 45
    data_margin_px: int = 45
    cells_x: int = 12
    cells_y: int = 8

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px", "marker_px", "band_px", "cells_x", "cells_y"):
            if int(getattr(self, name)) <= 0:
                raise InputError(f"ScreenLayout.{name} must be positive, got {getattr(self, name)}")
        for name in ("width_m", "height_m", "l1_m", "l2_m"):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value <= 0:
                raise InputError(f"ScreenLayout.{name} must be a positive length, got {value}")
        if self.marker_modules < 5:
            raise InputError("ScreenLayout.marker_modules must be at least 5")
        for name in ("stripes_long", "stripes_short"):
            n = int(getattr(self, name))
            if n < 3 or n % 2 == 0:
                raise InputError(f"ScreenLayout.{name} must be odd and at least 3, got {n}")
        if abs(self.pitch_x_m / self.pitch_y_m - 1.0) > 0.02:
            raise InputError("ScreenLayout: pixels must be square (width_m/width_px = height_m/height_px)")
        half = self.marker_px / 2
        a = self.marker_centres_px[0]
        if a[0] - half < 0 or a[1] - half < 0:
            raise InputError(
                f"ScreenLayout: markers of {self.marker_px} px at L1={self.l1_m} m, L2={self.l2_m} m "
                "do not fit on the panel"
            )
        x0, y0, x1, y1 = self.data_rect_px
        if x1 - x0 < self.cells_x or y1 - y0 < self.cells_y:
            raise InputError("ScreenLayout: no room left for the data matrix")

    @property
    def pitch_x_m(self) -> float:
        """Horizontal pixel pitch, metres per pixel."""
        return self.width_m / self.width_px

    @property
    def pitch_y_m(self) -> float:
        """Vertical pixel pitch, metres per pixel."""
        return self.height_m / self.height_px

    @property
    def module_px(self) -> float:
        """Marker module size in screen pixels."""
        return self.marker_px / self.marker_modules

    @cached_property
    def marker_centres_px(self) -> np.ndarray:
        """Marker centres A, B, C, D as a (4, 2) float64 array of screen pixels."""
        cx, cy = self.width_px / 2, self.height_px / 2
        hx = self.l1_m / self.pitch_x_m / 2
        hy = self.l2_m / self.pitch_y_m / 2
        return np.array(
            [[cx - hx, cy - hy], [cx + hx, cy - hy], [cx - hx, cy + hy], [cx + hx, cy + hy]],
            dtype=np.float64,
        )

    @cached_property
    def data_rect_px(self) -> tuple[float, float, float, float]:
        """Data matrix rectangle ``(x0, y0, x1, y1)`` in screen pixels."""
        a, d = self.marker_centres_px[0], self.marker_centres_px[3]
        half = self.marker_px / 2
        m = self.data_margin_px
        return (
            float(a[0] + half + m),
            float(a[1] + self.band_px / 2 + m),
            float(d[0] - half - m),
            float(d[1] - self.band_px / 2 - m),
        )

    def stripe_rects_px(self, start: np.ndarray, end: np.ndarray, count: int) -> list[np.ndarray]:
        """Rectangles of the stripes between two marker centres.

        Args:
            start: Centre of the first marker, screen pixels.
            end: Centre of the second marker (same row or column as ``start``).
            count: Number of stripes (odd; even-indexed stripes are white).

        Returns:
            ``count`` arrays ``[x0, y0, x1, y1]`` in screen pixels, from ``start`` to ``end``.
        """
        horizontal = abs(end[0] - start[0]) > abs(end[1] - start[1])
        axis = 0 if horizontal else 1
        lo = min(start[axis], end[axis]) + self.marker_px / 2 + self.gap_px
        hi = max(start[axis], end[axis]) - self.marker_px / 2 - self.gap_px
        edges = np.linspace(lo, hi, count + 1)
        across = start[1 - axis]
        rects = []
        for i in range(count):
            if horizontal:
                r = [edges[i], across - self.band_px / 2, edges[i + 1], across + self.band_px / 2]
            else:
                r = [across - self.band_px / 2, edges[i], across + self.band_px / 2, edges[i + 1]]
            rects.append(np.array(r, dtype=np.float64))
        return rects

    def stripe_fractions(self, count: int, length_px: float) -> np.ndarray:
        """Centres of the stripes as fractions of the centre-to-centre distance.

        Args:
            count: Number of stripes along the edge.
            length_px: Centre-to-centre distance in screen pixels.

        Returns:
            (count,) positions in [0, 1] along the edge, measured from the first marker.
        """
        lo = self.marker_px / 2 + self.gap_px
        edges = np.linspace(lo, length_px - lo, count + 1)
        return (edges[:-1] + edges[1:]) / 2 / length_px

    @property
    def edges(self) -> tuple[tuple[int, int, int], ...]:
        """The four striped edges as ``(first marker, second marker, stripe count)``."""
        return (
            (0, 1, self.stripes_long),
            (2, 3, self.stripes_long),
            (0, 2, self.stripes_short),
            (1, 3, self.stripes_short),
        )

    def cell_centres_px(self) -> np.ndarray:
        """Centres of the default-mode data cells, row-major, as (cells_y*cells_x, 2) pixels."""
        x0, y0, x1, y1 = self.data_rect_px
        xs = x0 + (np.arange(self.cells_x) + 0.5) * (x1 - x0) / self.cells_x
        ys = y0 + (np.arange(self.cells_y) + 0.5) * (y1 - y0) / self.cells_y
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    def screen_to_metric(self, pts_px: np.ndarray) -> np.ndarray:
        """Screen pixels to metres on the panel plane, origin at the centre O, x right, y up.

        Args:
            pts_px: (N, 2) screen pixel coordinates.

        Returns:
            (N, 2) coordinates in metres.
        """
        pts = np.asarray(pts_px, dtype=np.float64)
        return np.stack(
            [
                (pts[:, 0] - self.width_px / 2) * self.pitch_x_m,
                -(pts[:, 1] - self.height_px / 2) * self.pitch_y_m,
            ],
            axis=1,
        )
