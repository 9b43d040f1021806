"""How often every long computation asks whether to stop (for Pause and a closed tab).

Every long computation a tab can start takes a ``should_stop`` callback and asks it between
slices of its work; the target is at least one ask every 100 ms of the computation's own work,
so that Pause takes effect and a closed tab's work ends within a second. This area runs each
computation at the largest size a tab can ask for with a ``should_stop`` that notes the time of
every call (wall clock and the thread's processor time, :func:`time.thread_time`) and says go
on, and prints the longest stretch without an ask: from the start to the first ask, between
two asks, and from the last ask to the end, with the place in the code each stretch ends at.
The processor time is the one to hold to the target (on a shared machine the wall clock adds
other processes' work); the load average is printed with every row.

A run whose whole length is long is stopped (its ``should_stop`` says stop after enough asks
to cover its start and its middle), and its end is measured on a run of the same size to the
end with fewer iterations (the end of a learning run, a readout, the metrics of a tracking run
do not depend on how many iterations came before). The computations:

- Learn's stream on a 100 x 100 lattice of 10^7 iterations (the most allowed), frames of 1000
  iterations (the most per frame) each with the snapshot and metrics a drawn frame takes;
- a live re-learn of the same lattice: the whole schedule (a typed change or a release) and the
  ``fast`` schedule a drag learns, to the end;
- the refined readout of a 100 x 100 lattice with 100,000 samples (the most allowed; its lookup
  alone is too long to run to the end), and its end on the default 10 x 10 lattice with the
  same samples and one refinement step (the end of a readout depends on its samples, not its
  lattice);
- Track of 10^6 control ticks (the most simulated: 10 s at 100 kHz);
- one Tune trial on the 100 x 100 lattice (started, and one of the ``fast`` schedule to the end);
- the pose model learning panda's tool pose on a 100 x 100 lattice (example-robot-data).

Then "a closed tab stops within 1 s", directly: Learn and Track started in a thread, the stop
flag set at a random moment, the time until the call returns (the most over a few tries).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from somik import errors
from somik.config import (
    MAX_ITERATIONS,
    LearningConfig,
    ReadoutConfig,
    SomikConfig,
    TrackingConfig,
)
from somik.errors import Stopped
from somik.path import PtpPath
from somik.readout import read_out
from somik.robot import load_chain
from somik.schedule import PRESETS
from somik.som import SomEngine
from somik.timeline import Timeline
from somik.tracking import MAX_TICKS, simulate

TARGET_MS = 100.0
"""Longest stretch without an ask allowed, ms of the computation's own work."""

CLOSE_TARGET_S = 1.0
"""Longest time allowed from a closed tab to the end of its work, s."""

FRAME_ITERATIONS = 1000
"""The most iterations a learning frame of the stream takes (the GUI's speed slider)."""

SIDE = 100
"""The largest lattice a tab can ask for (10^4 neurons: 100 x 100)."""

_RELAY = errors.stop_if_asked.__code__
"""What relays an ask (``stop_if_asked``): the place named is its caller's."""


@dataclass
class Asks:
    """A ``should_stop`` that notes when (and from where) it is asked; it says stop once it has
    been asked ``stop_after`` times (never with None). Call :meth:`begin` and :meth:`end` on
    the computation's thread around the run.

    Attributes:
        asked: how many times it was asked.
        wall, cpu: the wall-clock and thread processor times (s) of the start, each ask and
            the end; ``where`` the place of each (``module.function:line``, ``start``, ``end``).
    """

    stop_after: int | None = None
    asked: int = 0
    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    where: list[str] = field(default_factory=list)

    def begin(self) -> None:
        self.asked = 0
        self.wall[:], self.cpu[:], self.where[:] = [], [], []
        self._note("start")

    def end(self) -> None:
        self._note("end")

    def _note(self, where: str) -> None:
        self.wall.append(time.perf_counter())
        self.cpu.append(time.thread_time())
        self.where.append(where)

    def __call__(self) -> bool:
        frame = sys._getframe(1)
        while frame.f_back is not None and (
            frame.f_code is _RELAY or frame.f_code.co_name == "<lambda>"
        ):
            frame = frame.f_back
        module = str(frame.f_globals.get("__name__", "")).removeprefix("somik.")
        self._note(f"{module}.{frame.f_code.co_name}:{frame.f_lineno}")
        self.asked += 1
        return self.stop_after is not None and self.asked >= self.stop_after


