"""The compiled lattice metrics and path shares (somik._metrics_kernels) against the numpy
ones, on hand-set lattices, random ones and real runs; and a history measured with them
against one measured in numpy."""

from __future__ import annotations

import numpy as np
import pytest

from somik import _kernels, _metrics_kernels, shares
from somik._twin import python_twin
from somik.config import LearningConfig, PathConfig
from somik.lattice_measure import LatticeMeasure
from somik.path import PtpPath
from somik.som import SomEngine

SHARE_RTOL = 1e-12
"""The shares' tolerance against numpy: both split the same pieces at the same points and add
them in the same order; numpy sums 8 or more coordinates pairwise (the pose model's 12), the
kernel one by one, so they may differ by rounding there (a share is within 1e-12 of numpy's,
a dead unit is dead in both)."""


def _grid(rows: int, cols: int) -> np.ndarray:
    i, j = np.divmod(np.arange(rows * cols), cols)
    return np.stack([i, j], axis=1).astype(float)


def _parts(part, w, tips, queries, query_tips, grid, cuts, extra=False):
    N, K = len(w), len(queries)
    wins, sums = np.zeros(N, dtype=np.int64), np.zeros(2)
    bmus = np.zeros(K, dtype=np.int64)
    second, third = np.zeros(K, dtype=np.int64), np.zeros(K)
    for a, b in cuts:
        args = (w, tips, queries, query_tips, grid, a, b, wins, sums, bmus)
        part(*args, second, third) if extra else part(*args)
    return wins, sums, bmus, second, third


