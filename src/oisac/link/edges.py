"""Edges between marker candidates: which pairs can be a screen's long or short side.

A centre-to-centre profile crosses both markers' rings and the edge's stripes. With long-edge
stripes (the paper's layout) the white runs are counted; without (the default layout), a
short edge must be as long as its markers' extent along it says and show the layout's rings
and bar at their own fractions of the line (:meth:`~oisac.link.layout.ScreenLayout.edge_template`).
"""

from __future__ import annotations

import functools

import numpy as np

from oisac.link.layout import ScreenLayout
from oisac.link.params import DEFAULT_PARAMS, DetectorParams
from oisac.link.refine import sample
from oisac.link.results import MarkerCandidate

__all__ = ["index_pairs", "pair_kinds"]

_NO_QUAD = np.full((4, 2), np.nan)  # the corners of a candidate without any


@functools.lru_cache(maxsize=16)
def index_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, 1)``, kept (read-only): every pair of ``n`` items once."""
    ii, jj = np.triu_indices(n, 1)
    ii.flags.writeable = jj.flags.writeable = False
    return ii, jj


@functools.lru_cache(maxsize=8)
def _short_template(layout: ScreenLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A short edge's template, kept (read-only): fractions, white and black columns, step signs.

    As ``layout.edge_template(horizontal=False)``, with the column indices and the sign of each
    step from one sample to the next that :func:`_on_template` needs.
    """
    fractions, white = layout.edge_template(horizontal=False)
    out = (fractions, np.flatnonzero(white), np.flatnonzero(~white), np.where(white[1:], 1.0, -1.0))
    for a in out:
        a.flags.writeable = False
    return out


