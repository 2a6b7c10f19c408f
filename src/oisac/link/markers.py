"""Finding the screen's four feature markers in a grey camera image.

Stages, as in the paper (Sec. II.A): binarise; trace the contour hierarchy (Suzuki border
following, which is what the paper's Canny-then-contours step feeds; on a binary image the
borders are the edges) and keep squares nested three deep as candidates; accept a pair of
candidates only if the profile between their centres shows the stripe count of a long or a
short edge; assemble A, B, C, D from two long and two short edges; verify every stripe through
the homography. Centres are sub-pixel: the intersection of the diagonals of the outer square,
whose sides are line fits to the contour, is the projection of the marker's centre.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from oisac.link.layout import ScreenLayout

__all__ = ["MarkerCandidate", "find_candidates", "find_screen", "stripe_score"]

# Area ratios of the nested contours to the outer one; the layout's are (4/6)^2 and (2/6)^2,
# binarisation of small blurred markers moves them a lot.
_HOLE_RATIO = (0.12, 0.8)
_CORE_RATIO = (0.02, 0.45)
_MIN_AREA_PX = 20.0
_MAX_CANDIDATES = 40


@dataclass(frozen=True)
class MarkerCandidate:
    """A nested-square contour that may be one of the four markers.

    Attributes:
        centre: (2,) centre in image pixels: the centroid of the innermost square (cheap,
            good to about a pixel); :meth:`refined_centre` is the sub-pixel one.
        size: Square root of the outer contour's area, pixels.
        contour: Outer contour in image pixels, (N, 1, 2) int32.
        quad: (4, 2) approximate corners of the outer square, or None.
    """

    centre: np.ndarray
    size: float
    contour: np.ndarray
    quad: np.ndarray | None

    def refined_centre(self, gray: np.ndarray, modules: int) -> np.ndarray:
        """Sub-pixel centre: the diagonals' intersection of the outer square.

        The square's sides are first line fits to the contour, then line fits to the centre
        line of the outer white ring, found on grey-level profiles across each side, which
        depends neither on the binarisation threshold nor on blur.

        Args:
            gray: (H, W) uint8 full image.
            modules: Marker side in modules (the outer ring is one module wide).
        """
        if self.quad is None:
            return self.centre
        corners = _line_fit_corners(self.contour, self.quad)
        if corners is None:
            return self.centre
        edged = _ridge_fit_corners(gray, corners, modules)
        for c in (edged, corners):
            centre = None if c is None else _diagonal_centre(c)
            if centre is not None and np.hypot(*(centre - self.centre)) < 0.2 * self.size:
                return centre
        return self.centre


def _cross(p: tuple[float, float, float], q: tuple[float, float, float]) -> tuple[float, float, float]:
    return (p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0])


def _meet(p: tuple[float, float, float], q: tuple[float, float, float]) -> tuple[float, float] | None:
    """Intersection of two homogeneous lines (or the line through two homogeneous points)."""
    x, y, w = _cross(p, q)
    if abs(w) < 1e-12:
        return None
    return x / w, y / w


def _line(points: np.ndarray) -> tuple[float, float, float]:
    fit = cv2.fitLine(points.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    vx, vy, x0, y0 = (float(v) for v in fit)
    return _cross((x0, y0, 1.0), (x0 + vx, y0 + vy, 1.0))


def _corners_of(lines: list[tuple[float, float, float]]) -> np.ndarray | None:
    """Corner k is where side k-1 meets side k."""
    corners = [_meet(lines[k - 1], lines[k]) for k in range(4)]
    if any(c is None for c in corners):
        return None
    return np.array(corners, dtype=np.float64)


def _diagonal_centre(corners: np.ndarray) -> np.ndarray | None:
    """Intersection of the diagonals of a quadrilateral given in ring order."""
    h = [(float(x), float(y), 1.0) for x, y in corners]
    centre = _meet(_cross(h[0], h[2]), _cross(h[1], h[3]))
    return None if centre is None else np.array(centre, dtype=np.float64)


def _line_fit_corners(contour: np.ndarray, corners: np.ndarray) -> np.ndarray | None:
    """Corners of a projected square from line fits to the contour points of its sides."""
    pts = contour.reshape(-1, 2).astype(np.float64)
    lines = []
    for k in range(4):
        p, q = corners[k], corners[(k + 1) % 4]
        d = q - p
        length = float(np.hypot(*d))
        if length < 2:
            return None
        d /= length
        rel = pts - p
        t = rel @ d
        off = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])
        sel = (t > 0.15 * length) & (t < 0.85 * length) & (off < 0.15 * length + 1.0)
        if int(sel.sum()) < 2:
            return None
        lines.append(_line(pts[sel]))
    return _corners_of(lines)


_RIDGE_T = np.linspace(0.2, 0.8, 9)
_RIDGE_S = np.linspace(-1.25, 0.5, 15)  # across a side, in modules, positive outwards


def _ridge_fit_corners(gray: np.ndarray, corners: np.ndarray, modules: int) -> np.ndarray | None:
    """Refit the four sides to the centre line of the outer white ring.

    The ring's centre line is a rectangle inset by half a module, so its diagonals still meet
    at the projected centre; unlike an edge, the centre of a thin blurred bar does not move
    with blur or with the bar's apparent width, which differs between the near and the far
    side of an oblique marker.
    """
    # corners are in ring order; side k joins corner k-1 to corner k
    p = np.roll(corners, 1, axis=0)
    d = corners - p
    normal = np.stack([d[:, 1], -d[:, 0]], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    flip = np.einsum("ij,ij->i", normal, p + 0.5 * d - corners.mean(axis=0)) < 0
    normal[flip] *= -1
    base = p[:, None, :] + _RIDGE_T[None, :, None] * d[:, None, :]  # (4, T, 2)
    # the ring across side k is as wide as a module along the neighbouring sides
    module = np.linalg.norm(np.roll(d, 1, axis=0), axis=1) / modules
    offs = _RIDGE_S[None, :] * module[:, None]  # (4, S)
    pts = base[:, :, None, :] + offs[:, None, :, None] * normal[:, None, None, :]
    values = _sample(gray, pts.reshape(-1, 2)).reshape(4, _RIDGE_T.size, _RIDGE_S.size)
    low = values.min(axis=2, keepdims=True)
    high = values.max(axis=2, keepdims=True)
    weight = np.clip(values - 0.5 * (low + high), 0.0, None)  # the bump above half height
    total = weight.sum(axis=2)
    lines = []
    for k in range(4):
        ok = (total[k] > 0) & ((high - low)[k, :, 0] >= 20)
        if int(ok.sum()) < 3:
            return None
        s_peak = (weight[k, ok] * offs[k][None, :]).sum(axis=1) / total[k, ok]
        lines.append(_line(base[k, ok] + s_peak[:, None] * normal[k][None, :]))
    # lines[k] is the side ending at corner k, so corner k is where lines[k] meets lines[k+1]
    return _corners_of(lines[1:] + lines[:1])


def find_candidates(gray: np.ndarray, block: int, offset: tuple[int, int] = (0, 0)) -> list[MarkerCandidate]:
    """Nested-square candidates in a grey image.

    Args:
        gray: (H, W) uint8 image or region of interest.
        block: Adaptive-threshold window, pixels (odd, >= 3).
        offset: ``(x, y)`` of the region's top-left corner in the full image.

    Returns:
        Candidates in full-image pixel coordinates, largest first, at most 40.
    """
    binary = cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, block, -8)
    contours, hierarchy = cv2.findContours(binary, cv2.RETR_TREE, cv2.CHAIN_APPROX_NONE)
    if hierarchy is None:
        return []
    hier = hierarchy[0]
    found: list[MarkerCandidate] = []
    for i, cnt in enumerate(contours):
        child = int(hier[i][2])
        if child < 0 or len(cnt) < 8:
            continue
        area = cv2.contourArea(cnt)
        if area < _MIN_AREA_PX:
            continue
        hole, hole_area = _largest_child(contours, hier, child)
        if hole < 0 or int(hier[hole][2]) < 0:
            continue
        core, core_area = _largest_child(contours, hier, int(hier[hole][2]))
        if not (_HOLE_RATIO[0] < hole_area / area < _HOLE_RATIO[1]):
            continue
        if not (_CORE_RATIO[0] < core_area / area < _CORE_RATIO[1]):
            continue
        hull = cv2.convexHull(cnt)
        if area < 0.8 * cv2.contourArea(hull):
            continue
        m = cv2.moments(contours[core])
        if m["m00"] <= 0:
            continue
        core_centre = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
        quad = cv2.approxPolyDP(hull, 0.08 * cv2.arcLength(hull, True), True)
        off = np.asarray(offset, dtype=np.float64)
        found.append(
            MarkerCandidate(
                centre=core_centre + off,
                size=float(np.sqrt(area)),
                contour=cnt + np.asarray(offset, dtype=np.int32),
                quad=quad.reshape(4, 2).astype(np.float64) + off if len(quad) == 4 else None,
            )
        )
    found.sort(key=lambda c: -c.size)
    return found[:_MAX_CANDIDATES]


def _largest_child(contours: Sequence[Any], hier: np.ndarray, first: int) -> tuple[int, float]:
    best, best_area = -1, 0.0
    k = first
    while k >= 0:
        a = cv2.contourArea(contours[k])
        if a > best_area:
            best, best_area = k, a
        k = int(hier[k][0])
    return best, best_area


def _count_white_runs(profile: np.ndarray) -> int:
    """White runs in a profile, with hysteresis; -1 if it has too little contrast."""
    lo, hi = np.percentile(profile, [5, 95])
    if hi - lo < 20:
        return -1
    mid, hyst = (lo + hi) / 2, 0.12 * (hi - lo)
    # samples inside the hysteresis band keep the previous state, so drop them
    decided = profile[(profile > mid + hyst) | (profile < mid - hyst)] > mid
    if decided.size == 0:
        return 0
    rises = int(np.count_nonzero(decided[1:] & ~decided[:-1]))
    return rises + int(decided[0])


def _sample(gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear grey values at (N, 2) float pixel positions (NaN-free; outside reads 0)."""
    mx = np.ascontiguousarray(pts[:, 0], dtype=np.float32).reshape(1, -1)
    my = np.ascontiguousarray(pts[:, 1], dtype=np.float32).reshape(1, -1)
    out = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.ravel().astype(np.float64)


