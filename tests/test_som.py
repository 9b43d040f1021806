"""The SOM engine: exact BMU and update on hand-set lattices, the JIT kernel against its numpy
reference, neighbourhood options, reproducibility, learning, joint limits, general chains."""

from __future__ import annotations

import dataclasses
import math
import threading
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from somik import _kernels, _metrics_kernels
from somik.config import TABLE_1, LearningConfig, PathConfig, Phase
from somik.errors import SomikError
from somik.path import PtpPath
from somik.robot import load_chain, planar_view
from somik.schedule import apply_preset
from somik.som import (
    SomEngine,
    eval_samples_for,
    history_every_for,
    learn,
    neighbourhood_radius,
)

L0, L1, L2, L3 = 0.35, 0.21, 0.16, 0.25
LENGTHS = np.array([L1, L2, L3])
NO_LIMIT = np.full(3, np.inf)


def grid_of(rows: int, cols: int) -> np.ndarray:
    i, j = np.divmod(np.arange(rows * cols), cols)
    return np.stack([i, j], axis=1).astype(float)


def run_kernel(theta, grid, target_wrist, target_phi, radius, alpha, **options):
    """One call of the JIT kernel on copies; returns (theta, wrist, last bmu). The damped
    least-squares realisation of eq. (4) unless ``exact=True``."""
    theta = np.array(theta, dtype=float)
    wrist = _kernels.wrist_positions(theta, LENGTHS, L0)
    T = len(target_phi)
    bmu = _kernels.train_planar(
        theta,
        wrist,
        grid,
        LENGTHS,
        L0,
        options.get("lower", -NO_LIMIT),
        options.get("upper", NO_LIMIT),
        np.asarray(target_wrist, dtype=float).reshape(T, 2),
        np.asarray(target_phi, dtype=float),
        np.full(T, float(radius)),
        np.full(T, float(alpha)),
        options.get("euclidean", False),
        options.get("gaussian", False),
        options.get("damping", 1e-9),
        options.get("orient", True),
        options.get("exact", False),
    )
    return theta, wrist, bmu


# --------------------------------------------------------------------------------------------
# hand-set lattices


def test_wrist_and_tip_are_eq_8() -> None:
    theta = np.array([[0.0, 0.0, 0.0], [math.pi / 2, 0.0, 0.0], [0.0, math.pi / 2, math.pi / 2]])
    np.testing.assert_allclose(
        _kernels.wrist_positions(theta, LENGTHS, L0),
        [[0.0, L0 + L1 + L2], [L1 + L2, L0], [L2, L0 + L1]],
        atol=1e-15,
    )
    np.testing.assert_allclose(
        _kernels.tip_positions(theta, LENGTHS, L0),
        [[0.0, L0 + L1 + L2 + L3], [L1 + L2 + L3, L0], [L2, L0 + L1 - L3]],
        atol=1e-15,
    )


def test_bmu_and_update_on_a_hand_set_lattice() -> None:
    # three neurons: straight up, bent to +r at the shoulder, elbow at 90 deg
    theta0 = np.array([[0.0, 0.0, 0.0], [math.pi / 2, 0.0, 0.0], [0.0, math.pi / 2, 0.1]])
    grid = grid_of(1, 3)
    # target near neuron 2's wrist (L2, L0 + L1) = (0.16, 0.56)
    e = np.array([0.001, -0.002])
    target = np.array([L2, L0 + L1]) + e
    phi_target = 2.0
    theta, wrist, bmu = run_kernel(theta0, grid, [target], [phi_target], radius=0, alpha=0.5)
    assert bmu == 2
    np.testing.assert_array_equal(theta[:2], theta0[:2])  # radius 0: only the BMU moves
    # at theta = (0, pi/2) the wrist Jacobian is [[L1, 0], [-L2, -L2]]; damping ~0 -> J^-1
    J = np.array([[L1, 0.0], [-L2, -L2]])
    dtheta = np.linalg.solve(J, 0.5 * e)
    np.testing.assert_allclose(theta[2, :2], theta0[2, :2] + dtheta, rtol=0, atol=1e-14)
    # eq. (10) after the wrist step: theta3 += alpha (phi_target - phi)
    phi = theta[2, 0] + theta[2, 1] + theta0[2, 2]
    np.testing.assert_allclose(theta[2, 2], theta0[2, 2] + 0.5 * (phi_target - phi), atol=1e-15)
    np.testing.assert_allclose(wrist, _kernels.wrist_positions(theta, LENGTHS, L0), atol=0)


def test_first_of_equal_distances_wins_and_alpha_one_reaches_small_targets() -> None:
    theta0 = np.array([[0.3, 0.4, 0.0], [0.3, 0.4, 0.0]])
    w0 = _kernels.wrist_positions(theta0, LENGTHS, L0)[0]
    target = w0 + np.array([1e-7, 1e-7])
    theta, wrist, bmu = run_kernel(theta0, grid_of(1, 2), [target], [0.7], radius=0, alpha=1.0)
    assert bmu == 0
    np.testing.assert_allclose(wrist[0], target, atol=1e-12)  # linear regime: exact step
    assert theta[0].sum() == pytest.approx(0.7, abs=1e-15)  # alpha 1: phi reaches its target
    np.testing.assert_array_equal(theta[1], theta0[1])


def test_wrist_joint_goes_the_way_its_limits_allow() -> None:
    # phi error of +100 deg with the wrist at +140 deg of a +-150 deg joint: +100 would pass the
    # limit, so eq. (10) takes the same orientation the other way round (-260 deg)
    lower = np.radians([-150.0, -150.0, -150.0])
    upper = -lower
    theta0 = np.array([[0.0, 0.0, math.radians(140.0)]])
    wrist0 = _kernels.wrist_positions(theta0, LENGTHS, L0)[0]
    theta, _, _ = run_kernel(
        theta0, grid_of(1, 1), [wrist0], [math.radians(240.0)], 0, 0.5, lower=lower, upper=upper
    )
    np.testing.assert_allclose(np.degrees(theta[0, 2]), 140.0 - 0.5 * 260.0, atol=1e-9)
    # no representative inside the limits: the goal is clipped to the nearer limit
    theta, _, _ = run_kernel(
        theta0, grid_of(1, 1), [wrist0], [math.radians(165.0)], 0, 1.0, lower=lower, upper=upper
    )
    np.testing.assert_allclose(np.degrees(theta[0, 2]), 150.0, atol=1e-9)


