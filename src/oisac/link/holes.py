"""Markers found from their black ring alone, for the low-contrast passes.

A marker is a white square with a black ring and a white core. When its outer white ring
merges with a white neighbour (a data cell or a bright bezel beside it, blurred into one
blob at a steep angle or at range), its outer contour is no square and the nest test of
:mod:`oisac.link.markers` refuses it; the black ring's outer border and the core inside it
are still a square nest. Such a ring border (a hole border of the binary image, which the
contour tree gives with the opposite orientation of an outer border) with one white core of
the right area is a candidate too; its outer square is the ring's border scaled by
``marker_modules / (marker_modules - 2)`` about its centre.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from oisac.link.params import DetectorParams

__all__ = ["hole_nests", "polygons", "signed_areas"]


def polygons(contours: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """All vertices of non-empty ``contours`` as closed polygons: ``(x, y, next, starts)``.

    ``x``, ``y``: every vertex, contour after contour; ``next``: the index of each vertex's
    successor (each contour closes on its first point); ``starts``: where each contour begins,
    for ``np.add.reduceat``.
    """
    lengths = np.fromiter(map(len, contours), dtype=np.intp, count=len(contours))
    pts = np.concatenate(contours).reshape(-1, 2).astype(np.float64)
    starts = np.zeros(len(contours), dtype=np.intp)
    np.cumsum(lengths[:-1], out=starts[1:])
    nxt = np.arange(1, len(pts) + 1)
    nxt[starts + lengths - 1] = starts
    return pts[:, 0], pts[:, 1], nxt, starts


def signed_areas(contours: Sequence[np.ndarray], index: np.ndarray) -> np.ndarray:
    """(N,) oriented polygon areas of ``contours[index]`` (positive for hole borders)."""
    if index.size == 0:
        return np.zeros(0)
    x, y, nxt, starts = polygons([contours[i] for i in index.tolist()])
    return np.asarray(0.5 * np.add.reduceat(x * y[nxt] - x[nxt] * y, starts), dtype=np.float64)


def hole_nests(
    contours: Sequence[np.ndarray], parent: np.ndarray, taken: np.ndarray, scale: float, p: DetectorParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Black-ring borders with a white core of the right area, largest first.

    Args:
        contours: Contours of the binary image.
        parent: (N,) parent index of each contour (-1 for none).
        taken: (N,) contours that are already a candidate's outer contour: their rings are
            not taken twice.
        scale: Side of a marker over the side of its black ring's outer border.
        p: Tuning values (``hole_core_ratio``, ``min_area_px``, ``max_nests_examined``).

    Returns:
        ``(rings, cores, areas)``: indices of the ring borders, of their cores, and the
        ring borders' areas, pixels.
    """
    n = len(parent)
    kids = np.flatnonzero(parent >= 0)
    has_child = np.zeros(n, dtype=bool)
    has_child[parent[kids]] = True
    # ring borders have a parent (the white ring) and a child (the core)
    rings = np.flatnonzero(has_child & (parent >= 0))
    empty = np.zeros(0, dtype=np.intp)
    if rings.size == 0:
        return empty, empty, np.zeros(0)
    rings = rings[~taken[parent[rings]]]
    ring_area = signed_areas(contours, rings)
    keep = ring_area * scale * scale >= p.min_area_px  # hole borders only (positive)
    rings, ring_area = rings[keep], ring_area[keep]
    if rings.size == 0:
        return empty, empty, np.zeros(0)
    # the largest child of each ring border
    inner = kids[np.isin(parent[kids], rings)]
    inner_area = np.abs(signed_areas(contours, inner))
    order = np.lexsort((inner_area, parent[inner]))
    inner, inner_area = inner[order], inner_area[order]
    last = np.append(parent[inner][1:] != parent[inner][:-1], True)
    owners = parent[inner][last]  # ascending: every ring border once
    at = np.searchsorted(owners, rings)
    cores = inner[last][at]
    ratio = inner_area[last][at] / ring_area
    lo, hi = p.hole_core_ratio
    ok = (lo < ratio) & (ratio < hi)
    rings, cores, ring_area = rings[ok], cores[ok], ring_area[ok]
    first = np.argsort(-ring_area, kind="stable")[: p.max_nests_examined]
    return rings[first], cores[first], ring_area[first]
