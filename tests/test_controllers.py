"""The tracking controllers: PD is the documented law, computed torque tracks a reachable
trajectory far better at the same gains and holds the arm against gravity with no gains, both
share the motors' current limit and the joint stops, and a bad name is one clear error."""

from __future__ import annotations

import dataclasses
import typing
from types import SimpleNamespace

import numpy as np
import pytest

from somik.cli import run
from somik.config import ControllerName, MotorConfig, TrackingConfig, loads_config
from somik.dynamics import RigidBodyModel
from somik.errors import ConfigError
from somik.robot import load_chain
from somik.tracking import (
    CONTROLLERS,
    PD,
    ComputedTorque,
    Controller,
    JointPath,
    controller_for,
    simulate,
    simulate_reference,
)

TOLERANCE = 1e-12
"""Runs of the same configuration in one process agree to this (rad, rad/s, V, N m): the same
code on the same numbers."""


@pytest.fixture(scope="module")
def arm():
    return load_chain()


@pytest.fixture(scope="module")
def reachable():
    """A reachable joint-space move of the bundled arm, well inside its limits."""
    return JointPath(s=np.array([0.0, 1.0]),
                     q=np.array([[0.0, 1.0, -0.5, 0.2], [0.6, 1.5, -1.2, 0.5]]))


@pytest.fixture(scope="module")
def jerky():
    """A waypoint trajectory with corners: 30 samples of a random walk in joint space."""
    rng = np.random.default_rng(3)
    q = np.array([0.1, 1.2, -0.8, 0.3]) + np.cumsum(rng.normal(scale=0.03, size=(30, 4)), axis=0)
    return JointPath(s=np.linspace(0.0, 1.0, 30), q=q)


def test_the_registry_is_the_configurations_list_of_controllers():
    assert tuple(CONTROLLERS) == typing.get_args(ControllerName) == ("pd", "computed-torque")
    assert CONTROLLERS["pd"] is PD and CONTROLLERS["computed-torque"] is ComputedTorque
    assert all(issubclass(c, Controller) and c.__doc__ for c in CONTROLLERS.values())
    assert TrackingConfig().controller == "pd"


@pytest.mark.parametrize("options", [{}, {"gravity_compensation": True},
                                     {"velocity_feedforward": True, "profile": "quintic"}])
def test_pd_is_the_documented_law_and_the_default(arm, jerky, options):
    """Every tick's voltage is the PD law's, ``V = R tau_d / (G k_t)`` clipped to the supply,
    ``tau_d = Kp (q_ref - q) - Kd qd [+ g(q)] [+ (Kd + D_m) qd_ref]``, worked out again here
    from the recorded state; the default and an explicit pd give the same run."""
    tracking = TrackingConfig(**options)
    result = simulate(arm, jerky, tracking, MotorConfig())
    explicit = simulate(arm, jerky, dataclasses.replace(tracking, controller="pd"), MotorConfig())
    for name in ("q", "qd", "voltage", "torque"):
        np.testing.assert_allclose(getattr(explicit, name), getattr(result, name), rtol=0,
                                   atol=TOLERANCE)
    drive, model = result.drive, RigidBodyModel(arm)
    m = drive.motors
    demand = drive.kp * (result.q_ref - result.q) - drive.kd * result.qd
    if tracking.gravity_compensation:
        demand += np.array([model.gravity(q) for q in result.q])
    if tracking.velocity_feedforward:
        demand += (drive.kd + drive.motor_damping) * result.qd_ref
    v = np.clip(m["resistance"] * demand / (m["gear_ratio"] * m["torque_constant"]),
                -m["supply_voltage"], m["supply_voltage"])
    np.testing.assert_allclose(result.voltage, v, rtol=1e-12, atol=1e-9)
    assert np.any(result.saturated) or np.all(np.abs(v) < m["supply_voltage"])


def test_computed_torque_tracks_a_reachable_move_far_better_at_the_same_gains(arm, reachable):
    """The paper's gains on a smooth (quintic) move within the motors' limits: the model's
    torque leaves computed torque only the zero-order hold's error (measured: about 3000 times
    less RMS joint error than PD; asserted 100)."""
    tracking = TrackingConfig(profile="quintic")
    pd = simulate(arm, reachable, tracking, MotorConfig())
    ct = simulate(arm, reachable, dataclasses.replace(tracking, controller="computed-torque"),
                  MotorConfig())
    np.testing.assert_array_equal(ct.drive.kp, pd.drive.kp)
    np.testing.assert_array_equal(ct.drive.kd, pd.drive.kd)
    assert pd.metrics["torque_limited_fraction"] == ct.metrics["torque_limited_fraction"] == 0
    assert pd.metrics["rms_error_deg"] > 100 * ct.metrics["rms_error_deg"]
    assert ct.metrics["rms_error_deg"] < 1e-3 < 0.1 < pd.metrics["rms_error_deg"]
    assert ct.metrics["final_tip_error_m"] < 1e-6 < pd.metrics["final_tip_error_m"]


