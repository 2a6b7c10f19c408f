"""Sub-pixel marker geometry from grey-level profiles across the markers' outer white ring.

The outer ring's centre line is a rectangle inset by half a module, so the intersection of its
diagonals is the projection of the marker's centre. Unlike an edge, the centre of a thin
blurred bar moves neither with blur nor with the binarisation threshold. All markers and sides
are done at once: one ``cv2.remap`` call and closed-form line fits.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["diagonal_centres", "refine_rings", "sample"]

_T = np.linspace(0.2, 0.8, 7)  # profile positions along a side
_N_S = 15  # samples across a side
_MIN_CONTRAST = 20.0  # grey levels between the ring and its dark surroundings


def sample(gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear grey values at (N, 2) float pixel positions (outside the image reads 0)."""
    mx = np.ascontiguousarray(pts[:, 0], dtype=np.float32).reshape(1, -1)
    my = np.ascontiguousarray(pts[:, 1], dtype=np.float32).reshape(1, -1)
    out = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.ravel().astype(np.float64)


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


def diagonal_centres(quads: np.ndarray) -> np.ndarray:
    """Intersections of the diagonals of (N, 4, 2) ring-ordered quadrilaterals, (N, 2)."""
    h = _homogeneous(quads)
    c = _cross(_cross(h[:, 0], h[:, 2]), _cross(h[:, 1], h[:, 3]))
    w = np.where(np.abs(c[:, 2]) > 1e-12, c[:, 2], np.nan)
    return np.asarray(c[:, :2] / w[:, None], dtype=np.float64)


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
    p = np.roll(quads, 1, axis=1)  # side k runs from corner k-1 to corner k
    d = quads - p
    length = np.linalg.norm(d, axis=2)  # (N, 4)
    safe = np.where(length > 0, length, 1.0)
    normal = np.stack([d[..., 1], -d[..., 0]], axis=2) / safe[..., None]
    outward = np.einsum("nkj,nkj->nk", normal, p + 0.5 * d - quads.mean(axis=1, keepdims=True))
    normal[outward < 0] *= -1
    module = np.roll(length, 1, axis=1) / modules  # the ring across side k, in pixels
    offs = np.linspace(*s_range, _N_S)[None, None, :] * module[..., None]  # (N, 4, S)
    base = p[:, :, None, :] + _T[None, None, :, None] * d[:, :, None, :]  # (N, 4, T, 2)
    pts = base[:, :, :, None, :] + offs[:, :, None, :, None] * normal[:, :, None, None, :]
    vals = sample(gray, pts.reshape(-1, 2)).reshape(n, 4, _T.size, _N_S)
    low = vals.min(axis=3, keepdims=True)
    high = vals.max(axis=3, keepdims=True)
    weight = np.clip(vals - 0.5 * (low + high), 0.0, None)  # the bump above half height
    total = weight.sum(axis=3)
    valid = (total > 0) & ((high - low)[..., 0] >= _MIN_CONTRAST)
    peak = (weight * offs[:, :, None, :]).sum(axis=3) / np.where(total > 0, total, 1.0)
    on_ring = base + peak[..., None] * normal[:, :, None, :]  # (N, 4, T, 2)
    # total-least-squares line per side over the valid profiles
    wt = valid.astype(np.float64)
    count = wt.sum(axis=2)
    mean = (on_ring * wt[..., None]).sum(axis=2) / np.maximum(count, 1.0)[..., None]
    q = on_ring - mean[:, :, None, :]
    sxx = (wt * q[..., 0] ** 2).sum(axis=2)
    syy = (wt * q[..., 1] ** 2).sum(axis=2)
    sxy = (wt * q[..., 0] * q[..., 1]).sum(axis=2)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    nx, ny = -np.sin(theta), np.cos(theta)
    lines = np.stack([nx, ny, -(nx * mean[..., 0] + ny * mean[..., 1])], axis=2)
    corners = _cross(lines, np.roll(lines, -1, axis=1))  # corner k: side k meets side k+1
    w = corners[..., 2]
    ok = (count >= 3).all(axis=1) & (np.abs(w) > 1e-9).all(axis=1) & (length > 2).all(axis=1)
    rings = corners[..., :2] / np.where(np.abs(w) > 1e-9, w, 1.0)[..., None]
    return rings, ok
