"""Compare in Chromium through Playwright: the paper's schedule beside ``unsuitable``, learned
(the waypoints readout, as the paper's Fig. 6) and tracked, at 1920 x 1080 (a projector).

On the page: the Compare tab, Compare ticked (the camera turns to both runs), Lesson pace off,
Learn both; the two lattices stand side by side, each labelled, and the table marks the
better; Track both and the time scrubbed: both arms and both trails; then overlaid. Saves
``compare_1_learned.png``, ``compare_2_tracked.png`` and ``compare_3_overlaid.png`` in
``SOMIK_SCREENSHOT_DIR`` (else pytest's temporary folder, see conftest.py).

Without /usr/bin/chromium the test is skipped with the reason; under ``CI=true`` it fails instead.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from pages import changed_fraction, wait  # same folder

from somik.app import App, Session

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
    page.close()
