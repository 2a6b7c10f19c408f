"""Decoding the default mode's data matrix, which holds the packet twice, one copy above the other.

An untorn frame shows the same packet in every copy, and their average has the better signal.
A rolling-shutter frame torn across a display refresh shows one packet above the tear and the
next below it, so a copy that lies wholly on one side decodes alone. A frame exposed across
the change blends the two packets over the whole matrix; knowing the last packet's cells, the
next one can still be read (:func:`~oisac.link.modulation.unmix`). A word mixed from two packets
fails the Reed-Solomon decoder or the check, so a mix is never accepted.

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
from oisac.link.codec import decode_default
from oisac.link.layout import ScreenLayout
from oisac.link.modulation import CellModem, level, unmix
from oisac.link.packet import Packet, VelocityLimits
from oisac.link.params import DEFAULT_PARAMS, DetectorParams

__all__ = ["CopyDecoder"]

MIN_CELL_CONTRAST = 10.0  # least white-black spread of the data cells, grey levels
MIN_UNMIXED_SPREAD = 0.5  # least spread of re-read blended cells, in class spreads


class CopyDecoder:
    """The packet from the cells of every copy; remembers the last packet's cells.

    Args:
        layout: Screen layout (``cells_x``, ``cells_y`` per copy, ``copies``).
        limits: Velocity range of the quantiser.
        verifier: With a key: the freshness verifier every decoding goes through.
        params: ``level_window`` and ``level_floor`` (reads against each cell's neighbourhood)
            and ``blend_max_age`` are used.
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
            # a copy that reads as an earlier attempt did tells nothing new
            if contrast < least or any(np.array_equal(bits, b) for b in seen) or budget[0] <= 0:
                continue
            seen.append(bits)
            budget[0] -= 1
            t = time.perf_counter()
            try:
                packet = decode_default(bits, confidence, self.limits, self.verifier, self._mask)
            except DecodeError as err:
                reason = str(err)
                continue
            finally:
                timings["decode"] = timings.get("decode", 0.0) + time.perf_counter() - t
            self._older = np.tile(self.modem.pattern(bits).ravel() > 0, self.layout.copies)
            self._since = 0
            return packet, contrast, ""
        return None, best_contrast, reason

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
            z = unmix(cell_means, self._older, self._bands).reshape(self.layout.copies, -1)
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
