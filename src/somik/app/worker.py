"""Background threads of a session: a paced frame loop, a coalescing job runner and a serial
queue for GUI events.

GUI events must be handled quickly, so anything that takes longer than a few milliseconds
(learning, playback, the live re-learn, a tracking simulation) runs on a thread owned by the
session. The classes here are generic: the session hands them a function and they only decide
*when* it runs.

- :class:`FrameLoop` calls ``frame()`` repeatedly at a target rate while it is running (learning,
  playback). ``pause()`` takes effect before the next frame; the frame itself is short (a few
  milliseconds), so a click on Pause takes effect within one frame.
- :class:`LatestJob` runs ``job(arg)`` for the most recent ``submit(arg)`` only: submissions that
  arrive while a job runs are coalesced, the last one wins (drag events, repeated clicks).
- :class:`SerialQueue` runs every submitted call, one at a time, in the order of submission: a
  tab's GUI events (viser would run them concurrently on its thread pool, in no fixed order).

Each session owns exactly one thread per instance, started at construction and ended by
``close()``, so 100 clicks on Learn still mean one learning thread.
"""

from __future__ import annotations

import contextlib
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from typing import Any


class FrameLoop:
    """Call ``frame()`` at up to ``fps`` frames per second while running.

    ``frame()`` returns ``True`` to keep going and ``False`` when the work is done (the loop then
    pauses itself). An exception in ``frame()`` is printed, passed to ``on_error`` and pauses the
    loop; the thread survives.

    Args:
        name: Thread name (shows in tracebacks and thread dumps).
        frame: The work of one frame.
        fps: Target frame rate, frames/s (the loop sleeps off the rest of each period).
        on_error: Called with the exception when ``frame()`` raises.
        period_s: If given, asked after each frame for the least time to the next one, s
            (instead of ``1 / fps``): a server's frame budget shared by its tabs.
        slot: If given, each frame runs inside ``slot()`` (a context manager): the server's
            bound on frames in progress at once (:meth:`somik.app.budget.FrameBudget.slot`).
        ready: If given, a frame is due only once ``ready()`` is true (the tab has received
            the last one); until then the loop asks again every period, and nothing runs.
    """

    def __init__(
        self,
        name: str,
        frame: Callable[[], bool],
        fps: float,
        on_error: Callable[[BaseException], None] | None = None,
        period_s: Callable[[], float] | None = None,
        slot: Callable[[], contextlib.AbstractContextManager[Any]] | None = None,
        ready: Callable[[], bool] | None = None,
    ) -> None:
        self._frame = frame
        self._period_s = period_s or (lambda: 1.0 / fps)
        self._slot = slot or contextlib.nullcontext
        self._ready = ready or (lambda: True)
        self.held = 0
        """Periods in which a frame was due but ``ready()`` was false."""
        self._on_error = on_error
        self._cond = threading.Condition()
        self._running = False
        self._closed = False
        self._in_frame = False
        self.frames = 0
        """Frames run since construction."""
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    @property
    def running(self) -> bool:
        """Whether the loop is running frames (not paused, not closed)."""
        return self._running

    def resume(self) -> None:
        """Start (or keep) running frames."""
        with self._cond:
            if not self._closed:
                self._running = True
                self._cond.notify_all()

    def pause(self, wait: bool = True) -> None:
        """Stop running frames. With ``wait``, return only once no frame is in progress (so no
        frame starts or ends after this returns); never wait when called from the loop itself
        or while holding a lock that ``frame()`` takes."""
        with self._cond:
            self._running = False
            if wait and threading.current_thread() is not self._thread:
                self._cond.wait_for(lambda: not self._in_frame, timeout=5.0)

    def close(self) -> None:
        """Stop the thread and wait for it (at most a few seconds)."""
        with self._cond:
            self._closed = True
            self._running = False
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)

    @property
    def alive(self) -> bool:
        """Whether the thread is still alive (False after :meth:`close`)."""
        return self._thread.is_alive()

    def _loop(self) -> None:
        next_t = time.perf_counter()
        while True:
            with self._cond:
                while not self._running and not self._closed:
                    self._cond.wait()
                    next_t = time.perf_counter()
                if self._closed:
                    return
            if not self._ready():
                self.held += 1
                with self._cond:
                    self._cond.wait_for(lambda: self._closed or not self._running,
                                        min(self._period_s(), 0.01))
                continue
            with self._slot():  # waiting for a slot is not "in a frame": Pause does not wait
                with self._cond:
                    if self._closed:
                        return
                    if not self._running:
                        continue
                    self._in_frame = True
                keep_going = False
                try:
                    keep_going = bool(self._frame())
                except Exception as exc:  # a bug or bad state: report, pause, keep the thread
                    traceback.print_exc()
                    if self._on_error is not None:
                        self._on_error(exc)
                with self._cond:
                    self._in_frame = False
                    self.frames += 1
                    if not keep_going:
                        self._running = False
                    self._cond.notify_all()
            next_t += self._period_s()
            delay = next_t - time.perf_counter()
            if delay > 0:
                with self._cond:
                    self._cond.wait_for(lambda: self._closed or not self._running, delay)
            else:
                next_t = time.perf_counter()  # fell behind: do not try to catch up


