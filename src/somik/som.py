"""The self-organising map that learns inverse kinematics along a PTP path (the paper's 2.1, 3.1).

A ``rows x cols`` lattice of neurons; each neuron holds joint angles, and its *weight* (what
competes, eq. (9)) is a point the arm reaches with them. What a neuron holds, what its weight is
and how it learns is the arm model's (:mod:`somik.models`, chosen by
:meth:`somik.arms.ArmSetup.model`): for an arm of the paper's type the planar angles (shoulder,
elbow, wrist) and the wrist point in the arm plane, eq. (8) with a = 1, the waist facing each
path point; for any other chain every joint and the tool point in the world. Every iteration
draws a path point; the best-matching unit (BMU) and its lattice neighbourhood move their weight
toward it by alpha(t) (eq. (4)) and, where the model has one, their orientation toward the
path's (the paper's eq. (10)). The engine draws the samples, keeps the schedule, the slices,
the metrics and the snapshots; it never asks the arm's type. docs/algorithm.md explains each
step.

Lattice order: ``q`` and the positions have shape ``(rows, cols, ...)``; neuron ``(i, j)`` has
the flat index ``i * cols + j``.

:class:`SomEngine` is steppable (``step(n)`` from one worker thread, ``snapshot()`` from any
thread; snapshots are copies) and has a one-call fast path (``run()``; :func:`learn`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from somik import _kernels
from somik.arms import ArmSetup
from somik.config import LearningConfig
from somik.errors import SomikError
from somik.lattice_measure import LatticeMeasure
from somik.models import ArmModel, Targets
from somik.path import PtpPath
from somik.robot import Chain
from somik.schedule import Schedule

PAPER_LATTICE_SIDE = 10
"""The paper's lattice is 10 x 10: the ``scaled`` reading of N(t) measures on that lattice."""

_SLICE_WORK = 1 << 17
"""Most neuron-iterations (iterations x neurons) learnt in one slice of :meth:`SomEngine.step`:
13 iterations of a 100 x 100 lattice, 1310 of a 10 x 10 one: the same work in every slice,
whatever the lattice's size, small enough that a caller can pause or stop between slices within
a frame or so (``somik bench --only stops`` measures how long). A model whose step costs more
per neuron (:attr:`~somik.models.base.ArmModel.step_cost`: the point model's 4 for a 7-joint
arm) learns that many times fewer per slice. Results do not depend on the slicing (the
generator's stream is the same in pieces)."""

_PLAN_CHUNK = 4096
"""Iterations whose path samples are drawn and made into the model's targets at once (the
slices of a big lattice are a few iterations each, and making a few targets at a time cost
more than learning them). The generator's stream is the same in chunks."""

