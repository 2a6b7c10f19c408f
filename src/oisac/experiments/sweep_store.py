"""The sweep engine's result store: one file per finished task, written whole or not at all."""

from __future__ import annotations

import hashlib
import os
import pickle
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["ResultStore"]

_RECORD = ".pkl"
_RECORD_VERSION = 1


def _write_bytes_atomic(path: Path, data: bytes) -> None:
    """``data`` to ``path`` whole or not at all: a temporary file, flushed to disk, renamed over it."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class ResultStore:
    """Finished tasks on disk: one file per task, named by a hash of its key, written atomically.

    The records are pickles: keep the folder as private as the output it belongs to (a record
    is loaded only from a folder the command was told to resume from).

    Args:
        directory: The store's folder (created).
        resume: Keep the records found there; otherwise they are removed first.
    """

    def __init__(self, directory: str | os.PathLike[str], resume: bool = False) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        if not resume:
            for old in self.directory.glob(f"*{_RECORD}"):
                old.unlink(missing_ok=True)
        self.loaded = 0  # records found and used by this store's sweeps
        self.saved = 0  # records written

    def path(self, key: str) -> Path:
        """The record file of a task key."""
        return self.directory / (hashlib.sha256(key.encode()).hexdigest()[:40] + _RECORD)

    def __len__(self) -> int:
        return sum(1 for _ in self.directory.glob(f"*{_RECORD}"))

    def load(self, key: str) -> tuple[bool, Any]:
        """``(True, result)`` if the task's record is there and whole, else ``(False, None)``."""
        try:
            record = pickle.loads(self.path(key).read_bytes())
        except FileNotFoundError:
            return False, None
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, IndexError):
            return False, None  # unreadable or from other code: the task runs again
        if not (isinstance(record, dict) and record.get("version") == _RECORD_VERSION):
            return False, None
        if record.get("key") != key:
            return False, None
        self.loaded += 1
        return True, record["value"]

    def save(self, key: str, value: Any) -> None:
        """Write a task's record (atomically)."""
        data = pickle.dumps({"version": _RECORD_VERSION, "key": key, "value": value}, protocol=5)
        _write_bytes_atomic(self.path(key), data)
        self.saved += 1
