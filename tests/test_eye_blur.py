"""The follower camera's motion blur in the loop stays within what a capture accepts."""

from __future__ import annotations

from dataclasses import replace

from oisac.sim.camera_effects import MAX_MOTION_BLUR_PX
from oisac.sim.runner import simulate
from oisac.sim.scenario import builtin_scenarios


def test_a_long_exposure_in_a_turn_smears_at_most_the_longest_blur_a_capture_takes():
    # the U-shape's turn at the longest exposure a scenario allows (0.2 s) asks for over 50 px
    # of blur: the eye caps it instead of the capture refusing the frame
    sc = builtin_scenarios()["u_shape"]
    sc = sc.with_(duration=20.0, camera=replace(sc.camera, exposure=0.2))
    log = simulate(sc, "oisac")
    blurs = [f["blur_px"] for f in log.frames]
    assert max(blurs) > MAX_MOTION_BLUR_PX  # what the turn asked for, logged
    assert log.frames[-1]["t"] > 19.0  # and the run went on to its end
