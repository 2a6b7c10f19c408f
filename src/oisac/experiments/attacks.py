"""Attacks in closed loop: relays, a pasted matrix, lying and looping displays (issue 13).

Every attack runs through rendered camera images and the real receiver and follower
(:func:`oisac.sim.runner.simulate` with an :class:`~oisac.sim.adversary.Adversary`), next to a
baseline run with the same seed and no second screen. Judged from ground truth:

* ``min_distance_m``: closest centre-to-centre approach of the robots (collision under 0.2 m,
  the paper's mu; the Kobuki bases touch at 0.35 m);
* ``impostor_steps``: control steps on which the follower's fresh pose measurement was more than
  ``WRONG_M`` from the real leader's (it took another screen for the leader);
* ``towards_m``: how much nearer the follower came to the second screen than in the baseline
  run (positive: it steered towards it);
* ``recovery_s``: seconds from the leader being back in view (the end of the attack or of its
  hiding, or the start if it never left) to the first step that measured the real leader and
  was trusted.

Run ``python -m oisac.experiments.attacks`` for the table in the README's security section.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from oisac.link.auth import LinkKey
from oisac.sim.adversary import Adversary
from oisac.sim.runner import RunLog, simulate
from oisac.sim.scenario import Fault, Scenario, Segment

__all__ = ["ATTACKS", "Attack", "judge", "run_attack", "world"]

WRONG_M = 0.15  # m, a measurement this far from the real leader is another screen's
FPS = 30.0  # camera frame rate of the attack worlds (the scenario default)
_KEY = LinkKey(bytes(range(32)))  # the attack worlds' shared key (a fixed test key, not a secret)


def world(
    duration: float, segments: Sequence[tuple[float, float]], faults: tuple[Fault, ...] = ()
) -> Scenario:
    """A leader standing 0.75 m ahead on the follower's axis, then driving ``(duration, v)`` segments."""
    segs = tuple(Segment(d, v, 0.0, (0.75, 0.0, 0.0)) for d, v in segments)
    return Scenario(name="attack", duration=duration, s0=(0.75, 0.0, 0.0), segments=segs, faults=faults)


@dataclass(frozen=True)
class Attack:
    """One attack run: what the world is and what is done to the follower.

    Attributes:
        name: Short name for the table.
        scenario: The leader's world.
        adversary: The attack.
        keyed: Leader and follower share a key.
        mode: Link mode.
        back_at: Seconds at which the real leader is (back) in view, for the recovery time.
    """

    name: str
    scenario: Scenario
    adversary: Adversary
    keyed: bool = True
    mode: str = "default"
    back_at: float = 0.0


def relay_fresh_start(delay: int) -> Attack:
    """A relay ``delay`` frames late in view from the start, next to the leader (stands, then drives)."""
    sc = world(10.0, [(3.0, 0.0), (4.0, 0.2), (3.0, 0.0)])
    return Attack(f"relay {delay} fr, fresh start", sc, Adversary("relay", delay_frames=delay))


def relay_leader_lost(delay: int) -> Attack:
    """A relay ``delay`` frames late in view while the (standing) leader is lost for longer than that."""
    hidden = (delay + 15) / FPS
    sc = world(3.0 + hidden + 4.0, [(3.0 + hidden + 4.0, 0.0)])
    adv = Adversary("relay", delay_frames=delay, hide_leader=(3.0, hidden))
    return Attack(f"relay {delay} fr, leader lost {hidden:.1f} s", sc, adv, back_at=3.0 + hidden)


def paste_while_tracking(hidden: float) -> Attack:
    """A pasted matrix (no delay) appears at 2 s while the leader drives; the leader lost ``hidden`` s."""
    sc = world(10.0, [(2.0, 0.0), (5.0, 0.2), (3.0, 0.0)])
    hide = (3.0, hidden) if hidden > 0 else None
    adv = Adversary("paste", start=2.0, hide_leader=hide)
    return Attack(f"pasted matrix, leader lost {hidden:.1f} s", sc, adv, back_at=3.0 + hidden)


def paste_fresh_start() -> Attack:
    """A pasted matrix in view from the start for 4 s, next to the leader (stands 2 s, then drives)."""
    sc = world(10.0, [(2.0, 0.0), (5.0, 0.2), (3.0, 0.0)])
    adv = Adversary("paste", duration=4.0)
    return Attack("pasted matrix from a fresh start, 4 s", sc, adv, back_at=4.0)


def relay_in_place(delay: int) -> Attack:
    """A relay ``delay`` frames late standing exactly where the lost leader stands: only its lag can tell."""
    sc = world(8.0, [(8.0, 0.0)])
    place = (0.75, 0.0, 0.0)
    adv = Adversary("relay", start=3.0, duration=2.0, delay_frames=delay, pose=place, hide_leader=(3.0, 2.0))
    return Attack(f"relay {delay} fr in the leader's place", sc, adv, back_at=5.0)


def relay_pass_rate(delays: Sequence[int] = (0, 1, 2, 3, 4, 6, 8), seed: int = 1) -> dict[int, float]:
    """Fraction of control steps a relay in the leader's place is taken, per delay in camera frames."""
    out = {}
    for delay in delays:
        attack = relay_in_place(delay)
        log = run_attack(attack, seed)
        t = log.column("t")
        window = (t >= 3.0 + 0.2) & (t < 5.0)  # after the last frames of the real leader
        out[delay] = float(np.mean(log.column("markers")[window] > 0))
    return out


