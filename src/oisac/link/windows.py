"""Where and how a receiver searches: the windows around last frame's rings and points, the passes."""

from __future__ import annotations

import numpy as np

from oisac.link.params import DetectorParams
from oisac.link.refine import ring_sides

__all__ = ["clutter_window", "cold_passes", "ring_window", "search_window", "window_passes"]


def ring_window(rings: np.ndarray, marker_modules: int, p: DetectorParams) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)`` around last frame's ring centre lines, for re-fitting them in place.

    Args:
        rings: (4, 4, 2) outer-ring centre lines of the four markers, image pixels.
        marker_modules: The layout's marker side, modules.
        p: ``follow_margin_modules`` and ``follow_margin_px`` are used.

    Returns:
        The window's corners, pixels (not clipped to the image).
    """
    flat = rings.reshape(-1, 2)
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    module = float(ring_sides(rings).max())
    margin = p.follow_margin_modules * module / marker_modules + p.follow_margin_px
    return int(lo[0] - margin), int(lo[1] - margin), int(hi[0] + margin) + 1, int(hi[1] + margin) + 1


def search_window(
    last: np.ndarray, last_size: float, shape: tuple[int, ...], p: DetectorParams
) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)`` around last frame's marker centres, clipped to an image of ``shape``.

    Args:
        last: (4, 2) last marker centres, pixels.
        last_size: Their mean marker size, pixels.
        shape: The image's shape, ``(H, W, ...)``.
        p: ``window_sizes``, ``window_extent`` and ``window_px`` are used.
    """
    lo = last.min(axis=0)
    hi = last.max(axis=0)
    margin = p.window_sizes * last_size + p.window_extent * float((hi - lo).max()) + p.window_px
    x0 = max(int(lo[0] - margin), 0)
    y0 = max(int(lo[1] - margin), 0)
    x1 = min(int(hi[0] + margin) + 1, shape[1])
    y1 = min(int(hi[1] + margin) + 1, shape[0])
    return x0, y0, x1, y1


def clutter_window(shape: tuple[int, ...], focus: np.ndarray, p: DetectorParams) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)``: the part of an image of ``shape`` a degraded-mode search covers.

    Args:
        shape: The image's shape, ``(H, W, ...)``.
        focus: (2,) where the candidates over the cap gather this frame
            (:func:`~oisac.link.markers.focus_point`), pixels.
        p: ``clutter_window`` is used.

    Returns:
        ``p.clutter_window`` of the image's width and height, centred on ``focus`` and shifted
        to lie inside the image, pixels.
    """
    height, width = shape[0], shape[1]
    w = min(width, max(1, round(p.clutter_window * width)))
    h = min(height, max(1, round(p.clutter_window * height)))
    x0 = min(max(int(round(float(focus[0]) - w / 2)), 0), width - w)
    y0 = min(max(int(round(float(focus[1]) - h / 2)), 0), height - h)
    return x0, y0, x0 + w, y0 + h


def cold_passes(
    width: int, p: DetectorParams, degraded: bool, frame: int, low_due: tuple[int, ...] | None
) -> list[tuple[int, bool]]:
    """The threshold windows ``(block, low_contrast)`` of a whole-image search, in order.

    A window several markers wide suits near screens; far ones need a small one, or their
    one-module rings blur into the mean and vanish.

    Args:
        width: The image's width, pixels.
        p: ``min_block_near``, ``block_fraction_near``, ``min_block_far`` and
            ``block_fraction_far`` are used.
        degraded: Degraded mode (last image was cluttered): one pass an image, in turn.
        frame: The image's number (which pass, in degraded mode).
        low_due: The low-contrast passes' width fractions due this image, or None for none.
    """
    passes = [
        (max(p.min_block_near, (width // p.block_fraction_near) | 1), False),
        (max(p.min_block_far, (width // p.block_fraction_far) | 1), False),
    ]
    if degraded:
        return [passes[frame % 2]]
    if low_due:
        passes += [(max(p.min_block_far, (width // f) | 1), True) for f in low_due]
    return passes


def window_passes(last_size: float, p: DetectorParams, low: bool) -> list[tuple[int, bool]]:
    """The threshold windows ``(block, low_contrast)`` of a tracking-window search, in order.

    One window sized on last frame's markers (``track_block``, at least ``min_block_far``),
    then the same at low contrast if ``low``.
    """
    block = max(p.min_block_far, int(p.track_block * last_size) | 1)
    return [(block, False), (block, True)] if low else [(block, False)]
