"""The time gap's speed feed-forward (control.column.Headway), against closed forms and in a column."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oisac.control.column import ColumnLink, ColumnParams, Headway
from oisac.control.preview import PLAN_HORIZON
from oisac.errors import InputError
from oisac.experiments.column import column_braking, hop_gain
from oisac.link.packet import Packet, Relay

H = 0.4


def _ramp_response(t: float, h: float, v0: float, m: float) -> float:
    """One low-pass, steady at v0, then the input v0 + m t: its output at t."""
    return v0 + m * t - m * h + m * h * math.exp(-t / h)


@pytest.mark.parametrize(("h", "n"), [(0.0, 1), (-0.4, 1), (math.nan, 1), (0.4, 0), (0.4, 1.5)])
def test_a_bad_filter_is_a_one_line_error_naming_it(h: float, n: int) -> None:
    with pytest.raises(InputError, match="Headway") as err:
        Headway(h, n)
    assert "\n" not in str(err.value)
    with pytest.raises(InputError, match="before any speed"):
        Headway(0.4).output(1.0)


def test_one_stage_follows_a_step_and_a_ramp_as_the_closed_form_says() -> None:
    f = Headway(H)
    f.reset(0.0, 0.3)
    f.advance(1e-9, 0.0)  # a step down to 0 (the same moment: it replaces the input)
    for t in (0.1, 0.4, 1.0):
        assert f.output(t) == pytest.approx(0.3 * math.exp(-t / H), abs=2e-4)
    g = Headway(H)
    g.reset(0.0, 0.3)
    g.advance(0.6, 0.0)  # a linear ramp 0.3 -> 0 over 0.6 s (0.5 m/s^2)
    assert g.output(0.6) == pytest.approx(_ramp_response(0.6, H, 0.3, -0.5), abs=2e-4)


def test_a_speed_reached_at_a_limit_is_taken_as_held_and_then_ramped_as_late_as_it_allows() -> None:
    f = Headway(H)
    f.reset(0.0, 0.3)
    f.advance(1.0, 0.1, rate=0.5)  # 0.3 held until 0.6 s, then down at 0.5 m/s^2 to 0.1 at 1.0 s
    assert f.output(1.0) == pytest.approx(_ramp_response(0.4, H, 0.3, -0.5), abs=2e-4)
    g = Headway(H)
    g.reset(0.0, 0.3)
    g.advance(1.0, 0.1)  # without the limit: the input ran linearly over the whole second
    assert g.output(1.0) == pytest.approx(_ramp_response(1.0, H, 0.3, -0.2), abs=2e-4)
    assert f.output(1.0) > g.output(1.0)  # the later ramp leaves more of the old speed


def test_output_carries_the_filters_on_without_changing_them() -> None:
    f = Headway(H)
    f.reset(0.0, 0.3)
    f.advance(0.2, 0.1)
    first = f.output(0.5)
    assert f.output(0.5) == first
    assert f.output(0.2) < 0.3 and f.output(0.5) < f.output(0.2)  # held at 0.1: it keeps falling
    assert f.output(0.5, rate=-0.5) < first  # and faster with the input slowing on
    assert f.output(0.5, cap=lambda s: 0.0) < f.output(0.5)


def test_n_stages_pass_a_step_as_the_erlang_distribution() -> None:
    for n in (1, 2, 4):
        f = Headway(H, n)
        f.reset(0.0, 0.0)
        f.advance(1e-9, 1.0)
        for t in (0.2, 0.8, 2.0):
            x = t / H
            erlang = 1.0 - math.exp(-x) * sum(x**k / math.factorial(k) for k in range(n))
            assert f.output(t) == pytest.approx(erlang, abs=2e-3), (n, t)


def test_with_the_filter_the_spacing_error_of_a_time_gap_stays_zero_through_a_braking() -> None:
    # de/dt = v_ahead - v - h dv/dt: with v the speed ahead through the filter, e stays 0
    f = Headway(H)
    f.reset(0.0, 0.3)
    dt, e, v_prev = 0.01, 0.0, 0.3
    worst = 0.0
    for k in range(1, 400):
        t = k * dt
        v_ahead = min(0.3, max(0.0, 0.3 - 0.5 * (t - 1.0)))  # brakes at 0.5 m/s^2 from 1 s
        f.advance(t, v_ahead)
        v = f.output(t)
        e += (v_ahead - v) * dt - H * (v - v_prev)
        v_prev = v
        worst = max(worst, abs(e))
    assert worst < 1e-3
    assert v_prev == pytest.approx(0.0, abs=0.01)


def test_the_leader_profile_low_passes_the_relayed_speed_once_a_hop() -> None:
    link = ColumnLink(ColumnParams(relay_every=4, time_gap=H), link_latency=0.085, leader_accel=0.5)
    assert link.leader_profile(1.0) is None  # no relay: the robot ahead is the leader
    # the robot ahead relays the leader's speed, braking, one hop on (follower 2)
    link.heard(1.0, Packet(0.3, 0.0, seq=1, relay=Relay(0.3, -1, 0.0, 1)))
    assert link.leader_profile(1.0) == pytest.approx(0.3, abs=1e-3)  # braking since 0.915 s
    later = link.leader_profile(1.6, ahead=0.1)
    # two stages (hops + 1) on the leader's own time line: braking from 0.915 s at 0.5 m/s^2
    f = Headway(H, 2)
    f.reset(0.915, 0.3)
    assert later == pytest.approx(f.output(1.7, rate=-0.5), abs=2e-3)
    assert 0.0 < later < 0.3
    assert link.leader_profile(1.6, ahead=0.1, planned=lambda s: 0.0) < later  # a plan slows it more
    start = ColumnLink(ColumnParams(relay_every=4, time_gap=H), link_latency=0.085, leader_accel=0.5)
    start.heard(1.0, Packet(0.1, 0.0, seq=1, relay=Relay(0.1, 1, 0.0, 1)))
    assert start.leader_profile(1.0) is None  # a leader speeding up caps nothing
    assert start.leader_profile(1.5) is None  # (a follower may close its own gap faster)
    start.heard(1.6, Packet(0.3, 0.0, seq=2, relay=Relay(0.3, 0, 0.0, 1)))
    assert start.leader_profile(1.7) is None  # nor a steady one: no lasting cap at a new cruise
    off = ColumnLink(ColumnParams(relay_every=4), link_latency=0.085, leader_accel=0.5)
    off.heard(1.0, Packet(0.3, 0.0, seq=1, relay=Relay(0.3, -1, 0.0, 1)))
    assert off.leader_profile(1.6) is None  # a constant distance: no profile


def test_the_filter_removes_the_fast_amplification_of_a_hop() -> None:
    assert hop_gain(0.4) < 1.002  # at the nominal delay: at most 0.2% (slow, 0.26 rad/s)
    assert hop_gain(0.4, headway=False) > 1.07  # the speed ahead as it came: 7% near Nyquist
    assert hop_gain(0.4, link_delay=0.35) < hop_gain(0.4, link_delay=0.35, headway=False)
    assert hop_gain(0.0) == hop_gain(0.0, headway=False)  # no gap, no filter


@pytest.mark.parametrize("plan", [0.0, PLAN_HORIZON])
def test_a_relaying_column_with_a_time_gap_stops_at_its_set_points(plan: float) -> None:
    out = column_braking(5, "leader", seed=2, plan_horizon=plan, time_gap=H)
    for row in out["followers"]:
        assert row["braking_m"] <= 0.03, row  # never more than 3 cm short of the set-point
        assert row["peak_m"] < 0.05, row  # nor, once stopped, far behind it (0.12 m before)
        assert row["min_gap_m"] > 0.7
    assert np.isfinite(out["string_ratio_max"])
