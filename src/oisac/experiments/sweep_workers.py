"""What the sweep engine runs inside its workers and around its local cluster."""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = [
    "call_task",
    "code_digest",
    "has_bokeh",
    "noop",
    "quiet_dask",
    "trimmed_malloc",
    "workers_ignore_ctrl_c",
]


def call_task(fn: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
    """What a worker runs for a task (its keyword arguments kept apart from ``Client.submit``'s).

    OpenCV runs on one thread in a worker: the engine runs one task per worker thread, and on
    the simulator's small images OpenCV's own threads cost CPU time without saving any (one
    braking run here: 1.02 s of CPU on one thread, 1.40 s on two, same results).
    """
    import cv2

    cv2.setNumThreads(1)
    return fn(*args, **kwargs)


def has_bokeh() -> bool:
    """Whether bokeh imports here (the dashboard's pages need it)."""
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def trimmed_malloc() -> bool:
    """Whether this process was started with ``MALLOC_TRIM_THRESHOLD_`` set (a Dask nanny's default)."""
    return "MALLOC_TRIM_THRESHOLD_" in os.environ


def noop(index: int) -> int:
    """An empty task (the engine's overhead per task is measured with it)."""
    return index


def code_digest() -> str:
    """A digest of the installed oisac's source and the numeric libraries' versions.

    Workers whose digest differs from the client's would not give bit-for-bit the same results.
    """
    import cv2
    import numpy as np

    import oisac

    root = Path(oisac.__file__).parent
    h = hashlib.sha256(f"numpy {np.__version__} opencv {cv2.__version__}".encode())
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


@contextmanager
def quiet_dask() -> Iterator[None]:
    """Dask's loggers at ERROR (their INFO and WARNING lines would break the progress bars)."""
    loggers = [logging.getLogger(name) for name in ("distributed", "tornado", "asyncio")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def silence_dask() -> None:
    """Dask's loggers at CRITICAL from now on, for a process that an interrupt is ending.

    Ctrl-C during a gather closes the client under its own reads, and Dask logs each broken
    stream as an ERROR with its traceback while it goes down; the user asked to stop, and is
    told what was kept in one line instead.
    """
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


@contextmanager
def workers_ignore_ctrl_c() -> Iterator[None]:
    """SIGINT ignored while the local workers are spawned, so that they inherit that.

    Ctrl-C in a terminal goes to every process of the job: the workers would each die with a
    traceback while this process stops them in order (it keeps what finished, then closes).
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
