"""The EKF benchmark's tuned noise settings, as ``oisac tune-ekf`` wrote them.

The file (``oisac/scenarios/ekf_tuned.json`` in the package) holds the setting chosen on the
tuning scenarios (``tuned``) and, labelled as such, the one best on the test trials themselves
(``best_on_test``). The simulator's EKF follower, ``oisac run --follower ekf`` and the
experiments all read the tuned one from here.
"""

from __future__ import annotations

import json
from dataclasses import fields
from importlib import resources
from pathlib import Path
from typing import Any

from oisac.errors import ConfigError, InputError
from oisac.estimation.leader import LeaderEkfSettings
from oisac.files import read_bounded

__all__ = ["TUNED_FILE", "best_on_test_ekf", "load_tuned", "tuned_ekf", "tuned_path"]

TUNED_FILE = "ekf_tuned.json"
_MAX_BYTES = 1 << 20  # the file is about 8 KiB; anything far larger is not one


def tuned_path() -> Path:
    """Where the package keeps the tuned settings."""
    return Path(str(resources.files("oisac.scenarios") / TUNED_FILE))


def load_tuned(path: Path | None = None) -> dict[str, Any]:
    """The whole tuned-settings document (``path``, or the package's file).

    Raises:
        ConfigError: The file cannot be read or is not a JSON object.
    """
    p = path or tuned_path()
    try:
        doc = json.loads(read_bounded(p, _MAX_BYTES))
    except (OSError, InputError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"cannot read the tuned EKF settings {p}: {err} (run `oisac tune-ekf`)") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{p}: not a JSON object")
    return doc


def _settings_from(doc: dict[str, Any], key: str, source: str) -> LeaderEkfSettings:
    raw = doc.get(key)
    names = {f.name for f in fields(LeaderEkfSettings)}
    if not isinstance(raw, dict) or not set(raw) <= names:
        raise ConfigError(f"{source}: {key} must be an object with fields of LeaderEkfSettings")
    try:
        return LeaderEkfSettings(**raw)
    except InputError as err:  # the settings' own checks
        raise ConfigError(f"{source}: {key}: {err}") from None


def tuned_ekf(path: Path | None = None) -> LeaderEkfSettings:
    """The tuned EKF settings (the package's ``ekf_tuned.json`` unless ``path``)."""
    return _settings_from(load_tuned(path), "tuned", str(path or TUNED_FILE))


def best_on_test_ekf(path: Path | None = None) -> LeaderEkfSettings:
    """The best EKF setting found on the test scenarios themselves (for the labelled second ratio)."""
    return _settings_from(load_tuned(path), "best_on_test", str(path or TUNED_FILE))
