"""What the receiver reports for one camera image: the result and its sightings."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from oisac.link.packet import Packet

__all__ = ["MarkerCandidate", "RxResult", "RxStatus", "Sighting"]

RxStatus = Literal["ok", "no_markers", "bad_packet"]


@dataclass(frozen=True)
class Sighting:
    """One screen whose packet decoded (authenticated, with a key) in an image.

    Attributes:
        points: (4, 2) marker centres A, B, C, D, raw image pixels.
        packet: The decoded packet.
        counter: The full authenticated counter with a key, None without.
        tracked: Found in the tracking window.
    """

    points: np.ndarray  # (4, 2) marker centres A, B, C, D, raw image pixels
    packet: Packet
    counter: int | None  # the full authenticated counter with a key, None without
    tracked: bool  # found in the tracking window


@dataclass(frozen=True)
class RxResult:
    """What the receiver got from one image.

    Attributes:
        status: ``ok``, ``no_markers`` or ``bad_packet``.
        points: (4, 2) marker centres A, B, C, D in raw image pixels, or None.
        packet: The accepted packet, or None.
        reason: Why there is no packet (empty when ``ok``).
        timings: Seconds spent per stage (``gray``, ``follow`` (re-fitting last frame's
            markers), ``search`` (binarise and contours), ``match``, ``demodulate``,
            ``decode``, ``total``).
        tracked: The screen was found in the tracking window.
        contrast: White-black spread of the data cells in grey levels (0 if not decoded).
        sightings: Every screen of the image whose packet decoded, the primary one (this
            result's ``points`` and ``packet``: with a key, the newest counter) first.
        counters: Work done on the image: ``contours``, ``nests`` (contours examined one by
            one), ``candidates``, ``edges``, ``edge_pairs``, ``screens`` (assembled),
            ``duplicate_checks``, ``quads`` (stripe-checked), ``refines``, ``decoded``
            (screens decoded), ``copy_decodes`` (decodings of copies), ``low_passes``
            (low-contrast passes), ``audit`` (1 if the whole image was audited while
            tracking), ``cluttered`` (1 if a pass was over the candidate cap),
            ``clutter_window`` (1 if degraded mode searched only a window of the image),
            ``completed_edges`` and ``completions`` (short edges whose other side was looked
            for, and the sides looked at: :mod:`~oisac.link.completion`).
    """

    status: RxStatus
    points: np.ndarray | None
    packet: Packet | None
    reason: str = ""
    timings: dict[str, float] = field(default_factory=dict)
    tracked: bool = False
    contrast: float = 0.0
    sightings: tuple[Sighting, ...] = ()
    counters: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class MarkerCandidate:
    """A nested-rectangle contour that may be one of the four markers.

    Attributes:
        centre: (2,) centroid of the innermost rectangle in image pixels (cheap, good to
            about a pixel; :func:`oisac.link.refine.refine_rings` gives the sub-pixel one).
        size: Square root of the outer contour's area, pixels.
        quad: (4, 2) approximate corners of the outer rectangle in ring order, or None.
    """

    centre: np.ndarray
    size: float
    quad: np.ndarray | None
