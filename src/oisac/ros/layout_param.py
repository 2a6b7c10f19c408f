"""The screen layout from a node's ``~layout`` parameter: the path of a layout file.

``~layout`` (default empty: the link mode's built-in layout) names a TOML layout file
(:mod:`oisac.link.layout_file`; ``oisac layout -o FILE`` writes one). It is read and checked
when the node starts, and its id logged; both robots' nodes must be given the same file (in default mode a
follower with another layout refuses every packet; paper mode has no check).
"""

from __future__ import annotations

import rospy

from oisac.errors import OisacError
from oisac.link.layout import ScreenLayout
from oisac.link.layout_file import load_layout
from oisac.link.packet import Mode

__all__ = ["layout_param"]


def layout_param(mode: Mode) -> ScreenLayout:
    """The node's layout: the file ``~layout`` names, else ``mode``'s built-in layout.

    Raises:
        rospy.ROSInitException: ``~layout`` is not a string, or not a readable, valid layout
            file (one line naming the file and the key).
    """
    path = rospy.get_param("~layout", "")
    if not isinstance(path, str):
        raise rospy.ROSInitException(f"~layout must be the path of a layout file, got {path!r}")
    if not path:
        layout = ScreenLayout.for_mode(mode)
        rospy.loginfo(f"screen layout: the {mode.value} mode's built-in one, id {layout.layout_id}")
        return layout
    try:
        layout = load_layout(path)
    except OisacError as err:
        raise rospy.ROSInitException(f"~layout: {err}") from None
    rospy.loginfo(f"screen layout {path}: id {layout.layout_id}")
    return layout
