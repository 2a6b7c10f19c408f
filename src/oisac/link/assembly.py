"""Screen assembly: marker candidates and the edges between them, to ordered screens A, B, C, D.

Works on arrays of candidate centres and sizes (see :mod:`oisac.link.markers`). Everything a
cluttered image can multiply is capped by :class:`~oisac.link.params.DetectorParams` and done
in numpy: the edge pairs, the corner ordering, the ranking, and the duplicate removal, which
sorts screens by the markers they are made of (n log n) instead of comparing every pair.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from oisac.link.edges import index_pairs
from oisac.link.params import DetectorParams

if TYPE_CHECKING:
    from oisac.link.results import MarkerCandidate

__all__ = ["facing_short_edges", "long_short_cycles", "marker_ids", "nearest_quad", "rank_quads"]

_FEW = 16  # up to this many, screens are ordered one by one (numpy's set-up costs more)
_NEXT = [1, 2, 3, 0]  # the next corner round a quadrilateral


def long_short_cycles(longs: list[tuple[int, int]], shorts: set[tuple[int, int]], cap: int) -> np.ndarray:
    """Pairs of opposite long edges that close a long-short-long-short cycle, (M, 4) indices.

    Each row is ``(i, j, k, m)``: the long edges ``(i, j)`` and ``(k, m)``; at most ``cap`` rows.
    """
    # a screen is a 4-cycle of long, short, long, short edges: walk those, not all long pairs
    long_to: dict[int, set[int]] = {}
    short_to: dict[int, set[int]] = {}
    for table, pairs in ((long_to, longs), (short_to, shorts)):
        for i, j in pairs:
            table.setdefault(i, set()).add(j)
            table.setdefault(j, set()).add(i)
    matchings: set[tuple[int, int, int, int]] = set()
    for i, j in sorted(longs):
        for k in sorted(short_to.get(i, ())):
            for m in sorted(long_to.get(k, set()) & short_to.get(j, set())):
                if len({i, j, k, m}) == 4:
                    first, second = sorted(((i, j), (min(k, m), max(k, m))))
                    matchings.add((*first, *second))
                    if len(matchings) >= cap:
                        return np.array(sorted(matchings), dtype=np.intp).reshape(-1, 4)
    return np.array(sorted(matchings), dtype=np.intp).reshape(-1, 4)


def facing_short_edges(
    centres: np.ndarray,
    sizes: np.ndarray,
    shorts: set[tuple[int, int]],
    params: DetectorParams,
    counters: dict[str, int],
    focus: np.ndarray | None = None,
) -> np.ndarray:
    """Pairs of short edges that can be a screen's left and right sides, (M, 4) indices.

    The two edges must be of similar length and direction, at a plausible distance apart for
    a screen seen at up to about 70 degrees, with markers of similar size. Only
    ``params.max_short_edges`` edges are paired, all pairs at once: the largest, or with a
    ``focus`` point, the nearest it (the point moves from frame to frame).
    """
    edges = np.array(sorted(shorts), dtype=np.intp).reshape(-1, 2)
    if focus is None:
        key = -(sizes[edges[:, 0]] + sizes[edges[:, 1]])
    else:
        key = np.hypot(*(0.5 * (centres[edges[:, 0]] + centres[edges[:, 1]]) - focus).T)
    edges = edges[np.argsort(key, kind="stable")][: params.max_short_edges]
    n = len(edges)
    counters["edge_pairs"] = counters.get("edge_pairs", 0) + n * (n - 1) // 2
    if n < 2:
        return np.zeros((0, 4), dtype=np.intp)
    a, b = index_pairs(n)
    i, j, k, m = edges[a, 0], edges[a, 1], edges[b, 0], edges[b, 1]
    # coordinates one at a time (1-D gathers), in the same arithmetic as on (P, 2) rows
    x, y = np.ascontiguousarray(centres[:, 0]), np.ascontiguousarray(centres[:, 1])
    ux, uy, wx, wy = x[j] - x[i], y[j] - y[i], x[m] - x[k], y[m] - y[k]
    lu, lw = np.hypot(ux, uy), np.hypot(wx, wy)
    r = params.edge_ratio
    ok = (i != k) & (i != m) & (j != k) & (j != m)
    ok &= (lw > lu / r) & (lw < lu * r)
    ok &= np.abs(ux * wx + uy * wy) >= params.edge_cos * lu * lw  # directions alike
    gx, gy = 0.5 * (x[k] + x[m] - x[i] - x[j]), 0.5 * (y[k] + y[m] - y[i] - y[j])
    gap = np.hypot(gx, gy) / (0.5 * (lu + lw))
    ok &= (params.edge_gap[0] < gap) & (gap < params.edge_gap[1])
    si, sj, sk, sm = sizes[i], sizes[j], sizes[k], sizes[m]
    largest = np.maximum(np.maximum(si, sj), np.maximum(sk, sm))
    ok &= largest <= r * np.minimum(np.minimum(si, sj), np.minimum(sk, sm))
    keep = np.flatnonzero(ok)[: params.max_screen_pairs]
    return np.stack([i[keep], j[keep], k[keep], m[keep]], axis=1).astype(np.intp, copy=False)


def marker_ids(centres: np.ndarray, sizes: np.ndarray, tolerance: float) -> np.ndarray:
    """One id per marker: candidates closer than ``tolerance`` of the smaller size share it.

    One marker can give two nested candidates; screens made of the same markers are one.
    Each candidate takes the id of the first candidate it is near (candidates come largest
    first, so the id is the marker's outermost candidate).
    """
    n = len(centres)
    if n == 0:
        return np.zeros(0, dtype=np.intp)
    x, y = centres[:, 0], centres[:, 1]
    diff = np.maximum(np.abs(x[:, None] - x[None, :]), np.abs(y[:, None] - y[None, :]))
    near = diff < tolerance * np.minimum(sizes[:, None], sizes[None, :])
    return np.asarray(np.argmax(near, axis=1), dtype=np.intp)  # the diagonal is always near


def rank_quads(
    centres: np.ndarray,
    sizes: np.ndarray,
    matchings: np.ndarray,
    shorts: set[tuple[int, int]],
    previous: np.ndarray | None,
    params: DetectorParams,
    counters: dict[str, int],
) -> np.ndarray:
    """Convex quadruples A, B, C, D whose A-C and B-D are short edges, best first, distinct.

    Best is nearest ``previous`` if given, else largest. Screens made of the same markers
    (:func:`marker_ids`) are one: the best of them is kept, found by sorting, not by pairs.

    Returns:
        (K, 4) candidate indices of A, B, C, D.
    """
    if len(matchings) == 0:
        return np.zeros((0, 4), dtype=np.intp)
    quads = _short_sided(centres, matchings, shorts)
    counters["screens"] = counters.get("screens", 0) + len(quads)
    if len(quads) == 0:
        return quads
    counters["duplicate_checks"] = counters.get("duplicate_checks", 0) + len(quads)
    if len(quads) == 1:
        return quads
    n = len(centres)
    q = centres[quads]
    if previous is not None:
        score = np.abs(q - previous[None]).sum(axis=(1, 2))
    else:
        ring = q[:, [0, 1, 3, 2]]
        x, y = ring[..., 0], ring[..., 1]
        # (each corner's successor by a gather: what np.roll(., -1, axis=1) gives, quicker)
        score = -0.5 * np.abs((x * y[:, _NEXT] - x[:, _NEXT] * y).sum(axis=1))
    rank = np.lexsort((*quads.T[::-1], score))  # ties: by indices, for a stable order
    quads = quads[rank]
    if len(quads) > 1:
        ids = marker_ids(centres, sizes, params.duplicate_tolerance)[quads]
        key = ((ids[:, 0] * n + ids[:, 1]) * n + ids[:, 2]) * n + ids[:, 3]  # one integer a screen
        _, first = np.unique(key, return_index=True)
        quads = quads[np.sort(first)]
    return np.asarray(quads, dtype=np.intp)


def _short_sided(centres: np.ndarray, matchings: np.ndarray, shorts: set[tuple[int, int]]) -> np.ndarray:
    """(K, 4) rows of (M, 4) matchings put in A, B, C, D order, convex, with A-C and B-D short edges."""
    if len(matchings) <= _FEW:  # a few: one by one is quicker than numpy's set-up
        edges = {(min(p), max(p)) for p in shorts}
        rows = []
        for row in matchings.tolist():
            one = _order_quad(centres[row])
            if one is None:
                continue
            a, b, c, d = (row[k] for k in one)
            if (min(a, c), max(a, c)) in edges and (min(b, d), max(b, d)) in edges:
                rows.append((a, b, c, d))
        return np.array(rows, dtype=np.intp).reshape(-1, 4)
    order = _order_quads(centres[matchings])
    ok = order[:, 0] >= 0
    quads = np.take_along_axis(matchings, np.maximum(order, 0), axis=1)[ok]
    n = len(centres)
    pairs = np.array(list(shorts), dtype=np.intp).reshape(-1, 2)
    short_keys = pairs.min(axis=1) * n + pairs.max(axis=1)
    ac = np.minimum(quads[:, 0], quads[:, 2]) * n + np.maximum(quads[:, 0], quads[:, 2])
    bd = np.minimum(quads[:, 1], quads[:, 3]) * n + np.maximum(quads[:, 1], quads[:, 3])
    return np.asarray(quads[np.isin(ac, short_keys) & np.isin(bd, short_keys)], dtype=np.intp)


def _order_quad(pts: np.ndarray) -> list[int] | None:
    """Positions of A (top-left), B (top-right), C, D among four points; None if not convex."""
    by_y = np.argsort(pts[:, 1], kind="stable").tolist()
    top = sorted(by_y[:2], key=lambda n: pts[n, 0])
    bottom = sorted(by_y[2:], key=lambda n: pts[n, 0])
    order = [top[0], top[1], bottom[0], bottom[1]]
    ring = pts[[order[0], order[1], order[3], order[2]]].tolist()
    signs = set()
    for k in range(4):  # sign of the turn at each corner
        (x0, y0), (x1, y1), (x2, y2) = ring[k], ring[(k + 1) % 4], ring[(k + 2) % 4]
        cross = (x1 - x0) * (y2 - y1) - (y1 - y0) * (x2 - x1)
        signs.add(cross > 0 if cross != 0 else None)
    if None in signs or len(signs) > 1:
        return None
    return order


def _order_quads(pts: np.ndarray) -> np.ndarray:
    """(M, 4) positions of A (top-left), B (top-right), C, D in each row of (M, 4, 2) points.

    Rows whose points are not a strictly convex quadrilateral in that order get -1.
    """
    by_y = np.argsort(pts[..., 1], axis=1, kind="stable")
    xs = np.take_along_axis(pts[..., 0], by_y, axis=1)
    top = np.where((xs[:, 1] < xs[:, 0])[:, None], by_y[:, [1, 0]], by_y[:, [0, 1]])
    bottom = np.where((xs[:, 3] < xs[:, 2])[:, None], by_y[:, [3, 2]], by_y[:, [2, 3]])
    order = np.concatenate([top, bottom], axis=1)
    ring = np.take_along_axis(pts, order[:, [0, 1, 3, 2], None], axis=1)
    d = ring[:, _NEXT] - ring  # side vectors
    cross = d[..., 0] * d[:, _NEXT, 1] - d[..., 1] * d[:, _NEXT, 0]
    convex = ((cross > 0).all(axis=1)) | ((cross < 0).all(axis=1))
    return np.where(convex[:, None], order, -1)


def nearest_quad(
    cands: list[MarkerCandidate], last: np.ndarray, last_size: float, params: DetectorParams
) -> tuple[MarkerCandidate, ...] | None:
    """The candidate nearest each last point, if every one is near and of a similar size."""
    quad = []
    lo, hi = params.track_size_ratio
    for p in last:
        best = min(cands, key=lambda c: float(np.hypot(*(c.centre - p))))
        if (
            np.hypot(*(best.centre - p)) > params.track_reach * last_size
            or not lo < best.size / last_size < hi
        ):
            return None
        quad.append(best)
    if len({id(c) for c in quad}) < 4:
        return None
    return tuple(quad)