def _pair_kinds(
    gray: np.ndarray, cands: list[MarkerCandidate], layout: ScreenLayout
) -> dict[tuple[int, int], int]:
    """Stripe count (long or short edge) seen between candidate pairs that show one.

    A centre-to-centre profile crosses two white runs in each marker plus the white stripes.
    Blur may merge a few runs, so the counts are taken with a tolerance (ranges kept apart);
    the homography check of every stripe afterwards is exact.
    """
    short = 4 + (layout.stripes_short + 1) // 2
    long = 4 + (layout.stripes_long + 1) // 2
    expected = {r: layout.stripes_short for r in range(short - 1, short + 2)}
    expected.update({r: layout.stripes_long for r in range(max(short + 2, long - 3), long + 2)})
    kinds: dict[tuple[int, int], int] = {}
    for i, j in itertools.combinations(range(len(cands)), 2):
        a, b = cands[i], cands[j]
        ratio = a.size / b.size
        dist = float(np.hypot(*(b.centre - a.centre)))
        mean_size = 0.5 * (a.size + b.size)
        if not (0.4 < ratio < 2.5) or not (1.5 * mean_size < dist < 10 * mean_size):
            continue
        n = int(2 * dist) + 1
        t = np.linspace(0.0, 1.0, n)[:, None]
        runs = _count_white_runs(_sample(gray, a.centre + t * (b.centre - a.centre)))
        if runs in expected:
            kinds[(i, j)] = expected[runs]
    return kinds


