"""Learning and reading out the tool's pose (position and orientation) on published arms."""

from __future__ import annotations

import csv
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from somik import _pose_kernels as pk
from somik.arms import published_urdf
from somik.config import TABLE_1, LearningConfig, ReadoutConfig, SomikConfig
from somik.models import PointModel, PoseModel
from somik.models.pose_refine import (
    pose_path,
    pose_residuals,
    reachable_poses,
    reached_densely,
    refine_path,
    refine_poses,
)
from somik.orientation import (
    exp_map,
    log_map,
    quaternion_to_matrix,
    rotation_error_angle,
    slerp,
)
from somik.path import PtpPath
from somik.readout import read_out
from somik.robot import Chain, home_pose, load_chain
from somik.schedule import Schedule
from somik.som import SomEngine, neighbourhood_radius
from somik.tracking import read_trajectory_csv

pytest.importorskip("cmeel", reason="the published arms come from example-robot-data")

WEIGHT = 0.1
"""The default orientation weight, m/rad."""

BASE = {
    "panda": None,  # its home pose (the middle of its limits) is well inside the workspace
    "ur5": np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0]),  # its home pose is stretched: singular
}
"""A configuration of each arm away from singularities, near which the test paths start."""


def arm(name: str) -> Chain:
    if name == "mixed axes":
        return mixed_axes_chain()
    return load_chain(*published_urdf(name))


def mixed_axes_chain() -> Chain:
    """tests/test_models.py's random chain (rotated, shifted joint origins) with joints about
    +x, -y, +z, -x, a random axis and -z: every case of the kernel's forward kinematics."""
    import dataclasses

    from tests.test_models import _random_chain

    chain = _random_chain(7)
    axes = np.array([(1, 0, 0), (0, -1, 0), (0, 0, 1), (-1, 0, 0), (0.6, 0.0, 0.8), (0, 0, -1)],
                    dtype=float)
    return dataclasses.replace(chain, axes=axes)


def chain_arrays(chain: Chain) -> tuple[np.ndarray, ...]:
    return (np.ascontiguousarray(chain.T_parent_joint), np.ascontiguousarray(chain.axes),
            np.ascontiguousarray(chain.T_last_tool))


def poses_of(chain: Chain, q: np.ndarray) -> np.ndarray:
    """The compiled tool pose rows of ``q (N, n)`` for the default weight."""
    return pk.tool_poses(q, *chain_arrays(chain), pk.row_scale(WEIGHT))


def lattice(rows: int, cols: int) -> np.ndarray:
    i, j = np.divmod(np.arange(rows * cols), cols)
    return np.stack([i, j], axis=1).astype(float)


def certified_path(chain: Chain, seed: int) -> tuple[PtpPath, np.ndarray]:
    """A line + slerp path whose ends are the tool poses of two configurations near the arm's
    base configuration (:data:`BASE`), certified reachable by :func:`reached_densely`; returns
    the path and the continuation's start."""
    base = BASE[next(k for k in BASE if arm(k).joint_names == chain.joint_names)]
    base = home_pose(chain) if base is None else base
    rng = np.random.default_rng(seed)
    qa, qb = (np.clip(base + 0.25 * rng.standard_normal(chain.n_joints), chain.lower,
                      chain.upper) for _ in range(2))
    path = pose_path(chain, qa, qb)
    assert reached_densely(chain, path, qa, WEIGHT), "the test path is not reachable"
    return path, qa


@pytest.mark.parametrize("name", ["panda", "mixed axes"])
def test_tool_poses_are_the_forward_kinematics(name: str) -> None:
    chain = arm(name)
    q = np.random.default_rng(0).uniform(chain.lower, chain.upper, (20, chain.n_joints))
    T = chain.fk(q)[:, -1]
    np.testing.assert_allclose(poses_of(chain, q),
                               pk.pose_rows(T[:, :3, 3], T[:, :3, :3], WEIGHT), atol=1e-14)


