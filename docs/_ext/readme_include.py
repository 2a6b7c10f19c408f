"""MkDocs hook: pages take their text from README.md, so that the two never disagree.

The README is the project's documentation of record, with every measured number, its machine
and its command. A page includes a part of it with a directive on a line of its own::

    <!-- readme: heading="The link design" shift=-1 -->
    <!-- readme: heading="Sensing checks communication" from="Attacks in closed loop" to="Faults" -->

``heading`` names a README heading (its text, without the ``#``); the part runs from that heading
to the next heading of the same or a higher level. ``from`` starts it at the first line that
begins with that text instead (the heading itself is then left out), ``to`` ends it before the
first later line that begins with that text, ``drop_heading`` leaves the heading line out, and
``shift`` moves every heading of the part by that many levels (``-1``: ``###`` becomes ``##``).

Links in the README to files of the repository (which the site does not hold) become text with
the path beside it; links to web pages stay.

A directive that matches nothing stops the build with an error naming it, so a renamed README
heading cannot leave a page silently empty.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

from mkdocs.exceptions import PluginError

DIRECTIVE = re.compile(r"^<!-- readme: (?P<args>.*?) -->[ \t]*$", re.MULTILINE)
LINK = re.compile(r"!?\[(?P<text>[^\]]*)\]\((?P<target>[^)\s]+)\)")
HEADING = re.compile(r"^(?P<hashes>#{1,6}) (?P<text>.+?)\s*$")


def _readme(config: Any) -> list[str]:
    path = Path(config["config_file_path"]).parent / "README.md"
    return path.read_text(encoding="utf-8").splitlines()


def _headings(lines: list[str]) -> list[tuple[int, int, str]]:
    """(line index, level, text) of every heading outside fenced code."""
    out = []
    fenced = False
    for i, line in enumerate(lines):
        if line.startswith("```"):
            fenced = not fenced
            continue
        match = None if fenced else HEADING.match(line)
        if match:
            out.append((i, len(match["hashes"]), match["text"]))
    return out


def _parse(args: str) -> dict[str, str]:
    options: dict[str, str] = {}
    for token in shlex.split(args):
        key, sep, value = token.partition("=")
        options[key] = value if sep else "yes"
    unknown = set(options) - {"heading", "from", "to", "shift", "drop_heading"}
    if "heading" not in options or unknown:
        known = "from=, to=, shift=, drop_heading"
        raise PluginError(f"readme directive {args!r}: needs heading=, knows {known}")
    return options


def extract(lines: list[str], args: str) -> str:
    """The README part a directive names, its headings shifted."""
    options = _parse(args)
    heads = _headings(lines)
    found = [(i, level) for i, level, text in heads if text == options["heading"]]
    if len(found) != 1:
        raise PluginError(f"readme directive {args!r}: README.md has {len(found)} headings of that name")
    start, level = found[0]
    end = next((i for i, lv, _ in heads if i > start and lv <= level), len(lines))
    if "from" in options:
        start = next((i for i in range(start + 1, end) if lines[i].startswith(options["from"])), -1)
        if start < 0:
            raise PluginError(f"readme directive {args!r}: no line of that section begins with from=")
    elif "drop_heading" in options:
        start += 1
    if "to" in options:
        end = next((i for i in range(start + 1, end) if lines[i].startswith(options["to"])), -1)
        if end < 0:
            raise PluginError(f"readme directive {args!r}: no line of that section begins with to=")
    part = lines[start:end]
    shift = int(options.get("shift", "0"))
    heading_lines = {i for i, _, _ in _headings(part)}
    for i in heading_lines:
        hashes, _, text = part[i].partition(" ")
        new = len(hashes) + shift
        if not 1 <= new <= 6:
            raise PluginError(f"readme directive {args!r}: shift={shift} moves a heading out of range")
        part[i] = "#" * new + " " + text
    return LINK.sub(_unlink, "\n".join(part).strip("\n"))


def _unlink(match: re.Match[str]) -> str:
    """A README link to a file of the repository, which the site does not hold, as text."""
    target = match["target"]
    if re.match(r"[a-z]+:", target) or target.startswith("#"):
        return match[0] if not match[0].startswith("!") else f"{match['text']} (<{target}>)"
    return f"{match['text']} (`{target}`)"


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any, **kwargs: Any) -> str:
    """Replace every readme directive of a page by the README part it names."""
    if "<!-- readme:" not in markdown:
        return markdown
    lines = _readme(config)
    return DIRECTIVE.sub(lambda m: extract(lines, m["args"]), markdown)
