"""The app on published arms: a real viser server on port 0 and a real websocket client.

A branched URDF without a tool frame opens on its first end link and offers the others in a
dropdown; a named arm is drawn with all its meshes; an SO-100 gets the planar view."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from somik.app import App
from somik.app.probe import open_tab, wait_until
from somik.arms import published_urdf, robots_data_root
from somik.config import LearningConfig, RobotConfig, SomikConfig
from somik.orientation import matrix_to_quaternion, matrix_to_rpy_deg, rpy_deg_to_matrix

if robots_data_root() is None:
    pytest.skip("example-robot-data is not installed (pip install 'somik[robots]')",
                allow_module_level=True)


def wait(predicate: Callable[[], bool], timeout: float = 20.0) -> bool:
    return wait_until(predicate, timeout)


@pytest.mark.slow
def test_a_branched_tree_offers_its_end_links_as_the_tool_frame() -> None:
    urdf, _ = published_urdf("kinova")  # end effector and two finger tips, one set of joints
    config = SomikConfig(
        robot=RobotConfig(urdf=str(urdf)), learning=LearningConfig(rows=4, cols=4, iterations=200)
    )
    app = App(config, host="127.0.0.1", port=0)
    try:
        assert app.arm.setup.tool_frames[0] == "j2s6s200_end_effector"  # its first end link
        assert set(app.arm.setup.tool_frames) == {
            "j2s6s200_end_effector", "j2s6s200_link_finger_tip_1", "j2s6s200_link_finger_tip_2"}
        assert any("names no tool frame" in m for m in app.arm.warnings)
        probe, session = open_tab(app)
        try:
            dropdown = session.tabs.path.tool_frame
            assert dropdown is not None and dropdown.options == app.arm.setup.tool_frames
            old_path = session.exp.config.path
            dropdown.value = "j2s6s200_link_finger_tip_1"
            assert wait(lambda: session.exp.chain.tool_frame == "j2s6s200_link_finger_tip_1")
            assert session.exp.config.robot.tool_frame == "j2s6s200_link_finger_tip_1"
            # the path was the arm's default: it moves to the new tool point's default
            assert session.exp.config.path != old_path
            exp = session.exp
            np.testing.assert_allclose(exp.path.p_world_start, exp.config.path.start)
            session.tabs.learning.learn.value = True
            assert wait(lambda: session.exp.trajectory is not None
                        and not session.streams.learner.running)
            assert session.exp.trajectory.metrics["unreachable_fraction"] == 0.0
            with pytest.raises(Exception, match="not an end link"):
                session.do(lambda e: e.set_tool_frame("j2s6s200_link_3"))
        finally:
            probe.close()
    finally:
        app.stop()


def test_a_named_so100_has_its_meshes_and_the_papers_planar_view() -> None:
    app = App(SomikConfig(robot=RobotConfig(name="so100")), host="127.0.0.1", port=0)
    try:
        assert app.arm.warnings == ()
        assert app.arm.setup.drawing_plane.outline is not None
        assert app.arm.setup.tool_frames == ("jaw",)  # one end link: no dropdown
        probe, session = open_tab(app)
        try:
            assert session.tabs.path.tool_frame is None
        finally:
            probe.close()
    finally:
        app.stop()


def test_the_app_finds_meshes_through_the_configured_package_path(
    tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from somik.app.shared import SharedArm
    from somik.config import loads_config

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    meshes = tmp_path / "share" / "other_meshes" / "meshes"
    meshes.mkdir(parents=True)
    (meshes.parent / "package.xml").write_text("<package><name>other</name></package>")
    (meshes / "link.stl").write_bytes(
        b"solid a\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\n"
        b"vertex 0 0.1 0\nendloop\nendfacet\nendsolid a\n"
    )
    urdf = tmp_path / "robot" / "arm.urdf"
    urdf.parent.mkdir()
    urdf.write_text(
        '<robot name="r"><link name="a"/><link name="b"><visual><geometry>'
        '<mesh filename="package://other/meshes/link.stl"/></geometry></visual></link>'
        '<link name="tip"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1" upper="1"/></joint>'
        '<joint name="t" type="fixed"><parent link="b"/><child link="tip"/>'
        '<origin xyz="0 0 0.3"/></joint></robot>'
    )
    path = "[path]\nstart = [0.1, 0.0, 0.3]\nend = [0.2, 0.0, 0.3]\n"  # no default path needed
    text = f'[robot]\nurdf = "{urdf}"\ntool_frame = "tip"\n'
    alone = SharedArm.load(loads_config(text + path))
    assert len(alone.warnings) == 1 and "package://other/meshes/link.stl" in alone.warnings[0]
    found = SharedArm.load(loads_config(
        text + f'package_path = ["{tmp_path / "share"}"]\n' + path))
    assert found.warnings == () and found.setup.urdf_model is not None


def test_a_pose_arms_handles_turn_the_tool_orientation() -> None:
    """panda learns its tool's orientation: the path handles turn and show the orientation at
    each end, the path info gives it in degrees, and turning a handle sets the path's
    roll-pitch-yaw (the other end keeps its own)."""
    app = App(SomikConfig(robot=RobotConfig(name="panda")), host="127.0.0.1", port=0)
    try:
        probe, session = open_tab(app)
        try:
            assert session.exp.config.path.rpy_start_deg is None  # kept from the start
            scene = session.scene
            assert not scene.start_handle.disable_rotations
            ends = session.exp.path_orientation()
            assert ends is not None
            w, x, y, z = scene.end_handle.wxyz
            np.testing.assert_allclose(
                rpy_deg_to_matrix(matrix_to_rpy_deg(ends[1])), ends[1], atol=1e-9)
            assert abs(abs(np.dot((x, y, z, w), matrix_to_quaternion(ends[1]))) - 1.0) < 1e-9
            # the arrows at the ends point along the tool's z axis
            tail, head = scene.axis_arrows.points[1]
            np.testing.assert_allclose((head - tail) / np.linalg.norm(head - tail),
                                       ends[1][:, 2], atol=1e-6)
            panels = session.tabs
            # the tool's roll, pitch, yaw widgets show the kept orientation; no phi widgets
            assert panels.path.rpy_start.visible and panels.path.rpy_end.visible
            assert not panels.path.phi_start.visible and not panels.path.phi_end.visible
            np.testing.assert_allclose(rpy_deg_to_matrix(panels.path.rpy_end.value), ends[1],
                                       atol=3e-4)  # the field shows 0.01 deg (1.7e-4 rad)
            assert "kept along the path" in panels.path.path_info.content
            # turn the end handle to roll 180, pitch 0, yaw 90 (tool pointing down)
            assert wait(lambda: "/path/end" in probe.node_owner)
            turned = rpy_deg_to_matrix((180.0, 0.0, 90.0))
            qx, qy, qz, qw = matrix_to_quaternion(turned)
            probe.drag("/path/end", tuple(session.exp.config.path.end), (qw, qx, qy, qz))
            assert wait(lambda: session.exp.config.path.rpy_end_deg is not None)
            assert session.streams.relearn.wait_idle()
            np.testing.assert_allclose(
                rpy_deg_to_matrix(session.exp.config.path.rpy_end_deg), turned, atol=1e-9)
            np.testing.assert_allclose(
                rpy_deg_to_matrix(session.exp.config.path.rpy_start_deg), ends[0], atol=1e-9)
            assert "kept along the path" not in session.tabs.path.path_info.content
            # the widgets follow the turned handle
            assert wait(lambda: np.allclose(
                rpy_deg_to_matrix(panels.path.rpy_end.value), turned, atol=1e-5))
        finally:
            probe.close()
    finally:
        app.stop()


def test_a_pose_arms_tool_orientation_is_typed_in_degrees() -> None:
    """panda's roll, pitch, yaw typed at the end turn the end handle (the start keeps its
    orientation); a value the path refuses is one notification and the last valid one stays;
    orient none (the point model) hides the widgets and the handles stop turning."""
    app = App(SomikConfig(robot=RobotConfig(name="panda"),
                          learning=LearningConfig(rows=4, cols=4, iterations=200)),
              host="127.0.0.1", port=0)
    try:
        probe, session = open_tab(app)
        try:
            panels, scene = session.tabs, session.scene
            start = session.exp.path_orientation()[0]
            panels.path.rpy_end.value = (180.0, 0.0, 90.0)
            assert wait(lambda: session.exp.config.path.rpy_end_deg == (180.0, 0.0, 90.0))
            np.testing.assert_allclose(rpy_deg_to_matrix(session.exp.config.path.rpy_start_deg),
                                       start, atol=1e-9)
            w, x, y, z = scene.end_handle.wxyz
            qx, qy, qz, qw = matrix_to_quaternion(rpy_deg_to_matrix((180.0, 0.0, 90.0)))
            assert abs(abs(np.dot((x, y, z, w), (qx, qy, qz, qw))) - 1.0) < 1e-9
            before = len(probe.notifications)
            panels.path.rpy_start.value = (0.0, 5000.0, 0.0)  # past ten turns
            assert wait(lambda: len(probe.notifications) > before)
            assert "within +-3600 deg" in probe.notifications[-1][1]
            assert wait(lambda: np.allclose(panels.path.rpy_start.value,  # shown to 0.01 deg
                                            session.exp.config.path.rpy_start_deg, atol=0.005))
            assert session.exp.config.path.rpy_end_deg == (180.0, 0.0, 90.0)
            panels.learning.learning_options["orient"].value = "none"
            assert wait(lambda: session.exp.config.learning.orient == "none")
            assert session.exp.path_model().orientation_inputs == ()
            assert not panels.path.rpy_start.visible and not panels.path.phi_start.visible
        finally:
            probe.close()
    finally:
        app.stop()
