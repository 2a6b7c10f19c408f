"""The receiver's book-keeping of one image: the screens found, and what their search left."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from oisac.link.params import DetectorParams
from oisac.link.results import MarkerCandidate, RxResult

__all__ = ["Found", "ImageSearch", "PassFinds"]


@dataclass(frozen=True)
class Found:
    """A screen found in an image: centres, screen-to-image homography, ring fits, size.

    ``low``: found by a low-contrast pass, whose weaker checks let more look-alikes through:
    such a screen is reported (and followed) only if its packet decodes.
    """

    points: np.ndarray
    homography: np.ndarray
    rings: np.ndarray | None
    size: float
    tracked: bool
    low: bool = False


@dataclass(frozen=True)
class PassFinds:
    """One pass of the search: its candidates, short edges and settings.

    The whole image's passes are kept in :class:`ImageSearch` for completing screens.
    """

    cands: list[MarkerCandidate]
    shorts: set[tuple[int, int]] | None  # None: not computed (fewer than four candidates)
    params: DetectorParams  # the pass's (the receiver's, or the low-contrast passes')
    rotation: int
    low: bool


@dataclass
class ImageSearch:
    """Book-keeping of one image's search: what was decoded, what is left, how much work."""

    budget: list[int]  # copy decodings left (one-element list, decremented by the copies)
    budget_start: int
    counters: dict[str, int]
    tried: list[np.ndarray] = field(default_factory=list)  # points of the screens decoded
    audit: bool = False  # keyed and tracking: search the whole image too
    full: bool = False  # the whole image was searched
    decoded: bool = False  # a packet was accepted
    found: list[tuple[Found, RxResult, int | None]] = field(default_factory=list)
    cells: dict[int, np.ndarray | None] = field(default_factory=dict)  # decoded screens' cells
    passes: list[PassFinds] = field(default_factory=list)  # whole-image passes, for completion
