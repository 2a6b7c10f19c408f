"""Checking many candidate screens at once: homographies, stripes and data areas in numpy.

A wall of look-alikes gives hundreds of candidate screens; checking them one at a time costs
a Python round trip each. Here every screen's homography comes from one batched solve, and
every sample point of every screen from one bilinear sampling call, so that all screens of a
pass can be ranked and only the best few are refined and decoded.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from oisac.link.layout import ScreenLayout
from oisac.link.params import DetectorParams
from oisac.link.refine import sample_xy

__all__ = ["cell_samples", "data_scores", "homographies", "stripe_scores"]

_FEW = 8  # screens up to which homographies are computed one by one
_SUB = np.array([-0.25, 0.0, 0.25])  # sub-sample offsets inside a cell, in cell sizes


def cell_samples(rect: tuple[float, float, float, float], nx: int, ny: int) -> np.ndarray:
    """(ny * nx * 9, 2) screen points: nine sub-samples of each cell of a grid, cell-major.

    Args:
        rect: ``(x0, y0, x1, y1)`` of the data matrix, screen pixels.
        nx: Cells per row.
        ny: Rows of cells.
    """
    x0, y0, x1, y1 = rect
    cw, ch = (x1 - x0) / nx, (y1 - y0) / ny
    cx = x0 + (np.arange(nx) + 0.5) * cw
    cy = y0 + (np.arange(ny) + 0.5) * ch
    # (ny, nx, 3, 3) sub-samples, flattened cell-major
    gx = cx[None, :, None, None] + _SUB[None, None, None, :] * cw
    gy = cy[:, None, None, None] + _SUB[None, None, :, None] * ch
    gx, gy = np.broadcast_arrays(gx, gy)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


Warp = Callable[[np.ndarray], np.ndarray]


def homographies(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(M, 3, 3) homographies taking the (4, 2) ``src`` points to each of (M, 4, 2) ``dst``.

    The direct linear transform with h33 = 1, one batched 8 x 8 solve (as
    ``cv2.getPerspectiveTransform`` does per screen). Degenerate rows give NaN.
    """
    m = len(dst)
    if m <= _FEW:  # OpenCV's per-screen call is quicker than setting up the batch
        return np.array([_one(src, d) for d in dst]).reshape(m, 3, 3)
    x, y = src[:, 0], src[:, 1]
    u, v = dst[..., 0], dst[..., 1]  # (M, 4)
    a = np.zeros((m, 8, 8))
    one, zero = np.ones(4), np.zeros(4)
    a[:, 0::2, :] = np.stack([x, y, one, zero, zero, zero, np.zeros(4), np.zeros(4)], axis=1)[None]
    a[:, 1::2, :] = np.stack([zero, zero, zero, x, y, one, np.zeros(4), np.zeros(4)], axis=1)[None]
    a[:, 0::2, 6], a[:, 0::2, 7] = -u * x, -u * y
    a[:, 1::2, 6], a[:, 1::2, 7] = -v * x, -v * y
    b = np.empty((m, 8))
    b[:, 0::2], b[:, 1::2] = u, v
    h = np.full((m, 9), np.nan)
    ok = np.abs(np.linalg.det(a)) > 1e-12
    if ok.any():
        h[ok, :8] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
        h[ok, 8] = 1.0
    return h.reshape(m, 3, 3)


def _one(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    try:
        return np.asarray(cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32)))
    except cv2.error:
        return np.full((3, 3), np.nan)


