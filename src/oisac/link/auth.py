"""Authenticated packets: a truncated HMAC-SHA-256 and a freshness counter (default mode).

With a key shared by both robots, the 24-bit check field of a default-mode packet carries
``HMAC-SHA-256(key, "oisac-v1" | payload | counter)[:3]`` instead of the CRC, where the
counter is the leader's 64-bit frame counter; only its low 12 bits travel (the ``seq``
field). The receiver rebuilds the full counter from those bits and the last one it accepted,
as AUTOSAR SecOC and MAVLink 2 signing do, and accepts a packet only if the tag verifies and the
counter is newer. A forged frame passes with probability 2^-24 per candidate counter tried.

Two counter kinds. A plain frame counter (the default) needs the receiver to know roughly
where it stands: from the last accepted counter, or, at a fresh start, by the counter being
below 4096. A clock counter, the leader's clock in milliseconds (as MAVLink 2 signing uses a
timestamp), survives restarts of either robot without saved state: a receiver with a clock
synchronised to the leader's (NTP or chrony, as a multi-robot ROS setup has anyway) takes
the high bits from its own clock, and a recording older than about 8 s is refused even then.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import os
import secrets
import string
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from oisac.errors import ConfigError, DecodeError, InputError
from oisac.files import read_bounded

__all__ = ["DEFAULT_SALT", "KEY_ENV", "TAG_BYTES", "FreshnessVerifier", "LinkKey", "check_max_lead"]

KEY_ENV = "OISAC_KEY"
TAG_BYTES = 3
_DOMAIN = b"oisac-v1"
_SEQ_BITS = 12
_SEQ_MOD = 1 << _SEQ_BITS
_MIN_KEY_BYTES = 16
_MAX_KEY_FILE = 4096  # bytes read from a key file at most
_BASE64_PREFIX = "base64:"
#: The salt ``oisac keygen --passphrase`` uses unless given one (a fleet should use its own).
DEFAULT_SALT = "oisac-link-key"
# counters tried after the expected one: a gap of up to this many wraps (4096 frames each,
# over 4 minutes at 16 Hz) is recovered, each try adding 2^-24 to the forgery chance
_MAX_WRAPS = 1
_CLOCK_CANDIDATES = 2  # clock counters tried: a frame up to 2 x 4.096 s old, less the lead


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
        """A key from its text: hex (an even number of digits, at least 32) or ``base64:...``.

        Nothing else is accepted: a human-chosen text used as the HMAC key is recovered offline
        from two recorded frames in well under a second. A passphrase goes through
        :meth:`from_passphrase` (scrypt) instead, as ``oisac keygen --passphrase`` does.

        Raises:
            ConfigError: Not one of those formats, or under 128 bits (the message names
                ``source``, never the key).
        """
        text = text.strip()
        if text.startswith(_BASE64_PREFIX):
            try:
                secret = base64.b64decode(text[len(_BASE64_PREFIX) :], validate=True)
            except (binascii.Error, ValueError):
                raise ConfigError(f"{source}: the key after 'base64:' is not valid base64") from None
        elif text and all(c in string.hexdigits for c in text):
            if len(text) % 2:
                raise ConfigError(f"{source}: a hex key needs an even number of digits, got {len(text)}")
            secret = bytes.fromhex(text)
        else:
            raise ConfigError(
                f"{source}: a key must be hex or 'base64:...' (make one with `oisac keygen`, or derive "
                "one from a passphrase with `oisac keygen --passphrase`)"
            )
        if len(secret) < _MIN_KEY_BYTES:
            raise ConfigError(f"{source}: the key must have at least {_MIN_KEY_BYTES} bytes (32 hex digits)")
        return cls(secret)

    @classmethod
    def generate(cls) -> LinkKey:
        """A new random 256-bit key from the operating system's cryptographic source.

        (Not a seeded ``numpy.random.Generator``: a key must not be reproducible from a seed.)
        """
        return cls(secrets.token_bytes(32))

    @classmethod
    def from_passphrase(cls, passphrase: str, salt: str = DEFAULT_SALT) -> LinkKey:
        """A 256-bit key derived from a passphrase with scrypt (``hashlib``; N = 2^15, r = 8, p = 1).

        Every robot of a fleet derives the same key from the same passphrase and salt; use a salt
        of the fleet's own, so that one precomputed table does not serve every oisac fleet.

        Raises:
            ConfigError: An empty passphrase or salt.
        """
        if not passphrase or not salt:
            raise ConfigError("a passphrase and a salt must not be empty")
        secret = hashlib.scrypt(
            passphrase.encode("utf-8"),
            salt=salt.encode("utf-8"),
            n=1 << 15,
            r=8,
            p=1,
            maxmem=64 << 20,
            dklen=32,
        )
        return cls(secret)

    def hex(self) -> str:
        """The key as hex text, as a key file holds it (keep it secret)."""
        return self.secret.hex()

    @classmethod
    def from_file(cls, path: str | Path) -> LinkKey:
        """Read a key file (hex or ``base64:...``; a regular file of at most 4 KiB).

        A FIFO, a device such as ``/dev/zero`` or a folder is refused at once, without blocking.

        Raises:
            ConfigError: Unreadable, not a regular file, too long, or not a valid key.
        """
        raw = read_bounded(path, _MAX_KEY_FILE, "key file", ConfigError)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(f"key file {path} is not text: not a key file") from None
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

    def for_link(self, hop: int) -> LinkKey:
        """The key of link ``hop`` of a column: the screen of robot ``hop - 1`` to robot ``hop``.

        One fleet key is provisioned on every robot; each link of the column authenticates with
        its own key derived from it (HMAC-SHA256 over the link's number; link 1, the leader's,
        uses the fleet key itself, so that a pair is unchanged). A follower then accepts only the
        screen of the robot right ahead: another robot's screen, seen past it in a curve, never
        authenticates as its predecessor's.

        Raises:
            InputError: ``hop`` is not a positive integer.
        """
        if isinstance(hop, bool) or not isinstance(hop, int) or hop < 1:
            raise InputError(f"a link number is a positive integer, got {hop!r}")
        if hop == 1:
            return self
        label = b"oisac-column-link" + hop.to_bytes(4, "big")
        return LinkKey(hmac.new(self.secret, label, hashlib.sha256).digest())

    def tag(self, payload: bytes, counter: int) -> bytes:
        """The truncated MAC over a payload and its full counter."""
        msg = _DOMAIN + payload + counter.to_bytes(8, "big")
        return hmac.new(self.secret, msg, hashlib.sha256).digest()[:TAG_BYTES]


def check_max_lead(max_lead: object) -> float:
    """``max_lead`` as seconds, if it is a number in [0, 4].

    Raises:
        InputError: Anything else (one 4.096 s counter wrap must stay unambiguous).
    """
    if not (isinstance(max_lead, int | float) and 0.0 <= max_lead <= 4.0):
        raise InputError(f"max_lead must be in [0, 4] s, got {max_lead!r}")
    return float(max_lead)


class FreshnessVerifier:
    """The receiver's side: verifies tags and keeps the last accepted counter.

    Args:
        key: The shared key.
        last: Last accepted counter. None (a fresh start) with no ``clock`` accepts a first
            packet only if its counter is below 4096, since the high bits cannot be known;
            keep the last accepted counter across restarts and pass it here, which also
            refuses replays of frames recorded before the restart.
        clock: For clock counters (see :class:`~oisac.link.transmitter.FrameRenderer`): the
            receiver's clock, seconds on the leader's time base (e.g. ``time.time``). The
            counter is then looked for in the last 8.192 s before ``clock() + max_lead``.
        max_lead: How far the leader's clock may be ahead of the receiver's, seconds.

    Raises:
        InputError: ``max_lead`` is negative, not finite, or over 4 s.
    """

    def __init__(
        self,
        key: LinkKey,
        last: int | None = None,
        clock: Callable[[], float] | None = None,
        max_lead: float = 0.5,
    ) -> None:
        self.key = key
        self.last = last
        self.clock = clock
        self.max_lead = check_max_lead(max_lead)
        self._pending: list[int] | None = None  # counters accepted in the open image

    def begin_image(self) -> None:
        """Start one camera image, verified against the state from before it.

        Until :meth:`end_image`, accepting a packet does not advance the last counter.

        Two screens of one image (the leader and a relay re-showing its frames, or two screens
        showing one counter) are then both accepted if both are fresh; a replay of a counter
        not newer than the last one accepted before the image is still refused.
        """
        self._pending = []

    @property
    def pending(self) -> tuple[int, ...]:
        """Counters accepted since :meth:`begin_image`, in order (empty outside an image)."""
        return tuple(self._pending or ())

    def end_image(self) -> int | None:
        """Close the image: the newest counter accepted in it becomes the last accepted one.

        Returns:
            That counter, or None if the image had no accepted packet.
        """
        pending, self._pending = self._pending, None
        if not pending:
            return None
        self.commit(max(pending))
        return max(pending)

    def commit(self, counter: int) -> None:
        """Make ``counter`` the last accepted one, if it is newer."""
        if self.last is None or counter > self.last:
            self.last = counter

    def candidates(self, seq: int) -> list[int]:
        """Full counters whose low 12 bits are ``seq``, most plausible first."""
        if self.clock is not None:
            top = int(round(self.clock() * 1000.0 + self.max_lead * 1000.0))
            newest = top - (top - seq) % _SEQ_MOD
            found = [newest - k * _SEQ_MOD for k in range(_CLOCK_CANDIDATES)]
            return [c for c in found if c >= 0 and (self.last is None or c > self.last)]
        if self.last is None:
            return [seq]
        base = self.last - (self.last % _SEQ_MOD) + seq
        if base <= self.last:
            base += _SEQ_MOD
        return [base + k * _SEQ_MOD for k in range(_MAX_WRAPS + 1)]

    def verify(self, payload: bytes, tag: bytes, seq: int) -> int:
        """The full counter of an authentic, fresh packet; it becomes the last accepted one.

        Inside an image (:meth:`begin_image`), it is only recorded in :attr:`pending` and
        becomes the last accepted one at :meth:`end_image` if it is the image's newest.

        Raises:
            DecodeError: No candidate counter gives this tag (forged or corrupted, or a replay
                whose counter is not newer).
        """
        for counter in self.candidates(seq):
            if hmac.compare_digest(self.key.tag(payload, counter), tag):
                if self._pending is None:
                    self.last = counter
                else:
                    self._pending.append(counter)
                return counter
        # only to name the failure: is it a recent counter of ours, replayed?
        older: list[int] = []
        if self.last is not None:
            newest_old = self.last - (self.last - seq) % _SEQ_MOD
            older = [c for c in (newest_old - k * _SEQ_MOD for k in range(_MAX_WRAPS + 1)) if c >= 0]
        if any(hmac.compare_digest(self.key.tag(payload, c), tag) for c in older):
            raise DecodeError("replayed packet: its counter is not newer than the last accepted")
        raise DecodeError("authentication failed")
