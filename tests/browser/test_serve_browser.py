"""The app as a user starts it, ``somik serve`` (its default: one worker process per core, the
page and websockets passed through the listening process), in a real browser: two tabs each
stream their lattice, on different workers where there are two; a config file uploaded through
the page's file picker reaches the tab's session (its Rows field shows the file's value).

Without /usr/bin/chromium the test is skipped with the reason; under ``CI=true`` it fails instead.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest
from pages import changed_fraction, wait

from somik.config import usable_cores

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def tabs_on(worker: psutil.Process) -> int:
    """Open connections a worker process serves."""
    ports = {c.laddr.port for c in worker.net_connections("tcp")
             if c.status == psutil.CONN_LISTEN}
    return sum(1 for c in worker.net_connections("tcp")
               if c.status == psutil.CONN_ESTABLISHED and c.laddr.port in ports)


def test_the_default_serve_streams_to_two_tabs_and_takes_an_upload(
    browser, shot_dir: Path, tmp_path: Path
) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "somik", "serve", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")),
                     daemon=True).start()
    try:
        workers = usable_cores()  # the default
        ready = "worker processes ready" if workers > 1 else "serving at"
        assert wait(lambda: ready in "".join(lines), 120.0), "".join(lines)
        port = int(re.search(r"serving at http://[^:]+:(\d+)", "".join(lines)).group(1))
        pages, frames = [], []
        for _ in range(2):
            page = browser.new_page(viewport={"width": 800, "height": 560})
            arrived: list[float] = []
            page.on("websocket", lambda ws, a=arrived: ws.on(
                "framereceived", lambda _: a.append(time.perf_counter())))
            page.goto(f"http://127.0.0.1:{port}")
            page.get_by_role("tab", name="Learning").click(timeout=60_000)
            page.get_by_role("button", name="Learn", exact=True).wait_for(timeout=60_000)
            page.get_by_label("Lesson pace").uncheck()  # 50 iterations a frame, 400 frames
            pages.append(page)
            frames.append(arrived)
        if workers > 1:
            children = psutil.Process(proc.pid).children()
            # each tab's websocket on its own worker (the page's files came over short-lived
            # connections that have closed)
            assert wait(lambda: sorted(tabs_on(w) for w in children)[-2:] == [1, 1]
                        and sum(tabs_on(w) for w in children) == 2, 30.0)
        canvases = [page.locator("canvas").first for page in pages]
        before = [canvas.screenshot() for canvas in canvases]
        t0 = time.perf_counter()
        for page in pages:
            page.get_by_role("button", name="Learn", exact=True).click()

        def streamed() -> bool:
            pages[0].wait_for_timeout(50)  # Playwright reports the frames while it runs
            return all(sum(t > t0 for t in a) >= 20 for a in frames)

        assert wait(streamed, 60.0), [sum(t > t0 for t in a) for a in frames]
        for canvas, old in zip(canvases, before, strict=True):
            assert changed_fraction(old, canvas.screenshot()) > 0.001  # the lattice moved

        page = pages[1]  # a config file through the page's own file picker
        config = tmp_path / "small.toml"
        config.write_text("[learning]\nrows = 4\ncols = 3\n")
        page.get_by_role("tab", name="Export").click()
        with page.expect_file_chooser() as chooser:
            page.get_by_text("Load config", exact=True).click()
        chooser.value.set_files(str(config))
        page.get_by_role("tab", name="Learning").click()
        rows = page.get_by_label("Rows", exact=True)
        assert wait(lambda: rows.input_value() == "4", 30.0), rows.input_value()
        for close in page.locator(".mantine-Notification-closeButton").all():
            close.click()
        page.wait_for_timeout(800)
        shot = shot_dir / "serve_workers.png"
        page.screenshot(path=str(shot))
        assert shot.stat().st_size > 10_000
        for page in pages:
            page.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