def test_joint_limits_hold_for_targets_out_of_reach() -> None:
    rng = np.random.default_rng(1)
    lower = np.radians([-120.0, -150.0, -150.0])
    upper = -lower
    theta0 = rng.uniform(lower, upper, (25, 3))
    targets = rng.uniform(-2.0, 2.0, (200, 2))  # mostly out of reach
    for exact in (False, True):
        theta, _, _ = run_kernel(theta0, grid_of(5, 5), targets, rng.uniform(-7, 7, 200), 2, 0.9,
                                 lower=lower, upper=upper, damping=0.05, exact=exact)  # fmt: skip
        assert np.all(theta >= lower) and np.all(theta <= upper)


LIMITS = np.radians([120.0, 150.0, 150.0])


@pytest.mark.parametrize("elbow", [0.9, -0.9])
def test_exact_step_puts_the_wrist_on_eq_4(elbow) -> None:
    # eq. (4) exactly: the wrist lands on W + h (X - W), however far X is, on the neuron's branch
    theta0 = np.array([[0.3, elbow, 0.2], [-0.4, elbow, 0.0]])
    w0 = _kernels.wrist_positions(theta0, LENGTHS, L0)
    target = np.array([0.12, 0.62])
    for h in (0.05, 0.35, 0.9):
        theta, wrist, _ = run_kernel(theta0, grid_of(1, 2), [target], [1.0], 1, h, exact=True,
                                       lower=-LIMITS, upper=LIMITS)  # fmt: skip
        np.testing.assert_allclose(wrist, w0 + h * (target - w0), rtol=0, atol=1e-15)
        assert np.all(np.sign(theta[:, 1]) == np.sign(elbow))  # the branch is kept
        phi = theta0[:, 2] + theta[:, 0] + theta[:, 1]  # eq. (10) after the wrist step
        np.testing.assert_allclose(theta[:, 2], theta0[:, 2] + h * (1.0 - phi), atol=1e-15)


@numba.njit
def _best_matching_unit(wrist, xr, xz, bits):  # the kernel's helper has no Python entry
    return _kernels._best_matching_unit(wrist, xr, xz, bits)  # of its own


def test_exact_step_clamps_into_the_annulus_the_elbow_limits_reach() -> None:
    # cos(elbow) over the elbow's range: +-150 deg reaches from folded to 150 deg to stretched
    assert _kernels.elbow_cosine_range(-LIMITS[1], LIMITS[1]) == (math.cos(LIMITS[1]), 1.0)
    assert _kernels.elbow_cosine_range(-np.inf, np.inf) == (-1.0, 1.0)
    assert _kernels.elbow_cosine_range(-4.0, -3.0) == (-1.0, math.cos(-4.0))
    assert _kernels.elbow_cosine_range(0.5, 1.0) == (math.cos(1.0), math.cos(0.5))
    inner = math.sqrt(L1**2 + L2**2 + 2 * L1 * L2 * math.cos(LIMITS[1]))
    theta0 = np.array([[0.2, 0.5, 0.0], [0.2, -0.5, 0.0]])
    shoulder = np.array([0.0, L0])
    # beyond reach: stretched toward the target; inside the inner circle: on it, elbow at its
    # limit (either branch)
    for target, radius, elbow in (
        ((0.9, 0.9), L1 + L2, 0.0),
        ((0.02, L0 + 0.03), inner, LIMITS[1]),
    ):
        theta, wrist, _ = run_kernel(theta0, grid_of(1, 2), [target], [0.0], 1, 1.0, exact=True,
                                     lower=-LIMITS, upper=LIMITS)  # fmt: skip
        direction = (np.array(target) - shoulder) / np.linalg.norm(np.array(target) - shoulder)
        np.testing.assert_allclose(wrist, [shoulder + radius * direction] * 2, atol=1e-15)
        np.testing.assert_array_equal(np.abs(theta[:, 1]), [elbow, elbow])
        assert np.all(np.abs(theta) <= LIMITS)


def test_exact_step_takes_the_other_branch_or_falls_back_to_dls() -> None:
    # the wrist target straight ahead at (0.3, L0): elbow-up needs the shoulder at
    # 90 - 37.8 = 52 deg, elbow-down at 128 deg, beyond a 120 deg shoulder limit
    target = np.array([0.3, L0])
    c2 = (0.3**2 - L1**2 - L2**2) / (2 * L1 * L2)
    e = math.acos(c2)
    up = math.pi / 2 - math.atan2(L2 * math.sin(e), L1 + L2 * math.cos(e))
    theta0 = np.array([[1.2, -0.3, 0.0]])  # elbow-down
    theta, wrist, _ = run_kernel(theta0, grid_of(1, 1), [target], [0.0], 0, 1.0, exact=True,
                                 lower=-LIMITS, upper=LIMITS)  # fmt: skip
    np.testing.assert_allclose(theta[0, :2], [up, e], atol=1e-12)  # switched to elbow-up
    np.testing.assert_allclose(wrist[0], target, atol=1e-15)
    # a shoulder range that excludes both branches: the clipped least-squares step instead
    lower, upper = np.radians([60.0, -150.0, -150.0]), np.radians([70.0, 150.0, 150.0])
    theta0 = np.array([[math.radians(65.0), -0.3, 0.0]])
    opts = dict(lower=lower, upper=upper, damping=0.05, orient=False)
    exact, _, _ = run_kernel(theta0, grid_of(1, 1), [target], [0.0], 0, 0.5, exact=True, **opts)
    dls, _, _ = run_kernel(theta0, grid_of(1, 1), [target], [0.0], 0, 0.5, **opts)
    np.testing.assert_array_equal(exact, dls)
    assert np.any(exact != theta0)


