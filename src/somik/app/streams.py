"""A session's streams: learning, the replay of its recording, the live re-learn, the tracking
simulation and its playback.

Each runs on a thread of its own (:mod:`somik.app.worker`), never in a GUI callback, changes the
experiment under the session's state lock, one frame at a time, and reports what it changed to
its host (:meth:`StreamHost.report`); it never touches a widget. A frame lasts a few
milliseconds, so a callback never waits longer than that for the lock. Lock order: the GUI lock
before the state lock; a control pauses a frame loop (waiting for the frame in flight) before it
takes the state lock, never while holding it.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

import numpy as np

from somik.errors import ConfigError, SomikError, Stopped
from somik.experiment import Changed, Experiment
from somik.timeline import lesson_pace

from .budget import FrameBudget, RateLimit
from .options import StreamOptions
from .view import Shown, ViewState
from .worker import FrameLoop, LatestJob


class StreamHost(Protocol):
    """What the streams ask of their session."""

    exp: Experiment
    lock: threading.RLock
    gui_lock: threading.RLock
    view: ViewState
    options: StreamOptions
    closed: bool

    def report(self, changed: Changed, shown: Shown = Shown.NOTHING,
               streaming: bool = False) -> None:
        """Show what changed (holds ``lock``)."""

    def notify(self, title: str, body: str, error: bool = False) -> None: ...
    def report_error(self, exc: BaseException) -> None: ...
    def sent(self) -> bool: ...
    def lattice_bytes(self) -> int: ...
    def check_recording(self) -> None: ...


class Streams:
    """The frame loops and jobs of one session.

    Args:
        host: The session.
        name: Tells the threads apart (the tab's client id).
        budget: The server's frame budget the streams share.
    """

    def __init__(self, host: StreamHost, name: str, budget: FrameBudget) -> None:
        self.host = host
        self.budget = budget
        options = host.options
        self.metrics_rate = RateLimit(options.metrics_rate_hz)
        """Lattice metrics measured while learning (``count``: how many so far)."""
        self.halt = threading.Event()
        """Set by Pause: the live re-learn in progress stops after its current slice; cleared by
        the next path change or re-learn asked for."""
        self.track_halt = threading.Event()
        """Set by Pause: the tracking simulation in progress stops after its current slice of
        control ticks and its partial run is dropped; cleared by Track."""
        self.relearn_latency_ms: float | None = None
        """Drag event to learned path shown, ms, of the last live re-learn."""
        self._streaming = False
        self._pace: np.ndarray | None = None
        self._pace_k = 0
        self._replay_pos = 0.0
        self._replay_last = 0.0
        self._play_last = 0.0
        self._drawn_at = 0.0
        self._dragging = False
        self._track_asked = 0
        self._held = 0
        self.simulating = False
        """A tracking simulation is running (Track pressed, its run not yet shown)."""
        self.learning = False
        """Learn was pressed and the learning stream not paused since (it may be finishing)."""

        def loop(kind: str, frame) -> FrameLoop:
            return FrameLoop(f"somik-{kind}-{name}", frame, options.frame_rate_hz,
                             host.report_error, budget.period_s, budget.slot, host.sent)

        self.learner = loop("learn", self._learn_frame)
        self.player = loop("play", self._play_frame)
        self.replayer = loop("replay", self._replay_frame)
        for frame_loop in (self.learner, self.player, self.replayer):
            budget.add(frame_loop)
        self.relearn = LatestJob(f"somik-relearn-{name}", self._relearn_job, host.report_error)
        self.tracker = LatestJob(f"somik-track-{name}", self._track_job, host.report_error)

    def pause_learning(self) -> None:
        """Stop the learning stream and a replay (never call it holding ``lock``)."""
        self.learning = False
        self.learner.pause()
        self.replayer.pause()

    def close(self) -> None:
        for worker in (self.learner, self.player, self.replayer, self.relearn, self.tracker):
            worker.close()
        for frame_loop in (self.learner, self.player, self.replayer):
            self.budget.remove(frame_loop)

    # -- learning -------------------------------------------------------------------------------

    def plan_pace(self) -> None:
        """The lesson-pace plan of the current engine, continued from its iteration (holds
        ``lock``)."""
        host = self.host
        engine = host.exp.engine
        if not host.view.lesson_pace or engine is None:
            self._pace = None
            return
        self._pace = lesson_pace(engine.schedule.phases, engine.total,
                                 host.options.lesson_phase_s, host.options.frame_rate_hz)
        self._pace_k = int(np.searchsorted(self._pace, engine.iteration, side="right"))

    def learn(self) -> None:
        """Learn from the initial lattice of the seed; while learning, restart from it; after
        Pause (or Step), continue where the lattice is."""
        host = self.host
        restart = self.learner.running
        self.pause_learning()
        with host.lock:
            host.view.shown_iteration = None
            changed = host.exp.learn(restart=restart)
            self.plan_pace()
            self.learning = True  # said at once; the stream starts next
            host.report(changed)
        self.learner.resume()

    def pause(self) -> None:
        """Stop learning where it is (before the next frame); the paused lattice is drawn and
        read out (Track can use it). A live re-learn in progress stops too (within one slice of
        the engine), and so does a tracking simulation (within one slice of control ticks): its
        partial run is dropped, the run on screen stays, and Track simulates again from the
        start."""
        host = self.host
        self.halt.set()
        self.track_halt.set()
        self.pause_learning()
        with host.lock:
            engine = host.exp.engine
            if engine is None or not 0 < engine.iteration < engine.total:
                return
            host.report(Changed.STATUS)  # the effect, at once; the readout follows
            host.view.shown_iteration = None
            host.report(host.exp.pause())

    def step(self) -> None:
        """One learning iteration (pauses a running learner first)."""
        host = self.host
        self.pause_learning()
        with host.lock:
            host.view.shown_iteration = None
            host.report(host.exp.step() | Changed.LATTICE)

    def reset(self) -> None:
        """Back to the initial lattice of the seed (a new, empty timeline)."""
        host = self.host
        self.pause_learning()
        with host.lock:
            host.view.shown_iteration = None
            host.report(host.exp.reset())

    def _stop_learning(self) -> bool:
        """Whether a learning frame of the stream stops after the engine's current slice (Pause
        or a closed tab). A frame run while the stream is paused (a test) is not stopped."""
        return self.host.closed or (self._streaming and not self.learner.running)

    def _may_draw(self) -> bool:
        """Whether this learning frame is drawn: a large lattice is drawn less often than every
        frame, so that the stream stays under ``max_stream_bytes_per_s`` (learning itself keeps
        its speed). Holds ``lock``."""
        now = time.perf_counter()
        interval = self.host.lattice_bytes() / self.host.options.max_stream_bytes_per_s
        if now - self._drawn_at < interval:
            return False
        self._drawn_at = now
        return True

    def _learn_frame(self) -> bool:
        host = self.host
        with host.lock:
            engine = host.exp.engine
            if host.closed or engine is None or engine.done:
                return False
            self._streaming = self.learner.running
            left = engine.total - engine.iteration
            if host.view.slow_steps:
                self._held += 1
                if self._held < host.options.slow_step_s * host.options.frame_rate_hz:
                    return True  # this frame holds the step on screen
                self._held = 0
                n = 1
            elif self._pace is not None:
                if self._pace_k >= len(self._pace):
                    n = left
                else:
                    n = int(self._pace[self._pace_k]) - engine.iteration
                    self._pace_k += 1
                if n <= 0:
                    return True  # lesson pace: this frame holds the picture
            else:
                n = min(host.view.speed, left)
            draw = (engine.iteration + n >= engine.total or host.view.slow_steps
                    or self._may_draw())
            measure = draw and (engine.iteration + n >= engine.total
                                or self.metrics_rate.ready(self.budget.extras_scale()))
            start = time.perf_counter()
            changed = host.exp.learn_slice(n, self._stop_learning, draw=draw, measure=measure)
            if measure:
                self.metrics_rate.spent(time.perf_counter() - start)
            done = engine.done
            if changed:
                host.report(changed, streaming=not done)
            host.check_recording()
        return not done

    # -- the recorded timeline: scrub and replay -------------------------------------------------

    def scrub_learning(self, iteration: float) -> None:
        """Show the recorded lattice in force at ``iteration`` (a number in [0, the run's
        length]): the latest kept snapshot at or before it. Pauses learning; never learns."""
        host = self.host
        with host.lock:
            engine = host.exp.engine
            total = engine.total if engine is not None else 0
        if (isinstance(iteration, bool) or not isinstance(iteration, int | float)
                or not 0 <= iteration <= total):
            raise ConfigError(
                f"learning time must be an iteration in [0, {total}], got {iteration!r}"
            )
        if self.learner.running:
            self.learning = False
            self.learner.pause()
            with host.lock:
                host.report(host.exp.read_out())
        self.replayer.pause()
        with host.lock:
            timeline = host.exp.timeline
            if timeline is None:
                return
            k = timeline.index(iteration)
            self._replay_pos = float(k)
            self._show_frame(k)

    def _show_frame(self, k: int) -> None:
        """Draw the timeline's ``k``-th frame and say which it is (holds ``lock``)."""
        host = self.host
        exp = host.exp
        frame = exp.timeline.frame(k)
        host.view.shown_iteration = frame.iteration
        host.report(Changed.STATUS, Shown.FRAME)

    def toggle_replay(self) -> None:
        """Play the recorded timeline from the Learning time on (from the start if at its end),
        or stop the replay. Never learns."""
        host = self.host
        if self.replayer.running:
            self.replayer.pause()
            with host.lock:
                host.view.replaying = False
                host.report(Changed.STATUS, Shown.REPLAYING)
            return
        self.learning = False
        self.learner.pause()
        with host.lock:
            timeline = host.exp.timeline
            if timeline is None or len(timeline) < 2:
                raise ConfigError("nothing recorded to replay yet: press Learn first")
            if host.view.shown_iteration is None or self._replay_pos >= len(timeline) - 1:
                self._replay_pos = 0.0
            self._replay_last = time.perf_counter()
            host.view.replaying = True
            host.report(Changed.STATUS, Shown.REPLAYING)
        self.replayer.resume()

    def _replay_frame(self) -> bool:
        host = self.host
        now = time.perf_counter()
        dt = min(now - self._replay_last, 0.1)
        self._replay_last = now
        with host.lock:
            timeline = host.exp.timeline
            if host.closed or timeline is None:
                return False
            last = len(timeline) - 1
            self._replay_pos = min(
                self._replay_pos + dt * host.options.replay_frames_per_s * host.view.replay_speed,
                float(last),
            )
            self._show_frame(int(self._replay_pos))
            finished = self._replay_pos >= last
            if finished:
                host.view.replaying = False
                host.report(Changed.STATUS, Shown.REPLAYING)
            host.check_recording()
        return not finished

    # -- the live re-learn ----------------------------------------------------------------------

    def drag(self, which: str, p_world: np.ndarray, released: bool = False,
             wxyz: np.ndarray | None = None) -> None:
        """Handle ``which`` was dragged to ``p_world (3,)`` (``released``: the drag ended), and
        turned to ``wxyz`` (its quaternion (w, x, y, z)); the path follows, off the event loop.
        Drag events coalesce: the latest wins."""
        try:
            p = np.asarray(p_world, dtype=float).reshape(-1).copy()
        except (TypeError, ValueError):
            self.host.notify("Path", f"a handle position must be 3 numbers (x, y, z) in m, got "
                             f"{p_world!r}", error=True)
            return
        self.halt.clear()
        self.relearn.submit((which, p, time.perf_counter(), released, wxyz))

    def relearn_later(self) -> None:
        """Re-learn the whole schedule on this thread's behalf, soon (a typed path change or
        Live re-learn turned on)."""
        self.halt.clear()
        self.relearn.submit(("relearn", None, time.perf_counter(), True, None))

    def _stop_relearn(self) -> bool:
        """Whether the live re-learn in progress stops after the engine's current slice."""
        return self.host.closed or self.halt.is_set()

    def relearn_now(self) -> None:
        """Learn the live schedule at once, read it out and show it (holds ``lock``): while
        dragging the fast schedule, its first and last frames kept; else the whole schedule,
        every frame recorded."""
        host = self.host
        if self._stop_relearn():  # Pause came first: nothing to re-learn
            return
        exp = host.exp
        host.view.shown_iteration = None
        changed = exp.relearn(
            exp.live_learning(self._dragging), keep_frames=not self._dragging,
            should_stop=self._stop_relearn,
        )
        if not host.closed:
            host.report(changed, streaming=self._dragging)

    def _relearn_job(
        self, arg: tuple[str, np.ndarray | None, float, bool, np.ndarray | None]
    ) -> None:
        host = self.host
        which, p, t0, released, wxyz = arg
        self._dragging = which != "relearn" and not released
        if which == "relearn":
            with host.lock:
                if host.closed:
                    return
                self.relearn_now()
            self.relearn_latency_ms = 1000.0 * (time.perf_counter() - t0)
            return
        assert p is not None
        with host.gui_lock:
            exp = host.exp
            try:
                path_cfg = exp.dragged(which, p, wxyz, in_plane=not host.view.mode_3d
                                       and exp.has_arm_plane())
            except SomikError as exc:
                host.notify("Path", str(exc), error=True)
                with host.lock:
                    host.report(Changed.PATH)  # put the handle back
                return
            live = exp.live_relearn
            if path_cfg == exp.config.path:
                if released and live:  # the drag ended where it was: learn fully
                    with host.lock:
                        self.relearn_now()
                return
            self.pause_learning()
            with host.lock:
                changed = exp.set_path_config(path_cfg)
                host.report(changed)
                if live:  # learn it right here
                    self.relearn_now()
        if host.exp.live_relearn:
            self.relearn_latency_ms = 1000.0 * (time.perf_counter() - t0)

    # -- tracking -------------------------------------------------------------------------------

    def track(self) -> None:
        """Simulate tracking the learned trajectory (in the background). A simulation still
        running for an earlier press stops at its next slice and this one starts from the
        beginning; Pause stops it (see :meth:`pause`)."""
        host = self.host
        self.player.pause()
        self.replayer.pause()
        self._track_asked += 1
        self.track_halt.clear()
        with host.lock:
            host.view.playing = host.view.replaying = False
            self.simulating = True
            host.report(Changed.STATUS, Shown.PLAYING | Shown.REPLAYING)
        self.tracker.submit(self._track_asked)

    def _stop_tracking(self, asked: int) -> bool:
        """Whether the simulation of Track press ``asked`` stops after its current slice."""
        return self.host.closed or self.track_halt.is_set() or asked != self._track_asked

    def _track_job(self, asked: int) -> None:
        try:
            self._simulate(asked)
        finally:
            host = self.host
            with host.lock:
                if asked == self._track_asked and self.simulating:
                    self.simulating = False
                    host.report(Changed.STATUS)

    def _simulate(self, asked: int) -> None:
        host = self.host
        with host.lock:
            if host.closed:
                return
            had = host.exp.trajectory
            try:
                trajectory = host.exp.ready_to_track()
            except Stopped:
                return
            if trajectory is not had:
                host.report(Changed.TRAJECTORY | Changed.PATH | Changed.TRACKING)
            exp = host.exp
        try:
            result = exp.simulate(trajectory, should_stop=lambda: self._stop_tracking(asked))
        except Stopped:  # Pause, a later Track or the tab closed: the partial run is dropped
            if not host.closed and asked == self._track_asked:
                with host.lock:
                    host.report(host.exp.tracking_stopped())
            return
        except SomikError as exc:
            host.notify("Track", str(exc), error=True)
            return
        with host.lock:
            if host.closed:
                return
            changed = host.exp.accept_tracking(result, trajectory)
            if changed & Changed.TRACKING and host.view.shown_iteration is not None:
                host.view.shown_iteration = None  # back to the lattice the run was tracked from
                changed |= Changed.LATTICE | Changed.TRAJECTORY
            host.report(changed)

    def toggle_play(self) -> None:
        """Play the tracking run from the timeline position, or pause it."""
        host = self.host
        if self.player.running:
            self.player.pause()
            with host.lock:
                host.view.playing = False
                host.report(Changed.STATUS, Shown.PLAYING)
            return
        with host.lock:
            result = host.exp.result
            if result is None:
                raise ConfigError("nothing to play yet: press Track first")
            if host.view.play_t >= float(result.t[-1]):
                host.view.play_t = 0.0
            self._play_last = time.perf_counter()
            host.view.playing = True
            host.report(Changed.STATUS, Shown.PLAYING)
        self.player.resume()

    def _play_frame(self) -> bool:
        host = self.host
        now = time.perf_counter()
        dt = min(now - self._play_last, 0.1)
        self._play_last = now
        with host.lock:
            result = host.exp.result
            if host.closed or result is None:
                return False
            view = host.view
            end = float(result.t[-1])
            view.play_t += dt * view.play_speed
            finished = False
            if view.play_t >= end:
                if view.loop:
                    view.play_t = 0.0
                else:
                    view.play_t = end
                    finished = True
            if finished:
                view.playing = False
                host.report(Changed.STATUS, Shown.PLAY_TIME | Shown.PLAYING)
            else:
                host.report(Changed.NOTHING, Shown.PLAY_TIME, streaming=True)
            host.check_recording()
        return not finished

    def scrub(self, t: float) -> None:
        """Show the tracking run at time ``t`` (s), a number in [0, end of the run]."""
        host = self.host
        with host.lock:
            result = host.exp.result
            end_s = float(result.t[-1]) if result is not None else float("inf")
            if isinstance(t, bool) or not isinstance(t, int | float) or not 0.0 <= t <= end_s:
                raise ConfigError(f"time must be a number of seconds in [0, {end_s:g}], got {t!r}")
            if result is None:
                return
            t = float(t)
            if abs(t - host.view.play_t) < 1e-9:
                return
            host.view.play_t = t
            self._play_last = time.perf_counter()
            host.report(Changed.NOTHING if self.player.running else Changed.STATUS,
                        Shown.PLAY_TIME)
