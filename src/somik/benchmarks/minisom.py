"""``somik bench --only minisom``: :func:`somik.som.learn` with its default metrics history
against MiniSom at every lattice size from 10 x 10 to 100 x 100 (:mod:`somik.benchmarks.others`)."""

from __future__ import annotations

from somik.benchmarks import others


def run(quick: bool = False) -> dict[str, float]:
    """Print and return somik's and MiniSom's times and their ratios per size."""
    return others.against("minisom", others.SIZES, 1 if quick else 3)