def test_other_planar_chains_take_the_dls_step() -> None:
    # four planar joints (three position the wrist): no closed form, exact=True is the DLS step
    lengths = np.array([0.2, 0.15, 0.1, 0.05])
    rng = np.random.default_rng(3)
    theta0 = rng.uniform(-1.0, 1.0, (9, 4))
    targets = rng.uniform(-0.3, 0.3, (30, 2)) + np.array([0.0, L0 + 0.2])
    runs = []
    for exact in (False, True):
        theta = theta0.copy()
        wrist = _kernels.wrist_positions(theta, lengths, L0)
        _kernels.train_planar(theta, wrist, grid_of(3, 3), lengths, L0, np.full(4, -3.0),
                              np.full(4, 3.0), targets, np.zeros(30), np.full(30, 1.0),
                              np.full(30, 0.3), False, False, 0.05, True, exact)  # fmt: skip
        runs.append(theta)
    assert np.any(runs[0] != theta0)
    np.testing.assert_array_equal(runs[0], runs[1])


# --------------------------------------------------------------------------------------------
# neighbourhood


@pytest.mark.parametrize(
    ("euclidean", "gaussian", "radius", "expected"),
    [
        # 5x5 lattice, BMU in the middle: rows of the (5, 5) weight map / alpha
        (False, False, 1.0, "00000 01110 01110 01110 00000"),
        (True, False, 1.0, "00000 00100 01110 00100 00000"),
        (True, False, 1.5, "00000 01110 01110 01110 00000"),
        (False, False, 0.0, "00000 00000 00100 00000 00000"),
        (False, False, 20.0, "11111 11111 11111 11111 11111"),
    ],
)
def test_hard_neighbourhood(euclidean, gaussian, radius, expected) -> None:
    h = _kernels.neighbourhood_weights(grid_of(5, 5), 12, radius, 0.3, euclidean, gaussian)
    want = np.array([[int(c) for c in row] for row in expected.split()], dtype=float) * 0.3
    np.testing.assert_array_equal(h.reshape(5, 5), want)


def test_gaussian_neighbourhood() -> None:
    grid = grid_of(9, 9)
    h = _kernels.neighbourhood_weights(grid, 40, 1.0, 0.5, True, True).reshape(9, 9)
    assert h[4, 4] == 0.5
    assert h[4, 5] == pytest.approx(0.5 * math.exp(-0.5))
    assert h[5, 5] == pytest.approx(0.5 * math.exp(-1.0))  # Euclidean d^2 = 2
    assert h[4, 7] == pytest.approx(0.5 * math.exp(-4.5))  # d = 3 = 3 sigma: still moves
    assert h[4, 8] == 0.0 and h[0, 0] == 0.0  # beyond 3 sigma
    hc = _kernels.neighbourhood_weights(grid, 40, 1.0, 0.5, False, True).reshape(9, 9)
    assert hc[5, 5] == pytest.approx(0.5 * math.exp(-0.5))  # Chebyshev: the diagonal is d = 1


@pytest.mark.parametrize("gaussian", [False, True])
def test_tiny_radius_moves_the_bmu_only(gaussian) -> None:
    h = _kernels.neighbourhood_weights(grid_of(3, 3), 4, 1e-300, 0.4, True, gaussian)
    np.testing.assert_array_equal(h, np.where(np.arange(9) == 4, 0.4, 0.0))
    theta0 = np.zeros((9, 3)) + np.linspace(-0.5, 0.5, 9)[:, None]
    wrist0 = _kernels.wrist_positions(theta0, LENGTHS, L0)
    theta, _, bmu = run_kernel(theta0, grid_of(3, 3), [wrist0[4]], [0.3], 1e-300, 0.4,
                               euclidean=True, gaussian=gaussian)  # fmt: skip
    assert bmu == 4
    np.testing.assert_array_equal(np.any(theta != theta0, axis=1), np.arange(9) == 4)


@pytest.mark.parametrize(("euclidean", "gaussian"), [(False, False), (True, False), (True, True)])
def test_kernel_moves_exactly_the_neighbourhood(euclidean, gaussian) -> None:
    rng = np.random.default_rng(2)
    theta0 = rng.uniform(-1.0, 1.0, (25, 3))
    grid = grid_of(5, 5)
    wrist0 = _kernels.wrist_positions(theta0, LENGTHS, L0)
    target = wrist0[12] + 1e-4  # neuron 12 (the middle) is the BMU
    theta, _, bmu = run_kernel(
        theta0, grid, [target], [0.0], 1.0, 0.2, euclidean=euclidean, gaussian=gaussian
    )
    assert bmu == 12
    moved = np.any(theta != theta0, axis=1)
    h = _kernels.neighbourhood_weights(grid, 12, 1.0, 0.2, euclidean, gaussian)
    np.testing.assert_array_equal(moved, h > 0)
    assert moved.sum() == (25 if gaussian else 5 if euclidean else 9)


# --------------------------------------------------------------------------------------------
# JIT kernel == numpy reference


