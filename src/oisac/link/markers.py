"""Finding the screen's four feature markers in a grey camera image.

Stages, as in the paper (Sec. II.A): binarise; trace the contour hierarchy (Suzuki border
following, which is what the paper's Canny-then-contours step feeds; on a binary image the
borders are the edges) and keep squares nested three deep as candidates; accept a pair of
candidates only if the profile between their centres shows the stripe count of a long or a
short edge; assemble A, B, C, D from two long and two short edges; verify every stripe through
the homography. Sub-pixel centres come from :mod:`oisac.link.refine`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2
import numpy as np

from oisac.link.assembly import facing_short_edges, long_short_cycles, rank_quads
from oisac.link.binary import binarise, binarise_low_contrast
from oisac.link.edges import pair_kinds
from oisac.link.holes import hole_nests, polygons
from oisac.link.layout import ScreenLayout
from oisac.link.params import DEFAULT_PARAMS, DetectorParams
from oisac.link.refine import sample
from oisac.link.results import MarkerCandidate
from oisac.link.scratch import Scratch

__all__ = [
    "MarkerCandidate",
    "find_candidates",
    "find_screen",
    "screen_edges",
    "short_edges",
    "stripe_score",
]

_FEW_NESTS = 32  # up to this many nested contours, nests are walked one by one


def find_candidates(
    gray: np.ndarray,
    block: int,
    offset: tuple[int, int] = (0, 0),
    params: DetectorParams = DEFAULT_PARAMS,
    rotation: int = 0,
    counters: dict[str, int] | None = None,
    low_contrast: bool = False,
    modules: int | None = None,
    focus: np.ndarray | None = None,
    scratch: Scratch | None = None,
) -> list[MarkerCandidate]:
    """Nested-square candidates in a grey image.

    Concentric contours (a nest of squares, or the two candidates one marker can give) keep
    at most ``params.max_per_nest`` members, and the cap prefers each nest's outermost member,
    so that nests cannot fill the list. Beyond the cap, the largest quarter is kept and the
    rest are those nearest a point that moves with ``rotation``: a fixed set of look-alikes
    cannot keep a smaller real marker out frame after frame.

    Args:
        gray: (H, W) uint8 image or region of interest.
        block: Adaptive-threshold window, pixels (odd, >= 3).
        offset: ``(x, y)`` of the region's top-left corner in the full image.
        params: Tuning values and caps.
        rotation: Where the candidates kept over the cap gather (e.g. a frame count; see
            :func:`focus_point`).
        counters: Work counts to add to (``contours``, ``nests``, ``candidates``).
        low_contrast: Binarise against the window's mean plus a margin that follows its
            contrast (:func:`~oisac.link.binary.binarise_low_contrast`) instead of a fixed offset.
        modules: With ``low_contrast``, the layout's marker side in modules: markers whose
            outer ring merged with a neighbour are found from their black ring too
            (:func:`~oisac.link.holes.hole_nests`).
        focus: Where the candidates over the cap gather, full-image pixels; None for the
            region's own :func:`focus_point` of ``rotation``.
        scratch: Work images to binarise into (a receiver's, kept from image to image).

    Returns:
        Candidates in full-image pixel coordinates, largest first, at most
        ``params.max_candidates``.
    """
    p = params
    if low_contrast:
        binary = binarise_low_contrast(gray, block, p, scratch)
    else:
        binary = binarise(gray, block, p, scratch)
    contours, hierarchy = cv2.findContours(binary, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return []
    if focus is None:
        focus = focus_point(gray.shape, offset, rotation)
    parent = hierarchy[0][:, 3]
    picked, core, areas, depth = _nests(contours, parent, p, focus, offset)
    work: dict[str, int] = counters if counters is not None else {}
    work["contours"] = work.get("contours", 0) + len(contours)
    work["nests"] = work.get("nests", 0) + int(picked.size)
    off = np.asarray(offset, dtype=np.float64)
    found = _examine(contours, picked, core[picked], areas[picked], depth[picked], 1.0, off, p)
    if low_contrast and modules is not None:
        taken = np.zeros(len(contours), dtype=bool)
        taken[picked] = True
        scale = modules / (modules - 2)
        rings, cores, ring_areas = hole_nests(contours, parent, taken, scale, p)
        work["nests"] += int(rings.size)
        found += _examine(contours, rings, cores, ring_areas, np.zeros(rings.size, np.intp), scale, off, p)
    kept = _cap(found, p.max_candidates, focus)
    work["candidates"] = work.get("candidates", 0) + len(kept)
    return kept


def _examine(
    contours: Sequence[np.ndarray],
    picked: np.ndarray,
    cores: np.ndarray,
    areas: np.ndarray,
    depth: np.ndarray,
    scale: float,
    off: np.ndarray,
    p: DetectorParams,
) -> list[tuple[int, MarkerCandidate]]:
    """Candidates from the contours ``picked`` (convex enough), each with its nest depth.

    ``cores``, ``areas`` and ``depth`` are the picked contours' core contours, areas and
    depths; a picked contour is the marker's outer square scaled down by ``scale`` (1 for
    the outer contour itself, more for a black ring's border).
    """
    found: list[tuple[int, MarkerCandidate]] = []
    if picked.size == 0:
        return found
    centres, solid = _centroids([contours[k] for k in cores.tolist()])
    centres += off
    sizes = (scale * np.sqrt(areas)).tolist()
    # Python scalars and row views: numpy scalar indexing costs more than the OpenCV calls
    rows = zip(picked.tolist(), solid.tolist(), areas.tolist(), depth.tolist(), sizes, centres, strict=True)
    convexity, epsilon = p.min_convexity, p.quad_epsilon
    for i, has_area, area, nest, size, centre in rows:
        if not has_area:
            continue
        hull = cv2.convexHull(contours[i])
        if area < convexity * cv2.contourArea(hull):
            continue
        quad = cv2.approxPolyDP(hull, epsilon * cv2.arcLength(hull, True), True)
        corners = None
        if len(quad) == 4:
            if scale != 1.0:
                corners = quad.reshape(4, 2).astype(np.float64)
                mid = corners.mean(axis=0)
                corners = mid + scale * (corners - mid) + off
            else:
                corners = quad.reshape(4, 2) + off  # (int32 + float64: exact, as astype then +=)
        found.append((nest, MarkerCandidate(centre=centre, size=size, quad=corners)))
    return found


def _nests(
    contours: Sequence[np.ndarray],
    parent: np.ndarray,
    p: DetectorParams,
    focus: np.ndarray,
    offset: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Contours nested three deep with the right areas, to examine one by one.

    Clutter gives thousands of contours: all areas and nesting tests at once, in numpy, so
    that the per-contour calls are only for the few that pass. Areas are computed only for
    the contours that have grandchildren and for those children and grandchildren (in a
    wall of random data cells, a quarter of the contours and a tenth of their points); the
    others are no marker's outer, hole or core contour (their area is left 0). Each nest keeps
    ``p.max_per_nest`` members; over the candidate cap, the choice of :func:`_cap` is made
    here already from the contours' box centres.

    Returns:
        ``(picked, core, areas, depth)``: indices to examine, outermost of each nest first,
        then by size; and for every contour its core contour, area and depth in its nest.
    """
    n = len(contours)
    areas = np.zeros(n)
    boxes = np.zeros((n, 2))
    need = np.flatnonzero(_in_deep_nests(parent))
    ok = np.zeros(n, dtype=bool)
    if need.size:
        # one set of polygons for the areas and for the box centres of those that pass
        x, y, nxt, starts = polygons([contours[i] for i in need.tolist()])
        areas[need] = 0.5 * np.abs(np.add.reduceat(x * y[nxt] - x[nxt] * y, starts))
        hole = _largest_children(parent, areas)
        core = np.where(hole >= 0, hole[np.maximum(hole, 0)], -1)
        # (only contours with an area can pass: the ratios of those alone)
        at = np.flatnonzero((areas[need] >= p.min_area_px) & (core[need] >= 0))
        idx = need[at]
        outer = np.maximum(areas[idx], 1e-9)
        ratio_hole = areas[hole[idx]] / outer
        ratio_core = areas[core[idx]] / outer
        good = (p.hole_ratio[0] < ratio_hole) & (ratio_hole < p.hole_ratio[1])
        good &= (p.core_ratio[0] < ratio_core) & (ratio_core < p.core_ratio[1])
        at, idx = at[good], idx[good]
        ok[idx] = True
        if idx.size:  # centres of their bounding boxes
            boxes[idx, 0] = 0.5 * (np.minimum.reduceat(x, starts)[at] + np.maximum.reduceat(x, starts)[at])
            boxes[idx, 1] = 0.5 * (np.minimum.reduceat(y, starts)[at] + np.maximum.reduceat(y, starts)[at])
    else:
        core = np.full(n, -1, dtype=np.intp)
    depth = _nest_depth(boxes, parent, ok, areas, p.nest_centre_tolerance)
    ok &= depth < p.max_per_nest
    picked = np.flatnonzero(ok)
    picked = picked[np.lexsort((-areas[picked], depth[picked]))][: p.max_nests_examined]
    slack = p.max_candidates + p.max_candidates // 4  # some are refused one by one
    if picked.size > slack:
        head, rest = picked[: p.max_candidates // 4], picked[p.max_candidates // 4 :]
        box = boxes[rest] + np.asarray(offset, dtype=np.float64)
        near = rest[np.argsort(np.hypot(*(box - focus).T), kind="stable")[: slack - head.size]]
        picked = np.concatenate([head, near])
    return picked, core, areas, depth


def _in_deep_nests(parent: np.ndarray) -> np.ndarray:
    """(N,) whether each contour has a grandchild, or is a child or grandchild of one that has."""
    n = len(parent)
    kids = parent >= 0
    has_child = np.zeros(n, dtype=bool)
    has_child[parent[kids]] = True
    grand = np.zeros(n, dtype=bool)
    grand[parent[has_child & kids]] = True
    need = grand.copy()
    need[kids] |= grand[parent[kids]]
    up2 = np.where(kids, parent[np.maximum(parent, 0)], -1)
    need[up2 >= 0] |= grand[up2[up2 >= 0]]
    return need


def _cap(found: list[tuple[int, MarkerCandidate]], cap: int, focus: np.ndarray) -> list[MarkerCandidate]:
    """At most ``cap`` candidates, largest first: nest heads before inner members, then size.

    Over the cap, the first quarter is kept and the rest are the others nearest ``focus``, a
    point that moves over the image from frame to frame (:func:`focus_point`): a disc of
    candidates holds whole screens, which are compact, so a smaller real screen among many
    larger look-alikes is in the list within a few frames.
    """
    found.sort(key=lambda dc: (dc[0], -dc[1].size))
    ranked = [c for _, c in found]
    if len(ranked) > cap:
        head, rest = ranked[: cap // 4], ranked[cap // 4 :]
        centres = np.array([c.centre for c in rest])
        nearest = np.argsort(np.hypot(*(centres - focus).T), kind="stable")[: cap - len(head)]
        ranked = head + [rest[k] for k in nearest.tolist()]
    ranked.sort(key=lambda c: -c.size)
    return ranked


def focus_point(shape: tuple[int, ...], offset: tuple[int, int], rotation: int) -> np.ndarray:
    """Where the candidates kept over a cap gather in frame ``rotation``: (2,) image pixels.

    A Halton sequence over the searched region: it covers the region evenly, densely after
    a few frames, whatever the region's size.
    """
    return np.array(
        [offset[0] + _halton(rotation, 2) * shape[1], offset[1] + _halton(rotation, 3) * shape[0]]
    )


def _halton(index: int, base: int) -> float:
    """The ``index``-th element of the van der Corput sequence in ``base``, in [0, 1)."""
    out, scale, n = 0.0, 1.0 / base, max(index, 0) + 1
    while n:
        n, digit = divmod(n, base)
        out += digit * scale
        scale /= base
    return out


def _nest_depth(
    centres: np.ndarray, parent: np.ndarray, ok: np.ndarray, areas: np.ndarray, tolerance: float
) -> np.ndarray:
    """For each contour, how many candidate contours (``ok``) enclose it concentrically.

    The nearest enclosing candidate of every contour is found by pointer doubling over the
    hierarchy (log of the depth in numpy steps, however deep a nest is); a candidate is in
    its nest if its box centre (``centres``, (N, 2)) is within ``tolerance`` outer sizes of
    the encloser's.
    """
    depth = np.zeros(len(parent), dtype=np.intp)
    cands = np.flatnonzero(ok)
    if cands.size < 2:
        return depth
    if cands.size <= _FEW_NESTS:
        # a few candidates: walk up from each (largest first, so an encloser's depth is known)
        size = np.sqrt(np.maximum(areas, 0.0))
        par = parent.tolist()
        for i in cands[np.argsort(-areas[cands], kind="stable")].tolist():
            j = par[i]
            while j >= 0 and not ok[j]:
                j = par[j]
            if j >= 0 and np.hypot(*(centres[i] - centres[j])) < tolerance * size[j]:
                depth[i] = depth[j] + 1
        return depth
    # nearest strict ancestor that is a candidate (or -1), by pointer doubling: a non-candidate
    # ancestor's own pointer stops at the same candidate
    up = parent.astype(np.intp).copy()
    done = (up < 0) | ok[np.maximum(up, 0)]
    while not done.all():
        up = np.where(done, up, up[np.maximum(up, 0)])
        done = (up < 0) | ok[np.maximum(up, 0)]
    size = np.sqrt(np.maximum(areas, 0.0))
    anc = np.maximum(up, 0)
    near = np.hypot(*(centres - centres[anc]).T) < tolerance * size[anc]
    link = np.where((up >= 0) & ok & near, up, -1)
    # depth = length of the chain of concentric links above, by pointer doubling too
    depth = (link >= 0).astype(np.intp)  # (replaces the zeros)
    jump = link.copy()
    while (jump >= 0).any():
        j = np.maximum(jump, 0)
        depth = np.where(jump >= 0, depth + depth[j], depth)
        jump = np.where(jump >= 0, jump[j], -1)
    return depth


def _centroids(contours: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) centroids of the polygons (as ``cv2.moments``), and (N,) whether each has an area."""
    x, y, nxt, starts = polygons(contours)
    xn, yn = x[nxt], y[nxt]
    cross = x * yn - xn * y
    a = np.add.reduceat(cross, starts)  # twice the signed area
    cx = np.add.reduceat((x + xn) * cross, starts)
    cy = np.add.reduceat((y + yn) * cross, starts)
    solid = np.abs(a) > 0
    safe = np.where(solid, 3.0 * a, 1.0)
    return np.stack([cx / safe, cy / safe], axis=1), solid


def _contour_areas(contours: Sequence[np.ndarray]) -> np.ndarray:
    """Polygon areas of all contours (what ``cv2.contourArea`` gives), by the shoelace formula."""
    x, y, nxt, starts = polygons(contours)
    return np.asarray(0.5 * np.abs(np.add.reduceat(x * y[nxt] - x[nxt] * y, starts)), dtype=np.float64)


def _largest_children(parent: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Index of each contour's largest child (ties: the higher index), -1 if none."""
    best = np.full(len(parent), -1, dtype=np.intp)
    children = np.flatnonzero(parent >= 0)
    if children.size:
        order = children[np.lexsort((areas[children], parent[children]))]
        p = parent[order]
        last = np.append(p[1:] != p[:-1], True)
        best[p[last]] = order[last]
    return best


def stripe_score(
    gray: np.ndarray,
    screen_to_image: np.ndarray,
    layout: ScreenLayout,
    warp: Callable[[np.ndarray], np.ndarray] | None = None,
    params: DetectorParams = DEFAULT_PARAMS,
) -> float:
    """Fraction of neighbouring stripes and gaps whose brightness order matches the layout.

    Args:
        gray: (H, W) uint8 image.
        screen_to_image: 3x3 homography from screen pixels to (ideal) image pixels.
        layout: Screen layout.
        warp: Optional map of (N, 2) ideal pixels to raw pixels (lens distortion).
        params: Tuning values (``stripe_contrast``).

    Returns:
        Score in [0, 1]; 0 if the white/black contrast is too low to tell.
    """
    screen, white, prev, nxt = layout.stripe_samples
    img_pts = cv2.perspectiveTransform(screen.reshape(-1, 1, 2), screen_to_image).reshape(-1, 2)
    if warp is not None:
        img_pts = warp(img_pts)
    values = sample(gray, img_pts)
    if values[white].mean() - values[~white].mean() < params.stripe_contrast:
        return 0.0
    rises = (values[nxt] - values[prev]) * np.where(white[nxt], 1.0, -1.0)
    return float((rises > 0).mean())


def find_screen(
    gray: np.ndarray,
    cands: list[MarkerCandidate],
    layout: ScreenLayout,
    previous: np.ndarray | None = None,
    params: DetectorParams = DEFAULT_PARAMS,
    counters: dict[str, int] | None = None,
    rotation: int = 0,
) -> list[tuple[MarkerCandidate, ...]]:
    """Quadruples of candidates with the stripe pattern of the screen's four edges.

    As :func:`screen_edges`, with the candidates themselves ``(A, B, C, D)``.
    """
    quads = screen_edges(gray, cands, layout, previous, params, counters, rotation)[0]
    return [tuple(cands[n] for n in q) for q in quads.tolist()]


def screen_edges(
    gray: np.ndarray,
    cands: list[MarkerCandidate],
    layout: ScreenLayout,
    previous: np.ndarray | None = None,
    params: DetectorParams = DEFAULT_PARAMS,
    counters: dict[str, int] | None = None,
    rotation: int = 0,
) -> tuple[np.ndarray, set[tuple[int, int]]]:
    """Quadruples of candidates with the stripe pattern of the screen's four edges, and the short edges.

    Args:
        gray: (H, W) uint8 full image.
        cands: Candidates from :func:`find_candidates`.
        layout: Screen layout.
        previous: (4, 2) points of the last accepted screen, to rank candidates near it first.
        params: Tuning values and caps (``max_short_edges``, ``max_screen_pairs``).
        counters: Work counts to add to (``edges``, ``edge_pairs``, ``screens``,
            ``duplicate_checks``).
        rotation: As for :func:`find_candidates`: over ``params.max_short_edges``, the edges
            nearest the same moving point are kept.

    Returns:
        ``(quads, shorts)``: (M, 4) indices into ``cands`` of ``A, B, C, D``, best first
        (nearest ``previous``, else largest), distinct; and the index pairs of ``cands``
        that are short edges.
    """
    kinds = pair_kinds(gray, cands, layout, params)
    shorts = _shorts(kinds, layout)
    return _assemble(gray, cands, layout, kinds, shorts, previous, params, counters, rotation), shorts


def short_edges(
    gray: np.ndarray,
    cands: list[MarkerCandidate],
    layout: ScreenLayout,
    params: DetectorParams = DEFAULT_PARAMS,
) -> set[tuple[int, int]]:
    """Index pairs of ``cands`` whose centre-to-centre profile shows a short edge."""
    return _shorts(pair_kinds(gray, cands, layout, params), layout)


def _shorts(kinds: dict[tuple[int, int], int], layout: ScreenLayout) -> set[tuple[int, int]]:
    """The pairs of ``kinds`` (:func:`~oisac.link.edges.pair_kinds`) that are short edges."""
    return {p for p, k in kinds.items() if k == layout.stripes_short}


def _assemble(
    gray: np.ndarray,
    cands: list[MarkerCandidate],
    layout: ScreenLayout,
    kinds: dict[tuple[int, int], int],
    shorts: set[tuple[int, int]],
    previous: np.ndarray | None,
    params: DetectorParams,
    counters: dict[str, int] | None,
    rotation: int,
) -> np.ndarray:
    """The screens of the edges ``kinds`` (see :func:`screen_edges`), best first."""
    centres = np.array([c.centre for c in cands]).reshape(-1, 2)
    sizes = np.array([c.size for c in cands])
    work: dict[str, int] = counters if counters is not None else {}
    work["edges"] = work.get("edges", 0) + len(kinds)
    if layout.stripes_long:
        longs = [p for p, k in kinds.items() if k == layout.stripes_long]
        matchings = long_short_cycles(longs, shorts, params.max_screen_pairs)
    else:
        focus = focus_point(gray.shape, (0, 0), rotation) if len(shorts) > params.max_short_edges else None
        matchings = facing_short_edges(centres, sizes, shorts, params, work, focus)
    return rank_quads(centres, sizes, matchings, shorts, previous, params, work)
