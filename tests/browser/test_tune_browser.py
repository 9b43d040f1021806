"""The Tune panel in a real browser (Debian's Chromium through Playwright): Start in the page
runs a search whose Pareto front plot and table appear, Confirm on fresh seeds shows each
candidate's verdicts in words, and Use fills the schedule editor with the chosen front point
(the confirmed winner, when there is one).

Without /usr/bin/chromium the test is skipped with the reason; under ``CI=true`` it fails."""

from __future__ import annotations

from pathlib import Path

import pytest
from pages import wait  # same folder

from somik.app import App, Session
from somik.config import LearningConfig, SomikConfig

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_start_in_the_page_shows_the_front_and_use_loads_a_point(
    browser, tmp_path: Path
) -> None:
    app = App(SomikConfig(learning=LearningConfig(rows=6, cols=6, iterations=2000)),
              host="127.0.0.1", port=0)
    try:
        page = browser.new_page(viewport={"width": 960, "height": 640})
        page.goto(f"http://127.0.0.1:{app.port}")
        page.get_by_role("tab", name="Learning").click(timeout=90_000)  # a loaded machine
        session: Session = app.wait_for_session()
        panel = session.tabs.learning.tune
        page.get_by_text("Tune", exact=True).click()  # open the folder
        start = page.get_by_role("button", name="Start", exact=True)
        start.wait_for(timeout=30_000)
        panel.trials.value = 12.0
        panel.seeds.value = 3.0
        start.click()
        assert wait(lambda: panel.running, 30.0)
        assert wait(lambda: not panel.running, 120.0)
        page.get_by_text("Table 1 (trial 0)").first.wait_for(timeout=10_000)
        page.get_by_text("search finished: 12 trials", exact=False).wait_for(timeout=10_000)
        assert page.locator(".uplot").count() >= 2  # the error plot and the front plot
        page.get_by_role("button", name="Confirm on fresh seeds", exact=True).click()
        assert wait(lambda: panel.running, 30.0)
        assert wait(lambda: not panel.running and panel.outcome is not None, 120.0)
        outcome = panel.outcome
        if outcome.confirmations:
            page.get_by_text("On 20 fresh seeds", exact=False).first.wait_for(timeout=10_000)
            page.get_by_text(f"trial {outcome.confirmations[0].point.number}: ",
                             exact=False).first.wait_for(timeout=10_000)
        else:
            page.get_by_text("No point of the front qualifies",
                             exact=False).first.wait_for(timeout=10_000)
        winner = outcome.winner
        page.get_by_role("button", name="Use", exact=True).click()
        assert wait(lambda: session.exp.config.learning.schedule
                    == panel.chosen().learning.schedule)
        if winner is not None:
            assert panel.chosen().number == winner.point.number
            assert session.exp.config.learning.schedule == winner.point.learning.schedule
        for close in page.locator(".mantine-Notification-closeButton").all():
            close.click()
        page.set_viewport_size({"width": 1400, "height": 1000})
        page.wait_for_timeout(800)
        page.screenshot(path=str(tmp_path / "tune.png"), full_page=True)
        assert (tmp_path / "tune.png").stat().st_size > 10_000
        print(tmp_path / "tune.png")
        page.close()
    finally:
        app.stop()
