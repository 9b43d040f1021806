"""Each neuron's share of the path, and dead units that do not depend on how many samples
measure them (somik.shares)."""

from __future__ import annotations

import numpy as np
import pytest

from somik.config import LearningConfig, PathConfig
from somik.path import PtpPath
from somik.schedule import apply_preset
from somik.shares import nearest_numpy, path_shares
from somik.som import SomEngine


def _shares(weights: np.ndarray, ends: np.ndarray, samples: int = 2) -> np.ndarray:
    """Shares on the straight path between ``ends (2, d)`` measured from ``samples``."""
    s = np.linspace(0.0, 1.0, samples)

    def line(s: np.ndarray) -> np.ndarray:
        return ends[0] + s[:, None] * (ends[1] - ends[0])

    return path_shares(weights, line, s, line(s), nearest_numpy(weights, line(s)))


def test_shares_of_neurons_on_the_line_by_hand() -> None:
    """Neurons at x = 0, 1, 2, 3 and a path from 0 to 3 given by its two ends only: the
    Voronoi boundaries at 0.5, 1.5, 2.5 give 1/6, 1/3, 1/3, 1/6, none dead; a neuron
    off the line by 2 (its cell never meets it) and one that ties another win nothing."""
    w = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [1.5, 2.0], [1.0, 0.0]])
    share = _shares(w, np.array([[0.0, 0.0], [3.0, 0.0]]))
    np.testing.assert_allclose(share, [1 / 6, 1 / 3, 1 / 3, 1 / 6, 0.0, 0.0], atol=1e-15)
    # a sliver: a neuron just off the line between two samples that both go to others
    w = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.3]])
    share = _shares(w, np.array([[0.0, 0.0], [1.0, 0.0]]))
    # the point (0.5 +- u, 0) is nearer (0.5, 0.3) than both ends' neurons where
    # u^2 + 0.09 < (0.5 - u)^2, i.e. u < 0.16: an interval of 0.32 around the middle
    np.testing.assert_allclose(share, [0.34, 0.34, 0.32], atol=1e-12)


def test_shares_sum_to_the_path_and_match_a_fine_sampling() -> None:
    rng = np.random.default_rng(4)
    w = rng.uniform(-1, 1, (60, 2))
    ends = np.array([[-1.0, -0.3], [1.0, 0.4]])
    share = _shares(w, ends, 9)
    assert share.sum() == pytest.approx(1.0, abs=1e-12)
    fine = ends[0] + np.linspace(0, 1, 200_001)[:, None] * (ends[1] - ends[0])
    counted = np.bincount(nearest_numpy(w, fine), minlength=60) / len(fine)
    np.testing.assert_allclose(share, counted, atol=2e-5)


@pytest.mark.parametrize("preset", ["paper", "unsuitable"])
def test_dead_units_do_not_depend_on_the_number_of_samples(chain, preset) -> None:
    """The same lattice measured on 4, 10, 40 and 100 samples per neuron: the dead units
    differ by at most one (the samples' own BMUs counted 37, 27.5, 19.5, 18.5 for
    `unsuitable`: a clump's neurons each win a sliver between two samples)."""
    path = PtpPath.from_config(PathConfig())
    learning = apply_preset(LearningConfig(seed=1), preset)
    final = SomEngine(chain, path, learning).run()
    counts = []
    for per_neuron in (4, 10, 40, 100):
        engine = SomEngine(chain, path, learning, eval_samples=per_neuron * 100)
        engine.run()
        snap = engine.snapshot()
        np.testing.assert_allclose(snap.q, final.q, atol=1e-12)
        assert snap.path_share.sum() == pytest.approx(1.0, abs=1e-9)
        assert snap.dead_units == np.count_nonzero(snap.path_share == 0)
        counts.append(snap.dead_units)
    assert max(counts) - min(counts) <= 1, counts
