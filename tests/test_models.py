"""The arm-model protocol (somik.models), tested once per model by the same parametrised suite.

Each :class:`Case` is one model on one arm with a hand-set lattice and the model's own formulas
written out in numpy (its weights, eq. (8)/(9), and one neuron's update, eq. (4) and (10)): the
suite checks the model's compiled learning step and its readouts against them. A new model is
one more entry in :data:`CASES`.

The paper's scenario is also pinned: the lattice, history and readouts of the same seeds are the
numbers measured before the model layer existed, to within a stated tolerance (the last bits of
a long run depend on the CPU's C library and BLAS).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from somik.arms import ArmSetup, default_path, published_urdf, with_robot
from somik.config import LearningConfig, ReadoutConfig, SomikConfig
from somik.errors import ConfigError, Stopped
from somik.models import ArmModel, PlanarModel, PointModel, PoseModel, model_for
from somik.models.pose_refine import refine_poses
from somik.orientation import log_map, rpy_to_matrix
from somik.path import PtpPath
from somik.readout import Trajectory, read_out
from somik.readout_methods import READOUT_METHODS, READOUTS
from somik.robot import Chain, home_pose, load_chain, paper_arm, position_ik
from somik.schedule import PRESETS
from somik.som import SomEngine

# --------------------------------------------------------------------------------------------
# The cases: a model, a path, a hand-set lattice and the model's formulas in numpy


ROWS, COLS = 3, 4
"""The hand-set lattice: 3 x 4 neurons, flat index row * 4 + column."""

BMU = 5
"""The neuron (row 1, column 1) the hand-set lattice puts nearest the target."""

S_TARGET = 0.5
"""The path sample learned in the one-step tests."""


def default_path_of(chain: Chain) -> PtpPath:
    """The arm's default path (somik.arms.default_path for the model of a path not chosen)."""
    return PtpPath.from_config(default_path(chain, model_for(chain, None, LearningConfig())))


def _planar_wrist(model: PlanarModel, theta: np.ndarray) -> np.ndarray:
    """Eq. (8) with a = 1: the wrist (r, z) of planar angles ``theta (N, 3)``."""
    L, L0 = model.arm.lengths, model.arm.L0
    c1, c12 = theta[:, 0], theta[:, 0] + theta[:, 1]
    return np.stack([L[0] * np.sin(c1) + L[1] * np.sin(c12),
                     L0 + L[0] * np.cos(c1) + L[1] * np.cos(c12)], axis=1)


def _planar_step(
    model: PlanarModel, theta: np.ndarray, target: np.ndarray, phi: float, h: float
) -> np.ndarray:
    """One neuron's update: the wrist exactly to W + h (X - W) by the two-link IK on the
    neuron's elbow branch (eq. (4), ``realisation = exact``), then eq. (10): the wrist joint
    turned by h of the principal-axis error."""
    L1, L2 = model.arm.lengths[:2]
    W = _planar_wrist(model, theta[None])[0]
    dr, dz = W + h * (target - W) - np.array([0.0, model.arm.L0])
    c2 = (dr * dr + dz * dz - L1 * L1 - L2 * L2) / (2 * L1 * L2)
    t2 = math.copysign(math.acos(c2), math.sin(theta[1]))
    t1 = math.atan2(dr, dz) - math.atan2(L2 * math.sin(t2), L1 + L2 * math.cos(t2))
    error = phi - (t1 + t2 + theta[2])
    error = (error + math.pi) % (2 * math.pi) - math.pi
    return np.array([t1, t2, theta[2] + h * error])


def _planar_lattice(model: PlanarModel, path: PtpPath) -> np.ndarray:
    """Planar angles well inside the limits; neuron :data:`BMU` 3 cm from the target's wrist."""
    rng = np.random.default_rng(5)
    theta = rng.uniform(-1.2, 1.2, (ROWS * COLS, 3))
    theta[:, 1] = np.abs(theta[:, 1]) + 0.3  # elbow-up, away from straight
    t = model.targets(path, np.array([S_TARGET]))
    near, _ = model.arm.ik(t.r - 0.03, t.z + 0.01, t.phi + 0.2, 1)
    theta[BMU] = near[0]
    return theta


