"""One robot's body in the simulated world: its Kobuki base and its unicycle pose.

Every simulated robot moves through this, in steps of :data:`SUBSTEP`: the closed-loop world
(:mod:`oisac.sim.world`) and the ROS simulated pair (:mod:`oisac.ros.sim_pair`), so that the
physics exists once.
"""

from __future__ import annotations

import numpy as np

from oisac.core.kinematics import unicycle_advance
from oisac.sim.robot import KobukiBase

__all__ = ["SUBSTEP", "Body", "leader_command"]

SUBSTEP = 1.0 / 150.0  # s, robot integration step (a third of the ideal base's lag)


class Body:
    """A robot's base and its world pose ``[x, y, theta]``.

    Args:
        base: Its Kobuki base (stepped in :data:`SUBSTEP`).
        pose: Its world pose.
    """

    def __init__(self, base: KobukiBase, pose: np.ndarray) -> None:
        self.base = base
        self.pose = np.asarray(pose, dtype=np.float64).copy()
        self.velocity = np.zeros(2)  # actual [v, omega] over the last substep

    def step(self, command: np.ndarray) -> np.ndarray:
        """One substep at velocity ``command``: the base responds, the pose follows; returns the velocity."""
        self.velocity = self.base.step(command)
        p, u = self.pose, self.velocity
        self.pose = np.array(unicycle_advance(p[0], p[1], p[2], u[0], u[1], SUBSTEP))
        return self.velocity


def leader_command(command: np.ndarray, target: np.ndarray, accel: np.ndarray, stopped: bool) -> np.ndarray:
    """The leader's next command: towards its profile's ``target`` within ``accel`` per second, or 0.

    A ``stopped`` leader (a dead stop, ignoring its limits) commands zero at once.
    """
    if stopped:
        return np.zeros(2)
    out = []
    for c, goal, a in zip(command.tolist(), target.tolist(), accel.tolist(), strict=True):
        step = a * SUBSTEP
        out.append(c + min(max(goal - c, -step), step))  # np.clip's min(max(x, lo), hi), in floats
    return np.array(out, dtype=np.float64)
