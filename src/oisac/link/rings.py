"""Ring fits of the four markers, repeated until they settle."""

from __future__ import annotations

import numpy as np

from oisac.link.refine import refine_rings, ring_sides

__all__ = ["settle_rings"]

# profile extent of the ring fits that follow the first, modules either side of the ring's
# centre line: the ring and the middle of its dark neighbours (a narrower window sees no dark
# when blur or a blooming white spreads the ring)
_SETTLE_RANGE = (-1.0, 1.0)
_SETTLED = 0.1  # ring fits are settled when no corner moves by more than this, in modules
_MAX_PASSES = 5  # ring fits that do not settle in this many passes are refused


def settle_rings(
    gray: np.ndarray, quads: np.ndarray, modules: int, s_range: tuple[float, float]
) -> np.ndarray | None:
    """Ring centre lines of the four markers, or None if any is unclear or does not settle.

    Args:
        gray: (H, W) uint8 image.
        quads: (4, 4, 2) approximate outer corners (or last rings) of the four markers.
        modules: Marker side in modules.
        s_range: Profile extent of the first fit, modules either side of the given lines.

    A first pass over ``s_range`` finds the rings; passes centred on them repeat until no
    corner moves by more than ``_SETTLED`` of a module (a window that held only part of a
    ring pulls the fit towards its old place).
    """
    rings, ok = refine_rings(gray, quads, modules, s_range)
    # a ring that has not moved from the given rectangle was fitted in a centred window
    moved = float(np.abs(rings - quads).max())
    for _ in range(_MAX_PASSES):
        if not ok.all():
            return None
        module = ring_sides(rings).min() / modules
        if moved < _SETTLED * module:
            return rings
        new, ok = refine_rings(gray, rings, modules, _SETTLE_RANGE)
        moved = float(np.abs(new - rings).max())
        rings = new
    return None
