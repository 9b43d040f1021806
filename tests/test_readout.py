"""Readouts of hand-set lattices: branch continuity, exact refinement, unreachable samples, CSV."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from somik import readout
from somik.config import LearningConfig, ReadoutConfig
from somik.errors import SomikError
from somik.models import model_for
from somik.models.joints import into_limits, unwrap
from somik.path import PtpPath
from somik.readout import Trajectory
from somik.readout_methods import READOUT_METHODS
from somik.robot import Chain, PlanarArm, load_chain, paper_arm, planar_view

METHODS = READOUT_METHODS


def read_out(snap, chain: Chain, path: PtpPath, config: ReadoutConfig, **kwargs) -> Trajectory:
    """:func:`somik.readout.read_out` of a hand-set lattice (no model of its own), read out by
    the model the chain learns the path with."""
    model = getattr(snap, "model", None) or model_for(chain, path, LearningConfig())
    return readout.read_out(snap, chain, path, config, model=model, **kwargs)


@pytest.fixture(scope="module")
def arm(chain: Chain) -> PlanarArm:
    view = planar_view(chain)
    assert view is not None
    return view


def closed_form_lattice(
    arm: PlanarArm, path: PtpPath, elbow: int, noise: float, seed: int, flip_every: int = 0
) -> SimpleNamespace:
    """A 10 x 10 'trained' lattice: closed-form solutions at random path points plus noise;
    every ``flip_every``-th neuron mirrored onto the other elbow branch."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.0, 1.0, 100)
    azimuth, r, z = arm.to_plane(path.point(s))
    theta, _ = arm.ik(r, z, path.phi(s), elbow)
    theta = np.clip(theta + rng.normal(0.0, noise, theta.shape), arm.lower, arm.upper)
    if flip_every:
        theta[::flip_every] = arm.mirror(theta[::flip_every])
    return SimpleNamespace(q=arm.to_q(azimuth, theta).reshape(10, 10, arm.n_joints))


def elbow_of(traj: Trajectory, arm: PlanarArm) -> np.ndarray:
    return traj.q[:, arm.planar_indices[1]]


def assert_within_limits(traj: Trajectory, chain: Chain) -> None:
    assert np.all(traj.q >= chain.lower) and np.all(traj.q <= chain.upper)


def test_mirror_keeps_wrist_tip_and_principal_axis(arm: PlanarArm) -> None:
    rng = np.random.default_rng(3)
    theta = rng.uniform(-2.0, 2.0, (200, 3))
    mirrored = arm.mirror(theta)
    np.testing.assert_allclose(arm.tip(mirrored), arm.tip(theta), atol=1e-12)
    np.testing.assert_allclose(arm.wrist(mirrored), arm.wrist(theta), atol=1e-12)
    np.testing.assert_allclose(arm.phi(mirrored), arm.phi(theta), atol=1e-12)
    np.testing.assert_allclose(mirrored[:, 1], -theta[:, 1])


def test_unwrap_removes_2pi_jumps_inside_limits() -> None:
    q = np.array([[3.0, 0.1], [3.1 - 2 * math.pi, 0.2], [3.2 - 2 * math.pi, 0.3]])
    out = unwrap(q, np.array([-np.inf, -1.0]), np.array([np.inf, 1.0]))
    np.testing.assert_allclose(out[:, 0], [3.0, 3.1, 3.2])
    np.testing.assert_allclose(out[:, 1], q[:, 1])
    # a limit that forbids the unwrapped value keeps the sample as it was
    limited = unwrap(q, np.array([-3.15, -1.0]), np.array([3.15, 1.0]))
    np.testing.assert_allclose(limited[:, 0], [3.0, 3.1, 3.2 - 2 * math.pi])


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, (30, 2), elements=st.floats(-10.0, 10.0)))
def test_unwrap_property(q: np.ndarray) -> None:
    lower, upper = np.array([-np.inf, -4.0]), np.array([np.inf, 4.0])
    q = np.column_stack([q[:, 0], np.clip(q[:, 1], -4.0, 4.0)])
    out = unwrap(q, lower, upper)
    turns = (out - q) / (2 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)  # only whole turns added
    assert np.all(np.abs(np.diff(out[:, 0])) <= math.pi + 1e-9)  # continuous joint: no jump
    assert np.all((out[:, 1] >= -4.0) & (out[:, 1] <= 4.0))  # limited joint: stays inside


