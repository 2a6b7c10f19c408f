"""Forged frames against an authenticated receiver: how many pass (goal: none in 10^6).

The attacker has no key but knows the format: every forged frame is a valid Reed-Solomon
codeword with the auth flag set, a random payload, sequence number and tag, so it reaches the
MAC check (the strongest attack short of the key). Also prints the bound: per frame the
receiver tries up to 3 Reed-Solomon decodings (erasures) times 2 counter candidates, each a
2^-24 chance.

Run:  python benchmarks/bench_forgery.py [--frames 1000000]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import reedsolo

from bench_link import machine
from oisac.errors import DecodeError
from oisac.link.auth import FreshnessVerifier, LinkKey
from oisac.link.codec import decode_default
from oisac.link.packet import VelocityLimits


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    key = LinkKey(rng.integers(0, 256, 32, dtype=np.uint8).tobytes())
    verifier = FreshnessVerifier(key, last=123_456)
    rs = reedsolo.RSCodec(4, nsize=12)
    limits = VelocityLimits()
    accepted = 0
    t0 = time.perf_counter()
    raw = rng.integers(0, 256, (args.frames, 8), dtype=np.uint8)
    raw[:, 0] = 0b01100000 | (raw[:, 0] & 0b00001111)  # version 1, auth flag, a valid seq high nibble
    raw[:, 4] &= 0b11110101  # valid acceleration states
    conf = np.ones(12)
    for row in raw:
        bits = np.unpackbits(np.frombuffer(bytes(rs.encode(row.tobytes())), dtype=np.uint8))
        try:
            decode_default(bits, conf, limits, verifier)
            accepted += 1
        except DecodeError:
            pass
    wall = time.perf_counter() - t0
    p = 3 * 2 * 2.0**-24
    print(f"Machine: {machine()}")
    print(f"forged frames: {args.frames}; accepted: {accepted}; {wall:.0f} s")
    print(f"bound per frame: 3 RS tries x 2 counters x 2^-24 = {p:.2e}; at 30 fps one forgery per "
          f"{1 / (30 * p) / 3600:.0f} h on average")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
