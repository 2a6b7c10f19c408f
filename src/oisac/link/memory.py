"""Which look-alikes to try: screens that failed recently go last, and the overflow rotates.

A fixed set of look-alike screens (posters, a tiled wall) larger than the real one would
otherwise be tried first in every frame, and with a per-image budget the real screen would
never be reached. Two defences, both cheap: a screen that did not decode is tried after the
untried ones for a few frames (least recently failed first, so they take turns), and beyond a
cap the lower-ranked screens are a window that moves from frame to frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

import numpy as np

__all__ = ["FailedScreens", "rotate"]

T = TypeVar("T")


def rotate(ranked: Sequence[T], cap: int, rotation: int) -> list[T]:
    """At most ``cap`` items: the best half of ``cap``, then a window over the others.

    Args:
        ranked: Items, best first.
        cap: How many to keep.
        rotation: Window number (e.g. a frame count): window ``k`` starts ``k`` widths on.

    Returns:
        The kept items, the best half first, then the window in rank order of the rest.
    """
    if len(ranked) <= cap:
        return list(ranked)
    head, rest = list(ranked[: cap // 2]), list(ranked[cap // 2 :])
    width = cap - len(head)
    start = (rotation * width) % len(rest)
    window = sorted((start + k) % len(rest) for k in range(width))
    return head + [rest[k] for k in window]


class FailedScreens:
    """Screens that were decoded and failed in the last few frames, by centre and size.

    Args:
        frames: How many frames a failure is remembered.
        capacity: Most failures remembered (the oldest are dropped).
        tolerance: A screen is a remembered one when their centres are closer than this many
            marker sizes.
    """

    def __init__(self, frames: int, capacity: int = 64, tolerance: float = 0.5) -> None:
        self.frames = frames
        self.capacity = capacity
        self.tolerance = tolerance
        self._centres = np.zeros((0, 2))
        self._sizes = np.zeros(0)
        self._when = np.zeros(0, dtype=np.int64)

    def add(self, points: np.ndarray, size: float, frame: int) -> None:
        """Remember a screen (its (4, 2) points and marker size) that failed in ``frame``."""
        self._centres = np.vstack([self._centres, points.mean(axis=0)])[-self.capacity :]
        self._sizes = np.append(self._sizes, size)[-self.capacity :]
        self._when = np.append(self._when, frame)[-self.capacity :]

    def forget(self, frame: int) -> None:
        """Drop failures older than the memory, as of ``frame``."""
        keep = self._when > frame - self.frames
        self._centres, self._sizes, self._when = self._centres[keep], self._sizes[keep], self._when[keep]

    def failed_at(self, centres: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        """For (M, 2) screen centres with (M,) marker sizes: the frame each last failed, or -1."""
        out = np.full(len(centres), -1, dtype=np.int64)
        if len(self._when) == 0 or len(centres) == 0:
            return out
        dist = np.hypot(*(centres[:, None, :] - self._centres[None, :, :]).transpose(2, 0, 1))
        near = dist < self.tolerance * np.maximum(sizes[:, None], self._sizes[None, :])
        when = np.where(near, self._when[None, :], -1)
        return np.asarray(when.max(axis=1), dtype=np.int64)

    def order(self, centres: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        """A stable order of the screens: never failed first, then least recently failed."""
        return np.argsort(self.failed_at(centres, sizes), kind="stable")
