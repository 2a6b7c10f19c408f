"""Which low-contrast passes a cold search runs on an image.

A low-contrast pass (:func:`~oisac.link.markers.find_candidates` with ``low_contrast``) finds
dim, backlit and oblique screens that the standard passes miss, but it traces the noise of flat
areas too: thousands of contours where a standard pass has hundreds. Run on every image whose
standard passes decoded nothing, all of them would make an image with no screen in view the
most expensive kind, and a follower that lost its leader would spend a core on noise. So they
take turns from image to image, and all of them run only while the link is in low contrast: for
``DetectorParams.low_contrast_hold`` images after one of them (or the tracking window's) gave
the packet.
"""

from __future__ import annotations

from oisac.link.params import DetectorParams

__all__ = ["LowContrastTurns"]


class LowContrastTurns:
    """The low-contrast window fractions due on each image of one video stream.

    Args:
        params: ``low_contrast_fractions``, ``low_contrast_per_image`` and
            ``low_contrast_hold`` are used.
    """

    def __init__(self, params: DetectorParams) -> None:
        self._fractions = params.low_contrast_fractions
        self._per_image = min(params.low_contrast_per_image, len(self._fractions))
        self._hold = params.low_contrast_hold
        self._last_decoded: int | None = None

    def decoded(self, frame: int) -> None:
        """A screen found in low contrast gave the packet of image ``frame``."""
        self._last_decoded = frame

    def due(self, frame: int) -> tuple[int, ...]:
        """The fractions to run on image ``frame`` (1 for the first image), in order."""
        held = self._last_decoded is not None and frame - self._last_decoded <= self._hold
        if held or self._per_image >= len(self._fractions):
            return self._fractions
        start = (frame - 1) * self._per_image
        n = len(self._fractions)
        return tuple(self._fractions[(start + i) % n] for i in range(self._per_image))
