"""Rigid-body dynamics: structure of M, RNEA against forward dynamics, an independent Lagrangian
derivation (energies from the robot module's forward kinematics, differentiated numerically),
exact gravity torques, and energy conservation of the free arm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from somik.dynamics import RigidBodyModel
from somik.errors import SomikError
from somik.robot import load_chain

GRAVITY = np.array([0.0, 0.0, -9.81])


def _rpy(rng: np.random.Generator) -> str:
    return " ".join(f"{v:.6f}" for v in rng.uniform(-np.pi, np.pi, 3))


def _inertial(rng: np.random.Generator) -> str:
    """A random but physical inertial: mass, com offset, full inertia tensor rotated by rpy."""
    a, b, c = rng.uniform(0.02, 0.2, 3)  # box half-sizes
    m = rng.uniform(0.2, 2.0)
    ixx, iyy, izz = m * (b * b + c * c) / 3, m * (a * a + c * c) / 3, m * (a * a + b * b) / 3
    xyz = " ".join(f"{v:.6f}" for v in rng.uniform(-0.15, 0.15, 3))
    return (
        f'<inertial><origin xyz="{xyz}" rpy="{_rpy(rng)}"/><mass value="{m:.6f}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>'
        "</inertial>"
    )


def general_chain_urdf(rng: np.random.Generator, n: int) -> str:
    """n revolute joints with random axes and origins, a fixed link after each (folded into the
    moving body), random inertials everywhere, and a tool frame."""
    links = ['<link name="base"/>']
    joints = []
    parent = "base"
    for i in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        xyz = " ".join(f"{v:.6f}" for v in rng.uniform(-0.3, 0.3, 3))
        links.append(f'<link name="l{i}">{_inertial(rng)}</link>')
        links.append(f'<link name="f{i}">{_inertial(rng)}</link>')
        joints.append(
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{xyz}" rpy="{_rpy(rng)}"/>'
            f'<axis xyz="{axis[0]:.6f} {axis[1]:.6f} {axis[2]:.6f}"/>'
            '<limit lower="-3" upper="3" velocity="5" effort="50"/></joint>'
        )
        joints.append(
            f'<joint name="x{i}" type="fixed"><parent link="l{i}"/><child link="f{i}"/>'
            f'<origin xyz="0.05 0.02 0.1" rpy="{_rpy(rng)}"/></joint>'
        )
        parent = f"f{i}"
    links.append('<link name="tool"/>')
    joints.append(
        f'<joint name="tool_joint" type="fixed"><parent link="{parent}"/><child link="tool"/>'
        '<origin xyz="0.1 0 0.05"/></joint>'
    )
    return '<robot name="general">' + "".join(links + joints) + "</robot>"


@pytest.fixture(scope="module")
def arm():
    return load_chain()


@pytest.fixture(scope="module")
def general(tmp_path_factory):
    path = Path(tmp_path_factory.mktemp("urdf")) / "general.urdf"
    path.write_text(general_chain_urdf(np.random.default_rng(7), 5))
    return load_chain(path, "tool")


def _states(chain, seed: int, count: int = 3):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-2.0, 2.0, (3, chain.n_joints)) for _ in range(count)]


@pytest.mark.parametrize("which", ["arm", "general"])
def test_mass_matrix_is_symmetric_positive_definite(which, request):
    chain = request.getfixturevalue(which)
    model = RigidBodyModel(chain)
    for q, _, _ in _states(chain, 0, 5):
        M = model.mass_matrix(q)
        assert M.shape == (chain.n_joints, chain.n_joints)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 1e-6


@pytest.mark.parametrize("which", ["arm", "general"])
def test_inverse_and_forward_dynamics_round_trip(which, request):
    chain = request.getfixturevalue(which)
    model = RigidBodyModel(chain)
    for q, qd, qdd in _states(chain, 1):
        tau = model.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(model.forward_dynamics(q, qd, tau), qdd, atol=1e-9)
        # the pieces: tau = M qdd + b, b = C qd + g
        M = model.mass_matrix(q)
        np.testing.assert_allclose(tau, M @ qdd + model.bias(q, qd), atol=1e-10)
        np.testing.assert_allclose(model.bias(q, np.zeros_like(q)), model.gravity(q), atol=1e-12)


# -- an independent derivation: Lagrangian mechanics on the robot module's forward kinematics ---


def _log_so3(R: np.ndarray) -> np.ndarray:
    angle = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return v * (0.5 if angle < 1e-9 else angle / (2.0 * np.sin(angle)))


def kinetic_energy(chain, q, qd, h=1e-6) -> float:
    """Sum over bodies of 1/2 m |v_com|^2 + 1/2 w^T I w, the velocities by central differences
    of chain.fk along qd (body-frame angular velocity from the relative rotation)."""
    Tp, Tm = chain.fk(q + h * qd), chain.fk(q - h * qd)
    energy = 0.0
    for i in range(chain.n_joints):
        cp = Tp[i, :3, :3] @ chain.com[i] + Tp[i, :3, 3]
        cm = Tm[i, :3, :3] @ chain.com[i] + Tm[i, :3, 3]
        v = (cp - cm) / (2 * h)
        w = _log_so3(Tm[i, :3, :3].T @ Tp[i, :3, :3]) / (2 * h)
        energy += 0.5 * chain.mass[i] * v @ v + 0.5 * w @ chain.inertia[i] @ w
    return energy


def potential_energy(chain, q) -> float:
    T = chain.fk(q)
    return -sum(
        chain.mass[i] * GRAVITY @ (T[i, :3, :3] @ chain.com[i] + T[i, :3, 3])
        for i in range(chain.n_joints)
    )


def lagrangian_mass_matrix(chain, q) -> np.ndarray:
    """M_ij from the kinetic energy, a quadratic form in qd (polarisation identity)."""
    E = np.eye(chain.n_joints)
    ke = [kinetic_energy(chain, q, e) for e in E]
    return np.array([
        [kinetic_energy(chain, q, E[i] + E[j]) - ke[i] - ke[j] for j in range(len(E))]
        for i in range(len(E))
    ])


@pytest.mark.parametrize("which", ["arm", "general"])
def test_dynamics_match_a_numerically_differentiated_lagrangian(which, request):
    chain = request.getfixturevalue(which)
    model = RigidBodyModel(chain, gravity=GRAVITY)
    n = chain.n_joints
    q, qd, _ = _states(chain, 2, 1)[0]
    M = lagrangian_mass_matrix(chain, q)
    np.testing.assert_allclose(model.mass_matrix(q), M, rtol=0, atol=1e-8 * np.abs(M).max())
    # gravity torque = gradient of the potential energy
    h = 1e-5
    g = np.array([
        (potential_energy(chain, q + h * e) - potential_energy(chain, q - h * e)) / (2 * h)
        for e in np.eye(n)
    ])
    np.testing.assert_allclose(model.gravity(q), g, atol=1e-7 * max(1.0, np.abs(g).max()))
    # Coriolis and centrifugal: C qd = dM/dt qd - 1/2 d(qd^T M qd)/dq
    h = 1e-4
    M_dot = (lagrangian_mass_matrix(chain, q + h * qd) - lagrangian_mass_matrix(chain, q - h * qd))
    M_dot /= 2 * h
    grad = np.array([
        (qd @ lagrangian_mass_matrix(chain, q + h * e) @ qd
         - qd @ lagrangian_mass_matrix(chain, q - h * e) @ qd) / (2 * h)
        for e in np.eye(n)
    ])
    c = M_dot @ qd - 0.5 * grad
    coriolis = model.bias(q, qd) - model.gravity(q)
    assert np.abs(c).max() > 1e-3  # the test state does exercise the velocity terms
    np.testing.assert_allclose(coriolis, c, atol=1e-5 * np.abs(c).max())


def test_gravity_torques_of_the_arm_held_horizontal(arm):
    """Shoulder at 90 deg, the rest straight: each body's com lies horizontally out from the
    shoulder axis, so the holding torques are -sum m g x of the bodies beyond each joint."""
    model = RigidBodyModel(arm)
    q = np.array([0.0, np.pi / 2, 0.0, 0.0])
    # distances along the arm from the shoulder axis: joint offsets then the body com
    offsets = np.cumsum([0.0, *[arm.T_parent_joint[i, 2, 3] for i in (2, 3)]])
    x = np.array([offsets[k] + arm.com[1 + k, 2] for k in range(3)])
    m = arm.mass[1:]
    expected = [
        0.0,
        -9.81 * np.sum(m * x),
        -9.81 * np.sum(m[1:] * (x[1:] - offsets[1])),
        -9.81 * m[2] * (x[2] - offsets[2]),
    ]
    np.testing.assert_allclose(model.gravity(q), expected, atol=1e-9)
    np.testing.assert_allclose(model.gravity(np.zeros(4)), 0.0, atol=1e-9)  # straight up


def _free_motion_energy_drift(model, q, qd, dt: float, duration_s: float):
    """Largest |E(t) - E(0)| and largest |KE(t) - KE(0)| along an RK4 run with tau = 0."""
    zero = np.zeros_like(q)
    e0 = model.energy(q, qd)
    kinetic0 = 0.5 * qd @ model.mass_matrix(q) @ qd
    drift = swing = 0.0
    for _ in range(round(duration_s / dt)):
        k1q, k1v = qd, model.forward_dynamics(q, qd, zero)
        k2q = qd + 0.5 * dt * k1v
        k2v = model.forward_dynamics(q + 0.5 * dt * k1q, k2q, zero)
        k3q = qd + 0.5 * dt * k2v
        k3v = model.forward_dynamics(q + 0.5 * dt * k2q, k3q, zero)
        k4q = qd + dt * k3v
        k4v = model.forward_dynamics(q + dt * k3q, k4q, zero)
        q = q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        qd = qd + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        drift = max(drift, abs(model.energy(q, qd) - e0))
        swing = max(swing, abs(0.5 * qd @ model.mass_matrix(q) @ qd - kinetic0))
    return drift, swing


def test_free_arm_conserves_energy_over_two_seconds(arm):
    """No friction, motor or control, a swinging start (about 8 J move between kinetic and
    potential energy). Bound: with RK4 at dt = 0.5 ms the total energy stays within 3e-6 J, and
    the drift is the integrator's: halving dt from 1 ms shrinks it about 2^4 times."""
    model = RigidBodyModel(arm)
    q = np.array([0.3, 1.2, -0.8, 0.5])
    qd = np.array([1.5, -1.0, 2.0, -2.5])
    drift_fine, swing = _free_motion_energy_drift(model, q, qd, 5e-4, 2.0)
    drift_coarse, _ = _free_motion_energy_drift(model, q, qd, 1e-3, 2.0)
    assert swing > 5.0
    assert drift_fine < 3e-6
    assert drift_coarse / drift_fine > 8.0


