"""Decoding the default mode's data matrix, which holds the packet twice, one copy above the other.

An untorn frame shows the same packet in every copy, and their average has the better signal.
A rolling-shutter frame torn across a display refresh shows one packet above the tear and the
next below it, so a copy that lies wholly on one side decodes alone. A frame exposed across
the change blends the two packets over the whole matrix (close to the camera, where the panel
spans few of the readout's rows, every row is blended); knowing the last packet's cells, the
next one can still be read (:func:`~oisac.link.modulation.unmix`, on cells placed between their
neighbourhood's black and white). A blend that decodes as one packet is read once more against
that packet, for the other: the newer of the two is the result, and the packet the next blend is
read against. A word mixed from two packets fails the Reed-Solomon decoder or the check, so a
mix is never accepted.

A glossy panel mirrors the room's lamps, and under the reflection a black cell can read brighter
than a white one elsewhere. When no other read decodes, the cells are read once more against
each cell's neighbourhood (:func:`~oisac.link.modulation.level`), within the same number of
decodings per image (each a forgery chance with a key); an evenly lit matrix decodes before.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np

from oisac.errors import DecodeError
from oisac.link.auth import FreshnessVerifier
from oisac.link.codec import decode_default_word
from oisac.link.layout import ScreenLayout
from oisac.link.modulation import CellModem, level, span_level, unmix
from oisac.link.packet import SEQ_MODULUS, Packet, VelocityLimits
from oisac.link.params import DEFAULT_PARAMS, DetectorParams

__all__ = ["CopyDecoder"]

MIN_CELL_CONTRAST = 10.0  # least white-black spread of the data cells, grey levels
MIN_UNMIXED_SPREAD = 0.5  # least spread of re-read blended cells, in class spreads
# An image that decoded is re-read for a second packet only if this fraction of its cells lies
# over BLEND_GAP (of the black-white span) off the decoded packet's levels. A second packet
# differs from the first in half the cells of the copies it shows, and re-reads only where its
# weight splits a class by 0.2 of the span (modulation's _UNMIX_SPLIT).
BLEND_CELLS = 0.125
BLEND_GAP = 0.1


class CopyDecoder:
    """The packet from the cells of every copy; remembers the last packet's cells.

    Args:
        layout: Screen layout (``cells_x``, ``cells_y`` per copy, ``copies``).
        limits: Velocity range of the quantiser.
        verifier: With a key: the freshness verifier every decoding goes through.
        params: ``level_window`` and ``level_floor`` (reads against each cell's neighbourhood),
            ``blend_window``, ``blend_second_read`` and ``blend_max_age`` are used.
    """

    def __init__(
        self,
        layout: ScreenLayout,
        limits: VelocityLimits,
        verifier: FreshnessVerifier | None,
        params: DetectorParams = DEFAULT_PARAMS,
    ) -> None:
        self.layout = layout
        self.limits = limits
        self.verifier = verifier
        self.params = params
        self.modem = CellModem(layout.cells_x, layout.cells_y)
        self._mask = layout.check_mask  # the layout's id, folded into the packet's check
        self._older: np.ndarray | None = None  # cells of the last decoded packet, all copies
        self._since = 0  # images begun since a packet last decoded
        self._bands = np.repeat(np.arange(layout.rows_total) // 2, layout.cells_x)  # two rows a band

    def decode(
        self, cell_means: np.ndarray, timings: dict[str, float], budget: list[int]
    ) -> tuple[Packet | None, float, str]:
        """Try the copies until one decodes.

        Args:
            cell_means: (rows_total * cells_x,) mean intensity of every cell, row-major.
            timings: Stage times to add to (``demodulate``, ``decode``), seconds.
            budget: One-element list: decodings left for this image (each is a forgery chance
                with a key); decremented in place.

        Returns:
            The packet (None if no attempt decodes), the best white-black spread of the cells,
            and why nothing decoded (the last attempt's reason).
        """
        reason = "no contrast in the data matrix"
        best_contrast = 0.0
        seen: list[np.ndarray] = []
        for means, least, plain in self._attempts(cell_means, budget):
            t = time.perf_counter()
            if budget[0] <= 0:  # no decoding left: only the spread of a plain read counts
                if plain:
                    best_contrast = max(best_contrast, self.modem.spread(means))
                    timings["demodulate"] = timings.get("demodulate", 0.0) + time.perf_counter() - t
                continue
            bits, confidence, contrast = self.modem.demodulate(means)
            timings["demodulate"] = timings.get("demodulate", 0.0) + time.perf_counter() - t
            if plain:  # grey levels; a re-read's spread is in class spreads
                best_contrast = max(best_contrast, contrast)
            got, reason = self._try(bits, confidence, contrast, least, seen, timings, budget, reason)
            if got is None:
                continue
            packet, cells = got
            if plain and self.params.blend_second_read:  # a blend read as one packet: the other, if newer
                newer = self._newer(cell_means, packet, cells, seen, timings, budget)
                packet, cells = newer or got
            self._older, self._since = cells, 0
            return packet, contrast, ""
        return None, best_contrast, reason

    def _try(
        self,
        bits: np.ndarray,
        confidence: np.ndarray,
        contrast: float,
        least: float,
        seen: list[np.ndarray],
        timings: dict[str, float],
        budget: list[int],
        reason: str,
    ) -> tuple[tuple[Packet, np.ndarray] | None, str]:
        """One decoding of demodulated bits, within the budget: the packet and its cells, or why not.

        Bits with a spread under ``least``, or that read as an earlier attempt did (they tell
        nothing new), are not decoded; ``reason`` is then given back unchanged.
        """
        if contrast < least or any(np.array_equal(bits, b) for b in seen) or budget[0] <= 0:
            return None, reason
        seen.append(bits)
        budget[0] -= 1
        t = time.perf_counter()
        try:
            packet, word = decode_default_word(bits, confidence, self.limits, self.verifier, self._mask)
        except DecodeError as err:
            return None, str(err)
        finally:
            timings["decode"] = timings.get("decode", 0.0) + time.perf_counter() - t
        # the cells as shown: the corrected word's, not the read's
        return (packet, np.tile(self.modem.pattern(word).ravel() > 0, self.layout.copies)), ""

    def _newer(
        self,
        cell_means: np.ndarray,
        packet: Packet,
        cells: np.ndarray,
        seen: list[np.ndarray],
        timings: dict[str, float],
        budget: list[int],
    ) -> tuple[Packet, np.ndarray] | None:
        """The other packet of a blend that decoded as ``packet`` (its ``cells``), if it is newer.

        The copies averaged, then each alone; a read whose cells fall on ``packet``'s own (a copy
        of it in a torn frame) is not decoded. An image of one screen frame, whose cells lie at
        their own packet's levels, is not re-read at all.
        """
        if not _off_levels(cell_means, cells):
            return None
        own = cells[: self.modem.n_bits]
        for means in self._reads(self._unmixed(cell_means, cells)):
            if budget[0] <= 0:
                return None
            if np.array_equal(means > 0, own):
                continue
            bits, confidence, contrast = self.modem.demodulate(means)
            got, _ = self._try(bits, confidence, contrast, MIN_UNMIXED_SPREAD, seen, timings, budget, "")
            if got is not None and _is_newer(got[0], packet):
                return got
        return None

    def _unmixed(self, cell_means: np.ndarray, older: np.ndarray) -> np.ndarray:
        """The cells re-read as the newer frame of a blend with ``older``, one row per copy."""
        lay = self.layout
        z = span_level(cell_means, lay.rows_total, lay.cells_x, self.params.blend_window)
        return unmix(z, older, self._bands).reshape(lay.copies, -1)

    @property
    def last_cells(self) -> np.ndarray | None:
        """Cells of the last decoded packet, all copies (what a blend is re-read against)."""
        return self._older

    @last_cells.setter
    def last_cells(self, cells: np.ndarray | None) -> None:
        self._older = cells

    def next_image(self) -> None:
        """A new camera image begins (the last packet ages by one image)."""
        self._since += 1

    def _attempts(
        self, cell_means: np.ndarray, budget: list[int]
    ) -> Iterator[tuple[np.ndarray, float, bool]]:
        """Cell values to demodulate, each with its least spread and whether it is a plain read.

        The copies averaged and each alone; then, if a packet was decoded within the last
        ``blend_max_age`` images, the same re-read as the newer frame of a blend of that packet
        and the next; then against each cell's neighbourhood. Those after the plain reads are
        made only while ``budget`` (read when they are due) has decodings left: their spread is
        not reported.
        """
        copies = cell_means.reshape(self.layout.copies, -1)
        yield from ((means, MIN_CELL_CONTRAST, True) for means in self._reads(copies))
        if self._older is not None and self._since <= self.params.blend_max_age and budget[0] > 0:
            z = self._unmixed(cell_means, self._older)
            yield from ((means, MIN_UNMIXED_SPREAD, False) for means in self._reads(z))
        if budget[0] > 0:
            p, lay = self.params, self.layout
            z = level(cell_means, lay.rows_total, lay.cells_x, p.level_window, p.level_floor)
            levelled = z.reshape(lay.copies, -1)
            yield from ((means, MIN_UNMIXED_SPREAD, False) for means in self._reads(levelled))

    @staticmethod
    def _reads(copies: np.ndarray) -> Iterator[np.ndarray]:
        """The copies averaged, then each alone (one copy: itself)."""
        if len(copies) > 1:
            yield copies.mean(axis=0)
        yield from copies


def _off_levels(cell_means: np.ndarray, cells: np.ndarray) -> bool:
    """Whether over BLEND_CELLS of the cells lie over BLEND_GAP off the decoded packet's levels.

    The levels: the 90th percentile of the cells it shows white and the 10th of those it shows
    black (a blend's cells of the other packet lie between them). A cheap test against the
    whole matrix, so that an image of one screen frame costs almost nothing more; light the
    room adds unevenly makes it pass too, and then costs only the re-read.
    """
    white, black = cell_means[cells], cell_means[~cells]
    if white.size < 2 or black.size < 2:
        return True
    k_hi, k_lo = int(0.9 * (white.size - 1)), int(0.1 * (black.size - 1))
    hi = float(np.partition(white, k_hi)[k_hi])
    lo = float(np.partition(black, k_lo)[k_lo])
    span = hi - lo
    if span <= 0.0:
        return True
    off = np.count_nonzero(white < hi - BLEND_GAP * span) + np.count_nonzero(black > lo + BLEND_GAP * span)
    return bool(off >= BLEND_CELLS * cells.size)


def _is_newer(packet: Packet, than: Packet) -> bool:
    """Whether ``packet``'s sequence number follows ``than``'s (within half the modulus)."""
    if packet.seq is None or than.seq is None:
        return False
    return 0 < (packet.seq - than.seq) % SEQ_MODULUS < SEQ_MODULUS // 2