def stationary_liar(claim: float) -> Attack:
    """The leader stands still while its screen claims ``claim`` m/s from 1 s on (unkeyed)."""
    sc = world(8.0, [(8.0, 0.0)])
    adv = Adversary("liar", start=1.0, claim=(claim, 0.0))
    return Attack(f"stationary liar {claim:.2f} m/s", sc, adv, keyed=False, back_at=math.nan)


def two_frame_loop() -> Attack:
    """The leader drives at 0.3 m/s, stops dead at 4 s; its screen then loops its last two frames."""
    sc = world(9.0, [(9.0, 0.3)], faults=(Fault("leader_stop", 4.0),))
    adv = Adversary("loop", start=4.0)
    return Attack("two-frame loop after a dead stop", sc, adv, keyed=False, back_at=math.nan)


def frozen_paper_screen() -> Attack:
    """Paper mode: the leader drives at 0.3 m/s, stops dead at 4 s, its screen frozen from then on."""
    sc = world(9.0, [(9.0, 0.3)], faults=(Fault("leader_stop", 4.0),))
    adv = Adversary("freeze", start=4.0)
    return Attack("frozen paper-mode screen", sc, adv, keyed=False, mode="paper", back_at=math.nan)


ATTACKS: tuple[Attack, ...] = (
    *(relay_fresh_start(d) for d in (1, 3, 10, 100)),
    *(relay_leader_lost(d) for d in (1, 3, 10, 100, 1000)),
    paste_while_tracking(0.0),
    paste_while_tracking(1.0),
    paste_fresh_start(),
    *(stationary_liar(v) for v in (0.3, 0.45, 0.6)),
    two_frame_loop(),
    frozen_paper_screen(),
)


def run_attack(attack: Attack, seed: int = 1, baseline: bool = False, defended: bool = True) -> RunLog:
    """Run ``attack`` (or, with ``baseline``, the same world with only its hiding of the leader).

    ``defended=False`` runs it against our follower without the cross-checks and the safety
    filter (as it was before them), to show what the attack does.
    """
    sc = attack.scenario.with_(seed=seed)
    if not defended:
        sc = sc.with_(follower=replace(sc.follower, crosscheck=False, safety=False))
    if attack.mode != "default":
        sc = sc.with_(follower=replace(sc.follower, mode=attack.mode, predict=False))
    adv: Adversary | None = attack.adversary
    if baseline:
        hide = attack.adversary.hide_leader
        adv = Adversary("hide", hide_leader=hide) if hide is not None else None
    return simulate(sc, "oisac", adversary=adv, key=_KEY if attack.keyed else None)


def _towards(log: RunLog, base: RunLog, adv: Adversary) -> float:
    """How much nearer to the second screen the follower came than in the baseline (m)."""
    if not adv.second_screen:
        return math.nan
    sx, sy = adv.pose[0], adv.pose[1]
    d = np.hypot(log.column("follower_x") - sx, log.column("follower_y") - sy)
    d0 = np.hypot(base.column("follower_x") - sx, base.column("follower_y") - sy)
    n = min(d.size, d0.size)
    return float(np.max(d0[:n] - d[:n]))


def judge(attack: Attack, log: RunLog, base: RunLog | None = None) -> dict[str, Any]:
    """The safety numbers of an attack run (from ground truth; see the module docstring)."""
    t = log.column("t")
    fresh = log.column("markers") > 0
    err = np.hypot(log.column("x_meas") - log.column("x"), log.column("y_meas") - log.column("y"))
    wrong = fresh & (err > WRONG_M)
    good = fresh & (err <= WRONG_M) & (log.column("trusted") > 0)
    recovery = math.nan
    if math.isfinite(attack.back_at):
        after = np.nonzero(good & (t >= attack.back_at - 1e-9))[0]
        recovery = float(t[after[0]] - attack.back_at) if after.size else math.inf
    return {
        "attack": attack.name,
        "min_distance_m": float(log.column("distance").min()),
        "impostor_steps": int(wrong.sum()),
        "towards_m": math.nan if base is None else _towards(log, base, attack.adversary),
        "recovery_s": recovery,
        "max_v_f": float(np.abs(log.column("v_f")).max()),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Run every attack and print the table (markdown)."""
    parser = argparse.ArgumentParser(prog="python -m oisac.experiments.attacks", description=__doc__)
    parser.add_argument("--seed", type=int, default=1, help="trial seed (default 1)")
    args = parser.parse_args(argv)
    print(
        "| attack | closest (m) | steps on an impostor | nearer to it (m) | recovery (s) "
        "| undefended: closest (m) | steps on an impostor | nearer to it (m) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for attack in ATTACKS:
        cells = []
        for defended in (True, False):
            log = run_attack(attack, args.seed, defended=defended)
            base = None
            if attack.adversary.second_screen:
                base = run_attack(attack, args.seed, baseline=True, defended=defended)
            row = judge(attack, log, base)
            cells += [f"{row['min_distance_m']:.3f}", str(row["impostor_steps"]), f"{row['towards_m']:.2f}"]
            if defended:
                cells.append(f"{row['recovery_s']:.1f}")
        print(f"| {attack.name} | " + " | ".join(cells) + " |", flush=True)
    rates = relay_pass_rate(seed=args.seed)
    print("\nrelay in the leader's place, share of steps it is taken, by delay (camera frames at 30 fps):")
    print(", ".join(f"{d} fr: {r:.2f}" for d, r in rates.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
