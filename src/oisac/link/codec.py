"""Channel coding: packets to the bits a frame carries, and back.

Default mode: a 40-bit payload ``[version:2][auth:1][relay:1][seq:12][v:10][omega:10]
[a_v:2][a_omega:2]`` (the leader's acceleration states, two's complement -1/0/+1), or, with the
relay flag set, a follower's relay of the column's leader
``[version:2][auth:1][relay:1][seq:12][v:10][a_v:2][age:7][hops:3][kind:2]`` (age in
:data:`~oisac.link.packet.RELAY_AGE_STEP` units, rounded up; kind 0). The same layout with kind 1
is a plan packet, a speed change the robot's planner has scheduled: ``v`` the speed it changes
to, ``a_v`` the direction, the age field the lead until the change (same units, rounded down)
and no hops. Kinds 2 and 3 are reserved. Then a 24-bit
check (CRC-24, or with a key the truncated MAC), Reed-Solomon RS(12, 8) over bytes, 96 coded
bits. A corrupted frame is rejected unless it happens to pass both the Reed-Solomon decoder and
the check.

The screen layout is covered too, at no cost in bits: the check field is sent XORed with the
layout's :attr:`~oisac.link.layout.ScreenLayout.check_mask` (its id XOR the default layout's).
A receiver holding a layout with another id computes a check that differs from the one sent by
the XOR of the two masks, on every packet, so it refuses them all (``crc mismatch``, or
``authentication failed`` with a key) instead of reading a frame laid out otherwise. The
default layout's mask is zero: its packets are exactly those of a check without a layout.

Paper mode: 8-bit levels of v and omega; each high-nibble bit sent 5 times, each low-nibble
bit 3 times (32 coded bits per value), decoded by majority vote. Nothing is rejected, and
nothing checks the layout: a paper-mode receiver with another layout reads whatever its cells
give.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import reedsolo

from oisac.errors import DecodeError, InputError
from oisac.link.auth import FreshnessVerifier, LinkKey
from oisac.link.crc import crc24
from oisac.link.packet import (
    RELAY_AGE_STEP,
    RELAY_HOPS_MAX,
    SEQ_BITS,
    SEQ_MODULUS,
    Packet,
    Plan,
    Relay,
    VelocityLimits,
    dequantise,
    quantise,
)

__all__ = [
    "DEFAULT_CODED_BITS",
    "DEFAULT_VALUE_BITS",
    "PAPER_CODED_BITS",
    "PAPER_VALUE_BITS",
    "decode_default",
    "decode_default_word",
    "decode_paper",
    "encode_default",
    "encode_paper",
]

DEFAULT_VALUE_BITS = 10
PAPER_VALUE_BITS = 8
_VERSION = 1
_PAYLOAD_BYTES = 5
_CHECK_BYTES = 3
_PARITY_BYTES = 4
_INFO_BYTES = _PAYLOAD_BYTES + _CHECK_BYTES
DEFAULT_CODED_BYTES = _INFO_BYTES + _PARITY_BYTES
DEFAULT_CODED_BITS = DEFAULT_CODED_BYTES * 8
_AGE_BITS, _HOP_BITS = 7, 3
_REPEATS = (5, 5, 5, 5, 3, 3, 3, 3)  # per bit of an 8-bit level, high bit first
PAPER_CODED_BITS = 2 * sum(_REPEATS)

_RS = reedsolo.RSCodec(_PARITY_BYTES, nsize=DEFAULT_CODED_BYTES)
_NO_MASK = bytes(_CHECK_BYTES)


def _masked(check: bytes, mask: bytes | None) -> bytes:
    """The check field XORed with a layout's mask (``None``: the default layout's, zero)."""
    if mask is None or mask == _NO_MASK:
        return check
    if len(mask) != _CHECK_BYTES:
        raise InputError(f"a layout mask has {_CHECK_BYTES} bytes, got {len(mask)}")
    return bytes(a ^ b for a, b in zip(check, mask, strict=True))


def _accel_code(state: int) -> int:
    return state & 0b11  # two's complement in two bits: -1 -> 0b11


_KIND_RELAY = 0
_KIND_PLAN = 1


def _relay_payload(packet: Packet, limits: VelocityLimits, authenticated: bool) -> bytes:
    """A relay or plan packet's payload (the relay layout; the kind in its last two bits)."""
    relay, plan = packet.relay, packet.plan
    if relay is not None:
        steps = math.ceil(relay.age / RELAY_AGE_STEP - 1e-9)  # rounded up, never fresher
        v, accel, hops, kind = relay.v, relay.accel, min(relay.hops, RELAY_HOPS_MAX), _KIND_RELAY
    elif plan is not None:
        steps = math.floor(plan.lead / RELAY_AGE_STEP + 1e-9)  # rounded down, never later
        v, accel, hops, kind = plan.v, plan.accel, 0, _KIND_PLAN
    else:
        raise InputError("a relay payload needs a relay or a plan")
    word = _VERSION
    word = (word << 2) | (0b10 if authenticated else 0) | 0b01
    word = (word << SEQ_BITS) | int(packet.seq or 0)
    word = (word << DEFAULT_VALUE_BITS) | quantise(v, limits.v_max, DEFAULT_VALUE_BITS)
    word = (word << 2) | _accel_code(accel)
    word = (word << _AGE_BITS) | min(max(steps, 0), (1 << _AGE_BITS) - 1)
    word = (word << _HOP_BITS) | hops
    word = (word << 2) | kind
    return word.to_bytes(_PAYLOAD_BYTES, "big")