@dataclass(frozen=True)
class Stretch:
    """The longest stretch of one kind, ms, and where it began and ended (``module.function:line``
    of the ask, or ``start``, ``end``)."""

    wall_ms: float
    cpu_ms: float
    since: str
    until: str


@dataclass(frozen=True)
class Stretches:
    """What one run measured: its asks, its length, and the longest stretch from the start to
    the first ask, between two asks, and from the last ask to the end (None where the run has
    none of that kind); ``load`` the 1-minute load average at its end."""

    asks: int
    wall_s: float
    cpu_s: float
    first: Stretch | None
    between: Stretch | None
    last: Stretch | None
    load: float

    def worst(self) -> Stretch:
        """The stretch of the most CPU time of the three kinds."""
        return max((s for s in (self.first, self.between, self.last) if s is not None),
                   key=lambda s: s.cpu_ms)


def stretches(asks: Asks, to_the_end: bool) -> Stretches:
    """The stretches of a finished run (``to_the_end``: it was not stopped, so its last
    stretch is its tail; a stopped run's last stretch is the time it took to stop)."""
    wall, cpu = np.diff(asks.wall) * 1e3, np.diff(asks.cpu) * 1e3
    n = len(wall)

    def longest(lo: int, hi: int) -> Stretch | None:
        if hi <= lo:
            return None
        k = lo + int(np.argmax(cpu[lo:hi]))
        return Stretch(float(np.max(wall[lo:hi])), float(cpu[k]), asks.where[k],
                       asks.where[k + 1])

    return Stretches(
        asks=asks.asked,
        wall_s=asks.wall[-1] - asks.wall[0],
        cpu_s=asks.cpu[-1] - asks.cpu[0],
        first=longest(0, 1) if n > 1 else None,
        between=longest(1, n - 1),
        last=longest(n - 1, n) if n > 1 and to_the_end else None,
        load=os.getloadavg()[0],
    )


def record(work: Callable[[Callable[[], bool]], object], stop_after: int | None = None) -> Asks:
    """Run ``work(should_stop)`` on this thread with an :class:`Asks` that says stop after
    ``stop_after`` asks (None: run to the end) and return it."""
    asks = Asks(stop_after)
    asks.begin()
    with contextlib.suppress(Stopped):
        work(asks)
    asks.end()
    return asks


def measure(work: Callable[[Callable[[], bool]], object], stop_after: int | None) -> Stretches:
    """The stretches of ``work`` run by :func:`record`."""
    asks = record(work, stop_after)
    stopped = stop_after is not None and asks.asked >= stop_after
    return stretches(asks, to_the_end=not stopped)


# --------------------------------------------------------------------------------------------
# The computations, as a tab runs them


@dataclass(frozen=True)
class Scenario:
    """The paper's arm and path, and the largest lattice."""

    config: SomikConfig
    chain: object
    path: PtpPath

    @staticmethod
    def load() -> Scenario:
        config = SomikConfig()
        return Scenario(config, load_chain(), PtpPath.from_config(config.path))

    def learning(self, iterations: int = MAX_ITERATIONS, preset: str = "paper",
                 side: int = SIDE) -> LearningConfig:
        """The lattice ``side x side`` with ``preset``'s schedule, run for ``iterations``."""
        schedule = PRESETS[preset].phases
        return dataclasses.replace(self.config.learning, rows=side, cols=side,
                                   iterations=iterations, schedule=schedule)


