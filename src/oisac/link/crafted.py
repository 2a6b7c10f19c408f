"""Crafted clutter against the marker search: the red team's frames, as generators.

Each generator draws a BGR scene of look-alikes in camera pixels, to be used as the background
the camera model composites the real leader screen over (``CameraModel.capture(...,
background=...)``): the tests and ``benchmarks/bench_crafted.py`` check that the leader is still
found and decoded, and at what cost.

* :func:`tiled_screens`: the left column of a screen (marker A, the short edge's bar, marker C)
  tiled over the whole image, so that neighbouring columns share markers and any two columns
  make a screen: hundreds of candidate screens.
* :func:`shared_marker_wall`: whole screens (random data) tiled at the markers' own pitch, so
  that each marker is a corner of up to four screens.
* :func:`nested_squares`: nests of concentric squares (marker-like rings inside rings), larger
  than the leader's markers, enough of them to fill a list of the largest candidates.
* :func:`posters`: large screen look-alikes, four markers with the layout's bars and quiet zone
  and a data matrix of random cells (both copies alike) that never decodes.

Nothing here is random unless given a :class:`numpy.random.Generator`.
"""

from __future__ import annotations

import cv2
import numpy as np

from oisac.link.layout import ScreenLayout
from oisac.link.modulation import CellModem
from oisac.link.transmitter import FrameRenderer

__all__ = ["nested_squares", "posters", "shared_marker_wall", "tiled_screens"]

_WHITE = 230  # grey level of a look-alike's white (a print or another display)
_BLACK = 25  # and of its black
_GREY = 128  # the wall behind


def _static(layout: ScreenLayout) -> np.ndarray:
    """The screen's markers and bars without data, (height_px, width_px) uint8 (0 / 255)."""
    return np.array(FrameRenderer(layout).static_frame)


def _paste(canvas: np.ndarray, pattern: np.ndarray, corners: np.ndarray) -> None:
    """Warp a 0/255 pattern onto the (H, W) grey canvas at the given TL, TR, BR, BL corners."""
    h, w = pattern.shape
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=np.float32)
    hom = cv2.getPerspectiveTransform(src, corners.astype(np.float32))
    size = (canvas.shape[1], canvas.shape[0])
    level = np.where(pattern > 127, _WHITE, _BLACK).astype(np.uint8)
    warped = cv2.warpPerspective(level, hom, size, flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.full_like(level, 255), hom, size, flags=cv2.INTER_NEAREST)
    canvas[mask > 0] = warped[mask > 0]