@pytest.mark.parametrize("exact", [False, True])
@pytest.mark.parametrize(
    ("euclidean", "gaussian"), [(False, False), (True, False), (False, True), (True, True)]
)
def test_jit_equals_numpy_reference(euclidean, gaussian, exact) -> None:
    rng = np.random.default_rng(0)
    lower = np.radians([-120.0, -150.0, -150.0])
    upper = -lower
    theta0 = rng.uniform(lower, upper, (100, 3))
    T = 300
    s = rng.random(T)
    path = PtpPath.from_config(PathConfig())
    _, r, z = path.plane(s)
    phi = path.phi(s)
    target = np.stack([r - L3 * np.sin(phi), z - L3 * np.cos(phi)], axis=1)
    # a schedule that does not shrink the lattice to a point (neurons stay distinguishable,
    # so rounding differences cannot flip a BMU)
    radius = np.where(np.arange(T) < 150, 2.0, np.where(np.arange(T) < 250, 1.0, 0.0))
    alpha = np.where(np.arange(T) < 150, 0.3, 0.1)
    args = (grid_of(10, 10), LENGTHS, L0, lower, upper, target, phi, radius, alpha)
    opts = (euclidean, gaussian, 0.05, True, exact)
    theta = theta0.copy()
    wrist = _kernels.wrist_positions(theta, LENGTHS, L0)
    _kernels.train_planar(theta, wrist, *args, *opts)
    reference = _kernels.train_planar_reference(theta0, *args, *opts)
    assert np.max(np.abs(theta - theta0)) > 0.1  # it learned something
    np.testing.assert_allclose(theta, reference, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# the engine on the bundled arm


@pytest.fixture(scope="module")
def paper_run(chain, paper_path):
    return learn(chain, paper_path, LearningConfig())


def test_paper_run_learns(paper_run) -> None:
    snap = paper_run
    assert snap.iteration == snap.total == 20_000 and snap.done
    assert (snap.radius, snap.alpha) == (0.0, 0.05)
    h = snap.history
    assert h[0, 0] == 0 and h[-1, 0] == 20_000 and np.all(np.diff(h[:, 0]) > 0)
    assert h[0, 1] > 0.1  # random initial lattice: tens of centimetres
    assert snap.quantisation_error < 0.01 < h[0, 1] / 10
    assert snap.quantisation_error == h[-1, 1]
    assert 0.0 <= snap.topographic_error <= 1.0 and 0 <= snap.dead_units < 100


def test_snapshot_is_consistent_with_forward_kinematics(chain, paper_run) -> None:
    snap = paper_run
    assert snap.q.shape == (10, 10, 4) and snap.p_tip.shape == snap.p_wrist.shape == (10, 10, 3)
    frames = chain.fk(snap.q.reshape(-1, 4))
    np.testing.assert_allclose(frames[:, -1, :3, 3], snap.p_tip.reshape(-1, 3), atol=1e-12)
    np.testing.assert_allclose(frames[:, 3, :3, 3], snap.p_wrist.reshape(-1, 3), atol=1e-12)
    np.testing.assert_array_equal(snap.q[..., 0], 0.0)  # the paper's path lies in the x-z plane
    assert snap.bmu is not None and snap.neighbourhood.sum() == 1  # N = 0 at the end
    assert snap.neighbourhood[snap.bmu]
    assert not snap.q.flags.writeable


def test_joint_limits_respected(chain, paper_run) -> None:
    q = paper_run.q.reshape(-1, 4)
    assert np.all(q >= chain.lower) and np.all(q <= chain.upper)


def test_seeds_reproduce_bit_for_bit(chain, paper_path, paper_run) -> None:
    again = learn(chain, paper_path, LearningConfig())
    np.testing.assert_array_equal(again.q, paper_run.q)
    np.testing.assert_array_equal(again.history, paper_run.history)
    other = learn(chain, paper_path, LearningConfig(seed=1))
    assert np.any(other.q != paper_run.q)


def test_steps_in_pieces_equal_one_run_and_reset_restarts(chain, paper_path) -> None:
    cfg = LearningConfig(iterations=1_200)
    whole = SomEngine(chain, paper_path, cfg).run()
    engine = SomEngine(chain, paper_path, cfg)
    first = engine.snapshot()
    assert first.iteration == 0 and first.bmu is None and not first.neighbourhood.any()
    for n in (1, 99, 0, 1, 350, 2_000):
        snap = engine.step(n)
    assert snap.iteration == 1_200 and engine.done
    np.testing.assert_array_equal(snap.q, whole.q)
    np.testing.assert_array_equal(snap.history, whole.history)
    engine.reset()
    np.testing.assert_array_equal(engine.snapshot().q, first.q)
    s = engine.planned_samples()
    assert s.shape == (1_200,)
    np.testing.assert_array_equal(engine.step(3).p_world_target, paper_path.point(s[2]))
    np.testing.assert_array_equal(engine.run().q, whole.q)


def test_snapshot_radius_and_alpha_follow_table_1(chain, paper_path) -> None:
    engine = SomEngine(chain, paper_path, LearningConfig(iterations=600))
    assert (engine.snapshot().radius, engine.snapshot().alpha) == (20, 0.35)
    assert (engine.step(100).radius, engine.snapshot().alpha) == (20, 0.35)  # t = 99 done
    assert (engine.step(1).radius, engine.snapshot().alpha) == (16, 0.25)  # t = 100 done
    snap = engine.step(400)
    assert (snap.radius, snap.alpha) == (11, 0.20)
    i, j = np.indices((10, 10))
    # N = 11 is the width of the region (default): Chebyshev radius 5.5 around the BMU
    bi, bj = snap.bmu
    np.testing.assert_array_equal(snap.neighbourhood, np.maximum(abs(i - bi), abs(j - bj)) <= 5)
    for n, cheb in ((1_000, 3), (2_000, 1)):  # N = 7 and N = 3: Chebyshev radius 3.5 and 1.5
        snap = SomEngine(chain, paper_path, LearningConfig(iterations=n + 1)).run()
        bi, bj = snap.bmu
        mask = np.maximum(abs(i - bi), abs(j - bj)) <= cheb
        np.testing.assert_array_equal(snap.neighbourhood, mask)
    # read as a radius, N = 11 moves the whole 10 x 10 lattice from any BMU
    cfg = LearningConfig(iterations=600, neighbourhood_n="radius")
    assert SomEngine(chain, paper_path, cfg).step(501).neighbourhood.all()


# Table 1's N on a 10 x 10 lattice, BMU in the corner (0, 0): the side of the square of neurons
# that moves, per reading of N (a 30 x 30 lattice for "scaled", whose N is a width on the
# paper's 10 x 10 lattice)
TABLE_1_N = (20, 16, 11, 7, 3, 0)


@pytest.mark.parametrize(
    ("reading", "side", "sides"),
    [
        ("width", 10, (10, 9, 6, 4, 2, 1)),  # radius N / 2: 10, 8, 5.5, 3.5, 1.5, 0
        ("radius", 10, (10, 10, 10, 8, 4, 1)),  # 20, 16 and 11 all move the whole lattice
        ("area", 10, (2, 2, 2, 1, 1, 1)),  # (sqrt(N) - 1) / 2: 1.74, 1.5, 1.16, 0.82, 0.37, 0
        ("scaled", 10, (10, 9, 6, 4, 2, 1)),  # the width on the paper's lattice
        ("scaled", 30, (30, 25, 17, 11, 5, 1)),  # radius 3 N / 2: 30, 24, 16.5, 10.5, 4.5, 0
    ],
)
def test_each_reading_of_n_moves_exactly_its_square(reading, side, sides) -> None:
    grid = grid_of(side, side)
    i, j = np.indices((side, side))
    moved = []
    for n, k in zip(TABLE_1_N, sides, strict=True):
        radius = neighbourhood_radius(float(n), reading, side, side)
        h = _kernels.neighbourhood_weights(grid, 0, radius, 0.3, False, False).reshape(side, side)
        np.testing.assert_array_equal(h > 0, np.maximum(i, j) < k)
        assert np.all(h[h > 0] == 0.3)
        moved.append(int(np.count_nonzero(h)))
    rows_differ = len(set(moved)) == len(TABLE_1_N)
    assert rows_differ == (reading in ("width", "scaled")), moved


def test_with_the_default_reading_every_row_of_table_1_acts_differently() -> None:
    # the mean number of neurons moved over every BMU of the 10 x 10 lattice falls row by row
    grid = grid_of(10, 10)

    def mean_moved(reading: str, n: float) -> float:
        r = neighbourhood_radius(n, reading, 10, 10)
        return np.mean([np.count_nonzero(_kernels.neighbourhood_weights(
            grid, b, r, 1.0, False, False)) for b in range(100)])  # fmt: skip

    width = [mean_moved(LearningConfig().neighbourhood_n, n) for n in TABLE_1_N]
    assert np.all(np.diff(width) < 0), width
    radius = [mean_moved("radius", n) for n in TABLE_1_N]
    assert radius[0] == radius[1] == radius[2] == 100.0


def test_eval_samples_follow_the_lattice(chain, paper_path) -> None:
    # dead units count neurons that win no evaluation sample: at least 4 samples per neuron
    assert eval_samples_for(100) == 400 and eval_samples_for(900) == 3_600
    engine = SomEngine(chain, paper_path, LearningConfig(rows=30, cols=30, iterations=1))
    assert engine.eval_samples == 3_600
    snap = engine.snapshot()
    assert 0 <= snap.dead_units < 900


def test_cycle_sampling_visits_the_samples_in_order(chain, paper_path) -> None:
    cfg = LearningConfig(iterations=7, sampling="cycle", cycle_samples=5)
    engine = SomEngine(chain, paper_path, cfg)
    targets = [engine.step(1).p_world_target for _ in range(7)]
    s = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 0.0, 0.25])
    np.testing.assert_allclose(targets, paper_path.point(s), atol=1e-15)


