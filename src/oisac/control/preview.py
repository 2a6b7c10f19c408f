"""The leader's planned speed changes, shown ahead of time, and how a follower uses them.

A follower learns of the leader's braking from its screen a link's delay late (display, camera,
control step and base: about 0.36 s on the Turtlebot2 model), and no estimator of the leader's
motion can learn of it sooner. The leader's planner knows its next steps before it acts on them:
a planned stop, a new cruise speed. Its screen shows them as :class:`~oisac.link.packet.Plan`
packets (the speed it changes to, the direction, and the lead until the change) on some of its
frames from :data:`PLAN_HORIZON` seconds before the change, and the follower starts its own
change at the moment the leader does.

A follower uses a plan one way only, as it uses a relay (:mod:`oisac.control.column`): a
planned slow-down caps the velocity feed-forward it takes from the leader, from the planned
moment on, at the leader's acceleration limit. A plan can slow a follower, never speed it up, so
a lying plan cannot push a follower into the leader; a planned speed-up is ignored.

In a column (the relaying design) a follower's screen passes a planned slow-down on to the robot
behind, with the lead left on its own clock: the whole column starts braking with the leader
instead of one link's delay per robot later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from oisac.control.schedule import ShowSchedule
from oisac.errors import InputError
from oisac.link.packet import RELAY_AGE_MAX, Plan

__all__ = ["PLAN_EVERY", "PLAN_HORIZON", "PlanLink", "PlanSchedule", "next_plan"]

#: Seconds ahead the leader shows a planned change: the horizon of a local planner, whose
#: trajectory for that long is known (the Nav2 DWB controller's ``sim_time`` default, 1.7 s). A pair
#: needs only its link's delay (about 0.36 s); a column passes the plan on at about 0.3 s a robot.
PLAN_HORIZON = 1.7
PLAN_EVERY = 4  # every this many screen updates shows the plan (5 a second at 20 Hz), as relays
PLAN_REPEATS = 2  # screen updates in a row that carry one plan (a queue of one keeps the newest)


def next_plan(
    now: float, v_now: float, changes: list[tuple[float, float]], horizon: float = PLAN_HORIZON
) -> Plan | None:
    """The first planned speed change within ``horizon`` s of ``now``, as the screen shows it.

    Args:
        now: Publication time, s.
        v_now: The speed the robot is commanded to hold until the change, m/s.
        changes: The planner's schedule ``(start time s, speed m/s)``, in time order.
        horizon: How far ahead the screen shows a change, s (at most the wire's 2.54 s).

    Returns:
        The change, its lead counted from ``now``; None if none differs from ``v_now`` in time.
    """
    if not (math.isfinite(horizon) and 0 < horizon <= RELAY_AGE_MAX):
        raise InputError(f"plan horizon must lie in (0, {RELAY_AGE_MAX:.2f}] s, got {horizon!r}")
    for start, v in changes:
        if start < now - 1e-9:
            continue
        if start - now > horizon + 1e-9:
            return None
        if abs(v - v_now) > 1e-6:
            return Plan(v, 1 if v > v_now else -1, max(start - now, 0.0))
    return None


class PlanSchedule(ShowSchedule):
    """When the leader's screen shows its plan instead of its own velocity.

    A plan every ``every`` screen updates, and at once when a new plan appears (another speed or
    direction, or any plan after none); each on :data:`PLAN_REPEATS` updates in a row (the
    screen's queue keeps only the newest message). The simulator's world and the ROS screen node
    both schedule with it.

    Args:
        every: Screen updates per plan, at least 2.
    """

    def __init__(self, every: int = PLAN_EVERY) -> None:
        super().__init__(every, PLAN_REPEATS, forget=True)

    def show(self, plan: Plan | None) -> bool:  # type: ignore[override]
        """One screen update, with the plan in force now (or None): whether it shows ``plan``."""
        return super().show(None if plan is None else (plan.v, plan.accel))


@dataclass(frozen=True)
class _Heard:
    start: float  # when the change starts, on the follower's clock, s
    plan: Plan
    v_from: float  # the leader's speed before the change, m/s


class PlanLink:
    """The leader's planned slow-down as one follower knows it.

    Args:
        link_latency: Nominal seconds from the leader publishing a message to the camera's
            exposure of it (the display pipeline's delay). A screen slower than that makes the
            follower start early, on the safe side.
        leader_accel: The leader's linear acceleration limit, m/s^2.
    """

    def __init__(self, link_latency: float, leader_accel: float) -> None:
        self.link_latency = link_latency
        self.leader_accel = leader_accel
        self._heard: _Heard | None = None

    def reset(self) -> None:
        """Forget the plan (a clock fault, or a distrusted source)."""
        self._heard = None

    def heard(self, stamp: float, plan: Plan, v_now: float) -> None:
        """Take in a plan from a frame exposed at ``stamp`` (s); ``v_now``: the leader's speed as received."""
        start = stamp - self.link_latency + plan.lead
        old = self._heard
        if old is not None and (old.plan.v, old.plan.accel) == (plan.v, plan.accel):
            # the same change seen again: it starts no later than first thought, from the speed
            # the leader had then (the follower's own cap may have lowered ``v_now`` meanwhile)
            self._heard = _Heard(min(start, old.start), old.plan, old.v_from)
            return
        if plan.accel >= 0 or not (math.isfinite(v_now) and v_now > plan.v):
            self._heard = None  # a speed-up, or nothing to slow down from: nothing to act on
            return
        self._heard = _Heard(start, plan, v_now)

    def ahead(self, t: float) -> Plan | None:
        """The planned slow-down still to come at time ``t`` (s), as this follower would pass it on.

        Its lead counts from ``t`` to the moment the change is due on this follower's clock (the
        robot behind counts its own delay on top); None once it is due, or with no plan.
        """
        heard = self._heard
        if heard is None or t >= heard.start:
            return None
        return Plan(heard.plan.v, heard.plan.accel, min(heard.start - t, RELAY_AGE_MAX))

    def speed_cap(self, t: float) -> float | None:
        """The planned leader speed at time ``t`` (s), once its slow-down has started; else None.

        The cap follows the leader's limit from its planned speed down to the plan's speed and
        ends a second after the leader has arrived (its own packets show the new speed by then).
        """
        v = self.planned_speed(t)
        if v is None and self._heard is not None and t >= self._heard.start:
            self._heard = None
        return v

    def planned_speed(self, t: float) -> float | None:
        """:meth:`speed_cap` at ``t`` (s) without forgetting a plan that has ended."""
        heard = self._heard
        if heard is None or t < heard.start:
            return None
        ramp = (heard.v_from - heard.plan.v) / self.leader_accel
        if t > heard.start + ramp + 1.0:
            return None
        return max(heard.plan.v, heard.v_from - self.leader_accel * (t - heard.start))
