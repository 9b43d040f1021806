"""somik's learning as a user calls it against two other SOMs on the same lattice and iterations.

For each lattice size from 10 x 10 to 100 x 100, the paper's scenario (Table 1, 2x10^4
iterations) learned three ways, interleaved in one process so that the machine's load weighs on
each alike (the best of a few rounds, each round timing all three one after another):

- **somik**: :func:`somik.som.learn` as a user calls it, with the metrics history it records by
  default (:func:`somik.som.history_every_for`); and the same with no history row but the first
  and the last (``history_every`` past the run), to show what the history costs;
- **MiniSom** (the ``bench`` extra): ``train`` of a map of the same size on the same wrist
  targets (bubble neighbourhood, one sample per iteration; from 50 x 50 up 2000 of them, its
  cost per iteration being the same at every iteration);
- **NumbaSOM** (``numbasom``, the ``bench`` extra): its compiled online SOM (its own exponential
  schedule over the whole lattice, 2-D weights), on the same targets and iterations, compiled
  before timing.

somik does its arm's kinematics in every update (the closed-form two-link step, the joint
limits, the principal axis), the others move plain weights. The ratio is the other's time over
somik's. Each round also takes the processor time of this process (``time.process_time``), whose
ratio does not count the time other processes took the cores.

The phases: somik's learning kernel alone over the first 1000 iterations (Table 1's widest
neighbourhoods) and over the other 19,000, each in ns per neuron update (its neighbourhood's
neurons, counted), against two floors measured on this processor in the same process:

- **the update's arithmetic**: :func:`somik._kernels.exact_update_floor`, the exact step and
  eq. (10) of every neuron of a 10 x 10 lattice for 1000 targets with nothing else done (no
  best-matching unit, no window, no first-move trigonometry): the least an update costs with
  the kernel's own code, so the phases' ratio to it is what the rest of an iteration adds;
- **the C library's**: ``acos``, ``atan2``, two ``sin``, two ``cos`` and a ``sqrt`` in a
  compiled loop, what an update calling the C library for its trigonometry (as the kernel did
  before its exact step was vectorised) could not go below.

All in processor time (``time.process_time``), best of the rounds.

The breakdown (:func:`breakdown`): where a whole :func:`somik.som.learn` spends its processor
time, per size: the learning kernel over the whole schedule, the rest of a run without a
history (the targets, setting up the engine, the first and last metrics, the final snapshot)
and the history's rows.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

import numpy as np

from somik import _kernels
from somik._jit import kernel
from somik.benchmarks import fastest
from somik.config import LearningConfig, PathConfig
from somik.path import PtpPath
from somik.robot import Chain, load_chain
from somik.som import SomEngine, learn

SIZES = (10, 20, 50, 100)
"""Lattice sizes (rows = columns) measured."""


def minisom_train(size: int, targets: np.ndarray, seed: int = 0) -> float:
    """MiniSom's ``train`` of a ``size x size`` map on ``targets`` (from 50 x 50 up on 2000 of
    them: its iterations all cost the same); returns how many times fewer iterations it ran
    than ``len(targets)`` (the factor that scales its time to all of them)."""
    from minisom import MiniSom

    n = min(len(targets), 20_000 if size <= 20 else 2_000)
    som = MiniSom(size, size, 2, sigma=3.0, learning_rate=0.35, neighborhood_function="bubble",
                  random_seed=seed)  # fmt: skip
    som.train(targets[:n], n)
    return len(targets) / n


def _compiled(chain: Chain, path: PtpPath) -> None:
    """Compile (or load from numba's cache) the learning kernel and the lattice-metrics
    kernels, as a process has them that has run them or finds them in numba's cache."""
    learn(chain, path, LearningConfig(rows=10, cols=10, iterations=300))
    SomEngine(chain, path, LearningConfig()).load_metrics_kernel()


def breakdown(sizes: tuple[int, ...], rounds: int) -> dict[str, float]:
    """Print and return, per size, the processor time (ms, best of ``rounds`` interleaved) of
    the kernel alone over the whole schedule, of the rest of a run with no history row but
    the first and the last, and of the default history's other rows."""
    chain = load_chain()
    path = PtpPath.from_config(PathConfig())
    _compiled(chain, path)
    out: dict[str, float] = {}
    print(f"where somik.som.learn's processor time goes (ms, best of {rounds}); {_load()}")
    print("lattice  kernel  rest without history  history rows (rows)")
    for size in sizes:
        cfg = LearningConfig(rows=size, cols=size)
        engine = SomEngine(chain, path, cfg)
        targets = engine.targets(engine.planned_samples())
        n_t, alpha = engine.schedule.tables(engine.total)
        radius = engine.lattice_radius(n_t)

        def kernel_only(engine: SomEngine = engine, targets: object = targets,
                        radius: object = radius, alpha: np.ndarray = alpha) -> None:
            state = engine.initial_state()
            engine.model.learn(state, engine.model.weights(state), engine.grid, targets, radius,
                               alpha, engine.learning)  # fmt: skip

        calls = (kernel_only,
                 lambda cfg=cfg: SomEngine(chain, path, cfg,
                                           history_every=cfg.iterations + 1).run(),
                 lambda cfg=cfg: learn(chain, path, cfg))  # fmt: skip
        best = np.full(3, np.inf)
        for _ in range(rounds):
            best = np.minimum(best, [_timed(call)[1] for call in calls])
        kernel_s, bare_s, whole_s = best
        rows = len(learn(chain, path, cfg).history) - 2
        key = f"{size}x{size}"
        out[f"breakdown_kernel_ms_{key}"] = kernel_s * 1e3
        out[f"breakdown_rest_ms_{key}"] = (bare_s - kernel_s) * 1e3
        out[f"breakdown_history_ms_{key}"] = (whole_s - bare_s) * 1e3
        print(f"{key:7s}  {kernel_s * 1e3:6.1f}  {(bare_s - kernel_s) * 1e3:20.1f}  "
              f"{(whole_s - bare_s) * 1e3:12.1f} ({rows:2d})", flush=True)  # fmt: skip
    print("(a history row measures every evaluation sample, 4 per neuron, and each neuron's share"
          " of the path, in compiled kernels; the rest is mostly the targets, the first and "
          "last rows and the snapshot)")  # fmt: skip
    return out


def numbasom_train(size: int, targets: np.ndarray) -> float:
    """NumbaSOM's compiled training loop (as ``SOM.train`` calls it, without its printing) for
    ``len(targets)`` iterations of a ``size x size`` lattice; returns 1 (it runs them all)."""
    from numbasom import core

    core._som_calc((size, size), len(targets), targets, False)
    return 1.0


def _timed(call: Callable[[], float | object]) -> tuple[float, float]:
    """Wall and processor time of ``call()``, s, times the factor it returns where it is a
    trainer (:func:`minisom_train`, :func:`numbasom_train`; anything else: 1)."""
    wall, cpu = time.perf_counter(), time.process_time()
    scale = call()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    factor = scale if isinstance(scale, float) else 1.0
    return wall * factor, cpu * factor


def _load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def against(other: str, sizes: tuple[int, ...], rounds: int) -> dict[str, float]:
    """Print and return somik's and ``other``'s (``minisom`` or ``numbasom``) times per size,
    interleaved, and their ratios (wall and processor time)."""
    chain = load_chain()
    path = PtpPath.from_config(PathConfig())
    timer = minisom_train if other == "minisom" else numbasom_train
    name = {"minisom": "MiniSom", "numbasom": "NumbaSOM"}[other]
    _compiled(chain, path)
    out: dict[str, float] = {}
    print(f"somik.som.learn (default history) against {name}, the paper's scenario, "
          f"2x10^4 iterations; best of {rounds} interleaved rounds; {_load()}")  # fmt: skip
    print(f"lattice  somik ms  no history ms  {name:>8s} ms  ratio  no-history ratio  "
          "ratios of processor times (default, no history)")  # fmt: skip
    for size in sizes:
        cfg = LearningConfig(rows=size, cols=size)
        engine = SomEngine(chain, path, cfg)
        targets = np.ascontiguousarray(engine.targets(engine.planned_samples()).match)
        if other == "numbasom":
            timer(size, targets[:10])  # compiled before timing
        best = np.full((3, 2), np.inf)
        for _ in range(rounds):
            runs = (
                _timed(lambda cfg=cfg: learn(chain, path, cfg)),
                _timed(lambda cfg=cfg: SomEngine(chain, path, cfg,
                                                 history_every=cfg.iterations + 1).run()),
                _timed(lambda size=size, targets=targets: timer(size, targets)),
            )  # fmt: skip
            best = np.minimum(best, np.array(runs))
        (somik, somik_cpu), (bare, bare_cpu), (them, them_cpu) = best
        key = f"{size}x{size}"
        out[f"somik_learn_ms_{key}"] = somik * 1e3
        out[f"somik_no_history_ms_{key}"] = bare * 1e3
        out[f"{other}_ms_{key}"] = them * 1e3
        out[f"{other}_ratio_{key}"] = them / somik
        out[f"{other}_cpu_ratio_{key}"] = them_cpu / somik_cpu
        out[f"{other}_no_history_cpu_ratio_{key}"] = them_cpu / bare_cpu
        print(f"{key:7s}  {somik * 1e3:8.0f}  {bare * 1e3:13.0f}  {them * 1e3:11.0f}  "
              f"{them / somik:5.2f}  {them / bare:16.2f}  {them_cpu / somik_cpu:6.2f}  "
              f"{them_cpu / bare_cpu:6.2f}", flush=True)  # fmt: skip
    target = "10" if other == "minisom" else "1"
    print(f"(ratio = {name}'s time / somik's; target >= {target} at every size; {_load()})")
    return out


def _region_updates(engine: SomEngine, bmus: np.ndarray, radius: np.ndarray) -> int:
    """Neuron updates of iterations whose BMUs and lattice radii are given (Chebyshev, hard:
    the lattice's square around each BMU, clipped to the lattice)."""
    rows, cols = engine.learning.rows, engine.learning.cols
    bi, bj = np.divmod(bmus, cols)
    reach = np.floor(radius).astype(int)
    height = np.minimum(rows, bi + reach + 1) - np.maximum(0, bi - reach)
    width = np.minimum(cols, bj + reach + 1) - np.maximum(0, bj - reach)
    return int(np.sum(height * width))


@kernel()
def _libm_floor(x: np.ndarray) -> float:
    """The C library calls of one exact update (acos, sqrt, atan2, 2 sin, 2 cos) on each x."""
    total = 0.0
    for i in range(x.shape[0]):
        c = x[i]
        total += math.acos(c) + math.sqrt(1.0 - c * c) + math.atan2(c, 0.5 + c)
        total += math.sin(c) + math.cos(c) + math.sin(2.0 * c) + math.cos(2.0 * c)
    return total


def _best_cpu(call: Callable[[], object], rounds: int) -> float:
    """The least processor time of ``rounds`` calls of ``call`` (after one that may compile), s."""
    call()
    return fastest(call, rounds, time.process_time)


def update_floor_ns(rounds: int) -> float:
    """ns of processor time per neuron update of :func:`somik._kernels.exact_update_floor` on
    the paper's arm: a 10 x 10 lattice's seed-0 neurons, 1000 of its path targets, alpha 0.35."""
    engine = SomEngine(load_chain(), PtpPath.from_config(PathConfig()), LearningConfig())
    targets = engine.targets(engine.planned_samples()[:1000])
    arm = engine.model.arm
    lengths = np.asarray(arm.lengths, dtype=float)

    def one() -> None:
        theta = engine.initial_state()
        _kernels.exact_update_floor(theta, engine.model.weights(theta), lengths, float(arm.L0),
                                    engine.model.lower, engine.model.upper, targets.match,
                                    targets.phi, 0.35)  # fmt: skip

    return _best_cpu(one, rounds) / (len(targets) * len(engine.grid)) * 1e9


def phases(sizes: tuple[int, ...], rounds: int) -> dict[str, float]:
    """somik's kernel per neuron update in the first 1000 iterations and in the rest, and the
    two floors of an update, ns."""
    chain = load_chain()
    path = PtpPath.from_config(PathConfig())
    x = np.linspace(-0.9, 0.9, 100_000)
    libm = _best_cpu(lambda: _libm_floor(x), rounds) / len(x) * 1e9
    floor = update_floor_ns(rounds)
    out: dict[str, float] = {"update_floor_ns": floor, "libm_floor_ns": libm}
    print(f"floor of one update: its arithmetic alone {floor:.0f} ns (the kernel's exact step "
          f"and eq. (10) over a whole 10 x 10 lattice, nothing else); the C library's acos, "
          f"sqrt, atan2, 2 sin, 2 cos {libm:.0f} ns; processor time; {_load()}")  # fmt: skip
    print("lattice  first 1000 iterations: ns/update (updates, x floor)   the other 19,000: "
          "ns/update (updates, x floor)")  # fmt: skip
    for size in sizes:
        engine = SomEngine(chain, path, LearningConfig(rows=size, cols=size))
        targets = engine.targets(engine.planned_samples())
        n_t, alpha = engine.schedule.tables(engine.total)
        radius = np.asarray(engine.lattice_radius(n_t), dtype=float)
        model = engine.model
        cells = []
        state = engine.initial_state()
        weights = model.weights(state)
        for a, b in ((0, 1000), (1000, engine.total)):
            bmus = np.empty(b - a, dtype=np.int64)
            rows = np.arange(a, b)
            kept = (state.copy(), weights.copy())
            for k in range(a, b):  # the BMUs of this run, for the count of updates
                bmus[k - a] = model.learn(state, weights, engine.grid,
                                          targets.take(rows[k - a:k - a + 1]), radius[k:k + 1],
                                          alpha[k:k + 1], engine.learning)  # fmt: skip
            updates = _region_updates(engine, bmus, radius[a:b])
            learned = targets.take(rows)
            best = np.inf
            for _ in range(rounds):
                st, w = kept[0].copy(), kept[1].copy()
                start = time.process_time()
                model.learn(st, w, engine.grid, learned, radius[a:b], alpha[a:b],
                            engine.learning)  # fmt: skip
                best = min(best, time.process_time() - start)
            cells.append((best / updates * 1e9, updates))
            out[f"kernel_ns_per_update_{'first_1000' if a == 0 else 'rest'}_{size}x{size}"] = (
                best / updates * 1e9)
        (early, n_early), (late, n_late) = cells
        print(f"{size:3d}x{size:<3d}  {early:14.0f} ({n_early:9d}, {early / floor:4.1f} x)  "
              f"{late:20.0f} ({n_late:9d}, {late / floor:5.1f} x)", flush=True)  # fmt: skip
    print("(processor time per update: the BMU scan of every neuron and the window are in it, "
          "so the later rows' few updates each carry a whole scan)")  # fmt: skip
    return out
