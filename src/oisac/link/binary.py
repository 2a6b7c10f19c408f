"""Binary images of a grey camera image, for the marker search's contour tracing.

:func:`binarise` is the standard adaptive threshold; :func:`binarise_low_contrast` the
low-contrast passes' margin that follows each window's contrast. Both keep clipped whites and
clear speckle (:func:`clear_speckle`), so that noise finer than any readable marker is not
traced as thousands of contours.
"""

from __future__ import annotations

import cv2
import numpy as np

from oisac.link.params import DEFAULT_PARAMS, DetectorParams
from oisac.link.scratch import Scratch

__all__ = ["binarise", "binarise_low_contrast", "clear_speckle"]


def binarise(gray: np.ndarray, block: int, p: DetectorParams, scratch: Scratch | None = None) -> np.ndarray:
    """The adaptive-threshold binary image, clipped whites kept, speckle cleared.

    With ``scratch``, the image returned and the work images are its own: valid until the
    next binarisation with it.
    """
    s = scratch if scratch is not None else Scratch()
    binary = cv2.adaptiveThreshold(
        gray,
        255,
        cv2.ADAPTIVE_THRESH_MEAN_C,
        cv2.THRESH_BINARY,
        block,
        p.threshold_offset,
        dst=s.take("binary", gray.shape, np.uint8),
    )
    # a clipped white (an exposure set for a dark room) is never above its own mean: keep it
    clipped = cv2.threshold(
        gray, p.saturated - 1, 255, cv2.THRESH_BINARY, dst=s.take("clipped", gray.shape, np.uint8)
    )[1]
    cv2.bitwise_or(binary, clipped, dst=binary)
    clear_speckle(binary, p.speckle_window, p.speckle_density, s)
    return np.asarray(binary)


def binarise_low_contrast(
    gray: np.ndarray, block: int, p: DetectorParams, scratch: Scratch | None = None
) -> np.ndarray:
    """A binary image for screens of low contrast: dim, backlit, or seen at a steep angle.

    A pixel is white if it is above the mean of its window by ``p.low_contrast_floor`` grey
    levels or ``p.low_contrast_std`` standard deviations of the window, whichever is more: a
    screen whose white is only a few grey levels above its black (a dim panel in front of a
    window, a TN panel off-axis, a blurred ring) keeps its rings, where the fixed offset of
    :func:`binarise` blanks them, while a window of high contrast (a bright background beside
    a dim screen) is held to a margin in proportion. Clipped whites are kept and speckle is
    cleared as there; then a majority filter (``p.low_contrast_majority``, or
    ``p.low_contrast_majority_near`` for a window of near screens) removes the blobs of
    a pixel or two that the noise of flat areas leaves at so small a margin. Where the noise is
    coarser, the binary image would still have more corner pixels (a third of them a contour
    to trace, in the fuzz campaign's frames) than ``p.low_contrast_max_corners``: the margin is
    then raised by ``p.low_contrast_floor_step`` grey levels, up to ``p.low_contrast_raises``
    times, so that the noise cannot make the pass cost a multiple of a normal one.

    With ``scratch``, as in :func:`binarise`.
    """
    s = scratch if scratch is not None else Scratch()
    size, shape = (block, block), gray.shape
    mean = cv2.boxFilter(
        gray, cv2.CV_32F, size, dst=s.take("low_mean", shape, np.float32), borderType=cv2.BORDER_REPLICATE
    )
    margin = cv2.sqrBoxFilter(
        gray, cv2.CV_32F, size, dst=s.take("low_margin", shape, np.float32), borderType=cv2.BORDER_REPLICATE
    )
    # in place, into one work buffer: a new full-size float image for every step (the square
    # mean -> variance -> std -> margin, then each raise's threshold) costs more than its sums
    work = cv2.multiply(mean, mean, dst=s.take("low_work", shape, np.float32))
    cv2.subtract(margin, work, dst=margin)
    cv2.max(margin, 0.0, dst=margin)
    cv2.sqrt(margin, dst=margin)
    cv2.multiply(margin, p.low_contrast_std, dst=margin)
    level = s.take("low_level", shape, np.float32)
    level[...] = gray
    clipped = cv2.threshold(
        gray, p.saturated - 1, 255, cv2.THRESH_BINARY, dst=s.take("low_clipped", shape, np.uint8)
    )[1]
    floor = p.low_contrast_floor
    above = s.take("low_above", shape, np.uint8)
    median = s.take("low_binary", shape, np.uint8)
    majority = p.low_contrast_majority_near if block >= p.low_contrast_near_block else p.low_contrast_majority
    for raised in range(p.low_contrast_raises + 1):
        cv2.max(margin, floor, dst=work)
        cv2.add(mean, work, dst=work)
        cv2.compare(level, work, cv2.CMP_GT, dst=above)
        cv2.bitwise_or(above, clipped, dst=above)
        clear_speckle(above, p.speckle_window, p.speckle_density, s)
        binary = above
        if majority:
            binary = cv2.medianBlur(above, majority, dst=median)
        if (
            raised == p.low_contrast_raises
            or cv2.countNonZero(_corners(binary, s)) <= p.low_contrast_max_corners
        ):
            break
        floor += p.low_contrast_floor_step
    return np.asarray(binary)


def clear_speckle(
    binary: np.ndarray,
    window: int = DEFAULT_PARAMS.speckle_window,
    density_limit: float = DEFAULT_PARAMS.speckle_density,
    scratch: Scratch | None = None,
) -> None:
    """Blank, in place, regions where the binary image flips in both directions at most pixels.

    A marker is made of bars at least a module wide, so its binary image has such "corner"
    pixels only at its few ring corners; per-pixel noise (a burst, a texture finer than any
    readable marker) has them everywhere and would give thousands of contours to trace.
    """
    if binary.shape[0] < 2 or binary.shape[1] < 2:
        return
    s = scratch if scratch is not None else Scratch()
    corners = _corners(binary, s)
    density = cv2.blur(corners, (window, window), dst=s.take("density", corners.shape, np.uint8))
    # 255 where not noise (an 8-bit threshold is floored: density > limit, as before)
    keep = cv2.threshold(
        density, density_limit * 255, 255, cv2.THRESH_BINARY_INV, dst=s.take("keep", corners.shape, np.uint8)
    )[1]
    view = binary[:-1, :-1]
    cv2.bitwise_and(view, keep, dst=view)


def _corners(binary: np.ndarray, scratch: Scratch | None = None) -> np.ndarray:
    """(H - 1, W - 1) 255 where the binary image flips both to the right and downwards, else 0."""
    if binary.shape[0] < 2 or binary.shape[1] < 2:
        return np.zeros((max(binary.shape[0] - 1, 0), max(binary.shape[1] - 1, 0)), np.uint8)
    s = scratch if scratch is not None else Scratch()
    shape = (binary.shape[0] - 1, binary.shape[1] - 1)
    flips = cv2.bitwise_xor(binary[:-1, 1:], binary[:-1, :-1], dst=s.take("flips", shape, np.uint8))
    down = cv2.bitwise_xor(binary[1:, :-1], binary[:-1, :-1], dst=s.take("flips_down", shape, np.uint8))
    return np.asarray(cv2.bitwise_and(flips, down, dst=flips))
