"""CRC-24/OpenPGP (RFC 4880 section 6.1), the default mode's frame check."""

from __future__ import annotations

__all__ = ["crc24"]

_POLY = 0x864CFB
_INIT = 0xB704CE


def _table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 16
        for _ in range(8):
            crc = (crc << 1) ^ _POLY if crc & 0x800000 else crc << 1
        table.append(crc & 0xFFFFFF)
    return tuple(table)


_TABLE = _table()


def crc24(data: bytes) -> int:
    """Return the 24-bit CRC of ``data`` (check value of b"123456789" is 0x21CF02)."""
    crc = _INIT
    for byte in data:
        crc = ((crc << 8) & 0xFFFFFF) ^ _TABLE[((crc >> 16) ^ byte) & 0xFF]
    return crc