def _point_weights(model: PointModel, q: np.ndarray) -> np.ndarray:
    """The tool point by the chain's forward kinematics (the frames' product)."""
    return model.chain.fk(q)[:, -1, :3, 3]


def _point_step(
    model: PointModel, q: np.ndarray, target: np.ndarray, phi: float, h: float
) -> np.ndarray:
    """Eq. (4) in joint space: dq = J^T (J J^T + lambda^2 I)^-1 h (X - p), clipped."""
    chain = model.chain
    J = chain.jacobian(q[None])[0, :3]
    e = h * (target - _point_weights(model, q[None])[0])
    lam = LearningConfig().damping
    dq = J.T @ np.linalg.solve(J @ J.T + lam * lam * np.eye(3), e)
    return np.clip(q + dq, chain.lower, chain.upper)


def _point_lattice(model: PointModel, path: PtpPath) -> np.ndarray:
    """Joint vectors near the arm's home pose; neuron :data:`BMU` 2 cm from the target."""
    chain = model.chain
    rng = np.random.default_rng(7)
    home = home_pose(chain)
    q = np.clip(home + rng.uniform(-0.6, 0.6, (ROWS * COLS, chain.n_joints)),
                chain.lower, chain.upper)
    p = path.point(S_TARGET) + np.array([0.02, 0.0, 0.0])
    q[BMU] = position_ik(chain, home, p)
    return q


def _pose_weights(model: PoseModel, q: np.ndarray) -> np.ndarray:
    """The tool point and the orientation (times w / sqrt(2)) by forward kinematics."""
    T = model.chain.fk(q)[:, -1]
    c = model.weight / math.sqrt(2.0)
    return np.concatenate([T[:, :3, 3], c * T[:, :3, :3].reshape(-1, 9)], axis=1)


