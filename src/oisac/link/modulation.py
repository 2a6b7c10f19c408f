"""Modulation: coded bits to the pixel matrix and back.

``CellModem`` (default mode) shows each coded bit as one black or white cell, whitened by a
fixed PN9 sequence so that every frame is about half white; a byte fills a 4 x 2 block of
cells, so a local blur or glare spot costs few Reed-Solomon symbols.

``FftModem`` (paper mode, PixNet-like) puts the bits as QPSK symbols on low-frequency bins of
an N x N spectrum with Hermitian symmetry, so the inverse 2-D FFT is a real intensity pattern;
the receiver takes the 2-D FFT of the rectified matrix and reads the signs back.
"""

from __future__ import annotations

import bisect
from functools import lru_cache

import numpy as np

from oisac.errors import InputError

__all__ = ["CellModem", "FftModem", "level", "span_level", "unmix"]


def _pn9(n: int) -> np.ndarray:
    """First ``n`` bits of the PN9 sequence x^9 + x^5 + 1 (seed all ones)."""
    state = 0x1FF
    out = np.empty(n, dtype=np.uint8)
    for i in range(n):
        out[i] = state & 1
        feedback = (state ^ (state >> 5)) & 1
        state = (state >> 1) | (feedback << 8)
    return out


class CellModem:
    """Binary cells in a ``cells_y x cells_x`` grid (default mode).

    Args:
        cells_x: Cells per row (a multiple of 4).
        cells_y: Rows of cells (a multiple of 2).
    """

    def __init__(self, cells_x: int, cells_y: int, sharpen: float = 0.5) -> None:
        if cells_x % 4 or cells_y % 2:
            raise InputError("CellModem: cells_x must be a multiple of 4 and cells_y of 2")
        self.cells_x = cells_x
        self.cells_y = cells_y
        self.n_bits = cells_x * cells_y
        self.sharpen = sharpen
        self._whitening = _pn9(self.n_bits)
        # cell index (row-major) of coded bit k: byte b fills a 4 x 2 block
        blocks_x = cells_x // 4
        order = np.empty(self.n_bits, dtype=np.int64)
        for k in range(self.n_bits):
            byte, bit = divmod(k, 8)
            by, bx = divmod(byte, blocks_x)
            row = by * 2 + bit // 4
            col = bx * 4 + bit % 4
            order[k] = row * cells_x + col
        self._cell_of_bit = order

    def pattern(self, bits: np.ndarray) -> np.ndarray:
        """Cell image for ``bits``: (cells_y, cells_x) uint8, 255 for white, 0 for black."""
        flat = np.asarray(bits, dtype=np.uint8).ravel()
        if flat.size != self.n_bits:
            raise InputError(f"CellModem needs {self.n_bits} bits, got {flat.size}")
        cells = np.empty(self.n_bits, dtype=np.uint8)
        cells[self._cell_of_bit] = flat ^ self._whitening
        return (cells * 255).reshape(self.cells_y, self.cells_x)

    def demodulate(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Bits from per-cell intensities.

        Args:
            samples: (cells_y * cells_x,) mean intensity of each cell, row-major.

        Returns:
            ``(bits, byte_confidence, contrast)``: (n_bits,) uint8 bits, (n_bits/8,) confidence
            of each byte (distance of its least certain cell from the threshold, in units of
            the white-black spread), and the spread itself in intensity units.
        """
        s, thr, spread = self._sharpened(samples)
        cells = (s > thr).astype(np.uint8)
        bits = cells[self._cell_of_bit] ^ self._whitening
        margin = np.abs(s[self._cell_of_bit] - thr) / max(spread, 1e-9)
        return bits, margin.reshape(-1, 8).min(axis=1), spread

    def spread(self, samples: np.ndarray) -> float:
        """The white-black spread :meth:`demodulate` would report for ``samples``, alone."""
        return self._sharpened(samples)[2]

    def _sharpened(self, samples: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The samples after the blur equaliser, their threshold and white-black spread."""
        s = np.asarray(samples, dtype=np.float64).ravel()
        if s.size != self.n_bits:
            raise InputError(f"CellModem needs {self.n_bits} samples, got {s.size}")
        thr, spread, black = _two_means(s)
        if self.sharpen and spread > 0:
            # undo some of the blur between neighbouring cells (a zero-forcing-like
            # equaliser on the cell grid); outside the matrix is the black margin
            grid = np.pad(s.reshape(self.cells_y, self.cells_x), 1, constant_values=black)
            around = 0.25 * (grid[:-2, 1:-1] + grid[2:, 1:-1] + grid[1:-1, :-2] + grid[1:-1, 2:])
            s = s + self.sharpen * (s - around.ravel())
            thr, spread, _ = _two_means(s)
        return s, thr, spread


#: Least spread of a class's two clusters, as a fraction of the full white-black span, to split it.
_UNMIX_SPLIT = 0.2


def unmix(samples: np.ndarray, older: np.ndarray, band: np.ndarray) -> np.ndarray:
    """Cell samples re-read for the newer of two screen frames that one camera frame blended.

    A camera frame exposed across a screen change integrates both frames: a cell reads
    ``w * A + (1 - w) * B`` (older cell A, newer B, both 0 or 1) with a weight ``w`` that drifts
    over the rows (rolling shutter, the LCD's response). Knowing A, a cell with A = 1 reads ``w``
    or 1, one with A = 0 reads 0 or ``1 - w``: within a band of rows, where ``w`` is nearly one
    value, a two-class threshold per A class tells B's white cells from its black ones.

    Args:
        samples: (N,) mean intensity of each cell.
        older: (N,) the older frame's cells (True for white), e.g. the last decoded packet's.
        band: (N,) band index of each cell, a non-negative integer (cells of a band share their
            blend weight).

    Returns:
        (N,) signed distance of each cell from its class's threshold, in units of the class's
        spread (positive where B is white; 0 where a class has no spread).
    """
    s = np.asarray(samples, dtype=np.float64).ravel()
    # about a quarter of the cells are black (white) in both frames: the full levels, the 5th
    # and 95th percentiles (interpolated between the nearest ranks)
    lo, hi = (float(v) for v in np.interp([0.05, 0.95], np.linspace(0.0, 1.0, s.size), np.sort(s)))
    span = max(hi - lo, 1e-9)
    # one class per band and older value: what a threshold of its own splits
    a = np.asarray(older, dtype=bool).ravel()
    group = np.asarray(band, dtype=np.int64).ravel() * 2 + a
    thr, spread, mean = _grouped_two_means(s, group)
    one = spread[group] < _UNMIX_SPLIT * span
    # one cluster only: B is the same in all these cells; it is A's own level (full white for
    # A = 1, full black for A = 0) if B equals A, else blended
    m = mean[group]
    same = np.where(a, hi - m, m - lo) < _UNMIX_SPLIT * span
    clustered = np.where(same == a, 1.0, -1.0)
    split = (s - thr[group]) / np.where(one, 1.0, spread[group])
    return np.asarray(np.where(one, clustered, split), dtype=np.float64)


def _grouped_two_means(s: np.ndarray, group: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_two_means` of each group of samples at once: thresholds, spreads and means.

    Args:
        s: (N,) samples.
        group: (N,) group index of each sample, 0 to G - 1 (G - 1 the largest given).

    Returns:
        (G,) threshold, white-black spread (0 for a group that does not split, or is empty)
        and mean.
    """
    g = group.ravel()
    n_groups = int(g.max()) + 1
    count = np.bincount(g, minlength=n_groups).astype(np.float64)
    total = np.bincount(g, weights=s, minlength=n_groups)
    # each group's least and greatest sample, from the samples ordered by group
    order = np.argsort(g, kind="stable")
    used = np.flatnonzero(count > 0)
    starts = np.concatenate([[0], np.cumsum(count[used])[:-1]]).astype(np.int64)
    thr = np.zeros(n_groups)
    thr[used] = 0.5 * (np.minimum.reduceat(s[order], starts) + np.maximum.reduceat(s[order], starts))
    spread = np.zeros(n_groups)
    live = np.ones(n_groups, dtype=bool)
    for step in range(5):  # four updates of the threshold, then the class means at the last
        dark = s <= thr[g]
        n_dark = np.bincount(g, weights=dark, minlength=n_groups)
        sum_dark = np.bincount(g, weights=np.where(dark, s, 0.0), minlength=n_groups)
        live &= (n_dark > 0) & (n_dark < count)  # a group all on one side: one cluster
        lo_mean = sum_dark / np.maximum(n_dark, 1.0)
        hi_mean = (total - sum_dark) / np.maximum(count - n_dark, 1.0)
        spread = np.where(live, hi_mean - lo_mean, 0.0)
        if step < 4:
            thr = np.where(live, 0.5 * (lo_mean + hi_mean), thr)
    return thr, spread, total / np.maximum(count, 1.0)


def span_level(samples: np.ndarray, rows: int, cols: int, window: int) -> np.ndarray:
    """Cell samples placed between the darkest and brightest cells of their own neighbourhood.

    What :func:`unmix` reads. A frame exposed across a screen change shows four levels (black,
    white and the two blends), so the two-class split of :func:`level` does not find a block's
    black and white; but a block of ``window x window`` cells almost always holds a cell black
    in both frames and one white in both (each a quarter of the cells), and the light a room adds
    to the panel (a flare, a reflection, backlight bleed) is nearly one value over it. Each
    block's black level is the mean of its two darkest cells and its white level that of its two
    brightest.

    Args:
        samples: (rows * cols,) mean intensity of each cell, row-major.
        rows: Rows of cells (every copy of the matrix, stacked).
        cols: Cells per row.
        window: Side of the block of cells around each cell, cells (odd, at least 3); a block
            at the matrix's edge is moved inwards to lie within it.

    Returns:
        (rows * cols,) each cell's place between its block's black (0) and white (1) levels.
    """
    s = np.asarray(samples, dtype=np.float64).ravel()
    blocks = s[_block_cells(rows, cols, window)]
    n = blocks.shape[1]
    v = np.partition(blocks, (1, n - 2), axis=1)
    lo = 0.5 * (v[:, 0] + v[:, 1])
    hi = 0.5 * (v[:, -2] + v[:, -1])
    return np.asarray((s - lo) / np.maximum(hi - lo, 1e-9), dtype=np.float64)


@lru_cache(maxsize=8)
def _block_cells(rows: int, cols: int, window: int) -> np.ndarray:
    """(rows * cols, window**2) index of the cells of each cell's block.

    A block near the matrix's edge is moved inwards, so that it holds ``window**2`` distinct
    cells (a mirrored block holds as few as ``(window // 2 + 1)**2``, and is the likelier to
    miss a cell black or white in both frames); a window wider than the matrix is cut to it.
    """
    wy, wx = min(window, rows), min(window, cols)
    top = np.clip(np.arange(rows) - wy // 2, 0, rows - wy)
    left = np.clip(np.arange(cols) - wx // 2, 0, cols - wx)
    ys = top[:, None] + np.arange(wy)[None, :]  # (rows, wy)
    xs = left[:, None] + np.arange(wx)[None, :]  # (cols, wx)
    cells = ys[:, None, :, None] * cols + xs[None, :, None, :]  # (rows, cols, wy, wx)
    return np.ascontiguousarray(cells.reshape(rows * cols, wy * wx))


def level(samples: np.ndarray, rows: int, cols: int, window: int, floor: float) -> np.ndarray:
    """Cell samples re-read against the black and white levels of their own neighbourhood.

    A glossy panel mirrors the room's lamps: a bright, smooth spot adds light to every cell under
    it, so that a black cell there can read brighter than a white one elsewhere and one
    threshold for the whole matrix fails (as uneven light fails a global threshold on a QR
    code). Within a ``window x window`` block of cells the added light is nearly one value, and
    the whitened cells are about half white: a two-class split of the block gives the local
    black and white levels, and each cell is placed between them.

    Args:
        samples: (rows * cols,) mean intensity of each cell, row-major.
        rows: Rows of cells (every copy of the matrix, stacked).
        cols: Cells per row.
        window: Side of the block of cells around each cell, cells (odd, at least 3); blocks
            are mirrored at the matrix's edges.
        floor: Least local white-black spread, as a fraction of the whole matrix's (a block
            that happens to be nearly one colour would otherwise stretch its noise).

    Returns:
        (rows * cols,) each cell's place between its block's black (0) and white (1) levels.
    """
    s = np.asarray(samples, dtype=np.float64).reshape(rows, cols)
    r = window // 2
    blocks = np.lib.stride_tricks.sliding_window_view(np.pad(s, r, mode="reflect"), (window, window))
    v = blocks.reshape(rows * cols, window * window)
    thr = 0.5 * (v.min(axis=1) + v.max(axis=1))
    lo = hi = thr
    total = v.sum(axis=1)
    for _ in range(4):  # each block's two-class split (as _two_means, with three updates)
        dark = v <= thr[:, None]
        n_dark = dark.sum(axis=1)
        sum_dark = np.where(dark, v, 0.0).sum(axis=1)
        n_light = v.shape[1] - n_dark
        lo = np.where(n_dark > 0, sum_dark / np.maximum(n_dark, 1), thr)
        hi = np.where(n_light > 0, (total - sum_dark) / np.maximum(n_light, 1), thr)
        thr = 0.5 * (lo + hi)
    whole = _two_means(s.ravel())[1]
    spread = np.maximum(hi - lo, max(floor * whole, 1e-9))
    return np.asarray((s.ravel() - lo) / spread, dtype=np.float64)


def _two_means(s: np.ndarray) -> tuple[float, float, float]:
    """Threshold, white-black spread and black level of two-class samples (whitened data)."""
    v = np.sort(s)
    prefix = np.concatenate([[0.0], np.cumsum(v)]).tolist()
    n = v.size
    values = v.tolist()
    thr = 0.5 * (values[0] + values[-1])
    lo_mean = hi_mean = thr
    for step in range(5):  # four updates of the threshold, then the class means at the last
        k = bisect.bisect_right(values, thr)  # samples <= thr
        if k == 0 or k == n:
            return thr, 0.0, thr
        lo_mean, hi_mean = prefix[k] / k, (prefix[n] - prefix[k]) / (n - k)
        if step < 4:
            thr = 0.5 * (lo_mean + hi_mean)
    return thr, hi_mean - lo_mean, lo_mean


class FftModem:
    """QPSK on the lowest 2-D frequency bins of an ``n x n`` matrix (paper mode).

    Args:
        n: Matrix side in blocks.
        n_bits: Number of bits (even); ``n_bits / 2`` bins are used.
    """

    def __init__(self, n: int = 16, n_bits: int = 64) -> None:
        if n_bits % 2:
            raise InputError("FftModem: n_bits must be even")
        half = n // 2
        bins = [(kx, ky) for ky in range(0, half) for kx in range(-half + 1, half) if ky > 0 or kx > 0]
        bins.sort(key=lambda k: (k[0] ** 2 + k[1] ** 2, k[1], k[0]))
        if len(bins) < n_bits // 2:
            raise InputError("FftModem: matrix too small for the number of bits")
        self.n = n
        self.n_bits = n_bits
        self._bins = np.array(bins[: n_bits // 2], dtype=np.int64)

    def pattern(self, bits: np.ndarray) -> np.ndarray:
        """Intensity matrix for ``bits``: (n, n) uint8 spanning the full display range."""
        flat = np.asarray(bits, dtype=np.float64).ravel()
        if flat.size != self.n_bits:
            raise InputError(f"FftModem needs {self.n_bits} bits, got {flat.size}")
        symbols = (2 * flat[0::2] - 1) + 1j * (2 * flat[1::2] - 1)
        spectrum = np.zeros((self.n, self.n), dtype=np.complex128)
        ky, kx = self._bins[:, 1], self._bins[:, 0]
        spectrum[ky % self.n, kx % self.n] = symbols
        spectrum[(-ky) % self.n, (-kx) % self.n] = np.conj(symbols)
        field = np.fft.ifft2(spectrum).real
        field /= np.abs(field).max()
        return np.clip(np.round(127.5 + 127.5 * field), 0, 255).astype(np.uint8)

    def demodulate(self, grid: np.ndarray) -> np.ndarray:
        """Bits from an (n, n) rectified intensity matrix: (n_bits,) uint8."""
        g = np.asarray(grid, dtype=np.float64)
        if g.shape != (self.n, self.n):
            raise InputError(f"FftModem needs a {self.n}x{self.n} matrix, got {g.shape}")
        spectrum = np.fft.fft2(g - g.mean())
        values = spectrum[self._bins[:, 1] % self.n, self._bins[:, 0] % self.n]
        bits = np.empty(self.n_bits, dtype=np.uint8)
        bits[0::2] = values.real > 0
        bits[1::2] = values.imag > 0
        return bits
