"""Compare in Chromium through Playwright: the paper's schedule beside ``unsuitable``, learned
(the waypoints readout, as the paper's Fig. 6) and tracked, at 1920 x 1080 (a projector).

On the page: the Compare tab, Compare ticked (the camera turns to both runs), Lesson pace off,
Learn both; the two lattices stand side by side, each labelled, and the table marks the
better; Track both and the time scrubbed: both arms and both trails; then overlaid. Saves
``compare_1_learned.png``, ``compare_2_tracked.png``, ``compare_3_overlaid.png`` and the
Tracking tab's ``compare_4_tracking_table.png``, ``compare_5_tracking_plots.png`` and
``compare_6_tracking_errors.png`` (both runs' metrics, joint plots and tip errors) in
``SOMIK_SCREENSHOT_DIR`` (else pytest's temporary folder, see conftest.py).

Without /usr/bin/chromium the test is skipped with the reason; under ``CI=true`` it fails instead.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pages import changed_fraction, pixels, wait  # same folder

from somik.app import App, Session
from somik.app.compare_scene import FIRST_COLOR, SECOND_COLOR

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_paper_beside_unsuitable_learned_and_tracked(browser, app: App, shot_dir: Path) -> None:
    page = browser.new_page(viewport={"width": 1920, "height": 1080})
    page.goto(f"http://127.0.0.1:{app.port}")
    page.get_by_role("tab", name="Compare", exact=True).click(timeout=120_000)
    s: Session = app.wait_for_session()
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()  # the software-WebGL warning of a GPU-less machine

    def shot(name: str) -> bytes:
        page.mouse.move(5, 5)  # no hint tooltip over the picture
        page.wait_for_timeout(600)
        return page.screenshot(path=str(shot_dir / name))

    before = shot("compare_0_off.png")
    page.get_by_role("checkbox", name="Compare", exact=True).click()
    assert wait(lambda: s.companion is not None, 30.0)
    s.tabs.learning.readout.value = "waypoints"  # the paper's Fig. 6: every neuron a waypoint
    s.tabs.learning.lesson.value = False
    s.tabs.learning.speed.value = 1000
    page.get_by_role("button", name="Learn both").click()
    second = s.companion.second
    assert wait(lambda: s.exp.engine.done and second.engine.done
                and second.trajectory is not None, 120.0)
    page.get_by_text("② unsuitable").first.wait_for(timeout=20_000)
    page.get_by_text("✓").first.wait_for(timeout=20_000)
    learned = shot("compare_1_learned.png")
    assert changed_fraction(before, learned) > 0.01  # the second run appeared

    s.tabs.tracking.fields["duration_s"].value = 2.0
    page.get_by_role("button", name="Track both").click()
    assert wait(lambda: s.exp.result is not None and second.result is not None, 120.0)
    page.get_by_text("RMS joint error").first.wait_for(timeout=20_000)
    s.tabs.tracking.timeline.value = 1.1
    assert wait(lambda: s.scene.trail.visible and s.companion.scene.trail.visible)
    tracked = shot("compare_2_tracked.png")
    assert changed_fraction(learned, tracked) > 0.002

    s.tabs.compare.placement.value = "overlaid"
    overlaid = shot("compare_3_overlaid.png")
    assert changed_fraction(tracked, overlaid) > 0.002  # the second arm moved over the first

    # The Tracking tab: both runs' metrics in two columns and both runs' joint plots.
    s.tabs.compare.placement.value = "side by side"  # both arms in view beside the plots
    # the click is done at once; waiting after it for navigations (there are none) outlasted
    # 30 s twice in three runs on a loaded machine's software WebGL
    page.get_by_role("tab", name="Tracking").click(no_wait_after=True)
    assert wait(lambda: s.tabs.tracking.both.shown)
    page.get_by_text("Plots of both runs").first.wait_for(timeout=20_000)
    page.get_by_text("② unsuitable").first.wait_for(timeout=20_000)
    page.get_by_text("RMS joint error (deg)").first.wait_for(timeout=20_000)
    table = shot("compare_4_tracking_table.png")
    assert not s.tabs.tracking.plots.visible  # the one-run plots give way to both runs'
    folder = page.get_by_text("Plots of both runs").first
    folder.evaluate("e => e.scrollIntoView({block: 'start'})")
    plots = shot("compare_5_tracking_plots.png")
    page.get_by_text("Tracking error of both runs").first.scroll_into_view_if_needed()
    errors = shot("compare_6_tracking_errors.png")
    assert orange_fraction(errors) > 1e-4
    assert orange_fraction(plots) > 2 * orange_fraction(table) + 1e-4  # run 2's curves
    assert blue_fraction(plots) > 1e-4  # and run 1's
    page.close()


PANEL_PX = 420
"""The right edge of the page the control panel covers at 1920 px (the 3D view, whose lattices
are blue and orange too, left of it)."""


def colour_fraction(png: bytes, rgb: tuple[int, int, int]) -> float:
    """Share of the control panel's pixels within 40 levels of ``rgb`` in every channel."""
    panel = pixels(png)[:, -PANEL_PX:]
    return float(np.mean(np.abs(panel - np.array(rgb)).max(axis=-1) < 40))


def orange_fraction(png: bytes) -> float:
    """Run 2's plot colour in the control panel."""
    return colour_fraction(png, SECOND_COLOR)


def blue_fraction(png: bytes) -> float:
    """Run 1's plot colour in the control panel."""
    return colour_fraction(png, FIRST_COLOR)