def stream_learn(chain: object, path: PtpPath, learning: LearningConfig
                 ) -> Callable[[Callable[[], bool]], object]:
    """Learn's stream: a new engine and timeline, then frames of :data:`FRAME_ITERATIONS`,
    each with the snapshot and metrics of a drawn frame (the tab asks between frames too)."""

    def between_frames(should_stop: Callable[[], bool]) -> None:
        engine = SomEngine(chain, path, learning)
        timeline = Timeline(engine, should_stop=should_stop)
        while not engine.done and not should_stop():
            timeline.advance(FRAME_ITERATIONS, should_stop, snapshot=False)
            engine.snapshot(metrics=True, should_stop=should_stop)

    return between_frames


def relearn(chain: object, path: PtpPath, learning: LearningConfig, dragging: bool
            ) -> Callable[[Callable[[], bool]], object]:
    """A live re-learn: a new engine, then the whole run (with its timeline, or while dragging
    the engine's fast path)."""

    def work(should_stop: Callable[[], bool]) -> None:
        engine = SomEngine(chain, path, learning)
        timeline = Timeline(engine, should_stop=should_stop)
        if dragging:
            timeline.observe(engine.run(should_stop=should_stop))
        else:
            timeline.run(should_stop=should_stop)

    return work


def max_ticks_tracking(tracking: TrackingConfig, ticks: int = MAX_TICKS) -> TrackingConfig:
    """``tracking`` at 100 kHz, the path (four fifths) and the hold together ``ticks`` control
    ticks."""
    rate = 100_000.0
    total_s = (ticks - 1) / rate
    return dataclasses.replace(tracking, rate_hz=rate, duration_s=0.8 * total_s,
                               settle_s=total_s - 0.8 * total_s)


def tune_trial(scenario: Scenario, learning: LearningConfig, seeds: int
               ) -> Callable[[Callable[[], bool]], object]:
    """One Tune trial of the tab's configuration with ``learning`` (the study opened first, as
    the Tune panel does)."""
    from somik import tune
    from somik.arms import ArmSetup

    config = dataclasses.replace(scenario.config, learning=learning)
    settings = tune.TuneConfig(trials=1, seeds=seeds)

    def work(should_stop: Callable[[], bool]) -> None:
        study = tune.open_study(config, settings, tune.open_storage(None), "tab", "this tab")
        setup = ArmSetup.for_chain(scenario.chain, config)
        tune.search(study, config, settings, should_stop, None, setup)

    return work


def panda() -> tuple[object, PtpPath, LearningConfig] | None:
    """panda's chain, its default path and learning configuration (the pose model), or None
    without example-robot-data."""
    from somik.arms import ArmSetup, robots_data_root, with_robot

    if robots_data_root() is None:
        return None
    setup = ArmSetup.load(with_robot(SomikConfig(), name="panda"))
    return setup.chain, setup.path, setup.config.learning


@dataclass(frozen=True)
class Case:
    """One computation: a label, its work, and how many asks its stopped run covers (None:
    the run goes to the end)."""

    label: str
    work: Callable[[Callable[[], bool]], object]
    stop_after: int | None = None


@dataclass(frozen=True)
class Sizes:
    """How large the runs are: the lattice side, readout samples, tracking ticks, the asks a
    stopped run covers, and the fraction of the ``fast`` schedule the pose model learns."""

    side: int = SIDE
    samples: int = 100_000
    ticks: int = MAX_TICKS
    asks: int = 120
    pose_fraction: float = 1.0

    @staticmethod
    def of(quick: bool) -> Sizes:
        """The sizes of a full run (the largest a tab can ask for) or a quick one."""
        if quick:
            return Sizes(samples=20_000, ticks=100_000, asks=30, pose_fraction=0.1)
        return Sizes()


WARM_UP = Sizes(side=4, samples=100, ticks=3000, asks=3, pose_fraction=0.05)
"""The sizes of the run that compiles (or loads) every kernel before the measured runs."""