@dataclass(frozen=True, eq=False)
class Snapshot:
    """The lattice after ``iteration`` learning iterations (arrays are copies, read-only).

    Attributes:
        iteration: iterations done so far; ``total`` the run's length.
        alpha, radius: schedule values alpha(t) and N(t) of the last iteration done (of
            iteration 0 before any); N(t) as the schedule gives it (by default the region's
            width; ``learning.neighbourhood_n``, :func:`neighbourhood_radius`).
        q: (rows, cols, n) full joint vectors, rad (planar arms: the waist faces the path, see
            docs/algorithm.md).
        p_wrist: (rows, cols, 3) world position of the wrist (the last joint's axis), m.
        p_tip: (rows, cols, 3) world position of the tool tip, m.
        bmu: (row, col) of the last iteration's best-matching unit; None before any.
        neighbourhood: (rows, cols) bool, the neurons the last iteration moved.
        p_world_target: (3,) the last iteration's path point (tip target), m; None before any.
        quantisation_error: mean tip distance, m, of ``eval_samples`` evenly spaced path points
            to the tip of their BMU (the BMU chosen as in learning).
        topographic_error: fraction of those samples whose first and second BMU are not
            8-neighbours on the lattice.
        dead_units: neurons with no share of the path (``path_share`` 0): the BMU of none of
            those samples nor of any point between two of them (:mod:`somik.shares`), so the
            count does not change with the number of samples.
        history: (H, 4) rows ``(iteration, quantisation_error, topographic_error, dead_units)``
            sampled every ``history_every`` iterations (and at 0 and at the end;
            :func:`history_every_for`: every 500 up to 20 x 20).
        model: the arm model that learned the lattice (:func:`somik.readout.read_out` reads
            it out with the same one); None for a lattice made by hand.
        path_share: (rows, cols) the fraction of the path parameter s on which each neuron is
            the BMU, summing to 1 (the segments between the evaluation samples, exactly:
            :func:`somik.shares.path_shares`); None for a lattice made by hand.
        measured_at: the iteration at which ``quantisation_error``, ``topographic_error`` and
            ``dead_units`` were measured (a snapshot taken with ``metrics=False`` carries the
            last ones measured, see :meth:`SomEngine.snapshot`); None: at ``iteration``.
    """

    iteration: int
    total: int
    alpha: float
    radius: float
    q: np.ndarray
    p_wrist: np.ndarray
    p_tip: np.ndarray
    bmu: tuple[int, int] | None
    neighbourhood: np.ndarray
    p_world_target: np.ndarray | None
    quantisation_error: float
    topographic_error: float
    dead_units: int
    history: np.ndarray
    model: ArmModel | None = None
    measured_at: int | None = None
    path_share: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("q", "p_wrist", "p_tip", "neighbourhood", "p_world_target", "history",
                     "path_share"):  # fmt: skip
            value = getattr(self, name)
            if value is not None:
                value.setflags(write=False)

    @property
    def rows(self) -> int:
        return self.q.shape[0]

    @property
    def cols(self) -> int:
        return self.q.shape[1]

    @property
    def done(self) -> bool:
        return self.iteration >= self.total

    @property
    def metrics_iteration(self) -> int:
        """The iteration the metrics are of (``measured_at``, else ``iteration``)."""
        return self.iteration if self.measured_at is None else self.measured_at


def _initial_box(
    lower: np.ndarray, upper: np.ndarray, reading: str = "uniform"
) -> tuple[np.ndarray, np.ndarray]:
    """The interval the initial angles are drawn from (``learning.initial_angles`` as the model
    reads ``auto``): uniform, eq. (6), [-pi, pi) intersected with the joint limits (the limits
    themselves where they do not meet [-pi, pi]); middle, the middle quarter of that interval."""
    lo = np.maximum(lower, -np.pi)
    hi = np.minimum(upper, np.pi)
    empty = lo > hi
    lo, hi = np.where(empty, lower, lo), np.where(empty, upper, hi)
    if reading == "middle":
        middle, eighth = 0.5 * (lo + hi), 0.125 * (hi - lo)
        return middle - eighth, middle + eighth
    return lo, hi


EVAL_SAMPLES_PER_NEURON = 4
"""Evaluation samples per neuron (at least): dead units count neurons that win no sample, which
says something only with several samples per neuron."""


def eval_samples_for(neurons: int) -> int:
    """Evaluation path samples of a lattice of ``neurons``: 400, or 4 per neuron if more."""
    return max(400, EVAL_SAMPLES_PER_NEURON * neurons)


HISTORY_EVERY = 500
"""Iterations between two rows of the metrics history of a lattice of at most
:data:`HISTORY_NEURONS` neurons (the paper's 10 x 10: 41 rows in 2x10^4 iterations)."""

HISTORY_NEURONS = 400
"""Neurons up to which the history has a row every :data:`HISTORY_EVERY` iterations."""


def history_every_for(neurons: int) -> int:
    """Iterations between two history rows of a lattice of ``neurons``: every
    :data:`HISTORY_EVERY` up to :data:`HISTORY_NEURONS` neurons (20 x 20), then that many
    times ``ceil(sqrt(neurons / HISTORY_NEURONS))`` (50 x 50: every 1500, 100 x 100: every
    2500). A row measures 4 evaluation samples per neuron, so its cost grows with the lattice
    while a learning iteration's grows less; so the history of a big lattice costs about what
    its learning does (9 rows of a 100 x 100 lattice's 2x10^4 iterations, not 41). The rows it
    keeps are those a row every 500 iterations has, to the same numbers."""
    return HISTORY_EVERY * math.ceil(math.sqrt(max(neurons, 1) / HISTORY_NEURONS))


