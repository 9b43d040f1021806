"""The Tune panel of the Learning tab: a real server on port 0, a real websocket client per tab
(:class:`somik.app.probe.Probe`) pressing Start, Stop and Use best; Stop and a closed tab end
the search."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import pytest

from somik.app import App
from somik.app.probe import open_tab, wait_until
from somik.config import LearningConfig, SomikConfig


def wait(predicate: Callable[[], bool], timeout: float = 60.0) -> bool:
    return wait_until(predicate, timeout)


@pytest.fixture(scope="module")
def app_config() -> SomikConfig:
    return SomikConfig(learning=LearningConfig(rows=5, cols=5, iterations=2000))


def test_a_search_shows_its_trials_and_use_best_loads_the_schedule(app: App) -> None:
    probe, session = open_tab(app, timeout=60.0)
    panel = session.tabs.learning.tune
    try:
        probe.set_value("Trials", 4.0)
        probe.set_value("Seeds", 1.0)
        assert wait(lambda: panel.trials.value == 4.0 and panel.seeds.value == 1.0)
        probe.click("Start")
        assert wait(lambda: panel.running)
        assert wait(lambda: not panel.running)
        trial, value, best = panel.plot.data
        assert list(trial) == [0.0, 1.0, 2.0, 3.0]
        np.testing.assert_array_equal(best, np.minimum.accumulate(value))
        assert panel.best is not None and panel.best.value == best[-1]
        assert "search finished: 4 trials" in panel.info.content
        assert "| phase | until (iteration) | N | α |" in panel.table.content
        assert not panel.use_best.disabled
        assert session.exp.config.learning.schedule != panel.best.learning.schedule
        probe.click("Use best")
        tuned = [(float(p.until), p.radius, p.alpha) for p in panel.best.learning.schedule]

        def editor_rows() -> list[tuple[float, ...]]:
            return [tuple(h.value) for h in session.tabs.learning._schedule_rows]

        assert wait(lambda: editor_rows() == tuned)  # the schedule editor shows it
        assert session.exp.config.learning.schedule == panel.best.learning.schedule
        assert session.tabs.learning.preset.value == "custom"
        assert "tuned schedule of trial" in session.status_text()
    finally:
        probe.close()


def test_stop_ends_the_search_within_one_trial(app: App) -> None:
    probe, session = open_tab(app, timeout=60.0)
    panel = session.tabs.learning.tune
    try:
        probe.set_value("Trials", 1000.0)
        assert wait(lambda: panel.trials.value == 1000.0)
        probe.click("Start")
        assert wait(lambda: len(panel.plot.data[0]) >= 2)
        probe.click("Stop")
        assert wait(lambda: not panel.running)
        stopped_at = len(panel.plot.data[0])
        assert stopped_at < 1000
        assert "search stopped" in panel.info.content
        time.sleep(0.3)
        assert len(panel.plot.data[0]) == stopped_at  # nothing ran after the stop
    finally:
        probe.close()


def test_a_closed_tab_ends_its_search(app: App) -> None:
    probe, session = open_tab(app, timeout=60.0)
    panel = session.tabs.learning.tune
    probe.set_value("Trials", 1000.0)
    assert wait(lambda: panel.trials.value == 1000.0)
    probe.click("Start")
    assert wait(lambda: len(panel.plot.data[0]) >= 1)
    probe.close()
    assert wait(lambda: session.closed and not panel.job.alive)
    assert len(panel.plot.data[0]) < 1000


def test_bad_trials_is_a_notification_and_nothing_runs(app: App) -> None:
    probe, session = open_tab(app, timeout=60.0)
    panel = session.tabs.learning.tune
    try:
        probe.set_value("Trials", 0.5)
        assert wait(lambda: panel.trials.value == 0.5)
        probe.click("Start")
        assert wait(lambda: any(t == "Tune" for t, _ in probe.notifications))
        body = next(b for t, b in probe.notifications if t == "Tune")
        assert "trials must be an integer" in body
        assert not panel.running and panel.best is None
    finally:
        probe.close()


def test_a_fractional_n_is_explained_and_a_whole_one_needs_nothing() -> None:
    import dataclasses

    from somik.app.tabs.tune import fractional_n_note
    from somik.config import LearningConfig, Phase

    learning = LearningConfig()
    assert fractional_n_note(learning) == ""  # Table 1: whole numbers
    tuned = dataclasses.replace(learning, schedule=(Phase(100, 14.59, 0.3), Phase(200, 0.0, 0.1)),
                                iterations=200)
    note = fractional_n_note(tuned)
    assert "neighbourhood_n = width" in note and "N = 14.59 as 14" in note
    gaussian = dataclasses.replace(tuned, neighbourhood="gaussian")
    assert "as it is" in fractional_n_note(gaussian)