@pytest.mark.parametrize("method", METHODS)
def test_mixed_branches_give_one_branch(
    method: str, chain: Chain, arm: PlanarArm, paper_path: PtpPath
) -> None:
    snap = closed_form_lattice(arm, paper_path, elbow=1, noise=0.003, seed=0, flip_every=3)
    traj = read_out(snap, chain, paper_path, ReadoutConfig(method=method))
    assert traj.branch == "elbow-up"
    assert np.all(elbow_of(traj, arm) >= 0.0)
    assert traj.metrics["branch_replaced"] > 0
    assert np.all(np.diff(traj.s) >= 0.0)
    assert_within_limits(traj, chain)
    for name in ("s", "q", "p_tip", "phi", "residual_m"):
        assert np.all(np.isfinite(getattr(traj, name))), name
    if method == "waypoints":
        assert len(traj) + traj.metrics["waypoints_dropped"] == 100
    else:
        assert len(traj) == 100
        np.testing.assert_allclose(traj.s, np.linspace(0.0, 1.0, 100))


def test_majority_elbow_down_is_kept(chain: Chain, arm: PlanarArm, paper_path: PtpPath) -> None:
    snap = closed_form_lattice(arm, paper_path, elbow=-1, noise=0.002, seed=1, flip_every=4)
    traj = read_out(snap, chain, paper_path, ReadoutConfig())
    assert traj.branch == "elbow-down"
    assert np.all(elbow_of(traj, arm) <= 0.0)


def test_refined_is_exact_and_start_is_flagged(
    chain: Chain, arm: PlanarArm, paper_path: PtpPath
) -> None:
    snap = closed_form_lattice(arm, paper_path, elbow=1, noise=0.01, seed=2, flip_every=5)
    traj = read_out(snap, chain, paper_path, ReadoutConfig())
    m = traj.metrics
    assert m["tip_error_max_m"] < 1e-9
    assert m["phi_error_max_deg"] < 1e-7
    # the paper's start point is 0.03 m beyond reach: the arm stretched straight up
    assert not traj.reachable[0]
    assert traj.residual_m[0] == pytest.approx(0.03, abs=1e-9)
    np.testing.assert_allclose(traj.q[0], 0.0, atol=1e-6)
    # reachability agrees with the closed form on the chosen branch
    _, r, z = arm.to_plane(paper_path.point(traj.s))
    _, ok = arm.ik(r, z, paper_path.phi(traj.s), 1)
    np.testing.assert_array_equal(traj.reachable, ok)
    assert 0.0 < m["unreachable_fraction"] < 0.1
    # the residual of an unreachable sample is its tip's distance to the path point
    p = paper_path.point(traj.s)
    np.testing.assert_allclose(traj.residual_m, np.linalg.norm(traj.p_tip - p, axis=1))
    np.testing.assert_allclose(traj.p_tip, chain.tool_position(traj.q))


def test_refined_leaves_a_straight_elbow_seed(chain: Chain, paper_path: PtpPath) -> None:
    # seeds 1 and 3 of the paper's run give the first reachable sample (s = 0.05) a best-matching
    # neuron stretched exactly straight (elbow 0, where the exact learning step leaves neurons
    # whose targets are out of reach) on a lattice whose majority branch is elbow-down: the
    # refined readout must still bend it onto the branch and reach the path exactly
    from somik.config import LearningConfig
    from somik.som import learn

    for seed in (1, 3):
        snap = learn(chain, paper_path, LearningConfig(seed=seed))
        traj = read_out(snap, chain, paper_path, ReadoutConfig())
        ok = traj.reachable
        assert np.max(traj.residual_m[ok]) < 1e-9, seed
        assert traj.metrics["phi_error_max_deg"] < 0.01, seed


def test_refined_steps_follow_the_closed_form(
    chain: Chain, arm: PlanarArm, paper_path: PtpPath
) -> None:
    snap = closed_form_lattice(arm, paper_path, elbow=1, noise=0.01, seed=4, flip_every=2)
    traj = read_out(snap, chain, paper_path, ReadoutConfig())
    _, r, z = arm.to_plane(paper_path.point(traj.s))
    theta, _ = arm.ik(r, z, paper_path.phi(traj.s), 1 if traj.branch == "elbow-up" else -1)
    exact = unwrap(arm.to_q(np.zeros(len(r)), theta), chain.lower, chain.upper)
    excess = np.abs(np.diff(traj.q, axis=0)) - np.abs(np.diff(exact, axis=0))
    assert np.max(excess) < math.radians(1.0)
    assert traj.metrics["max_joint_step_rad"] == pytest.approx(
        np.max(np.abs(np.diff(traj.q, axis=0)))
    )


