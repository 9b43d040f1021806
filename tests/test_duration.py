"""Paths within the arm's velocity limits: the factor a reference needs, the shortest duration
within the limits (``somik track --duration auto``, a foreign arm's default path), and the
one-line warning of a reference that needs more."""

from __future__ import annotations

import numpy as np
import pytest

from somik.cli import run
from somik.config import MotorConfig, TrackingConfig
from somik.robot import load_chain
from somik.tracking import (
    JointPath,
    duration_within_limits,
    joint_reference,
    simulate,
    speed_factor,
)


def test_the_speed_factor_is_the_fastest_joint_against_its_limit():
    qd = np.array([[0.0, 1.0, -3.0], [2.0, -0.5, 1.0]])
    assert speed_factor(qd, np.array([1.0, 2.0, 6.0])) == (2.0, 0)
    assert speed_factor(qd, np.array([4.0, 2.0, 1.0])) == (3.0, 2)
    assert speed_factor(np.zeros((3, 2)), np.ones(2)) == (0.0, -1)
    assert speed_factor(qd[:, :1], np.array([np.inf])) == (0.0, -1)  # no limit


@pytest.mark.parametrize(("profile", "peak"), [("constant", 1.0), ("trapezoidal", 4.0 / 3.0),
                                               ("quintic", 1.875)])
def test_the_shortest_duration_within_the_limits_by_hand(profile: str, peak: float):
    """One joint turning 1 rad at a uniform rate along the path, limit 0.5 rad/s: the constant
    profile needs 2 s, the trapezoidal (ramps of a quarter) 2 x 4/3, the quintic 2 x 15/8 (its
    peak rate), each rounded up to 10 ms; at that duration the reference is within the limit
    and 1 % faster it is not."""
    s = np.linspace(0.0, 1.0, 11)
    q = s[:, None] * np.array([1.0, 0.2])
    tracking = TrackingConfig(profile=profile)
    shortest = duration_within_limits(s, q, tracking, np.array([0.5, 10.0]))
    assert shortest == pytest.approx(np.ceil(200.0 * peak) / 100.0, abs=1e-12)
    t = np.linspace(0.0, shortest, 20001)
    for duration, inside in ((shortest, True), (0.99 * shortest, False)):
        _, qd = joint_reference(s, q, t * duration / shortest,
                                TrackingConfig(profile=profile, duration_s=duration))
        assert (speed_factor(qd, np.array([0.5, 10.0]))[0] <= 1.0 + 1e-9) is inside


def test_the_reference_of_a_run_gives_the_factor_and_the_duration_within():
    """The bundled arm's joints (9.266 rad/s) asked to turn 3 rad in 0.1 s: its reference needs
    3.24 times the limit, and 0.33 s keeps within it (the factor at that duration is below 1)."""
    chain = load_chain()
    traj = JointPath(s=np.array([0.0, 1.0]),
                     q=np.array([[0.0, 0.2, 0.5, 0.3], [3.0, 0.2, 0.5, 0.3]]))
    fast = simulate(chain, traj, TrackingConfig(duration_s=0.1, settle_s=0.05), MotorConfig())
    factor, j = speed_factor(fast.qd_ref, chain.velocity_limit)
    assert factor == pytest.approx(30.0 / 9.266, rel=1e-9) and j == 0
    within = duration_within_limits(traj.s, traj.q, TrackingConfig(), chain.velocity_limit)
    assert within == pytest.approx(0.33)
    slow = simulate(chain, traj, TrackingConfig(duration_s=within, settle_s=0.05),
                    MotorConfig())
    assert speed_factor(slow.qd_ref, chain.velocity_limit)[0] <= 1.0


def test_track_duration_auto_takes_the_shortest_within_the_limits(tmp_path, capsys):
    chain = load_chain()
    lines = ["s," + ",".join(chain.joint_names), "0.0,0.0,0.2,0.5,0.3", "1.0,2.9,0.2,0.5,0.3"]
    csv = tmp_path / "traj.csv"
    csv.write_text("\n".join(lines) + "\n")
    out = tmp_path / "t.csv"
    assert run(["track", "--trajectory", str(csv), "--out", str(out), "--duration", "0.1",
                "--settle", "0.05"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1  # one line
    assert err.startswith("somik: warning: the reference needs up to 3.13 times joint waist's "
                          "velocity limit (9.27 rad/s) in 0.1 s; 0.32 s keeps every joint "
                          "within its limit (--duration auto)")
    assert run(["track", "--trajectory", str(csv), "--out", str(out), "--duration", "auto",
                "--settle", "0.05"]) == 0
    captured = capsys.readouterr()
    assert "duration 0.32 s: the shortest in which no joint needs more" in captured.out
    assert "warning" not in captured.err
    assert "for 0.37 s" in captured.out  # 0.32 s of motion and 0.05 s of settling
