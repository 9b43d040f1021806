"""Benchmarks behind ``somik bench``: one module per area, each with ``run(quick: bool) -> dict``
that prints its figures and returns them (name -> value)."""

from __future__ import annotations

import time
from collections.abc import Callable


def fastest(call: Callable[[], object], rounds: int,
            clock: Callable[[], float] = time.perf_counter) -> float:
    """The least time of ``rounds`` calls of ``call`` by ``clock`` (wall time by default;
    ``time.process_time`` for processor time), s."""
    best = float("inf")
    for _ in range(rounds):
        start = clock()
        call()
        best = min(best, clock() - start)
    return best