def cases(sizes: Sizes) -> list[Case]:
    """The computations measured."""
    sc = Scenario.load()
    side, asks = sizes.side, sizes.asks
    big = sc.learning(side=side)
    short = sc.learning(PRESETS["fast"].phases[-1].until, "fast", side)
    snapshot = SomEngine(sc.chain, sc.path, short).run()
    readout = dataclasses.replace(sc.config.readout, samples=sizes.samples)
    one_step = dataclasses.replace(readout, refine_steps=1)  # the end of a readout: its
    small = SomEngine(sc.chain, sc.path, sc.config.learning).run()  # samples, not its lattice
    trajectory = default_trajectory(sc)
    tracking = max_ticks_tracking(sc.config.tracking, sizes.ticks)
    line = np.array([sc.config.path.start, sc.config.path.end])
    n = f"{side}x{side}"

    def track(should_stop: Callable[[], bool]) -> None:
        simulate(sc.chain, trajectory, tracking, sc.config.motors, p_world_line=line,
                 should_stop=should_stop)

    out = [
        Case(f"Learn {n}, 10^7 iterations, 1000 a frame (stopped)",
             stream_learn(sc.chain, sc.path, big), asks),
        Case(f"Learn {n}, fast schedule, 1000 a frame, to the end",
             stream_learn(sc.chain, sc.path, short)),
        Case(f"live re-learn {n}, 10^7 iterations (stopped)",
             relearn(sc.chain, sc.path, big, dragging=False), asks),
        Case(f"live re-learn {n} while dragging (fast schedule), to the end",
             relearn(sc.chain, sc.path, short, dragging=True)),
        Case(f"refined readout {n}, {readout.samples} samples (stopped)",
             lambda stop: read_out(snapshot, sc.chain, sc.path, readout, should_stop=stop),
             asks),
        Case(f"refined readout 10x10, {readout.samples} samples, 1 step, to the end",
             lambda stop: read_out(small, sc.chain, sc.path, one_step, should_stop=stop)),
        Case(f"Track {sizes.ticks} ticks (stopped)", track, asks),
        Case(f"Track {sizes.ticks} ticks, to the end", track),
        Case(f"Tune trial {n}, 10^7 iterations (stopped)", tune_trial(sc, big, 3), asks),
        Case(f"Tune trial {n}, fast schedule, 1 seed, to the end", tune_trial(sc, short, 1)),
    ]
    arm = panda()
    if arm is not None:
        chain, path, learning = arm
        fast = PRESETS["fast"].phases
        pose_big = dataclasses.replace(learning, rows=side, cols=side,
                                       iterations=MAX_ITERATIONS)
        pose_short = dataclasses.replace(
            learning, rows=side, cols=side, schedule=fast,
            iterations=max(1, int(fast[-1].until * sizes.pose_fraction)))
        out += [
            Case(f"Learn panda (pose model) {n}, 10^7 iterations (stopped)",
                 stream_learn(chain, path, pose_big), asks),
            Case(f"re-learn panda (pose model) {n}, {pose_short.iterations} iterations, to the "
                 "end", relearn(chain, path, pose_short, dragging=True)),
        ]
    return out


def default_trajectory(sc: Scenario) -> object:
    """The refined readout of the default run (what Track tracks)."""
    snapshot = SomEngine(sc.chain, sc.path, sc.config.learning).run()
    return read_out(snapshot, sc.chain, sc.path, ReadoutConfig())


# --------------------------------------------------------------------------------------------
# A closed tab


def time_to_stop(work: Callable[[Callable[[], bool]], object], after_s: float) -> float:
    """Run ``work`` in a thread, close its tab (set the flag its ``should_stop`` reads) after
    ``after_s`` and return the seconds from then until ``work`` returned."""
    closed = threading.Event()

    def run() -> None:
        with contextlib.suppress(Stopped):
            work(closed.is_set)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(after_s)
    closed.set()
    t0 = time.perf_counter()
    thread.join()
    return time.perf_counter() - t0


