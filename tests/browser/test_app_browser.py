"""The app in a real browser: Debian's Chromium through Playwright, against a real server.

Opens the page, clicks Learn and sees the lattice stream (websocket frames arriving at the
browser, the 3D canvas changing), clicks Track and Play and sees the arm move, and saves
``screenshot.png`` from the real app (``SOMIK_SCREENSHOT_DIR=assets`` makes the README's
picture, see conftest.py).

Without /usr/bin/chromium the test is skipped with the reason; under ``CI=true`` it fails instead.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from pages import changed_fraction, wait  # same folder

from somik.app import App, Session

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_learn_streams_and_track_play_moves_the_arm(browser, app: App, shot_dir: Path) -> None:
    # a small window while streaming (software WebGL renders every pixel on the CPU), the
    # README's size for its picture at the end
    page = browser.new_page(viewport={"width": 960, "height": 640})
    frames: list[float] = []
    page.on(
        "websocket",
        lambda ws: ws.on("framereceived", lambda _: frames.append(time.perf_counter())),
    )
    page.goto(f"http://127.0.0.1:{app.port}")
    page.get_by_role("tab", name="Learning").click(timeout=30_000)
    learn = page.get_by_role("button", name="Learn", exact=True)
    learn.wait_for(timeout=30_000)
    session: Session = app.wait_for_session()
    canvas = page.locator("canvas").first

    # Learn: the lattice streams to the browser and the picture changes.
    session.tabs.learning.lesson.value = False  # stream at Iterations per frame
    session.tabs.learning.speed.value = 40  # 500 frames for the paper's 2x10^4 iterations
    before = canvas.screenshot()
    t0 = time.perf_counter()
    learn.click()
    assert wait(lambda: session.exp.engine.iteration >= 2000)
    page.wait_for_timeout(300)
    during = canvas.screenshot()
    arrived = sum(1 for t in frames if t > t0)
    elapsed = time.perf_counter() - t0
    assert arrived >= 10, f"{arrived} websocket frames in {elapsed:.1f} s"
    assert changed_fraction(before, during) > 0.001
    assert session.scene.frames > 10
    session.tabs.learning.speed.value = 1000  # then run to the end: the trajectory appears
    assert wait(lambda: session.exp.engine.done, 60.0)
    assert wait(lambda: session.exp.trajectory is not None and not session.streams.learner.running)

    # Track and Play: the arm moves along the learned path.
    page.get_by_role("tab", name="Tracking").click()
    page.get_by_role("button", name="Track", exact=True).click()
    assert wait(lambda: session.exp.result is not None and not session.streams.tracker.busy, 60.0)
    page.get_by_text("metric").first.wait_for(timeout=10_000)
    session.tabs.tracking.play_speed.value = "0.5x"  # slow enough to catch it moving
    session.tabs.tracking.loop.value = True  # keeps playing until Pause
    elbow = session.scene.arm.frames[2]
    pose_before = np.array(elbow.wxyz)
    still = canvas.screenshot()
    page.get_by_role("button", name="Play", exact=True).click()
    page.get_by_role("button", name="Pause", exact=True).first.wait_for(timeout=10_000)
    assert wait(lambda: session.view.play_t > 0.6)
    moving = canvas.screenshot()
    assert not np.allclose(elbow.wxyz, pose_before)
    assert changed_fraction(still, moving) > 0.001

    page.get_by_role("button", name="Pause", exact=True).first.click()  # Play's other face
    assert wait(lambda: not session.streams.player.running)

    # The README's picture: the learned lattice and path, the arm mid-way, the tracking plots.
    session.tabs.tracking.timeline.value = 1.1  # scrub: the arm, its reference ghost and the trail
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()  # the software-WebGL warning of a GPU-less machine
    page.set_viewport_size({"width": 1400, "height": 900})
    page.wait_for_timeout(800)
    shot = shot_dir / "screenshot.png"
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 10_000
    page.close()
    assert wait(lambda: session.closed, 10.0)  # closing the tab ends its session


def test_recorded_html_replay_plays_offline(browser, app: App, tmp_path: Path) -> None:
    from somik.app.probe import Probe

    before = set(app.sessions)
    probe = Probe(f"ws://127.0.0.1:{app.port}")
    assert wait(lambda: set(app.sessions) - before)
    session = app.sessions[max(set(app.sessions) - before)]
    files: dict[str, bytes] = {}
    session.client.send_file_download = lambda name, content, *a, **k: files.update(
        {name: content}
    )
    session.tabs.learning.iterations.value = 2000
    session.tabs.learning.lesson.value = False
    session.tabs.learning.speed.value = 50
    session.tabs.export.record.value = True  # start recording
    session.tabs.learning.learn.value = True
    assert wait(lambda: session.exp.engine.done and not session.streams.learner.running)
    session.tabs.export.record.value = True  # stop: the replay is downloaded
    replay = tmp_path / "somik-replay.html"
    replay.write_bytes(files["somik-replay.html"])
    probe.close()

    page = browser.new_page(viewport={"width": 900, "height": 600})

    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    # (Playwright delivers events only inside its calls: wait with expect_*, not time.sleep)
    with page.expect_console_message(
        lambda m: "Embedded data loaded" in m.text, timeout=30_000
    ):
        page.goto(replay.as_uri())
    canvas = page.locator("canvas").first
    page.wait_for_timeout(500)
    first = canvas.screenshot()
    page.wait_for_timeout(1500)
    later = canvas.screenshot()
    assert changed_fraction(first, later) > 0.0005  # the lattice moves in the replay
    network = [u for u in requests if u.startswith(("http:", "https:", "ws:", "wss:"))]
    assert network == []  # self-contained: it plays offline
    page.close()
