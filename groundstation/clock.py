"""Clocks: the only place the application reads time.

Every stage of the control tick takes ``now`` as an argument; the runner owns one of these clocks and
hands its reading down. ``RealClock`` flies the drone and the loopback emulator in real time;
``SimClock`` jumps from deadline to deadline for the in-process lockstep backend.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...

    def sleep_until(self, deadline: float) -> None: ...

    @property
    def simulated(self) -> bool: ...


class RealClock:
    """Monotonic wall clock, starting at zero when created."""

    def __init__(self) -> None:
        self._origin = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._origin

    def sleep_until(self, deadline: float) -> None:
        delay = deadline - self.now()
        if delay > 0:
            time.sleep(delay)

    @property
    def simulated(self) -> bool:
        return False


class SimClock:
    """Simulated time: ``sleep_until`` advances the clock at once."""

    def __init__(self, start: float = 0.0) -> None:
        self._now = start

    def now(self) -> float:
        return self._now

    def sleep_until(self, deadline: float) -> None:
        if deadline > self._now:
            self._now = deadline

    @property
    def simulated(self) -> bool:
        return True
