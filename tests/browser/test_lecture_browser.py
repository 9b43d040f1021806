"""``somik serve --lecture`` in a real browser: a lecturer's tab and two class tabs on the
default server (a worker process per core, the lecture carried between them). The lecturer
learns, pauses and tracks; both class tabs show the same status (iteration) and schedule phase,
read-only; one class tab unticks Follow, becomes a session of its own at the lecture's
iteration, and changes its path without touching the lecturer's.

Without /usr/bin/chromium the test is skipped with the reason; under ``CI=true`` it fails instead.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from pathlib import Path
from urllib.parse import unquote

import pytest
from pages import wait

pytestmark = [pytest.mark.browser, pytest.mark.slow]

STATUS = re.compile(r"^somik: ")
PHASE = re.compile(r"phase \d+ of \d+:")
SLOW_MS = 240_000
"""Longest wait for one action on a page (Chromium draws three pages in software here)."""


def text_of(page, pattern: re.Pattern[str]) -> str:
    """The text of the (first visible) paragraph matching ``pattern``, '' if none."""
    found = page.get_by_text(pattern)
    return found.first.inner_text() if found.count() else ""


def test_a_class_follows_the_lecturer_and_one_student_goes_their_own_way(
    browser, shot_dir: Path
) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "somik", "serve", "--lecture", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")),
                     daemon=True).start()
    try:
        assert wait(lambda: "the class's link" in "".join(lines), 120.0), "".join(lines)
        out = "".join(lines)
        lecturer_url = re.search(r"lecturer's link.*?: (http\S+)", out).group(1)
        class_url = re.search(r"class's link.*?: (http\S+)", out).group(1)
        size = {"width": 900, "height": 640}
        lecturer = browser.new_page(viewport=size)
        students = [browser.new_page(viewport=size) for _ in range(2)]
        for page, url in ((lecturer, lecturer_url), (students[0], class_url),
                          (students[1], class_url)):
            page.set_default_timeout(SLOW_MS)  # three pages drawn in software, a shared machine
            page.goto(url)
        for page in (lecturer, *students):
            page.get_by_role("tab", name="Learning").click()
            page.get_by_role("button", name="Learn", exact=True).wait_for()
        for page in students:  # read-only: the lecture's buttons are disabled there
            assert page.get_by_role("button", name="Learn", exact=True).is_disabled()
            assert page.get_by_label("Follow").is_checked()
        assert wait(lambda: "2 follow" in lecturer.inner_text("body"), 240.0)

        lecturer.get_by_label("Lesson pace").uncheck()
        lecturer.get_by_role("button", name="Learn", exact=True).click()
        assert wait(lambda: "not learned yet" not in text_of(lecturer, STATUS), 240.0)
        lecturer.get_by_role("button", name="Pause", exact=True).click()
        assert wait(lambda: re.search(r"paused at iteration|learned: ",
                                      text_of(lecturer, STATUS)), 240.0), text_of(lecturer, STATUS)
        status, phase = text_of(lecturer, STATUS), text_of(lecturer, PHASE)
        assert phase
        for page in students:  # the same iteration and phase
            assert wait(lambda p=page: text_of(p, STATUS) == status
                        and text_of(p, PHASE) == phase, 240.0), (text_of(page, STATUS), status)
        iteration = re.search(r"(\d+) (of|iterations)", status).group(1)

        lecturer.get_by_role("tab", name="Tracking").click()
        lecturer.get_by_role("button", name="Track", exact=True).click()
        assert wait(lambda: "tracked (" in text_of(lecturer, STATUS), 240.0)
        tracked = text_of(lecturer, STATUS)
        for page in students:
            page.get_by_role("tab", name="Tracking").click()
            assert wait(lambda p=page: text_of(p, STATUS) == tracked, 240.0)
        lecturer.screenshot(path=str(shot_dir / "lecture-lecturer.png"))
        students[0].screenshot(path=str(shot_dir / "lecture-follower.png"))

        own = students[1]  # unfollows: a session of its own from the lecture's lattice
        # one click from the page itself: Playwright would retry a click whose page went away,
        # on the new page's Follow box (which follows again)
        own.get_by_label("Follow").evaluate("box => box.click()")
        # page.url is updated only while Playwright is called (a sleeping wait never sees it)
        own.wait_for_url(lambda url: unquote(url).endswith("/own"), timeout=SLOW_MS)
        own.get_by_role("tab", name="Learning").click()
        learn = own.get_by_role("button", name="Learn", exact=True)
        assert wait(lambda: learn.is_enabled(), 240.0)
        assert wait(lambda: re.search(rf"\b{iteration} (of|iterations)", text_of(own, STATUS)),
                    240.0), text_of(own, STATUS)
        assert not own.get_by_label("Follow").is_checked()
        own.get_by_role("tab", name="Path").click()
        phi_end = own.get_by_label("φ end (°)")
        lecture_phi = phi_end.input_value()
        phi_end.fill(str(float(lecture_phi) - 20.0))
        phi_end.press("Enter")
        assert wait(lambda: "not learned yet" in text_of(own, STATUS), 240.0), \
            text_of(own, STATUS)
        own.screenshot(path=str(shot_dir / "lecture-own-session.png"))
        # the lecturer's path and status are as they were, and the other student still sees them
        lecturer.get_by_role("tab", name="Path").click()
        students[0].get_by_role("tab", name="Path").click()
        for page in (lecturer, students[0]):
            assert page.get_by_label("φ end (°)").input_value() == lecture_phi
            assert text_of(page, STATUS) == tracked
        assert wait(lambda: "1 follows" in lecturer.inner_text("body"), 240.0)
        for page in (lecturer, *students):
            page.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
