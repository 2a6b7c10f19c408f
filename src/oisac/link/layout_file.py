"""Screen layouts in TOML files: both robots read the same file.

A layout file holds every field of :class:`~oisac.link.layout.ScreenLayout`, one ``key =
value`` line each, and an optional ``format = 1``; ``oisac layout --mode default|paper -o FILE``
writes a mode's built-in layout as a starting file. Nothing may be missing (a file means the
same layout whatever this version's defaults are), and nothing else may be there: an unknown
key, a value of the wrong kind (a string, a bool, a float for a count), a value out of its
range (:data:`~oisac.link.layout.FIELD_RANGES`) or a geometry that does not hold together
(markers that do not fit on the panel, a cell grid that is not the codeword's 96 cells) is a
one-line :class:`~oisac.errors.ConfigError` naming the file and the key. A file is read
through :func:`oisac.files.read_bounded` (a regular file of at most 64 KiB).

Example (the default layout)::

    format = 1
    width_px = 1920
    height_px = 1080
    width_m = 0.3442
    ...
    copies = 2
"""

from __future__ import annotations

import tomllib
from dataclasses import fields
from pathlib import Path

from oisac.errors import ConfigError, InputError
from oisac.files import MAX_CONFIG_BYTES, read_bounded, write_text_atomic
from oisac.link.layout import FIELD_RANGES, LayoutError, ScreenLayout, check_field

__all__ = ["FORMAT", "format_layout", "load_layout", "parse_layout", "save_layout"]

#: The layout file format's version (the ``format`` key).
FORMAT = 1

_COMMENTS = {
    "width_px": "panel: resolution (px) and active area (m)",
    "l1_m": "markers: centres A to B and A to C (m), size (modules; width and height, px)",
    "stripes_long": "stripes: long edges (0 or odd), short edges (odd), band (px); quiet zone (modules)",
    "cells_x": "data matrix: cells per row, rows per copy (96 cells), copies stacked top to bottom",
}


def _value(value: int | float) -> str:
    """A field's value as TOML: an integer, or a float that reads back to the same float."""
    return repr(value) if isinstance(value, float) else str(value)  # a finite float's repr has "." or "e"


def format_layout(layout: ScreenLayout, title: str = "") -> str:
    """The TOML text of a layout file for ``layout``.

    Args:
        layout: The layout.
        title: A first comment line (e.g. where the layout came from), or empty.

    Returns:
        The file's text: ``format``, then every field in the dataclass's order; it reads back
        (:func:`parse_layout`) to an equal layout.
    """
    lines = [f"# {line}" for line in (title,) if line]
    lines += [
        f"# oisac screen layout, id {layout.layout_id}; every key is required (see `oisac layout --help`)",
        f"format = {FORMAT}",
    ]
    for f in fields(layout):
        if f.name in _COMMENTS:
            lines += ["", f"# {_COMMENTS[f.name]}"]
        lines.append(f"{f.name} = {_value(getattr(layout, f.name))}")
    return "\n".join(lines) + "\n"


def parse_layout(text: str, source: str = "layout file") -> ScreenLayout:
    """The layout a layout file's text describes.

    Args:
        text: The TOML text.
        source: The file's name, for messages.

    Returns:
        The layout.

    Raises:
        ConfigError: Not TOML, an unknown or missing key, a value of the wrong kind or out of
            range, or an inconsistent geometry; one line naming ``source`` and the key.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML: {err}") from None
    version = data.pop("format", FORMAT)
    if type(version) is not int or version != FORMAT:
        raise ConfigError(f"{source}: format must be {FORMAT}, got {version!r}")
    unknown = [k for k in data if k not in FIELD_RANGES]
    if unknown:
        kind = "table" if isinstance(data[unknown[0]], dict) else "key"
        raise ConfigError(
            f"{source}: unknown {kind} {unknown[0]!r} (`oisac layout` writes a file with every key)"
        )
    missing = [k for k in FIELD_RANGES if k not in data]
    if missing:
        raise ConfigError(
            f"{source}: missing key {missing[0]!r} (every key is required; `oisac layout` writes them all)"
        )
    values: dict[str, int | float] = {}
    for name, value in data.items():
        try:
            values[name] = check_field(name, value)
        except InputError as err:
            raise ConfigError(f"{source}: {err}") from None
    try:
        return ScreenLayout(**values)  # type: ignore[arg-type]
    except LayoutError as err:
        raise ConfigError(f"{source}: {err.detail}") from None


def load_layout(path: str | Path) -> ScreenLayout:
    """Read a layout file (a regular file of at most 64 KiB, UTF-8 TOML).

    Raises:
        ConfigError: Unreadable, not a regular file, too large, not UTF-8, or not a valid
            layout (see :func:`parse_layout`).
    """
    raw = read_bounded(path, MAX_CONFIG_BYTES, "layout file", ConfigError)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"layout file {path}: not UTF-8 text") from None
    return parse_layout(text, f"layout file {path}")


def save_layout(layout: ScreenLayout, path: str | Path, title: str = "") -> None:
    """Write ``layout`` to a layout file, whole or not at all (see :func:`format_layout`)."""
    write_text_atomic(path, format_layout(layout, title))