def _bgr(canvas: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(cv2.cvtColor(canvas, cv2.COLOR_GRAY2BGR))


def tiled_screens(
    layout: ScreenLayout | None = None,
    shape: tuple[int, int] = (480, 640),
    column_px: float = 40.0,
) -> np.ndarray:
    """Columns of marker pairs tiled edge to edge over the whole image.

    Args:
        layout: Screen layout whose left column (A, bar, C, and their quiet zone) is tiled.
        shape: ``(height, width)`` of the image, pixels.
        column_px: Width of one tiled column in the image, pixels.

    Returns:
        (H, W, 3) uint8 BGR image.
    """
    lay = layout or ScreenLayout()
    static = _static(lay)
    x_end = int(round(lay.data_rect_px[0]))  # the column ends where the data matrix starts
    column = static[:, :x_end]
    height = column_px * column.shape[0] / column.shape[1]
    canvas = np.full(shape, _GREY, dtype=np.uint8)
    small = cv2.resize(column, (int(round(column_px)), int(round(height))), interpolation=cv2.INTER_AREA)
    for y in range(0, shape[0], small.shape[0]):
        for x in range(0, shape[1], small.shape[1]):
            h, w = min(small.shape[0], shape[0] - y), min(small.shape[1], shape[1] - x)
            canvas[y : y + h, x : x + w] = np.where(small[:h, :w] > 127, _WHITE, _BLACK)
    return _bgr(canvas)


def nested_squares(
    shape: tuple[int, int] = (480, 640),
    count: int = 39,
    side_px: float = 56.0,
    levels: int = 4,
    keep_out: tuple[int, int, int, int] | None = (220, 190, 420, 290),
) -> np.ndarray:
    """``count`` nests of concentric squares on a grid, each ``levels`` white-black rings deep.

    Every nest gives one or more marker candidates (three nested contours of the right area
    ratios), larger than a far leader's markers.

    Args:
        shape: ``(height, width)`` of the image, pixels.
        count: Nests drawn (row by row on a grid of ``side_px * 1.25`` pitch).
        side_px: Outer side of each nest, pixels.
        levels: White squares per nest (each with a black ring inside).
        keep_out: ``(x0, y0, x1, y1)`` left free for the leader, or None.

    Returns:
        (H, W, 3) uint8 BGR image.
    """
    canvas = np.full(shape, _GREY, dtype=np.uint8)
    pitch = 1.25 * side_px
    drawn = 0
    y = 0.5 * pitch
    while drawn < count and y < shape[0]:
        x = 0.5 * pitch
        while drawn < count and x < shape[1]:
            inside = keep_out is not None and (
                keep_out[0] - side_px < x < keep_out[2] + side_px
                and keep_out[1] - side_px < y < keep_out[3] + side_px
            )
            if not inside:
                for k in range(2 * levels):
                    half = 0.5 * side_px * (1 - k / (2 * levels))
                    value = _WHITE if k % 2 == 0 else _BLACK
                    p0 = (int(round(x - half)), int(round(y - half)))
                    p1 = (int(round(x + half)), int(round(y + half)))
                    cv2.rectangle(canvas, p0, p1, value, thickness=-1)
                drawn += 1
            x += pitch
        y += pitch
    return _bgr(canvas)


def posters(
    rng: np.random.Generator,
    layout: ScreenLayout | None = None,
    shape: tuple[int, int] = (480, 640),
    count: int = 4,
    width_px: float = 250.0,
) -> np.ndarray:
    """``count`` large screen look-alikes with random data (both copies alike), never decodable.

    They sit in the image's corners (and along its edges beyond four), leaving the middle for
    the leader; each has the layout's markers, bars and quiet zone, so every stripe check passes
    and only the Reed-Solomon decoder (or the MAC) can refuse it.

    Args:
        rng: Source of the random data cells.
        layout: Screen layout imitated.
        shape: ``(height, width)`` of the image, pixels.
        count: Posters drawn (up to 8).
        width_px: Width of each poster in the image, pixels.

    Returns:
        (H, W, 3) uint8 BGR image.
    """
    lay = layout or ScreenLayout()
    static = _static(lay)
    modem = CellModem(lay.cells_x, lay.cells_y)
    x0, y0, x1, y1 = (int(round(c)) for c in lay.data_rect_px)
    height = width_px * lay.height_px / lay.width_px
    h, w = shape
    m = 4.0
    spots = [
        (m, m),
        (w - width_px - m, m),
        (m, h - height - m),
        (w - width_px - m, h - height - m),
        (0.5 * (w - width_px), m),
        (0.5 * (w - width_px), h - height - m),
        (m, 0.5 * (h - height)),
        (w - width_px - m, 0.5 * (h - height)),
    ]
    canvas = np.full(shape, _GREY, dtype=np.uint8)
    for x, y in spots[:count]:
        screen = static.copy()
        one = modem.pattern(rng.integers(0, 2, modem.n_bits))
        matrix = np.tile(one, (lay.copies, 1))
        screen[y0:y1, x0:x1] = cv2.resize(matrix, (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)
        corners = np.array([[x, y], [x + width_px, y], [x + width_px, y + height], [x, y + height]])
        _paste(canvas, screen, corners)
    return _bgr(canvas)


def shared_marker_wall(
    rng: np.random.Generator,
    layout: ScreenLayout | None = None,
    shape: tuple[int, int] = (480, 640),
    pitch_px: float = 60.0,
) -> np.ndarray:
    """Whole screens tiled so that neighbours share markers: B of one is A of the next.

    Each screen has random data (both copies alike). Screens are drawn at the layout's
    marker pitch (A to B across, A to C down), so every marker of the wall is a corner of up
    to four screens and any two columns of markers make a candidate screen.

    Args:
        rng: Source of the random data cells.
        layout: Screen layout imitated.
        shape: ``(height, width)`` of the image, pixels.
        pitch_px: Distance A to B in the image, pixels.

    Returns:
        (H, W, 3) uint8 BGR image.
    """
    lay = layout or ScreenLayout()
    static = _static(lay)
    modem = CellModem(lay.cells_x, lay.cells_y)
    x0, y0, x1, y1 = (int(round(c)) for c in lay.data_rect_px)
    a, b, c = lay.marker_centres_px[0], lay.marker_centres_px[1], lay.marker_centres_px[2]
    scale = pitch_px / float(b[0] - a[0])
    step_y = float(c[1] - a[1]) * scale
    width, height = lay.width_px * scale, lay.height_px * scale
    canvas = np.full(shape, _GREY, dtype=np.uint8)
    y = -float(a[1]) * scale
    while y < shape[0]:
        x = -float(a[0]) * scale
        while x < shape[1]:
            screen = static.copy()
            matrix = np.tile(modem.pattern(rng.integers(0, 2, modem.n_bits)), (lay.copies, 1))
            screen[y0:y1, x0:x1] = cv2.resize(matrix, (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)
            corners = np.array([[x, y], [x + width, y], [x + width, y + height], [x, y + height]])
            _paste(canvas, screen, corners)
            x += pitch_px
        y += step_y
    return _bgr(canvas)
