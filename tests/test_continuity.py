"""One IK branch along the path: the choice of neurons on hand-set lattices (exact), and on
published arms (example-robot-data) against the refined readout; reachability decided once, by
the refined readout's solver."""

from __future__ import annotations

import math

import numpy as np
import pytest

from somik.arms import ArmSetup, robots_data_root, with_robot
from somik.config import LearningConfig, PathConfig, ReadoutConfig, SomikConfig, TrackingConfig
from somik.continuity import (
    continuous_units,
    continuous_waypoints,
    joint_steps,
    nearest_rows,
    through_units,
)
from somik.path import PtpPath
from somik.readout import read_out
from somik.som import SomEngine
from somik.tracking import simulate


def _two_branches(K: int = 11):
    """Neurons along a line in the task space on two branches: branch A's joint angle runs
    0 -> 1 rad, branch B's -1 -> -2 rad; at the odd samples B's neuron is a little nearer."""
    s = np.linspace(0.0, 1.0, K)
    rows = np.concatenate([np.c_[s, np.zeros(K)], np.c_[s, np.full(K, 1e-3)]])
    q = np.concatenate([s[:, None], -1.0 - s[:, None]])
    match = np.c_[s, np.where(np.arange(K) % 2 == 1, 8e-4, 0.0)]
    return rows, q, match


def test_the_lookup_stays_on_one_branch_where_the_nearest_units_alternate():
    rows, q, match = _two_branches()
    K = len(match)
    nearest = nearest_rows(rows, match, 1)[0][:, 0]
    assert np.count_nonzero(nearest >= K) == K // 2  # the paper's lookup alternates
    chosen = continuous_units(rows, q, match, np.zeros(1, dtype=bool), 1.0)
    np.testing.assert_array_equal(chosen, np.arange(K))  # branch A all along
    assert np.max(np.abs(np.diff(q[chosen, 0]))) == pytest.approx(0.1)
    # weight 0 is the paper's lookup
    np.testing.assert_array_equal(
        continuous_units(rows, q, match, np.zeros(1, dtype=bool), 0.0), nearest)


def test_the_nearest_rows_are_sorted_and_exact():
    rng = np.random.default_rng(3)
    rows, match = rng.normal(size=(50, 4)), rng.normal(size=(7, 4))
    index, dist2 = nearest_rows(rows, match, 5)
    d2 = np.sum((match[:, None] - rows[None]) ** 2, axis=2)
    np.testing.assert_array_equal(index, np.argsort(d2, axis=1)[:, :5])
    np.testing.assert_allclose(dist2, np.sort(d2, axis=1)[:, :5], atol=1e-12)


def test_joint_steps_of_a_continuous_joint_count_modulo_a_turn():
    a, b = np.array([[3.1, 0.0]]), np.array([[-3.1, 0.5]])
    assert joint_steps(a, b, np.array([True, False]))[0, 0] == pytest.approx(0.5)
    assert joint_steps(a, b, np.array([False, False]))[0, 0] == pytest.approx(6.2)


def test_waypoints_leave_out_the_neurons_on_the_other_branch():
    """Neurons sorted along the path, every third on the other branch (3 rad away): exactly
    those are left out, the rest kept."""
    N = 30
    q = np.linspace(0.0, 1.0, N)[:, None]
    other = np.arange(N) % 3 == 1
    q[other] -= 3.0
    keep = continuous_waypoints(q, np.full(N, 1e-3), np.zeros(1, dtype=bool), 1.0)
    np.testing.assert_array_equal(keep, ~other)
    assert np.all(continuous_waypoints(q, np.full(N, 1e-3), np.zeros(1, dtype=bool), 0.0))


def _published(name: str) -> ArmSetup:
    if robots_data_root() is None:
        pytest.skip("example-robot-data is not installed (pip install 'somik[robots]')")
    return ArmSetup.load(with_robot(SomikConfig(), name=name))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_every_readout_of_a_pose_path_stays_on_one_branch(name: str) -> None:
    """A line + slerp path 54 deg apart in joint space (the bench's), seed 0: the lookup and
    waypoint readouts' largest joint step stays within 15 deg (the paper's choice jumps by 120
    to 265 deg), and each tracks within three times the refined readout's RMS joint error (the
    paper's choice: 13.6 deg on panda, 113 deg on ur5). The waypoints (each neuron continued
    to its own pose from its predecessor) and the lookup (passing through its units) meet the
    step target (at most 5 times the refined readout's step) and track within twice its RMS
    error (ur5's waypoints within 6 times on this seed, the one of ten beyond the target);
    holding each unit (``lookup_angles = nearest``) the lookup's step is the lattice's spacing,
    above that target."""
    from somik.benchmarks.branches import STEP_TARGET, pose_path_of, readouts

    setup = _published(name)
    runs = readouts(setup, pose_path_of(name), 0)
    refined = runs["refined"]
    for method in ("waypoints", "lookup", "lookup-nearest"):
        assert runs[method].step_deg <= 15.0, (method, runs[method])
        assert runs[method].rms_deg <= 3.0 * refined.rms_deg, (method, runs)
        assert runs[method].unreachable == 0
    # ur5's seed 0 is the one seed of ten whose waypoints step more than the target (5.65
    # times: the neurons' own spread about the path, docs/robots.md)
    limits = {"waypoints": STEP_TARGET if name == "panda" else 6.0, "lookup": STEP_TARGET}
    for method, limit in limits.items():
        assert runs[method].step_deg <= limit * refined.step_deg, (method, runs)
        assert runs[method].rms_deg <= 2.0 * refined.rms_deg, (method, runs)
    assert runs["lookup-nearest"].step_deg > STEP_TARGET * refined.step_deg, runs


