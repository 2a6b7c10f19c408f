"""Which candidate screens of a pass to refine and decode, best first.

The order, cheapest tests first: screens that failed in recent frames go after the others and
beyond ``max_stripe_checks`` the lower-ranked ones rotate from frame to frame; every stripe is
checked through each screen's homography (one batched solve and one sampling call); screens
that share a marker with another screen that passed go after those that do not (a real
screen's markers are its own, while in a wall of look-alikes every marker is a corner of up to
four); then the data areas of the first few are scored, and the best are refined.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from oisac.link.layout import ScreenLayout
from oisac.link.memory import rotate
from oisac.link.params import DetectorParams
from oisac.link.scoring import Warp, data_scores, stripe_scores

__all__ = ["ScreenRanker", "shared_markers"]

_NONE = np.zeros(0, dtype=np.intp)


def shared_markers(ids: np.ndarray) -> np.ndarray:
    """(M,) whether each of (M, 4) screens, given by marker ids, shares a marker with another."""
    if len(ids) < 2:
        return np.zeros(len(ids), dtype=bool)
    usage = np.bincount(ids.ravel())
    return np.asarray((usage[ids] > 1).any(axis=1), dtype=bool)


class ScreenRanker:
    """Orders the candidate screens of one pass of the search.

    Args:
        layout: Screen layout (stripes, copies).
        params: Caps and thresholds (``max_stripe_checks``, ``min_stripe_score``,
            ``max_data_checks``, ``max_data_checks_cluttered``, ``max_quads``,
            ``duplicate_tolerance``).
        rank_samples: Screen points scored in each data cell, ``per_cell`` a cell, cell-major.
        per_cell: Sub-samples a cell in ``rank_samples``.
        homographies: (M, 4, 2) marker centres in raw image pixels to (M, 3, 3) screen-to-ideal
            homographies.
        warp: Map of ideal to raw pixels (lens distortion), or None.
        score_data: Whether data areas are scored (the default mode's layout without long-edge
            stripes, where the gap between two screens also makes a quadruple).
    """

    def __init__(
        self,
        layout: ScreenLayout,
        params: DetectorParams,
        rank_samples: np.ndarray,
        per_cell: int,
        homographies: Callable[[np.ndarray], np.ndarray],
        warp: Warp | None,
        score_data: bool,
    ) -> None:
        self.layout = layout
        self.params = params
        self.rank_samples = rank_samples
        self.per_cell = per_cell
        self.homographies = homographies
        self.warp = warp
        self.score_data = score_data

    def order(
        self,
        gray: np.ndarray,
        coarse: np.ndarray,
        sizes: np.ndarray,
        ids: np.ndarray,
        failed: np.ndarray,
        tried: np.ndarray,
        rotation: int,
        cluttered: bool,
        counters: dict[str, int],
    ) -> np.ndarray:
        """Indices of the screens to refine and decode, best first, at most ``max_quads``.

        Args:
            gray: (H, W) uint8 image.
            coarse: (M, 4, 2) marker centres of each screen, raw image pixels.
            sizes: (M,) mean marker size of each screen, pixels.
            ids: (M, 4) marker ids (candidates of one marker share one).
            failed: (M,) frame each screen last failed in, -1 if it did not.
            tried: (K, 4, 2) points of the screens already decoded in this image (skipped).
            rotation: Window number of the overflow over ``max_stripe_checks``.
            cluttered: The pass had more candidates than the cap: fewer data areas are scored.
            counters: Work counts to add to (``quads`` (stripe-checked), ``data_checks``).
        """
        p = self.params
        pick = np.array(rotate(np.argsort(failed, kind="stable").tolist(), p.max_stripe_checks, rotation))
        if pick.size and len(tried):
            gap = np.abs(coarse[pick][:, None] - tried[None]).max(axis=(2, 3))
            pick = pick[(gap >= p.duplicate_tolerance * sizes[pick][:, None]).all(axis=1)]
        if pick.size == 0:
            return _NONE
        counters["quads"] = counters.get("quads", 0) + int(pick.size)
        hom = self.homographies(coarse[pick])
        ok = np.flatnonzero(stripe_scores(gray, hom, self.layout, p, self.warp) >= p.min_stripe_score)
        shared = shared_markers(ids[pick[ok]])
        # in pick order (by failure already): a lexsort is stable, so unshared first within each
        keep = np.lexsort((shared, failed[pick[ok]]))
        keep = keep[: p.max_data_checks_cluttered if cluttered else p.max_data_checks]
        ok, shared = ok[keep], shared[keep]
        if ok.size > 1 and self.score_data:
            counters["data_checks"] = counters.get("data_checks", 0) + int(ok.size)
            alike, data = data_scores(
                gray, hom[ok], self.rank_samples, self.layout.copies, p, self.warp, self.per_cell
            )
            ok = ok[np.lexsort((-data, shared, ~alike, failed[pick[ok]]))]
        return np.asarray(pick[ok[: p.max_quads]], dtype=np.intp)
