"""One measurement of a lattice on its evaluation samples: the quantisation and topographic
errors, each neuron's share of the path and the dead units (a history row, a snapshot's
metrics).

Three ways give the same numbers (to the bit on every run the tests make):

- the compiled kernels of :mod:`somik._metrics_kernels` (the best-matching units of blocks of
  consecutive samples at once, the path's shares split in one call): 20-40 us a row of a
  10 x 10 lattice. They are used wherever they are compiled or in numba's cache (loaded from
  it, never compiled, for a small lattice: a command that measures a few dozen times is done
  before they would have compiled), and compiled for a large lattice, where numpy's matrix of
  distances would be too big;
- before that, numpy (:func:`somik._kernels.lattice_metrics_part_numpy` and
  :func:`somik.shares.path_shares`), where the matrix of distances is small;
- a lattice with a neuron that is not finite has its shares split in numpy around a compiled
  nearest search (:func:`somik.shares.path_shares`).

A server loads the kernels as it starts (:meth:`LatticeMeasure.load_kernels`), so its tabs
measure compiled.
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

_PART = 4096
"""Evaluation samples measured in one compiled call before ``should_stop`` is asked again (a
100 x 100 lattice has 40,000, 4 per neuron). A model whose neurons cost more to compare
(:attr:`~somik.models.base.ArmModel.step_cost`) measures that many times fewer per call. The
parts give the numbers of one call to the bit."""


def lattice_metrics_part_for(samples: int, neurons: int) -> Callable[..., None]:
    """The function that measures one part of ``samples`` evaluation samples against a lattice
    of ``neurons`` (:func:`somik._kernels.lattice_metrics_part`'s arguments and numbers to the
    bit): :func:`somik._metrics_kernels.lattice_metrics_part` once this process has it
    compiled or loaded; before that, where the matrix of distances is small (at most 2^18
    entries), :func:`~somik._kernels.lattice_metrics_part_numpy`, else the compiled kernel
    (:func:`~somik._twin.runnable`: or its twin while another thread compiles)."""
    kernel = _metrics_kernels.lattice_metrics_part
    if samples * neurons <= _SMALL and not getattr(kernel, "signatures", None):
        return _kernels.lattice_metrics_part_numpy
    return runnable(kernel)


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
        self.part = max(1, _PART // step_cost)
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
        kernels = (_metrics_kernels.lattice_metrics_part, _metrics_kernels.path_shares)
        if all(getattr(k, "signatures", None) for k in kernels):
            self._fast = True
        elif self._cached is None:
            ev, N, K = self.eval, len(self.grid), len(self.eval)
            self._inside_arrays(weights.shape[1])
            int_array = np.zeros(1, dtype=np.int64)
            self._cached = loaded(kernels[0], weights, tips, ev.match, ev.tip, self.grid, 0, K,
                                  np.zeros(N, dtype=np.int64), np.zeros(2), int_array) and loaded(
                kernels[1], weights, ev.s, ev.match, int_array, self._inside, self._known,
                int_array)  # fmt: skip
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
        part = self.part
        if compile_now or self._compiled(weights, tips):
            measure = runnable(_metrics_kernels.lattice_metrics_part)
        else:
            measure = lattice_metrics_part_for(min(K, part), N)
        for a in range(0, K, part):
            if a and should_stop is not None and should_stop():
                return None
            measure(weights, tips, ev.match, ev.tip, grid, a, min(K, a + part), wins, sums,
                    bmus)  # fmt: skip
        if should_stop is not None and should_stop():
            return None
        share = None
        if measure is not _kernels.lattice_metrics_part_numpy:
            share = self._shares(weights, bmus)
        if share is None:
            share = path_shares(weights, self.curve, ev.s, ev.match, bmus, self._nearest(measure))
        return float(sums[0] / K), float(sums[1] / K), int(np.count_nonzero(share == 0)), share

    def _inside_arrays(self, d: int) -> None:
        """Make the arrays of the path's coordinates inside the stretches (none known)."""
        if len(self._known) != max(len(self.eval) - 1, 0):
            sub = _metrics_kernels.SUBDIVIDE
            self._inside = np.zeros((max(len(self.eval) - 1, 0), sub - 1, d))
            self._known = np.zeros(len(self._inside), dtype=bool)
            self._missing = np.zeros(len(self._inside), dtype=np.int64)

    def _shares(self, weights: np.ndarray, bmus: np.ndarray) -> np.ndarray | None:
        """:func:`somik._metrics_kernels.path_shares`, the path's coordinates inside the
        stretches it cuts worked out once per stretch (None: a neuron is not finite)."""
        ev = self.eval
        self._inside_arrays(weights.shape[1])
        shares = runnable(_metrics_kernels.path_shares)
        while True:
            share, lacking = shares(weights, ev.s, ev.match, bmus, self._inside, self._known,
                                    self._missing)  # fmt: skip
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

    @staticmethod
    def _nearest(measure: Callable[..., None]) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """BMUs of more points for :func:`somik.shares.path_shares`, as ``measure`` finds
        them (numpy where it is numpy, else the compiled search)."""
        if measure is _kernels.lattice_metrics_part_numpy:
            return nearest_numpy
        two_nearest = runnable(_kernels.two_nearest)
        return lambda points, queries: two_nearest(points, np.ascontiguousarray(queries))[0]
