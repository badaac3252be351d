"""The wake-up of every wait on the nodes' progress (the mock run's lockstep, the session's drain).

A node that has handled a message (its stamp fields set) calls `notify()`; a waiter's
`wait_for(predicate, timeout)` re-checks its predicate on each notification instead of polling.
One condition for the process: a wake-up for another session's node only costs a re-check.
"""

from __future__ import annotations

import threading
from typing import Callable

_handled = threading.Condition()


def notify() -> None:
    """A node has handled a message: wake the waiters."""
    with _handled:
        _handled.notify_all()


def wait_for(predicate: Callable[[], bool], timeout: float | None) -> bool:
    """Block until `predicate()` holds (True) or `timeout` seconds have passed (False; None: no limit)."""
    with _handled:
        return _handled.wait_for(predicate, timeout)
