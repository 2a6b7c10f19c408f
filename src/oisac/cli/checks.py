"""Checks of the command line's arguments, so that every bad one is a one-line error.

Numbers are checked against their ranges, output folders and files are checked before a long
run starts, and every file a command reads goes through :mod:`oisac.files` (bounded reads,
image sizes from headers).
"""

from __future__ import annotations

import os
import stat
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np

from oisac.errors import InputError
from oisac.files import MAX_IMAGE_BYTES, check_image, image_size, read_bounded
from oisac.link.auth import LinkKey
from oisac.link.layout import ScreenLayout

__all__ = [
    "MAX_LINE_CHARS",
    "MAX_SEED",
    "LazyBar",
    "StageProgress",
    "bounded_lines",
    "check_int",
    "load_key",
    "load_layout_arg",
    "output_dir",
    "output_file",
    "read_image",
    "regular_file",
]

#: Largest seed accepted (numpy's SeedSequence takes any non-negative integer; 63 bits suffice).
MAX_SEED = 2**63 - 1
#: Longest input line read by ``oisac tx`` (a ``v omega`` line is a few dozen characters).
MAX_LINE_CHARS = 1024


def check_int(value: object, name: str, lo: int, hi: int | None = None) -> int:
    """``value`` if it is an integer in ``[lo, hi]`` (no upper bound if ``hi`` is None).

    Raises:
        InputError: Anything else; the message names the option ``name`` and the range.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if value < lo or (hi is not None and value > hi):
        span = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        shown = str(value) if abs(value) < 10**30 else f"a {len(str(abs(value)))}-digit number"
        raise InputError(f"{name} must be an integer {span}, got {shown}")
    return value


def _why(err: OSError) -> str:
    return err.strerror or err.__class__.__name__


def output_dir(path: Path, name: str = "--out") -> Path:
    """Create the output folder ``path`` if needed and check that it can be written to.

    Raises:
        InputError: It cannot be created (a file is in the way, no permission) or written.
    """
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise InputError(f"{name} {path}: exists and is not a folder") from None
    except OSError as err:
        raise InputError(f"{name} {path}: cannot create the folder: {_why(err)}") from None
    if not path.is_dir():
        raise InputError(f"{name} {path}: not a folder")
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{name} {path}: the folder is not writable")
    return path


def output_file(path: Path, name: str) -> Path:
    """Check, before any work, that the file ``path`` can be written.

    Its folder must exist and be writable, and the path must not be a folder, a pipe or a device.

    Raises:
        InputError: It cannot be.
    """
    try:
        info = os.stat(path)
    except FileNotFoundError:
        info = None
    except OSError as err:
        raise InputError(f"{name} {path}: cannot write here: {_why(err)}") from None
    if info is not None and not stat.S_ISREG(info.st_mode):
        raise InputError(f"{name} {path}: exists and is not a regular file")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{name} {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK) or (info is not None and not os.access(path, os.W_OK)):
        raise InputError(f"{name} {path}: not writable")
    return path


def regular_file(path: Path, name: str) -> Path:
    """``path`` if it is an existing regular file (not a folder, a pipe or a device).

    Raises:
        InputError: It is not.
    """
    try:
        info = os.stat(path)
    except OSError as err:
        raise InputError(f"{name} {path}: {_why(err)}") from None
    if not stat.S_ISREG(info.st_mode):
        raise InputError(f"{name} {path}: not a regular file")
    return path


def load_key(path: Path | None) -> LinkKey | None:
    """The key in the key file ``path`` (a regular file of at most 4 KiB), else $OISAC_KEY, else None.

    Raises:
        ConfigError: The file cannot be read, is not a regular file, is too large, or holds no
            valid key (the message never shows the key).
    """
    return LinkKey.load(path)


def load_layout_arg(path: Path | None) -> ScreenLayout | None:
    """The layout in the layout file ``path`` (``--layout``), or None (the mode's built-in one).

    Raises:
        ConfigError: The file cannot be read or is not a valid layout file (one line naming
            the file and the key).
    """
    if path is None:
        return None
    from oisac.link.layout_file import load_layout

    return load_layout(path)


def read_image(path: Path) -> np.ndarray:
    """An image file as an 8-bit BGR array, refused before decoding if too large.

    The file must be a regular file of at most 64 MiB, in a format whose header gives its
    size (see :data:`oisac.files.IMAGE_FORMATS`), of at most 4096 x 4096 pixels.

    Raises:
        InputError: ``no such file``, ``not a readable image`` (not one of those formats, or
            a file OpenCV cannot decode), or a message naming the limit exceeded.
    """
    if not os.path.lexists(path):
        raise InputError("no such file")
    data = read_bounded(path, MAX_IMAGE_BYTES, "image")
    if image_size(data) is None:
        raise InputError("not a readable image")  # not a format whose header gives the size
    check_image(data, str(path))
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error:
        image = None
    if image is None:
        raise InputError("not a readable image")
    return np.asarray(image)


def bounded_lines(stream: TextIO, limit: int = MAX_LINE_CHARS) -> Iterator[str]:
    """The lines of ``stream``; a line over ``limit`` characters is reported on stderr and skipped.

    Unlike iterating over the stream, this never holds more than ``limit`` characters of one
    line (``oisac tx < /dev/zero`` does not fill the memory).
    """
    while True:
        line = stream.readline(limit + 1)
        if not line:
            return
        if len(line) <= limit or line.endswith("\n"):
            yield line
            continue
        while line and not line.endswith("\n"):  # drop the rest of the long line
            line = stream.readline(limit + 1)
        print(f"oisac tx: skipped: a line over {limit} characters", file=sys.stderr)


class LazyBar:
    """A tqdm progress bar on stderr, opened at the first update.

    An argument error raised before any progress then prints nothing but its one line.

    Args:
        total: Steps in all.
        desc: The bar's label.
        unit: The step's unit.
    """

    def __init__(self, total: int, desc: str, unit: str) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self._bar: Any = None

    def update(self, n: int = 1) -> None:
        """Advance the bar by ``n`` steps (opening it first if needed)."""
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=self.desc, unit=self.unit, file=sys.stderr)
        self._bar.update(n)

    def close(self) -> None:
        """Close the bar if it was opened."""
        if self._bar is not None:
            self._bar.close()

    def __enter__(self) -> LazyBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StageProgress:
    """The main job's progress: one bar per stage, ``stage k of n``, and an ETA for all stages.

    Each stage's bar is closed as soon as it is full, so that no line is printed twice. The
    overall ETA weighs the stages by ``weights`` (their shares of a measured run) and scales the
    time elapsed so far.

    Args:
        weights: Stage name -> its expected share of the whole (any positive scale), in order.
        clock: Seconds, monotonic (``time.monotonic``).
        file: Where the bars go (stderr).
    """

    def __init__(
        self, weights: dict[str, float], clock: Callable[[], float] | None = None, file: TextIO | None = None
    ) -> None:
        import time

        self.weights = dict(weights)
        self._clock = clock or time.monotonic
        self._file = file or sys.stderr
        self._t0 = self._clock()
        self._done: list[str] = []  # stages finished
        self._stage: str | None = None
        self._bar: Any = None
        self.eta_s: float | None = None

    def _fraction(self, stage: str, done: int, total: int) -> float:
        mean = sum(self.weights.values()) / max(len(self.weights), 1)
        weights = {**self.weights, **({} if stage in self.weights else {stage: mean})}
        finished = sum(weights.get(s, mean) for s in self._done)
        current = weights[stage] * (done / total if total else 1.0)
        return (finished + current) / sum(weights.values())

    def __call__(self, stage: str, done: int, total: int) -> None:
        """Report ``done`` of ``total`` steps of ``stage``."""
        if stage != self._stage:
            self.close()
            from tqdm import tqdm

            names = list(self.weights) + [s for s in [stage] if s not in self.weights]
            k = names.index(stage) + 1
            unit = "run" if total < 500 else "frame"
            self._bar = tqdm(
                total=total, desc=f"stage {k} of {len(names)}: {stage}", unit=unit, file=self._file
            )
            self._stage = stage
        fraction = self._fraction(stage, done, total)
        elapsed = self._clock() - self._t0
        self.eta_s = elapsed * (1 - fraction) / fraction if fraction > 0 else None
        if self.eta_s is not None:
            self._bar.set_postfix_str(f"all stages: {self.eta_s:.0f} s to go", refresh=False)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self.close()

    def close(self) -> None:
        """Close the current stage's bar (it is kept on screen, printed once)."""
        if self._bar is not None:
            self._bar.close()
            if self._stage is not None and self._stage not in self._done:
                self._done.append(self._stage)
        self._bar, self._stage = None, None
