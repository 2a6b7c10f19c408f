"""Reading user files with limits: bounded reads, image sizes from headers, one-line messages.

Every file a user names (a key, a camera_info file, a scenario, an image) is read through
:func:`read_bounded`: at most ``limit + 1`` bytes, from a regular file only, so ``/dev/zero``,
a FIFO or a huge file fail at once instead of reading forever. An image's width and height
are read from its header (:func:`image_size`) and checked against :data:`MAX_IMAGE_PIXELS`
(:func:`check_image`) before anything decodes it, so a small file that claims a huge image
never allocates it. :func:`one_line` bounds an error message to one line of bounded length.
"""

from __future__ import annotations

import os
import stat
import struct
import tempfile
from pathlib import Path

from oisac.errors import InputError, OisacError

__all__ = [
    "IMAGE_FORMATS",
    "MAX_CONFIG_BYTES",
    "MAX_IMAGE_BYTES",
    "MAX_IMAGE_PIXELS",
    "MAX_IMAGE_SIDE",
    "MAX_MESSAGE_CHARS",
    "check_image",
    "image_size",
    "one_line",
    "read_bounded",
    "read_head",
    "read_image_bytes",
    "write_text_atomic",
]

#: Largest configuration file read (camera_info, scenario): 64 KiB (the shipped ones are < 1 KiB).
MAX_CONFIG_BYTES = 64 << 10
#: Largest image file read: 64 MiB (a 4096 x 4096 uncompressed 24-bit BMP is 48 MiB).
MAX_IMAGE_BYTES = 64 << 20
#: Largest image decoded, pixels (4096 x 4096: 48 MiB as 8-bit BGR).
MAX_IMAGE_PIXELS = 4096 * 4096
#: Largest image side the header may declare, px (a long, thin image is fine up to this).
MAX_IMAGE_SIDE = 16384
#: Longest error message printed, characters.
MAX_MESSAGE_CHARS = 300
#: Image formats whose headers :func:`image_size` reads (others are refused unread).
IMAGE_FORMATS = ("PNG", "JPEG", "BMP", "TIFF", "WebP", "PNM (PBM, PGM, PPM, PFM)")

_CHUNK = 1 << 16


