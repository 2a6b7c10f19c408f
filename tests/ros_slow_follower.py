"""A follower node whose receiver takes seconds per decode (launched by tests/test_ros_async.py).

Usage: ``python tests/ros_slow_follower.py DELAY sleep|busy [__name:=... _param:=...]``. Each
decode first waits DELAY seconds, sleeping (``sleep``) or spinning in Python while holding the
interpreter most of the time, as a slow pure-Python decode does (``busy``), and then runs the
real receiver. Everything else is the real follower node, given the slow receiver through its
``receiver_factory``.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import rospy

from oisac.link.receiver import Receiver, RxResult
from oisac.ros.follower_node import FollowerNode


class SlowReceiver(Receiver):
    """The real receiver, ``delay`` seconds late on every image."""

    def __init__(self, delay: float, busy: bool, **settings: Any) -> None:
        super().__init__(**settings)
        self.delay, self.busy = delay, busy

    def receive(self, image: object) -> RxResult:
        end = time.monotonic() + self.delay
        if self.busy:
            n = 0
            while time.monotonic() < end:
                n += sum(i * i for i in range(200))  # pure Python: the GIL is taken, not released
        else:
            time.sleep(self.delay)
        return super().receive(image)


def main() -> None:
    args = rospy.myargv(sys.argv)
    delay, how = float(args[1]), args[2]
    if how not in ("sleep", "busy"):
        sys.exit(f"unknown wait {how!r}")
    rospy.init_node("slow_follower")
    FollowerNode(receiver_factory=lambda **settings: SlowReceiver(delay, how == "busy", **settings))
    rospy.spin()


if __name__ == "__main__":
    main()