# --------------------------------------------------------------------------------------------
# Printing


def _cell(s: Stretch | None) -> str:
    return f"{'-':>15s}" if s is None else f"{s.wall_ms:7.1f} /{s.cpu_ms:7.1f}"


def print_table(rows: list[tuple[str, Stretches]]) -> None:
    """The stretches as a table (wall / CPU ms) and where the longest of each run ends."""
    print("longest stretch without an ask, ms: wall clock / thread CPU (target: CPU <= "
          f"{TARGET_MS:.0f} ms)")
    print(f"  {'computation':66s} {'asks':>6s} {'start -> 1st ask':>16s} "
          f"{'between asks':>16s} {'last ask -> end':>16s} {'load':>5s}")
    for label, st in rows:
        print(f"  {label:66s} {st.asks:6d} {_cell(st.first):>16s} {_cell(st.between):>16s} "
              f"{_cell(st.last):>16s} {st.load:5.1f}")
    print("  where each run's longest (CPU) stretch ends, and its verdict:")
    for label, st in rows:
        worst = st.worst()
        verdict = "met" if worst.cpu_ms <= TARGET_MS else "NOT met"
        print(f"  {label:66s} {worst.cpu_ms:7.1f} ms CPU, {worst.since} -> {worst.until}: "
              f"{verdict}")


def run(quick: bool = False, sizes: Sizes | None = None, tries: int | None = None
        ) -> dict[str, float]:
    """Print and return the figures (``quick``: fewer asks, 20,000 readout samples, 10^5
    tracking ticks, fewer tries; ``sizes`` and ``tries``: set them, for a test)."""
    sizes = Sizes.of(quick) if sizes is None else sizes
    tries = (2 if quick else 4) if tries is None else tries
    for case in cases(WARM_UP):  # compile or load every kernel first
        measure(case.work, case.stop_after)
    figures: dict[str, float] = {}
    rows = []
    for k, case in enumerate(cases(sizes)):
        st = measure(case.work, case.stop_after)
        rows.append((case.label, st))
        for kind in ("first", "between", "last"):
            s = getattr(st, kind)
            if s is not None:
                figures[f"{k}_{kind}_wall_ms"] = s.wall_ms
                figures[f"{k}_{kind}_cpu_ms"] = s.cpu_ms
        figures[f"{k}_asks"] = float(st.asks)
        figures[f"{k}_load"] = st.load
        print(f"  measured: {case.label} ({st.wall_s:.1f} s, {st.asks} asks)", flush=True)
    print_table(rows)

    sc = Scenario.load()
    rng = np.random.default_rng(0)
    trajectory = default_trajectory(sc)
    tracking = max_ticks_tracking(sc.config.tracking, sizes.ticks)
    big = sc.learning(side=sizes.side)
    n = f"{sizes.side}x{sizes.side}"
    closing = {
        f"Learn {n}, 10^7 iterations": stream_learn(sc.chain, sc.path, big),
        f"live re-learn {n}, 10^7 iterations": relearn(sc.chain, sc.path, big, dragging=False),
        f"Track {sizes.ticks} ticks": lambda stop: simulate(
            sc.chain, trajectory, tracking, sc.config.motors, should_stop=stop),
    }
    print(f"a closed tab: seconds from the stop flag (set 0.05-2 s after the start) to the end "
          f"of the call, the most of {tries} tries (target <= {CLOSE_TARGET_S:g} s):")
    for name, work in closing.items():
        times = [time_to_stop(work, float(rng.uniform(0.05, 2.0))) for _ in range(tries)]
        worst = max(times)
        figures[f"close {name} s"] = worst
        verdict = "met" if worst <= CLOSE_TARGET_S else "NOT met"
        print(f"  {name:40s} {worst:6.3f} s (median {np.median(times):.3f} s), load "
              f"{os.getloadavg()[0]:.1f}: {verdict}")
    return figures


def main() -> None:
    """Print the figures."""
    run()


if __name__ == "__main__":
    main()