@pytest.mark.parametrize("name", ["panda", "ur5", "mixed axes"])
def test_compiled_learning_matches_the_numpy_reference(name: str) -> None:
    chain = arm(name)
    rng = np.random.default_rng(1)
    rows, cols = 5, 6
    grid = lattice(rows, cols)
    q0 = rng.uniform(np.maximum(chain.lower, -np.pi), np.minimum(chain.upper, np.pi),
                     (rows * cols, chain.n_joints))
    T = 120
    qt = np.clip(home_pose(chain) + 0.4 * rng.standard_normal((T, chain.n_joints)),
                 chain.lower, chain.upper)
    F = chain.fk(qt)[:, -1]
    target = pk.pose_rows(F[:, :3, 3], F[:, :3, :3], WEIGHT)
    radius, alpha = np.linspace(3.0, 0.0, T), np.linspace(0.4, 0.05, T)
    for euclidean, gaussian in ((False, False), (True, True)):
        q = q0.copy()
        pose = poses_of(chain, q)
        bmu = pk.train_pose(q, pose, grid, *chain_arrays(chain), chain.lower.copy(),
                            chain.upper.copy(), target, radius, alpha, euclidean, gaussian,
                            0.05, WEIGHT)
        ref = pk.train_pose_reference(q0, grid, chain, chain.lower, chain.upper, target,
                                      radius, alpha, euclidean, gaussian, 0.05, WEIGHT)
        np.testing.assert_allclose(q, ref, atol=1e-12, rtol=0)
        assert np.all((q >= chain.lower) & (q <= chain.upper))
        np.testing.assert_allclose(pose, poses_of(chain, q), atol=1e-14)
        d2 = pk.pose_distance2(pose, target[-1:], WEIGHT)[0]
        assert 0 <= bmu < rows * cols
        assert not np.array_equal(q, q0)  # it learned
        assert d2.shape == (rows * cols,)


def test_learning_in_one_call_or_one_iteration_per_call_is_the_same() -> None:
    """The kernel walks a neuron's chain when the neuron first moves in a call; the pose rows
    it is handed (and hands back) carry the lattice between calls: many short calls give the
    numbers of one long one, to the bit."""
    chain = arm("mixed axes")
    rng = np.random.default_rng(3)
    rows, cols = 4, 5
    grid = lattice(rows, cols)
    q0 = rng.uniform(-1.0, 1.0, (rows * cols, chain.n_joints))
    T = 40
    qt = rng.uniform(-1.0, 1.0, (T, chain.n_joints))
    F = chain.fk(qt)[:, -1]
    target = pk.pose_rows(F[:, :3, 3], F[:, :3, :3], WEIGHT)
    radius, alpha = np.linspace(2.0, 0.0, T), np.linspace(0.5, 0.1, T)
    lo, hi = chain.lower.copy(), chain.upper.copy()

    def learn(q: np.ndarray, pose: np.ndarray, a: int, b: int) -> int:
        return pk.train_pose(q, pose, grid, *chain_arrays(chain), lo, hi, target[a:b],
                             radius[a:b], alpha[a:b], False, False, 0.05, WEIGHT)

    q_one, pose_one = q0.copy(), poses_of(chain, q0)
    last = learn(q_one, pose_one, 0, T)
    q_many, pose_many = q0.copy(), poses_of(chain, q0)
    for t in range(T):
        bmu = learn(q_many, pose_many, t, t + 1)
    np.testing.assert_array_equal(q_many, q_one)
    np.testing.assert_array_equal(pose_many, pose_one)
    np.testing.assert_array_equal(pose_one, poses_of(chain, q_one))
    assert bmu == last and not np.array_equal(q_one, q0)


def test_competition_of_a_hand_set_lattice() -> None:
    """Eq. (9) generalised, on hand-set poses: position and w x angle both count."""
    R0 = np.eye(3)
    p = np.array([[0.01, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.03, 0.0]])
    R = np.stack([exp_map([0.0, 0.0, 0.6]), R0, exp_map([0.0, 0.3, 0.0])])

    def best(weight: float) -> list[int]:
        target = pk.pose_rows(np.zeros((1, 3)), R0[None], weight)
        return pk.best_poses(pk.pose_rows(p, R, weight), target, weight).tolist()

    # distances^2: 0.01^2 + (0.1 * 0.6)^2, 0.05^2, 0.03^2 + (0.1 * 0.3)^2
    target = pk.pose_rows(np.zeros((1, 3)), R0[None], WEIGHT)
    np.testing.assert_allclose(pk.pose_distance2(pk.pose_rows(p, R, WEIGHT), target, WEIGHT)[0],
                               [0.0037, 0.0025, 0.0018], rtol=1e-12)
    assert best(WEIGHT) == [2]
    assert best(0.01) == [0]  # position counts more
    assert best(1.0) == [1]  # orientation counts more
    # the rows' plain Euclidean distance is the chord of the same: 4 w^2 sin^2(angle / 2)
    rows = pk.pose_rows(p, R, WEIGHT)
    chord = np.sum((rows - target) ** 2, axis=1)
    np.testing.assert_allclose(
        chord, np.sum(p**2, axis=1) + (2 * WEIGHT * np.sin(np.array([0.6, 0.0, 0.3]) / 2)) ** 2,
        rtol=1e-12)


