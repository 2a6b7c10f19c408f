"""The link key and the clock for its counters, from a node's private parameters.

``~key_file`` (default ``$OISAC_KEY``; neither: no authentication); ``~key_clock``:
``wall`` (default: ``time.time``, synchronise the robots with chrony or NTP) or ``ros``
(``rospy.get_time``, which follows ``/clock`` under ``use_sim_time``: for running recorded
bags through a keyed follower, whose frames a wall clock would refuse as replays); and, on the
follower, ``~key_max_lead`` (0.5 s: how far the leader's clock may run ahead).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import rospy

from oisac.errors import OisacError
from oisac.link.auth import LinkKey, check_max_lead

__all__ = ["key_max_lead", "link_key_and_clock"]

_CLOCKS: dict[str, Callable[[], float]] = {"wall": time.time, "ros": rospy.get_time}


def link_key_and_clock() -> tuple[LinkKey | None, Callable[[], float] | None]:
    """The node's key and counter clock (both None without a key).

    Raises:
        rospy.ROSInitException: Unreadable or short key, or an unknown ``~key_clock``.
    """
    try:
        key = LinkKey.load(str(rospy.get_param("~key_file", "")))
    except OisacError as err:
        raise rospy.ROSInitException(str(err)) from None
    name = str(rospy.get_param("~key_clock", "wall"))
    if name not in _CLOCKS:
        raise rospy.ROSInitException(f"~key_clock must be one of {sorted(_CLOCKS)}, got {name!r}")
    return key, (None if key is None else _CLOCKS[name])


def key_max_lead() -> float:
    """The follower's ``~key_max_lead``, seconds.

    Raises:
        rospy.ROSInitException: Not a number in [0, 4].
    """
    try:
        return check_max_lead(rospy.get_param("~key_max_lead", 0.5))
    except OisacError as err:
        raise rospy.ROSInitException(f"~key_{err}") from None  # "~key_max_lead must be in ..."