def _pose_error(model: PoseModel, q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``[p_t - p; w log(R_t R^T)]`` of one ``q (n,)`` to a pose row, by scipy-free numpy."""
    w = _pose_weights(model, q[None])[0]
    c = model.weight / math.sqrt(2.0)
    M = target[3:].reshape(3, 3) @ w[3:].reshape(3, 3).T / (c * c)
    angle = math.acos(min(1.0, max(-1.0, 0.5 * (np.trace(M) - 1.0))))
    v = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    rot = v * (angle / math.sin(angle)) if angle > 1e-9 else v
    return np.concatenate([target[:3] - w[:3], model.weight * rot])


def _pose_step(
    model: PoseModel, q: np.ndarray, target: np.ndarray, phi: float, h: float
) -> np.ndarray:
    """Eq. (4)/(10) on the pose: dq = J^T (J J^T + lambda^2 I)^-1 h e, ``J = [J_v; w J_w]``
    (no joint of the hand-set lattice reaches a limit; the clamping there is tested in
    tests/test_pose.py); J by central finite differences of the tool pose (the point's change
    and the turn log(R(q + dq) R(q - dq)^T)), not the chain's Jacobian."""
    chain = model.chain
    e = _pose_error(model, q, target)
    eps = 1e-6
    J = np.empty((6, chain.n_joints))
    for k in range(chain.n_joints):
        dq = np.zeros(chain.n_joints)
        dq[k] = eps
        Fp, Fm = chain.fk(q + dq)[-1], chain.fk(q - dq)[-1]
        J[:3, k] = (Fp[:3, 3] - Fm[:3, 3]) / (2 * eps)
        J[3:, k] = model.weight * log_map(Fp[:3, :3] @ Fm[:3, :3].T) / (2 * eps)
    lam = LearningConfig().damping
    dq = J.T @ np.linalg.solve(J @ J.T + lam * lam * np.eye(6), h * e)
    return np.clip(q + dq, chain.lower, chain.upper)


def _pose_lattice(model: PoseModel, path: PtpPath) -> np.ndarray:
    """Joint vectors near the home pose; neuron :data:`BMU` 1 cm from the target's point, its
    orientation the target's."""
    chain = model.chain
    rng = np.random.default_rng(11)
    home = home_pose(chain)
    q = np.clip(home + rng.uniform(-0.6, 0.6, (ROWS * COLS, chain.n_joints)),
                chain.lower, chain.upper)
    t = model.targets(path, np.array([S_TARGET]))
    q[BMU] = refine_poses(chain, home[None], t.p_world + np.array([0.01, 0.0, 0.0]),
                          t.R_world_tool, model.weight, 100, 1e-3)[0]
    return q


def _panda_pose() -> tuple[ArmModel, PtpPath]:
    chain = load_chain(*published_urdf("panda"))
    path = default_path_of(chain)
    R = chain.fk(home_pose(chain)[None])[0, -1, :3, :3]
    turned = R @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # 90 deg
    return PoseModel(chain, 0.1), PtpPath(path.p_world_start, path.p_world_end, 0.0, 0.0, R,
                                          turned)


@dataclass(frozen=True)
class Case:
    """One model under the protocol suite."""

    name: str
    build: Callable[[], tuple[ArmModel, PtpPath]]
    lattice: Callable[[ArmModel, PtpPath], np.ndarray]
    """A hand-set lattice ``(ROWS * COLS, m)`` with neuron :data:`BMU` nearest the target."""
    weights: Callable[[ArmModel, np.ndarray], np.ndarray]
    """The model's weights in numpy, ``(N, m) -> (N, d)``."""
    step: Callable[[ArmModel, np.ndarray, np.ndarray, float, float], np.ndarray]
    """One neuron's update in numpy: ``(state (m,), match target (d,), phi, h) -> (m,)``."""
    atol: float = 1e-12
    """How closely the update agrees (rad): the pose model's numpy step takes its Jacobian
    from finite differences of its own error, good to about 1e-10."""


def _bundled() -> tuple[ArmModel, PtpPath]:
    chain = load_chain()
    return PlanarModel(chain, paper_arm(chain)), PtpPath.from_config(SomikConfig().path)


def _xarm7() -> tuple[ArmModel, PtpPath]:
    chain = load_chain(*published_urdf("xarm7"))
    return PointModel(chain), default_path_of(chain)


CASES = [
    Case("planar-bundled", _bundled, _planar_lattice, _planar_wrist, _planar_step),
    Case("point-xarm7", _xarm7, _point_lattice, _point_weights, _point_step),
    Case("pose-panda", _panda_pose, _pose_lattice, _pose_weights, _pose_step, atol=1e-9),
]


@pytest.fixture(params=CASES, ids=lambda case: case.name)
def case(request) -> Case:
    return request.param


@pytest.fixture
def built(case: Case) -> tuple[ArmModel, PtpPath]:
    return case.build()


def _grid() -> np.ndarray:
    i, j = np.divmod(np.arange(ROWS * COLS), COLS)
    return np.stack([i, j], axis=1).astype(float)


# --------------------------------------------------------------------------------------------
# The learning side


def test_model_for_classifies_the_arms() -> None:
    bundled, _ = _bundled()
    xarm7, path = _xarm7()
    none = LearningConfig(orient="none")
    assert isinstance(model_for(bundled.chain, path, LearningConfig()), PlanarModel)
    assert isinstance(model_for(bundled.chain, path, none), PlanarModel)
    # rule 3: 7 joints learn the pose (the home pose's orientation); none: the point only
    assert isinstance(model_for(xarm7.chain, path, LearningConfig()), PoseModel)
    assert isinstance(model_for(xarm7.chain, path, none), PointModel)
    # rule 1: a path with an orientation makes any arm a pose model, unless none
    turned = PtpPath(path.p_world_start, path.p_world_end, 0.0, 0.0, np.eye(3))
    assert isinstance(model_for(bundled.chain, turned, LearningConfig()), PoseModel)
    assert isinstance(model_for(bundled.chain, turned, none), PlanarModel)
    assert model_for(bundled.chain, path, LearningConfig()).plane() is not None
    assert model_for(xarm7.chain, path, LearningConfig()).plane() is None


def test_weights_are_the_models_formula(case: Case, built) -> None:
    model, path = built
    state = case.lattice(model, path)
    np.testing.assert_allclose(model.weights(state), case.weights(model, state), atol=1e-12)


def test_hand_set_lattice_has_the_expected_bmu(case: Case, built) -> None:
    model, path = built
    state = case.lattice(model, path)
    t = model.targets(path, np.array([S_TARGET]))
    d2 = np.sum((case.weights(model, state) - t.match[0]) ** 2, axis=1)
    assert int(np.argmin(d2)) == BMU  # the lattice is set up so
    weights = model.weights(state)
    bmu = model.learn(state, weights, _grid(), t, np.array([0.0]), np.array([0.0001]),
                      LearningConfig())
    assert bmu == BMU


@pytest.mark.parametrize("radius", [0.0, 1.0])
def test_one_learning_step_is_the_models_update(case: Case, built, radius: float) -> None:
    model, path = built
    state = case.lattice(model, path)
    before = state.copy()
    t = model.targets(path, np.array([S_TARGET]))
    alpha = 0.3
    weights = model.weights(state)
    bmu = model.learn(state, weights, _grid(), t, np.array([radius]), np.array([alpha]),
                      LearningConfig())
    assert bmu == BMU
    moved = np.max(np.abs(_grid() - _grid()[BMU]), axis=1) <= radius  # Chebyshev, hard
    assert np.count_nonzero(moved) == (1 if radius == 0.0 else 9)
    phi = float(path.phi(S_TARGET))
    for j in np.flatnonzero(moved):
        want = case.step(model, before[j], t.match[0], phi, alpha)
        np.testing.assert_allclose(state[j], want, rtol=0, atol=case.atol)
    np.testing.assert_array_equal(state[~moved], before[~moved])
    # the weights are kept up to date with the state
    np.testing.assert_allclose(weights, case.weights(model, state), atol=1e-12)


def test_snapshot_positions_are_the_chains_kinematics(case: Case, built) -> None:
    model, path = built
    state = case.lattice(model, path)
    eval_targets = model.targets(path, path.samples(40))
    q = model.joint_q(state, model.tips(state, model.weights(state)), eval_targets)
    assert q.shape == (ROWS * COLS, model.chain.n_joints)
    p_wrist, p_tip = model.lattice_positions(q)
    np.testing.assert_allclose(p_tip, model.chain.tool_position(q), atol=1e-12)
    np.testing.assert_allclose(p_wrist, model.chain.fk(q)[:, -2, :3, 3], atol=1e-12)


# --------------------------------------------------------------------------------------------
# The paper's scenario and the other arms' runs, pinned (numbers measured on the engine before
# the model layer existed, to within FINGERPRINT_TOL)


def _fingerprint(a: np.ndarray) -> tuple[float, float]:
    """The sum of every element and their sum weighted by 1, 2, ..., 7, 1, 2, ... (the flat
    index mod 7, plus 1), both summed exactly (``math.fsum``; a product by a small integer is
    rounded the same on any machine): the same array gives the same two numbers on any CPU,
    whatever BLAS or SIMD kernel numpy picks."""
    a = np.asarray(a, dtype=float).ravel()
    weights = np.arange(a.size) % 7 + 1.0
    return math.fsum(a.tolist()), math.fsum((a * weights).tolist())


FINGERPRINT_TOL = 1e-6
"""How far a fingerprint may be from its pinned value, per element of its array (in the array's
unit: rad, m, or the history's): the sum may move by ``n * 1e-6``, the weighted sum by
``4 n * 1e-6`` (``n`` elements). Why not exact: the kernels call the C library's sin, cos and
atan2, whose last bit depends on the CPU (glibc picks an FMA or a non-FMA variant), and the
readouts call BLAS, which picks a kernel per CPU; 20,000 learning steps carry a last-bit
difference on to a few neurons. glibc's non-FMA variant against its FMA one on the same
x86-64 machine (``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-AVX``) moves seed 0's q by up to
2e-5 rad in 29 of 400 elements and its fingerprints by 2.2e-5 and 9.8e-5, 18 times inside this
tolerance; another seed's lattice is 0.6 away in the sum of q (1,500 times outside it)."""


def _assert_fingerprints(
    got: tuple, want: tuple, arrays: tuple[np.ndarray, ...], what: str
) -> None:
    """``got`` (fingerprints, or exact counts as ints) matches ``want`` within
    :data:`FINGERPRINT_TOL`, each fingerprint's tolerance scaled by its array's size."""
    for name, g, w, a in zip(what.split(), got, want, arrays, strict=True):
        if isinstance(w, int):
            assert g == w, name
            continue
        n = np.asarray(a).size
        tol = (FINGERPRINT_TOL * n, FINGERPRINT_TOL * 4 * n)
        assert abs(g[0] - w[0]) <= tol[0] and abs(g[1] - w[1]) <= tol[1], (name, g, w)


PAPER_LATTICES = {
    0: ((124.075392624, 440.020976294), (90.4015879005, 360.920566815),
        (410658.100124, 1684418.59029)),
    1: ((131.006352967, 556.288651246), (89.7939465195, 360.355422884),
        (410703.006794, 1684588.29906)),
    2: ((130.442629858, 500.701663859), (89.7306640591, 358.252110854),
        (410776.844515, 1684888.5074)),
}
"""Seed -> fingerprints of the final q, p_tip and history of the paper's scenario, measured with
the exact step vectorised over each row of the region (its own branch-free atan2 and angle
addition in place of the C library's atan2, acos, sin and cos): the same on an AVX2 EPYC,
with numba compiling for Haswell and OpenBLAS's Haswell kernels, and with glibc's non-FMA
variants. The step before it (the C library's functions) learned other lattices from the same
seeds, as a last-bit difference carried over 20,000 steps does (seed 0: 126.43 in the sum of q)."""

OTHER_LATTICES = {
    "xarm7": ((313.787669603, 1265.23713185), (114.143456088, 455.685989865),
        (10743.1264074, 49765.2255732)),
    "so100": ((71.3353480838, 283.776208927), (-9.32388509161, -36.6135678804),
        (10770.7439225, 49871.3967266)),
}
"""Arm -> fingerprints of q, p_tip and history after 3000 iterations of seed 0 on its default
path (xarm7: the point model; so100: the planar model of an arm with zero-pose offsets)."""

POSE_LATTICES = {
    "panda": ((29.5595379838, 554.332597541), (103.264644379, 411.695267328),
        (410273.642695, 1683094.37592)),
    "xarm7": ((172.817288502, 785.862901512), (113.801460276, 454.174449419),
        (410338.809338, 1683102.31079)),
}
"""Arm -> fingerprints of q, p_tip and history of the pose model's whole default run (seed 0,
Table 1, its default path), measured with the pose kernel before it was made cheaper per
iteration (frames in registers, the 6 x 6 Cholesky unrolled, the competition started at the
nearest point): the faster kernel computes the same numbers."""

PINNED_READOUTS = {
    ("bundled", "waypoints"): ((124.075392624, 496.552424866), (52.7532608857, 209.861666771), 99,
        (0.495360358997, 2.39510099063)),
    ("bundled", "lookup"): ((117.850631843, 472.616811207), (50, 198.98989899), 95,
        (0.33829832928, 1.19255618257)),
    ("bundled", "refined"): ((117.799915446, 472.199189467), (50, 198.98989899), 95,
        (0.0834297289784, 0.184467093797)),
    ("xarm7", "waypoints"): ((269.805372452, 1045.3256461), (48.3253740783, 192.179839868), 100,
        (0.0120676759683, 0.0500593847244)),
    ("xarm7", "lookup"): ((312.214633825, 1313.84216559), (50, 198.98989899), 100,
        (0.153695493083, 0.560045903589)),
    ("xarm7", "refined"): ((1186.02175452, 4547.65124231), (50, 198.98989899), 100,
        (1.67927883952e-14, 6.63986080876e-14)),
    ("so100", "waypoints"): ((71.3353480838, 284.186478971), (48.9924678902, 194.910638674), 100,
        (0.00634351974362, 0.0250869389974)),
    ("so100", "lookup"): ((71.9413521405, 286.646374715), (50, 198.98989899), 100,
        (0.0897938881183, 0.315871661595)),
    ("so100", "refined"): ((71.9414970716, 286.581484576), (50, 198.98989899), 100,
        (5.85421289737e-15, 2.26819744945e-14)),
}
"""(arm, readout) -> fingerprints of the trajectory's q and s, its reachable samples and the
fingerprint of its residuals, from the seed-0 lattices above."""


def _setup(name: str) -> tuple[Chain, PtpPath, SomikConfig]:
    config = SomikConfig() if name == "bundled" else with_robot(SomikConfig(), name=name)
    setup = ArmSetup.load(config)
    return setup.chain, setup.path, setup.config


def _assert_lattice(snap, want: tuple) -> None:
    arrays = (snap.q, snap.p_tip, snap.history)
    _assert_fingerprints(tuple(map(_fingerprint, arrays)), want, arrays, "q p_tip history")


@pytest.mark.parametrize("seed", sorted(PAPER_LATTICES))
def test_paper_lattices_are_as_pinned(seed: int) -> None:
    chain, path, config = _setup("bundled")
    snap = SomEngine(chain, path, dataclasses.replace(config.learning, seed=seed)).run()
    _assert_lattice(snap, PAPER_LATTICES[seed])


@pytest.mark.parametrize("name", sorted(POSE_LATTICES))
def test_pose_lattices_are_as_pinned(name: str) -> None:
    chain, path, config = _setup(name)
    snap = SomEngine(chain, path, config.learning).run()
    assert isinstance(snap.model, PoseModel)
    _assert_lattice(snap, POSE_LATTICES[name])


@pytest.mark.parametrize("name", ["bundled", *OTHER_LATTICES])
def test_readouts_are_as_pinned(name: str) -> None:
    chain, path, config = _setup(name)
    learning = config.learning
    if name != "bundled":
        learning = dataclasses.replace(learning, iterations=3000)
    if name == "xarm7":  # as the point model learned it (orient none: position only)
        learning = dataclasses.replace(learning, orient="none")
    snap = SomEngine(chain, path, learning).run()
    if name != "bundled":
        _assert_lattice(snap, OTHER_LATTICES[name])
    for method in ("waypoints", "lookup", "refined"):  # the paper's choice of neurons
        traj = read_out(snap, chain, path, ReadoutConfig(method=method,
                                                         continuity_m_per_rad=0.0))
        arrays = (traj.q, traj.s, traj.reachable, traj.residual_m)
        got = (_fingerprint(traj.q), _fingerprint(traj.s), int(traj.reachable.sum()),
               _fingerprint(traj.residual_m))
        _assert_fingerprints(got, PINNED_READOUTS[name, method], arrays,
                             f"{method}.q {method}.s {method}.reachable {method}.residual_m")


# --------------------------------------------------------------------------------------------
# The readout side


QUICK = LearningConfig(rows=6, cols=6, iterations=2000, schedule=PRESETS["fast"].phases)
"""A short run: the readouts start from its lattice."""


def _learned(model: ArmModel, path: PtpPath, learning: LearningConfig = QUICK):
    return SomEngine(model.chain, path, learning, model=model).run()


def test_readout_registry_is_the_configs_choices() -> None:
    assert READOUT_METHODS == tuple(READOUTS) == ("waypoints", "lookup", "refined")
    assert typing.get_args(typing.get_type_hints(ReadoutConfig)["method"]) == READOUT_METHODS
    with pytest.raises(ConfigError, match=r"readout\.method must be one of waypoints, lookup"):
        ReadoutConfig(method="best")


@pytest.mark.parametrize("method", READOUT_METHODS)
def test_readouts_keep_the_limits_and_the_path_order(case: Case, built, method: str) -> None:
    model, path = built
    traj = read_out(_learned(model, path), model.chain, path, ReadoutConfig(method=method))
    chain = model.chain
    assert np.all(traj.q >= chain.lower) and np.all(traj.q <= chain.upper)
    assert np.all(np.diff(traj.s) >= 0.0)
    np.testing.assert_allclose(traj.p_tip, chain.tool_position(traj.q), atol=1e-12)
    assert len(traj) == (36 - traj.metrics["waypoints_dropped"] if method == "waypoints"
                         else ReadoutConfig().samples)


def test_should_stop_stops_a_refined_readout(case: Case, built) -> None:
    model, path = built
    snap = _learned(model, path)
    readout = ReadoutConfig(method="refined")
    asked = 0

    def never() -> bool:
        nonlocal asked
        asked += 1
        return False

    whole = read_out(snap, model.chain, path, readout)
    counted = read_out(snap, model.chain, path, readout, should_stop=never)
    np.testing.assert_array_equal(counted.q, whole.q)  # asking changes nothing
    assert asked >= 3  # before the readout, and during the refinement

    for stop_at in (1, 2, asked):
        calls = 0

        def after(n: int = stop_at) -> bool:
            nonlocal calls
            calls += 1
            return calls >= n

        with pytest.raises(Stopped):
            read_out(snap, model.chain, path, readout, should_stop=after)
        assert calls == stop_at


def _refined_on(chain: Chain, path: PtpPath, learning: LearningConfig | None = None) -> Trajectory:
    model = model_for(chain, path, learning or LearningConfig())
    return read_out(_learned(model, path), chain, path, ReadoutConfig(method="refined"))


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_refined_readout_is_exact_on_published_arms(name: str) -> None:
    chain = load_chain(*published_urdf(name))
    path = default_path_of(chain)
    traj = _refined_on(chain, path)
    assert traj.metrics["unreachable_fraction"] == 0.0  # the default path is reachable
    assert traj.metrics["tip_error_p95_m"] <= 1e-6
    assert np.all(traj.q >= chain.lower) and np.all(traj.q <= chain.upper)
    assert math.degrees(traj.metrics["max_joint_step_rad"]) <= 10.0


def _random_chain(seed: int, n: int = 6) -> Chain:
    """A chain of ``n`` revolute joints about random axes, each joint's origin turned by a
    random roll, pitch and yaw and shifted up to 0.15 m; limits +-pi."""
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        T[i, :3, :3] = rpy_to_matrix(rng.uniform(-math.pi, math.pi, 3))
        T[i, :3, 3] = rng.normal(0.0, 0.15, 3)
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    T_tool = np.eye(4)
    T_tool[:3, 3] = (0.0, 0.05, 0.1)
    return Chain(
        joint_names=tuple(f"j{i}" for i in range(n)),
        frame_names=(*(f"link{i}" for i in range(n)), "tool"), root_link="root",
        axes=axes, T_parent_joint=T, T_last_tool=T_tool,
        lower=np.full(n, -math.pi), upper=np.full(n, math.pi),
        velocity_limit=np.ones(n), effort_limit=np.ones(n), mass=np.ones(n),
        com=np.zeros((n, 3)), inertia=np.tile(0.01 * np.eye(3), (n, 1, 1)),
    )


@pytest.mark.parametrize("seed", range(4))
def test_refined_readout_is_exact_on_random_chains(seed: int) -> None:
    chain = _random_chain(seed)
    rng = np.random.default_rng(100 + seed)
    p_start = chain.tool_position(rng.uniform(-2.0, 2.0, chain.n_joints))
    direction = rng.normal(size=3)
    path = PtpPath(p_start, p_start + 0.1 * direction / np.linalg.norm(direction), 0.0, 0.0)
    assert model_for(chain, path, LearningConfig()).plane() is None  # no arm plane
    # the tool point only: a random chain need not keep one orientation along a random line
    # (the pose model on random chains: tests/test_pose.py, on a path certified reachable)
    traj = _refined_on(chain, path, LearningConfig(orient="none"))
    assert traj.metrics["unreachable_fraction"] <= 0.1
    assert traj.metrics["tip_error_p95_m"] <= 1e-6
    assert np.all(traj.q >= chain.lower) and np.all(traj.q <= chain.upper)