def test_single_pendulum_exact(tmp_path):
    """One link about y, com 0.3 m out along z, I_yy 0.01: M = I + m c^2, g = -m g c sin q."""
    urdf = (
        '<robot name="p"><link name="base"/><link name="arm"><inertial>'
        '<origin xyz="0 0 0.3"/><mass value="2"/>'
        '<inertia ixx="0.02" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.03"/></inertial></link>'
        '<joint name="hinge" type="continuous"><parent link="base"/><child link="arm"/>'
        '<axis xyz="0 1 0"/></joint></robot>'
    )
    path = tmp_path / "p.urdf"
    path.write_text(urdf)
    model = RigidBodyModel(load_chain(path, "arm"))
    q = np.array([0.7])
    np.testing.assert_allclose(model.mass_matrix(q), [[0.01 + 2 * 0.09]], rtol=1e-12)
    np.testing.assert_allclose(model.gravity(q), [-2 * 9.81 * 0.3 * np.sin(0.7)], rtol=1e-12)
    np.testing.assert_allclose(model.bias(q, [3.0]), model.gravity(q), rtol=1e-12)  # no C
    np.testing.assert_allclose(
        model.energy(q, [3.0]), 0.5 * 0.19 * 9.0 + 2 * 9.81 * 0.3 * np.cos(0.7), rtol=1e-12
    )


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda m: m.mass_matrix([0.0, 0.0]), r"q must have shape \(4,\), got \(2,\)"),
        (lambda m: m.inverse_dynamics(np.zeros(4), [0, np.nan, 0, 0], np.zeros(4)),
         "qd must be finite"),
        (lambda m: m.forward_dynamics(np.zeros(4), np.zeros(4), "x"), "tau must be numbers"),
    ],
)
def test_bad_inputs_name_what_is_valid(arm, call, message):
    with pytest.raises(SomikError, match=message) as err:
        call(RigidBodyModel(arm))
    assert "\n" not in str(err.value)


def test_massless_joint_is_a_one_line_error(tmp_path):
    """A joint that moves no mass has a singular mass matrix: forward dynamics says so."""
    urdf = (
        '<robot name="m"><link name="base"/><link name="arm"/>'
        '<joint name="hinge" type="continuous"><parent link="base"/><child link="arm"/>'
        '<axis xyz="0 1 0"/></joint></robot>'
    )
    path = tmp_path / "m.urdf"
    path.write_text(urdf)
    model = RigidBodyModel(load_chain(path, "arm"))
    np.testing.assert_array_equal(model.mass_matrix([0.3]), [[0.0]])
    with pytest.raises(SomikError, match="not positive definite") as err:
        model.forward_dynamics([0.3], [0.0], [1.0])
    assert "\n" not in str(err.value)
