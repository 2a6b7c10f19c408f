"""Authenticated packets: a truncated HMAC-SHA-256 and a freshness counter (default mode).

With a key shared by both robots, the 24-bit check field of a default-mode packet carries
``HMAC-SHA-256(key, "oisac-v1" | payload | counter)[:3]`` instead of the CRC, where the
counter is the leader's 64-bit frame counter; only its low 12 bits travel (the ``seq``
field). The receiver rebuilds the full counter from those bits and the last one it accepted,
as AUTOSAR SecOC and MAVLink 2 signing do, and accepts a packet only if the tag verifies and the
counter is newer. A forged frame passes with probability 2^-24 per candidate counter tried.
"""

from __future__ import annotations

import hashlib
import hmac
import os
from dataclasses import dataclass, field
from pathlib import Path

from oisac.errors import ConfigError, DecodeError, InputError

__all__ = ["KEY_ENV", "TAG_BYTES", "FreshnessVerifier", "LinkKey"]

KEY_ENV = "OISAC_KEY"
TAG_BYTES = 3
_DOMAIN = b"oisac-v1"
_SEQ_BITS = 12
_SEQ_MOD = 1 << _SEQ_BITS
_MIN_KEY_BYTES = 16
# counters tried after the expected one: a gap of up to this many wraps (4096 frames each,
# over 4 minutes at 16 Hz) is recovered, each try adding 2^-24 to the forgery chance
_MAX_WRAPS = 1


@dataclass(frozen=True)
class LinkKey:
    """A shared key (at least 16 bytes). Its value never appears in ``repr`` or logs."""

    secret: bytes = field(repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.secret, bytes) or len(self.secret) < _MIN_KEY_BYTES:
            raise InputError(f"a link key needs at least {_MIN_KEY_BYTES} bytes")

    def __repr__(self) -> str:
        return "LinkKey(<secret>)"

    @classmethod
    def parse(cls, text: str, source: str) -> LinkKey:
        """A key from hex text (32+ hex digits) or, failing that, the text's UTF-8 bytes.

        Raises:
            ConfigError: Too short (the message names ``source``, never the key).
        """
        text = text.strip()
        try:
            secret = bytes.fromhex(text)
        except ValueError:
            secret = text.encode("utf-8")
        if len(secret) < _MIN_KEY_BYTES:
            raise ConfigError(f"{source}: the key must have at least {_MIN_KEY_BYTES} bytes (32 hex digits)")
        return cls(secret)

    @classmethod
    def from_file(cls, path: str | Path) -> LinkKey:
        """Read a key file (hex or raw text).

        Raises:
            ConfigError: Unreadable or too short.
        """
        try:
            text = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"cannot read key file {path}: {err.__class__.__name__}") from None
        return cls.parse(text, str(path))

    @classmethod
    def from_env(cls, name: str = KEY_ENV) -> LinkKey | None:
        """The key in environment variable ``name``, or None if it is not set."""
        text = os.environ.get(name)
        return None if text is None else cls.parse(text, f"${name}")

    @classmethod
    def load(cls, path: str | Path | None) -> LinkKey | None:
        """The key from ``path`` if given, else from $OISAC_KEY, else None (no authentication)."""
        return cls.from_file(path) if path else cls.from_env()

    def tag(self, payload: bytes, counter: int) -> bytes:
        """The truncated MAC over a payload and its full counter."""
        msg = _DOMAIN + payload + counter.to_bytes(8, "big")
        return hmac.new(self.secret, msg, hashlib.sha256).digest()[:TAG_BYTES]


class FreshnessVerifier:
    """The receiver's side: verifies tags and keeps the last accepted counter.

    Args:
        key: The shared key.
        last: Last accepted counter. None (a fresh start) accepts a first packet only if its
            counter is below 4096, since the high bits cannot be known; keep the last
            accepted counter across restarts and pass it here, which also refuses replays of
            frames recorded before the restart.
    """

    def __init__(self, key: LinkKey, last: int | None = None) -> None:
        self.key = key
        self.last = last

    def candidates(self, seq: int) -> list[int]:
        """Full counters whose low 12 bits are ``seq``, newest-first order of plausibility."""
        if self.last is None:
            return [seq]
        base = self.last - (self.last % _SEQ_MOD) + seq
        if base <= self.last:
            base += _SEQ_MOD
        return [base + k * _SEQ_MOD for k in range(_MAX_WRAPS + 1)]

    def verify(self, payload: bytes, tag: bytes, seq: int) -> int:
        """The full counter of an authentic, fresh packet; it becomes the last accepted one.

        Raises:
            DecodeError: No candidate counter gives this tag (forged or corrupted, or a replay
                whose counter is not newer).
        """
        for counter in self.candidates(seq):
            if hmac.compare_digest(self.key.tag(payload, counter), tag):
                self.last = counter
                return counter
        older = (
            range(self.last - (self.last - seq) % _SEQ_MOD, -1, -_SEQ_MOD)
            if self.last is not None
            else range(0)
        )
        if any(hmac.compare_digest(self.key.tag(payload, c), tag) for c in list(older)[: _MAX_WRAPS + 1]):
            raise DecodeError("replayed packet: its counter is not newer than the last accepted")
        raise DecodeError("authentication failed")
