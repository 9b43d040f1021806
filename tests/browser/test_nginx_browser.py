"""A real browser through nginx (docs/deploy.md's block, :class:`services.Classroom`) in front of
two ``somik serve``: the page loads through the proxy, says which server it runs on, and its
lattice streams over the websocket nginx upgrades (the canvas changes).

Without /usr/bin/chromium, nginx or somik's servers the test is skipped with the reason; under
``CI=true`` it fails instead.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest
from pages import changed_fraction, wait

from services import Classroom

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_a_browser_tab_through_nginx_streams_its_lattice(browser, shot_dir: Path) -> None:
    room = Classroom("--workers", "1")
    try:
        page = browser.new_page(viewport={"width": 800, "height": 560})
        arrived: list[float] = []
        page.on("websocket", lambda ws: ws.on(
            "framereceived", lambda _: arrived.append(time.perf_counter())))
        page.goto(f"http://127.0.0.1:{room.port}")
        place = page.get_by_text(re.compile(r"Server 127\.0\.0\.1:\d+ \(machine "))
        place.wait_for(timeout=60_000)
        port = int(re.search(r"127\.0\.0\.1:(\d+)", place.inner_text()).group(1))
        assert port in [s.port for s in room.servers]  # one of the two, not nginx's own
        page.get_by_role("tab", name="Learning").click(timeout=60_000)
        page.get_by_role("button", name="Learn", exact=True).wait_for(timeout=60_000)
        page.get_by_label("Lesson pace").uncheck()
        canvas = page.locator("canvas").first
        before = canvas.screenshot()
        t0 = time.perf_counter()
        page.get_by_role("button", name="Learn", exact=True).click()

        def streamed() -> bool:
            page.wait_for_timeout(50)  # Playwright reports the frames while it runs
            return sum(t > t0 for t in arrived) >= 20

        assert wait(streamed, 60.0), sum(t > t0 for t in arrived)
        assert changed_fraction(before, canvas.screenshot()) > 0.001  # the lattice moved
        page.screenshot(path=str(shot_dir / "through_nginx.png"))
        page.close()
    finally:
        room.stop()
