"""Geometry of the leader's screen frame: markers, stripes and the data matrix.

All positions are in screen pixels: origin at the top-left pixel corner of the panel, ``x`` to
the right, ``y`` down, as the follower's camera sees the screen (SPEC: A top-left, B top-right,
C bottom-left, D bottom-right). The four marker centres form the ``L1 x L2`` rectangle centred
on the panel.

The screen background is black: a marker is a white rectangle, a black ring and a white
centre.

Two layouts: :meth:`ScreenLayout.paper` keeps SPEC's geometry (L1 = 0.232 m, square 270 px
markers reaching the panel's edge, stripes on all four edges): it relies on a dark bezel,
against which a marker's outer white square stands out.

The default layout (oisac's own, chosen by measurement: see the README) carries its own quiet
zone: a black margin of one module between every marker and the panel's edge, so the markers
read the same with any bezel, or none, in front of a bright wall. Markers are 405 x 360 px
(modules of 67.5 x 60 px) at L1 = 0.2474 m, L2 = 0.10756 m. Stripes are only on the short
edges (one bar between A and C, and between B and D): the long edges hold none, and the data
matrix fills the whole height between the markers' columns. The matrix holds the packet twice,
one copy above the other: a camera frame torn across a display refresh (rolling shutter) still
has one whole copy from one screen frame.

Each layout has a :attr:`~ScreenLayout.layout_id`: six hex digits of a SHA-256 digest of its
fields, which both robots can compare. In default mode the packet's check field (the CRC-24, or
the MAC with a key) is sent XORed with :attr:`~ScreenLayout.check_mask`, so a receiver holding
another layout refuses every packet instead of misreading it; the default layout's mask is zero,
so its packets are those of a check without a layout. Paper mode has no check, so nothing there
tells two layouts apart. Layouts are read from and written to TOML files by
:mod:`oisac.link.layout_file`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, fields
from functools import cached_property, lru_cache

import numpy as np

from oisac.errors import InputError
from oisac.link.packet import Mode

__all__ = ["CODEWORD_CELLS", "FIELD_RANGES", "LAYOUT_ID_DIGITS", "LayoutError", "ScreenLayout", "check_field"]

#: Every field's kind and range: ``(int or float, least, greatest)``, in pixels, metres or counts.
FIELD_RANGES: dict[str, tuple[type, float, float]] = {
    "width_px": (int, 64, 16384),
    "height_px": (int, 64, 16384),
    "width_m": (float, 0.01, 10.0),
    "height_m": (float, 0.01, 10.0),
    "l1_m": (float, 0.001, 10.0),
    "l2_m": (float, 0.001, 10.0),
    "marker_modules": (int, 5, 12),
    "marker_w_px": (int, 5, 16384),
    "marker_h_px": (int, 5, 16384),
    "stripes_long": (int, 0, 63),
    "stripes_short": (int, 1, 63),
    "band_px": (int, 1, 16384),
    "quiet_modules": (float, 0.0, 10.0),
    "cells_x": (int, 4, 96),
    "cells_y": (int, 2, 96),
    "copies": (int, 1, 8),
}
#: Hex digits of a layout id (24 bits: the width of the default mode's check field).
LAYOUT_ID_DIGITS = 6
#: Cells of one copy of the default mode's codeword (RS(12, 8) over bytes: 96 coded bits).
CODEWORD_CELLS = 96
_ID_DOMAIN = "oisac-layout-v1"


class LayoutError(InputError):
    """A layout's fields are wrong; :attr:`detail` says how without naming the class.

    Args:
        detail: What is wrong, starting with the field's name where there is one.
    """

    def __init__(self, detail: str) -> None:
        super().__init__(f"ScreenLayout: {detail}")
        self.detail = detail


def check_field(name: str, value: object) -> int | float:
    """``value`` as the field ``name`` holds it (an int, or a float) if its kind and range are right.

    An integer is taken for a float field (``quiet_modules = 1``); a bool, a string or a float
    for an integer field is not.

    Raises:
        InputError: An unknown field, a wrong kind or a value out of range; the message starts
            with the field's name.
    """
    if name not in FIELD_RANGES:
        raise InputError(f"{name}: not a layout field (one of {', '.join(FIELD_RANGES)})")
    kind, lo, hi = FIELD_RANGES[name]
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{name} must be an integer in [{lo:g}, {hi:g}], got {value!r}")
        if not lo <= value <= hi:
            raise InputError(f"{name} must be an integer in [{lo:g}, {hi:g}], got {value}")
        return int(value)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{name} must be a number in [{lo:g}, {hi:g}], got {value!r}")
    number = float(value)
    if not (math.isfinite(number) and lo <= number <= hi):
        raise InputError(f"{name} must be a number in [{lo:g}, {hi:g}], got {number!r}")
    return number


@lru_cache(maxsize=1)
def _default_id() -> int:
    """The default layout's id as a number (its check mask is zero)."""
    return int(ScreenLayout().layout_id, 16)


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
        marker_w_px: Marker width in screen pixels.
        marker_h_px: Marker height in screen pixels.
        stripes_long: Number of stripes between A-B and C-D (odd: starts and ends white), or 0
            for none: the data matrix then spans the markers' full height.
        stripes_short: Number of stripes between A-C and B-D (odd).
        band_px: Stripe band thickness in screen pixels.
        quiet_modules: Black margin required between a marker and the panel's edge, modules.
        cells_x: Data cells per row (default mode).
        cells_y: Data cell rows of one copy of the packet (default mode).
        copies: Copies of the packet in the data matrix, stacked top to bottom.

    A black gap of one module separates a marker from its stripes and from the data matrix.
    """

    width_px: int = 1920
    height_px: int = 1080
    width_m: float = 0.3442
    height_m: float = 0.1936
    l1_m: float = 0.2474
    l2_m: float = 0.10756
    marker_modules: int = 6
    marker_w_px: int = 405
    marker_h_px: int = 360
    stripes_long: int = 0
    stripes_short: int = 1
    band_px: int = 135
    quiet_modules: float = 1.0
    cells_x: int = 12
    cells_y: int = 8
    copies: int = 2

    @classmethod
    def paper(cls) -> ScreenLayout:
        """SPEC's geometry: L1 = 0.232 m, L2 = 0.145 m, square 270 px markers, no quiet zone."""
        return cls(
            l1_m=0.232,
            l2_m=0.145,
            marker_w_px=270,
            marker_h_px=270,
            stripes_long=15,
            stripes_short=7,
            band_px=90,
            quiet_modules=0.0,
            copies=1,
        )

    @classmethod
    def for_mode(cls, mode: Mode | str) -> ScreenLayout:
        """The layout a link mode uses: :meth:`paper` for ``paper``, the default otherwise."""
        return cls.paper() if Mode.parse(mode) is Mode.PAPER else cls()

    def __post_init__(self) -> None:
        try:
            for f in fields(self):
                object.__setattr__(self, f.name, check_field(f.name, getattr(self, f.name)))
            self._check_geometry()
        except InputError as err:
            raise LayoutError(str(err)) from None

    def _check_geometry(self) -> None:
        """What the fields' ranges alone do not say: odd stripe counts, the grid, the fit."""
        if self.stripes_short % 2 == 0:
            raise InputError(f"stripes_short must be odd, got {self.stripes_short}")
        if self.stripes_long != 0 and (self.stripes_long < 3 or self.stripes_long % 2 == 0):
            raise InputError(f"stripes_long must be 0 or odd and at least 3, got {self.stripes_long}")
        if self.cells_x % 4 or self.cells_y % 2 or self.cells_x * self.cells_y != CODEWORD_CELLS:
            raise InputError(
                f"cells_x x cells_y must be {CODEWORD_CELLS} cells (the codeword's bits), cells_x a "
                f"multiple of 4 and cells_y of 2 (a byte a 4 x 2 block), got {self.cells_x} x {self.cells_y}"
            )
        if abs(self.pitch_x_m / self.pitch_y_m - 1.0) > 0.02:
            raise InputError(
                "pixels must be square: width_m/width_px and height_m/height_px differ by over 2% "
                f"({self.pitch_x_m * 1e6:.1f} and {self.pitch_y_m * 1e6:.1f} um)"
            )
        a = self.marker_centres_px[0]
        qx, qy = self.quiet_modules * self.module_x_px, self.quiet_modules * self.module_y_px
        if a[0] - self.marker_w_px / 2 < qx - 0.5 or a[1] - self.marker_h_px / 2 < qy - 0.5:
            raise InputError(
                f"markers do not fit on the panel: marker_w_px x marker_h_px = {self.marker_w_px} x "
                f"{self.marker_h_px} at l1_m = {self.l1_m}, l2_m = {self.l2_m} with quiet_modules = "
                f"{self.quiet_modules} on {self.width_m} x {self.height_m} m"
            )
        if self.stripes_long and self.band_px / 2 + self.module_y_px > self.l2_m / self.pitch_y_m / 2:
            raise InputError(f"band_px = {self.band_px}: the long edges' stripe bands overlap")
        x0, y0, x1, y1 = self.data_rect_px
        if x1 - x0 < 2 * self.cells_x or y1 - y0 < 2 * self.rows_total:
            raise InputError(
                f"no room for the data matrix: {x1 - x0:.0f} x {y1 - y0:.0f} px for cells_x = "
                f"{self.cells_x} by cells_y x copies = {self.rows_total} cells (2 px a cell at least)"
            )

    @cached_property
    def layout_id(self) -> str:
        """Six hex digits of a SHA-256 digest of every field: the same for equal layouts, anywhere.

        Two different layouts share an id with probability 2^-24.
        """
        text = "\n".join([_ID_DOMAIN, *(f"{f.name}={getattr(self, f.name)!r}" for f in fields(self))])
        return hashlib.sha256(text.encode("ascii")).hexdigest()[:LAYOUT_ID_DIGITS]

    @property
    def check_mask(self) -> bytes:
        """What the default mode's 24-bit check field is XORed with: this id XOR the default's.

        Zero for the default layout (its packets are unchanged); a receiver whose layout has
        another id sees every packet's check off by the XOR of the two masks, and refuses it.
        """
        return (int(self.layout_id, 16) ^ _default_id()).to_bytes(LAYOUT_ID_DIGITS // 2, "big")

    @property
    def pitch_x_m(self) -> float:
        """Horizontal pixel pitch, metres per pixel."""
        return self.width_m / self.width_px

    @property
    def pitch_y_m(self) -> float:
        """Vertical pixel pitch, metres per pixel."""
        return self.height_m / self.height_px

    @property
    def module_x_px(self) -> float:
        """Marker module width in screen pixels."""
        return self.marker_w_px / self.marker_modules

    @property
    def module_y_px(self) -> float:
        """Marker module height in screen pixels."""
        return self.marker_h_px / self.marker_modules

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
        """Data matrix rectangle ``(x0, y0, x1, y1)`` in screen pixels.

        Between the markers' columns, one module clear of them; between the long edges' stripe
        bands (one module clear), or over the markers' full height when there are none.
        """
        a, d = self.marker_centres_px[0], self.marker_centres_px[3]
        mx = self.marker_w_px / 2 + self.module_x_px
        my = self.band_px / 2 + self.module_y_px if self.stripes_long else -self.marker_h_px / 2
        return (float(a[0] + mx), float(a[1] + my), float(d[0] - mx), float(d[1] - my))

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
        clear = self._clearance(horizontal)
        lo = min(start[axis], end[axis]) + clear
        hi = max(start[axis], end[axis]) - clear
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

    def _clearance(self, horizontal: bool) -> float:
        """Marker half-size plus the one-module gap, along a horizontal or vertical edge."""
        if horizontal:
            return self.marker_w_px / 2 + self.module_x_px
        return self.marker_h_px / 2 + self.module_y_px

    def stripe_fractions(self, count: int, length_px: float, horizontal: bool) -> np.ndarray:
        """Positions along an edge, as fractions of the centre-to-centre distance.

        Args:
            count: Number of stripes along the edge.
            length_px: Centre-to-centre distance in screen pixels.
            horizontal: The edge is A-B or C-D.

        Returns:
            (count + 2,) fractions in [0, 1] from the first marker: the gap after the first
            marker (black), the ``count`` stripe centres (white first), the gap before the second.
        """
        clear = self._clearance(horizontal)
        edges = np.linspace(clear, length_px - clear, count + 1)
        gap = clear - 0.5 * (self.module_x_px if horizontal else self.module_y_px)
        fractions = np.concatenate([[gap], (edges[:-1] + edges[1:]) / 2, [length_px - gap]]) / length_px
        return np.asarray(fractions, dtype=np.float64)

    def edge_template(self, horizontal: bool) -> tuple[np.ndarray, np.ndarray]:
        """What a line from one marker's centre to its neighbour's crosses, and where.

        Args:
            horizontal: A long edge (A-B, C-D) if True, else a short one (A-C, B-D).

        Returns:
            ``(fractions, white)``: positions as fractions of the centre-to-centre distance
            (first marker's centre, its black ring and outer white ring, the gaps and
            stripes, the second marker's rings and centre) and whether each is white.
        """
        count = self.stripes_long if horizontal else self.stripes_short
        length = self.l1_m / self.pitch_x_m if horizontal else self.l2_m / self.pitch_y_m
        half = (self.marker_w_px if horizontal else self.marker_h_px) / 2
        module = self.module_x_px if horizontal else self.module_y_px
        rings = np.array([half - 1.5 * module, half - 0.5 * module]) / length
        middle = self.stripe_fractions(count, length, horizontal)
        fractions = np.concatenate([[0.0], rings, middle, 1.0 - rings[::-1], [1.0]])
        white = np.zeros(fractions.size, dtype=bool)
        white[0::2] = True
        return fractions, white

    @cached_property
    def stripe_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Where to check the stripes: ``(points, white, prev, next)``.

        ``points`` (N, 2) are the centres of every stripe and of the black gaps at both ends
        of each edge, in screen pixels; ``white`` (N,) says which are white; ``prev`` and
        ``next`` index the neighbouring pairs along each edge.
        """
        centres = self.marker_centres_px
        pts, white, prev = [], [], []
        start = 0
        for i, j, count in self.edges:
            a, b = centres[i], centres[j]
            horizontal = bool(abs(b[0] - a[0]) > abs(b[1] - a[1]))
            fr = self.stripe_fractions(count, float(np.hypot(*(b - a))), horizontal)
            pts.append(a + fr[:, None] * (b - a))
            w = np.zeros(fr.size, dtype=bool)
            w[1:-1:2] = True
            white.append(w)
            prev.append(np.arange(start, start + fr.size - 1))
            start += fr.size
        if self.quiet_modules > 0:
            # each marker's outer white ring against the quiet zone beyond it, towards the
            # panel's two nearest edges: a look-alike on a bright wall has no such margin
            sides = ((0, self.marker_w_px / 2, self.module_x_px), (1, self.marker_h_px / 2, self.module_y_px))
            for c in centres:
                for axis, half, module in sides:
                    out = np.zeros(2)
                    out[axis] = -1.0 if c[axis] < (self.width_px, self.height_px)[axis] / 2 else 1.0
                    ring = c + out * (half - module / 2)
                    quiet = c + out * (half + self.quiet_modules * module / 2)
                    pts.append(np.array([ring, quiet]))
                    white.append(np.array([True, False]))
                    prev.append(np.array([start]))
                    start += 2
        p = np.concatenate(prev)
        return np.concatenate(pts), np.concatenate(white), p, p + 1

    @property
    def edges(self) -> tuple[tuple[int, int, int], ...]:
        """The striped edges as ``(first marker, second marker, stripe count)``: long ones first."""
        short = ((0, 2, self.stripes_short), (1, 3, self.stripes_short))
        if not self.stripes_long:
            return short
        return ((0, 1, self.stripes_long), (2, 3, self.stripes_long), *short)

    @property
    def stripe_width_px(self) -> float:
        """Width of one stripe on the first striped edge (the long ones if any), screen px."""
        i, j, count = self.edges[0]
        a, b = self.marker_centres_px[i], self.marker_centres_px[j]
        horizontal = bool(abs(b[0] - a[0]) > abs(b[1] - a[1]))
        length = float(np.hypot(*(b - a)))
        return (length - 2 * self._clearance(horizontal)) / count

    @property
    def rows_total(self) -> int:
        """Cell rows of the whole data matrix: ``cells_y`` for each copy."""
        return self.cells_y * self.copies

    def cell_centres_px(self) -> np.ndarray:
        """Centres of the default-mode data cells, row-major, as (rows_total*cells_x, 2) pixels.

        Copy ``k`` holds rows ``k * cells_y`` to ``(k + 1) * cells_y - 1``.
        """
        x0, y0, x1, y1 = self.data_rect_px
        xs = x0 + (np.arange(self.cells_x) + 0.5) * (x1 - x0) / self.cells_x
        ys = y0 + (np.arange(self.rows_total) + 0.5) * (y1 - y0) / self.rows_total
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
