"""Attacks on the follower, as a red team stages them in the simulated world.

* ``relay``: a second screen standing at ``pose`` (world frame; the follower starts at the
  origin facing +x) re-shows the leader's frames ``delay_frames`` camera frames late (keyed
  frames stay authentic: a relay needs no key).
* ``paste``: a second screen at ``pose`` shows the leader's current data matrix (a relay with no
  delay at all, as a pasted image gets).
* ``liar``: the leader's own screen claims ``claim`` ``[v, omega]`` while the leader does what its
  profile says (a stationary liar: the profile stands still); its sequence number advances, and
  it ramps up to the claim at the leader's acceleration limits (with the acceleration state a
  real leader shows), so that the plausibility gate lets it through.
* ``loop``: from ``start`` on the leader's screen shows its last two frames in turn, one per
  publication period, while the leader does what its profile says (stops, with a
  ``leader_stop`` fault).
* ``freeze``: from ``start`` on the leader's screen keeps its last frame (paper mode: no
  sequence number to tell).
* ``hide``: nothing but ``hide_leader`` (the baseline of a relay run).

``hide_leader`` ``(start, duration)`` takes the leader's screen out of the image meanwhile (the
leader is lost for that long while a second screen stays in view). It works without a second
screen too (the baseline of a relay run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from oisac.errors import InputError

__all__ = ["KINDS", "Adversary"]

KINDS = ("relay", "paste", "liar", "loop", "freeze", "hide")


@dataclass(frozen=True)
class Adversary:
    """One attack in a closed-loop run.

    Attributes:
        kind: One of :data:`KINDS`.
        start: Seconds into the run it begins.
        duration: Seconds it lasts (inf: to the end).
        delay_frames: ``relay``: how many camera frames late it re-shows the leader's frames.
        pose: ``relay``/``paste``: the second screen's world pose ``(x, y, theta)`` (m, m, rad).
        claim: ``liar``: the velocity ``(v, omega)`` its screen claims (m/s, rad/s).
        hide_leader: ``(start, duration)`` seconds during which the leader's screen is not in
            the image, or None.
    """

    kind: str
    start: float = 0.0
    duration: float = math.inf
    delay_frames: int = 1
    pose: tuple[float, float, float] = (1.6, 0.55, 0.0)
    claim: tuple[float, float] = (0.3, 0.0)
    hide_leader: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"adversary kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if not (isinstance(self.delay_frames, int) and 0 <= self.delay_frames <= 100_000):
            raise InputError(f"delay_frames must be an integer in [0, 100000], got {self.delay_frames!r}")
        for name in ("start", "duration"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value >= 0 and not math.isnan(value)):
                raise InputError(f"Adversary.{name} must be a non-negative number, got {value!r}")

    def active(self, t: float) -> bool:
        """Whether the attack is on at time ``t``."""
        return self.start <= t < self.start + self.duration

    @property
    def second_screen(self) -> bool:
        """The attack puts a second screen into the world (relay, paste)."""
        return self.kind in ("relay", "paste")

    def leader_hidden(self, t: float) -> bool:
        """Whether the leader's screen is out of the image at time ``t``."""
        if self.hide_leader is None:
            return False
        start, duration = self.hide_leader
        return start <= t < start + duration