def _payload(packet: Packet, limits: VelocityLimits, authenticated: bool = False) -> bytes:
    if not packet.own_velocity:
        return _relay_payload(packet, limits, authenticated)
    qv = quantise(packet.v, limits.v_max, DEFAULT_VALUE_BITS)
    qw = quantise(packet.omega, limits.omega_max, DEFAULT_VALUE_BITS)
    seq = int(packet.seq or 0)
    word = _VERSION
    word = (word << 2) | (0b10 if authenticated else 0)  # auth flag, reserved
    word = (word << SEQ_BITS) | seq
    word = (word << DEFAULT_VALUE_BITS) | qv
    word = (word << DEFAULT_VALUE_BITS) | qw
    word = (word << 2) | _accel_code(packet.accel[0])
    word = (word << 2) | _accel_code(packet.accel[1])
    return word.to_bytes(_PAYLOAD_BYTES, "big")


def encode_default(
    packet: Packet,
    limits: VelocityLimits,
    key: LinkKey | None = None,
    counter: int | None = None,
    layout_mask: bytes | None = None,
) -> np.ndarray:
    """Encode a default-mode packet.

    Args:
        packet: Packet with ``seq`` in [0, 4095]; checked by the caller.
        limits: Velocity range of the quantiser.
        key: With a key, the check field is the truncated MAC over the payload and
            ``counter``, and ``seq`` is replaced by the counter's low 12 bits.
        counter: The leader's frame counter (required with ``key``).
        layout_mask: The screen layout's
            :attr:`~oisac.link.layout.ScreenLayout.check_mask` (3 bytes), XORed into the check
            field; None for the default layout (nothing changes).

    Returns:
        (96,) uint8 array of coded bits, byte-major, most significant bit first.
    """
    if key is None:
        payload = _payload(packet, limits)
        check = crc24(payload).to_bytes(_CHECK_BYTES, "big")
    else:
        if counter is None or counter < 0:
            raise InputError("an authenticated packet needs a non-negative counter")
        payload = _payload(replace(packet, seq=counter % SEQ_MODULUS), limits, authenticated=True)
        check = key.tag(payload, counter)
    info = payload + _masked(check, layout_mask)
    coded = bytes(_RS.encode(info))
    return np.unpackbits(np.frombuffer(coded, dtype=np.uint8))


def decode_default(
    bits: np.ndarray,
    byte_confidence: np.ndarray | None,
    limits: VelocityLimits,
    verifier: FreshnessVerifier | None = None,
    layout_mask: bytes | None = None,
) -> Packet:
    """Decode 96 coded bits; on failure retry with the least confident bytes erased.

    As :func:`decode_default_word`, without the corrected word.
    """
    return decode_default_word(bits, byte_confidence, limits, verifier, layout_mask)[0]


def decode_default_word(
    bits: np.ndarray,
    byte_confidence: np.ndarray | None,
    limits: VelocityLimits,
    verifier: FreshnessVerifier | None = None,
    layout_mask: bytes | None = None,
) -> tuple[Packet, np.ndarray]:
    """Decode 96 coded bits and give the codeword the decoder corrected them to.

    Args:
        bits: (96,) array of 0/1.
        byte_confidence: (12,) confidence per coded byte (higher is surer), or None.
        limits: Velocity range of the quantiser.
        verifier: With a key configured: only authenticated packets with a newer counter
            pass (the verifier then advances); without one, only CRC-checked packets.
        layout_mask: This receiver's layout's
            :attr:`~oisac.link.layout.ScreenLayout.check_mask`, or None for the default
            layout: a packet sent with another layout's mask fails the check.

    Returns:
        The decoded packet, and the (96,) uint8 bits of the codeword it was sent as (``bits``
        with the errors Reed-Solomon corrected: what the screen showed).

    Raises:
        DecodeError: Reed-Solomon failed, the check does not match, the packet is not
            authenticated (or is, without a key), is a replay, or the header is unknown.
    """
    coded = np.packbits(np.asarray(bits, dtype=np.uint8)).tobytes()
    attempts: list[list[int]] = [[]]
    if byte_confidence is not None:
        order = [int(i) for i in np.argsort(byte_confidence)]
        attempts += [sorted(order[:2]), sorted(order[:4])]
    reason = "reed-solomon decoding failed"
    for erasures in attempts:
        try:
            info_array, word, _ = _RS.decode(coded, erase_pos=erasures or None)
        except reedsolo.ReedSolomonError:
            continue
        info = bytes(info_array)
        shown = np.unpackbits(np.frombuffer(bytes(word), dtype=np.uint8))
        payload, check = info[:_PAYLOAD_BYTES], _masked(info[_PAYLOAD_BYTES:], layout_mask)
        authenticated = bool(payload[0] & 0b00100000)  # the auth flag after the 2 version bits
        if verifier is None:
            if authenticated:
                reason = "authenticated packet but no key is configured"
                continue
            if crc24(payload) != int.from_bytes(check, "big"):
                reason = "crc mismatch"
                continue
            return _parse(payload, limits), shown
        if not authenticated:
            reason = "unauthenticated packet (a key is configured)"
            continue
        try:
            packet = _parse(payload, limits)  # header checks before the MAC
            verifier.verify(payload, check, int(packet.seq or 0))
        except DecodeError as err:
            reason = str(err)
            continue
        return packet, shown
    raise DecodeError(reason)


