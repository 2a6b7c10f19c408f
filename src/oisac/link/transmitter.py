"""The leader's screen: renders the exact frame the panel shows for a packet.

The markers and stripes never change, so they are drawn once; a frame is a copy of that
static image with the data matrix scaled into its rectangle (nearest neighbour, so every
screen pixel is either a cell's or a block's exact value).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import cv2
import numpy as np

from oisac.errors import InputError
from oisac.link.auth import LinkKey
from oisac.link.codec import DEFAULT_CODED_BITS, PAPER_CODED_BITS, encode_default, encode_paper
from oisac.link.layout import ScreenLayout
from oisac.link.modulation import CellModem, FftModem
from oisac.link.packet import SEQ_MODULUS, Mode, Packet, VelocityLimits

__all__ = ["FrameRenderer"]

WHITE = 255
BLACK = 0


def _fill(img: np.ndarray, rect: np.ndarray | tuple[float, ...], value: int) -> None:
    x0, y0, x1, y1 = (int(round(c)) for c in rect)
    img[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)] = value


class FrameRenderer:
    """Renders screen frames for one layout and mode.

    Args:
        layout: Screen layout shared with the receiver (in default mode, its id is folded into
            every packet's check, so a receiver with another layout refuses the packets).
        mode: ``paper`` or ``default`` modulation and coding.
        limits: Velocity range of the quantiser.
        key: Shared key (default mode): every frame is authenticated and carries the next
            value of the renderer's frame counter instead of the packet's ``seq``.
        counter: The frame counter's first value (keep it across restarts: the receiver
            refuses counters that are not newer).
        clock: With a key: make the counter a clock counter, the leader's clock in
            milliseconds (``clock`` returns seconds, e.g. ``time.time``; the counter still
            advances by at least one per frame). Receivers with a synchronised clock then
            need no saved state, and a restarted leader needs none either.
    """

    def __init__(
        self,
        layout: ScreenLayout | None = None,
        mode: Mode | str = Mode.DEFAULT,
        limits: VelocityLimits | None = None,
        key: LinkKey | None = None,
        counter: int = 0,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.mode = Mode.parse(mode)
        self.layout = layout or ScreenLayout.for_mode(self.mode)
        if key is not None and self.mode is not Mode.DEFAULT:
            raise InputError("authenticated packets need the default mode (paper mode has no room for a tag)")
        self.key = key
        if isinstance(counter, bool) or not isinstance(counter, int) or counter < 0:
            raise InputError(f"counter must be a non-negative integer, got {counter!r}")
        self.counter = counter
        self.clock = clock
        self.limits = limits or VelocityLimits()
        self.cell_modem = CellModem(self.layout.cells_x, self.layout.cells_y)
        self.fft_modem = FftModem()
        if self.mode is Mode.DEFAULT and self.cell_modem.n_bits != DEFAULT_CODED_BITS:
            raise InputError(
                f"default mode needs {DEFAULT_CODED_BITS} cells, layout has {self.cell_modem.n_bits}"
            )
        if self.fft_modem.n_bits != PAPER_CODED_BITS:
            raise InputError("paper mode modem does not match the paper's 64 coded bits")
        self._static = self._draw_static()
        x0, y0, x1, y1 = (int(round(c)) for c in self.layout.data_rect_px)
        self._data_slice = (slice(y0, y1), slice(x0, x1))
        self._data_size = (x1 - x0, y1 - y0)

    def _draw_static(self) -> np.ndarray:
        lay = self.layout
        img = np.full((lay.height_px, lay.width_px), BLACK, dtype=np.uint8)
        for cx, cy in lay.marker_centres_px:
            for level, value in enumerate((WHITE, BLACK, WHITE)):
                hx = lay.marker_w_px / 2 - level * lay.module_x_px
                hy = lay.marker_h_px / 2 - level * lay.module_y_px
                _fill(img, (cx - hx, cy - hy, cx + hx, cy + hy), value)
        centres = lay.marker_centres_px
        for i, j, count in lay.edges:
            for k, rect in enumerate(lay.stripe_rects_px(centres[i], centres[j], count)):
                _fill(img, rect, WHITE if k % 2 == 0 else BLACK)
        img.setflags(write=False)
        return img

    @property
    def static_frame(self) -> np.ndarray:
        """The frame without data (read-only), (height_px, width_px) uint8."""
        return self._static

    def data_matrix(self, packet: Packet) -> np.ndarray:
        """The small pixel matrix for ``packet`` before scaling to the data rectangle.

        Raises:
            InputError: The packet is out of range for the mode.
        """
        if self.key is not None:
            if self.clock is not None:
                self.counter = max(self.counter, int(self.clock() * 1000.0))
            packet = replace(packet, seq=self.counter % SEQ_MODULUS)
        packet.check(self.limits, self.mode)
        if self.mode is Mode.DEFAULT:
            mask = self.layout.check_mask  # zero for the default layout
            if self.key is None:
                bits = encode_default(packet, self.limits, layout_mask=mask)
            else:
                bits = encode_default(packet, self.limits, self.key, self.counter, mask)
                self.counter += 1
            # the copies one above the other: a frame torn across a refresh keeps one whole
            return np.tile(self.cell_modem.pattern(bits), (self.layout.copies, 1))
        return self.fft_modem.pattern(encode_paper(packet, self.limits))

    def render(self, packet: Packet, out: np.ndarray | None = None) -> np.ndarray:
        """Render the full screen frame for ``packet``.

        Args:
            packet: What to show; ``seq`` is required in default mode.
            out: Optional (height_px, width_px) uint8 buffer to draw into (no allocation).

        Returns:
            (height_px, width_px) uint8 grey frame, white 255, black 0.
        """
        matrix = self.data_matrix(packet)
        shape = self._static.shape
        if out is None:
            out = self._static.copy()
        else:
            if out.shape != shape or out.dtype != np.uint8:
                raise InputError(f"render: out must be a {shape} uint8 array")
            np.copyto(out, self._static)
        out[self._data_slice] = _nearest(matrix, self._data_size)
        return out


def _nearest(matrix: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``matrix`` scaled to ``size`` (width, height) by nearest neighbour, as ``cv2.resize`` does.

    A whole number of pixels a cell (the built-in layouts) is a repeat of each row and column,
    to the bit what ``INTER_NEAREST`` gives and a sixth of its time on a 1920 x 1080 screen.
    """
    rows, cols = matrix.shape
    width, height = size
    if height % rows == 0 and width % cols == 0:
        return np.repeat(np.repeat(matrix, height // rows, axis=0), width // cols, axis=1)
    return np.asarray(cv2.resize(matrix, size, interpolation=cv2.INTER_NEAREST))