def _order_quad(pts: np.ndarray) -> list[int] | None:
    """Indices of four points in the order A (top-left), B (top-right), C, D; None if not convex."""
    by_y = np.argsort(pts[:, 1], kind="stable")
    top = sorted(by_y[:2].tolist(), key=lambda n: pts[n, 0])
    bottom = sorted(by_y[2:].tolist(), key=lambda n: pts[n, 0])
    order = [top[0], top[1], bottom[0], bottom[1]]
    ring = pts[[order[0], order[1], order[3], order[2]]]
    e = np.roll(ring, -1, axis=0) - ring  # edge vectors
    f = np.roll(e, -1, axis=0)
    cross = (e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]).tolist()
    if not (all(c > 0 for c in cross) or all(c < 0 for c in cross)):
        return None
    return order


def stripe_score(
    gray: np.ndarray, screen_to_image: np.ndarray, layout: ScreenLayout, warp: object = None
) -> float:
    """Fraction of stripe/gap neighbours whose brightness order matches the layout.

    Args:
        gray: (H, W) uint8 image.
        screen_to_image: 3x3 homography from screen pixels to (ideal) image pixels.
        layout: Screen layout.
        warp: Optional callable mapping (N, 2) ideal pixels to raw pixels (lens distortion).

    Returns:
        Score in [0, 1]; 0 if the white/black contrast is too low to tell.
    """
    centres = layout.marker_centres_px
    pts_screen, whites = [], []
    for i, j, count in layout.edges:
        a, b = centres[i], centres[j]
        length = float(np.hypot(*(b - a)))
        fr = layout.stripe_fractions(count, length, horizontal=bool(abs(b[0] - a[0]) > abs(b[1] - a[1])))
        pts_screen.append(a + fr[:, None] * (b - a))
        w = np.zeros(fr.size, dtype=bool)
        w[1:-1:2] = True
        whites.append(w)
    screen = np.concatenate(pts_screen)
    img_pts = cv2.perspectiveTransform(screen.reshape(-1, 1, 2), screen_to_image).reshape(-1, 2)
    if warp is not None:
        img_pts = warp(img_pts)  # type: ignore[operator]
    values = _sample(gray, img_pts)
    white = np.concatenate(whites)
    if values[white].mean() - values[~white].mean() < 15:
        return 0.0
    good = total = 0
    start = 0
    for w in whites:
        seg = values[start : start + w.size]
        start += w.size
        diffs = np.diff(seg) * np.where(w[1:], 1, -1)
        good += int((diffs > 0).sum())
        total += diffs.size
    return good / total