def test_sweep_sampling_goes_once_from_start_to_end(chain, paper_path) -> None:
    engine = SomEngine(chain, paper_path, LearningConfig(iterations=5, sampling="sweep"))
    np.testing.assert_array_equal(engine.planned_samples(), [0.0, 0.25, 0.5, 0.75, 1.0])
    targets = [engine.step(1).p_world_target for _ in range(5)]
    np.testing.assert_allclose(targets, paper_path.point(engine.planned_samples()), atol=1e-15)


def test_snapshots_from_another_thread_are_whole(chain, paper_path) -> None:
    engine = SomEngine(chain, paper_path, LearningConfig(iterations=3_000))
    seen = []
    worker = threading.Thread(target=lambda: [engine.step(100) for _ in range(30)])
    worker.start()
    while worker.is_alive():
        seen.append(engine.snapshot())
    worker.join()
    seen.append(engine.snapshot())
    for snap in seen[:: max(1, len(seen) // 20)] + seen[-1:]:
        # each snapshot is internally consistent: its tips follow from its own angles
        assert snap.iteration % 100 == 0
        assert snap.history[-1, 0] <= snap.iteration
        tips = chain.tool_position(snap.q.reshape(-1, 4))
        np.testing.assert_allclose(tips, snap.p_tip.reshape(-1, 3), atol=1e-12)
    assert seen[-1].iteration == 3_000


def test_three_dimensional_path_turns_the_waist(chain) -> None:
    path = PtpPath(np.array([0.3, 0.3, 0.6]), np.array([0.3, -0.3, 0.6]), 1.0, 1.0)
    snap = SomEngine(chain, path, LearningConfig(iterations=4_000)).run()
    assert snap.quantisation_error < 0.02
    frames = chain.fk(snap.q.reshape(-1, 4))
    np.testing.assert_allclose(frames[:, -1, :3, 3], snap.p_tip.reshape(-1, 3), atol=1e-12)
    waist = snap.q[..., 0]
    assert waist.min() < -0.5 and waist.max() > 0.5  # from +45 deg to -45 deg


def test_gaussian_and_euclidean_options_run(chain, paper_path) -> None:
    # after 1500 iterations N = 7 (a radius by default, half of it read as a width): the mask is
    # the neighbourhood of that radius around the last BMU, for each distance and shape
    grid = np.indices((10, 10)).reshape(2, -1).T.astype(float)
    for distance, shape in (("euclidean", "hard"), ("chebyshev", "gaussian")):
        for n_means, radius in (("radius", 7.0), ("width", 3.5)):
            cfg = LearningConfig(iterations=2_000, distance=distance, neighbourhood=shape,
                                 neighbourhood_n=n_means)  # fmt: skip
            snap = SomEngine(chain, paper_path, cfg).step(1_500)
            assert snap.radius == 7
            b = snap.bmu[0] * 10 + snap.bmu[1]
            h = _kernels.neighbourhood_weights(
                grid, b, radius, 0.15, distance == "euclidean", shape == "gaussian"
            )
            np.testing.assert_array_equal(snap.neighbourhood.ravel(), h > 0)
            assert 0 < np.count_nonzero(h) < 100 or shape == "gaussian"


def test_bad_arguments_are_refused(chain, paper_path) -> None:
    with pytest.raises(SomikError, match="LearningConfig"):
        SomEngine(chain, paper_path, {"rows": 3})  # type: ignore[arg-type]
    engine = SomEngine(chain, paper_path, LearningConfig(iterations=10))
    with pytest.raises(SomikError, match=">= 0"):
        engine.step(-1)


def waypoint_gaps(snap, path: PtpPath) -> np.ndarray:
    """Gaps (m) between the neurons' tips projected onto the path, sorted along it."""
    d = path.p_world_end - path.p_world_start
    s = (snap.p_tip.reshape(-1, 3) - path.p_world_start) @ d / (d @ d)
    return np.diff(np.sort(np.clip(s, 0.0, 1.0))) * path.length


def test_unsuitable_presents_the_samples_in_one_direction(chain, paper_path) -> None:
    # the paper's cause: "neuron value increases from one direction only"; the samples go from
    # the start to the end in 100 evenly spaced steps, again and again
    engine = SomEngine(chain, paper_path, apply_preset(LearningConfig(), "unsuitable"))
    s = engine.planned_samples()
    assert len(s) == 20_000
    passes = s.reshape(200, 100)
    np.testing.assert_array_equal(passes, np.tile(np.arange(100) / 99, (200, 1)))
    paper = SomEngine(chain, paper_path, apply_preset(LearningConfig(), "paper"))
    assert np.count_nonzero(np.diff(paper.planned_samples()) < 0) > 9_000  # both directions


def test_unsuitable_deflects_to_the_first_output_position(chain, paper_path) -> None:
    # seeds 0-4: the waypoints pile up at the start of the path (where every pass begins) and
    # leave sparse parts after: the largest gap and the gaps' variation are more than twice the
    # paper's; the same rows with the samples in random order (directions made uniform) do not
    # pile up at the start
    figures = {}
    for name, sampling in (("paper", None), ("unsuitable", None), ("unsuitable", "random")):
        rows = []
        for seed in range(5):
            cfg = apply_preset(LearningConfig(seed=seed), name)
            if sampling is not None:
                cfg = dataclasses.replace(cfg, sampling=sampling)
            snap = learn(chain, paper_path, cfg)
            gaps = waypoint_gaps(snap, paper_path)
            s = np.sort((snap.p_tip.reshape(-1, 3) - paper_path.p_world_start)[:, [0, 2]]
                        @ (paper_path.p_world_end - paper_path.p_world_start)[[0, 2]]
                        / paper_path.length**2)  # fmt: skip
            rows.append((gaps.max(), gaps.std() / gaps.mean(), np.mean(s < 0.2)))
        figures[name, sampling] = np.median(rows, axis=0)
    paper, unsuitable = figures["paper", None], figures["unsuitable", None]
    assert np.all(unsuitable[:2] > 2 * paper[:2])
    assert unsuitable[2] > 0.5 > 0.3 > paper[2]  # over half the neurons in the first fifth
    assert figures["unsuitable", "random"][2] < 0.3


def _tip_line_distance(snap, path: PtpPath) -> np.ndarray:
    """(N,) distance (m) of every neuron's tool tip to the path segment."""
    d = path.p_world_end - path.p_world_start
    p = snap.p_tip.reshape(-1, 3) - path.p_world_start
    s = np.clip(p @ d / (d @ d), 0.0, 1.0)
    return np.linalg.norm(p - s[:, None] * d, axis=1)


def test_no_neuron_is_left_in_a_joint_limit_corner(chain, paper_path) -> None:
    # the damped least-squares step stalls where the linearised step points out of the limits:
    # on seed 0 a neuron ends at shoulder -120, elbow -150 deg, 28 cm off the path. The exact
    # realisation of eq. (4) leaves no neuron at a shoulder or elbow limit (measured: none on
    # seeds 0-49) and every one within 12 cm of the path (at most 10.6 cm, seeds 0-49: the far
    # ones are dead units on the lattice's folds, not stuck ones); every live one (the BMU of
    # a path sample) within 2 cm (9.9 mm on seeds 0-9; 28 mm at worst on seeds 0-49, a neuron
    # that wins 1 sample in 400 and has not learned its principal axis yet)
    arm = planar_view(chain)
    lower, upper = arm.lower[:2], arm.upper[:2]
    for seed in range(10):
        engine = SomEngine(chain, paper_path, LearningConfig(seed=seed))
        snap = engine.run()
        theta = snap.q.reshape(-1, 4)[:, arm.planar_indices[:2]]
        assert np.all((theta > lower + 1e-6) & (theta < upper - 1e-6)), seed
        dist = _tip_line_distance(snap, paper_path)
        assert dist.max() < 0.12, seed
        # live: the BMU (eq. (9), wrists; the path is in the x-z plane) of some path sample
        wrist_targets = engine.targets(paper_path.samples(400)).match
        live = np.unique(_kernels.nearest(wrist_targets, snap.p_wrist.reshape(-1, 3)[:, [0, 2]]))
        assert len(live) == 100 - snap.dead_units
        assert dist[live].max() < 0.02, seed
    dls = learn(chain, paper_path, LearningConfig(seed=0, realisation="dls"))
    theta = dls.q.reshape(-1, 4)[:, arm.planar_indices[:2]]
    stuck = np.all(np.isclose(theta, lower), axis=1)
    assert stuck.sum() == 1 and _tip_line_distance(dls, paper_path)[stuck][0] > 0.25


def test_fast_schedule_is_comparable_to_the_paper(chain, paper_path, paper_run) -> None:
    cfg = apply_preset(LearningConfig(), "fast")
    snap = learn(chain, paper_path, cfg)
    assert snap.quantisation_error < 1.5 * paper_run.quantisation_error
    assert snap.dead_units < 20


# --------------------------------------------------------------------------------------------
# general chains

OFFSET_ARM = """<?xml version="1.0"?>
<robot name="offset">
  <link name="base"/><link name="a"/><link name="b"/><link name="c"/><link name="tool"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5"/></joint>
  <joint name="pitch" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0.05 0.04 0.2"/><axis xyz="0 1 0"/><limit lower="-2" upper="2"/></joint>
  <joint name="roll" type="continuous"><parent link="b"/><child link="c"/>
    <origin xyz="0 0 0.3"/><axis xyz="1 0 0"/></joint>
  <joint name="tip" type="fixed"><parent link="c"/><child link="tool"/>
    <origin xyz="0.05 0 0.25"/></joint>
</robot>
"""


def test_general_chain_learns_the_tool_point(tmp_path: Path) -> None:
    urdf = tmp_path / "offset.urdf"
    urdf.write_text(OFFSET_ARM)
    chain = load_chain(urdf, "tool")
    assert planar_view(chain) is None
    path = PtpPath(np.array([0.3, 0.2, 0.5]), np.array([0.2, -0.3, 0.4]), 0.0, 0.0)
    cfg = LearningConfig(
        rows=4,
        cols=4,
        iterations=600,
        schedule=(Phase(100, 3, 0.3), Phase(300, 1, 0.2), Phase(600, 0, 0.1)),
    )
    engine = SomEngine(chain, path, cfg)
    assert engine.model.plane() is None
    snap = engine.run()
    assert snap.q.shape == (4, 4, 3)
    assert snap.quantisation_error < 0.2 * snap.history[0, 1]
    q = snap.q.reshape(-1, 3)
    assert np.all(q >= chain.lower) and np.all(q <= chain.upper)
    np.testing.assert_allclose(chain.tool_position(q), snap.p_tip.reshape(-1, 3), atol=1e-12)
    again = SomEngine(chain, path, dataclasses.replace(cfg)).run()
    np.testing.assert_array_equal(again.q, snap.q)


def test_table_1_is_the_default(paper_run) -> None:
    assert LearningConfig().schedule == TABLE_1


def test_nearest_sample() -> None:
    samples = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    points = np.array([[0.9, 0.1], [0.1, 1.5], [-1.0, -1.0], [0.5, 0.0]])
    np.testing.assert_array_equal(_kernels.nearest(points, samples), [1, 2, 0, 0])


def _two_nearest_by_scan(points: np.ndarray, queries: np.ndarray) -> tuple[list, list]:
    """Nearest and second-nearest by a scan of every point in index order (first of equals)."""
    b1, b2 = [], []
    for q in queries:
        d = np.sum((points - q) ** 2, axis=1)
        order = np.lexsort((np.arange(len(points)), d))
        b1.append(int(order[0]))
        b2.append(int(order[1]) if len(points) > 1 else -1)
    return b1, b2


@pytest.mark.parametrize("dims", [2, 3])
def test_two_nearest_equals_the_scan_of_every_point(dims) -> None:
    rng = np.random.default_rng(dims)
    for points, queries in (
        (rng.uniform(-1, 1, (300, dims)), rng.uniform(-1.2, 1.2, (500, dims))),
        (rng.integers(0, 4, (60, dims)).astype(float), rng.integers(0, 4, (80, dims)) * 1.0),
        (np.zeros((5, dims)), np.ones((3, dims))),  # all tied: indices 0 and 1
        (np.ones((1, dims)), np.zeros((2, dims))),  # one point: no second
    ):
        b1, b2 = _kernels.two_nearest(points, queries)
        want1, want2 = _two_nearest_by_scan(points, queries)
        np.testing.assert_array_equal(b1, want1)
        np.testing.assert_array_equal(b2, want2)


def test_two_nearest_on_clumps_outliers_and_queries_along_a_line() -> None:
    """A lattice's weights are uneven (clumps, far outliers, ties on a line) and the
    evaluation samples come in order along a path: the strips and the last query's start give
    the scan's indices all the same."""
    rng = np.random.default_rng(11)
    clump = rng.normal(0.0, 1e-4, (400, 2))
    line = np.stack([np.repeat(np.linspace(0, 1, 50), 4), np.zeros(200)], axis=1)  # ties
    outliers = rng.uniform(-50, 50, (20, 2))
    points = np.concatenate([clump, line, outliers])[rng.permutation(620)]
    s = np.linspace(-0.2, 1.2, 2000)[:, None]
    queries = np.concatenate([s, 0.01 * np.sin(9 * s)], axis=1)
    b1, b2 = _kernels.two_nearest(points, queries)
    want1, want2 = _two_nearest_by_scan(points, queries)
    np.testing.assert_array_equal(b1, want1)
    np.testing.assert_array_equal(b2, want2)


def test_a_big_lattice_keeps_every_other_row_of_the_history(chain) -> None:
    """30 x 30 (900 neurons): a row every 1000 iterations, each the row a history every 500
    has at that iteration (the same lattice measured the same way: equal within 1e-12)."""
    path = PtpPath.from_config(PathConfig())
    learning = LearningConfig(rows=30, cols=30, iterations=6000)
    assert history_every_for(900) == 1000
    assert history_every_for(100) == history_every_for(400) == 500
    assert history_every_for(10_000) == 2500
    sparse = SomEngine(chain, path, learning).run()
    dense = SomEngine(chain, path, learning, history_every=500).run()
    np.testing.assert_array_equal(sparse.history[:, 0], np.arange(0, 6001, 1000))
    np.testing.assert_allclose(sparse.history, dense.history[::2], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sparse.q, dense.q, rtol=0, atol=1e-12)


def _lattice_metrics(w: np.ndarray, x: np.ndarray, grid: np.ndarray) -> tuple[float, float, int]:
    """Quantisation error, topographic error and dead units of lattice ``w`` (tips = weights)
    on samples ``x``, by the compiled kernel; numpy's numbers are the same to the bit."""
    out = []
    for compiled in (True, False):
        wins, sums = np.zeros(len(w), dtype=np.int64), np.zeros(2)
        bmus = np.zeros(len(x), dtype=np.int64)
        if compiled:
            _metrics_kernels.lattice_metrics_part(w, w, x, x, grid, 0, len(x), wins, sums, bmus,
                                                  np.zeros(len(x), dtype=np.int64),
                                                  np.zeros(len(x)))  # fmt: skip
        else:
            _kernels.lattice_metrics_part_numpy(w, w, x, x, grid, 0, len(x), wins, sums, bmus)
        out.append((sums[0] / len(x), sums[1] / len(x), int(np.count_nonzero(wins == 0))))
    assert out[0] == out[1]
    return out[0]


def test_lattice_metrics_on_a_hand_set_lattice() -> None:
    # a 1 x 4 lattice on the x axis at 0, 1, 2, 3 (tips = weights) and samples at 0, 0.4, 2.9,
    # 3: neurons 1 and 2 win nothing (the sample at 0.4 is nearer 0); at 2.9 and 3 the second
    # BMU (2) is a lattice neighbour, at 0 and 0.4 too (1): no topographic error
    w = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    x = np.array([[0.0, 0.0], [0.4, 0.0], [2.9, 0.0], [3.0, 0.0]])
    qe, te, dead = _lattice_metrics(w, x, grid_of(1, 4))
    assert qe == pytest.approx((0.0 + 0.4 + 0.1 + 0.0) / 4)
    assert (te, dead) == (0.0, 2)
    # the lattice folded: neuron 3 sits at 0.5, so the sample at 0.4 has BMUs 0 and 3
    w[3, 0] = 0.5
    qe, te, dead = _lattice_metrics(w, x, grid_of(1, 4))
    assert te == pytest.approx(2 / 4)  # samples 0 and 0.4: first and second BMU 0 and 3
    assert dead == 1  # neuron 1 wins nothing


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    radius=st.floats(0.0, 4.0),
    alpha=st.floats(0.01, 1.0),
    options=st.tuples(st.booleans(), st.booleans(), st.booleans()),
)
def test_kernel_invariants_on_random_lattices(seed, radius, alpha, options) -> None:
    # whatever the lattice and targets: angles stay inside the limits, the cached wrists stay
    # eq. (8) of the angles, and the returned BMU is the nearest wrist to the last target
    rng = np.random.default_rng(seed)
    lower = np.radians([-120.0, -150.0, -150.0])
    upper = -lower
    theta0 = rng.uniform(lower, upper, (12, 3))
    targets = rng.uniform(-0.8, 0.8, (20, 2)) + np.array([0.0, 0.35])
    phi = rng.uniform(-4, 4, 20)
    opts = dict(lower=lower, upper=upper, euclidean=options[0], gaussian=options[1], damping=0.05,
                exact=options[2])  # fmt: skip
    theta, wrist, bmu = run_kernel(theta0, grid_of(3, 4), targets, phi, radius, alpha, **opts)
    assert np.all(theta >= lower) and np.all(theta <= upper)
    assert np.all(np.isfinite(theta))
    np.testing.assert_allclose(wrist, _kernels.wrist_positions(theta, LENGTHS, L0), atol=1e-14)
    _, wrist_before, _ = run_kernel(
        theta0, grid_of(3, 4), targets[:-1], phi[:-1], radius, alpha, **opts
    )
    assert bmu == np.argmin(np.sum((wrist_before - targets[-1]) ** 2, axis=1))


def _first_nearest(wrist: np.ndarray, x: np.ndarray) -> int:
    """The plain scan's answer: the first neuron of smallest squared distance, 0 if none < inf."""
    d2 = ((x - wrist) ** 2).sum(axis=1)
    finite = d2 < np.inf
    return int(np.flatnonzero(d2 == d2[finite].min())[0]) if finite.any() else 0


@pytest.mark.parametrize("n", [1, 7, 8, 9, 16, 23, 100, 2500])
def test_vector_scan_finds_the_first_nearest_unit(n) -> None:
    """The best-matching-unit scan (the smallest distance's bits, then the first neuron with
    them) equals the plain first-minimum scan: ties (points on a coarse grid, duplicated
    wrists) go to the smaller index, and NaN (of either sign) or infinite wrists are never
    chosen."""
    rng = np.random.default_rng(n)
    bits = np.empty(n, dtype=np.int64)
    wrist = rng.integers(0, 3, size=(n, 2)).astype(float)  # many equal distances
    for trial in range(50):
        if trial == 25:
            wrist[rng.integers(0, n, size=max(1, n // 4))] = np.nan
            wrist[rng.integers(0, n, size=max(1, n // 5))] = np.inf
            wrist[rng.integers(0, n, size=max(1, n // 6)), 0] = -np.nan
        x = rng.integers(0, 3, size=2).astype(float)
        expected = _first_nearest(wrist, x)
        assert _best_matching_unit(np.ascontiguousarray(wrist.T), x[0], x[1], bits) == expected
    assert _best_matching_unit(np.full((2, n), np.nan), 0.0, 0.0, bits) == 0
    assert _best_matching_unit(np.full((2, n), -np.nan), 0.0, 0.0, bits) == 0


@pytest.mark.parametrize("n", [0, 1, 2, 3, 7, 8, 100, 1001])
def test_argsort_is_numpys_stable_sort(n) -> None:
    """The two-nearest sweep's own merge sort orders exactly as np.argsort(kind="mergesort"):
    ties (integer values) in index order, NaN last."""
    rng = np.random.default_rng(n)
    for values in (rng.integers(0, 5, n).astype(float), rng.random(n)):
        if n:
            values[rng.integers(0, n, max(1, n // 5))] = np.nan
        for v in (values, np.nan_to_num(values)):
            np.testing.assert_array_equal(_kernels._argsort(v), np.argsort(v, kind="mergesort"))
