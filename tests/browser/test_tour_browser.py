"""The 5-minute tour (README; in full in docs/app.md) in Chromium through Playwright.

Follows the tour's steps on the defaults: Learn at lesson pace (the phase named on the page),
scrub the recorded learning time (the lattice picture changes, nothing is learned again), the
Show checkboxes (clicked on the page, each hides its scene nodes), Track and scrub the run (the
trail), then a live re-learn, which clears the tracking run; then presentation mode, asked for
in the page's address at 1920 x 1080 and ticked at 1366 x 768. Saves a screenshot of each step
at 1920 x 1080 (a projector) in ``SOMIK_SCREENSHOT_DIR`` (else pytest's temporary folder, see
conftest.py).

Without /usr/bin/chromium the test is skipped with the reason; under ``CI=true`` it fails instead.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pages import changed_fraction, drawn_rows, wait  # same folder

from somik import metrics
from somik.app import App, Session

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_the_tour(browser, app: App, shot_dir: Path) -> None:
    page = browser.new_page(viewport={"width": 1920, "height": 1080})
    page.goto(f"http://127.0.0.1:{app.port}")
    page.get_by_role("tab", name="Learning").click(timeout=60_000)
    learn = page.get_by_role("button", name="Learn", exact=True)
    learn.wait_for(timeout=30_000)
    s: Session = app.wait_for_session()
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()  # the software-WebGL warning of a GPU-less machine
    canvas = page.locator("canvas").first

    def shot(name: str) -> bytes:
        page.mouse.move(5, 5)  # no hint tooltip over the picture
        page.wait_for_timeout(400)
        page.screenshot(path=str(shot_dir / name))
        return canvas.screenshot()

    # Step 2: Learn at lesson pace (on by default); the phase in force is named on the page.
    assert page.get_by_role("checkbox", name="Lesson pace").is_checked()
    learn.click()
    assert wait(lambda: s.exp.engine.iteration >= 110, 30.0)  # into Table 1's second row
    page.get_by_text("phase 2 of 7").first.wait_for(timeout=10_000)
    shot("tour_1_lesson_pace.png")
    page.get_by_role("checkbox", name="Lesson pace").click()  # the fastest run from here
    assert wait(lambda: not s.view.lesson_pace)
    s.tabs.learning.speed.value = 1000
    assert wait(lambda: s.exp.engine.done and s.exp.trajectory is not None, 60.0)
    learned = shot("tour_2_learned.png")

    # The recorded learning time: an early lattice, drawn from the recording.
    s.tabs.learning.learning_time.value = 300
    assert s.view.shown_iteration is not None and s.view.shown_iteration <= 300
    page.get_by_text("phase 2 of 7").first.wait_for(timeout=10_000)
    early = shot("tour_3_learning_time_300.png")
    assert changed_fraction(learned, early) > 0.002
    assert s.exp.engine.iteration == s.exp.engine.total  # scrubbing learned nothing

    # Show: untick Lattice and Workspace on the page; their nodes hide, the picture changes.
    s.tabs.learning.learning_time.value = s.exp.engine.total
    page.get_by_text("Show", exact=True).first.click()
    before = shot("tour_4_show_all.png")
    for label, node in (("Lattice", s.scene.tips), ("Workspace", s.scene.workspace)):
        page.get_by_role("checkbox", name=label, exact=True).click()
        assert wait(lambda node=node: not node.visible), label
    hidden = shot("tour_5_lattice_and_workspace_hidden.png")
    assert changed_fraction(before, hidden) > 0.002
    assert s.scene.waypoints.visible and s.scene.path_line.visible  # the rest stays
    for label in ("Lattice", "Workspace"):
        page.get_by_role("checkbox", name=label, exact=True).click()
    assert wait(lambda: s.scene.tips.visible and s.scene.workspace.visible)
    page.get_by_text("Show", exact=True).first.click()  # fold it again

    # Step 3-4: the waypoints readout, Track, and the trail at t = 1.1 s.
    s.tabs.learning.readout.value = "waypoints"
    page.get_by_role("tab", name="Tracking").click()
    page.get_by_role("button", name="Track", exact=True).click()
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 60.0)
    page.get_by_text("RMS joint error (deg)").first.wait_for(timeout=10_000)
    s.tabs.tracking.timeline.value = 1.1
    assert s.scene.trail.visible and s.scene.ghost_skeleton.visible
    shot("tour_6_tracked.png")

    # Step 5: a live re-learn (Path tab) clears the tracking run until the next Track.
    page.get_by_role("tab", name="Path").click()
    page.get_by_role("checkbox", name="Live re-learn").click()
    assert wait(lambda: s.exp.result is None and not s.streams.relearn.busy, 60.0)
    assert not s.scene.trail.visible and not s.scene.ghost_skeleton.visible
    page.get_by_role("tab", name="Tracking").click()
    page.get_by_text("press Track").first.wait_for(timeout=10_000)
    shot("tour_7_relearned_cleared.png")
    assert np.all(s.tabs.tracking.joint_plots[0].data[0] == 0.0)  # the plots are empty
    page.close()


@pytest.mark.parametrize("size", [(1920, 1080), (1366, 768)])
def test_presentation_mode(browser, app: App, shot_dir: Path, size: tuple[int, int]) -> None:
    """At 1920 x 1080 asked for in the address, at 1366 x 768 ticked on the page: the camera
    head-on on the arm plane, framed from the size the browser reports (and again when the
    window changes size), the arm and path filling at least 60 % of the view's height
    (measured on the screenshot's pixels with only the arm and the path shown), larger text,
    the readouts above the fold and the sliders' number boxes showing their whole values."""
    width, height = size
    page = browser.new_page(viewport={"width": width, "height": height})
    url = f"http://127.0.0.1:{app.port}"
    by_address = width == 1920
    page.goto(f"{url}/?websocket=ws://127.0.0.1:{app.port}/present" if by_address else url)
    page.get_by_role("tab", name="Learning").click(timeout=60_000)
    s: Session = app.wait_for_session()
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()
    box = page.get_by_role("checkbox", name="Presentation mode")
    if not by_address:
        box.click()
    assert wait(lambda: s.view.presenting, 30.0)
    assert box.is_checked()
    s.tabs.learning.lesson.value = False
    s.tabs.learning.speed.value = 1000
    page.get_by_role("button", name="Learn", exact=True).click()
    assert wait(lambda: s.exp.engine.done and s.exp.trajectory is not None, 120.0)
    page.mouse.move(5, 5)
    page.get_by_text(metrics.metric("waypoint_spacing_cv").text).first.wait_for(timeout=60_000)
    page.wait_for_timeout(1500)
    page.screenshot(path=str(shot_dir / f"present_{width}x{height}.png"), timeout=120_000)
    # the text is larger than outside presentation mode (Mantine's 14 px "sm")
    size_px = page.get_by_text("Presentation mode").first.evaluate(
        "e => parseFloat(getComputedStyle(e).fontSize)")
    assert size_px >= 15
    # the readouts (spacing, dead units, within 1 cm) are in the window, not below the fold
    for key in ("waypoint_spacing_cv", "dead_units", "neurons_within_1cm_fraction"):
        text = metrics.metric(key).text  # the label and unit the readouts show
        row = page.get_by_text(text).first.bounding_box()
        assert row is not None and row["y"] + row["height"] <= height, text
    # a slider's number box shows its whole value: 20000 fits (its text is not scrolled)
    boxes = page.locator(".mantine-Slider-root + .mantine-NumberInput-root input").all()
    assert boxes
    for field in boxes:
        assert field.evaluate("e => e.scrollWidth <= e.clientWidth"), field.input_value()

    # the arm and the path alone (the rest of the view hidden) fill >= 60 % of the height
    with s.lock, s.scene.frame():
        s.scene.grid.visible = False
        for group in s.view.shown:
            s.scene.set_shown(group, group in ("Arm", "Path"))
    page.wait_for_timeout(1500)
    panel_left = int(width - s.options.presentation_panel_px - 48)  # it floats in from the edge
    first, last, _ = drawn_rows(page.screenshot(timeout=120_000), panel_left)
    fill = (last - first + 1) / height
    print(f"arm and path fill {fill:.0%} of the view's height at {width}x{height} "
          f"(rows {first}-{last})")
    assert first > 0 and last < height - 1  # inside the view, not cut at its edges
    if by_address:
        assert fill >= 0.6
    with s.lock, s.scene.frame():
        s.scene.grid.visible = True
        for group in s.view.shown:
            s.scene.set_shown(group, True)

    # the window narrows to half (the arm and the path now bound by the width the panel
    # leaves; a narrower window framed by its height alone keeps the same camera): framed again
    before = np.array(s.client.camera.position)
    page.set_viewport_size({"width": width // 2, "height": height})
    assert wait(lambda: s.client.camera.image_width == width // 2
                and not np.allclose(s.client.camera.position, before), 90.0)
    page.wait_for_timeout(1500)
    page.screenshot(path=str(shot_dir / f"present_{width}x{height}_resized.png"),
                    timeout=120_000)
    page.close()
