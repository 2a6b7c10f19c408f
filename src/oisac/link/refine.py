"""Sub-pixel marker geometry from grey-level profiles across the markers' outer white ring.

The outer ring's centre line is a rectangle inset by half a module, so the intersection of its
diagonals is the projection of the marker's centre. Unlike an edge, the centre of a thin
blurred bar moves neither with blur nor with the binarisation threshold. All markers and sides
are done at once: one ``cv2.remap`` call and closed-form line fits.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

__all__ = ["diagonal_centres", "refine_rings", "ring_sides", "sample", "sample_xy"]

_T = np.linspace(0.2, 0.8, 7)  # profile positions along a side
_N_S = 15  # samples across a side
_MIN_CONTRAST = 20.0  # grey levels between the ring and its dark surroundings
_MAP_COLS = 8192
_PREV = [3, 0, 1, 2]  # side k runs from corner k-1 to corner k
_NEXT = [1, 2, 3, 0]


def sample(gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear grey values at (N, 2) float pixel positions (outside the image reads 0)."""
    return sample_xy(gray, pts[:, 0], pts[:, 1])


def sample_xy(gray: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """As :func:`sample`, the positions given as their (N,) x and y coordinates (any shape)."""
    n = x.size
    # cv2.remap maps are limited to 32767 columns: fold long point lists into rows
    cols = n if n <= _MAP_COLS else _MAP_COLS
    rows = -(-n // cols) if n else 1
    if n and rows * cols == n:  # no padding: the maps are the coordinates as float32
        mx = x.astype(np.float32).ravel()
        my = y.astype(np.float32).ravel()
    else:
        mx = np.zeros(rows * max(cols, 1), dtype=np.float32)
        my = np.zeros_like(mx)
        mx[:n], my[:n] = x.ravel(), y.ravel()
    out = cv2.remap(
        gray,
        mx.reshape(rows, -1),
        my.reshape(rows, -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return out.ravel()[:n].astype(np.float64)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _homogeneous(pts: np.ndarray) -> np.ndarray:
    return np.concatenate([pts, np.ones((*pts.shape[:-1], 1))], axis=-1)


def ring_sides(rings: np.ndarray) -> np.ndarray:
    """(N, 4) side lengths of (N, 4, 2) ring-ordered quadrilaterals: side k from corner k-1 to k.

    As ``np.linalg.norm(rings - np.roll(rings, 1, axis=1), axis=2)``, to the bit, at a fifth
    of its cost (it runs several times a tracked frame).
    """
    d = rings - rings[:, _PREV]
    return np.asarray(np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]))


def diagonal_centres(quads: np.ndarray) -> np.ndarray:
    """Intersections of the diagonals of (N, 4, 2) ring-ordered quadrilaterals, (N, 2)."""
    h = _homogeneous(quads)
    c = _cross(_cross(h[:, 0], h[:, 2]), _cross(h[:, 1], h[:, 3]))
    w = np.where(np.abs(c[:, 2]) > 1e-12, c[:, 2], np.nan)
    return np.asarray(c[:, :2] / w[:, None], dtype=np.float64)


@functools.lru_cache(maxsize=8)
def _offsets(s_range: tuple[float, float]) -> np.ndarray:
    """The ``_N_S`` profile positions across a side over ``s_range``, modules (read-only)."""
    out = np.linspace(s_range[0], s_range[1], _N_S)
    out.flags.writeable = False
    return out


def refine_rings(
    gray: np.ndarray, quads: np.ndarray, modules: int, s_range: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Fit the centre lines of the outer rings of markers.

    Args:
        gray: (H, W) uint8 image.
        quads: (N, 4, 2) ring-ordered corners of a rectangle near each marker's ring: its
            outer contour, or last frame's ring centre line.
        modules: Marker side in modules (the ring is one module wide).
        s_range: Profile extent across each side, in modules, positive outwards from the
            given rectangle; it must hold the ring and some dark on both of its sides.

    Returns:
        ``(rings, ok)``: (N, 4, 2) corners of the ring centre lines, and (N,) whether each
        marker had enough contrast on all four sides (``rings`` is unusable where not).
    """
    n = quads.shape[0]
    p = quads[:, _PREV]
    d = quads - p
    length = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)  # (N, 4)
    safe = np.where(length > 0, length, 1.0)
    normal = np.empty_like(d)
    normal[..., 0] = d[..., 1] / safe
    normal[..., 1] = -d[..., 0] / safe
    rel = p + 0.5 * d - quads.mean(axis=1, keepdims=True)
    sign = np.where((normal * rel).sum(axis=2) < 0, -1.0, 1.0)
    normal *= sign[..., None]
    module = length[:, _PREV] / modules  # the ring across side k, in pixels
    offs = _offsets((float(s_range[0]), float(s_range[1]))) * module[..., None]  # (N, 4, S)
    base = p[:, :, None, :] + _T[:, None] * d[:, :, None, :]  # (N, 4, T, 2)
    pts = base[:, :, :, None, :] + offs[:, :, None, :, None] * normal[:, :, None, None, :]
    vals = sample(gray, pts.reshape(-1, 2)).reshape(n, 4, _T.size, _N_S)
    low = vals.min(axis=3)
    high = vals.max(axis=3)
    weight = vals - (0.5 * (low + high))[..., None]
    np.maximum(weight, 0.0, out=weight)  # the bump above half height
    total = weight.sum(axis=3)
    valid = (total > 0) & (high - low >= _MIN_CONTRAST)
    peak = np.einsum("nkts,nks->nkt", weight, offs) / np.where(total > 0, total, 1.0)
    on_ring = base + peak[..., None] * normal[:, :, None, :]  # (N, 4, T, 2)
    # total-least-squares line per side over the valid profiles
    wt = valid.astype(np.float64)
    count = wt.sum(axis=2)
    mean = np.einsum("nkt,nktj->nkj", wt, on_ring) / np.maximum(count, 1.0)[..., None]
    q = on_ring - mean[:, :, None, :]
    qx, qy = q[..., 0], q[..., 1]
    sxx = np.einsum("nkt,nkt->nk", wt * qx, qx)
    syy = np.einsum("nkt,nkt->nk", wt * qy, qy)
    sxy = np.einsum("nkt,nkt->nk", wt * qx, qy)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    nx, ny = -np.sin(theta), np.cos(theta)
    c = -(nx * mean[..., 0] + ny * mean[..., 1])
    # corner k: side k meets side k+1 (cross product of the two lines)
    nx2, ny2, c2 = nx[:, _NEXT], ny[:, _NEXT], c[:, _NEXT]
    cx = ny * c2 - c * ny2
    cy = c * nx2 - nx * c2
    w = nx * ny2 - ny * nx2
    good_w = np.abs(w) > 1e-9
    ok = (count >= 3).all(axis=1) & good_w.all(axis=1) & (length > 2).all(axis=1)
    ws = np.where(good_w, w, 1.0)
    rings = np.stack([cx / ws, cy / ws], axis=2)
    return rings, ok
