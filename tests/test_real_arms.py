"""Published arms (example-robot-data): meshes as ROS resolves them, FK against yourdfpy, the
paper's algorithm on the SO-100, learning and tracking with --robot / --urdf and --tool-frame."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from somik import arms
from somik.arms import PUBLISHED_ARMS, ArmSetup, default_path, published_urdf, reach
from somik.cli import run as run_somik
from somik.config import LearningConfig, RobotConfig, SomikConfig
from somik.models import model_for
from somik.models.joints import unwrap
from somik.path import PtpPath
from somik.robot import (
    MeshWarning,
    home_pose,
    load_chain,
    load_urdf_model,
    paper_arm,
    planar_view,
)

pytest.importorskip("collada", reason="pycollada reads the panda's Collada visuals")
if arms.robots_data_root() is None:
    pytest.skip("example-robot-data is not installed (pip install 'somik[robots]')",
                allow_module_level=True)

FAST = ["--rows", "5", "--cols", "5", "--iterations", "600", "--schedule", "fast", "--quiet"]


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = run_somik(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module", params=["panda", "ur5", "so100"])
def published(request: pytest.FixtureRequest) -> tuple[str, Path, str]:
    urdf, tool = published_urdf(request.param)
    return request.param, urdf, tool


def test_every_published_arm_loads_with_its_tool_frame() -> None:
    for name, entry in PUBLISHED_ARMS.items():
        urdf, tool = published_urdf(name)
        chain = load_chain(urdf, tool)
        assert chain.tool_frame == entry.tool_frame, name
        assert chain.n_joints >= 5, name


def test_published_arm_loads_every_mesh_without_a_warning(published) -> None:
    name, urdf, _ = published
    meshes = etree.parse(str(urdf)).getroot().findall(".//visual/geometry/mesh")
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        model = load_urdf_model(urdf, load_meshes=True)
    visuals = [v for link in model.robot.links for v in link.visuals if v.geometry.mesh]
    assert len(visuals) == len(meshes) > 0, name
    assert len(model.scene.geometry) >= len(meshes), name  # a .dae may hold several


def test_published_arm_fk_matches_yourdfpy(published) -> None:
    name, urdf, tool = published
    chain = load_chain(urdf, tool)
    model = load_urdf_model(urdf)
    rng = np.random.default_rng(3)
    lo = np.maximum(chain.lower, -math.pi)
    hi = np.minimum(chain.upper, math.pi)
    for q in rng.uniform(lo, hi, (5, chain.n_joints)):
        model.update_cfg(dict(zip(chain.joint_names, q, strict=True)))
        T_ref = model.get_transform(tool, chain.root_link)
        np.testing.assert_allclose(chain.fk(q)[-1], T_ref, atol=1e-12, err_msg=name)


def test_a_missing_robots_package_is_one_line_saying_how_to_get_it(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(arms, "robots_data_root", lambda: None)
    code, out, err = run(["learn", "--robot", "panda", *FAST], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "pip install 'somik[robots]'" in err


def test_robot_and_urdf_together_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    urdf, _ = published_urdf("ur5")
    code, _, err = run(["learn", "--robot", "ur5", "--urdf", str(urdf), *FAST], capsys)
    assert code == 2 and err.count("\n") == 1 and "give one of them" in err


# --------------------------------------------------------------------------------------------
# The paper's algorithm on the SO-100


def test_so100_is_an_arm_of_the_papers_type() -> None:
    chain = load_chain(*published_urdf("so100"))
    arm = paper_arm(chain)
    assert arm is not None and arm.m == 3
    np.testing.assert_array_equal(arm.planar_indices, (1, 2, 3))
    np.testing.assert_array_equal(arm.held_indices, (4, 5))  # wrist roll and gripper
    np.testing.assert_allclose(arm.held_values, home_pose(chain)[4:])
    assert not arm.plain and np.abs(arm.offsets).max() > 1.0  # its zero pose is folded
    assert arm.shoulder_r == pytest.approx(0.0306, abs=1e-6)
    # eq. (8) in the arm plane gives the tool point of the URDF (to the 3 um its rounded
    # pi/2 = 1.57079 tilts the waist axis by)
    rng = np.random.default_rng(1)
    q = rng.uniform(chain.lower, chain.upper, (200, chain.n_joints))
    q[:, arm.held_indices] = arm.held_values
    tip = arm.tip(arm.theta_of(q))
    p = arm.from_plane(q[:, 0], tip[:, 0], tip[:, 1])
    np.testing.assert_allclose(p, chain.tool_position(q), atol=5e-6)
    # the planar angles as joints: the same arm, with no offsets left
    plain = arm.plain_chain(chain)
    np.testing.assert_allclose(plain.fk(arm.plain_q(q)), chain.fk(q), atol=1e-14)
    np.testing.assert_allclose(arm.real_q(arm.plain_q(q)), q, atol=1e-14)
    again = planar_view(plain)
    np.testing.assert_allclose(again.offsets, 0.0, atol=1e-9)


def test_general_arms_are_not_of_the_papers_type() -> None:
    for name in ("panda", "xarm7", "kinova"):  # a rolling shoulder, or two pitch joints only
        assert paper_arm(load_chain(*published_urdf(name))) is None, name


# --------------------------------------------------------------------------------------------
# Default path, learning and tracking


@pytest.mark.parametrize("name", ["panda", "ur5", "so100"])
def test_default_path_starts_at_home_and_is_a_quarter_reach_long(name: str) -> None:
    setup = ArmSetup.load(SomikConfig(robot=RobotConfig(name=name)))
    config, chain = setup.config, setup.chain
    path = config.path
    np.testing.assert_allclose(path.start, chain.tool_position(home_pose(chain)), atol=1e-12)
    assert math.dist(path.start, path.end) == pytest.approx(0.25 * reach(chain))
    assert config.path == default_path(chain, model_for(chain, None, LearningConfig()))
    assert config.path == setup.default_path
    configured = SomikConfig(robot=RobotConfig(name=name))
    configured = configured.__class__(robot=configured.robot, path=path.__class__(
        start=(0.3, 0.1, 0.4), end=(0.3, -0.1, 0.4)))
    assert ArmSetup.load(configured).config.path == configured.path  # a configured path is kept


@pytest.mark.parametrize("name", ["panda", "ur5", "so100", "xarm7"])
def test_the_default_path_is_built_for_the_model_that_learns_it(name: str) -> None:
    """default_path is built for the model of a path not chosen yet: the planar model's arms
    get a principal axis and a path their waist and pitch joints reach, the others none; the
    model of the path it gives is the model it was built for."""
    chain = load_chain(*published_urdf(name))
    before = model_for(chain, None, LearningConfig())
    path = default_path(chain, before)
    after = model_for(chain, PtpPath.from_config(path), LearningConfig())
    assert type(before) is type(after)
    has_axis = (path.phi_start_deg, path.phi_end_deg) != (0.0, 0.0)
    assert has_axis == (before.plane() is not None) == (name in ("ur5", "so100"))
    # with orient none the same path (the planar rule does not depend on it)
    assert default_path(chain, model_for(chain, None, LearningConfig(orient="none"))) == path


@pytest.mark.parametrize("name", ["ur5", "so100"])
def test_learn_with_robot_reaches_the_path(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    metrics = tmp_path / "m.json"
    code, _, err = run(["learn", "--robot", name, *FAST, "--metrics", str(metrics)], capsys)
    assert code == 0, err
    m = json.loads(metrics.read_text())
    assert m["branch"] == "elbow-up"  # the paper's planar SOM and readout
    assert m["unreachable_fraction"] == 0.0
    assert m["tip_error_p95_m"] <= 1e-6


def test_learn_and_track_the_panda_by_urdf_and_tool_frame(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    urdf, _ = published_urdf("panda")
    code, _, err = run(["learn", "--urdf", str(urdf), *FAST], capsys)
    assert code == 2 and "name the tool frame" in err and "panda_hand_tcp" in err
    traj, metrics = tmp_path / "traj.csv", tmp_path / "m.json"
    code, _, err = run(["learn", "--urdf", str(urdf), "--tool-frame", "panda_hand_tcp", *FAST,
                        "--out", str(traj), "--metrics", str(metrics)], capsys)
    assert code == 0, err
    m = json.loads(metrics.read_text())
    assert m["unreachable_fraction"] == 0.0 and m["tip_error_p95_m"] <= 1e-6

    # tracked against the trajectory's own line (from its first tool point to its last), not
    # the paper's line half a metre away
    track_metrics = tmp_path / "t.json"
    code, _, err = run(["track", "--robot", "panda", "--trajectory", str(traj),
                          "--out", str(tmp_path / "track.csv"), "--metrics",
                          str(track_metrics)], capsys)
    assert code == 0, err
    t = json.loads(track_metrics.read_text())
    rows = np.genfromtxt(traj, delimiter=",", names=True)
    p = np.stack([rows["x"], rows["y"], rows["z"]], axis=1)
    paper = np.array([SomikConfig().path.start, SomikConfig().path.end])
    d = paper[1] - paper[0]
    off_paper = np.linalg.norm(np.cross(p - paper[0], d), axis=1) / np.linalg.norm(d)
    assert t["tip_line_deviation_max_m"] < 0.5 * off_paper.min()

    # the bundled arm's trajectory does not fit the panda: one line naming the joints
    code, _, err = run(["learn", *FAST, "--out", str(tmp_path / "bundled.csv")], capsys)
    assert code == 0
    code, _, err = run(["track", "--robot", "panda", "--trajectory",
                        str(tmp_path / "bundled.csv"), "--out", str(tmp_path / "x.csv")],
                         capsys)
    assert code == 2 and err.count("\n") == 1 and "panda_joint1" in err


def test_unwrap_takes_the_nearest_turn_inside_the_limits() -> None:
    # the example: 4.9836 - 2 pi = -1.2996 is inside [-2 pi, 2 pi] and 4.96 rad nearer
    # -6.2459 than 4.9836 is (ur5's lookup readout jumped 643 deg there)
    q = unwrap(np.array([[-6.2459], [4.9836]]), np.array([-2 * math.pi]),
                np.array([2 * math.pi]))
    assert q[1, 0] == pytest.approx(4.9836 - 2 * math.pi)
    # two turns away, limits +-3 turns: the nearest of all turns
    q = unwrap(np.array([[0.1], [0.2 + 4 * math.pi]]), np.array([-6 * math.pi]),
                np.array([6 * math.pi]))
    assert q[1, 0] == pytest.approx(0.2)
    # no turn nearer inside: left as it is
    q = unwrap(np.array([[3.0], [-3.0]]), np.array([-3.1]), np.array([3.1]))
    assert q[1, 0] == -3.0


def test_an_arm_without_a_default_path_keeps_the_papers_with_one_warning_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    urdf = tmp_path / "spinner.urdf"  # one joint turning its tool point in place: no reach
    urdf.write_text(
        '<robot name="s"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
        '<parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>'
    )
    code, _, err = run(["learn", "--urdf", str(urdf), *FAST], capsys)
    assert code == 0
    assert err.startswith("somik: warning: ") and err.count("\n") == 1
    assert "--start and --end" in err and "paper's path is used" in err


def test_a_singular_home_pose_is_nudged_so_the_whole_path_is_reached(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    setup = ArmSetup.load(SomikConfig(robot=RobotConfig(name="kinova")))
    config, chain = setup.config, setup.chain
    home = home_pose(chain)  # the stretched candle: no sideways motion of the tool point
    assert np.linalg.svd(chain.jacobian(home)[:3], compute_uv=False).min() < 1e-9
    start = np.array(config.path.start)
    assert 0.01 < np.linalg.norm(start - chain.tool_position(home)) < 0.2
    metrics = tmp_path / "m.json"
    code, _, err = run(["learn", "--robot", "kinova", *FAST, "--metrics", str(metrics)], capsys)
    assert code == 0, err
    m = json.loads(metrics.read_text())
    assert m["unreachable_fraction"] == 0.0 and m["tip_error_p95_m"] <= 1e-6
