"""Forged frames against an authenticated receiver (issue: a link that cannot be spoofed)."""

from __future__ import annotations

import numpy as np
import reedsolo

from oisac.errors import DecodeError
from oisac.link.auth import TAG_BYTES, FreshnessVerifier, LinkKey
from oisac.link.codec import decode_default
from oisac.link.packet import VelocityLimits
from oisac.link.receiver import MAX_KEYED_SCREENS

__all__ = ["FORGERY_BOUND", "FORGERY_BOUND_PER_IMAGE", "forgery_campaign"]

# per forged screen: up to 3 Reed-Solomon decodings (erasure retries) x 2 counter candidates
FORGERY_BOUND = 3 * 2 * 2.0 ** (-8 * TAG_BYTES)
# per camera image, with several forged screens in view: the receiver tries at most this many
FORGERY_BOUND_PER_IMAGE = MAX_KEYED_SCREENS * FORGERY_BOUND


def forgery_campaign(frames: int, seed: int = 5) -> dict[str, float]:
    """Try ``frames`` forged frames; each is a valid Reed-Solomon codeword with the auth flag.

    The attacker has no key but knows the format, so every frame reaches the MAC check.

    Returns:
        ``frames``, ``accepted``, the bound per forged frame (one forged screen in view) and
        per camera image (several), and the expected hours to a forgery at 30 fps for each.
    """
    rng = np.random.default_rng(seed)
    key = LinkKey(rng.integers(0, 256, 32, dtype=np.uint8).tobytes())
    verifier = FreshnessVerifier(key, last=123_456)
    rs = reedsolo.RSCodec(4, nsize=12)
    limits = VelocityLimits()
    raw = rng.integers(0, 256, (frames, 8), dtype=np.uint8)
    raw[:, 0] = 0b01100000 | (raw[:, 0] & 0b00001111)  # version 1, auth flag
    raw[:, 4] &= 0b11110101  # valid acceleration states
    conf = np.ones(12)
    accepted = 0
    for row in raw:
        bits = np.unpackbits(np.frombuffer(bytes(rs.encode(row.tobytes())), dtype=np.uint8))
        try:
            decode_default(bits, conf, limits, verifier)
            accepted += 1
        except DecodeError:
            pass
    return {
        "frames": float(frames),
        "accepted": float(accepted),
        "bound_per_frame": FORGERY_BOUND,
        "hours_to_forgery_at_30fps": 1 / (30 * FORGERY_BOUND) / 3600,
        "bound_per_image": FORGERY_BOUND_PER_IMAGE,
        "hours_to_forgery_at_30fps_many_screens": 1 / (30 * FORGERY_BOUND_PER_IMAGE) / 3600,
    }
