"""A published arm in a real browser: ``somik serve --urdf panda.urdf --tool-frame
panda_hand_tcp`` draws the real panda (every mesh, no warning), learns and tracks its default
path, and saves a screenshot (``SOMIK_SCREENSHOT_DIR``, else pytest's temporary folder, see
conftest.py); panda's tool orientation is typed in the Path tab.

Without /usr/bin/chromium the test is skipped with the reason; under ``CI=true`` it fails instead.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from pages import changed_fraction, drawn_rows, wait  # same folder

from somik.app import App, Session
from somik.arms import published_urdf, robots_data_root
from somik.config import LearningConfig, RobotConfig, SomikConfig
from somik.schedule import apply_preset

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module", autouse=True)
def _robots_data() -> None:
    if robots_data_root() is None:
        pytest.skip("example-robot-data is not installed (pip install 'somik[robots]')")


def test_the_panda_is_drawn_with_its_meshes_and_learns(
    browser, shot_dir: Path
) -> None:
    urdf, tool = published_urdf("panda")
    config = SomikConfig(
        robot=RobotConfig(urdf=str(urdf), tool_frame=tool),
        learning=apply_preset(LearningConfig(rows=8, cols=8), "fast"),
    )
    app = App(config, host="127.0.0.1", port=0)
    try:
        assert app.arm.warnings == ()  # every mesh found: no red notice
        urdf_model = app.arm.setup.urdf_model
        assert urdf_model is not None and len(urdf_model.scene.geometry) >= 11
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.goto(f"http://127.0.0.1:{app.port}")
        page.get_by_role("tab", name="Learning").click(timeout=120_000)  # after the meshes
        learn = page.get_by_role("button", name="Learn", exact=True)
        learn.wait_for(timeout=30_000)
        session: Session = app.wait_for_session()
        assert session.exp.config.path != SomikConfig().path  # its own workspace's path
        canvas = page.locator("canvas").first
        page.wait_for_timeout(1500)
        before = canvas.screenshot()
        session.tabs.learning.lesson.value = False  # at Iterations per frame: 40 frames
        learn.click()
        assert wait(lambda: session.exp.engine is not None and session.exp.engine.done, 60.0)
        assert wait(lambda: session.exp.trajectory is not None
                    and not session.streams.learner.running,
                    60.0)
        assert session.exp.trajectory.metrics["tip_error_p95_m"] <= 1e-6
        page.wait_for_timeout(1000)
        for close in page.locator(".mantine-Notification-closeButton").all():
            close.click()  # the software-WebGL warning of a GPU-less machine
        page.wait_for_timeout(500)
        after = canvas.screenshot()
        assert changed_fraction(before, after) > 0.001  # the lattice and path appeared
        shot = shot_dir / "panda.png"
        page.screenshot(path=str(shot))
        assert shot.stat().st_size > 10_000
        print(f"screenshot: {shot}")
        page.close()
    finally:
        app.stop()


def test_the_pandas_tool_orientation_is_typed_in_the_path_tab(
    browser, shot_dir: Path
) -> None:
    """panda learns its tool's orientation: the Path tab shows the tool's roll, pitch, yaw at
    both ends (no principal axis φ), a roll typed at the end turns the path's end orientation,
    and the page is saved as a screenshot."""
    app = App(SomikConfig(robot=RobotConfig(name="panda")), host="127.0.0.1", port=0)
    try:
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.goto(f"http://127.0.0.1:{app.port}")
        end_roll = page.get_by_label("Tool roll, pitch, yaw at end (°)")
        end_roll.wait_for(timeout=120_000)
        session: Session = app.wait_for_session()
        assert page.get_by_text("Tool roll, pitch, yaw at start (°)").is_visible()
        assert not page.get_by_text("φ start (°)").is_visible()
        assert session.exp.config.path.rpy_end_deg is None  # kept from the start
        end_roll.fill("90")
        end_roll.press("Enter")
        assert wait(lambda: session.exp.config.path.rpy_end_deg is not None
                    and session.exp.config.path.rpy_end_deg[0] == 90.0)
        page.wait_for_timeout(1500)
        for close in page.locator(".mantine-Notification-closeButton").all():
            close.click()
        page.wait_for_timeout(500)
        shot = shot_dir / "panda_tool_orientation.png"
        page.screenshot(path=str(shot))
        print(f"screenshot: {shot}")
        page.close()
    finally:
        app.stop()


@pytest.mark.parametrize("robot", ["so100", "panda"])
def test_a_published_arm_in_presentation_mode_is_drawn_at_its_own_scale(
    browser, shot_dir: Path, robot: str
) -> None:
    """``somik serve --robot so100`` (a 0.112 m default path) and ``--robot panda`` at 1920 x
    1080 in presentation mode: the markers sized for the arm and its path, the arm (its
    meshes) and the path inside the view and filling at least 60 % of its height (measured on
    the screenshot with only they shown), and the page saved as a screenshot."""
    app = App(SomikConfig(robot=RobotConfig(name=robot)), host="127.0.0.1", port=0)
    try:
        page = browser.new_page(viewport={"width": 1920, "height": 1080})
        page.goto(f"http://127.0.0.1:{app.port}/?websocket=ws://127.0.0.1:{app.port}/present")
        page.get_by_role("tab", name="Learning").click(timeout=120_000)  # after the meshes
        s: Session = app.wait_for_session()
        assert wait(lambda: s.view.presenting, 30.0)
        size, length = s.scene.size, s.exp.path.length
        # the markers follow the path: a neuron's dot stays a small part of the path's length
        assert 0.012 * size / length < 0.05, (size, length)
        # the software-WebGL warning of a GPU-less machine closed (by script: a page busy
        # drawing the arm's meshes in software can miss a click's deadline)
        page.evaluate("document.querySelectorAll('.mantine-Notification-closeButton')"
                      ".forEach(b => b.click())")
        s.tabs.learning.lesson.value = False
        s.tabs.learning.speed.value = 1000
        s.tabs.learning.learn.value = True  # pressed (the page's button is tested elsewhere)
        assert wait(lambda: s.exp.engine is not None and s.exp.engine.done
                    and s.exp.trajectory is not None and not s.streams.learner.running, 120.0)
        page.mouse.move(5, 5)
        page.wait_for_timeout(2000)
        page.screenshot(path=str(shot_dir / f"present_{robot}.png"), timeout=120_000)
        with s.lock, s.scene.frame():
            s.scene.grid.visible = False
            for group in s.view.shown:
                s.scene.set_shown(group, group in ("Arm", "Path"))
        page.wait_for_timeout(2000)
        panel_left = int(1920 - s.options.presentation_panel_px - 48)  # it floats in a little
        first, last, height = drawn_rows(page.screenshot(timeout=120_000), panel_left)
        fill = (last - first + 1) / height
        print(f"{robot}: markers x{size:.3g}, path {length:.3f} m, arm and path fill {fill:.0%}"
              f" (rows {first}-{last} of {height})")
        assert first > 0 and last < height - 1  # inside the view, not cut at its edges
        assert fill >= 0.6
        page.close()
    finally:
        app.stop()