def test_one_step_moves_the_pose_by_h_toward_the_target() -> None:
    """Eq. (4) generalised: one step of the BMU with a small h changes its 6-D error by
    -h (J J^T (J J^T + lambda^2 I)^-1) e, i.e. by about -h e; checked against finite
    differences of the error itself, not the Jacobian the kernel uses."""
    chain = arm("panda")
    q0 = home_pose(chain)[None] + 0.1
    F = chain.fk(q0 + 0.05)[:, -1]
    target = pk.pose_rows(F[:, :3, 3], F[:, :3, :3], WEIGHT)
    pose0 = poses_of(chain, q0)
    e0 = pk.pose_error(pose0, target, WEIGHT)[0]
    h = 1e-4
    q = q0.copy()
    pk.train_pose(q, poses_of(chain, q), lattice(1, 1), *chain_arrays(chain), chain.lower.copy(),
                  chain.upper.copy(), target, np.zeros(1), np.full(1, h), False, False, 1e-6,
                  WEIGHT)
    e1 = pk.pose_error(poses_of(chain, q), target, WEIGHT)[0]
    np.testing.assert_allclose(e1, (1.0 - h) * e0, atol=1e-3 * h * np.linalg.norm(e0))
    # the Jacobian it steps with: the finite difference of the weighted pose
    eps = 1e-7
    J = pk.weighted_jacobian(chain, q0, WEIGHT)[0]
    for k in range(chain.n_joints):
        dq = np.zeros(chain.n_joints)
        dq[k] = eps
        Fp, Fm = chain.fk(q0[0] + dq)[-1], chain.fk(q0[0] - dq)[-1]
        dp = (Fp[:3, 3] - Fm[:3, 3]) / (2 * eps)
        dw = log_map(Fp[:3, :3] @ Fm[:3, :3].T) / (2 * eps)
        np.testing.assert_allclose(J[:3, k], dp, atol=1e-7)
        np.testing.assert_allclose(J[3:, k], WEIGHT * dw, atol=1e-7)


def learned_lattice(chain: Chain, path: PtpPath, seed: int) -> np.ndarray:
    """A 10 x 10 lattice learned on the path by Table 1 (q (100, n))."""
    rng = np.random.default_rng(seed)
    rows = cols = 10
    lo, hi = np.maximum(chain.lower, -np.pi), np.minimum(chain.upper, np.pi)
    q = lo + (hi - lo) * rng.random((rows * cols, chain.n_joints))
    n_t, alpha = Schedule(TABLE_1).tables(20_000, start=0)
    radius = np.asarray(neighbourhood_radius(n_t, "width", rows, cols), dtype=float)
    s = rng.random(20_000)
    target = pk.pose_rows(path.point(s), path.R_world_tool(s), WEIGHT)
    pk.train_pose(q, poses_of(chain, q), lattice(rows, cols), *chain_arrays(chain),
                  chain.lower.copy(), chain.upper.copy(), target, radius,
                  np.asarray(alpha, dtype=float), False, False, 0.05, WEIGHT)
    return q


@pytest.mark.parametrize(("name", "seed"), [("panda", 1), ("ur5", 2)])
def test_refined_pose_readout_is_exact_and_continuous(name: str, seed: int) -> None:
    chain = arm(name)
    path, _ = certified_path(chain, seed)
    q_lattice = learned_lattice(chain, path, seed)
    s = path.samples(100)
    p, R = path.point(s), path.R_world_tool(s)
    pose = poses_of(chain, q_lattice)
    bmu = pk.best_poses(pose, pk.pose_rows(p, R, WEIGHT), WEIGHT)
    # the lattice learned the orientation: its best units are within a few degrees
    assert np.median(rotation_error_angle(R, pk.rotations(pose[bmu], WEIGHT))) < np.radians(2)
    q, _ = refine_path(chain, q_lattice[bmu], p, R, WEIGHT, 30, 1e-3, 1e-4)
    pos, ang = pose_residuals(chain, q, p, R)
    assert np.percentile(pos, 95) <= 1e-6
    assert np.degrees(np.percentile(ang, 95)) <= 0.01
    assert np.all(reachable_poses(chain, q, p, R, WEIGHT, 1e-4))
    assert np.degrees(np.max(np.abs(np.diff(q, axis=0)))) <= 10.0
    assert np.all((q >= chain.lower) & (q <= chain.upper))


