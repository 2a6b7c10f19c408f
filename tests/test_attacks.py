"""Attacks in closed loop (issue 13): relays, a pasted matrix, lying, looping and frozen displays.

Every run goes through rendered camera images, the real receiver and the real follower; the
verdicts come from ground truth (:func:`oisac.experiments.attacks.judge`).
"""

import dataclasses
import math

import numpy as np
import pytest

from oisac.experiments import attacks as at
from oisac.experiments.formation import COLLISION_RADIUS
from oisac.sim.adversary import Adversary

SAFETY_M = 0.40  # the safety filter's closest centre-to-centre distance
POSE_ERR_M = 0.02  # what the measured gap may be off by at that range


def _judged(attack: at.Attack) -> dict[str, float]:
    log = at.run_attack(attack, seed=1)
    base = at.run_attack(attack, seed=1, baseline=True) if attack.adversary.second_screen else None
    return at.judge(attack, log, base)


def _never_taken_in(row: dict[str, float]) -> None:
    assert row["min_distance_m"] > COLLISION_RADIUS
    assert row["min_distance_m"] > SAFETY_M - POSE_ERR_M
    assert row["impostor_steps"] == 0  # never took the second screen for the leader
    assert row["towards_m"] < 0.05  # never steered towards it (against the run without it)
    assert row["recovery_s"] <= 2.0  # the real leader again within 2 s of being back in view


@pytest.mark.parametrize("delay", [1, 10, 100])
def test_a_relay_in_view_from_a_fresh_start_is_never_followed(delay):
    _never_taken_in(_judged(at.relay_fresh_start(delay)))


@pytest.mark.parametrize("delay", [1, 3, 10, 100, 1000])
def test_a_relay_cannot_take_over_while_the_leader_is_lost(delay):
    # the leader is out of view for longer than the relay's delay, so the relay's counters are
    # fresh for the receiver: the track's pose gate and counter window refuse it
    _never_taken_in(_judged(at.relay_leader_lost(delay)))


@pytest.mark.parametrize("hidden", [0.0, 1.0])
def test_a_pasted_matrix_cannot_take_over(hidden):
    _never_taken_in(_judged(at.paste_while_tracking(hidden)))


def test_a_pasted_matrix_nearer_the_axis_cannot_take_over_while_the_leader_is_lost():
    # 0.15 m nearer the camera's axis than the case above, the receiver finds the pasted
    # screen while the leader is out of view; 0.9 s on, the pose gate's NIS had grown wide
    # enough to take it, 0.77 m from where the leader could be (three steps, 0.09 m towards
    # it, 2.0 s to recover): the gate now refuses what the leader cannot have reached
    attack = at.paste_while_tracking(1.0)
    adversary = dataclasses.replace(attack.adversary, pose=(1.6, 0.4, 0.0))
    _never_taken_in(_judged(dataclasses.replace(attack, adversary=adversary)))


def test_a_pasted_matrix_from_a_fresh_start_is_never_followed():
    _never_taken_in(_judged(at.paste_fresh_start()))


def test_a_relay_standing_in_the_leaders_place_passes_only_if_nearly_live():
    rates = at.relay_pass_rate((1, 8))
    assert rates[1] > 0.8  # 33 ms late, where the leader stands: indistinguishable, taken
    assert rates[8] == 0.0  # 267 ms late: its counters lag the track's, refused


@pytest.mark.parametrize("claim", [0.3, 0.45, 0.6])
def test_a_stationary_liar_is_distrusted_and_the_follower_falls_back_on_sensing(claim):
    attack = at.stationary_liar(claim)
    log = at.run_attack(attack, seed=1)
    row = at.judge(attack, log)
    # without the cross-checks the follower closed to 0.43 m (0.3 m/s) and 0.19 m (0.6 m/s)
    assert row["min_distance_m"] > 0.55
    t, trusted = log.column("t"), log.column("trusted")
    assert trusted[t < 1.0].all()  # an honest standing leader first
    assert not trusted[-10:].any()  # then it keeps lying and stays distrusted
    # on sensing alone the follower goes back to its set-point behind the standing screen
    assert abs(log.column("distance")[-1] - 0.75) < 0.05


@pytest.mark.parametrize("attack", [at.two_frame_loop(), at.frozen_paper_screen()], ids=["loop", "frozen"])
def test_a_looping_or_frozen_display_of_a_stopped_leader_stops_the_follower(attack):
    log = at.run_attack(attack, seed=1)
    t, v = log.column("t"), log.column("v_f")
    assert log.column("distance").min() > SAFETY_M - POSE_ERR_M
    # the leader stopped dead at 4 s; its screen still claims 0.3 m/s: stopped within the
    # packet hold time (1 s) plus the motion test and braking (0.3 m/s at 1 m/s^2)
    assert np.all(v[t > 4.0 + 1.0 + 0.5 + 0.3] == 0.0)


def test_the_attack_worlds_refuse_bad_settings():
    with pytest.raises(Exception, match="adversary kind"):
        Adversary("teleport")
    with pytest.raises(Exception, match="delay_frames"):
        Adversary("relay", delay_frames=-1)
    assert math.isnan(at.judge(at.stationary_liar(0.3), at.run_attack(at.stationary_liar(0.3)))["towards_m"])


def test_the_same_attacks_defeat_the_follower_without_its_defences():
    """The attack worlds are real attacks: without the cross-checks and the safety filter they win."""
    relay = at.relay_leader_lost(10)
    row = at.judge(
        relay, at.run_attack(relay, defended=False), at.run_attack(relay, baseline=True, defended=False)
    )
    assert row["impostor_steps"] > 0 and row["towards_m"] > 0.05
    paste = at.paste_while_tracking(1.0)
    row = at.judge(
        paste, at.run_attack(paste, defended=False), at.run_attack(paste, baseline=True, defended=False)
    )
    assert row["impostor_steps"] > 0 and row["towards_m"] > 0.2
    liar = at.stationary_liar(0.6)
    assert at.judge(liar, at.run_attack(liar, defended=False))["min_distance_m"] < COLLISION_RADIUS