def _count_white_runs(profile: np.ndarray, params: DetectorParams = DEFAULT_PARAMS) -> int:
    """White runs in a profile, with hysteresis; -1 if it has too little contrast."""
    k = max(profile.size // 20, 0)  # the 5% tails are outliers
    part = np.partition(profile, [k, profile.size - 1 - k])
    lo, hi = float(part[k]), float(part[profile.size - 1 - k])
    if hi - lo < params.run_contrast:
        return -1
    mid, hyst = (lo + hi) / 2, params.run_hysteresis * (hi - lo)
    # samples inside the hysteresis band keep the previous state, so drop them
    decided = profile[(profile > mid + hyst) | (profile < mid - hyst)] > mid
    if decided.size == 0:
        return 0
    rises = int(np.count_nonzero(decided[1:] & ~decided[:-1]))
    return rises + int(decided[0])


def pair_kinds(
    gray: np.ndarray,
    cands: list[MarkerCandidate],
    layout: ScreenLayout,
    params: DetectorParams = DEFAULT_PARAMS,
) -> dict[tuple[int, int], int]:
    """Stripe count (long or short edge) seen between candidate pairs that show one.

    A centre-to-centre profile crosses two white runs in each marker plus the white stripes.
    Blur may merge a few runs, so the counts are taken with a tolerance (ranges kept apart);
    the homography check of every stripe afterwards is exact.
    """
    short = 4 + (layout.stripes_short + 1) // 2
    expected = {r: layout.stripes_short for r in range(short - 1, short + 2)}
    if layout.stripes_long:
        long = 4 + (layout.stripes_long + 1) // 2
        expected.update({r: layout.stripes_long for r in range(max(short + 2, long - 3), long + 2)})
    kinds: dict[tuple[int, int], int] = {}
    if len(cands) < 2:
        return kinds
    centres = np.array([c.centre for c in cands])
    sizes = np.array([c.size for c in cands])
    ii, jj = index_pairs(len(cands))
    ratio = sizes[ii] / sizes[jj]
    x, y = centres[:, 0], centres[:, 1]
    dx, dy = x[jj] - x[ii], y[jj] - y[ii]
    dist = np.hypot(dx, dy)
    mean_size = 0.5 * (sizes[ii] + sizes[jj])
    # neighbours are at least a marker apart (the default layout's short edges: 1.6 sizes, less
    # when a bright screen blooms and the outer contours grow)
    lo, hi = params.pair_size_ratio
    near = (lo < ratio) & (ratio < hi)
    near &= (params.min_pair_gap * mean_size < dist) & (dist < params.max_pair_gap * mean_size)
    near = np.flatnonzero(near)
    ii, jj, dist = ii[near], jj[near], dist[near]
    if ii.size == 0:
        return kinds
    if not layout.stripes_long:
        # a short edge is as long as the layout says in its markers' own extent along it (a
        # wall of look-alikes repeats its pattern two rows on); then it must show the
        # template's rings and bars in place (a few runs tell little)
        ratio = dist / _extent_along(cands, sizes, dx[near], dy[near], dist, ii, jj)
        fit = np.flatnonzero((params.short_edge_extent[0] < ratio) & (ratio < params.short_edge_extent[1]))
        ii, jj = ii[fit], jj[fit]
        if ii.size == 0:
            return kinds
        on = _on_template(gray, centres[ii], centres[jj], layout, params)
        return dict.fromkeys(zip(ii[on].tolist(), jj[on].tolist(), strict=True), layout.stripes_short)
    # every profile (two samples a pixel) in one sampling call
    counts = (2 * dist).astype(np.intp) + 1
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pair = np.repeat(np.arange(ii.size), counts)
    t = (np.arange(int(counts.sum())) - starts[pair]) / np.maximum(counts[pair] - 1, 1)
    pts = centres[ii[pair]] + t[:, None] * (centres[jj[pair]] - centres[ii[pair]])
    values = sample(gray, pts)
    for n, (i, j) in enumerate(zip(ii.tolist(), jj.tolist(), strict=True)):
        runs = _count_white_runs(values[starts[n] : starts[n] + counts[n]], params)
        if runs in expected:
            kinds[(i, j)] = expected[runs]
    return kinds


def _extent_along(
    cands: list[MarkerCandidate],
    sizes: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    length: np.ndarray,
    ii: np.ndarray,
    jj: np.ndarray,
) -> np.ndarray:
    """(P,) mean extent of the two markers of each pair along the line joining them, pixels.

    From each candidate's outer corners; its size (square root of the area) where it has none.
    ``dx``, ``dy`` and ``length`` are each pair's centre-to-centre vector and its length.
    """
    quads = np.array([_NO_QUAD if c.quad is None else c.quad for c in cands])  # (N, 4, 2)
    qx, qy = quads[..., 0], quads[..., 1]
    safe = np.maximum(length, 1e-9)
    ux, uy = (dx / safe)[:, None], (dy / safe)[:, None]
    total = np.zeros(len(ii))
    for idx in (ii, jj):
        proj = qx[idx] * ux + qy[idx] * uy  # (P, 4) corners along the line
        extent = proj.max(axis=1) - proj.min(axis=1)
        total += np.where(np.isnan(extent), sizes[idx], extent)
    return np.asarray(0.5 * total)


def _on_template(
    gray: np.ndarray, start: np.ndarray, end: np.ndarray, layout: ScreenLayout, params: DetectorParams
) -> np.ndarray:
    """Which centre-to-centre lines alternate where a short edge of the layout does, (N,) bool.

    A short edge keeps its depth along its length when the screen turns about its vertical
    axis, so its rings, gaps and bars sit at the layout's own fractions of the line; at most
    one neighbouring pair of samples may be out of order.
    """
    fractions, white, black, sign = _short_template(layout)
    pts = start[:, None, :] + fractions[None, :, None] * (end - start)[:, None, :]
    values = sample(gray, pts.reshape(-1, 2)).reshape(len(start), -1)
    wrong = ((np.diff(values, axis=1) * sign) <= 0).sum(axis=1)
    spread = values[:, white].mean(axis=1) - values[:, black].mean(axis=1)
    ok = (wrong <= params.template_misses) & (spread >= params.template_contrast)
    return np.asarray(ok, dtype=bool)
