"""Screens with a marker or two not found: the missing markers located from a short edge.

Seen obliquely, blurred or under glare, a marker's centre can merge with its ring, and the
binarisation then finds no nest there, while the screen is plain to see. A short edge (two
markers whose centre-to-centre profile shows the layout's template, :mod:`oisac.link.edges`)
fixes the screen up to the side it is on: the eight outer corners of its two markers give an
affine map of the panel's plane, good to a few modules across the screen (it leaves out the
perspective, which eight corners of two small squares determine badly). Around each place it
predicts for the other edge's markers, the image is resampled onto the panel's grid and the
marker's own pattern (ring, black ring, centre, in its black quiet zone) is looked for there by
normalised cross-correlation, which a merged centre or a low contrast does not stop. A
candidate already found where it lands is taken; otherwise the marker found is given as a
candidate of its own, whose rings the receiver then fits in the image as it fits any
candidate's (:func:`~oisac.link.rings.settle_rings`). Both sides are tried: the edge may be
A-C or B-D. Whatever is found, the screen must still pass the stripe check and decode: the
packet's check, not the search, decides.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator

import cv2
import numpy as np

from oisac.link.assembly import marker_ids
from oisac.link.found import ImageSearch, PassFinds
from oisac.link.layout import ScreenLayout
from oisac.link.markers import short_edges
from oisac.link.params import DetectorParams
from oisac.link.results import MarkerCandidate

__all__ = ["complete_passes", "complete_screens", "locate_marker", "turned"]

Points = Callable[[np.ndarray], np.ndarray]
_SIDES = ((0, 2, 1, 3), (1, 3, 0, 2))  # (top, bottom) of the edge, then the markers looked for
_RING = (0, 1, 3, 2)  # a marker's corners TL, TR, BL, BR in ring order (TL, TR, BR, BL)
_BORDER = 1  # modules of the quiet zone around the template


def _layout_corners(layout: ScreenLayout) -> np.ndarray:
    """(4, 4, 2) outer corners of markers A, B, C, D, screen pixels, each TL, TR, BL, BR."""
    half = np.array([layout.marker_w_px, layout.marker_h_px], dtype=np.float64) / 2
    signs = np.array([[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]])
    return np.asarray(layout.marker_centres_px[:, None, :] + signs[None] * half, dtype=np.float64)


def _corners(cand: MarkerCandidate, down: np.ndarray) -> np.ndarray | None:
    """The candidate's outer corners as TL, TR, BL, BR, with ``down`` the screen's down, or None."""
    if cand.quad is None:
        return None
    quad = np.asarray(cand.quad, dtype=np.float64)
    right = np.array([down[1], -down[0]])
    rel = quad - quad.mean(axis=0)
    slot = 2 * (rel @ down > 0) + (rel @ right > 0)
    if len(set(slot.tolist())) < 4:
        return None
    out = np.empty((4, 2))
    out[slot] = quad
    return out


@functools.lru_cache(maxsize=8)
def _template(modules: int, per_module: int) -> np.ndarray:
    """A marker in its one-module black border, ``per_module`` px a module (read-only, uint8)."""
    side = modules + 2 * _BORDER
    grid = np.zeros((side, side), dtype=np.float32)
    for ring in range(modules // 2):  # outer ring white, then black, ..., the centre white
        value = 1.0 if ring % 2 == 0 or ring == modules // 2 - 1 else 0.0
        grid[_BORDER + ring : side - _BORDER - ring, _BORDER + ring : side - _BORDER - ring] = value
    out = (255 * np.kron(grid, np.ones((per_module, per_module), dtype=np.float32))).astype(np.uint8)
    out.flags.writeable = False
    return out


def locate_marker(
    gray: np.ndarray,
    homography: np.ndarray,
    centre: np.ndarray,
    module: np.ndarray,
    modules: int,
    sampling: int,
    reach: float,
    warp: Points | None = None,
    floor: float = -1.0,
) -> tuple[np.ndarray, float]:
    """Where near ``centre`` a marker's pattern matches the image best, and how well.

    Args:
        gray: (H, W) uint8 image.
        homography: (3, 3) screen pixels to ideal image pixels.
        centre: (2,) predicted marker centre, screen pixels.
        module: (2,) module width and height, screen pixels.
        modules: Marker side in modules.
        sampling: Samples a module of the grid the image is resampled onto.
        reach: Modules searched either way.
        warp: Ideal to raw image pixels, or None.
        floor: Below this correlation of the whole pattern, the inner one is not computed
            (the score is then the whole pattern's).

    Returns:
        ``(shift, score)``: the offset from ``centre`` at which the pattern matches best,
        screen pixels (to a fraction of a sample: a parabola through the best score and
        its neighbours), and the lesser of its normalised correlation there (-1 to 1) and
        that of the pattern inside the outer ring alone.
    """
    s = sampling
    half = modules / 2 + _BORDER + reach  # modules from the centre to the region's edge
    n = int(round(2 * half * s))
    # region pixel (i, j) -> screen pixel: the sample centres, modules from the predicted centre
    to_screen = np.array(
        [
            [module[0] / s, 0.0, centre[0] + (0.5 / s - half) * module[0]],
            [0.0, module[1] / s, centre[1] + (0.5 / s - half) * module[1]],
            [0.0, 0.0, 1.0],
        ]
    )
    to_image = homography @ to_screen
    if warp is None:
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        region = cv2.warpPerspective(gray, to_image, (n, n), flags=flags, borderMode=cv2.BORDER_REPLICATE)
    else:
        grid = np.stack(np.meshgrid(np.arange(n, dtype=np.float64), np.arange(n, dtype=np.float64)), axis=2)
        pts = warp(cv2.perspectiveTransform(grid.reshape(1, -1, 2), to_image)[0]).astype(np.float32)
        mx, my = pts[:, 0].reshape(n, n), pts[:, 1].reshape(n, n)
        region = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    template = _template(modules, s)
    match = cv2.matchTemplate(region, template, cv2.TM_CCOEFF_NORMED)
    _, score, _, (u, v) = cv2.minMaxLoc(match)
    peak = np.array(
        [u + _vertex(match[v, max(u - 1, 0) : u + 2]), v + _vertex(match[max(v - 1, 0) : v + 2, u])]
    )
    shift = (peak / s - reach) * module
    if score < floor:
        return shift, float(score)
    # the pattern inside the outer ring must be there too: a white square in a dark frame
    # matches the whole pattern at about 0.7
    a, b = (_BORDER + 1) * s, (_BORDER + modules - 1) * s
    inner = _ncc(region[v + a : v + b, u + a : u + b], template[a:b, a:b])
    return shift, min(float(score), inner)


def _ncc(image: np.ndarray, template: np.ndarray) -> float:
    """Normalised correlation of two patches of one shape (0 where either is flat)."""
    x = image.astype(np.float64) - image.mean()
    y = template.astype(np.float64) - template.mean()
    norm = float(np.sqrt((x * x).sum() * (y * y).sum()))
    return float((x * y).sum()) / norm if norm > 0 else 0.0


def _vertex(three: np.ndarray) -> float:
    """Offset of the vertex of the parabola through three samples from the middle one (0 at an edge)."""
    if three.size < 3:
        return 0.0
    a, b, c = (float(x) for x in three)
    curve = a - 2.0 * b + c
    return 0.0 if curve >= 0.0 else float(np.clip(0.5 * (a - c) / curve, -0.5, 0.5))


def turned(affine: np.ndarray, layout: ScreenLayout, edge: tuple[int, int], ratio: float) -> np.ndarray:
    """(3, 3) screen pixels to image: ``affine`` with the panel turned about the edge's axis.

    Args:
        affine: (2, 3) screen pixels to image pixels, fitted to the edge's markers.
        layout: Screen layout.
        edge: The edge's markers (0, 2) (A-C) or (1, 3) (B-D).
        ratio: How large the other edge's markers look against the edge's.

    The other edge's markers then look ``ratio`` times the size of the edge's along the
    edge and ``ratio`` squared across it, and are ``ratio`` times as far from it as the
    affine map puts them (a plane turned about a vertical axis, seen by a pinhole camera:
    depth grows linearly across the panel, so size falls as 1 / depth).
    """
    centres = layout.marker_centres_px
    x_edge, y_mid = centres[edge[0], 0], 0.5 * (centres[edge[0], 1] + centres[edge[1], 1])
    width = float(centres[1, 0] - centres[0, 0]) * (1.0 if edge[0] == 0 else -1.0)
    k = (1.0 / ratio - 1.0) / width
    to = np.array([[1.0, 0.0, -x_edge], [0.0, 1.0, -y_mid], [0.0, 0.0, 1.0]])
    back = np.array([[1.0, 0.0, x_edge], [0.0, 1.0, y_mid], [0.0, 0.0, 1.0]])
    turn = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [k, 0.0, 1.0]])
    return np.asarray(np.vstack([affine, [0.0, 0.0, 1.0]]) @ back @ turn @ to, dtype=np.float64)


def _other_edge(
    gray: np.ndarray,
    affine: np.ndarray,
    layout: ScreenLayout,
    edge: tuple[int, int],
    pair: tuple[int, int],
    params: DetectorParams,
    warp: Points | None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The screen-to-image homography and the other edge's two marker shifts, or None.

    The panel is turned about the edge by each of ``completion_ratios``; at each, both
    markers must match at least ``completion_match``, and be shifted alike (within
    ``completion_fit`` modules); the turn where the worse of the two matches best is kept.
    """
    module = np.array([layout.module_x_px, layout.module_y_px])
    centres = layout.marker_centres_px
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    modules, s, reach = layout.marker_modules, params.completion_sampling, params.completion_search
    floor = params.completion_match
    for ratio in params.completion_ratios:
        h = turned(affine, layout, edge, ratio)
        sp, cp = locate_marker(gray, h, centres[pair[0]], module, modules, s, reach, warp, floor)
        if cp < params.completion_match:
            continue  # (most turns of a side with no screen end here, at half the cost)
        sq, cq = locate_marker(gray, h, centres[pair[1]], module, modules, s, reach, warp, floor)
        if cq < params.completion_match or np.hypot(*((sp - sq) / module)) > params.completion_fit:
            continue
        if best is None or min(cp, cq) > best[0]:
            best = (min(cp, cq), h, np.stack([sp, sq]))
    if best is None:
        return None
    _, h, shifts = best
    # then each on a grid twice as fine, within a sample of where it was found
    fine = [
        shift + locate_marker(gray, h, centres[k] + shift, module, modules, 2 * s, 1.0 / s, warp)[0]
        for k, shift in zip(pair, shifts, strict=True)
    ]
    return h, np.stack(fine)


def _affine(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(2, 3) least-squares affine map of (N, 2) ``src`` onto ``dst``."""
    x = np.hstack([src, np.ones((len(src), 1))])
    m, *_ = np.linalg.lstsq(x, dst, rcond=None)
    return np.asarray(m.T, dtype=np.float64)


def _candidate(homography: np.ndarray, corners: np.ndarray, warp: Points | None) -> MarkerCandidate:
    """A candidate for a marker at the homography's image of its outer corners (TL, TR, BL, BR)."""
    pts = cv2.perspectiveTransform(corners[None].astype(np.float64), homography)[0]
    if warp is not None:
        pts = warp(pts)
    quad = pts[list(_RING)]
    x, y = quad[:, 0], quad[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    return MarkerCandidate(centre=pts.mean(axis=0), size=float(np.sqrt(area)), quad=quad)


def complete_screens(
    gray: np.ndarray,
    cands: list[MarkerCandidate],
    shorts: set[tuple[int, int]],
    layout: ScreenLayout,
    params: DetectorParams,
    counters: dict[str, int],
    unwarp: Points | None = None,
    warp: Points | None = None,
    done: set[tuple[float, ...]] | None = None,
) -> tuple[list[MarkerCandidate], np.ndarray]:
    """Screens of the short edges ``shorts``, each with the other edge's markers located.

    Args:
        gray: (H, W) uint8 image.
        cands: Candidates of one pass (:func:`~oisac.link.markers.find_candidates`).
        shorts: Index pairs of ``cands`` that are short edges.
        layout: Screen layout.
        params: ``max_completions`` (edges completed an image, those that share no marker
            with another first, then the largest: the count is kept in ``counters``),
            ``duplicate_tolerance`` (candidates of one marker), ``completion_match``
            (least correlation of a marker found), ``completion_reach`` (a candidate within
            this many marker sizes of it is it), ``track_size_ratio`` (and of a similar
            size), and those of :func:`locate_marker`.
        counters: The image's work counts, to add to (``completed_edges``; ``completions``:
            sides of an edge looked at).
        unwarp: Raw to ideal image pixels (lens distortion undone), or None.
        warp: Ideal to raw image pixels, or None.
        done: Edges already completed in this image (by another pass), added to; keys of
            centres in marker sizes.

    Returns:
        ``(candidates, quads)``: ``cands`` followed by the markers found, and (M, 4) indices
        into it of each completed screen's A, B, C, D, in the order of the edges.
    """
    out = list(cands)
    rows: list[tuple[int, int, int, int]] = []
    done = set() if done is None else done
    if not shorts or params.max_completions == 0:
        return out, np.zeros((0, 4), dtype=np.intp)
    sizes = np.array([c.size for c in cands])
    centres = np.array([c.centre for c in cands]).reshape(-1, 2)
    # edges that share no marker with another first (a marker in two edges is a corner of a
    # look-alike, or between two screens), then the largest
    ids = marker_ids(centres, sizes, params.duplicate_tolerance)
    uses = np.bincount(np.array([ids[k] for e in shorts for k in e], dtype=np.intp), minlength=len(cands))
    edges = sorted(
        shorts,
        key=lambda e: (bool(uses[ids[e[0]]] > 1 or uses[ids[e[1]]] > 1), -(sizes[e[0]] + sizes[e[1]]), e),
    )
    screen = _layout_corners(layout)
    lo, hi = params.track_size_ratio
    for i, j in edges:
        key = tuple(np.round(np.concatenate([centres[i], centres[j]]) / max(sizes[i], 1.0), 1).tolist())
        if key in done:
            continue  # (the same edge, found again by another pass)
        if counters.get("completed_edges", 0) >= params.max_completions:
            break
        done.add(key)
        counters["completed_edges"] = counters.get("completed_edges", 0) + 1
        top, bottom = (i, j) if centres[i, 1] <= centres[j, 1] else (j, i)
        down = centres[bottom] - centres[top]
        down = down / max(float(np.hypot(*down)), 1e-9)
        upper, lower = _corners(cands[top], down), _corners(cands[bottom], down)
        if upper is None or lower is None:
            continue
        image = np.vstack([upper, lower])
        if unwarp is not None:
            image = unwarp(image)
        for a, b, p, q in _SIDES:
            affine = _affine(np.vstack([screen[a], screen[b]]), image)
            counters["completions"] = counters.get("completions", 0) + 1
            located = _other_edge(gray, affine, layout, (a, b), (p, q), params, warp)
            if located is None:
                continue
            h, shifts = located
            row = {a: top, b: bottom}
            for k, shift in zip((p, q), shifts, strict=True):
                guess = _candidate(h, screen[k] + shift, warp)
                gap = np.hypot(*(centres - guess.centre).T)
                ratio = sizes / max(guess.size, 1e-9)
                near = np.flatnonzero(
                    (gap < params.completion_reach * guess.size) & (lo < ratio) & (ratio < hi)
                )
                if near.size:
                    row[k] = int(near[np.argmin(gap[near])])
                else:
                    out.append(guess)
                    row[k] = len(out) - 1
            rows.append((row[0], row[1], row[2], row[3]))
    return out, np.array(rows, dtype=np.intp).reshape(-1, 4)


def complete_passes(
    gray: np.ndarray,
    state: ImageSearch,
    layout: ScreenLayout,
    params: DetectorParams,
    unwarp: Points | None = None,
    warp: Points | None = None,
) -> Iterator[tuple[PassFinds, list[MarkerCandidate], np.ndarray]]:
    """The completed screens (:func:`complete_screens`) of an image's whole-image passes.

    While nothing decoded, within ``max_screens`` screens and the copy decodings left. An edge
    that several passes found is completed once, and at most ``max_completions`` edges in all
    (the count is kept in the image's counters).
    """
    done: set[tuple[float, ...]] = set()
    for finds in state.passes:
        if state.decoded or len(state.tried) >= params.max_screens or state.budget[0] <= 0:
            return
        shorts = finds.shorts
        if shorts is None:
            shorts = short_edges(gray, finds.cands, layout, finds.params)
        counters = state.counters
        cands, quads = complete_screens(
            gray, finds.cands, shorts, layout, params, counters, unwarp, warp, done
        )
        yield finds, cands, quads
