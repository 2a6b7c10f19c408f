"""The leader's planned speed changes: wire format, schedule, the follower's cap, and the closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oisac.control.preview import PLAN_HORIZON, PlanLink, PlanSchedule, next_plan
from oisac.errors import ConfigError, InputError
from oisac.experiments import formation as fm
from oisac.link.codec import decode_default, encode_default
from oisac.link.packet import RELAY_AGE_STEP, Mode, Packet, Plan, Relay, VelocityLimits
from oisac.sim.scenario import parse_scenario

LIM = VelocityLimits()


def _roundtrip(packet: Packet) -> Packet:
    packet.check(LIM, Mode.DEFAULT)
    return decode_default(encode_default(packet, LIM), None, LIM)


def test_plan_packet_roundtrip_rounds_the_lead_down() -> None:
    got = _roundtrip(Packet.planned(Plan(0.0, -1, 0.559), seq=4001))
    assert got.plan is not None and got.relay is None and got.seq == 4001
    assert math.isnan(got.v) and math.isnan(got.omega) and not got.own_velocity
    assert got.plan.accel == -1
    assert got.plan.lead == pytest.approx(27 * RELAY_AGE_STEP)  # 0.559 s -> 27 steps, never later
    assert abs(got.plan.v - 0.0) <= LIM.v_max / 1023 + 1e-12
    up = _roundtrip(Packet.planned(Plan(0.45, 1, 2.54), seq=0))
    assert up.plan is not None and up.plan.accel == 1 and up.plan.lead == pytest.approx(2.54)
    assert abs(up.plan.v - 0.45) <= LIM.v_max / 1023 + 1e-12


def test_relays_and_own_packets_are_unchanged_by_the_plan_kind() -> None:
    relay = _roundtrip(Packet.relayed(Relay(0.3, -1, 0.101, 2), seq=7))
    assert relay.relay is not None and relay.plan is None
    assert relay.relay.hops == 2 and relay.relay.age == pytest.approx(0.12)  # rounded up
    own = _roundtrip(Packet(0.2, 0.05, seq=9, accel=(-1, 1)))
    assert own.own_velocity and own.accel == (-1, 1) and own.plan is None


@pytest.mark.parametrize(
    ("plan", "message"),
    [
        (Plan(0.0, 0, 0.5), "plan accel"),
        (Plan(0.0, -1, 3.0), "plan lead"),
        (Plan(0.0, -1, -0.1), "plan lead"),
        (Plan(0.9, 1, 0.5), "plan v"),
        (Plan(math.nan, -1, 0.5), "plan v"),
    ],
)
def test_a_bad_plan_is_refused_with_its_field_named(plan: Plan, message: str) -> None:
    with pytest.raises(InputError, match=message):
        Packet.planned(plan, seq=1).check(LIM, Mode.DEFAULT)


def test_plan_packets_need_the_default_mode() -> None:
    with pytest.raises(InputError, match="default mode"):
        Packet.planned(Plan(0.0, -1, 0.5), seq=None).check(LIM, Mode.PAPER)


def test_next_plan_finds_the_first_change_within_the_horizon() -> None:
    changes = [(0.0, 0.3), (10.0, 0.3), (14.0, 0.0), (16.0, 0.2)]
    assert next_plan(12.9, 0.3, changes, 1.0) is None  # 1.1 s ahead: beyond the horizon
    plan = next_plan(13.25, 0.3, changes, 1.0)
    assert plan == Plan(0.0, -1, pytest.approx(0.75))
    assert next_plan(9.5, 0.3, changes, 1.0) is None  # a segment with the same speed is no change
    assert next_plan(15.5, 0.0, changes, 1.0) == Plan(0.2, 1, pytest.approx(0.5))
    with pytest.raises(InputError, match="plan horizon"):
        next_plan(0.0, 0.3, changes, 0.0)


def test_schedule_shows_a_new_plan_at_once_then_every_fourth_update_twice() -> None:
    sched = PlanSchedule(4)
    plan = Plan(0.0, -1, 0.9)
    shown = [sched.show(plan) for _ in range(10)]
    # updates 1, 2 (new plan), 4, 5 (every fourth), 8, 9
    assert shown == [True, True, False, True, True, False, False, True, True, False]
    assert sched.show(None) is False
    assert sched.show(plan) is True  # after no plan, the same plan is new again
    with pytest.raises(InputError, match="every"):
        PlanSchedule(1)


def test_plan_link_caps_from_the_due_moment_at_the_leader_limit() -> None:
    link = PlanLink(link_latency=0.085, leader_accel=0.5)
    link.heard(10.0, Plan(0.0, -1, 0.6), v_now=0.3)  # due at 10 - 0.085 + 0.6 = 10.515 s
    assert link.speed_cap(10.5) is None
    assert link.speed_cap(10.515 + 0.2) == pytest.approx(0.3 - 0.5 * 0.2)
    assert link.speed_cap(10.515 + 0.59) == pytest.approx(0.005)
    assert link.speed_cap(10.515 + 0.61) == 0.0  # not below the planned speed
    assert link.speed_cap(10.515 + 0.6 + 1.01) is None  # a second after the leader arrived: done
    assert link.speed_cap(10.6) is None  # and it stays done


def test_a_planned_speed_up_caps_nothing() -> None:
    link = PlanLink(link_latency=0.085, leader_accel=0.5)
    link.heard(1.0, Plan(0.5, 1, 0.2), v_now=0.2)
    assert all(link.speed_cap(t) is None for t in np.arange(1.0, 4.0, 0.05))
    link.heard(1.0, Plan(0.1, -1, 0.0), v_now=0.05)  # "slow to 0.1" while at 0.05: nothing to do
    assert link.speed_cap(1.5) is None


def test_scenario_files_take_a_plan_horizon() -> None:
    base = {"name": "p", "duration": 5.0, "s0": [0.75, 0.0, 0.0]}
    seg = {"segment": [{"duration": 5.0, "v": 0.2, "s_bar": [0.75, 0.0, 0.0]}]}
    sc = parse_scenario({**base, **seg, "plan_horizon": 1.0})
    assert sc.plan_horizon == 1.0 and sc.speed_changes() == [(0.0, 0.2)]
    assert parse_scenario({**base, **seg}).plan_horizon == 0.0
    with pytest.raises(ConfigError, match="plan_horizon"):
        parse_scenario({**base, **seg, "plan_horizon": 3.0})


def _braking_log(follower: str, plan_horizon: float, seed: int) -> tuple[float, float]:
    """(braking distance m, s from the leader's slowing to the follower's, both true speeds 0.02 m/s down)."""
    sc = fm.braking_scenario(0.3, plan_horizon=plan_horizon).with_(duration=8.0)
    log = fm.run_job((sc, follower, None, seed))
    t_brake = log.scenario.segments[0].duration
    t = log.column("t")
    before = (t > t_brake - 2.0) & (t < t_brake - 1.0)
    drops = []
    for name in ("v_l", "v_f"):
        v = log.column(name)
        slow = (t > t_brake - 1.0) & (v < float(np.mean(v[before])) - 0.02)
        drops.append(float(t[slow][0]))
    return fm.braking_distance(log), drops[1] - drops[0]


@pytest.mark.parametrize("seed", [1003, 1007])
def test_a_planned_stop_lets_the_follower_brake_when_the_leader_does(seed: int) -> None:
    planned, lag_planned = _braking_log("oisac", PLAN_HORIZON, seed)
    unplanned, lag_unplanned = _braking_log("oisac", 0.0, seed)
    # (the log's rows are 0.1 s apart) unannounced, the follower slows after the leader, however
    # hard it brakes then; planned, it slows before the leader does: its command leads by its
    # base's delay, and the plan's due time errs early
    assert lag_unplanned >= 0.05
    assert -0.45 <= lag_planned <= -0.05
    assert planned < 0.6 * unplanned + 0.002


def test_the_paper_follower_never_sees_a_plan() -> None:
    a = _braking_log("paper", PLAN_HORIZON, 1001)
    b = _braking_log("paper", 0.0, 1001)
    assert a == b  # the paper's link shows its velocity on every frame: the same run to the bit


def test_a_column_passes_a_planned_stop_down_to_its_last_robot() -> None:
    from oisac.experiments import column as col

    def braking(horizon: float) -> list[float]:
        sc = fm.braking_scenario(0.3, plan_horizon=horizon).with_(duration=8.0)
        case = col.ColumnCase("planned stop", sc, 4, braking=True)
        return [
            f["braking_m"] for f in col.column_summary(case, col.run_case(case, 2, "leader"))["followers"]
        ]

    planned, unannounced = braking(PLAN_HORIZON), braking(0.0)
    # every robot starts braking with the leader, not a link's delay per robot later
    assert max(planned) <= 0.03
    assert planned[-1] < 0.5 * unannounced[-1] and unannounced[-1] > 0.05


def test_the_same_plan_seen_again_keeps_its_start_and_the_speed_before_it() -> None:
    link = PlanLink(link_latency=0.1, leader_accel=0.5)
    link.heard(10.0, Plan(0.0, -1, 1.0), v_now=0.3)  # due at 10.9 s
    link.heard(10.6, Plan(0.0, -1, 0.42), v_now=0.1)  # its own cap lowered what it feeds forward
    assert link.speed_cap(10.9 + 0.2) == pytest.approx(0.3 - 0.5 * 0.2)  # from 0.3, due at 10.9
    link.heard(10.75, Plan(0.0, -1, 0.3), v_now=0.3)  # a later frame that says "due at 10.95 s"
    assert link.speed_cap(10.9) == pytest.approx(0.3)  # still due at 10.9: never later