def test_lookup_takes_the_best_matching_neuron(
    chain: Chain, arm: PlanarArm, paper_path: PtpPath
) -> None:
    # exact neurons at the K sample points themselves: lookup is exact there
    s = np.linspace(0.0, 1.0, 100)
    az, r, z = arm.to_plane(paper_path.point(s))
    theta, _ = arm.ik(r, z, paper_path.phi(s), 1)
    order = np.random.default_rng(5).permutation(100)
    snap = SimpleNamespace(q=arm.to_q(az, theta)[order].reshape(10, 10, 4))
    traj = read_out(snap, chain, paper_path, ReadoutConfig(method="lookup", samples=100))
    np.testing.assert_allclose(traj.q, arm.to_q(az, theta), atol=1e-12)
    assert traj.metrics["tip_error_max_m"] < 1e-12


def test_waypoints_keep_uneven_density(chain: Chain, arm: PlanarArm, paper_path: PtpPath) -> None:
    # neurons only on the first 40 % of the path: the gap to the end must show
    s = np.linspace(0.1, 0.4, 100)
    az, r, z = arm.to_plane(paper_path.point(s))
    theta, _ = arm.ik(r, z, paper_path.phi(s), 1)
    order = np.random.default_rng(6).permutation(100)
    snap = SimpleNamespace(q=arm.to_q(az, theta)[order].reshape(10, 10, 4))
    traj = read_out(snap, chain, paper_path, ReadoutConfig(method="waypoints"))
    np.testing.assert_allclose(traj.s, s, atol=1e-9)
    assert traj.metrics["waypoint_max_gap_s"] == pytest.approx(0.6, abs=1e-9)
    assert traj.metrics["coverage"] == pytest.approx(0.3, abs=1e-9)
    assert traj.metrics["neuron_path_distance_max_m"] < 1e-9
    assert traj.metrics["waypoint_spacing_cv"] < 1e-6
    assert traj.metrics["tip_error_max_m"] < 1e-9


def test_neurons_within_1cm_counts_the_tips_near_the_path(
    chain: Chain, arm: PlanarArm, paper_path: PtpPath
) -> None:
    # 70 tips 5 mm beside the path and 30 tips 20 mm beside it (perpendicular, in the arm plane)
    s = np.linspace(0.3, 0.8, 100)
    d = paper_path.p_world_end - paper_path.p_world_start
    normal = np.array([-d[2], 0.0, d[0]]) / math.hypot(d[0], d[2])
    offset = np.where(np.arange(100) < 70, 0.005, 0.02)
    p = paper_path.point(s) + offset[:, None] * normal
    az, r, z = arm.to_plane(p)
    theta, ok = arm.ik(r, z, paper_path.phi(s), 1)
    assert np.all(ok)
    snap = SimpleNamespace(q=arm.to_q(az, theta).reshape(10, 10, 4))
    m = read_out(snap, chain, paper_path, ReadoutConfig(method="waypoints")).metrics
    assert m["neurons_within_1cm_fraction"] == pytest.approx(0.7)
    assert m["neuron_path_distance_max_m"] == pytest.approx(0.02, abs=1e-9)


def test_three_d_path_turns_the_waist(chain: Chain, arm: PlanarArm) -> None:
    path = PtpPath(np.array([0.45, -0.2, 0.4]), np.array([0.1, 0.4, 0.6]), 1.5, 1.8)
    snap = closed_form_lattice(arm, path, elbow=1, noise=0.01, seed=7, flip_every=3)
    traj = read_out(snap, chain, path, ReadoutConfig())
    az, _, _ = arm.to_plane(path.point(traj.s))
    np.testing.assert_allclose(traj.q[:, arm.waist_index], az, atol=1e-12)
    assert np.all(traj.reachable)
    assert traj.metrics["tip_error_max_m"] < 1e-9


