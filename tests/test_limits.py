"""Tracking within the URDF's limits: the motor torque held at the effort limit, the joint stops
(no joint past its limits, energy never created), the velocity-limit counter, the gains and
gear ratios derived from the arm, and a published arm (ur5, panda) tracking a 0.5 m line in 2 s
within 10 mm with those defaults."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from somik.arms import published_urdf, robots_data_root
from somik.benchmarks.arms import line_trajectory
from somik.config import PAPER_DRIVE, MotorConfig, TrackingConfig, dumps_config, loads_config
from somik.dynamics import RigidBodyModel, new_workspace, stop_at_limits
from somik.models import paper_drive
from somik.robot import load_chain
from somik.tracking import (
    derived_gear_ratio,
    limit_metrics,
    resolve_drive,
    simulate,
    simulate_reference,
)

PUBLISHED = {
    # --robot name: (a home pose, the direction of a reachable 0.5 m line from it)
    "panda": ((0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785), (0.0, 0.6, -0.8)),
    "ur5": ((0.0, -1.2, 1.5, -1.9, -1.57, 0.0), (0.0, 0.6, -0.8)),
}

# a link swinging about a horizontal axis (y): com 0.25 m out along x, so gravity pulls it
# down toward its stop at -0.5 rad; the motor constants make the motor all but absent
PENDULUM = (
    '<robot name="pendulum"><link name="base"/><link name="arm"><inertial>'
    '<origin xyz="0.25 0 0"/><mass value="1.0"/>'
    '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/></inertial></link>'
    '<link name="tip"/>'
    '<joint name="hinge" type="revolute"><parent link="base"/><child link="arm"/>'
    '<axis xyz="0 -1 0"/><limit lower="-0.5" upper="1.5" velocity="4" effort="{effort}"/>'
    '</joint>'
    '<joint name="tip_joint" type="fixed"><parent link="arm"/><child link="tip"/>'
    '<origin xyz="0.5 0 0"/></joint></robot>'
)

# two links about parallel horizontal axes: the elbow's stop couples into the shoulder
DOUBLE = (
    '<robot name="double"><link name="base"/>'
    '<link name="upper"><inertial><origin xyz="0.2 0 0"/><mass value="1.5"/>'
    '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>'
    '<link name="fore"><inertial><origin xyz="0.15 0 0"/><mass value="0.8"/>'
    '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.006"/></inertial></link>'
    '<link name="tip"/>'
    '<joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>'
    '<axis xyz="0 -1 0"/><limit lower="-2" upper="2" velocity="5" effort="40"/></joint>'
    '<joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>'
    '<origin xyz="0.4 0 0"/><axis xyz="0 -1 0"/>'
    '<limit lower="-0.3" upper="0.3" velocity="5" effort="20"/></joint>'
    '<joint name="tip_joint" type="fixed"><parent link="fore"/><child link="tip"/>'
    '<origin xyz="0.3 0 0"/></joint></robot>'
)

PASSIVE = MotorConfig(gear_ratio=(1.0,), torque_constant=(1e-9,), back_emf_constant=(1e-9,),
                      resistance=(1.0,), rotor_inertia=(1e-6,), viscous_friction=(0.0,))
"""Motors that neither drive nor brake (gains 0: no voltage; k_t k_e / R = 1e-18)."""


def _chain(tmp_path: Path, text: str, name: str = "arm.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return load_chain(path, "tip")


def _published(name: str):
    home, direction = PUBLISHED[name]
    if robots_data_root() is None:
        pytest.skip("example-robot-data is not installed (pip install 'somik[robots]')")
    return load_chain(*published_urdf(name)), np.array(home), np.array(direction)


def _line_trajectory(chain, q_home: np.ndarray, p_end: np.ndarray, samples: int = 101):
    """A joint trajectory along the straight line from the home pose's tool point to ``p_end``
    (the benchmark's), and the line's ends."""
    trajectory, error = line_trajectory(chain, q_home, p_end, samples)
    assert error < 1e-9  # reachable, solved
    return trajectory, np.stack([chain.tool_position(q_home), p_end])


def _energy(model: RigidBodyModel, armature: np.ndarray, q: np.ndarray, qd: np.ndarray):
    return np.array([model.energy(a, b) + 0.5 * float(armature @ (b * b))
                     for a, b in zip(q, qd, strict=True)])


# -- the effort limit -------------------------------------------------------------------------


def test_torque_saturates_at_the_effort_limit_of_a_hand_set_arm(tmp_path):
    """A 0.4 rad step up on a 2 N m joint: the PD demand (80 N m) is far beyond 2 N m, the
    torque is held at exactly 2 N m (not less: the limit is reached), and the arm still gets
    there."""
    chain = _chain(tmp_path, PENDULUM.format(effort=2.0))
    tracking = TrackingConfig(kp=(200.0,), kd=(2.0,))
    T = 3001
    q_ref = np.full((T, 1), 1.4)
    result = simulate_reference(chain, q_ref, np.zeros((T, 1)), tracking,
                                MotorConfig(gear_ratio=(100.0,)), q0=np.array([1.0]))
    assert np.abs(result.torque).max() <= 2.0
    assert np.abs(result.torque).max() == pytest.approx(2.0, rel=1e-12)
    assert result.torque_limited.any()
    assert result.metrics["peak_torque_ratio"] == pytest.approx(1.0)
    assert result.metrics["torque_limited_fraction"] > 0.0
    # gravity, m g c cos(q) = 1.3 N m at 1 rad, is within the limit: it holds near the target
    assert abs(result.q[-1, 0] - 1.4) < 0.02
    # the same without the limit (a 100 N m joint) needs far more torque
    free = simulate_reference(_chain(tmp_path, PENDULUM.format(effort=100.0), "free.urdf"),
                              q_ref, np.zeros((T, 1)), tracking,
                              MotorConfig(gear_ratio=(100.0,)), q0=np.array([1.0]))
    assert np.abs(free.torque).max() > 20.0


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_published_arm_tracks_a_half_metre_line_within_its_limits(name):
    """The 0.5 m line from the home pose in 2 s with the gains and motors derived from the arm:
    the tip stays within 10 mm of the line, no torque beyond the URDF's effort limit, no joint
    past its position limits."""
    chain, home, direction = _published(name)
    p_end = chain.tool_position(home) + 0.5 * direction / np.linalg.norm(direction)
    trajectory, line = _line_trajectory(chain, home, p_end)
    result = simulate(chain, trajectory, TrackingConfig(), MotorConfig(), p_world_line=line)
    assert set(result.drive.derived) == {"gear_ratio", "kp", "kd"} and not result.drive.paper
    assert result.metrics["tip_line_deviation_max_m"] < 0.010
    assert np.all(np.abs(result.torque) <= chain.effort_limit)
    assert np.all(result.q >= chain.lower) and np.all(result.q <= chain.upper)
    assert result.metrics["velocity_limit_violations"] == 0.0


def test_a_published_arm_driven_too_hard_stays_within_its_effort_limits():
    """Ur5 asked for the 0.5 m line in 0.25 s with stiff gains: the motors reach their effort
    limits, and never pass them."""
    chain, home, direction = _published("ur5")
    p_end = chain.tool_position(home) + 0.5 * direction / np.linalg.norm(direction)
    trajectory, line = _line_trajectory(chain, home, p_end, samples=21)
    tracking = TrackingConfig(duration_s=0.25, settle_s=0.25, bandwidth_hz=25.0)
    result = simulate(chain, trajectory, tracking, MotorConfig(), p_world_line=line)
    assert result.torque_limited.any()
    assert np.all(np.abs(result.torque) <= chain.effort_limit)
    assert result.metrics["peak_torque_ratio"] == pytest.approx(1.0)


# -- the stops --------------------------------------------------------------------------------


def test_a_passive_arm_falls_onto_its_stop_and_creates_no_energy(tmp_path):
    """The pendulum, let go at 1.2 rad (gravity pulls it down), hits its stop at -0.5 rad: it
    never passes it, its energy never rises (beyond RK4's 1e-7 J), and the impact takes the
    whole kinetic energy (one joint: the inelastic stop leaves nothing to bounce)."""
    chain = _chain(tmp_path, PENDULUM.format(effort=10.0))
    tracking = TrackingConfig(kp=(0.0,), kd=(0.0,))
    T = 2001
    result = simulate_reference(chain, np.full((T, 1), 1.2), np.zeros((T, 1)), tracking,
                                PASSIVE, q0=np.array([1.2]))
    q, qd = result.q[:, 0], result.qd[:, 0]
    assert q.min() >= -0.5
    hit = int(np.argmax(q <= -0.5))
    assert hit > 0 and np.all(q[hit:] == -0.5) and np.all(qd[hit:] == 0.0)
    energy = _energy(RigidBodyModel(chain), np.array([1e-6]), result.q, result.qd)
    assert np.all(np.diff(energy) <= 1e-7)
    # before the hit it is conserved (a free pendulum), after it the arm rests on the stop
    assert np.ptp(energy[:hit]) < 1e-6
    m, g, c = 1.0, 9.81, 0.25
    assert energy[-1] == pytest.approx(m * g * c * math.sin(-0.5), abs=1e-9)
    assert result.metrics["position_limit_fraction"] == pytest.approx((T - hit) / T)


def test_a_joint_resting_on_its_stop_leaves_it_when_driven_off(tmp_path):
    """The pendulum rests on its lower stop (gravity holds it there) and is asked for 0.5 rad:
    the motor lifts it off the stop at once and it gets there; asked for a point beyond the
    stop, it stays on the stop, pressed against it, and never past it."""
    chain = _chain(tmp_path, PENDULUM.format(effort=20.0))
    tracking = TrackingConfig(kp=(50.0,), kd=(2.0,))
    motors = MotorConfig(gear_ratio=(100.0,))
    T = 1501
    up = simulate_reference(chain, np.full((T, 1), 0.5), np.zeros((T, 1)), tracking, motors,
                            q0=np.array([-0.5]))
    assert up.q[1, 0] > -0.5 and abs(up.q[-1, 0] - 0.5) < 0.05
    assert up.metrics["position_limit_fraction"] == pytest.approx(1 / T)  # the first tick
    down = simulate_reference(chain, np.full((T, 1), -0.8), np.zeros((T, 1)), tracking, motors,
                              q0=np.array([-0.5]))
    assert np.all(down.q[:, 0] == -0.5) and np.all(down.qd[:, 0] == 0.0)
    assert np.all(down.torque[1:, 0] < 0.0)  # the motor pushes into the stop


def test_the_stop_impulse_is_the_coupled_inelastic_one(tmp_path):
    """Elbow past its upper stop, moving outward: the impulse at the elbow alone sets its
    velocity to 0 and changes the shoulder's by the bodies' coupling, qd - (qd_e / W_ee) W e_e
    with W = (M + diag(armature))^-1; the kinetic energy drops by qd_e^2 / (2 W_ee)."""
    chain = _chain(tmp_path, DOUBLE)
    model = RigidBodyModel(chain)
    armature = np.array([0.01, 0.02])
    q = np.array([0.4, 0.31])
    qd = np.array([0.7, 1.5])
    W = np.linalg.inv(model.mass_matrix([0.4, 0.3]) + np.diag(armature))
    expected = qd - qd[1] / W[1, 1] * W[:, 1]
    R, p, _, cws, M, _, _ = new_workspace(2)
    q_out, qd_out = q.copy(), qd.copy()
    free = np.zeros(2, dtype=bool)  # no joint held whatever it does
    hits = stop_at_limits(*model.arrays()[:5], armature, np.asarray(chain.lower),
                          np.asarray(chain.upper), q_out, qd_out, free, R, p, cws, M,
                          np.empty(2), np.empty(2), np.empty((2, 2)))
    assert hits == 1
    np.testing.assert_array_equal(q_out, [0.4, 0.3])
    np.testing.assert_allclose(qd_out, expected, rtol=1e-12)
    assert qd_out[1] == 0.0 and qd_out[0] != qd[0]
    Mq = model.mass_matrix([0.4, 0.3]) + np.diag(armature)
    loss = 0.5 * qd @ Mq @ qd - 0.5 * qd_out @ Mq @ qd_out
    assert loss == pytest.approx(qd[1] ** 2 / (2 * W[1, 1]), rel=1e-12)
    # inward motion (or no joint past a limit) is left alone
    qd_in = np.array([0.7, -1.5])
    q_in = q.copy()
    stop_at_limits(*model.arrays()[:5], armature, np.asarray(chain.lower),
                   np.asarray(chain.upper), q_in, qd_in, free, R, p, cws, M,
                   np.empty(2), np.empty(2), np.empty((2, 2)))
    np.testing.assert_array_equal(qd_in, [0.7, -1.5])


def test_a_passive_two_link_arm_on_its_stops_loses_energy_and_stays_inside(tmp_path):
    """The double pendulum let go with a swing: the elbow hits its +-0.3 rad stops again and
    again; no joint ever passes a limit and the energy never rises (the coupled impulse can
    never add energy, unlike zeroing the elbow's velocity alone)."""
    chain = _chain(tmp_path, DOUBLE)
    tracking = TrackingConfig(kp=(0.0,), kd=(0.0,))
    T = 3001
    q0 = np.array([1.0, 0.0])
    result = simulate_reference(chain, np.tile(q0, (T, 1)), np.zeros((T, 2)), tracking,
                                PASSIVE, q0=q0)
    assert np.all(result.q >= chain.lower) and np.all(result.q <= chain.upper)
    on_stop = np.abs(np.abs(result.q[:, 1]) - 0.3) == 0.0
    assert on_stop.any() and not on_stop.all()
    energy = _energy(RigidBodyModel(chain), np.full(2, 1e-6), result.q, result.qd)
    assert np.all(np.diff(energy) <= 1e-7)
    assert energy[-1] < energy[0] - 0.1


def test_a_passive_panda_stays_within_its_limits():
    """The panda with its motors off (a loose arm) from a pose, 2 s under gravity: its joints
    hit their stops, rest and slide on them, never pass them (it used to swing 1126 deg), and
    its energy never rises by more than RK4's 1e-8 J in a tick (a joint resting on a stop is
    held there by its stop, not pushed back into place, which would add energy)."""
    chain, home, _ = _published("panda")
    n = chain.n_joints
    T = 2001
    result = simulate_reference(chain, np.tile(home, (T, 1)), np.zeros((T, n)),
                                TrackingConfig(kp=(0.0,), kd=(0.0,)), PASSIVE, q0=home)
    assert np.all(result.q >= chain.lower) and np.all(result.q <= chain.upper)
    assert result.metrics["position_limit_fraction"] > 0.5
    energy = _energy(RigidBodyModel(chain), np.full(n, 1e-6), result.q, result.qd)
    assert np.all(np.diff(energy) <= 1e-8)
    assert energy[-1] < 0.5 * energy[0]


def _passive_fall(chain, q0: np.ndarray, seconds: float = 3.0, substeps: int = 1):
    """The arm with its motors off (no gains, back-EMF or friction) let go at ``q0``: the
    energy at every control tick, J (the rotors' 1e-6 kg m^2 included)."""
    n = chain.n_joints
    T = round(seconds * 1000) + 1
    result = simulate_reference(chain, np.tile(q0, (T, 1)), np.zeros((T, n)),
                                TrackingConfig(kp=(0.0,), kd=(0.0,), substeps=substeps),
                                PASSIVE, q0=q0)
    assert np.all(result.q >= chain.lower) and np.all(result.q <= chain.upper)
    return _energy(RigidBodyModel(chain), np.full(n, 1e-6), result.q, result.qd)


def _largest_rise(energy: np.ndarray) -> float:
    """The most the energy ever rises above a value it had before, J."""
    return float(np.max(energy - np.minimum.accumulate(energy)))


def test_a_shoulder_knocked_off_its_stop_is_released():
    """The bundled arm let go at q0 = (0.264, -0.766, 1.59, -1.825) for 3 s, motors off: the
    shoulder, resting on its stop, is knocked inward by the elbow's impact; it must then move
    under gravity (it used to stay held and glide at 1.48 rad/s through its range, +5.4 J).
    The energy never rises by more than 1e-6 J, at the default single RK4 step per tick."""
    chain = load_chain()
    energy = _passive_fall(chain, np.array([0.264, -0.766, 1.59, -1.825]))
    assert _largest_rise(energy) <= 1e-6
    assert energy[-1] < energy[0] - 1.0  # the impacts took energy


@pytest.mark.slow
def test_passive_falls_on_every_published_arm_never_gain_energy():
    """Random starts within the limits (six per arm) of the bundled arm and every arm of
    somik.arms, motors off, 3 s: the energy never rises by more than 1e-6 J. The integrator
    step is 0.1 ms (10 RK4 steps a tick) so that RK4's own error on a loose wrist spinning at
    tens of rad/s (up to 1e-4 J over 3 s at 1 ms) stays below what is checked; the stops add
    none at any step."""
    from somik.arms import PUBLISHED_ARMS

    if robots_data_root() is None:
        pytest.skip("example-robot-data is not installed (pip install 'somik[robots]')")
    rng = np.random.default_rng(23)
    chains = {"bundled": load_chain()}
    chains.update({name: load_chain(*published_urdf(name)) for name in PUBLISHED_ARMS})
    for name, chain in chains.items():
        lo = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
        hi = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
        for _ in range(6):
            q0 = rng.uniform(lo, hi)
            rise = _largest_rise(_passive_fall(chain, q0, substeps=10))
            assert rise <= 1e-6, (name, q0.tolist(), rise)


# -- the velocity limit ---------------------------------------------------------------------


def test_velocity_limit_violations_are_counted_on_a_hand_made_run():
    """Two joints with limits 2 and 1 rad/s over five ticks: joint a is too fast at ticks 1 and
    2, joint b at ticks 2 and 4 (at exactly its limit at tick 3: not a violation)."""
    qd = np.array([[0.0, 0.0], [2.5, 0.5], [-3.0, -1.2], [1.0, 1.0], [0.0, 1.1]])
    result = SimpleNamespace(
        joint_names=("a", "b"), q=np.zeros((5, 2)), qd=qd,
        torque=np.array([[0.0, 0.0], [1.0, -4.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]),
        torque_limited=np.zeros((5, 2), dtype=bool),
    )
    chain = SimpleNamespace(velocity_limit=np.array([2.0, 1.0]),
                            effort_limit=np.array([10.0, np.inf]),
                            lower=np.full(2, -1.0), upper=np.full(2, 1.0))
    m = limit_metrics(result, chain)
    assert m["velocity_limit_violations_a"] == 2.0
    assert m["velocity_limit_violations_b"] == 2.0
    assert m["velocity_limit_violations"] == 3.0  # ticks 1, 2 and 4
    assert m["peak_velocity_ratio"] == pytest.approx(1.5)
    assert m["peak_torque_nm_b"] == 4.0
    assert m["peak_torque_ratio"] == pytest.approx(0.1)  # joint b has no effort limit
    assert m["position_limit_fraction"] == 0.0


# -- the derived drive ----------------------------------------------------------------------


def test_derived_gains_on_a_hand_computed_effective_inertia(tmp_path):
    """The double pendulum held at q = (0.4, 0.3): M by hand (two bodies in a vertical plane),
    the shoulder's effective inertia M11' - M12'^2 / M22' with the rotors' G^2 J_m on the
    diagonal, the elbow's M22' - M12'^2 / M11'; then Kp = J (2 pi f)^2 and
    Kd = 2 zeta sqrt(Kp J) - G^2 (b_m + k_t k_e / R)."""
    chain = _chain(tmp_path, DOUBLE)
    q = np.array([0.4, 0.3])
    m1, c1, I1, m2, c2, I2, L = 1.5, 0.2, 0.02, 0.8, 0.15, 0.006, 0.4
    M11 = I1 + m1 * c1**2 + I2 + m2 * (L**2 + c2**2 + 2 * L * c2 * math.cos(q[1]))
    M12 = I2 + m2 * (c2**2 + L * c2 * math.cos(q[1]))
    M22 = I2 + m2 * c2**2
    motors = MotorConfig()
    G = 24.0 / (0.0259 * 5.0)  # the no-load speed is the URDF's 5 rad/s
    arm = G**2 * 3.33e-6
    A11, A22 = M11 + arm, M22 + arm
    J = np.array([A11 - M12**2 / A22, A22 - M12**2 / A11])
    tracking = TrackingConfig(bandwidth_hz=12.0, damping_ratio=0.8)
    drive = resolve_drive(chain, np.tile(q, (5, 1)), tracking, motors)
    np.testing.assert_allclose(drive.motors["gear_ratio"], G, rtol=1e-12)
    np.testing.assert_allclose(drive.inertia, J, rtol=1e-9)
    w = 2 * math.pi * 12.0
    np.testing.assert_allclose(drive.kp, J * w**2, rtol=1e-9)
    D = G**2 * (2.5e-6 + 0.0259 * 0.0259 / 0.611)
    np.testing.assert_allclose(drive.kd, np.maximum(2 * 0.8 * np.sqrt(J * w**2 * J) - D, 0),
                               rtol=1e-9)
    # the largest effective inertia along the reference: the elbow stretched (q2 = 0) is heavier
    rows = np.array([[0.4, 0.3], [0.4, 0.0]])
    assert np.all(resolve_drive(chain, rows, tracking, motors).inertia >= drive.inertia)
    # a value given is used as it is
    given = resolve_drive(chain, np.tile(q, (5, 1)), TrackingConfig(kp=(50.0, 60.0)), motors)
    np.testing.assert_array_equal(given.kp, [50.0, 60.0])
    assert given.derived == ("gear_ratio", "kd")


def test_the_bundled_arm_keeps_the_papers_drive(tmp_path):
    """Left to the arm, the bundled arm (under any tool frame, from a copy of its file) gets the
    paper's RE 30 through 100:1, Kp 2000, Kd 20; the velocity rule alone would give it 100
    too (its URDF's velocity limit is that motor's no-load speed); another arm does not."""
    bundled = load_chain()
    drive = resolve_drive(bundled, np.zeros((1, 4)), TrackingConfig(), MotorConfig())
    assert drive.paper and paper_drive(load_chain(None, "hand_link")) is PAPER_DRIVE
    np.testing.assert_array_equal(drive.motors["gear_ratio"], PAPER_DRIVE["gear_ratio"] * 4)
    np.testing.assert_array_equal(drive.kp, [2000.0] * 4)
    np.testing.assert_array_equal(drive.kd, [20.0] * 4)
    np.testing.assert_allclose(derived_gear_ratio(bundled, MotorConfig()), 100.0, rtol=1e-3)
    assert paper_drive(_chain(tmp_path, DOUBLE)) is None


def test_derived_values_are_written_and_read_as_empty_arrays():
    text = "[tracking]\nkp = []\nkd = [5.0]\n[motors]\ngear_ratio = []\n"
    config = loads_config(text)
    assert config.tracking.kp == () and config.tracking.kd == (5.0,)
    assert config.motors.gear_ratio == ()
    assert "kp = []" in dumps_config(config)
    assert loads_config(dumps_config(config)) == config
