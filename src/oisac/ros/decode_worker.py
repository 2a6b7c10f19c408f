"""A worker thread that handles the newest item only (the follower node's image decoder).

The producer (a ROS image callback) hands items over with :meth:`LatestWorker.submit`, which
never blocks: the worker's slot holds one item, and an item not yet taken when a newer one
arrives is dropped and counted. The worker thread takes the item, runs the handler on it (a
decode, outside any lock the producer or the control timer hold) and measures how long that
took. It needs no ROS, so that it can be tested alone.
"""

from __future__ import annotations

import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

__all__ = ["LatestWorker", "WorkerStats"]

T = TypeVar("T")


@dataclass(frozen=True)
class WorkerStats:
    """What a :class:`LatestWorker` did since the last :meth:`LatestWorker.take_stats`.

    Attributes:
        handled: Items the handler finished.
        dropped: Items replaced in the slot by a newer one before the worker took them.
        busy_ms_median: Median wall time of the handler, milliseconds (None if none finished).
        busy_ms_max: Longest wall time of the handler, milliseconds (None if none finished).
        running_s: How long the handler now running has run, seconds (None when idle).
    """

    handled: int
    dropped: int
    busy_ms_median: float | None
    busy_ms_max: float | None
    running_s: float | None


class LatestWorker(Generic[T]):
    """A daemon thread that runs ``handler`` on the newest submitted item, one at a time.

    Args:
        handler: Called in the worker thread with each item it takes.
        name: The thread's name.
        clock: Monotonic clock for the handler's timings, seconds.
    """

    def __init__(
        self,
        handler: Callable[[T], None],
        name: str = "oisac-worker",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._handler = handler
        self._clock = clock
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._slot: list[T] = []  # at most one item
        self._dropped = 0
        self._busy_ms: list[float] = []
        self._started_at: float | None = None  # when the running handler started
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        """Start the worker thread."""
        self._thread.start()

    def submit(self, item: T) -> None:
        """Put ``item`` in the slot, dropping (and counting) an item not yet taken. Never blocks."""
        with self._cond:
            if self._slot:
                self._dropped += 1
            self._slot[:] = [item]
            self._cond.notify()

    def stop(self, timeout: float | None = None) -> None:
        """Ask the worker to stop and wait up to ``timeout`` s for it (a running handler finishes first).

        Args:
            timeout: Seconds to wait for the thread; None waits until it ends, 0 does not wait.
        """
        self._stop.set()
        with self._cond:
            self._slot.clear()
            self._cond.notify_all()
        if self._thread.is_alive() and threading.current_thread() is not self._thread and timeout != 0:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        """The worker thread is running."""
        return self._thread.is_alive()

    def take_stats(self) -> WorkerStats:
        """The counts and timings since the last call (and reset them)."""
        with self._cond:
            busy, dropped, started = self._busy_ms, self._dropped, self._started_at
            self._busy_ms, self._dropped = [], 0
        return WorkerStats(
            handled=len(busy),
            dropped=dropped,
            busy_ms_median=statistics.median(busy) if busy else None,
            busy_ms_max=max(busy) if busy else None,
            running_s=None if started is None else self._clock() - started,
        )

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._slot and not self._stop.is_set():
                    self._cond.wait(timeout=1.0)
                if self._stop.is_set():
                    return
                item = self._slot.pop()
                self._started_at = self._clock()
            try:
                self._handler(item)
            finally:
                with self._cond:
                    started, self._started_at = self._started_at, None
                    if started is not None:
                        self._busy_ms.append((self._clock() - started) * 1e3)