def test_csv_columns_and_values(
    tmp_path: Path, chain: Chain, arm: PlanarArm, paper_path: PtpPath
) -> None:
    snap = closed_form_lattice(arm, paper_path, elbow=1, noise=0.003, seed=8)
    traj = read_out(snap, chain, paper_path, ReadoutConfig(samples=7))
    out = tmp_path / "sub" / "traj.csv"
    traj.to_csv(out)
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    expected = ["s", *chain.joint_names, "x", "y", "z", "qx", "qy", "qz", "qw",
                "orientation_residual_deg", "phi", "reachable", "residual_m"]
    assert list(rows[0]) == expected
    assert len(rows) == 7
    for k, row in enumerate(rows):
        assert float(row["s"]) == traj.s[k]
        assert [float(row[j]) for j in chain.joint_names] == traj.q[k].tolist()
        assert [float(row[c]) for c in "xyz"] == traj.p_tip[k].tolist()
        assert [float(row[c]) for c in ("qx", "qy", "qz", "qw")] == traj.quaternion[k].tolist()
        assert float(row["orientation_residual_deg"]) == 0.0  # the planar path asks phi only
        # the achieved principal axis: the sum of the planar angles
        assert float(row["phi"]) == pytest.approx(float(traj.q[k, 1:].sum()), abs=1e-12)
        assert row["reachable"] == ("1" if traj.reachable[k] else "0")
        assert float(row["residual_m"]) == traj.residual_m[k]
    assert [p.name for p in out.parent.iterdir()] == ["traj.csv"]  # no temporary left


def test_bad_snapshot_shape_is_refused(chain: Chain, paper_path: PtpPath) -> None:
    with pytest.raises(SomikError, match=r"shape \(rows, cols, 4\)"):
        read_out(SimpleNamespace(q=np.zeros((10, 10, 3))), chain, paper_path, ReadoutConfig())
    with pytest.raises(SomikError, match="non-finite"):
        read_out(SimpleNamespace(q=np.full((2, 2, 4), np.nan)), chain, paper_path,
                 ReadoutConfig())


GENERAL_URDF = """<?xml version="1.0"?>
<robot name="offset">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tip"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="2" effort="9"/>
  </joint>
  <joint name="pitch" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0 0.1"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="2" effort="9"/>
  </joint>
  <joint name="knee" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.04 0.3"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="2.5" velocity="2" effort="9"/>
  </joint>
  <joint name="tool" type="fixed"><parent link="l3"/><child link="tip"/><origin xyz="0 0 0.3"/>
  </joint>
</robot>
"""


def test_general_chain_refined_reaches_and_is_continuous(tmp_path: Path) -> None:
    urdf = tmp_path / "offset.urdf"
    urdf.write_text(GENERAL_URDF)
    chain = load_chain(urdf, "tip")
    assert paper_arm(chain) is None  # the planar view of its two pitch joints is not the paper's
    path = PtpPath(np.array([0.3, -0.2, 0.5]), np.array([0.35, 0.25, 0.3]), 0.0, 0.0)
    # a 'trained' lattice: for 100 path points the nearest of 3000 random configurations
    rng = np.random.default_rng(9)
    pool = rng.uniform(chain.lower, chain.upper, (3000, 3))
    tips = chain.tool_position(pool)
    targets = path.point(rng.uniform(0.0, 1.0, 100))
    nearest = np.argmin(np.linalg.norm(targets[:, None] - tips[None], axis=2), axis=1)
    snap = SimpleNamespace(q=pool[nearest].reshape(10, 10, 3))
    traj = read_out(snap, chain, path, ReadoutConfig())
    assert traj.branch == "n/a"
    assert np.all(traj.reachable)
    assert traj.metrics["tip_error_max_m"] < 1e-9
    assert "phi_error_max_deg" not in traj.metrics
    assert_within_limits(traj, chain)
    # continuation: one IK branch, steps of the order of the path's own 1/99 of 0.5 m
    assert traj.metrics["max_joint_step_rad"] < 0.1
    paper = ReadoutConfig(method="lookup", continuity_m_per_rad=0.0)
    lookup = read_out(snap, chain, path, paper)
    # the paper's lookup: each sample's residual is its distance to the nearest neuron tip
    d = np.linalg.norm(path.point(lookup.s)[:, None] - tips[nearest][None], axis=2)
    np.testing.assert_allclose(lookup.residual_m, d.min(axis=1), atol=1e-12)
    np.testing.assert_array_equal(lookup.reachable, traj.reachable)
    # chosen along the path: never nearer than the nearest tip, never a larger joint step
    along = read_out(snap, chain, path, ReadoutConfig(method="lookup", lookup_angles="nearest"))
    assert np.all(along.residual_m >= d.min(axis=1) - 1e-12)
    assert along.metrics["max_joint_step_rad"] <= lookup.metrics["max_joint_step_rad"]
    # passed through in turn (the default): the same units, a smaller largest step, and the
    # same samples flagged as by the refined readout
    through = read_out(snap, chain, path, ReadoutConfig(method="lookup"))
    assert through.metrics["max_joint_step_rad"] < along.metrics["max_joint_step_rad"]
    np.testing.assert_array_equal(through.reachable, traj.reachable)
    np.testing.assert_array_equal(along.reachable, traj.reachable)
    wp = read_out(snap, chain, path, dataclasses.replace(paper, method="waypoints"))
    assert np.all(np.diff(wp.s) >= 0.0) and len(wp) == 100


