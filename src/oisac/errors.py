"""Errors raised by oisac.

Every error a user can trigger with bad input derives from :class:`OisacError`, so a caller
(and the CLI) can report it as one clear message instead of a traceback.
"""

from __future__ import annotations

__all__ = ["ConfigError", "DecodeError", "InputError", "OisacError"]


class OisacError(Exception):
    """Base class of all oisac errors."""


class InputError(OisacError, ValueError):
    """An argument has the wrong type, shape, dtype or an out-of-range value."""


class ConfigError(OisacError, ValueError):
    """A configuration file (camera info, scenario, layout) is unreadable or malformed."""


class DecodeError(OisacError):
    """A received bit pattern is not a valid packet (used inside the receiver)."""