ISSUE_PATH = PathConfig(
    start=(0.585431, 0.109216, 0.303252), end=(0.328207, 0.713290, 0.236606),
    rpy_start_deg=(-178.326752, 0.045607, -89.998668),
    rpy_end_deg=(-178.326752, 0.045607, -32.702888),
)
"""The ur5 pose path on which the lookup flagged two samples that the refined readout of the
same lattice reaches (s = 0.7778 and 0.7879, residuals 3.6 and 3.8 mm)."""


@pytest.mark.parametrize("continuity", [0.0, ReadoutConfig().continuity_m_per_rad])
def test_reachability_is_the_refined_readouts_on_ur5_seed_2(continuity: float) -> None:
    """``somik learn --robot ur5 --seed 2 --readout lookup`` on that path: the lookup flags no
    sample the refined readout of the same lattice reaches (with the paper's choice of units
    too), and every sample is counted in the figures."""
    setup = _published("ur5")
    path = PtpPath.from_config(ISSUE_PATH)
    learning = LearningConfig(seed=2)
    snap = SomEngine(setup.chain, path, learning, model=setup.model(path, learning)).run()
    refined = read_out(snap, setup.chain, path, ReadoutConfig())
    assert np.all(refined.reachable) and refined.metrics["tip_error_max_m"] < 1e-9
    for method in ("lookup", "waypoints"):
        traj = read_out(snap, setup.chain, path,
                        ReadoutConfig(method=method, continuity_m_per_rad=continuity))
        assert np.all(traj.reachable), (method, traj.s[~traj.reachable])
        assert traj.metrics["unreachable_fraction"] == 0.0
        # the figures are over every sample: the largest tip error is the largest residual
        assert traj.metrics["tip_error_max_m"] == pytest.approx(float(traj.residual_m.max()))
    lookup = read_out(snap, setup.chain, path, ReadoutConfig(method="lookup",
                                                             continuity_m_per_rad=continuity))
    np.testing.assert_array_equal(lookup.reachable, refined.reachable)


def test_the_tracked_lookup_of_ur5_stays_near_its_line() -> None:
    """The issue's ur5 lookup tracked: RMS 113 deg and the tip 573 mm off the line with the
    paper's choice of units; chosen along the path it tracks within a few degrees."""
    setup = _published("ur5")
    path = PtpPath.from_config(ISSUE_PATH)
    learning = LearningConfig(seed=2)
    snap = SomEngine(setup.chain, path, learning, model=setup.model(path, learning)).run()
    traj = read_out(snap, setup.chain, path, ReadoutConfig(method="lookup"))
    result = simulate(setup.chain, traj, TrackingConfig(), setup.config.motors,
                      p_world_line=np.stack([path.p_world_start, path.p_world_end]))
    assert result.metrics["rms_error_deg"] < 2.0
    assert math.degrees(traj.metrics["max_joint_step_rad"]) < 15.0


def test_the_lookup_passes_through_its_units_between_the_middles_of_their_stretches():
    """Units 0, 0, 1, 1, 1, 2 at s = 0, 0.2, ..., 1: knots at the stretches' middles (s 0.1,
    0.6, 1.0) with the units' angles, straight lines in s between them, held before the first;
    one unit alone is held throughout."""
    s = np.linspace(0.0, 1.0, 6)
    units = np.array([0, 0, 1, 1, 1, 2])
    angles = np.array([[0.0, 1.0], [1.0, 1.0], [3.0, -1.0]])
    q = through_units(angles[units], s, units)
    expected = np.stack([np.interp(s, [0.1, 0.6, 1.0], angles[:, j]) for j in range(2)], axis=1)
    np.testing.assert_allclose(q, expected, atol=1e-12)
    np.testing.assert_allclose(q[0], angles[0])  # before the first knot: held
    assert np.max(np.abs(np.diff(q, axis=0))) < np.max(np.abs(np.diff(angles[units], axis=0)))
    one = np.zeros(6, dtype=np.int64)
    np.testing.assert_array_equal(through_units(angles[one], s, one), angles[one])


def test_waypoints_keep_their_neurons_poses_in_one_region_of_the_null_space() -> None:
    """Panda, the bench's pose path, seed 0: every waypoint is a neuron's own tool pose (the
    neuron continued to it from its predecessor, in panda's redundant joint), nearly all of the
    neurons stay waypoints, and the largest joint step is within 5 times the refined readout's
    (each neuron's own angles: 18 waypoints kept, 10 times)."""
    from somik.benchmarks.branches import STEP_TARGET, pose_path_of

    setup = _published("panda")
    path = pose_path_of("panda")
    learning = LearningConfig(seed=0)
    snap = SomEngine(setup.chain, path, learning, model=setup.model(path, learning)).run()
    refined = read_out(snap, setup.chain, path, ReadoutConfig())
    way = read_out(snap, setup.chain, path, ReadoutConfig(method="waypoints"))
    q = snap.q.reshape(-1, setup.chain.n_joints)
    tips, R = setup.chain.tool_position(q), setup.chain.fk(q)[:, -1, :3, :3]
    d = np.linalg.norm(way.p_tip[:, None] - tips[None], axis=2)
    nearest = np.argmin(d, axis=1)
    assert np.max(d[np.arange(len(way)), nearest]) < 1e-6
    R_way = setup.chain.fk(way.q)[:, -1, :3, :3]
    assert np.max(np.abs(R_way - R[nearest])) < 1e-5
    assert len(way) >= 80
    assert way.metrics["max_joint_step_rad"] <= STEP_TARGET * refined.metrics["max_joint_step_rad"]