def test_computed_torque_with_no_gains_holds_the_arm_against_gravity(arm):
    """Kp = Kd = 0 and a still reference: computed torque is the model's gravity torque at the
    reference, which holds the arm where it starts; PD with no gains lets it fall."""
    q0 = np.array([0.0, 1.2, -0.6, 0.3])
    q_ref = np.tile(q0, (2501, 1))
    still = TrackingConfig(kp=(0.0,), kd=(0.0,))
    held = simulate_reference(arm, q_ref, np.zeros_like(q_ref),
                              dataclasses.replace(still, controller="computed-torque"),
                              MotorConfig())
    fallen = simulate_reference(arm, q_ref, np.zeros_like(q_ref), still, MotorConfig())
    gravity = RigidBodyModel(arm).gravity(q0)
    assert np.max(np.abs(gravity)) > 1.0  # a real load, within the 12 N m effort limit
    np.testing.assert_allclose(held.torque, np.tile(gravity, (len(q_ref), 1)), atol=1e-9)
    assert np.max(np.abs(held.q - q0)) < 1e-9
    assert np.max(np.abs(fallen.q - q0)) > 0.1


@pytest.mark.parametrize("name", typing.get_args(ControllerName))
def test_both_controllers_meet_the_current_limit_and_the_stops(arm, name):
    """A reference that swings the shoulder past its upper stop, fast, with high gains: the
    current is at the amplifier's limit some of the time, the torque never beyond the effort
    limit, the shoulder rests on its stop and never beyond it."""
    model_upper = np.asarray(arm.upper)
    t = np.arange(1501) / 1000.0
    q_ref = np.tile([0.0, 1.0, -0.5, 0.2], (len(t), 1))
    q_ref[:, 1] = 1.0 + 1.6 * np.minimum(t / 0.5, 1.0)  # 2.6 rad, past the 2.09 rad stop
    qd_ref = np.zeros_like(q_ref)
    qd_ref[t < 0.5, 1] = 1.6 / 0.5
    tracking = TrackingConfig(controller=name, kp=(4000.0,), kd=(40.0,), rate_hz=1000.0)
    result = simulate_reference(arm, q_ref, qd_ref, tracking, MotorConfig())
    effort = np.asarray(arm.effort_limit)
    assert np.all(np.abs(result.torque) <= effort * (1 + 1e-12))
    assert result.metrics["torque_limited_fraction"] > 0.1
    assert result.metrics["peak_torque_ratio"] == pytest.approx(1.0)
    assert np.all(result.q <= model_upper) and np.all(result.q >= np.asarray(arm.lower))
    assert result.q[-1, 1] == model_upper[1]
    assert result.metrics["position_limit_fraction"] > 0.3


def test_an_unknown_controller_is_one_error_listing_the_valid_ones(tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"tracking.controller must be one of pd, "
                                          r"computed-torque; got 'mpc'"):
        TrackingConfig(controller="mpc")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"tracking.controller must be 'pd' or "
                                          r"'computed-torque', got 'mpc'"):
        loads_config('[tracking]\ncontroller = "mpc"\n')
    with pytest.raises(ConfigError, match="must be one of pd, computed-torque; got 'mpc'"):
        controller_for(SimpleNamespace(controller="mpc"))  # type: ignore[arg-type]
    config = tmp_path / "c.toml"
    config.write_text('[tracking]\ncontroller = "mpc"\n')
    for argv in (["track", "--controller", "mpc"], ["track", "--config", str(config)]):
        assert run([*argv, "--out", str(tmp_path / "x.csv")]) == 2
        captured = capsys.readouterr()
        lines = captured.err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("somik: error: "), captured.err
        assert "Traceback" not in captured.err + captured.out
        assert "pd" in lines[0] and "computed-torque" in lines[0] and "mpc" in lines[0]
    assert not (tmp_path / "x.csv").exists()


def test_a_third_controller_is_one_class(arm, monkeypatch):
    """The extension point: a Controller that feeds the model's gravity at the reference
    forward (here in place of pd) runs on the shared loop and holds a still arm with no
    gains, as computed torque does."""

    class GravityFeedforward(Controller):
        def feedforward(self, model, q_ref, qd_ref, dt, drive, should_stop=None):
            return np.array([model.gravity(q) for q in q_ref])

    monkeypatch.setitem(CONTROLLERS, "pd", GravityFeedforward)
    q0 = np.array([0.0, 1.2, -0.6, 0.3])
    q_ref = np.tile(q0, (500, 1))
    result = simulate_reference(arm, q_ref, np.zeros_like(q_ref),
                                TrackingConfig(kp=(0.0,), kd=(0.0,)), MotorConfig())
    assert np.max(np.abs(result.q - q0)) < 1e-9
