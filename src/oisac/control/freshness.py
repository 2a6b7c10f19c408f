"""Freshness that cannot be fooled: the control clock, frame stamps, and what makes a packet new.

* The control step's time must be finite and must not run backwards by more than
  ``FreshnessParams.clock_slack``; otherwise everything measured in the old time base is dropped
  and the follower brakes (:class:`StepClock`).
* A frame stamped after it arrived, by more than ``future_slack``, is refused (a clock error,
  or a crafted stamp that would outlive every real frame).
* A packet with a sequence number is fresh only when the number advances, by at most what the
  time since the last fresh one allows. A stream that went stale and does not go on from where
  it was (a restarted leader, a display looping old frames) needs two advances in a row to be
  fresh again; a display looping two frames never gets there.
* A packet without a sequence number (paper mode) is fresh only when its content changes, or
  while the leader's measured motion agrees with it (a frozen screen of a stopped leader that
  still shows a velocity is not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from oisac.errors import InputError
from oisac.link.packet import SEQ_MODULUS, Packet

__all__ = ["FreshnessParams", "PacketFreshness", "StepClock"]


@dataclass(frozen=True)
class FreshnessParams:
    """Settings of the freshness rules.

    Attributes:
        clock_slack: Seconds the control clock may step back (NTP slewing) before it counts
            as a jump.
        future_slack: Seconds a frame's exposure stamp may lie after its arrival (camera and
            computer clocks that disagree a little).
        counter_rate: The leader's publication rate, Hz (SPEC 20 Hz; the follower sets it from
            ``FollowerConfig.leader_rate``): how fast sequence numbers advance.
        advance_margin: Extra counts a sequence number may advance beyond
            ``1.5 * counter_rate * elapsed`` (display queue, capture phase).
        resync_advances: Consecutive advances needed to trust a sequence again after the link
            went stale without going on from its last number (a restarted leader gets through
            in two periods, a two-frame loop never).
    """

    clock_slack: float = 0.05
    future_slack: float = 0.05
    counter_rate: float = 20.0
    advance_margin: int = 3
    resync_advances: int = 2

    def __post_init__(self) -> None:
        for name in ("clock_slack", "future_slack", "counter_rate"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise InputError(f"FreshnessParams.{name} must be a non-negative number, got {value!r}")


class StepClock:
    """The control step's time: finite and not running backwards.

    Args:
        params: Slack settings.
    """

    def __init__(self, params: FreshnessParams) -> None:
        self.params = params
        self.last = -math.inf
        self.faults = 0  # steps with a NaN time or a backward jump

    def check(self, t: float) -> bool:
        """Whether ``t`` continues the clock; False (a fault) if it is not finite or went back."""
        if not isinstance(t, int | float) or not math.isfinite(t):
            self.faults += 1
            return False
        ok = t >= self.last - self.params.clock_slack
        if not ok:
            self.faults += 1
        self.last = float(t)
        return ok


class PacketFreshness:
    """Decides whether a decoded packet says something new.

    Args:
        params: Rate and margins.
    """

    def __init__(self, params: FreshnessParams) -> None:
        self.params = params
        self._seq: int | None = None  # last fresh sequence number
        self._t = -math.inf  # time of the last fresh packet
        self._seen: tuple[float, int] | None = None  # (time, seq) last seen while resynchronising
        self._content: tuple[float, float] | None = None
        self._advances = 0  # consecutive advances while resynchronising
        self.refused = 0  # packets judged not fresh

    def reset(self) -> None:
        """Forget the stream (a clock jump, or a distrusted source)."""
        self._seq, self._t, self._seen, self._content, self._advances = None, -math.inf, None, None, 0

    def fresh(self, t: float, packet: Packet, stale_after: float, consistent: bool | None) -> bool:
        """Whether ``packet``, taken at control time ``t``, is new.

        Args:
            t: Control time, seconds.
            packet: The decoded packet.
            stale_after: Seconds after which the stream counts as lost (the packet hold time).
            consistent: The leader's measured motion agrees with its claims (None: no verdict
                yet); used for packets without a sequence number.
        """
        ok = self._judge(t, packet, stale_after, consistent)
        if ok:
            self._t = t
        else:
            self.refused += 1
        return ok

    def _allowed(self, elapsed: float) -> float:
        return 1.5 * self.params.counter_rate * max(elapsed, 0.0) + self.params.advance_margin

    def _judge(self, t: float, packet: Packet, stale_after: float, consistent: bool | None) -> bool:
        if packet.seq is None:
            content = (packet.v, packet.omega)
            changed = content != self._content
            first = self._content is None
            self._content = content
            # the same content again is news only while the motion agrees with it
            return first or changed or consistent is True
        if self._seq is None:  # the first packet of a stream
            self._seq = packet.seq
            return True
        step = (packet.seq - self._seq) % SEQ_MODULUS
        if 1 <= step <= self._allowed(t - self._t) and self._seen is None:
            self._seq = packet.seq  # it advanced, by no more than the time since allows
            return True
        if t - self._t <= stale_after:
            return False
        # stale, and the numbers did not go on from where they were (a restarted leader, or a
        # display looping old frames): they must advance several times in a row
        if self._seen is not None:
            t_seen, seq_seen = self._seen
            step = (packet.seq - seq_seen) % SEQ_MODULUS
            if step:  # the same number again (a frame seen twice) neither advances nor breaks the run
                self._advances = self._advances + 1 if step <= self._allowed(t - t_seen) else 0
        self._seen = (t, packet.seq)
        if self._advances >= self.params.resync_advances:
            self._seq, self._seen, self._advances = packet.seq, None, 0
            return True
        return False
