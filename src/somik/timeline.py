"""A learning run's timeline: snapshots kept at log-spaced iterations, to replay and explain it.

The paper's Table 1 changes the most in its first thousand iterations (the lattice collapses in
the first hundred, then unfolds while the neighbourhood narrows) and little in the last ten
thousand. A :class:`Timeline` drives a :class:`~somik.som.SomEngine` (``advance``, ``run``) and
keeps the engine's own :class:`~somik.som.Snapshot` at iterations spaced evenly in
``log(1 + t)`` (:func:`log_iterations`), so that iterations 0-1000 (Table 1's first three
rows) get as many frames as all the rest. Scrubbing (:meth:`Timeline.at`) returns a kept snapshot
and never steps the engine; stepping the engine in pieces does not change what it learns, so a
kept snapshot is bit-equal to a fresh engine stepped to that iteration.

Memory is bounded: at most ``max_frames`` snapshots and at most ``max_bytes`` of their arrays
(a snapshot of a 10 x 10 lattice of a 4-joint arm is about 8 kB, so the default 400 frames take
about 3 MB; a 100 x 100 lattice gets fewer frames, as many as fit in ``max_bytes``). The kept
snapshots carry no metrics history (the timeline's own :meth:`Timeline.errors` replaces it).

Metrics of kept frames: on a small lattice every kept snapshot measures its own quantisation
and topographic error and dead units (the paper's 10 x 10 lattice: 400 samples x 100
neurons). On a large one (more than ``measure_pairs`` sample-neuron pairs; 100 x 100: 40,000
samples x 10,000 neurons, ten thousand times the work, and half the planned frames fall in the
first thousand iterations) a kept snapshot is taken without measuring: it carries the values
measured last (by the engine's history row, every 500 iterations, or by a frame the stream
drew, at most ``metrics_rate_hz`` a second) and its ``measured_at`` says at which iteration,
which the page shows next to them. They are not measured when the frame is shown instead,
because measuring needs the neurons' internal state (the model's weights), which a snapshot
does not keep: keeping it would take a third or more bytes per frame, so fewer frames. Metrics
do not feed learning, so the lattices are the same to the bit either way; :meth:`Timeline.errors`
lists each measurement once, at the iteration it was made.

:func:`lesson_pace` plans a stream at *lesson pace*: every phase of the schedule gets the same
screen time, so the iterations per frame grow with the phases' lengths.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from somik.config import Phase, check_schedule
from somik.errors import SomikError
from somik.som import Snapshot, SomEngine


def _log_spaced(a: int, b: int, n: int) -> np.ndarray:
    """About ``n`` distinct whole iterations in ``[a, b]``, evenly spaced in ``log(1 + t)``
    where that spacing exceeds one iteration and every iteration below (always ``a`` and
    ``b``). Returns (m,) int64 increasing, m <= n."""

    def points(raw: int) -> np.ndarray:
        u = np.linspace(math.log1p(a), math.log1p(b), raw)
        t = np.rint(np.expm1(u)).astype(np.int64)
        t[0], t[-1] = a, b
        return np.unique(np.clip(t, a, b))

    if b - a + 1 <= n:
        return np.arange(a, b + 1, dtype=np.int64)
    lo, hi = n, 64 * n  # the most raw points whose distinct iterations are at most n
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if len(points(mid)) <= n else (lo, mid - 1)
    return points(max(lo, 2))


def log_iterations(total: int, frames: int, early: int = 1000) -> np.ndarray:
    """Iterations ``0 .. total`` at which to keep a snapshot: about ``frames`` of them, half in
    ``0 .. early`` and half in ``early .. total`` (a run no longer than ``2 * early``: all in
    one), each half evenly spaced in ``log(1 + t)`` (see :func:`_log_spaced`; early on every
    iteration). Always holds 0 and ``total``.

    Returns:
        (F,) int64, strictly increasing, F <= ``frames``.
    """
    for name, value, least in (("total", total, 1), ("frames", frames, 2), ("early", early, 1)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < least:
            raise SomikError(f"a timeline needs {name} >= {least}, got {value!r}")
    if total <= 2 * early:
        return _log_spaced(0, int(total), int(frames))
    first = _log_spaced(0, int(early), int(frames) // 2)
    rest = _log_spaced(int(early), int(total), int(frames) - len(first) + 1)
    return np.union1d(first, rest)


def snapshot_bytes(snapshot: Snapshot) -> int:
    """Bytes of the arrays a kept snapshot holds (its history dropped)."""
    nbytes = snapshot.q.nbytes + snapshot.p_wrist.nbytes + snapshot.p_tip.nbytes
    nbytes += snapshot.neighbourhood.nbytes
    if snapshot.p_world_target is not None:
        nbytes += snapshot.p_world_target.nbytes
    return int(nbytes)


class Timeline:
    """Snapshots of one learning run at log-spaced iterations (see the module docstring).

    Args:
        engine: The run to record (its ``total`` sets the spacing; its current snapshot is kept
            at once if it sits on a planned iteration, e.g. 0).
        max_frames: Most snapshots kept.
        max_bytes: Most bytes of snapshot arrays kept; a large lattice gets fewer frames.
        should_stop: Asked while the first snapshot is measured (see
            :meth:`SomEngine.snapshot`: it is long on a large lattice).
        measure_pairs: Most evaluation-sample x neuron pairs (times the model's step cost)
            of a lattice whose kept snapshots measure their own metrics (a larger one keeps
            the last measured ones, see the module docstring); the default 2^22 measures
            every frame up to about 30 x 30 neurons.
    """

    def __init__(
        self, engine: SomEngine, max_frames: int = 400, max_bytes: float = 64e6,
        should_stop: Callable[[], bool] | None = None, measure_pairs: float = 2.0**22,
    ) -> None:
        if isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 2:
            raise SomikError(f"a timeline keeps at least 2 frames, got max_frames={max_frames!r}")
        if not max_bytes > 0:
            raise SomikError(f"a timeline needs max_bytes > 0, got {max_bytes!r}")
        self.engine = engine
        self.total = int(engine.total)
        first = engine.snapshot(should_stop=should_stop)
        per_frame = max(snapshot_bytes(first), 1)
        frames = int(max(2, min(max_frames, max_bytes // per_frame)))
        self.planned = log_iterations(self.total, frames)
        """Iterations at which a snapshot is kept, (F,) int64."""
        self.max_bytes = float(max_bytes)
        pairs = engine.eval_samples * first.rows * first.cols * engine.model.step_cost
        self.measures_frames = bool(pairs <= measure_pairs)
        """Whether each kept snapshot measures its own metrics (a small lattice)."""
        self._frames: list[Snapshot] = []
        self._iterations: list[int] = []
        self.observe(first)

    # -- recording -----------------------------------------------------------------------------

    def observe(self, snapshot: Snapshot) -> bool:
        """Keep ``snapshot`` if it is at a planned iteration not kept yet; True if kept."""
        t = int(snapshot.iteration)
        k = int(np.searchsorted(self.planned, t))
        if k >= len(self.planned) or self.planned[k] != t:
            return False
        if self._iterations and t <= self._iterations[-1]:
            return False
        self._frames.append(dataclasses.replace(snapshot, history=np.zeros((0, 4))))
        self._iterations.append(t)
        return True

    def advance(
        self, n: int, should_stop: Callable[[], bool] | None = None, snapshot: bool = True
    ) -> Snapshot | None:
        """Step the engine ``n`` iterations (at most to its end), stopping at each planned
        iteration on the way to keep its snapshot; returns the last snapshot. With
        ``should_stop``, end early where the engine does (see :meth:`SomEngine.step`). With
        ``snapshot=False`` only the planned iterations take a snapshot, and None is returned
        unless the last step ended on one (a stream that draws only some frames). A planned
        snapshot measures its metrics only if :attr:`measures_frames`; the returned one
        (``snapshot=True``) always does."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise SomikError(f"advance needs a number of iterations >= 0, got {n!r}")
        engine = self.engine
        target = min(self.total, engine.iteration + int(n))
        if engine.iteration >= target:
            return engine.snapshot() if snapshot else None
        while True:
            now = engine.iteration
            k = int(np.searchsorted(self.planned, now, side="right"))
            stop = min(target, int(self.planned[k])) if k < len(self.planned) else target
            planned = k < len(self.planned) and stop == int(self.planned[k])
            measure = self.measures_frames or (snapshot and stop == target)
            taken = engine.step(
                stop - now, should_stop, snapshot=snapshot or planned, metrics=measure
            )
            if taken is not None:
                self.observe(taken)
            if engine.iteration >= target or engine.iteration < stop:
                return taken

    def run(self, should_stop: Callable[[], bool] | None = None) -> Snapshot:
        """Learn to the end (or until ``should_stop``), keeping the planned snapshots; the last
        snapshot."""
        return self.advance(self.total - self.engine.iteration, should_stop)

    # -- reading -------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._frames)

    @property
    def iterations(self) -> np.ndarray:
        """Iterations of the kept snapshots so far, (K,) int64, increasing."""
        return np.asarray(self._iterations, dtype=np.int64)

    @property
    def last(self) -> int:
        """The latest iteration kept."""
        return self._iterations[-1]

    @property
    def nbytes(self) -> int:
        """Bytes of snapshot arrays kept (at most ``max_bytes``, give or take one frame)."""
        return sum(snapshot_bytes(f) for f in self._frames)

    def index(self, iteration: float) -> int:
        """Index of the kept snapshot in force at ``iteration``: the latest at or before it
        (the first if ``iteration`` is before every kept one)."""
        k = int(np.searchsorted(self.iterations, iteration, side="right")) - 1
        return min(max(k, 0), len(self._frames) - 1)

    def frame(self, k: int) -> Snapshot:
        """The ``k``-th kept snapshot."""
        return self._frames[k]

    def at(self, iteration: float) -> Snapshot:
        """The kept snapshot in force at ``iteration`` (see :meth:`index`); never steps."""
        return self._frames[self.index(iteration)]

    def errors(self, upto: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(iteration, quantisation error (m), topographic error)`` of the kept snapshots (up
        to ``upto`` iterations, default all), each (M,), M <= K: each measurement once, at the
        iteration it was measured (a frame kept unmeasured repeats the last one, see the module
        docstring), none that was never measured."""
        frames = self._frames if upto is None else self._frames[: self.index(upto) + 1]
        seen: dict[int, tuple[float, float]] = {}
        for f in frames:
            if math.isfinite(f.quantisation_error):
                seen.setdefault(f.metrics_iteration, (f.quantisation_error, f.topographic_error))
        at = sorted(seen)
        return (
            np.array(at, dtype=float),
            np.array([seen[t][0] for t in at], dtype=float),
            np.array([seen[t][1] for t in at], dtype=float),
        )


def lesson_pace(
    phases: tuple[Phase, ...], total: int, phase_s: float, frame_rate_hz: float
) -> np.ndarray:
    """The iteration a stream at lesson pace reaches at the end of each frame.

    Each phase of the schedule (cut at ``total``; the last phase runs to ``total``) gets
    ``ceil(phase_s * frame_rate_hz)`` frames, its iterations spread evenly over them: a phase
    of 100 iterations takes as long on screen as one of 10^4, so the iterations per frame grow
    with the phases' lengths (a frame that reaches no new iteration holds the picture).

    Returns:
        (F,) int64, non-decreasing, ending at ``total``.
    """
    phases = check_schedule(tuple(phases))
    if isinstance(total, bool) or not isinstance(total, int | np.integer) or total < 1:
        raise SomikError(f"lesson pace needs a run of at least 1 iteration, got {total!r}")
    if not (phase_s > 0 and frame_rate_hz > 0 and math.isfinite(phase_s * frame_rate_hz)):
        raise SomikError(
            f"lesson pace needs a phase time and frame rate > 0, got {phase_s!r}, "
            f"{frame_rate_hz!r}"
        )
    per_phase = max(1, math.ceil(phase_s * frame_rate_hz))
    ends: list[np.ndarray] = []
    start = 0
    for i, phase in enumerate(phases):
        stop = total if i == len(phases) - 1 else min(phase.until, total)
        if stop <= start:
            continue
        k = np.arange(1, per_phase + 1)
        ends.append(start + np.rint((stop - start) * k / per_phase).astype(np.int64))
        start = stop
        if start >= total:
            break
    return np.concatenate(ends)
