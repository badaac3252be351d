"""Clocks for the simulated pool: a manual clock for tests (no sleeping) and the wall clock."""

from __future__ import annotations

import time


class ManualClock:
    """Time that moves only when told: `sleep(dt)` advances it at once."""

    def __init__(self, start: float = 0.0):
        self._now = start

    def now(self) -> float:
        return self._now

    def sleep(self, duration: float) -> None:
        self._now += max(0.0, duration)


class WallClock:
    """time.monotonic seconds; `sleep` really sleeps."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, duration: float) -> None:
        if duration > 0:
            time.sleep(duration)