def one_line(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``text`` on one line (control characters and line breaks become spaces), at most ``limit`` chars."""
    head = text[: limit * 4]  # a huge message is never scanned whole
    flat = " ".join("".join(c if c.isprintable() else " " for c in head).split())
    if len(flat) > limit or len(head) < len(text):
        return flat[: max(limit - 3, 0)] + "..."
    return flat


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a pipe (FIFO)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def read_bounded(
    path: str | os.PathLike[str],
    limit: int,
    what: str = "file",
    error: type[OisacError] = InputError,
) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (at most ``limit + 1`` are read).

    The file is opened without blocking (a FIFO with no writer does not hang the open) and
    refused unless it is a regular file.

    Args:
        path: The file.
        limit: Largest size accepted, bytes.
        what: What the file is, for messages (``"camera file"``, ``"scenario"``).
        error: The error class raised.

    Returns:
        The file's content.

    Raises:
        OisacError: (``error``) The file cannot be opened or read, is not a regular file, or
            is over ``limit`` bytes; the message names the file and the problem, on one line.
    """
    name = os.fspath(path)
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        raise error(f"cannot read {what} {name}: {err.strerror or err.__class__.__name__}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise error(f"cannot read {what} {name}: {_kind(info.st_mode)}, not a regular file")
        if info.st_size > limit:
            raise error(f"{what} {name} is {info.st_size} bytes, over the limit of {limit} bytes")
        parts: list[bytes] = []
        got = 0
        while got <= limit:  # the file may grow while it is read
            part = os.read(fd, min(_CHUNK, limit + 1 - got))
            if not part:
                break
            parts.append(part)
            got += len(part)
    except OSError as err:
        raise error(f"cannot read {what} {name}: {err.strerror or err.__class__.__name__}") from None
    finally:
        os.close(fd)
    if got > limit:
        raise error(f"{what} {name} is over the limit of {limit} bytes")
    return b"".join(parts)


def read_head(path: str | os.PathLike[str], size: int = 1 << 18) -> bytes:
    """The first ``size`` bytes of a regular file (fewer if it is shorter), or b"" if it cannot be read.

    It does not block on a FIFO, and reads nothing from anything that is not a regular file.
    """
    try:
        fd = os.open(os.fspath(path), os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return b""
    try:
        return os.read(fd, size) if stat.S_ISREG(os.fstat(fd).st_mode) else b""
    except OSError:
        return b""
    finally:
        os.close(fd)


def _png(data: bytes) -> tuple[int, int] | None:
    if len(data) < 24 or data[12:16] != b"IHDR":
        return None
    w, h = struct.unpack(">II", data[16:24])
    return int(w), int(h)


_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg(data: bytes) -> tuple[int, int] | None:
    pos, n = 2, len(data)
    while pos + 4 <= n:
        if data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            pos += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, or scan data before any frame header
            return None
        length = int.from_bytes(data[pos + 2 : pos + 4], "big")
        if length < 2:
            return None
        if marker in _SOF:
            if pos + 9 > n:
                return None
            h, w = struct.unpack(">HH", data[pos + 5 : pos + 9])
            return int(w), int(h)
        pos += 2 + length
    return None


def _bmp(data: bytes) -> tuple[int, int] | None:
    if len(data) < 26:
        return None
    size = int.from_bytes(data[14:18], "little")
    if size == 12:  # OS/2 BITMAPCOREHEADER
        w, h = struct.unpack("<HH", data[18:22])
        return int(w), int(h)
    w, h = struct.unpack("<ii", data[18:26])
    return abs(int(w)), abs(int(h))  # a negative height is a top-down image


def _tiff(data: bytes) -> tuple[int, int] | None:
    order = "<" if data[:2] == b"II" else ">"
    if len(data) < 8 or struct.unpack(order + "H", data[2:4])[0] != 42:
        return None  # BigTIFF (43) and anything else: not read
    ifd = struct.unpack(order + "I", data[4:8])[0]
    if ifd + 2 > len(data):
        return None
    count = struct.unpack(order + "H", data[ifd : ifd + 2])[0]
    found: dict[int, int] = {}
    for k in range(count):
        at = ifd + 2 + 12 * k
        if at + 12 > len(data):
            return None
        tag, kind = struct.unpack(order + "HH", data[at : at + 4])
        if tag in (256, 257):
            if kind == 3:  # SHORT
                found[tag] = struct.unpack(order + "H", data[at + 8 : at + 10])[0]
            elif kind == 4:  # LONG
                found[tag] = struct.unpack(order + "I", data[at + 8 : at + 12])[0]
            else:
                return None
    if 256 not in found or 257 not in found:
        return None
    return int(found[256]), int(found[257])


def _webp(data: bytes) -> tuple[int, int] | None:
    if len(data) < 30:
        return None
    chunk = data[12:16]
    if chunk == b"VP8 ":
        if data[23:26] != b"\x9d\x01\x2a":
            return None
        w, h = struct.unpack("<HH", data[26:30])
        return int(w) & 0x3FFF, int(h) & 0x3FFF
    if chunk == b"VP8L":
        if data[20] != 0x2F:
            return None
        bits = int.from_bytes(data[21:25], "little")
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if chunk == b"VP8X":
        w = int.from_bytes(data[24:27], "little") + 1
        h = int.from_bytes(data[27:30], "little") + 1
        return w, h
    return None


def _pnm(data: bytes) -> tuple[int, int] | None:
    """Width and height of a PBM/PGM/PPM (P1..P6) or PFM (Pf, PF) file: ASCII tokens after the magic."""
    tokens: list[int] = []
    pos, n = 2, min(len(data), 4096)
    while len(tokens) < 2 and pos < n:
        c = data[pos : pos + 1]
        if c == b"#":  # a comment runs to the end of the line
            end = data.find(b"\n", pos, n)
            pos = n if end < 0 else end + 1
        elif c.isspace():
            pos += 1
        elif c.isdigit():
            start = pos
            while pos < n and data[pos : pos + 1].isdigit() and pos - start < 12:
                pos += 1
            tokens.append(int(data[start:pos]))
        else:
            return None
    return (tokens[0], tokens[1]) if len(tokens) == 2 else None


def image_size(data: bytes) -> tuple[str, tuple[int, int] | None] | None:
    """The format and ``(width, height)`` an image file's header declares, without decoding it.

    Args:
        data: The file's bytes (or at least its first few KiB).

    Returns:
        None if the format is not one of :data:`IMAGE_FORMATS`; else the format's name and
        the size, or None for the size if the header is truncated or malformed.
    """
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "PNG", _png(data)
    if data.startswith(b"\xff\xd8"):
        return "JPEG", _jpeg(data)
    if data.startswith(b"BM"):
        return "BMP", _bmp(data)
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return "TIFF", _tiff(data)
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "WebP", _webp(data)
    if len(data) >= 3 and data[:1] == b"P" and data[1:2] in b"123456fF" and data[2:3].isspace():
        return "PNM", _pnm(data)
    return None


def check_image(
    data: bytes,
    name: str,
    max_pixels: int = MAX_IMAGE_PIXELS,
    max_side: int = MAX_IMAGE_SIDE,
) -> tuple[int, int]:
    """The ``(width, height)`` of an image file's bytes, if its header declares a size within limits.

    Args:
        data: The file's bytes.
        name: The file's name, for messages.
        max_pixels: Largest width x height accepted.
        max_side: Largest width or height accepted, px.

    Returns:
        The declared width and height.

    Raises:
        InputError: Not a supported format, a header without a size, or over a limit.
    """
    found = image_size(data)
    if found is None:
        raise InputError(f"{name}: not a supported image format (one of {', '.join(IMAGE_FORMATS)})")
    fmt, size = found
    if size is None:
        raise InputError(f"{name}: a {fmt} file whose header gives no image size")
    w, h = size
    if w <= 0 or h <= 0:
        raise InputError(f"{name}: the {fmt} header gives an empty image ({w}x{h})")
    if w * h > max_pixels or max(w, h) > max_side:
        raise InputError(
            f"{name}: a {fmt} image of {w}x{h} pixels is too large (the limit is {max_pixels} "
            f"pixels, e.g. 4096x4096, and {max_side} px a side)"
        )
    return w, h


def read_image_bytes(path: str | os.PathLike[str], limit: int = MAX_IMAGE_BYTES) -> bytes:
    """An image file's bytes, read with :func:`read_bounded` and checked with :func:`check_image`.

    Raises:
        InputError: Unreadable, over ``limit`` bytes, not a supported format, or too many pixels.
    """
    data = read_bounded(path, limit, "image")
    check_image(data, str(Path(path)))
    return data


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all (a temporary file renamed over it).

    The file gets the mode an ordinary ``open`` would give it (0666 less the umask, e.g.
    0644), not the 0600 of the temporary file.
    """
    target = Path(path)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
