"""How much a server streams: a frame budget shared by its streaming tabs, and a rate limit.

One somik server is one Python process: every tab's frames (learning a step, drawing the
lattice, serialising it for the websocket) run on the one core the interpreter uses at a time.
Past that core's capacity every tab slows down together and the total of frames delivered falls
(20 tabs asking 50 frames/s each got 2 frames/s each, 50 in all, on a loaded 2-core machine).
:class:`FrameBudget` gives the server a number of frames per second for all its streaming tabs
together and splits it equally:
each streaming tab's frame loop runs at ``min(tab rate, budget / streaming tabs)``, so the server
stays under its capacity and the tabs share it fairly. :class:`RateLimit` lets an event happen
at most so many times a second and in at most a share of the time (the lattice metrics while
streaming: on a 100x100 lattice one measurement takes seconds) and counts those it let through.
"""

from __future__ import annotations

import threading
import time
import weakref
from typing import Protocol


class _Streamer(Protocol):
    @property
    def running(self) -> bool: ...


class FrameBudget:
    """Frames per second for all streaming tabs of a server together, shared equally.

    Args:
        frames_per_s: The server's budget, frames/s (all tabs together).
        tab_rate_hz: The most frames/s one tab streams, budget permitting.
    """

    def __init__(self, frames_per_s: float, tab_rate_hz: float) -> None:
        self.frames_per_s = float(frames_per_s)
        self.tab_rate_hz = float(tab_rate_hz)
        self._lock = threading.Lock()
        self._streamers: weakref.WeakSet[_Streamer] = weakref.WeakSet()

    def add(self, streamer: _Streamer) -> None:
        """Count ``streamer`` (a frame loop) among the tabs sharing the budget while it runs
        (it is forgotten once garbage)."""
        with self._lock:
            self._streamers.add(streamer)

    def remove(self, streamer: _Streamer) -> None:
        with self._lock:
            self._streamers.discard(streamer)

    @property
    def streaming(self) -> int:
        """The frame loops running now."""
        with self._lock:
            return sum(1 for s in self._streamers if s.running)

    def period_s(self) -> float:
        """Least time between two frames of one streaming tab now, s."""
        share = self.frames_per_s / max(self.streaming, 1)
        return 1.0 / min(self.tab_rate_hz, share)


class RateLimit:
    """Lets an event through at most ``rate_hz`` times a second, and (for an event whose cost
    is reported by :meth:`spent`) with at least ``cost / max_share`` seconds after it, so that
    it takes at most ``max_share`` of the time however slow it is.

    Attributes:
        count: Events let through so far.
    """

    def __init__(self, rate_hz: float, max_share: float = 0.25) -> None:
        self.interval_s = 1.0 / float(rate_hz)
        self.max_share = float(max_share)
        self.count = 0
        self._last = -float("inf")
        self._wait_s = self.interval_s

    def ready(self) -> bool:
        """Whether the event may happen now (then it is counted)."""
        now = time.perf_counter()
        if now - self._last < self._wait_s:
            return False
        self._last = now
        self.count += 1
        return True

    def spent(self, seconds: float) -> None:
        """The event let through last took ``seconds``: the next one waits accordingly."""
        self._wait_s = max(self.interval_s, seconds / self.max_share)
