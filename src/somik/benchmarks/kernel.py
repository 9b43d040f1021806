"""The SOM kernel alone against MiniSom at every lattice size from 10 x 10 to 100 x 100.

For each size, the kernel of the paper's arm (:func:`somik._kernels.train_planar` through its
model, no metrics, no history) runs the paper's whole schedule (Table 1, 2x10^4 iterations) on
the engine's own targets, the best of a few runs after one that may compile; MiniSom's
``train`` (the ``bench`` extra; bubble neighbourhood, one sample per iteration) runs on the
same wrist targets (at most 2000 of them from 50 x 50 up: its cost per iteration does not
depend on the iteration), the best of as many runs. The ratio is taken within one run of this
benchmark, so the machine's load weighs on both.
"""

from __future__ import annotations

import os
import time

import numpy as np

from somik.benchmarks import others
from somik.config import LearningConfig, PathConfig
from somik.path import PtpPath
from somik.robot import load_chain
from somik.som import SomEngine

SIZES = (10, 20, 50, 100)
"""Lattice sizes (rows = columns) measured."""


def _kernel_rate(engine: SomEngine, repeats: int) -> float:
    """Iterations/s of the model's learning kernel alone over the engine's whole schedule."""
    total = engine.total
    targets = engine.targets(engine.planned_samples())
    n_t, alpha = engine.schedule.tables(total, start=0)
    model = engine.model
    best = np.inf
    for _ in range(repeats + 1):  # the first call may compile
        state = engine.initial_state()
        weights = model.weights(state)
        start = time.perf_counter()
        model.learn(
            state, weights, engine.grid, targets, engine.lattice_radius(n_t), alpha, engine.learning
        )
        best = min(best, time.perf_counter() - start)
    return total / best


def _minisom_rate_at(size: int, targets: np.ndarray, repeats: int) -> float:
    """MiniSom iterations/s on a ``size x size`` map over (at most 2000 of) ``targets``."""
    best = np.inf
    for seed in range(repeats):
        start = time.perf_counter()
        scale = others.minisom_train(size, targets, seed)
        best = min(best, (time.perf_counter() - start) * scale)
    return len(targets) / best


def kernel_vs_minisom(sizes: tuple[int, ...], repeats: int) -> dict[str, float]:
    """Print and return the kernel's and MiniSom's iterations/s and their ratio per size."""
    chain = load_chain()
    path = PtpPath.from_config(PathConfig())
    out: dict[str, float] = {}
    print("lattice   somik kernel iterations/s   MiniSom iterations/s   ratio (target >= 10x)")
    for size in sizes:
        engine = SomEngine(chain, path, LearningConfig(rows=size, cols=size))
        somik = _kernel_rate(engine, repeats)
        targets = engine.targets(engine.planned_samples()).match
        minisom = _minisom_rate_at(size, targets, repeats)
        out[f"kernel_iterations_per_s_{size}x{size}"] = somik
        out[f"minisom_iterations_per_s_{size}x{size}"] = minisom
        out[f"kernel_ratio_{size}x{size}"] = somik / minisom
        print(f"{size:3d}x{size:<3d}  {somik:27.0f}   {minisom:20.0f}   {somik / minisom:6.1f} x")
    return out


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the kernel's and MiniSom's iterations/s and their ratios."""
    if hasattr(os, "getloadavg"):
        print(f"load average at start: {os.getloadavg()[0]:.1f}")
    return kernel_vs_minisom(SIZES, 2 if quick else 5)
