"""When a screen shows an occasional packet (a relay, a plan) instead of its robot's own velocity."""

from __future__ import annotations

from collections.abc import Hashable

from oisac.errors import InputError

__all__ = ["ShowSchedule"]


class ShowSchedule:
    """Every ``every`` screen updates, and at once when what would be shown changes, ``repeats`` in a row.

    The screen's queue keeps only the newest message (the render takes longer than an update
    period), so each showing lasts ``repeats`` updates. What counts as a change is the ``key``
    passed with each update (the relayed acceleration state, the planned speed and direction).

    Args:
        every: Screen updates between showings, at least 2 (the robot's own velocity needs the rest).
        repeats: Updates in a row that carry one showing, at least 1.
        initial: The key taken as last shown before the first update (None: none).
        forget: An update with nothing to show forgets the last key, so that the next one is new.
    """

    def __init__(
        self, every: int, repeats: int, initial: Hashable | None = None, forget: bool = False
    ) -> None:
        for name, value, low in (("every", every, 2), ("repeats", repeats, 1)):
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise InputError(f"ShowSchedule.{name} must be an integer of at least {low}, got {value!r}")
        self.every, self.repeats, self.forget = every, repeats, forget
        self._updates = 0
        self._left = 0  # updates still to carry the showing
        self._last = initial

    def show(self, key: Hashable | None) -> bool:
        """One screen update, with the key of what could be shown now (None: nothing): whether to show it."""
        self._updates += 1
        if key is None:
            if self.forget:
                self._last, self._left = None, 0
            return False
        if self._updates % self.every == 0 or key != self._last:
            self._last, self._left = key, self.repeats
        if self._left <= 0:
            return False
        self._left -= 1
        return True
