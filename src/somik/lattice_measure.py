"""One measurement of a lattice on its evaluation samples: the quantisation and topographic
errors, each neuron's share of the path and the dead units (a history row, a snapshot's
metrics).

Two ways give the same numbers (the errors and dead units to the bit, the shares within
rounding; the tests compare them on real runs):

- the compiled kernels of :mod:`somik._metrics_kernels` (the best-matching units of blocks of
  consecutive samples at once, the path's shares split in one call). They are used wherever
  this process has them compiled or finds them in numba's cache (loaded at the first
  measurement, never compiled there for a small lattice: a command that measures a few dozen
  times is done before they would have compiled), and compiled for a large lattice, whose
  matrix of distances would be too big for numpy;
- before that, numpy (:func:`somik._kernels.lattice_metrics_part_numpy` and
  :func:`somik.shares.path_shares`), for a small lattice.

A lattice with a neuron that is not finite has its shares split by :func:`somik.shares.
path_shares` (around a compiled nearest search where the kernels are used). A server loads
the kernels as it starts (:meth:`LatticeMeasure.load_kernels`), so its tabs measure compiled.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from somik import _kernels, _metrics_kernels
from somik._jit import loaded
from somik._twin import runnable
from somik.models import Targets
from somik.shares import nearest_numpy, path_shares

_SMALL = 1 << 18
"""Most sample-neuron pairs of one part measured in numpy (the matrix of distances, 2 MB)."""

METRICS_PART = 4096
"""Evaluation samples measured in one compiled call before ``should_stop`` is asked again (a
100 x 100 lattice has 40,000, 4 per neuron). A model whose neurons cost more to compare
(:attr:`~somik.models.base.ArmModel.step_cost`) measures that many times fewer per call. The
parts give the numbers of one call to the bit."""


def measured_compiled(samples: int, neurons: int) -> bool:
    """Whether this process measures a part of ``samples`` evaluation samples of a lattice of
    ``neurons`` with the compiled kernels without looking in numba's cache: once they are
    compiled or loaded here, and always where numpy's matrix of distances would be large (more
    than 2^18 entries: the kernels compile, or run as their twins while another thread
    compiles, :func:`~somik._twin.runnable`)."""
    kernels = (_metrics_kernels.lattice_metrics_part, _metrics_kernels.path_shares)
    return samples * neurons > _SMALL or all(getattr(k, "signatures", None) for k in kernels)


_INSIDE_AT_ONCE = 1 << 16
"""Most numbers of the path's coordinates inside the stretches between samples (rows of
:func:`somik._metrics_kernels.path_shares`' ``inside``) worked out at once, for every stretch,
the first time one is needed (a 30 x 30 lattice's: a few ms); a bigger lattice's are worked
out as they are needed, each once (a call of the curve costs some 0.1 ms however few points it
asks, so a small lattice that asked for a few new ones in each row would spend more)."""


class LatticeMeasure:
    """The measurements of lattices on one set of evaluation samples (an engine's).

    Args:
        eval_targets: the evaluation samples as the model sees them (``s`` increasing).
        curve: ``s (P,) -> (P, d)`` the path's matching coordinates (what competes).
        grid: (N, 2) the lattice coordinates of the neurons.
        step_cost: the model's cost of comparing a neuron, relative to the planar model's.
    """

    def __init__(self, eval_targets: Targets, curve: Callable[[np.ndarray], np.ndarray],
                 grid: np.ndarray, step_cost: int = 1) -> None:  # fmt: skip
        self.eval = eval_targets
        self.curve = curve
        self.grid = grid
        self.part = max(1, METRICS_PART // step_cost)
        self._cached: bool | None = None
        """Whether the compiled kernels were in numba's cache (asked once, at the first
        measurement of a small lattice)."""
        self._inside = np.zeros((0, 0, 0))
        """The path's matching coordinates inside each stretch between two samples (rows of
        :func:`somik._metrics_kernels.path_shares`' ``inside``), filled as they are needed."""
        self._known = np.zeros(0, dtype=bool)
        self._missing = np.zeros(0, dtype=np.int64)
        self._fast = False
        """Whether the compiled kernels are compiled or loaded in this process."""

    def load_kernels(self, weights: np.ndarray, tips: np.ndarray) -> None:
        """Compile (or load from numba's cache) the compiled kernels for these arrays: from
        then on this process measures every lattice with them, small ones included."""
        if not hasattr(_metrics_kernels.lattice_metrics_part, "signatures"):
            return  # numba's jit disabled: nothing to compile
        self.measure(weights, tips, None, compile_now=True)

    def _compiled(self, weights: np.ndarray, tips: np.ndarray) -> bool:
        """Whether to measure with the compiled kernels (see the module docstring)."""
        if self._fast:
            return True
        if measured_compiled(min(len(self.eval), self.part), len(self.grid)):
            self._fast = True
        elif self._cached is None:
            ev, N, K = self.eval, len(self.grid), len(self.eval)
            self._inside_arrays(weights.shape[1])
            ints, floats = np.zeros(1, dtype=np.int64), np.zeros(1)
            self._cached = loaded(
                _metrics_kernels.lattice_metrics_part, weights, tips, ev.match, ev.tip,
                self.grid, 0, K, np.zeros(N, dtype=np.int64), np.zeros(2), ints, ints, floats,
            ) and loaded(_metrics_kernels.path_shares, weights, ev.s, ev.match, ints, ints,
                         floats, self._inside, self._known, ints)  # fmt: skip
        return self._fast or bool(self._cached)

    def measure(
        self, weights: np.ndarray, tips: np.ndarray,
        should_stop: Callable[[], bool] | None = None, compile_now: bool = False,
    ) -> tuple[float, float, int, np.ndarray] | None:
        """Quantisation error (m), topographic error, dead units and each neuron's share of
        the path, ``(N,)``, of the lattice whose neurons' matching coordinates are ``weights
        (N, d)`` and tool tips ``tips``; the samples in parts with ``should_stop`` asked
        between them (None if it said stop)."""
        ev, grid = self.eval, self.grid
        K, N = len(ev), len(grid)
        wins = np.zeros(N, dtype=np.int64)
        bmus = np.zeros(K, dtype=np.int64)
        sums = np.zeros(2)
        compiled = compile_now or self._compiled(weights, tips)
        if compiled:
            second, third = np.zeros(K, dtype=np.int64), np.zeros(K)
            part = runnable(_metrics_kernels.lattice_metrics_part)
        for a in range(0, K, self.part):
            if a and should_stop is not None and should_stop():
                return None
            b = min(K, a + self.part)
            if compiled:
                part(weights, tips, ev.match, ev.tip, grid, a, b, wins, sums, bmus, second,
                     third)  # fmt: skip
            else:
                _kernels.lattice_metrics_part_numpy(weights, tips, ev.match, ev.tip, grid, a, b,
                                                    wins, sums, bmus)  # fmt: skip
        if should_stop is not None and should_stop():
            return None
        share = self._shares(weights, bmus, second, third) if compiled else None
        if share is None:
            nearest = nearest_numpy
            if compiled:  # a neuron that is not finite: the compiled search
                two_nearest = runnable(_kernels.two_nearest)

                def nearest(points: np.ndarray, queries: np.ndarray) -> np.ndarray:
                    return two_nearest(points, np.ascontiguousarray(queries))[0]

            share = path_shares(weights, self.curve, ev.s, ev.match, bmus, nearest)
        return float(sums[0] / K), float(sums[1] / K), int(np.count_nonzero(share == 0)), share

    def _inside_arrays(self, d: int) -> None:
        """Make the arrays of the path's coordinates inside the stretches (none known)."""
        if len(self._known) != max(len(self.eval) - 1, 0):
            sub = _metrics_kernels.SUBDIVIDE
            self._inside = np.zeros((max(len(self.eval) - 1, 0), sub - 1, d))
            self._known = np.zeros(len(self._inside), dtype=bool)
            self._missing = np.zeros(len(self._inside), dtype=np.int64)

    def _shares(self, weights: np.ndarray, bmus: np.ndarray, second: np.ndarray,
                third: np.ndarray) -> np.ndarray | None:  # fmt: skip
        """:func:`somik._metrics_kernels.path_shares`, the path's coordinates inside the
        stretches it cuts worked out once per stretch (None: a neuron is not finite)."""
        ev = self.eval
        self._inside_arrays(weights.shape[1])
        shares = runnable(_metrics_kernels.path_shares)
        while True:
            share, lacking = shares(weights, ev.s, ev.match, bmus, second, third, self._inside,
                                    self._known, self._missing)  # fmt: skip
            if lacking <= 0:
                return share if lacking == 0 else None
            missing = self._missing[:lacking]
            if self._inside.size <= _INSIDE_AT_ONCE:  # all at once: one call of the curve
                missing = np.flatnonzero(~self._known)
            sub = _metrics_kernels.SUBDIVIDE
            f = np.arange(1, sub) / sub
            s = ev.s[missing, None] + f[None, :] * (ev.s[missing + 1] - ev.s[missing])[:, None]
            self._inside[missing] = self.curve(s.reshape(-1)).reshape(len(missing), sub - 1, -1)
            self._known[missing] = True