def test_an_unreachable_orientation_is_the_nearest_and_flagged() -> None:
    """so100 (tool point at the jaw hinge) asked for its home pose's tool point with the tool
    turned 90 deg about the vertical: its joints cannot turn the jaw so at that point (200
    random starts leave at least 19 deg); the readout gives the nearest pose, flagged, with
    its residual reported."""
    chain = arm("so100")
    q = home_pose(chain)
    F = chain.fk(q[None])[:, -1]
    p, R = F[:, :3, 3], exp_map([0.0, 0.0, np.pi / 2]) @ F[:, :3, :3]
    out = refine_poses(chain, q[None], p, R, WEIGHT, 100, 1e-3)
    pos, ang = pose_residuals(chain, out, p, R)
    assert np.all((out >= chain.lower) & (out <= chain.upper))
    assert not reachable_poses(chain, out, p, R, WEIGHT, 1e-4)[0]
    assert 10.0 < np.degrees(ang[0]) < 90.0  # reported, and better than the start
    # the nearest: no joint vector within the limits nearby does better in the weighted metric
    best = pos[0] ** 2 + (WEIGHT * ang[0]) ** 2
    rng = np.random.default_rng(0)
    trial = np.clip(out + 0.02 * rng.standard_normal((200, chain.n_joints)), chain.lower,
                    chain.upper)
    tp, ta = pose_residuals(chain, trial, np.repeat(p, 200, 0), np.repeat(R, 200, 0))
    assert np.all(tp**2 + (WEIGHT * ta) ** 2 >= best - 1e-12)


def test_a_five_joint_arm_reaches_what_it_can() -> None:
    """so101 has five joints: a tool pose turned 30 deg about the vertical from a reachable one
    cannot be met at the same point; the compromise is flagged with both residuals."""
    chain = arm("so101")
    q = home_pose(chain) + 0.2
    F = chain.fk(q[None])[:, -1]
    p, R = F[:, :3, 3], exp_map([0.0, 0.0, np.radians(30.0)]) @ F[:, :3, :3]
    out = refine_poses(chain, q[None], p, R, WEIGHT, 100, 1e-3)
    pos, ang = pose_residuals(chain, out, p, R)
    assert not reachable_poses(chain, out, p, R, WEIGHT, 1e-4)[0]
    assert pos[0] > 1e-4 or WEIGHT * ang[0] > 1e-4
    # the compromise is better than the start (which had the full 30 deg)
    assert pos[0] ** 2 + (WEIGHT * ang[0]) ** 2 < (WEIGHT * np.radians(30.0)) ** 2


def test_traj_csv_holds_the_orientation_and_track_reads_it(tmp_path: Path) -> None:
    chain = arm("panda")
    path = PtpPath(np.array([0.4, 0.1, 0.4]), np.array([0.4, -0.1, 0.3]), 0.0, 0.0)
    rng = np.random.default_rng(3)
    snap = SimpleNamespace(q=rng.uniform(chain.lower, chain.upper, (4, 5, chain.n_joints)))
    # the point model: no orientation asked (the pose model's is checked below)
    traj = read_out(snap, chain, path, ReadoutConfig(method="lookup", samples=6),
                    model=PointModel(chain))
    assert traj.phi is None  # no principal axis on a general chain
    new = tmp_path / "traj.csv"
    traj.to_csv(new)
    rows = list(csv.DictReader(new.open()))
    assert list(rows[0]) == ["s", *chain.joint_names, "x", "y", "z", "qx", "qy", "qz", "qw",
                             "orientation_residual_deg", "reachable", "residual_m"]
    R = chain.fk(traj.q)[:, -1, :3, :3]
    for k, row in enumerate(rows):
        quat = [float(row[c]) for c in ("qx", "qy", "qz", "qw")]
        np.testing.assert_allclose(quaternion_to_matrix(quat), R[k], atol=1e-12)
        assert float(row["orientation_residual_deg"]) == 0.0  # the path asks none
    # somik track reads the new file and an old one (before the orientation columns) alike
    old = tmp_path / "old.csv"
    columns = ["s", *chain.joint_names, "x", "y", "z", "reachable", "residual_m"]
    old.write_text("\n".join([",".join(columns)]
                             + [",".join(row[c] for c in columns) for row in rows]) + "\n")
    for f in (new, old):
        read = read_trajectory_csv(f, chain)
        np.testing.assert_array_equal(read.q, traj.q)
        np.testing.assert_array_equal(read.s, traj.s)