def neighbourhood_radius(
    n_t: np.ndarray | float, reading: str, rows: int, cols: int
) -> np.ndarray | float:
    """Lattice radius (distance from the BMU, lattice units) of the neighbourhood N(t) under a
    reading of ``learning.neighbourhood_n``: ``radius`` N; ``width`` N / 2; ``area`` the
    half-side of a square of N neurons, (sqrt(N) - 1) / 2 (0 for N <= 1); ``scaled`` the width
    on the paper's 10 x 10 lattice, scaled to this one, N / 2 x max(rows, cols) / 10."""
    n = np.asarray(n_t, dtype=float)
    if reading == "radius":
        r = n
    elif reading == "width":
        r = n / 2.0
    elif reading == "area":
        r = np.maximum(np.sqrt(n) - 1.0, 0.0) / 2.0
    elif reading == "scaled":
        r = n / 2.0 * max(rows, cols) / PAPER_LATTICE_SIDE
    else:
        raise SomikError(f"unknown neighbourhood reading {reading!r}")
    return float(r) if np.ndim(n_t) == 0 else r


class SomEngine:
    """The SOM learning one PTP path for one chain (see the module docstring).

    Args:
        chain: the arm.
        path: the PTP path (world frame).
        learning: lattice size, iterations, seed, schedule and options.
        rng: random generator for the initial angles and the path samples; default
            ``numpy.random.default_rng(learning.seed)``. It is advanced by the engine.
        eval_samples: K, evenly spaced path samples on which the metrics are measured; default
            :func:`eval_samples_for` the lattice (at least 4 per neuron); the path's shares
            (and so the dead units, neurons winning no part of the path) are refined between
            them exactly (:mod:`somik.shares`).
        history_every: iterations between two rows of the metrics history; default
            :func:`history_every_for` the lattice (every 500 up to 20 x 20).
        model: the arm model (the caller's :meth:`somik.arms.ArmSetup.model`, worked out once
            for the arm); default the model a set-up of ``chain`` alone gives
            (:meth:`~somik.arms.ArmSetup.for_chain`), for a script holding only a chain.
    """

    def __init__(
        self,
        chain: Chain,
        path: PtpPath,
        learning: LearningConfig,
        rng: np.random.Generator | None = None,
        *,
        eval_samples: int | None = None,
        history_every: int | None = None,
        model: ArmModel | None = None,
    ) -> None:
        if not isinstance(chain, Chain):
            raise SomikError(f"chain must be a somik.robot.Chain, got {type(chain).__name__}")
        if not isinstance(path, PtpPath):
            raise SomikError(f"path must be a somik.path.PtpPath, got {type(path).__name__}")
        if not isinstance(learning, LearningConfig):
            raise SomikError(
                f"learning must be a somik.config.LearningConfig, got {type(learning).__name__}"
            )
        if eval_samples is None:
            eval_samples = eval_samples_for(learning.rows * learning.cols)
        if history_every is None:
            history_every = history_every_for(learning.rows * learning.cols)
        for name, value in (("eval_samples", eval_samples), ("history_every", history_every)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SomikError(f"{name} must be an integer >= 1, got {value!r}")
        self.chain = chain
        self.path = path
        self.learning = learning
        self.schedule = Schedule(learning.schedule)
        self.total = learning.iterations
        self.history_every = history_every
        self._lock = threading.RLock()
        self._rng = np.random.default_rng(learning.seed) if rng is None else rng
        if model is None:
            model = ArmSetup.for_chain(chain).model(path, learning)
        self.model: ArmModel = model

        rows, cols = learning.rows, learning.cols
        i, j = np.divmod(np.arange(rows * cols), cols)
        self._grid = np.stack([i, j], axis=1).astype(float)  # (N, 2), flat index i * cols + j
        # eq. (6): theta = 360 (O - 0.5) deg, O uniform in [0, 1), kept inside the joint limits
        # (or in their middle quarter: learning.initial_angles)
        reading = learning.initial_angles
        reading = self.model.initial_angles if reading == "auto" else reading
        lo, hi = _initial_box(self.model.lower, self.model.upper, reading)
        O = self._rng.random((rows * cols, len(self.model.lower)))
        self._theta0 = lo + (hi - lo) * O  # (N, m): the angles a neuron of the model holds
        self._rng_state0 = self._rng.bit_generator.state

        self.eval_samples = int(eval_samples)
        self.measurements = 0
        """Lattice metric measurements made so far (each compares every evaluation sample
        with every neuron)."""
        self._eval = self.targets(path.samples(self.eval_samples))
        self._measure = LatticeMeasure(
            self._eval, lambda s: self.model.learning_targets(path, s).match, self._grid,
            self.model.step_cost)
        self.reset()

    # ----------------------------------------------------------------------------------------
    # targets

    def targets(self, s: np.ndarray) -> Targets:
        """The path samples at ``s (K,)`` as the model sees them (its ``match`` competes with
        the neurons' weights, eq. (9); see :class:`~somik.models.base.Targets`)."""
        return self.model.targets(self.path, s)

    def lattice_radius(self, n_t: np.ndarray | float) -> np.ndarray | float:
        """Lattice radius of the neighbourhood for the schedule's N(t), as
        ``learning.neighbourhood_n`` reads it (:func:`neighbourhood_radius`)."""
        cfg = self.learning
        return neighbourhood_radius(n_t, cfg.neighbourhood_n, cfg.rows, cfg.cols)

    @property
    def grid(self) -> np.ndarray:
        """(N, 2) lattice coordinates (row, column) of each neuron, flat index ``i * cols + j``
        (a copy)."""
        return self._grid.copy()

    def initial_state(self) -> np.ndarray:
        """The seed's initial state of the neurons, as the model's learning kernel takes it
        (a copy)."""
        return self._theta0.copy()

    def planned_samples(self) -> np.ndarray:
        """The path parameters ``s (total,)`` that iterations ``0 .. total-1`` use (drawn from
        the seed's generator state again; the engine itself is not disturbed)."""
        with self._lock:
            if self.learning.sampling != "random":
                return self._draw(0, self.total)
            bit_generator = type(self._rng.bit_generator)()
            bit_generator.state = self._rng_state0
            return np.random.Generator(bit_generator).random(self.total)

    def _draw(self, start: int, stop: int) -> np.ndarray:
        """Path parameters s of iterations ``start .. stop-1``, (stop - start,)."""
        if self.learning.sampling == "cycle":
            n = self.learning.cycle_samples
            return np.arange(start, stop) % n / (n - 1)
        if self.learning.sampling == "sweep":
            return np.arange(start, stop) / max(self.total - 1, 1)
        return self._rng.random(stop - start)

    # ----------------------------------------------------------------------------------------
    # state

    @property
    def iteration(self) -> int:
        return self._iteration

    @property
    def done(self) -> bool:
        return self._iteration >= self.total

    def reset(self) -> None:
        """Back to the seed's initial lattice (the same path samples will be drawn again)."""
        with self._lock:
            self._rng.bit_generator.state = self._rng_state0
            self._state = self._theta0.copy()
            self._weights = self.model.weights(self._state)
            self._iteration = 0
            self._last_bmu = -1
            self._last_s = -1.0
            self._plan_start = 0
            self._plan_s = np.zeros(0)
            self._plan: Targets | None = None
            self._plan_radius = self._plan_alpha = np.zeros(0)  # the chunk's schedule
            self._history: list[tuple[float, float, float, float]] = []
            self._unrecorded = True
            """A history row is due: the first (made by the first step, snapshot or history,
            so that a new engine measures nothing until it is used), one whose record was
            stopped, or the one the last slice ended on."""
            self._measured = (math.nan, math.nan, 0)  # shown only if stopped before measuring
            self._share = np.full(len(self._grid), math.nan)
            self._measured_at = -1

    def _tips(self) -> np.ndarray:
        """The neurons' tool tips in the coordinates of the evaluation samples' ``tip``."""
        return self.model.tips(self._state, self._weights)

    def _metrics(self, should_stop: Callable[[], bool] | None = None) -> bool:
        """Measure the lattice's metrics into ``_measured`` (:class:`~somik.lattice_measure.
        LatticeMeasure`, ``should_stop`` asked between its parts); False (nothing measured) if
        it said stop."""
        measured = self._measure.measure(self._weights, self._tips(), should_stop)
        if measured is None:
            return False
        qe, te, dead, self._share = measured
        self._measured = qe, te, dead
        self.measurements += 1
        self._measured_at = self._iteration  # the lattice changes only by learning on
        return True

    def load_metrics_kernel(self) -> None:
        """Compile (or load from numba's cache) the lattice-metrics kernels for the arrays this
        engine measures with: from then on this process measures every lattice with them
        (:func:`somik.lattice_measure.measured_compiled`), small ones included. Nothing is
        recorded."""
        self._measure.load_kernels(self._weights, self._tips())

    def _record(self, should_stop: Callable[[], bool] | None = None) -> bool:
        """The due history row (see :meth:`_metrics`); False if stopped: it stays due and is
        made before anything else changes the lattice (the next step, a snapshot's metrics)."""
        if not self._metrics(should_stop):
            return False
        qe, te, dead = self._measured
        self._history.append((float(self._iteration), qe, te, float(dead)))
        self._unrecorded = False
        return True

    # ----------------------------------------------------------------------------------------
    # learning

    def step(
        self, n: int = 1, should_stop: Callable[[], bool] | None = None, snapshot: bool = True,
        metrics: bool = True,
    ) -> Snapshot | None:
        """Advance ``n`` iterations (at most to the end) and return the snapshot (None with
        ``snapshot=False``: a stream that draws only some frames takes :meth:`snapshot` when
        it draws; ``metrics`` as in :meth:`snapshot`).

        The work is done in slices of at most :data:`_SLICE_WORK` neuron-iterations that end at
        the history boundaries; between two slices the lock is released, so ``snapshot()`` from
        another thread waits for the current slice, not for the whole step, and before each
        slice ``should_stop()`` is asked: when it is true, the step ends there (fewer than
        ``n`` iterations done, maybe none; :attr:`iteration` says how many).
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise SomikError(f"step needs a number of iterations >= 0, got {n!r}")
        return self._advance(int(n), should_stop, snapshot, metrics, long_slices=False)

    def _advance(
        self, n: int, should_stop: Callable[[], bool] | None, snapshot: bool = True,
        metrics: bool = True, long_slices: bool = False,
    ) -> Snapshot | None:
        """:meth:`step`'s work; with ``long_slices`` each slice is as long as the history
        boundaries and the drawn chunks allow, not :data:`_SLICE_WORK` neuron-iterations."""
        with self._lock:
            stop = min(self.total, self._iteration + n)
        work = _SLICE_WORK // self.model.step_cost
        per_slice = self.total if long_slices else max(1, work // len(self._grid))
        while True:
            with self._lock:
                stopped = self._unrecorded and not self._record(should_stop)
                a = self._iteration
                if stopped or a >= stop or (should_stop is not None and should_stop()):
                    if not snapshot:
                        return None
                    return self._snapshot_locked(metrics, should_stop)
                every = self.history_every
                b = min(stop, (a // every + 1) * every, a + per_slice, self._planned_to(a))
                self._learn(a, b)
                self._iteration = b
                self._unrecorded = b % every == 0 or b == self.total

    def run(self, should_stop: Callable[[], bool] | None = None) -> Snapshot:
        """Learn to the end (the fast path) and return the final snapshot; with
        ``should_stop``, end early where it is true (see :meth:`step`). Without it nothing is
        asked between slices, so the run learns in slices as long as the history rows and the
        drawn chunks of samples allow (:data:`_PLAN_CHUNK`; the same lattice as any slicing
        gives, to rounding): a :meth:`snapshot` from another thread meanwhile waits for the
        current one."""
        snap = self._advance(self.total - self._iteration, should_stop,
                             long_slices=should_stop is None)
        assert snap is not None
        return snap

    def _planned_to(self, start: int) -> int:
        """The end of the drawn samples that iteration ``start`` is in: a new chunk of
        :data:`_PLAN_CHUNK` iterations drawn and made into targets where the last one ends at
        ``start``."""
        end = self._plan_start + len(self._plan_s)
        if start < end:
            return end
        self._plan_start = start
        self._plan_s = self._draw(start, min(self.total, start + _PLAN_CHUNK))
        self._plan = self.model.learning_targets(self.path, self._plan_s)
        n_t, self._plan_alpha = self.schedule.tables(start + len(self._plan_s), start=start)
        self._plan_radius = self.lattice_radius(n_t)
        return start + len(self._plan_s)

    def _learn(self, start: int, stop: int) -> None:
        """Learn iterations ``start .. stop-1`` (within one drawn chunk): one kernel call."""
        rows = slice(start - self._plan_start, stop - self._plan_start)
        assert self._plan is not None and stop <= self._plan_start + len(self._plan_s)
        self._last_bmu = self.model.learn(
            self._state, self._weights, self._grid, self._plan.take(rows),
            self._plan_radius[rows], self._plan_alpha[rows], self.learning,
        )  # fmt: skip
        self._last_s = float(self._plan_s[rows][-1])

    # ----------------------------------------------------------------------------------------
    # snapshots

    def history(self) -> np.ndarray:
        """(H, 4) rows ``(iteration, quantisation_error, topographic_error, dead_units)``."""
        with self._lock:
            if self._unrecorded:
                self._record()
            return np.array(self._history, dtype=float).reshape(-1, 4)

    def snapshot(
        self, metrics: bool = True, should_stop: Callable[[], bool] | None = None
    ) -> Snapshot:
        """The current lattice (copies: safe to keep while the engine goes on learning).

        With ``metrics=False`` its quantisation and topographic error and dead units are the
        ones measured last (by a snapshot or a history row), not measured again: on a large
        lattice they cost more than the rest of a snapshot, and a stream needs them only a few
        times a second (the snapshot's ``measured_at`` says at which iteration they were
        measured). The measurement asks ``should_stop`` between its parts and, stopped,
        keeps the ones measured last.
        """
        with self._lock:
            return self._snapshot_locked(metrics, should_stop)

    def _snapshot_locked(
        self, metrics: bool = True, should_stop: Callable[[], bool] | None = None
    ) -> Snapshot:
        rows, cols = self.learning.rows, self.learning.cols
        t_last = max(self._iteration - 1, 0)
        radius, alpha = self.schedule.at(t_last)
        if self._unrecorded and (metrics or not self._history):
            self._record(should_stop)
        elif metrics and self._measured_at != self._iteration:  # else measured already
            self._metrics(should_stop)
        qe, te, dead = self._measured
        q = self.model.joint_q(self._state, self._tips(), self._eval)
        p_wrist, p_tip = self.model.lattice_positions(q, self._state)
        if self._last_bmu >= 0:
            b = self._last_bmu
            bmu: tuple[int, int] | None = (b // cols, b % cols)
            h = _kernels.neighbourhood_weights(
                self._grid,
                b,
                float(self.lattice_radius(radius)),
                alpha,
                self.learning.distance == "euclidean",
                self.learning.neighbourhood == "gaussian",
            )
            mask = (h > 0.0).reshape(rows, cols)
            target = self.path.point(self._last_s)
        else:
            bmu, target = None, None
            mask = np.zeros((rows, cols), dtype=bool)
        n = q.shape[1]
        return Snapshot(
            iteration=self._iteration,
            total=self.total,
            alpha=alpha,
            radius=radius,
            q=q.reshape(rows, cols, n),
            p_wrist=np.ascontiguousarray(p_wrist).reshape(rows, cols, 3),
            p_tip=np.ascontiguousarray(p_tip).reshape(rows, cols, 3),
            bmu=bmu,
            neighbourhood=mask,
            p_world_target=target,
            quantisation_error=qe,
            topographic_error=te,
            dead_units=dead,
            history=np.array(self._history, dtype=float).reshape(-1, 4),
            model=self.model,
            measured_at=self._measured_at if self._measured_at >= 0 else None,
            path_share=self._share.reshape(rows, cols).copy(),
        )


def learn(
    chain: Chain,
    path: PtpPath,
    learning: LearningConfig,
    rng: np.random.Generator | None = None,
    *,
    model: ArmModel | None = None,
) -> Snapshot:
    """One call, the whole run: the final :class:`Snapshot` (``model`` as for
    :class:`SomEngine`)."""
    return SomEngine(chain, path, learning, rng, model=model).run()