def _state(code: int) -> int:
    if code == 0b10:
        raise DecodeError("invalid acceleration state")
    return -1 if code == 0b11 else code


def _parse_relay(word: int, limits: VelocityLimits) -> Packet:
    """A relay or plan payload's fields below the header (``word`` without version and flags)."""
    kind = word & 0b11
    if kind not in (_KIND_RELAY, _KIND_PLAN):
        raise DecodeError("reserved bits set")
    word >>= 2
    hops = word & ((1 << _HOP_BITS) - 1)
    word >>= _HOP_BITS
    age = (word & ((1 << _AGE_BITS) - 1)) * RELAY_AGE_STEP
    word >>= _AGE_BITS
    accel = _state(word & 0b11)
    word >>= 2
    qv = word & ((1 << DEFAULT_VALUE_BITS) - 1)
    seq = word >> DEFAULT_VALUE_BITS
    if kind == _KIND_PLAN:
        if hops != 0:
            raise DecodeError("plan with hops")
        if accel == 0:
            raise DecodeError("plan without a direction")
        return Packet.planned(Plan(dequantise(qv, limits.v_max, DEFAULT_VALUE_BITS), accel, age), seq)
    if hops == 0:
        raise DecodeError("relay with no hop")
    relay = Relay(dequantise(qv, limits.v_max, DEFAULT_VALUE_BITS), accel, age, hops)
    return Packet.relayed(relay, seq)


def _parse(payload: bytes, limits: VelocityLimits) -> Packet:
    word = int.from_bytes(payload, "big")
    flags = (word >> (_PAYLOAD_BYTES * 8 - 4)) & 0b11
    version = word >> (_PAYLOAD_BYTES * 8 - 2)
    if version != _VERSION:
        raise DecodeError(f"unknown packet version {version}")
    if flags & 0b01:
        return _parse_relay(word & ((1 << (_PAYLOAD_BYTES * 8 - 4)) - 1), limits)
    accel = []
    for shift in (2, 0):
        accel.append(_state((word >> shift) & 0b11))
    word >>= 4
    qw = word & ((1 << DEFAULT_VALUE_BITS) - 1)
    word >>= DEFAULT_VALUE_BITS
    qv = word & ((1 << DEFAULT_VALUE_BITS) - 1)
    word >>= DEFAULT_VALUE_BITS
    seq = word & ((1 << SEQ_BITS) - 1)
    return Packet(
        v=dequantise(qv, limits.v_max, DEFAULT_VALUE_BITS),
        omega=dequantise(qw, limits.omega_max, DEFAULT_VALUE_BITS),
        seq=seq,
        accel=(accel[0], accel[1]),
    )


def _level_bits(level: int) -> list[int]:
    return [(level >> (7 - i)) & 1 for i in range(8)]


def encode_paper(packet: Packet, limits: VelocityLimits) -> np.ndarray:
    """Encode a paper-mode packet: (64,) uint8 bits, v's 32 then omega's 32."""
    out: list[int] = []
    for value, vmax in ((packet.v, limits.v_max), (packet.omega, limits.omega_max)):
        for bit, times in zip(_level_bits(quantise(value, vmax, PAPER_VALUE_BITS)), _REPEATS, strict=True):
            out += [bit] * times
    return np.array(out, dtype=np.uint8)


def decode_paper(bits: np.ndarray, limits: VelocityLimits) -> Packet:
    """Majority-decode 64 paper-mode bits to a packet (``seq`` is None)."""
    flat = np.asarray(bits, dtype=np.int64).ravel()
    values = []
    pos = 0
    for vmax in (limits.v_max, limits.omega_max):
        level = 0
        for times in _REPEATS:
            ones = int(flat[pos : pos + times].sum())
            level = (level << 1) | int(2 * ones > times)
            pos += times
        values.append(dequantise(level, vmax, PAPER_VALUE_BITS))
    return Packet(v=values[0], omega=values[1], seq=None)
