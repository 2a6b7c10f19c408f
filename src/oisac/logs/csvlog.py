"""Reading a run's CSV log (written by ``oisac run`` and ``oisac experiments``) back."""

from __future__ import annotations

import csv
from collections.abc import Iterable
from pathlib import Path

from oisac.errors import ConfigError

__all__ = ["read_log_csv"]


def read_log_csv(path: Path, needed: Iterable[str] = ("t",)) -> list[dict[str, float]]:
    """The rows of a run's CSV log as floats (NaN where the run logged none).

    Args:
        path: The CSV file.
        needed: Columns it must have.

    Raises:
        ConfigError: The file cannot be read, is not text, has no rows, lacks a column of
            ``needed``, or holds a value that is not a number (one line, with the line number).
    """
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            raw = list(reader)
            header = reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        why = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise ConfigError(f"cannot read {path}: {why}") from None
    if not raw:
        raise ConfigError(f"{path}: no rows")
    missing = sorted(set(needed) - set(header))
    if missing:
        raise ConfigError(f"{path}: missing column(s) {', '.join(missing)}")
    rows: list[dict[str, float]] = []
    for line, row in enumerate(raw, start=2):
        try:
            if None in row:
                raise ValueError("more values than columns")
            rows.append({k: float(v) for k, v in row.items()})
        except (TypeError, ValueError):
            raise ConfigError(f"{path}: line {line}: a value is missing, extra or not a number") from None
    return rows