def test_waist_limit_behind_the_arm_is_flagged(chain: Chain, arm: PlanarArm) -> None:
    # behind the arm the azimuth passes +-180 deg; the waist stops at +-170 deg
    path = PtpPath(np.array([-0.4, 0.15, 0.6]), np.array([-0.4, -0.15, 0.6]), 1.5, 1.5)
    snap = closed_form_lattice(arm, path, elbow=1, noise=0.005, seed=10)
    traj = read_out(snap, chain, path, ReadoutConfig(samples=41))
    assert_within_limits(traj, chain)
    az, _, _ = arm.to_plane(path.point(traj.s))
    beyond = np.abs(az) > arm.waist_upper + 1e-12
    assert np.any(beyond) and np.any(~beyond)
    np.testing.assert_array_equal(traj.reachable, ~beyond)
    assert np.all(traj.residual_m[beyond] > 1e-3)
    assert traj.metrics["tip_error_max_m"] < 1e-9
    assert np.all(np.isfinite(traj.q))


def test_into_limits_shifts_only_what_is_outside() -> None:
    lower, upper = np.array([-4.0, -1.0, -np.inf]), np.array([4.0, 1.0, np.inf])
    q = np.array([[3.0, 0.5, 10.0], [-4.5, 2 * math.pi + 0.2, -10.0], [5.0, 3.0, 0.0]])
    out = into_limits(q, lower, upper)
    np.testing.assert_allclose(out[0], [3.0, 0.5, 10.0])  # inside: kept
    np.testing.assert_allclose(out[1], [-4.5 + 2 * math.pi, 0.2, -10.0])  # shifted by 2 pi
    np.testing.assert_allclose(out[2], [5.0 - 2 * math.pi, 1.0, 0.0])  # 3.0: no shift fits


def _nearest_neuron(model, neurons, path, readout, should_stop=None):  # pragma: no cover
    """Each sample takes the angles of the neuron nearest it, a readout made up by a test.

    This second paragraph is for the code's reader only."""
    raise NotImplementedError


def test_a_registered_readout_is_described_in_learns_help_and_the_gui_hint(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """--readout's help and the GUI's Readout hint say what every registered readout does, in
    the first paragraph of its docstring: a new readout is described without another edit."""
    from somik.app import App
    from somik.app.probe import open_tab
    from somik.cli import run
    from somik.config import LearningConfig, SomikConfig
    from somik.readout_methods import READOUTS, describe, describe_text

    monkeypatch.setitem(READOUTS, "nearest", _nearest_neuron)
    said = ("nearest: Each sample takes the angles of the neuron nearest it, a readout made up "
            "by a test.")
    assert describe()["nearest"] == said.removeprefix("nearest: ")
    assert list(describe()) == [*READOUT_METHODS, "nearest"]
    monkeypatch.setenv("COLUMNS", "100")
    assert run(["learn", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.replace("│", " ").split())
    for name, doc in describe().items():
        assert f"{name}: {doc}" in text
    assert said in text and "second paragraph" not in text
    app = App(SomikConfig(learning=LearningConfig(rows=3, cols=3, iterations=10)),
              host="127.0.0.1", port=0)
    try:
        probe, session = open_tab(app)
        try:
            hint = session.tabs.learning.readout.hint
            assert hint == describe_text() and said in hint
        finally:
            probe.close()
    finally:
        app.stop()