def find_screen(
    gray: np.ndarray,
    cands: list[MarkerCandidate],
    layout: ScreenLayout,
    previous: np.ndarray | None = None,
) -> list[tuple[MarkerCandidate, ...]]:
    """Quadruples of candidates with the stripe pattern of the screen's four edges.

    Args:
        gray: (H, W) uint8 full image.
        cands: Candidates from :func:`find_candidates`.
        layout: Screen layout.
        previous: (4, 2) points of the last accepted screen, to rank candidates near it first.

    Returns:
        Candidates ``(A, B, C, D)``, best first (nearest ``previous``, else largest).
    """
    kinds = _pair_kinds(gray, cands, layout)
    longs = [p for p, k in kinds.items() if k == layout.stripes_long]
    shorts = {p for p, k in kinds.items() if k == layout.stripes_short}
    quads: list[tuple[MarkerCandidate, ...]] = []
    for (i, j), (k, m) in itertools.combinations(longs, 2):
        idx = [i, j, k, m]
        if len(set(idx)) < 4:
            continue
        order = _order_quad(np.array([cands[n].centre for n in idx]))
        if order is None:
            continue
        a, b, c, d = (idx[n] for n in order)
        if tuple(sorted((a, c))) in shorts and tuple(sorted((b, d))) in shorts:
            quads.append((cands[a], cands[b], cands[c], cands[d]))

    def centres(q: tuple[MarkerCandidate, ...]) -> np.ndarray:
        return np.array([c.centre for c in q])

    if previous is not None:
        quads.sort(key=lambda q: float(np.abs(centres(q) - previous).sum()))
    else:
        quads.sort(key=lambda q: -float(cv2.contourArea(centres(q)[[0, 1, 3, 2]].astype(np.float32))))
    return quads