def _project(hom: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, P) x and y images of (P, 2) screen points through (M, 3, 3) homographies."""
    h = hom.reshape(-1, 9)
    x, y = pts[:, 0], pts[:, 1]
    # each coordinate as an (M, 1) x (P,) outer sum: quicker than M small matrix products
    w = h[:, 6:7] * x + h[:, 7:8] * y + h[:, 8:9]
    small = np.abs(w) < 1e-12
    if small.any():
        w = np.where(small, np.nan, w)
    u = (h[:, 0:1] * x + h[:, 1:2] * y + h[:, 2:3]) / w
    v = (h[:, 3:4] * x + h[:, 4:5] * y + h[:, 5:6]) / w
    return u, v


def _sample_all(gray: np.ndarray, u: np.ndarray, v: np.ndarray, warp: Warp | None) -> np.ndarray:
    """Grey values at (M, P) ideal pixels ``u``, ``v``, (M, P); points off the image (or NaN) read 0."""
    shape = u.shape
    if warp is not None:
        flat = warp(np.stack([u.ravel(), v.ravel()], axis=1))
        u, v = flat[:, 0], flat[:, 1]
    if not (np.isfinite(u).all() and np.isfinite(v).all()):  # (a quarter of the replacement's cost)
        u = np.nan_to_num(u, nan=-1.0, posinf=-1.0, neginf=-1.0)
        v = np.nan_to_num(v, nan=-1.0, posinf=-1.0, neginf=-1.0)
    return sample_xy(gray, u, v).reshape(shape)


def stripe_scores(
    gray: np.ndarray, hom: np.ndarray, layout: ScreenLayout, params: DetectorParams, warp: Warp | None = None
) -> np.ndarray:
    """(M,) fraction of stripe and quiet-zone neighbours in the layout's brightness order.

    As :func:`~oisac.link.markers.stripe_score` for each of (M, 3, 3) screen-to-ideal-image
    homographies: 0 where the stripes have less than ``params.stripe_contrast``.
    """
    screen, white, prev, nxt = layout.stripe_samples
    values = _sample_all(gray, *_project(hom, screen), warp)
    contrast = values[:, white].mean(axis=1) - values[:, ~white].mean(axis=1)
    rises = (values[:, nxt] - values[:, prev]) * np.where(white[nxt], 1.0, -1.0)
    return np.asarray(np.where(contrast >= params.stripe_contrast, (rises > 0).mean(axis=1), 0.0))


def data_scores(
    gray: np.ndarray,
    hom: np.ndarray,
    cell_samples: np.ndarray,
    copies: int,
    params: DetectorParams,
    warp: Warp | None = None,
    per_cell: int = 9,
) -> tuple[np.ndarray, np.ndarray]:
    """How much each screen's data area looks like data: ``(alike, score)``, both (M,).

    Args:
        gray: (H, W) uint8 image.
        hom: (M, 3, 3) homographies from screen pixels to ideal image pixels.
        cell_samples: (cells * k, 2) screen points, ``k`` sub-samples per data cell, cell-major.
        copies: Copies of the packet stacked in the matrix (1: no copy check).
        params: ``min_copy_agreement``.
        warp: Optional map of ideal to raw pixels (lens distortion).
        per_cell: Sub-samples per cell in ``cell_samples``.

    Returns:
        ``alike``: the copies' cells agree; ``score``: white-black spread of the cells times
        the share of their sub-samples' variance that lies between cells (a real cell is one
        level; the gap between two screens, or a tiled wall, is not cut into such cells).
    """
    m = len(hom)
    sub = _sample_all(gray, *_project(hom, cell_samples), warp).reshape(m, -1, per_cell)
    # (M, cells): samples of a uint8 image are whole grey levels, so their sum is exact in any
    # order and a product with ones gives sub.mean(axis=2) to the bit, at a fraction of its cost
    means = (sub @ np.ones(per_cell)) / per_cell if gray.dtype == np.uint8 else sub.mean(axis=2)
    ordered = np.sort(means, axis=1)
    half = ordered.shape[1] // 2
    hi, lo = ordered[:, half:].mean(axis=1), ordered[:, :half].mean(axis=1)
    total = sub.reshape(m, -1).var(axis=1)
    uniform = np.where(total > 0, means.var(axis=1) / np.maximum(total, 1e-12), 0.0)
    alike = np.zeros(m, dtype=bool)
    if copies > 1:
        cells = (means > 0.5 * (hi + lo)[:, None]).reshape(m, copies, -1)
        agree = (cells == cells[:, :1]).all(axis=1).mean(axis=1)
        alike = agree >= params.min_copy_agreement
    return alike, np.asarray((hi - lo) * uniform)