def _scan(w: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First and second nearest (a scan's ties, -1 where none is finite) and the third least
    squared distance, by numpy."""
    d = np.zeros((len(queries), len(w)))
    for k in range(w.shape[1]):
        d += (queries[:, k, None] - w[None, :, k]) ** 2
    d[~(d < np.inf)] = np.inf
    order = np.argsort(d, axis=1, kind="stable")
    rows = np.arange(len(queries))
    pick = [np.where(d[rows, order[:, m]] < np.inf, order[:, m], -1) if m < len(w)
            else np.full(len(queries), -1) for m in range(2)]  # fmt: skip
    third = np.sort(d, axis=1)[:, 2] if len(w) > 2 else np.full(len(queries), np.inf)
    return pick[0], pick[1], third


@pytest.mark.parametrize("dims", [2, 3, 12])
def test_the_block_search_equals_numpy_and_a_scan(dims) -> None:
    """Random lattices with repeated neurons and samples on a neuron (ties), samples along a
    curve (as the evaluation samples lie) and scattered, in two parts: the same wins, sums
    and BMUs as :func:`somik._kernels.lattice_metrics_part_numpy`, to the bit; the second BMU
    and third distance as a scan gives them."""
    rng = np.random.default_rng(dims)
    for rows, cols in ((10, 10), (3, 7), (1, 5), (30, 30), (1, 1), (2, 1), (1, 3)):
        N = rows * cols
        w = rng.random((N, dims))
        w[::3] = w[0]
        tips = rng.random((N, dims))
        t = np.linspace(0.0, 1.0, 4 * N)[:, None]
        along = np.concatenate([t, np.sin(3 * t), 0.1 * rng.random((4 * N, dims))], axis=1)
        for queries in (np.ascontiguousarray(along[:, :dims]), rng.random((4 * N, dims))):
            queries[::5] = w[0]
            K, grid = len(queries), _grid(rows, cols)
            cuts = [(0, K // 3), (K // 3, K)]
            old = _parts(_kernels.lattice_metrics_part_numpy, w, tips, queries, queries, grid,
                         cuts)  # fmt: skip
            new = _parts(_metrics_kernels.lattice_metrics_part, w, tips, queries, queries, grid,
                         cuts, extra=True)  # fmt: skip
            for a, b in zip(old[:3], new[:3], strict=True):
                np.testing.assert_array_equal(a, b)
            first, second, third = _scan(w, queries)
            np.testing.assert_array_equal(new[2], first)
            np.testing.assert_array_equal(new[3], second)
            np.testing.assert_allclose(new[4], third, rtol=1e-15)


def test_the_block_search_with_nan_and_infinite_neurons_and_samples() -> None:
    """A NaN neuron and an infinite one never win; a NaN sample has no BMU (counted for the
    last neuron, as numpy does); the same numbers as numpy."""
    w = np.array([[np.nan, 0.0], [0.0, 0.0], [np.inf, 0.0], [0.5, 0.5]] + [[0.1 * k, 1.0]
                                                                            for k in range(30)])
    queries = np.array([[0.1, 0.0], [np.nan, 0.0], [0.4, 0.6], [1e3, 0.0], [1e300, 0.0]])
    grid = _grid(1, len(w))
    with np.errstate(over="ignore", invalid="ignore"):
        old = _parts(_kernels.lattice_metrics_part_numpy, w, w, queries, queries, grid,
                     [(0, 5)])  # fmt: skip
        new = _parts(_metrics_kernels.lattice_metrics_part, w, w, queries, queries, grid,
                     [(0, 5)], extra=True)  # fmt: skip
    np.testing.assert_array_equal(old[0], new[0])
    np.testing.assert_array_equal(old[1].view(np.int64), new[1].view(np.int64))
    np.testing.assert_array_equal(old[2], new[2])


def _line_shares(kernel: bool, w: np.ndarray, ends: np.ndarray, samples: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, samples)

    def line(u: np.ndarray) -> np.ndarray:
        return ends[0] + u[:, None] * (ends[1] - ends[0])

    match = line(s)
    if not kernel:
        return shares.path_shares(w, line, s, match, shares.nearest_numpy(w, match))
    measure = LatticeMeasure(_targets(s, match), line, _grid(1, len(w)))
    out = measure.measure(w, w, compile_now=True)
    assert out is not None
    return out[3]


def _targets(s: np.ndarray, match: np.ndarray):
    from somik.models import Targets

    return Targets(s=s, p_world=np.zeros((len(s), 3)), match=match, tip=match)


def test_compiled_shares_of_hand_set_lattices_by_hand_and_as_numpy() -> None:
    """tests/test_shares.py's lattices: neurons on the line (1/6, 1/3, 1/3, 1/6, a neuron off
    the line and one tying another dead) and a sliver of 0.32 between two samples won by
    others; the same shares as numpy."""
    w = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [1.5, 2.0], [1.0, 0.0]])
    ends = np.array([[0.0, 0.0], [3.0, 0.0]])
    share = _line_shares(True, w, ends, 2)
    np.testing.assert_allclose(share, [1 / 6, 1 / 3, 1 / 3, 1 / 6, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(share, _line_shares(False, w, ends, 2), rtol=SHARE_RTOL)
    w = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.3]])
    ends = np.array([[0.0, 0.0], [1.0, 0.0]])
    share = _line_shares(True, w, ends, 2)
    np.testing.assert_allclose(share, [0.34, 0.34, 0.32], atol=1e-12)
    np.testing.assert_allclose(share, _line_shares(False, w, ends, 2), rtol=SHARE_RTOL)


@pytest.mark.parametrize("dims", [2, 3, 12])
def test_compiled_shares_of_random_lattices_equal_numpy(dims) -> None:
    rng = np.random.default_rng(10 + dims)
    for n, samples in ((60, 9), (60, 240), (400, 1600), (5, 3)):
        w = rng.uniform(-1, 1, (n, dims))
        w[::7] = w[1]  # ties
        ends = rng.uniform(-1, 1, (2, dims))
        got = _line_shares(True, w, ends, samples)
        want = _line_shares(False, w, ends, samples)
        np.testing.assert_allclose(got, want, rtol=SHARE_RTOL, atol=1e-15)
        np.testing.assert_array_equal(got == 0, want == 0)
        assert got.sum() == pytest.approx(1.0, abs=1e-12)


def _numpy_measure(engine: SomEngine) -> tuple[float, float, int, np.ndarray]:
    """The metrics and shares of the engine's lattice by numpy (the earlier path)."""
    ev, w, grid = engine._eval, engine._weights, engine._grid
    tips = engine.model.tips(engine._state, w)
    wins, sums = np.zeros(len(grid), dtype=np.int64), np.zeros(2)
    bmus = np.zeros(len(ev), dtype=np.int64)
    _kernels.lattice_metrics_part_numpy(w, tips, ev.match, ev.tip, grid, 0, len(ev), wins, sums,
                                        bmus)  # fmt: skip
    share = shares.path_shares(w, lambda s: engine.targets(s).match, ev.s, ev.match, bmus)
    K = len(ev)
    return sums[0] / K, sums[1] / K, int(np.count_nonzero(share == 0)), share


@pytest.mark.parametrize("size", [10, 20])
def test_real_runs_measured_compiled_equal_numpy_at_every_history_row(chain, size) -> None:
    """Real lattices every 500 iterations of Table 1 (seeds 0 and 1): the compiled
    measurement's errors and dead units equal numpy's to the bit, the shares within
    SHARE_RTOL."""
    path = PtpPath.from_config(PathConfig())
    for seed in (0, 1):
        engine = SomEngine(chain, path, LearningConfig(rows=size, cols=size, seed=seed))
        engine.load_metrics_kernel()
        while not engine.done:
            engine.step(500 if size == 10 else 2500, snapshot=False)
            measure = engine._measure.measure(engine._weights, engine._tips())
            assert measure is not None
            qe, te, dead, share = measure
            want = _numpy_measure(engine)
            assert (qe, te, dead) == want[:3]
            np.testing.assert_allclose(share, want[3], rtol=SHARE_RTOL, atol=1e-15)


def test_the_kernels_twins_give_their_numbers() -> None:
    """The compiled kernels and their Python twins (run while numba compiles them), on a
    random lattice: to the bit."""
    rng = np.random.default_rng(3)
    w = rng.random((40, 2))
    t = np.linspace(0.0, 1.0, 160)
    match = np.stack([t, 0.5 + 0.3 * np.sin(4 * t)], axis=1)
    grid = _grid(5, 8)
    out = []
    for part, path_shares in ((_metrics_kernels.lattice_metrics_part,
                               _metrics_kernels.path_shares),
                              (python_twin(_metrics_kernels.lattice_metrics_part),
                               python_twin(_metrics_kernels.path_shares))):  # fmt: skip
        wins, sums, bmus, second, third = _parts(part, w, w, match, match, grid, [(0, 160)],
                                                 extra=True)  # fmt: skip
        inside = np.zeros((159, _metrics_kernels.SUBDIVIDE - 1, 2))
        f = np.arange(1, _metrics_kernels.SUBDIVIDE) / _metrics_kernels.SUBDIVIDE
        u = t[:-1, None] + f[None, :] * np.diff(t)[:, None]
        inside[:] = np.stack([u, 0.5 + 0.3 * np.sin(4 * u)], axis=2)
        share, lacking = path_shares(w, t, match, bmus, second, third, inside,
                                     np.ones(159, dtype=bool), np.zeros(159, dtype=np.int64))
        assert lacking == 0
        out.append((wins, sums, bmus, second, third, share))
    for a, b in zip(*out, strict=True):
        np.testing.assert_array_equal(a, b)
