"""PD tracking on DC motors: the one-joint closed loop against its analytic second-order step
response, the reference's timing and interpolation, gains, options, saturation, determinism,
the integrator's convergence, the CSV formats."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from somik.config import MotorConfig, PathConfig, TrackingConfig
from somik.errors import SomikError, Stopped
from somik.metrics import METRICS, metric
from somik.path import PtpPath
from somik.robot import load_chain, planar_view
from somik.tracking import (
    JointPath,
    TrackingResult,
    joint_reference,
    path_timing,
    read_trajectory_csv,
    reference_s,
    simulate,
    simulate_reference,
    tracking_metrics,
)

# one link turning about the vertical (no gravity torque): I_zz 0.2 about its com 0.1 m out
TURNTABLE = (
    '<robot name="turntable"><link name="base"/><link name="arm"><inertial>'
    '<origin xyz="0.1 0 0"/><mass value="1.0"/>'
    '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/></inertial></link>'
    '<link name="tip"/>'
    '<joint name="spin" type="revolute"><parent link="base"/><child link="arm"/>'
    '<axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="10" effort="50"/></joint>'
    '<joint name="tip_joint" type="fixed"><parent link="arm"/><child link="tip"/>'
    '<origin xyz="0.5 0 0"/></joint></robot>'
)


@pytest.fixture(scope="module")
def turntable(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "turntable.urdf"
    path.write_text(TURNTABLE)
    return load_chain(path, "tip")


@pytest.fixture(scope="module")
def arm():
    return load_chain()


@pytest.fixture(scope="module")
def ptp_trajectory(arm):
    """The paper's PTP line solved in closed form on the elbow-down branch, 100 samples (the
    start point, out of reach, gives the stretched arm)."""
    planar = planar_view(arm)
    path = PtpPath.from_config(PathConfig())
    s = np.linspace(0.0, 1.0, 100)
    _, r, z = planar.to_plane(path.point(s))
    theta, _ = planar.ik(r, z, path.phi(s), elbow=-1)
    return JointPath(s=s, q=planar.to_q(np.zeros(len(s)), theta))


def test_one_joint_step_response_is_the_analytic_second_order_system(turntable):
    """J qdd + (Kd + G^2 (b_m + k_t k_e / R)) qd + Kp q = Kp q_ref, J = I_zz + m c^2 + G^2 J_m.
    At 20 kHz (zero-order-hold delay 25 us) the simulated step follows the closed form within
    0.3 % of the step; overshoot and settling time agree with the same formula."""
    motors = MotorConfig(gear_ratio=(100.0,))
    G, kt, ke, R = 100.0, 0.0259, 0.0259, 0.611
    J = 0.2 + 1.0 * 0.1**2 + G**2 * 3.33e-6
    kp, kd = 400.0, 2.0
    D = kd + G**2 * (2.5e-6 + kt * ke / R)
    wn = math.sqrt(kp / J)
    zeta = D / (2 * math.sqrt(kp * J))
    assert 0.3 < zeta < 0.7  # an underdamped test case: frequency and damping both show
    tracking = TrackingConfig(kp=(kp,), kd=(kd,), rate_hz=20_000.0, settle_tolerance_m=1e-3)
    step = 0.05  # rad: V = R Kp step / (G k_t) = 4.7 V, far from the 24 V supply
    T = 20_001  # 1 s
    result = simulate_reference(
        turntable, np.full((T, 1), step), np.zeros((T, 1)), tracking, motors, q0=np.zeros(1)
    )
    t = result.t
    wd = wn * math.sqrt(1 - zeta**2)
    analytic = step * (1 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)
    ))
    assert np.abs(result.q[:, 0] - analytic).max() < 3e-3 * step
    assert not result.saturated.any()
    overshoot = math.degrees(step * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)))
    assert result.metrics["overshoot_deg"] == pytest.approx(overshoot, rel=0.01)
    # settling: the tip (0.5 m from the axis) stays within 1 mm, i.e. within 2 asin(1 / 1000)
    band = 2 * math.asin(1e-3 / (2 * 0.5))
    outside = np.flatnonzero(np.abs(analytic - step) > band)
    assert result.metrics["settling_time_s"] == pytest.approx(t[outside[-1] + 1], abs=2e-3)
    assert result.metrics["settled"] == 1.0


def test_timing_profiles_start_and_end_on_the_path():
    t = np.linspace(-0.5, 3.0, 3501)
    for profile in ("constant", "trapezoidal", "quintic"):
        tracking = TrackingConfig(duration_s=2.0, profile=profile, ramp_fraction=0.2)
        s, rate = path_timing(t, tracking)
        assert s[0] == 0.0 and s[-1] == 1.0
        assert np.all(np.diff(s) >= 0)
        # the rate is the derivative of s: integrate it back (midpoint rule)
        _, rate_mid = path_timing(0.5 * (t[1:] + t[:-1]), tracking)
        integral = np.concatenate([[0.0], np.cumsum(rate_mid * np.diff(t))])
        np.testing.assert_allclose(integral, s, atol=1e-6)
    s, rate = path_timing(np.array([0.0, 1.0, 2.0]), TrackingConfig(profile="quintic"))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(rate, [0.0, 30 / 16 / 2, 0.0])


def test_reference_interpolates_on_non_uniform_s():
    """Hand-set samples: s = 0.2, 0.3, 0.3, 0.8 (a repeated s is a step), T = 1 s, constant."""
    s = np.array([0.2, 0.3, 0.3, 0.8])
    q = np.array([[0.0], [1.0], [2.0], [0.0]])
    t = np.array([0.0, 0.1, 0.25, 0.3, 0.55, 0.9, 1.2])
    q_ref, qd_ref = joint_reference(s, q, t, TrackingConfig(duration_s=1.0, waypoint_timing="s"))
    np.testing.assert_allclose(q_ref[:, 0], [0.0, 0.0, 0.5, 2.0, 1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(qd_ref[:, 0], [0.0, 0.0, 10.0, -4.0, -4.0, 0.0, 0.0], atol=1e-12)


def test_sequence_timing_gives_every_waypoint_an_equal_time_step():
    """The same samples played as the paper's sequence (the default): sample k at t = k / 3 s
    whatever its s, so the repeated s is no longer a step and the wide gap no longer a ramp."""
    s = np.array([0.2, 0.3, 0.3, 0.8])
    q = np.array([[0.0], [1.0], [2.0], [0.0]])
    tracking = TrackingConfig(duration_s=1.0)
    assert tracking.waypoint_timing == "sequence"
    np.testing.assert_allclose(reference_s(s, tracking), [0.0, 1 / 3, 2 / 3, 1.0])
    t = np.array([0.0, 0.1, 0.25, 0.3, 0.55, 0.9, 1.2])
    q_ref, qd_ref = joint_reference(s, q, t, tracking)
    np.testing.assert_allclose(q_ref[:, 0], [0.0, 0.3, 0.75, 0.9, 1.65, 0.6, 0.0], atol=1e-12)
    np.testing.assert_allclose(qd_ref[:, 0], [3.0, 3.0, 3.0, 3.0, 3.0, -6.0, 0.0], atol=1e-12)
    q_at, _ = joint_reference(s, q, np.array([0.0, 1 / 3, 2 / 3, 1.0]) * 2.0,
                              TrackingConfig(duration_s=2.0))  # fmt: skip
    np.testing.assert_allclose(q_at[:3, 0], q[:3, 0], atol=1e-12)  # the hold after: q_K-1
    # evenly spaced samples (lookup, refined): both timings are the same
    even = np.linspace(0.0, 1.0, 4)
    for timing in ("sequence", "s"):
        np.testing.assert_array_equal(
            reference_s(even, TrackingConfig(waypoint_timing=timing)), even
        )


def test_higher_kp_lowers_the_tracking_error(arm, ptp_trajectory):
    motors = MotorConfig()
    errors = [
        simulate(arm, ptp_trajectory, TrackingConfig(kp=(kp,)), motors).metrics["rms_error_rad"]
        for kp in (300.0, 1000.0, 3000.0)
    ]
    assert errors[0] > errors[1] > errors[2] > 0


def test_velocity_feedforward_and_gravity_compensation_do_their_jobs(arm, ptp_trajectory):
    motors = MotorConfig()
    base = simulate(arm, ptp_trajectory, TrackingConfig(), motors).metrics
    ff = simulate(arm, ptp_trajectory, TrackingConfig(velocity_feedforward=True), motors).metrics
    grav = simulate(arm, ptp_trajectory, TrackingConfig(gravity_compensation=True), motors)
    assert ff["rms_error_rad"] < 0.7 * base["rms_error_rad"]
    # without compensation the arm droops by g / Kp at rest; with it the droop is gone
    assert base["final_tip_error_m"] > 1e-3
    assert grav.metrics["final_tip_error_m"] < 1e-5


def test_saturation_never_produces_nan(arm):
    """Random jumps across the joint ranges, large gains (the largest kp the 1 kHz loop keeps
    stable), a 6 V supply."""
    rng = np.random.default_rng(3)
    q = rng.uniform(arm.lower, arm.upper, (20, 4))
    traj = JointPath(s=np.sort(rng.uniform(0, 1, 20)), q=q)
    tracking = TrackingConfig(kp=(2e4,), kd=(20.0,), duration_s=1.0, settle_s=0.2)
    result = simulate(arm, traj, tracking, MotorConfig(supply_voltage=(6.0,)))
    for name in ("q", "qd", "voltage", "torque", "p_tip"):
        assert np.all(np.isfinite(getattr(result, name)))
    assert np.abs(result.voltage).max() <= 6.0
    assert result.metrics["saturation_fraction"] > 0.5
    assert all(math.isfinite(v) or v == math.inf for v in result.metrics.values())


def test_same_inputs_give_the_same_output_bit_for_bit(arm, ptp_trajectory):
    tracking = TrackingConfig(gravity_compensation=True, velocity_feedforward=True)
    motors = MotorConfig(coulomb_friction=(2e-3,))
    a = simulate(arm, ptp_trajectory, tracking, motors)
    b = simulate(arm, ptp_trajectory, tracking, motors)
    for name in ("t", "q_ref", "qd_ref", "q", "qd", "voltage", "torque", "p_tip"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert a.metrics == b.metrics
    assert a.csv_text() == b.csv_text()


def test_one_substep_is_converged(arm, ptp_trajectory):
    """The default single RK4 step per 1 ms period against 16 substeps (the current limit,
    reached on this path, is a kink in the dynamics that RK4 steps over at first order)."""
    motors = MotorConfig()
    one = simulate(arm, ptp_trajectory, TrackingConfig(substeps=1), motors)
    many = simulate(arm, ptp_trajectory, TrackingConfig(substeps=16), motors)
    assert one.torque_limited.any()
    assert np.abs(one.q - many.q).max() < 2e-5
    assert not np.array_equal(one.q, many.q)


def test_coulomb_friction_is_smoothed_viscous_friction_at_low_speed(turntable):
    """Below the smoothing speed tau_c tanh(G qd / omega_c) ~ tau_c G qd / omega_c: a step with
    Coulomb friction equals one with that much more viscous friction (the gear reflected the
    same way), and it is slower than without."""
    T = 2001
    tracking = TrackingConfig(kp=(100.0,), kd=(0.0,))
    step = np.full((T, 1), 0.01)  # joint speed below 0.05 rad/s: G qd / omega_c < 0.05

    def run(motors: MotorConfig) -> np.ndarray:
        return simulate_reference(turntable, step, np.zeros((T, 1)), tracking, motors,
                                  q0=np.zeros(1)).q[:, 0]

    base = run(MotorConfig())
    coulomb = run(MotorConfig(coulomb_friction=(0.02,), coulomb_velocity=(100.0,)))
    viscous = run(MotorConfig(viscous_friction=(2.5e-6 + 0.02 / 100.0,)))
    assert np.abs(coulomb - viscous).max() < 1e-3 * 0.01
    assert np.abs(coulomb - base).max() > 0.02 * 0.01


def test_at_rest_the_motors_hold_the_arm_against_gravity(arm, ptp_trajectory):
    """After the hold the arm is still: the motor torque at each joint (G k_t i) is the gravity
    torque g(q), and the voltage is R g(q) / (G k_t) (no back-EMF at rest)."""
    from somik.dynamics import RigidBodyModel

    result = simulate(arm, ptp_trajectory, TrackingConfig(settle_s=1.0), MotorConfig())
    assert np.abs(result.qd[-1]).max() < 1e-4
    g = RigidBodyModel(arm).gravity(result.q[-1])
    assert np.abs(g).max() > 1.0
    np.testing.assert_allclose(result.torque[-1], g, atol=2e-3)
    np.testing.assert_allclose(result.voltage[-1], 0.611 * g / (100 * 0.0259), atol=1e-3)


def test_too_coarse_a_step_is_refused(arm, ptp_trajectory):
    with pytest.raises(SomikError, match=r"use tracking\.substeps >= \d+") as err:
        simulate(arm, ptp_trajectory, TrackingConfig(rate_hz=50.0),
                 MotorConfig(rotor_inertia=(1e-7,)))
    assert "\n" not in str(err.value)


def test_too_long_a_run_is_refused(arm, ptp_trajectory):
    with pytest.raises(SomikError, match="at most 1000000 are simulated"):
        simulate(arm, ptp_trajectory, TrackingConfig(duration_s=600.0, rate_hz=10_000.0),
                 MotorConfig())


def test_gains_per_joint_must_match_the_chain(arm, ptp_trajectory):
    with pytest.raises(SomikError, match=r"tracking\.kp needs 1 value or 4"):
        simulate(arm, ptp_trajectory, TrackingConfig(kp=(1.0, 2.0)), MotorConfig())


def test_metrics_on_a_hand_set_result(arm, ptp_trajectory):
    result = simulate(arm, ptp_trajectory, TrackingConfig(), MotorConfig(),
                      p_world_line=np.array([PathConfig().start, PathConfig().end]))
    m = result.metrics
    err = result.q_ref - result.q
    assert m["rms_error_rad"] == pytest.approx(np.sqrt(np.mean(err**2)))
    assert m["max_error_deg_shoulder"] == pytest.approx(np.degrees(np.abs(err[:, 1]).max()))
    # the reference starts 3 cm short of the out-of-reach start point, off the line
    assert 0.01 < m["ref_line_deviation_max_m"] < 0.03
    assert m["tip_line_deviation_max_m"] >= m["ref_line_deviation_max_m"] - 1e-3
    np.testing.assert_allclose(result.p_tip, arm.tool_position(result.q))
    assert len(result.t) == 2501 and result.t[-1] == pytest.approx(2.5)
    np.testing.assert_array_equal(result.q[0], result.q_ref[0])
    np.testing.assert_array_equal(result.qd[0], 0.0)


def _hand_set_result(p_tip, p_tip_ref, t):
    """A one-joint TrackingResult with the given tool tips (T, 3) at times t (T,)."""
    zeros = np.zeros((len(t), 1))
    return TrackingResult(
        joint_names=("j",), t=np.asarray(t, dtype=float), q_ref=zeros.copy(),
        qd_ref=zeros.copy(), q=zeros.copy(), qd=zeros.copy(), voltage=zeros.copy(),
        torque=zeros.copy(), saturated=np.zeros((len(t), 1), dtype=bool),
        torque_limited=np.zeros((len(t), 1), dtype=bool),
        p_tip=np.asarray(p_tip, dtype=float), p_tip_ref=np.asarray(p_tip_ref, dtype=float),
        drive=None,
    )


def test_tracked_and_reference_line_deviations_are_separate():
    """Hand-made tips, the line from (0, 0, 0) to (1, 0, 0), the reference moving until 1 s."""
    t = [0.0, 0.5, 1.0, 1.5]
    ref = [[0.0, 0, 0.0], [0.5, 0, 0.03], [1.0, 0, 0.0], [1.0, 0, 0.0]]
    tip = [[0.0, 0, 0.0], [0.4, 0, 0.01], [0.9, 0, -0.02], [1.03, 0, 0.04]]  # past the end
    m = tracking_metrics(_hand_set_result(tip, ref, t), 1.0, 1e-3,
                         np.array([[0.0, 0, 0], [1.0, 0, 0]]))  # fmt: skip
    assert m["ref_line_deviation_max_m"] == pytest.approx(0.03)
    assert m["ref_line_deviation_rms_m"] == pytest.approx(math.sqrt(0.03**2 / 3))
    assert m["tip_line_deviation_max_m"] == pytest.approx(0.05)  # 3 cm past the end, 4 up
    assert m["tip_line_deviation_rms_m"] == pytest.approx(math.sqrt((0.01**2 + 0.02**2) / 3))


def test_the_tracked_arms_line_deviation_changes_with_the_gains(arm, ptp_trajectory):
    line = np.array([PathConfig().start, PathConfig().end])
    runs = [simulate(arm, ptp_trajectory, TrackingConfig(kp=(kp,), kd=(kd,)), MotorConfig(),
                     p_world_line=line).metrics for kp, kd in ((300.0, 5.0), (1000.0, 10.0))]
    # (stiffer gains than these run into the 12 N m effort limit where the path leaves its
    # out-of-reach start, and the tip leaves the line further: 5.8 mm RMS at Kp 8000)
    soft, stiff = runs
    assert soft["ref_line_deviation_rms_m"] == stiff["ref_line_deviation_rms_m"]
    assert soft["ref_line_deviation_max_m"] == stiff["ref_line_deviation_max_m"]
    assert soft["tip_line_deviation_rms_m"] > 1.1 * stiff["tip_line_deviation_rms_m"]
    assert stiff["tip_line_deviation_rms_m"] > stiff["ref_line_deviation_rms_m"]


def test_every_tracking_metric_has_a_human_label(arm, ptp_trajectory):
    m = simulate(arm, ptp_trajectory, TrackingConfig(duration_s=0.1, settle_s=0.0),
                 MotorConfig()).metrics
    for key in m:
        label = metric(key)
        assert label.label != key and "_" not in label.label, key
    assert metric("rms_error_deg_elbow").text == "RMS joint error, elbow (deg)"
    assert metric("tip_line_deviation_max_m").format(0.0123) == "12.3 mm"
    assert metric("max_error_rad").format(math.pi / 2) == "90 deg"
    assert metric("settled").text == METRICS["settled"].label
    assert metric("no_such_key").text == "no_such_key"


def test_csv_columns_and_values_round_trip(arm, ptp_trajectory, tmp_path):
    result = simulate(arm, ptp_trajectory, TrackingConfig(duration_s=0.1, settle_s=0.0),
                      MotorConfig())
    path = result.to_csv(tmp_path / "track.csv")
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    assert header[:6] == ["t", "waist_ref", "waist", "waist_qd", "waist_voltage", "waist_torque"]
    assert header[-3:] == ["x", "y", "z"] and len(header) == 1 + 5 * 4 + 3
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    assert table.shape == (101, 24)
    np.testing.assert_array_equal(table[:, 0], result.t)
    np.testing.assert_array_equal(table[:, 7], result.q[:, 1])  # shoulder
    np.testing.assert_array_equal(table[:, 14], result.voltage[:, 2])  # elbow_voltage
    np.testing.assert_array_equal(table[:, -3:], result.p_tip)


def _write_traj(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    return path


def test_read_trajectory_csv(arm, tmp_path):
    header = ["s", "waist", "shoulder", "elbow", "wrist", "x", "y", "z", "phi", "reachable",
              "residual_m"]
    rows = [["0.0", "0", "0.1", "0.2", "0.3", "0", "0", "0", "0", "1", "0"],
            ["1.0", "0", "-0.1", "0.5", "0.3", "0", "0", "0", "0", "0", "0.01"]]
    traj = read_trajectory_csv(_write_traj(tmp_path / "t.csv", header, rows), arm)
    np.testing.assert_array_equal(traj.s, [0.0, 1.0])
    np.testing.assert_array_equal(traj.q, [[0, 0.1, 0.2, 0.3], [0, -0.1, 0.5, 0.3]])


@pytest.mark.parametrize(
    ("header", "rows", "message"),
    [
        (["s", "a", "b"], [["0", "1", "2"]], "header must start with s,waist,shoulder,elbow"),
        (["s", "waist", "shoulder", "elbow", "wrist"], [], "no samples after the header"),
        (["s", "waist", "shoulder", "elbow", "wrist"], [["0", "0", "x", "0", "0"]],
         "row 2, column shoulder: 'x' is not a number"),
        (["s", "waist", "shoulder", "elbow", "wrist"], [["0", "0", "nan", "0", "0"]],
         "column shoulder: 'nan' is not finite"),
        (["s", "waist", "shoulder", "elbow", "wrist"], [["0", "0", "0"]],
         "row 2: 3 values, the header has 5"),
        (["s", "waist", "shoulder", "elbow", "wrist"],
         [["0.5", "0", "0", "0", "0"], ["0.2", "0", "0", "0", "0"]], "s must be non-decreasing"),
        (["s", "waist", "shoulder", "elbow", "wrist"], [["0", "0", "0", "9", "0"]],
         "elbow = 9 rad is outside its limits"),
    ],
)
def test_bad_trajectory_csv_is_one_line_error(arm, tmp_path, header, rows, message):
    path = _write_traj(tmp_path / "bad.csv", header, rows)
    with pytest.raises(SomikError, match=message) as err:
        read_trajectory_csv(path, arm)
    assert "\n" not in str(err.value)


def test_missing_and_binary_trajectory_files(arm, tmp_path):
    with pytest.raises(SomikError, match="does not exist"):
        read_trajectory_csv(tmp_path / "none.csv", arm)
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(SomikError, match="not UTF-8"):
        read_trajectory_csv(tmp_path / "bin.csv", arm)


def test_bad_trajectory_object_is_refused(arm):
    with pytest.raises(SomikError, match="non-decreasing"):
        simulate(arm, JointPath(s=np.array([0.5, 0.1]), q=np.zeros((2, 4))), TrackingConfig(),
                 MotorConfig())
    with pytest.raises(SomikError, match=r"q \(K, 4\)"):
        simulate(arm, JointPath(s=np.array([0.0]), q=np.zeros((1, 3))), TrackingConfig(),
                 MotorConfig())


def test_metrics_json_has_no_nan_or_inf(arm, ptp_trajectory):
    result = simulate(arm, ptp_trajectory, dataclasses.replace(TrackingConfig(), settle_s=0.0),
                      MotorConfig())
    text = result.metrics_json()
    assert "NaN" not in text and "Infinity" not in text


def _passive_fall(arm, slice_ticks, monkeypatch, should_stop=None):
    """The paper's arm with no gains, let go leaning out: it falls onto its joint stops."""
    import somik.tracking.simulation as tracking_module

    monkeypatch.setattr(tracking_module, "TICKS_PER_SLICE", slice_ticks)
    q_lean = np.array([0.0, 2.0, 0.0, 0.0])  # the shoulder 0.1 rad from its stop
    q_ref = np.tile(q_lean, (1500, 1))
    return simulate_reference(
        arm, q_ref, np.zeros_like(q_ref), TrackingConfig(kp=(0.0,), kd=(0.0,)), MotorConfig(),
        should_stop=should_stop,
    )


def test_a_run_in_slices_is_bit_equal_to_one_call_stops_included(arm, monkeypatch):
    whole = _passive_fall(arm, 1_000_000, monkeypatch)
    lower, upper = np.asarray(arm.lower), np.asarray(arm.upper)
    on_stop = (whole.q <= lower) | (whole.q >= upper)
    assert on_stop[-1].any()  # the fall ends on a stop: the held state crosses slices
    sliced = _passive_fall(arm, 37, monkeypatch)
    for name in ("q", "qd", "voltage", "torque", "saturated", "torque_limited"):
        np.testing.assert_array_equal(getattr(sliced, name), getattr(whole, name), err_msg=name)


def test_should_stop_ends_a_run_between_slices(arm, monkeypatch):
    asked = []

    def stop_on_third() -> bool:
        asked.append(True)
        return len(asked) >= 3

    with pytest.raises(Stopped, match="tracking stopped"):
        _passive_fall(arm, 100, monkeypatch, should_stop=stop_on_third)
    assert len(asked) == 3  # asked once per slice, and the run ended at the first True