class _QueueThread:
    """One daemon thread that runs queued work one item at a time; the subclass decides what is
    queued (:meth:`_has_work`, :meth:`_take`, :meth:`_drop`, all called under the lock).

    Args:
        name: Thread name.
        on_error: Called with the exception when a piece of work raises (the thread survives).
    """

    def __init__(self, name: str, on_error: Callable[[BaseException], None] | None) -> None:
        self._on_error = on_error
        self._cond = threading.Condition()
        self._busy = False
        self._closed = False
        self.runs = 0
        """Pieces of work completed since construction."""
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)

    def _has_work(self) -> bool:
        raise NotImplementedError

    def _take(self) -> Callable[[], None]:
        raise NotImplementedError

    def _drop(self) -> None:
        raise NotImplementedError

    def _queue(self, put: Callable[[], None]) -> None:
        with self._cond:
            if self._closed:
                return
            put()
            self._cond.notify_all()

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Wait until nothing is queued or running; True if idle within ``timeout`` seconds."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._busy and not self._has_work(), timeout)

    def on_thread(self) -> bool:
        """Whether the caller runs on this object's thread (inside the work)."""
        return threading.current_thread() is self._thread

    @property
    def busy(self) -> bool:
        """Whether work is running or queued."""
        with self._cond:
            return self._busy or self._has_work()

    def close(self) -> None:
        """Drop queued work, stop the thread and wait for it (at most a few seconds)."""
        with self._cond:
            self._closed = True
            self._drop()
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)

    @property
    def alive(self) -> bool:
        """Whether the thread is still alive (False after :meth:`close`)."""
        return self._thread.is_alive()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._has_work() and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                work = self._take()
                self._busy = True
            try:
                work()
            except Exception as exc:
                traceback.print_exc()
                if self._on_error is not None:
                    self._on_error(exc)
            with self._cond:
                self._busy = False
                self.runs += 1
                self._cond.notify_all()


class LatestJob(_QueueThread):
    """Run ``job(arg)`` on a thread for the latest ``submit(arg)``; older pending args are dropped.

    Args:
        name: Thread name.
        job: The work; runs on this object's thread, one call at a time.
        on_error: Called with the exception when ``job`` raises (the thread survives).
    """

    _NOTHING = object()

    def __init__(
        self,
        name: str,
        job: Callable[[Any], None],
        on_error: Callable[[BaseException], None] | None = None,
    ) -> None:
        super().__init__(name, on_error)
        self._job = job
        self._pending: Any = self._NOTHING
        self._thread.start()

    def submit(self, arg: Any) -> None:
        """Ask for ``job(arg)``; replaces any submission that has not started yet."""

        def put() -> None:
            self._pending = arg

        self._queue(put)

    def cancel(self) -> None:
        """Drop a submission that has not started yet."""
        with self._cond:
            self._drop()

    def _has_work(self) -> bool:
        return self._pending is not self._NOTHING

    def _take(self) -> Callable[[], None]:
        arg, self._pending = self._pending, self._NOTHING
        return lambda: self._job(arg)

    def _drop(self) -> None:
        self._pending = self._NOTHING


class SerialQueue(_QueueThread):
    """Run each ``submit(call)`` as ``call()`` on one thread, one at a time, in submission order.

    Args:
        name: Thread name.
        on_error: Called with the exception when a call raises (the thread survives).
    """

    def __init__(
        self, name: str, on_error: Callable[[BaseException], None] | None = None
    ) -> None:
        super().__init__(name, on_error)
        self._calls: deque[Callable[[], None]] = deque()
        self._thread.start()

    def submit(self, call: Callable[[], None]) -> None:
        """Queue ``call()`` after everything submitted before it (ignored after :meth:`close`)."""
        self._queue(lambda: self._calls.append(call))

    def _has_work(self) -> bool:
        return bool(self._calls)

    def _take(self) -> Callable[[], None]:
        return self._calls.popleft()

    def _drop(self) -> None:
        self._calls.clear()
