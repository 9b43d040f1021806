"""Numbers at the edge of what is valid: targets out of reach are accepted and flagged with the
nearest realisable solution; a control rate too low for the motors is refused, and the rule that
refuses it agrees with what the simulated arm does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from somik.config import (
    LearningConfig,
    MotorConfig,
    PathConfig,
    ReadoutConfig,
    TrackingConfig,
)
from somik.errors import SomikError
from somik.path import PtpPath
from somik.readout import read_out
from somik.schedule import PRESETS
from somik.som import learn
from somik.tracking import JointPath, sampled_loop_radius, simulate, simulation

REACH_M = 0.97
"""L0 + L1 + L2 + L3 of the bundled arm: the farthest its tip gets from the base, m."""


def learned(chain, path_cfg: PathConfig):
    path = PtpPath.from_config(path_cfg)
    fast = PRESETS["fast"].phases
    snap = learn(chain, path, LearningConfig(rows=6, cols=6, iterations=fast[-1].until,
                                             schedule=fast))
    return path, read_out(snap, chain, path, ReadoutConfig(samples=40))


def test_the_papers_start_is_out_of_reach_accepted_and_flagged(chain) -> None:
    path, traj = learned(chain, PathConfig())  # (0, 0, 1.0): 0.03 m beyond the stretched arm
    assert not traj.reachable[0] and traj.reachable[-1]
    assert traj.residual_m[0] == pytest.approx(1.0 - REACH_M, abs=2e-3)
    p0 = chain.tool_position(traj.q[0])
    assert np.linalg.norm(p0 - path.point(np.array([0.0]))[0]) == pytest.approx(
        traj.residual_m[0], abs=1e-9)
    assert np.linalg.norm(p0) == pytest.approx(REACH_M, abs=2e-3)  # the nearest: stretched out


def test_a_path_wholly_out_of_reach_is_learned_flagged_and_tracked(chain) -> None:
    cfg = PathConfig(start=(1.5, 0.0, 0.5), end=(2.0, 0.3, 0.2))
    path, traj = learned(chain, cfg)
    assert not traj.reachable.any()
    distance = np.linalg.norm(path.point(traj.s), axis=1)
    assert (traj.residual_m >= distance - REACH_M - 1e-6).all()  # never closer than possible
    assert (traj.residual_m <= distance + REACH_M).all()
    assert np.isfinite(traj.q).all() and np.isfinite(traj.residual_m).all()
    assert np.all(traj.q >= chain.lower - 1e-9) and np.all(traj.q <= chain.upper + 1e-9)
    result = simulate(chain, traj, TrackingConfig(duration_s=0.5, settle_s=0.1), MotorConfig())
    assert np.isfinite(result.q).all()
    assert all(math.isfinite(v) or v == math.inf for v in result.metrics.values())


def test_sampled_loop_radius_on_hand_set_values() -> None:
    one = np.ones(1)
    # no gains: the position integrates (eigenvalue 1), the velocity decays by exp(-D/J dt)
    assert sampled_loop_radius(one, one, 0 * one, 0 * one, 0.1)[0] == pytest.approx(1.0)
    # kd only: eigenvalues 1 and e - kd/D (1 - e), e = exp(-D dt / J)
    e = math.exp(-2.0 * 0.01 / 0.5)
    radius = sampled_loop_radius(np.array([0.5]), np.array([2.0]), np.zeros(1),
                                 np.array([300.0]), 0.01)[0]
    assert radius == pytest.approx(abs(e - 300.0 / 2.0 * (1.0 - e)))
    # the continuous-time loop is stable, so a fine enough sampling is too
    assert sampled_loop_radius(one, one, 100 * one, 10 * one, 1e-5)[0] < 1.0


@pytest.fixture(scope="module")
def lowest_stable_rate(chain) -> float:
    """The lowest rate the check accepts for the default motors and gains on a slow move."""
    traj = JointPath(s=np.array([0.0, 1.0]),
                     q=np.array([[0.0, 0.2, 0.5, 0.3], [0.4, 0.5, 0.9, 0.6]]))
    with pytest.raises(SomikError, match="is too low for these motors") as info:
        simulate(chain, traj, TrackingConfig(rate_hz=100.0, substeps=8), MotorConfig())
    text = str(info.value)
    assert "\n" not in text and "the sampled PD loop of joint '" in text
    return float(text.split("use tracking.rate_hz >= ")[1].split(" Hz")[0])


def track_without_the_check(chain, rate_hz: float, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(simulation, "check_rate", lambda *args: None)
    traj = JointPath(s=np.array([0.0, 1.0]),
                     q=np.array([[0.0, 0.2, 0.5, 0.3], [0.4, 0.5, 0.9, 0.6]]))
    cfg = TrackingConfig(rate_hz=rate_hz, substeps=max(1, math.ceil(4000 / rate_hz)),
                         duration_s=1.0, settle_s=0.5)
    return simulate(chain, traj, cfg, MotorConfig())


def test_the_rate_check_agrees_with_the_simulated_arm(
    chain, lowest_stable_rate: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """At the lowest rate the check accepts, the simulated arm tracks quietly and settles; at
    the rate where the loop without margin is just stable (the accepted rate over the margin,
    roughly) it chatters between the amplifier's current limits (the URDF's effort limits; the
    limited torque keeps the chatter small enough that the joints still follow)."""
    accepted = track_without_the_check(chain, lowest_stable_rate, monkeypatch)
    bare = track_without_the_check(chain, lowest_stable_rate / TrackingConfig().rate_gain_margin,
                                   monkeypatch)
    assert accepted.metrics["saturation_fraction"] < 0.05
    assert accepted.metrics["torque_limited_fraction"] < 0.05
    assert accepted.metrics["settled"] == 1.0
    assert bare.metrics["torque_limited_fraction"] > 0.3
    reversals = np.mean(np.diff(np.sign(bare.torque), axis=0) != 0)
    assert reversals > 10 * np.mean(np.diff(np.sign(accepted.torque), axis=0) != 0)


def test_the_check_accepts_the_rate_it_names(chain, lowest_stable_rate: float) -> None:
    traj = JointPath(s=np.array([0.0, 1.0]),
                     q=np.array([[0.0, 0.2, 0.5, 0.3], [0.4, 0.5, 0.9, 0.6]]))
    result = simulate(chain, traj, TrackingConfig(rate_hz=math.ceil(lowest_stable_rate),
                                                  substeps=4, duration_s=0.3, settle_s=0.1),
                      MotorConfig())
    assert np.isfinite(result.q).all()


def test_gains_no_rate_can_stabilise_are_named(chain) -> None:
    traj = JointPath(s=np.array([0.0, 1.0]), q=np.zeros((2, 4)))
    with pytest.raises(SomikError, match="no rate up to 100000 Hz has it: lower the gains"):
        simulate(chain, traj, TrackingConfig(kp=(1e6,), kd=(1e4,)), MotorConfig())
