"""The smooth tracking reference and the effort limits: its derivatives against finite
differences, no overshoot, rest at both ends; the shortest duration within the velocity and
effort limits checked independently (the joint trajectory differenced, RNEA, the motors' terms),
and a shorter one beyond them; the one-line warning."""

from __future__ import annotations

import numpy as np
import pytest

from somik.arms import published_urdf, robots_data_root
from somik.cli import run
from somik.config import MotorConfig, TrackingConfig
from somik.dynamics import RigidBodyModel
from somik.robot import home_pose, load_chain
from somik.tracking import (
    duration_within_effort,
    duration_within_limits,
    joint_reference,
    knot_times,
    reference_shape,
    smooth_reference,
    torque_terms,
)

robots = pytest.mark.skipif(robots_data_root() is None, reason="example-robot-data")


def wiggly(n: int, K: int = 12, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A trajectory of ``K`` samples with turning points: a ramp plus noise, ``(s, q)``."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, K)
    q = s[:, None] * rng.uniform(-1.0, 1.0, n) + 0.1 * rng.standard_normal((K, n))
    return s, q


@pytest.mark.parametrize("profile", ["constant", "trapezoidal", "quintic"])
def test_the_smooth_reference_passes_the_samples_and_its_rates_are_its_derivatives(profile):
    s, q = wiggly(3)
    tracking = TrackingConfig(profile=profile, duration_s=1.5)
    at = knot_times(s, tracking) * 1.5
    q_at, qd_at, _ = smooth_reference(s, q, at, tracking)
    np.testing.assert_allclose(q_at, q, atol=1e-9)
    assert np.all(qd_at[[0, -1]] == 0.0)  # at rest at both ends
    h = 1e-6
    t = np.linspace(0.001, 1.499, 3001)
    qa, qda, qdda = smooth_reference(s, q, t, tracking)
    qp, qdp, _ = smooth_reference(s, q, t + h, tracking)
    qm, qdm, _ = smooth_reference(s, q, t - h, tracking)
    np.testing.assert_allclose((qp - qm) / (2 * h), qda, atol=1e-5)
    away = np.min(np.abs(t[:, None] - at[None]), axis=1) > 2 * h  # acceleration jumps at knots
    np.testing.assert_allclose(((qdp - qdm) / (2 * h))[away], qdda[away], rtol=1e-4, atol=1e-3)
    # no overshoot: between two samples the reference stays between them
    j = np.clip(np.searchsorted(at, t) - 1, 0, len(at) - 2)
    lo, hi = np.minimum(q[j], q[j + 1]), np.maximum(q[j], q[j + 1])
    assert np.all(qa >= lo - 1e-12) and np.all(qa <= hi + 1e-12)
    # speed continuous: no jump at any sample
    _, before, _ = smooth_reference(s, q, at[1:-1] - 1e-9, tracking)
    _, after, _ = smooth_reference(s, q, at[1:-1] + 1e-9, tracking)
    np.testing.assert_allclose(before, after, atol=1e-6)


def test_auto_reads_lines_for_the_paper_arm_and_smooth_for_another(chain):
    assert reference_shape(chain, TrackingConfig()) == "lines"
    assert reference_shape(chain, TrackingConfig(reference="smooth")) == "smooth"
    other = load_chain(*published_urdf("panda")) if robots_data_root() else None
    if other is not None:
        assert reference_shape(other, TrackingConfig()) == "smooth"
        assert reference_shape(other, TrackingConfig(reference="lines")) == "lines"
    # the paper's reference is unchanged: straight lines between the samples
    s, q = wiggly(4)
    t = np.linspace(0.0, 2.0, 501)
    q_ref, _ = joint_reference(s, q, t, TrackingConfig())
    np.testing.assert_allclose(q_ref, np.stack([np.interp(t / 2.0, s, q[:, i])
                                                for i in range(4)], axis=1), atol=1e-12)


def needed(chain, s, q, tracking, motors, duration, drive) -> tuple[float, float]:
    """Independently: the largest speed / velocity limit and torque / effort limit of the
    reference of ``duration``, from its joint angles alone (finite differences at 20 us), RNEA
    and the motors' rotor inertia and friction at the joint."""
    dt = 2e-5
    t = np.arange(0.0, duration, dt)
    q_ref, _ = joint_reference(s, q, t, TrackingConfig(**{
        **tracking.__dict__, "duration_s": duration}), "smooth")
    qd = np.gradient(q_ref, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    model = RigidBodyModel(chain)
    m = drive.motors
    G = m["gear_ratio"]
    rows = range(0, len(t), 10)
    tau = np.array([model.inverse_dynamics(q_ref[k], qd[k], qdd[k]) for k in rows])
    tau += (G**2 * m["rotor_inertia"] * qdd[::10] + G**2 * m["viscous_friction"] * qd[::10]
            + G * m["coulomb_friction"] * np.tanh(G * qd[::10] / m["coulomb_velocity"]))
    speed = np.max(np.abs(qd).max(axis=0) / chain.velocity_limit)
    return float(speed), float(np.max(np.abs(tau).max(axis=0) / chain.effort_limit))


@robots
@pytest.mark.parametrize("profile", ["constant", "quintic"])
def test_the_shortest_duration_keeps_the_smooth_reference_within_velocity_and_effort(profile):
    """On panda: a move of up to 1 rad a joint from its home pose through 12 samples; the
    duration the CLI chooses (the larger of the velocity and effort ones) needs at most each
    limit, checked from the joint angles alone, and 5 % less time needs more than one."""
    chain = load_chain(*published_urdf("panda"))
    s, q = wiggly(chain.n_joints, seed=3)
    q = np.clip(home_pose(chain) + q, chain.lower, chain.upper)
    tracking, motors = TrackingConfig(profile=profile, reference="smooth"), MotorConfig()
    velocity = duration_within_limits(s, q, tracking, chain.velocity_limit, "smooth")
    terms = torque_terms(chain, s, q, tracking, motors)
    chosen = max(velocity, duration_within_effort(terms, velocity))
    speed, effort = needed(chain, s, q, tracking, motors, chosen, terms.drive)
    assert speed <= 1.0 + 1e-3 and effort <= 1.0 + 1e-3
    speed, effort = needed(chain, s, q, tracking, motors, 0.95 * chosen, terms.drive)
    assert max(speed, effort) > 1.0


def test_a_smooth_reference_beyond_the_effort_limit_warns_in_one_line(tmp_path, capsys):
    """The bundled arm's waist turned 2.9 rad in 0.1 s with the smooth reference: one warning
    line names the effort factor and the duration within both limits; --duration auto takes
    that duration and then warns of nothing."""
    chain = load_chain()
    lines = ["s," + ",".join(chain.joint_names), "0.0,0.0,0.2,0.5,0.3", "0.5,1.5,0.2,0.5,0.3",
             "1.0,2.9,0.2,0.5,0.3"]
    csv = tmp_path / "traj.csv"
    csv.write_text("\n".join(lines) + "\n")
    out = tmp_path / "t.csv"
    args = ["track", "--trajectory", str(csv), "--out", str(out), "--settle", "0.05",
            "--reference", "smooth"]
    assert run([*args, "--duration", "0.1"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "effort limit (12 N m) in 0.1 s; " in err and "(--duration auto)" in err
    within = float(err.split("; ")[-1].split(" s keeps")[0])
    assert run([*args, "--duration", "auto"]) == 0
    captured = capsys.readouterr()
    assert f"duration {within:g} s: the shortest in which no joint needs more than its " \
           "velocity or effort limit" in captured.out
    assert "warning" not in captured.err
