"""The leader's display pipeline: how stale the packet on the screen is (paper Sec. II.B).

A node publishes the leader's velocity at ``f_pub``. The screen node's subscriber works as
rospy's does: one thread reads everything that has arrived on the connection, keeps the last
``queue_size`` messages (dropping older ones), and runs the callback on each in turn; the
callback renders and shows a frame, which takes ``t_tx`` (the paper's T_tx, receipt to
display). Messages published meanwhile wait in the socket for the next read. With
``f_pub > 1/t_tx`` every read finds a backlog, so a long queue means stale packets (paper
Table III).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from oisac.errors import InputError
from oisac.link.packet import Plan, Relay

__all__ = ["DisplayPipeline", "DisplaySettings", "Message"]


@dataclass(frozen=True)
class DisplaySettings:
    """Timing of the leader's display (SPEC defaults).

    Attributes:
        f_pub: Velocity publication rate, Hz.
        t_tx: Time the screen node's callback takes to render and show a frame, seconds.
        queue_size: Subscriber queue size N_q (>= 1).
    """

    f_pub: float = 20.0
    t_tx: float = 0.060
    queue_size: int = 1

    def __post_init__(self) -> None:
        for name in ("f_pub", "t_tx"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InputError(f"DisplaySettings.{name} must be a positive number, got {value!r}")
        if not isinstance(self.queue_size, int) or not 1 <= self.queue_size <= 10_000:
            raise InputError(
                f"DisplaySettings.queue_size must be an integer in [1, 10000], got {self.queue_size!r}"
            )


@dataclass(frozen=True)
class Message:
    """One published leader velocity.

    Attributes:
        seq: Publication counter.
        t_pub: Publication time, seconds.
        v: Leader linear velocity, m/s.
        omega: Leader angular velocity, rad/s.
        accel: Leader acceleration state ``(a_v, a_omega)`` in -1/0/+1.
        relay: A relay of the column's leader instead of the robot's own velocity, or None.
        plan: A planned speed change instead of the robot's own velocity, or None.
    """

    seq: int
    t_pub: float
    v: float
    omega: float
    accel: tuple[int, int] = (0, 0)
    relay: Relay | None = None
    plan: Plan | None = None


class DisplayPipeline:
    """Event model of publisher, subscriber thread, render callback and panel.

    Call :meth:`publish` with non-decreasing times; :meth:`shown` answers what the panel
    shows at any time up to the last one given.
    """

    def __init__(self, settings: DisplaySettings | None = None) -> None:
        self.settings = settings or DisplaySettings()
        self._socket: deque[Message] = deque()  # published, not yet read
        self._batch: deque[Message] = deque()  # read and kept, waiting for the callback
        self._busy: tuple[Message, float] | None = None  # in the callback, done time
        self._free_at = 0.0
        self._frames: deque[tuple[float, Message]] = deque()  # (time shown, message)
        self._current: Message | None = None
        self._count = 0
        self._now = 0.0
        self.delays: list[float] = []  # display delay of each message shown
        self.dropped = 0

    def advance(self, t: float) -> None:
        """Run the subscriber thread until time ``t`` (seconds)."""
        if t < self._now:
            raise InputError(f"time went backwards: {t} < {self._now}")
        self._now = t
        while True:
            if self._busy is not None:
                msg, done = self._busy
                if done > t:
                    return
                self._frames.append((done, msg))
                self.delays.append(done - msg.t_pub)
                self._busy = None
                self._free_at = done
            if not self._batch:
                if not self._socket:
                    return
                read_at = max(self._free_at, self._socket[0].t_pub)
                if read_at > t:
                    return
                arrived = []
                while self._socket and self._socket[0].t_pub <= read_at:
                    arrived.append(self._socket.popleft())
                keep = arrived[-self.settings.queue_size :]
                self.dropped += len(arrived) - len(keep)
                self._batch.extend(keep)
                self._free_at = read_at
            msg = self._batch.popleft()
            self._busy = (msg, self._free_at + self.settings.t_tx)

    def publish(
        self,
        t: float,
        v: float,
        omega: float,
        accel: tuple[int, int] = (0, 0),
        relay: Relay | None = None,
        plan: Plan | None = None,
    ) -> Message:
        """Publish the robot's velocity and acceleration state (or a relay or plan) at ``t``: the message."""
        self.advance(t)
        msg = Message(self._count, t, float(v), float(omega), accel, relay, plan)
        self._count += 1
        self._socket.append(msg)
        self.advance(t)
        return msg

    def shown(self, t: float) -> Message | None:
        """The message on the panel at time ``t`` (None before the first frame)."""
        self.advance(max(t, self._now))
        while self._frames and self._frames[0][0] <= t:
            self._current = self._frames.popleft()[1]
        return self._current
