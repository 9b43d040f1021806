"""How much a server streams: a frame budget shared by its streaming tabs, and a rate limit.

One somik server (one worker process of ``somik serve``, see :mod:`somik.app.processes`, or
the whole server with ``--workers 1``) is one Python process: every one of its tabs' frames
(learning a step, drawing the lattice, serialising it for the websocket) runs on the one core
the interpreter uses at a time; a worker's budget is its share of the server's.
Past that core's capacity every tab slows down together and the total of frames delivered
falls, the more so as the tabs' frame threads crowd out viser's event loop (see
:meth:`FrameBudget.slot`).
:class:`FrameBudget` gives the server a number of frames per second for all its streaming tabs
together and splits it equally:
each streaming tab's frame loop runs at ``min(tab rate, budget / streaming tabs)``, so the server
stays under its capacity and the tabs share it fairly. What a tab draws beside the lattice while
it streams (the arm posed at its best unit, the lattice metrics, the readouts, the error plot)
costs the server more than the lattice frame itself; :meth:`FrameBudget.extras_scale` slows
those down together as more tabs stream, so that the cores go to the lattice frames every tab
receives. :class:`RateLimit` lets an event happen
at most so many times a second and in at most a share of the time (the lattice metrics while
streaming: on a 100x100 lattice one measurement is long) and counts those it let through.
"""

from __future__ import annotations

import contextlib
import threading
import time
import weakref
from collections.abc import Iterator
from typing import Protocol


class _Streamer(Protocol):
    @property
    def running(self) -> bool: ...


class FrameBudget:
    """Frames per second for all streaming tabs of a server together, shared equally.

    It also bounds the frames in progress at once (:meth:`slot`): a tab's frame loop waits for
    a free slot before its frame, so at most ``frames_at_once`` frame threads compete with viser's
    event loop (the one thread that sends every tab's frames) for the interpreter. With 20
    frame threads running at once the event loop got about one turn in 21 and fell behind:
    frames were drawn and then overwritten in the tab's send buffer before they left.

    Args:
        frames_per_s: The server's budget, frames/s (all tabs together).
        tab_rate_hz: The most frames/s one tab streams, budget permitting.
        frames_at_once: Most frames in progress at once (0: no bound).
        slot_wait_s: Longest wait for a slot, s; a frame that waited this long runs anyway
            (another tab's frame may last seconds: a large lattice, a long readout).
        full_extras_tabs: Most tabs streaming at once whose extras run at their full rates
            (see :meth:`extras_scale`).
    """

    RECOUNT_S = 0.25
    """Longest time :meth:`extras_scale` uses one count of the streaming tabs, s."""

    def __init__(
        self, frames_per_s: float, tab_rate_hz: float, frames_at_once: int = 0,
        slot_wait_s: float = 0.1, full_extras_tabs: int = 4,
    ) -> None:
        self.full_extras_tabs = max(int(full_extras_tabs), 1)
        self._counted = (0, -float("inf"))  # (streaming tabs, when counted)
        self.frames_per_s = float(frames_per_s)
        self.tab_rate_hz = float(tab_rate_hz)
        self.frames_at_once = int(frames_at_once)
        self.slot_wait_s = float(slot_wait_s)
        self._slots = threading.Semaphore(self.frames_at_once) if frames_at_once > 0 else None
        self.slot_timeouts = 0
        """Frames that ran without a slot after waiting ``slot_wait_s``."""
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

    @contextlib.contextmanager
    def slot(self) -> Iterator[None]:
        """Hold one of the ``frames_at_once`` slots for the frame inside (waiting at most
        ``slot_wait_s`` for it)."""
        slots = self._slots
        held = slots is not None and slots.acquire(timeout=self.slot_wait_s)
        if slots is not None and not held:
            with self._lock:
                self.slot_timeouts += 1
        try:
            yield
        finally:
            if held:
                slots.release()

    def extras_scale(self) -> float:
        """Share of its extras' full rates a streaming tab draws them at now: 1 while at most
        ``full_extras_tabs`` tabs stream, else ``full_extras_tabs / streaming`` (the arm's
        poses, the metrics, the readouts and the error plot divided among the tabs like one
        budget; the lattice frames keep theirs). The tabs are counted at most every
        :data:`RECOUNT_S`."""
        count, at = self._counted
        now = time.perf_counter()
        if now - at > self.RECOUNT_S:
            count = self.streaming
            self._counted = (count, now)
        return min(1.0, self.full_extras_tabs / max(count, 1))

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

    def ready(self, scale: float = 1.0) -> bool:
        """Whether the event may happen now, at ``scale`` times its rate (then it is
        counted)."""
        now = time.perf_counter()
        if now - self._last < self._wait_s / scale:
            return False
        self._last = now
        self.count += 1
        return True

    def spent(self, seconds: float) -> None:
        """The event let through last took ``seconds``: the next one waits accordingly."""
        self._wait_s = max(self.interval_s, seconds / self.max_share)
