"""A found screen's data matrix to a packet: cell sampling, then the mode's demodulator."""

from __future__ import annotations

import time

import cv2
import numpy as np

from oisac.errors import DecodeError
from oisac.link.codec import decode_paper
from oisac.link.copies import CopyDecoder
from oisac.link.layout import ScreenLayout
from oisac.link.modulation import FftModem
from oisac.link.packet import Mode, VelocityLimits
from oisac.link.refine import sample
from oisac.link.results import RxResult
from oisac.link.scoring import Warp, cell_samples

__all__ = ["MatrixDecoder"]


class MatrixDecoder:
    """Reads the data matrix of a screen found in an image and decodes its packet.

    Args:
        layout: Screen layout shared with the transmitter.
        mode: ``paper`` (FFT demodulation) or ``default`` (copies, see
            :class:`~oisac.link.copies.CopyDecoder`).
        copies: The default mode's copy decoder (it remembers the last packet's cells).
        limits: Velocity range of the quantiser.
        warp: Map of ideal to raw pixels (lens distortion), or None.
    """

    def __init__(
        self, layout: ScreenLayout, mode: Mode, copies: CopyDecoder, limits: VelocityLimits, warp: Warp | None
    ) -> None:
        self.mode = mode
        self.copies = copies
        self.limits = limits
        self.warp = warp
        self.fft = FftModem()
        n = (layout.cells_x, layout.rows_total) if mode is Mode.DEFAULT else (self.fft.n,) * 2
        self.sample_screen = cell_samples(layout.data_rect_px, *n)

    def cell_means(self, gray: np.ndarray, homography: np.ndarray, screen_pts: np.ndarray) -> np.ndarray:
        """Grey values at screen points, through the homography (and the lens), as float64."""
        pts = cv2.perspectiveTransform(screen_pts.reshape(-1, 1, 2), homography).reshape(-1, 2)
        if self.warp is not None:
            pts = self.warp(pts)
        return np.asarray(sample(gray, pts), dtype=np.float64)

    def decode(
        self,
        gray: np.ndarray,
        points: np.ndarray,
        homography: np.ndarray,
        timings: dict[str, float],
        tracked: bool,
        budget: list[int],
    ) -> RxResult:
        """The result of one screen: ``ok`` with its packet, or ``bad_packet`` and why.

        Args:
            gray: (H, W) uint8 image.
            points: (4, 2) marker centres, raw image pixels.
            homography: Screen pixels to ideal image pixels.
            timings: Stage times to add to (``demodulate``, ``decode``), seconds.
            tracked: Found in the tracking window.
            budget: One-element list: copy decodings left for this image, decremented in place.
        """
        t = time.perf_counter()
        cell_means = self.cell_means(gray, homography, self.sample_screen).reshape(-1, 9).mean(axis=1)
        contrast = 0.0
        try:
            if self.mode is Mode.DEFAULT:
                got, contrast, reason = self.copies.decode(cell_means, timings, budget)
                t = time.perf_counter()  # the copies keep their own stage times
                if got is None:
                    raise DecodeError(reason)
                packet = got
            else:
                grid = cell_means.reshape(self.fft.n, self.fft.n)
                contrast = float(grid.max() - grid.min())
                bits = self.fft.demodulate(grid)
                timings["demodulate"] = time.perf_counter() - t
                t = time.perf_counter()
                packet = decode_paper(bits, self.limits)
        except DecodeError as err:
            timings["decode"] = timings.get("decode", 0.0) + time.perf_counter() - t
            return RxResult("bad_packet", points, None, str(err), timings, tracked, contrast)
        timings["decode"] = timings.get("decode", 0.0) + time.perf_counter() - t
        return RxResult("ok", points, packet, "", timings, tracked, contrast)
