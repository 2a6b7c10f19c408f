"""The Foxglove layout shipped with the package, for the run logs' MCAP files.

It shows the camera image with the detections, the formation error, the follower's commands,
the leader's true, received and estimated velocity, both poses (a 3D view of the world frame and
a plot), the packets and the diagnostics. In Foxglove: open the ``.mcap`` file, then Layouts ->
Import from file... and pick the file :func:`layout_file` names; or run
``python -m oisac.logs.layout [OUT.json]`` to print its path or copy it to ``OUT.json``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["LAYOUT_FILE", "layout", "layout_file", "main"]

LAYOUT_FILE = "foxglove_layout.json"


def layout_file() -> Path:
    """The path of the shipped layout file (inside the installed package)."""
    return Path(str(resources.files("oisac.logs") / LAYOUT_FILE))


def layout() -> dict[str, Any]:
    """The shipped layout, parsed."""
    doc: dict[str, Any] = json.loads(layout_file().read_text())
    return doc


def main(argv: Sequence[str] | None = None) -> int:
    """Print the layout file's path, or with one argument copy the layout there."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) > 1:
        print("usage: python -m oisac.logs.layout [OUT.json]", file=sys.stderr)
        return 2
    if not args:
        print(layout_file())
        return 0
    try:
        Path(args[0]).write_text(layout_file().read_text())
    except OSError as err:
        print(f"error: cannot write {args[0]}: {err.strerror or err}", file=sys.stderr)
        return 1
    print(args[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