def test_slerp_path_targets_are_what_the_kernel_learns() -> None:
    R0, R1 = exp_map([0.0, 0.0, 0.0]), exp_map([0.0, 1.0, 0.0])
    path = PtpPath(np.zeros(3), np.ones(3), 0.0, 0.0, R0, R1)
    s = np.array([0.0, 0.25, 1.0])
    np.testing.assert_allclose(path.R_world_tool(s), slerp(R0, R1, s), atol=0)


def test_a_kept_orientation_is_one_rotation_row_for_every_sample() -> None:
    """A path without an orientation: every sample's target is the kept orientation, its
    match rows the pose rows of the points and that rotation (to the bit)."""
    chain = arm("panda")
    model = PoseModel(chain, WEIGHT)
    path = PtpPath(chain.tool_position(home_pose(chain)), np.array([0.3, 0.2, 0.4]), 0.0, 0.0)
    s = np.array([0.0, 0.3, 1.0])
    t = model.targets(path, s)
    R = model.kept_orientation(path)
    np.testing.assert_array_equal(t.R_world_tool, np.broadcast_to(R, (3, 3, 3)))
    np.testing.assert_array_equal(t.match, pk.pose_rows(path.point(s), t.R_world_tool, WEIGHT))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_the_engine_and_readout_learn_and_meet_the_path_orientation() -> None:
    """The whole pipeline on a certified panda path: model_for gives the pose model (the path
    has an orientation), SomEngine learns with it and read_out reads its snapshot with it."""
    chain = arm("panda")
    path, _ = certified_path(chain, 1)
    learning = LearningConfig(iterations=20_000)
    snap = SomEngine(chain, path, learning).run()
    assert isinstance(snap.model, PoseModel)
    traj = read_out(snap, chain, path, ReadoutConfig())
    m = traj.metrics
    assert m["unreachable_fraction"] == 0.0
    assert m["tip_error_p95_m"] <= 1e-6 and m["orientation_error_p95_deg"] <= 0.01
    assert np.degrees(m["max_joint_step_rad"]) <= 10.0
    np.testing.assert_allclose(
        traj.orientation_residual_deg,
        np.degrees(rotation_error_angle(path.R_world_tool(traj.s),
                                        quaternion_to_matrix(traj.quaternion))), atol=1e-9)
    # none: the point model, no orientation asked
    plain = SomEngine(chain, path, LearningConfig(iterations=500, orient="none")).run()
    assert isinstance(plain.model, PointModel)
    assert "orientation_error_p95_deg" not in read_out(plain, chain, path, ReadoutConfig(
        samples=5)).metrics


@pytest.mark.parametrize("seed", range(3))
def test_pose_readout_is_exact_on_random_chains(seed: int) -> None:
    """Random 6-joint chains with rotated joint origins (tests/test_models.py's), on a line +
    slerp path certified reachable: the pose model meets point and orientation."""
    from tests.test_models import _random_chain

    chain = _random_chain(seed)
    rng = np.random.default_rng(200 + seed)
    for _ in range(20):  # two configurations whose line + slerp is certified reachable
        qa, qb = rng.uniform(-2.0, 2.0, (2, chain.n_joints))
        qb = qa + 0.25 * (qb - qa) / np.linalg.norm(qb - qa)
        path = pose_path(chain, qa, qb)
        if path.length > 0.01 and reached_densely(chain, path, qa, WEIGHT):
            break
    else:
        pytest.fail("no certified path found on this chain")
    snap = SomEngine(chain, path, LearningConfig(iterations=20_000)).run()
    assert isinstance(snap.model, PoseModel)
    m = read_out(snap, chain, path, ReadoutConfig()).metrics
    assert m["unreachable_fraction"] <= 0.05
    assert m["tip_error_p95_m"] <= 1e-6 and m["orientation_error_p95_deg"] <= 0.01


