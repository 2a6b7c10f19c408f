"""What one screen frame carries: the leader's velocity, a sequence number, and the modes.

``paper`` mode is the paper's design (8 bits per value, repetition coding, FFT modulation);
``default`` mode is oisac's own (10 bits per value, a 12-bit sequence number, CRC-24 and
Reed-Solomon coding, binary cells). Both share the screen layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from oisac.errors import InputError

__all__ = [
    "RELAY_AGE_MAX",
    "RELAY_AGE_STEP",
    "RELAY_HOPS_MAX",
    "Mode",
    "Packet",
    "Plan",
    "Relay",
    "VelocityLimits",
    "dequantise",
    "quantise",
]


class Mode(StrEnum):
    """Link mode: the paper's design or oisac's default design."""

    PAPER = "paper"
    DEFAULT = "default"

    @classmethod
    def parse(cls, value: str | Mode) -> Mode:
        """Return the mode named by ``value``.

        Raises:
            InputError: ``value`` names no mode.
        """
        try:
            return cls(value)
        except ValueError:
            names = ", ".join(m.value for m in cls)
            raise InputError(f"unknown mode {value!r}; choose one of: {names}") from None


@dataclass(frozen=True)
class VelocityLimits:
    """Velocity range the link encodes (SPEC defaults).

    Attributes:
        v_max: Largest linear speed, m/s; values span [-v_max, +v_max].
        omega_max: Largest angular speed, rad/s; values span [-omega_max, +omega_max].
    """

    v_max: float = 0.6
    omega_max: float = 0.2

    def __post_init__(self) -> None:
        for name in ("v_max", "omega_max"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InputError(f"VelocityLimits.{name} must be a positive number, got {value!r}")


RELAY_AGE_STEP = 0.02  # s, the unit of a relayed value's age on the wire
RELAY_AGE_MAX = 127 * RELAY_AGE_STEP  # s, the largest age the wire holds (2.54 s: "this old or older")
RELAY_HOPS_MAX = 7  # hops the wire counts (more are sent as 7)


@dataclass(frozen=True)
class Relay:
    """The column leader's speed as a follower relays it to the robot behind (default mode).

    A follower's screen shows, on some of its frames, what it has learnt of the column's leader
    instead of its own velocity. Only the leader's speed travels: its yaw rate matters to a
    follower only once it reaches the place where the leader turned, which the robot ahead shows.

    Attributes:
        v: The leader's linear velocity when it was seen, m/s.
        accel: The leader's acceleration state then, -1, 0 or +1 (linear only).
        age: Seconds from the leader showing ``v`` to this screen showing it, at least. Each hop
            adds its own delay and rounds up, so a relayed value is never fresher than what was
            seen; the wire holds up to :data:`RELAY_AGE_MAX`.
        hops: Screens the value has crossed: 1 when the first follower shows it (it saw the
            leader itself); at most :data:`RELAY_HOPS_MAX` on the wire.
    """

    v: float
    accel: int
    age: float
    hops: int = 1

    def check(self, limits: VelocityLimits) -> None:
        """Raise InputError unless the relay can be sent within ``limits``."""
        if not (isinstance(self.v, int | float) and math.isfinite(self.v)) or abs(self.v) > limits.v_max * (
            1 + 1e-9
        ):
            raise InputError(f"relay v={self.v!r} is outside [-{limits.v_max}, {limits.v_max}]")
        if self.accel not in (-1, 0, 1):
            raise InputError(f"relay accel must be -1, 0 or 1, got {self.accel!r}")
        if not (isinstance(self.age, int | float) and math.isfinite(self.age) and self.age >= 0):
            raise InputError(f"relay age must be a non-negative number of seconds, got {self.age!r}")
        if not isinstance(self.hops, int) or isinstance(self.hops, bool) or self.hops < 1:
            raise InputError(f"relay hops must be a positive integer, got {self.hops!r}")


@dataclass(frozen=True)
class Plan:
    """A speed change the robot's planner has scheduled, shown before it starts (default mode).

    A leader knows its own next steps: a planned stop, or a new cruise speed, a moment before it
    acts on them. Its screen shows them, on some of its frames, so that a follower can act at the
    moment the leader does instead of a link's delay later. What no estimator of the leader's
    motion can infer, the leader can tell.

    Attributes:
        v: The speed the robot will change to, m/s.
        accel: The direction of the change at the robot's acceleration limit, -1 (slowing) or +1.
        lead: Seconds from the message's publication to the start of the change, at most
            :data:`RELAY_AGE_MAX`; the wire rounds down, so a follower never learns of a change
            later than it is due.
    """

    v: float
    accel: int
    lead: float

    def check(self, limits: VelocityLimits) -> None:
        """Raise InputError unless the plan can be sent within ``limits``."""
        if not (isinstance(self.v, int | float) and math.isfinite(self.v)) or abs(self.v) > limits.v_max * (
            1 + 1e-9
        ):
            raise InputError(f"plan v={self.v!r} is outside [-{limits.v_max}, {limits.v_max}]")
        if self.accel not in (-1, 1):
            raise InputError(f"plan accel must be -1 or 1, got {self.accel!r}")
        lead = self.lead
        if not (isinstance(lead, int | float) and math.isfinite(lead) and 0 <= lead <= RELAY_AGE_MAX + 1e-9):
            raise InputError(f"plan lead must lie in [0, {RELAY_AGE_MAX:.2f}] s, got {lead!r}")


@dataclass(frozen=True)
class Packet:
    """One decoded (or to-be-sent) packet.

    Attributes:
        v: Leader linear velocity, m/s (leader frame, forward positive).
        omega: Leader angular velocity, rad/s (counter-clockwise positive).
        seq: Sequence number (default mode, 0..4095), or None in paper mode.
        accel: The leader's acceleration state ``(a_v, a_omega)``, each -1 (braking or turning
            down at its limit), 0 (steady) or +1 (default mode only; paper mode sends none),
            so that the follower can extrapolate the velocity over the link's known delay.
        relay: A relay packet (default mode only): what the robot showing it knows of the
            column's leader, and nothing of its own motion; ``v`` and ``omega`` are then NaN and
            ``accel`` is ``(0, 0)``. None for a packet of the robot's own velocity.
        plan: A plan packet (default mode only): a speed change the robot's planner has
            scheduled (:class:`Plan`); ``v`` and ``omega`` are then NaN. None otherwise.
    """

    v: float
    omega: float
    seq: int | None = None
    accel: tuple[int, int] = (0, 0)
    relay: Relay | None = None
    plan: Plan | None = None

    @classmethod
    def relayed(cls, relay: Relay, seq: int | None = None) -> Packet:
        """A relay packet carrying ``relay`` (no velocity of the robot's own)."""
        return cls(v=math.nan, omega=math.nan, seq=seq, relay=relay)

    @classmethod
    def planned(cls, plan: Plan, seq: int | None = None) -> Packet:
        """A plan packet carrying ``plan`` (no velocity of the robot's own)."""
        return cls(v=math.nan, omega=math.nan, seq=seq, plan=plan)

    @property
    def own_velocity(self) -> bool:
        """The packet carries the sending robot's own velocity (not a relay or a plan)."""
        return self.relay is None and self.plan is None

    def check(self, limits: VelocityLimits, mode: Mode) -> None:
        """Raise InputError unless the packet can be sent in ``mode`` within ``limits``."""
        if self.relay is not None or self.plan is not None:
            if mode is not Mode.DEFAULT:
                raise InputError("relay and plan packets need the default mode")
            if self.relay is not None and self.plan is not None:
                raise InputError("a packet is a relay or a plan, not both")
            if self.relay is not None:
                self.relay.check(limits)
            if self.plan is not None:
                self.plan.check(limits)
            self._check_seq()
            return
        for name, value, vmax in (
            ("v", self.v, limits.v_max),
            ("omega", self.omega, limits.omega_max),
        ):
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise InputError(f"packet {name} must be a finite number, got {value!r}")
            if abs(value) > vmax * (1 + 1e-9):
                raise InputError(f"packet {name}={value} is outside [-{vmax}, {vmax}]")
        if mode is Mode.DEFAULT:
            self._check_seq()
        if len(self.accel) != 2 or any(a not in (-1, 0, 1) for a in self.accel):
            raise InputError(f"accel must be two values from -1, 0, 1, got {self.accel!r}")

    def _check_seq(self) -> None:
        if not isinstance(self.seq, int) or isinstance(self.seq, bool):
            raise InputError(f"default mode needs an integer seq, got {self.seq!r}")
        if not 0 <= self.seq < SEQ_MODULUS:
            raise InputError(f"seq={self.seq} is outside [0, {SEQ_MODULUS - 1}]")

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-ready form ``{"v", "omega", "seq"}`` (a relay packet: ``v`` and ``omega`` None)."""
        if not self.own_velocity:
            return {"v": None, "omega": None, "seq": self.seq}
        return {"v": self.v, "omega": self.omega, "seq": self.seq}

    def as_json(self) -> dict[str, object]:
        """Like :meth:`as_dict`, with ``accel`` and, for a relay or plan packet, ``relay`` or ``plan``."""
        out: dict[str, object] = {**self.as_dict(), "accel": list(self.accel)}
        if self.relay is not None:
            r = self.relay
            out["relay"] = {"v": r.v, "accel": r.accel, "age": r.age, "hops": r.hops}
        if self.plan is not None:
            out["plan"] = {"v": self.plan.v, "accel": self.plan.accel, "lead": self.plan.lead}
        return out


SEQ_BITS = 12
SEQ_MODULUS = 1 << SEQ_BITS


def quantise(value: float, vmax: float, bits: int) -> int:
    """Map ``value`` in [-vmax, vmax] to an integer level in [0, 2**bits - 1].

    The levels are uniform and include both ends, so the error of :func:`dequantise` is at
    most ``vmax / (2**bits - 1)``.
    """
    levels = (1 << bits) - 1
    q = round((value + vmax) / (2 * vmax) * levels)
    return min(max(q, 0), levels)


def dequantise(level: int, vmax: float, bits: int) -> float:
    """Inverse of :func:`quantise`: the value of a level, in the units of ``vmax``."""
    levels = (1 << bits) - 1
    return level / levels * 2 * vmax - vmax
