"""``somik bench --only numbasom``: :func:`somik.som.learn` against NumbaSOM at every lattice
size from 10 x 10 to 100 x 100, the learning kernel's cost per neuron update in its two
phases against the arithmetic floor of one update, and where a run's processor time goes
(kernel, the rest, the history; :mod:`somik.benchmarks.others`)."""

from __future__ import annotations

from somik.benchmarks import others


def run(quick: bool = False) -> dict[str, float]:
    """Print and return somik's and NumbaSOM's times and ratios per size, the phases and the
    breakdown."""
    rounds = 1 if quick else 3
    out = others.against("numbasom", others.SIZES, rounds)
    out.update(others.phases(others.SIZES[:2] if quick else others.SIZES, rounds))
    out.update(others.breakdown(others.SIZES[:2] if quick else others.SIZES, rounds))
    return out
