"""The learned lattice's quality against the figures of the kernel before it was vectorised.

The vectorised exact step (a branch-free atan2, the wrist and its trigonometry by angle
addition) changes each update by rounding only; a run of 2x10^4 iterations amplifies such
differences as any change of rounding does (a BMU chosen differently once, the lattice's
folds settled elsewhere), so one seed's lattice is not the same to the bit, and its figures
move by about as much as from one seed to the next. What must not move is the quality: the
figures below are those of seeds 0-9 (the paper's scenario, 10 x 10, Table 1) measured with
the kernel before (commit 10a8fe1, each update's sin and cos taken of its new angles), and
the tolerances say how far the present kernel may be from them: the mean over the ten seeds
within 3 % (quantisation error), 0.03 (topographic error), 1.5 dead units and 0.02 of the
neurons within 1 cm; each seed within 12 %, 0.12, 6 dead units and 0.05. The branch-free atan2
the kernel's exact step uses is checked against the C library's.
"""

from __future__ import annotations

import numpy as np
import pytest

from somik import _kernels
from somik.config import LearningConfig, ReadoutConfig
from somik.readout import read_out
from somik.som import learn

BEFORE = {  # seed: (quantisation error mm, topographic error, dead units, within 1 cm)
    0: (3.2611, 0.235, 10, 0.92),
    1: (3.1551, 0.24, 9, 0.91),
    2: (3.3952, 0.2525, 10, 0.91),
    3: (3.2419, 0.23, 10, 0.93),
    4: (3.2830, 0.29, 10, 0.91),
    5: (3.2354, 0.2775, 10, 0.91),
    6: (3.1743, 0.2175, 9, 0.92),
    7: (3.6264, 0.195, 15, 0.89),
    8: (3.3259, 0.2075, 10, 0.92),
    9: (3.1870, 0.2275, 9, 0.93),
}


@pytest.fixture(scope="module")
def figures(chain, paper_path):
    out = {}
    for seed in BEFORE:
        snap = learn(chain, paper_path, LearningConfig(seed=seed))
        within = read_out(snap, chain, paper_path, ReadoutConfig()).metrics[
            "neurons_within_1cm_fraction"]
        out[seed] = (snap.quantisation_error * 1e3, snap.topographic_error, snap.dead_units,
                     within)  # fmt: skip
    return out


def test_each_seed_learns_a_lattice_as_good_as_before(figures) -> None:
    for seed, (qe, te, dead, within) in BEFORE.items():
        now = figures[seed]
        assert now[0] == pytest.approx(qe, rel=0.12), seed
        assert abs(now[1] - te) <= 0.12, seed
        assert abs(now[2] - dead) <= 6, seed
        assert abs(now[3] - within) <= 0.05, seed


def test_the_seeds_mean_quality_is_unchanged(figures) -> None:
    before = np.array(list(BEFORE.values()), dtype=float).mean(axis=0)
    now = np.array([figures[seed] for seed in BEFORE], dtype=float).mean(axis=0)
    assert now[0] == pytest.approx(before[0], rel=0.03)
    assert abs(now[1] - before[1]) <= 0.03
    assert abs(now[2] - before[2]) <= 1.5
    assert abs(now[3] - before[3]) <= 0.02


def test_a_seed_still_reproduces_to_the_bit(chain, paper_path, figures) -> None:
    snap = learn(chain, paper_path, LearningConfig(seed=3))
    assert (snap.quantisation_error * 1e3, snap.topographic_error, snap.dead_units) == (
        figures[3][:3])


def test_the_branch_free_atan2_is_the_c_librarys_within_two_units_in_the_last_place() -> None:
    import numba

    @numba.njit
    def atan2_all(y: np.ndarray, x: np.ndarray) -> np.ndarray:
        out = np.empty_like(y)
        for i in range(y.shape[0]):
            out[i] = _kernels._atan2(y[i], x[i])
        return out

    rng = np.random.default_rng(0)
    y = np.concatenate([rng.uniform(-1, 1, 20_000), rng.normal(0, 1e-3, 2000),
                        [0.0, 1.0, -1.0, 0.0, 1e-300, 3.0, -2.0, 0.5]])  # fmt: skip
    x = np.concatenate([rng.uniform(-1, 1, 20_000), rng.normal(0, 1e3, 2000),
                        [1.0, 0.0, 0.0, -1.0, -1.0, 3.0, -2.0, 0.5]])  # fmt: skip
    got = atan2_all(y, x)
    want = np.arctan2(y, x)
    assert np.all(np.abs(got - want) <= 2.0 * np.spacing(np.abs(want)) + 1e-300)
    assert got[-8] == 0.0 and got[-5] == pytest.approx(np.pi, abs=4e-16)
