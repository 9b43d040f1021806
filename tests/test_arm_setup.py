"""The one arm set-up (somik.arms.ArmSetup): what one load gives for the bundled arm, a
published arm and a URDF file, the memoised arm model, the tool frames, and that nothing else
works the arm out again (the figures take the resolved arm; model_for is asked in one place)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from somik import arms, figures
from somik.arms import ArmSetup, default_path, published_urdf, with_robot
from somik.config import LearningConfig, PathConfig, SomikConfig
from somik.data import bundled_urdf
from somik.errors import ConfigError, UrdfError
from somik.models import model_for
from somik.path import PtpPath
from somik.robot import Chain, load_chain

SRC = Path(__file__).resolve().parents[1] / "src" / "somik"

needs_robots = pytest.mark.skipif(arms.robots_data_root() is None,
                                  reason="example-robot-data is not installed")


def same_chain(a: Chain, b: Chain) -> bool:
    return (a.joint_names == b.joint_names and a.frame_names == b.frame_names
            and all(np.array_equal(getattr(a, name), getattr(b, name))
                    for name in ("axes", "T_parent_joint", "T_last_tool", "lower", "upper",
                                 "mass", "com", "inertia")))


# --------------------------------------------------------------------------------------------
# One load: the same chain and configuration as before


def test_the_bundled_arm_loads_its_chain_and_keeps_the_papers_path() -> None:
    setup = ArmSetup.load(SomikConfig())
    assert same_chain(setup.chain, load_chain())
    assert setup.config == SomikConfig()  # nothing to resolve, the paper's path kept
    assert not setup.foreign and setup.scale == 1.0
    assert setup.default_path == PathConfig()
    assert setup.tool_frames[0] == "tool_tip" and len(set(setup.tool_frames)) == len(
        setup.tool_frames)
    assert setup.urdf_model is None and setup.warnings == ()  # no meshes asked for
    assert setup.path.length == pytest.approx(PtpPath.from_config(PathConfig()).length)
    assert setup.drawing_plane.holds_handles  # the paper's arm type: drawn in its arm plane


@needs_robots
@pytest.mark.parametrize("name", ["ur5", "so100"])
def test_a_published_arm_is_resolved_to_its_urdf_tool_frame_and_default_path(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    searches: list[str] = []
    search = arms.default_path
    monkeypatch.setattr(arms, "default_path", lambda *a: searches.append("") or search(*a))
    setup = ArmSetup.load(with_robot(SomikConfig(), name=name))
    assert setup.default_path == setup.default_path and len(searches) == 1  # searched once
    urdf, tool = published_urdf(name)
    robot = setup.config.robot
    assert (robot.name, robot.urdf, robot.tool_frame) == ("", str(urdf), tool)
    assert same_chain(setup.chain, load_chain(urdf, tool))
    assert setup.foreign and setup.scale != 1.0
    expected = default_path(setup.chain, model_for(setup.chain, None, LearningConfig()))
    assert setup.config.path == setup.default_path == expected != PathConfig()


@needs_robots
def test_a_urdf_file_with_a_tool_frame_is_the_published_arm_it_is() -> None:
    urdf, tool = published_urdf("panda")
    by_file = ArmSetup.load(with_robot(SomikConfig(), urdf=urdf, tool_frame=tool))
    by_name = ArmSetup.load(with_robot(SomikConfig(), name="panda"))
    assert by_file.config == by_name.config
    assert same_chain(by_file.chain, by_name.chain)


def joint(name: str, kind: str, parent: str, child: str) -> str:
    limit = '<limit lower="-1" upper="1" effort="1" velocity="1"/>' if kind != "fixed" else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>{limit}</joint>')


BRANCHED = ('<robot name="y">' + "".join(f'<link name="{n}"/>' for n in "abdec")
            + joint("j1", "revolute", "a", "b") + joint("j2", "revolute", "b", "d")
            + joint("f", "fixed", "d", "e") + joint("j3", "revolute", "b", "c") + "</robot>")
"""A tree branching after its first joint: leaves e (behind d, joints j1 j2) and c (j1 j3)."""


def test_a_branched_tree_without_a_tool_frame_takes_its_first_end_link_if_asked(
    tmp_path: Path,
) -> None:
    urdf = tmp_path / "y.urdf"
    urdf.write_text(BRANCHED.replace('<link name="e"/>', '<link name="e"/><link name="g"/>')
                    .replace("</robot>", joint("f2", "fixed", "d", "g") + "</robot>"))
    config = with_robot(SomikConfig(), urdf=urdf)
    with pytest.raises(UrdfError, match="name the tool frame"):
        ArmSetup.load(config, warn=lambda m: None)
    messages: list[str] = []
    setup = ArmSetup.load(config, first_end_link=True, warn=messages.append)
    assert setup.chain.tool_frame == setup.config.robot.tool_frame == "e"
    assert setup.tool_frames == ("e", "g")  # the end links of the same joints, not c
    assert "branches and names no tool frame" in messages[0] and messages == list(
        setup.warnings)


def test_a_copy_of_the_bundled_urdf_is_another_arm_with_a_default_path(tmp_path: Path) -> None:
    urdf = tmp_path / "copy.urdf"
    urdf.write_bytes(bundled_urdf().read_bytes())
    setup = ArmSetup.load(with_robot(SomikConfig(), urdf=urdf), warn=lambda m: None)
    assert same_chain(setup.chain, load_chain())
    assert setup.foreign  # another file: its own default path, as every other URDF
    assert setup.config.path == setup.default_path
    assert setup.scale == pytest.approx(1.0)


def test_an_arm_without_a_default_path_keeps_the_papers_and_says_why(tmp_path: Path) -> None:
    urdf = tmp_path / "spinner.urdf"  # one joint turning its tool point in place: no reach
    urdf.write_text(
        '<robot name="s"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
        '<parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>'
    )
    with pytest.warns(arms.PathWarning, match="paper's path is used"):
        setup = ArmSetup.load(with_robot(SomikConfig(), urdf=urdf))
    assert setup.config.path == PathConfig()
    assert len(setup.warnings) == 1 and "--start and --end" in setup.warnings[0]


def test_meshes_give_the_model_the_app_draws() -> None:
    setup = ArmSetup.load(SomikConfig(), meshes=True)
    assert setup.urdf_model is not None and len(setup.urdf_model.scene.geometry) > 0
    assert same_chain(setup.chain, ArmSetup.load(SomikConfig()).chain)


# --------------------------------------------------------------------------------------------
# The figures take the resolved arm (they once loaded the bundled arm for --robot)


class SeenError(Exception):
    """Raised by the stand-in for the first figure, once it has seen its set-up."""


@needs_robots
def test_the_figures_run_on_the_named_robot_and_its_default_path(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    seen: list[ArmSetup] = []

    def first_figure(setup: ArmSetup, iterations: tuple[int, ...]) -> None:
        seen.append(setup)
        raise SeenError

    monkeypatch.setattr(figures, "learning_process", first_figure)
    config = with_robot(SomikConfig(), name="so100")
    with pytest.raises(SeenError):
        figures.make_figures(config, tmp_path)
    expected = ArmSetup.load(config)
    assert seen[0].chain.tool_frame == "jaw"
    assert same_chain(seen[0].chain, expected.chain)
    assert seen[0].config.path == expected.default_path != PathConfig()


# --------------------------------------------------------------------------------------------
# The arm model, worked out once per path and learning options


def test_the_model_is_memoised_per_path_and_the_options_that_choose_it() -> None:
    setup = ArmSetup.load(SomikConfig())
    learning = LearningConfig()
    model = setup.model(setup.path, learning)
    assert setup.model(PtpPath.from_config(PathConfig()), learning) is model  # an equal path
    assert setup.model(setup.path, LearningConfig(seed=4, rows=3, iterations=50)) is model
    other = PtpPath.from_config(PathConfig(end=(0.45, 0.0, 0.35)))
    assert setup.model(other, learning) is not model
    assert setup.model(other, learning) is setup.model(other, learning)
    assert setup.model(setup.path, LearningConfig(orient="none")) is not model
    assert setup.model(None, learning) is setup.model(None, learning)
    assert type(model) is type(model_for(setup.chain, setup.path, learning))


def test_another_tool_frame_is_offered_and_an_unknown_one_lists_the_valid_ones() -> None:
    setup = ArmSetup.load(SomikConfig())
    other = setup.tool_frames[1]
    moved = setup.with_tool_frame(other)
    assert moved.chain.tool_frame == moved.config.robot.tool_frame == other
    assert moved.config.path == setup.config.path  # the bundled arm keeps its path
    assert moved.tool_frames == setup.tool_frames
    assert moved.model(moved.path, LearningConfig()).chain is moved.chain  # its own models
    with pytest.raises(ConfigError) as caught:
        setup.with_tool_frame("nowhere")
    message = str(caught.value)
    assert "'nowhere' is not an end link" in message
    assert ", ".join(setup.tool_frames) in message


# --------------------------------------------------------------------------------------------
# Nothing else works the arm out


def calls_in_src(pattern: str) -> dict[str, int]:
    """Per file of src/somik outside models/ (path relative to it), the lines matching."""
    out: dict[str, int] = {}
    for file in SRC.rglob("*.py"):
        rel = file.relative_to(SRC).as_posix()
        if rel.startswith("models/"):
            continue
        count = sum(1 for line in file.read_text().splitlines() if re.search(pattern, line))
        if count:
            out[rel] = count
    return out


def test_model_for_is_called_in_one_place_outside_the_models() -> None:
    calls = calls_in_src(r"\bmodel_for\(")
    assert calls == {"arms.py": 1}
    assert "self._memo[key] = model_for(" in (SRC / "arms.py").read_text()


def test_no_arm_type_is_asked_outside_the_models() -> None:
    """The arm's type is the models' (model_for, paper_arm, planar_view); elsewhere an arm
    model or its plane is asked, never which kind of arm it is."""
    asked = calls_in_src(
        r"\b(paper_arm|planar_view|is_foreign)\(|plane\(\) is None|\.plane\(\)\.arm")
    asked.pop("robot/planar.py", None)  # where planar_view and paper_arm are defined
    assert asked == {}


def test_the_configuration_names_the_readouts_without_importing_them() -> None:
    """config.py is the ground floor: it declares the readout names, the registry (a floor
    above) holds one function per name."""
    out = subprocess.run(
        [sys.executable, "-c", "import sys, somik.config; "
         "print('somik.readout_methods' in sys.modules)"],
        capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    from somik.config import READOUT_METHODS
    from somik.readout_methods import READOUTS

    assert tuple(READOUTS) == READOUT_METHODS


def test_every_model_answers_its_drawing_plane_and_default_path_joints() -> None:
    """The figures draw in the model's drawing plane and default_path moves its path joints,
    whatever the model: the planar model its arm plane and waist + pitch joints, the point
    model the world's x-z plane and every joint."""
    from somik.models import PlanarModel, PointModel
    from somik.models.plane import ArmPlane, WorldPlane
    from somik.robot import paper_arm

    chain = load_chain()
    planar, point = PlanarModel(chain, paper_arm(chain)), PointModel(chain)
    rng = np.random.default_rng(0)
    q = rng.uniform(chain.lower, chain.upper, (5, chain.n_joints))
    frames = chain.fk(q)
    p_tip, p_wrist = frames[:, -1, :3, 3], frames[:, -2, :3, 3]
    world = point.drawing_plane()
    assert isinstance(world, WorldPlane) and world.labels == ("x (m)", "z (m)")
    tip, wrist = world.lattice_points(q, p_tip, p_wrist)
    np.testing.assert_array_equal(tip, p_tip[:, [0, 2]])
    np.testing.assert_array_equal(wrist, p_wrist[:, [0, 2]])
    arm_plane = planar.drawing_plane()
    assert isinstance(arm_plane, ArmPlane) and arm_plane is planar.plane()
    tip, _ = arm_plane.lattice_points(q, p_tip, p_wrist)
    _, r, z = planar.arm.to_plane(p_tip)  # the paper's arm: r is the distance from the waist
    np.testing.assert_allclose(np.abs(tip[:, 0]), r, atol=1e-12)
    np.testing.assert_allclose(tip[:, 1], z, atol=1e-12)
    np.testing.assert_array_equal(point.path_joints(), np.arange(chain.n_joints))
    np.testing.assert_array_equal(planar.path_joints(), [0, 1, 2, 3])
    assert point.path_axis(q[0], q[1], p_tip, np.linspace(0, 1, 5)) == (0.0, 0.0)