def test_a_step_against_a_joint_limit_is_clamped_and_solved_again() -> None:
    """A joint the step would take past its limit stops there, and the other joints take
    the step it could not: the linearised error falls further than by clipping alone, and
    every joint stays within its limits."""
    chain = arm("panda")
    q = home_pose(chain)
    q[3] = chain.upper[3]  # the elbow (joint 4) at its upper limit
    J = pk.weighted_jacobian(chain, q[None], WEIGHT)[0]
    e = 0.05 * J[:, 3] + 0.01 * J[:, 0]  # asks joint 4 to go 0.05 rad past its limit
    lam2 = 1e-4
    clamped = pk.clamped_step(J, e, q, chain.lower, chain.upper, lam2)
    clipped = np.clip(q + J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), e), chain.lower,
                      chain.upper)
    assert clamped[3] == chain.upper[3]
    assert np.all((clamped >= chain.lower) & (clamped <= chain.upper))
    left = np.linalg.norm(e - J @ (clamped - q))
    assert left < 0.5 * np.linalg.norm(e - J @ (clipped - q))
    # the compiled kernel takes the same step (one neuron, h = 1, the target e away)
    F = chain.fk(q[None])[:, -1]
    dp, rot = e[:3], e[3:] / WEIGHT
    target = pk.pose_rows(F[:, :3, 3] + dp, exp_map(rot)[None] @ F[:, :3, :3], WEIGHT)
    e_kernel = pk.pose_error(poses_of(chain, q[None]), target, WEIGHT)[0]
    q_kernel = q[None].copy()
    pk.train_pose(q_kernel, poses_of(chain, q_kernel), lattice(1, 1), *chain_arrays(chain),
                  chain.lower.copy(), chain.upper.copy(), target, np.zeros(1), np.ones(1),
                  False, False, 1e-2, WEIGHT)
    np.testing.assert_allclose(
        q_kernel[0], pk.clamped_step(J, e_kernel, q, chain.lower, chain.upper, lam2),
        atol=1e-12)


def test_the_pose_model_starts_in_the_middle_of_the_limits_and_reaches_the_path() -> None:
    """learning.initial_angles auto: the pose model draws eq. (6)'s numbers into the middle
    quarter of each joint's range (uniform: eq. (6) itself, the planar model's auto); on panda's
    default path nearly every neuron then ends on the path, where eq. (6)'s uniform starts
    leave about a third stranded against a joint limit (docs/algorithm.md)."""
    from somik.arms import ArmSetup, with_robot

    setup = ArmSetup.load(with_robot(SomikConfig(), name="panda"))
    chain, path = setup.chain, setup.path
    middle = SomEngine(chain, path, LearningConfig())
    uniform = SomEngine(chain, path, LearningConfig(initial_angles="uniform"))
    assert middle.model.initial_angles == "middle" and uniform.model.kind == "pose"
    lo, hi = np.maximum(chain.lower, -np.pi), np.minimum(chain.upper, np.pi)
    draws = (uniform.snapshot().q.reshape(-1, 7) - lo) / (hi - lo)  # eq. (6)'s O in [0, 1)
    assert draws.min() >= 0.0 and draws.max() < 1.0 and draws.max() > 0.95
    np.testing.assert_allclose(middle.snapshot().q.reshape(-1, 7),
                               0.5 * (lo + hi) + (draws - 0.5) * 0.25 * (hi - lo), atol=1e-12)
    share = {}
    for name, engine in (("middle", middle), ("uniform", uniform)):
        snap = engine.run()
        _, dist = snap.model.project(snap.p_tip.reshape(-1, 3), path)
        share[name] = (float(np.mean(dist <= 0.01)), snap.dead_units)
    assert share["middle"][0] >= 0.95 and share["middle"][1] <= 10, share
    assert share["uniform"][0] <= 0.8 and share["uniform"][1] >= 30, share


def test_the_paper_arms_initial_angles_are_eq_6_whatever_auto_says() -> None:
    from somik.config import PathConfig

    chain = load_chain()
    path = PtpPath.from_config(PathConfig())
    auto = SomEngine(chain, path, LearningConfig(rows=4, cols=4)).snapshot().q
    uniform = SomEngine(chain, path, LearningConfig(rows=4, cols=4, initial_angles="uniform"))
    np.testing.assert_array_equal(auto, uniform.snapshot().q)
    middle = SomEngine(chain, path, LearningConfig(rows=4, cols=4, initial_angles="middle"))
    assert not np.array_equal(auto, middle.snapshot().q)
