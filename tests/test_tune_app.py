"""The Tune panel of the Learning tab: a real server on port 0, a real websocket client per tab
(:class:`somik.app.probe.Probe`) pressing Start, Stop and Use on a point of the Pareto front,
and Confirm on fresh seeds (the verdicts in words, Use taking the confirmed winner); Stop and a
closed tab end the search and the confirmation."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
import pytest

from somik.app import App
from somik.app.probe import open_tab, wait_until
from somik.app.tabs.tune import RULE
from somik.config import LearningConfig, SomikConfig


def wait(predicate: Callable[[], bool], timeout: float = 60.0) -> bool:
    return wait_until(predicate, timeout)


def searched(probe, panel, trials: float, seeds: float) -> None:
    """Set Trials and Seeds in the tab, press Start and wait for the search to end."""
    probe.set_value("Trials", trials)
    probe.set_value("Seeds", seeds)
    assert wait(lambda: panel.trials.value == trials and panel.seeds.value == seeds)
    probe.click("Start")
    assert wait(lambda: panel.running)
    assert wait(lambda: not panel.running)


@pytest.fixture(scope="module")
def app_config() -> SomikConfig:
    return SomikConfig(learning=LearningConfig(rows=5, cols=5, iterations=2000))


def test_a_search_plots_its_front_and_use_loads_a_front_point(app: App) -> None:
    probe, session = open_tab(app, timeout=60.0)
    panel = session.tabs.learning.tune
    try:
        searched(probe, panel, 6.0, 2.0)
        front = panel.front
        assert front is not None and front.reference.number == 0
        assert "search finished: 6 trials" in panel.info.content
        assert "shown once 30 trials are judged on every seed" in panel.info.content
        x, trials, on_front, table_1 = panel.plot.data
        assert len(x) == len(front.completed) and np.all(np.diff(x) >= 0)
        low = panel.plot.scales["y"]["range"][0]
        shown = [int(np.sum(s >= low)) for s in (trials, on_front, table_1)]
        assert shown[2] == 1  # Table 1 marked once
        assert shown[1] == len(front.front) - (front.reference in front.front)
        assert sum(shown) == len(front.completed)
        assert "| Table 1 (trial 0) |" in panel.table.content
        assert "N is a whole number" in panel.table.content
        assert not panel.use.disabled
        labels = panel.point.options
        assert len(labels) == len(front.front)
        probe.set_value("Front point", labels[-1])
        assert wait(lambda: panel.point.value == labels[-1])
        chosen = panel.chosen()
        assert chosen is not None and chosen.number == front.front[-1].number
        probe.click("Use")
        tuned = [(float(p.until), p.radius, p.alpha) for p in chosen.learning.schedule]

        def editor_rows() -> list[tuple[float, ...]]:
            return [tuple(h.value) for h in session.tabs.learning._schedule_rows]

        assert wait(lambda: editor_rows() == tuned)  # the schedule editor shows it
        assert session.exp.config.learning.schedule == chosen.learning.schedule
        assert all(float(p.radius).is_integer() for p in chosen.learning.schedule)
        assert f"tuned schedule of trial {chosen.number} loaded" in session.status_text()
        probe.set_value("Plot", panel.pair.options[-1])  # another pair of counts: redrawn
        assert wait(lambda: panel.plot.axes[1]["label"] != "within 1 cm (neurons, higher "
                    "is better)")
    finally:
        probe.close()


def test_stop_ends_the_search_within_one_trial(app: App) -> None:
    probe, session = open_tab(app, timeout=60.0)
    panel = session.tabs.learning.tune
    try:
        probe.set_value("Trials", 1000.0)
        assert wait(lambda: panel.trials.value == 1000.0)
        probe.click("Start")
        assert wait(lambda: panel.front is not None and len(panel.front.points) >= 2)
        probe.click("Stop")
        assert wait(lambda: not panel.running)
        stopped_at = len(panel.front.points)
        assert stopped_at < 1000
        assert "search stopped" in panel.info.content
        time.sleep(0.3)
        assert len(panel.front.points) == stopped_at  # nothing ran after the stop
    finally:
        probe.close()


def test_a_closed_tab_ends_its_search(app: App) -> None:
    probe, session = open_tab(app, timeout=60.0)
    panel = session.tabs.learning.tune
    probe.set_value("Trials", 1000.0)
    assert wait(lambda: panel.trials.value == 1000.0)
    probe.click("Start")
    assert wait(lambda: panel.front is not None)
    probe.close()
    assert wait(lambda: session.closed and not panel.job.alive)
    assert len(panel.front.points) < 1000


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
        assert not panel.running and panel.front is None
    finally:
        probe.close()


def test_tuned_n_is_whole_and_the_folder_says_why() -> None:
    from somik import tune
    from somik.app.tabs.tune import WHOLE_N_NOTE
    from somik.config import TABLE_1

    params = {**tune.REFERENCE_PARAMS, "radius_scale": 0.7295, "alpha_scale": 0.97}
    rows = tune.schedule_of(params, TABLE_1, 20_000)
    assert [p.radius for p in rows] == [15.0, 12.0, 8.0, 5.0, 2.0, 0.0, 0.0]
    assert "whole number" in WHOLE_N_NOTE and "N / 2" in WHOLE_N_NOTE


def test_confirm_on_fresh_seeds_shows_the_verdicts_and_use_takes_the_winner(app: App) -> None:
    probe, session = open_tab(app, timeout=60.0)
    panel = session.tabs.learning.tune
    try:
        assert panel.confirm.disabled and panel.confirmed_config() is None  # no front yet
        searched(probe, panel, 12.0, 3.0)
        front = panel.front
        assert front is not None and not panel.confirm.disabled
        probe.click("Confirm on fresh seeds")
        assert wait(lambda: panel.running)
        assert wait(lambda: not panel.running and panel.outcome is not None, 120.0)
        outcome = panel.outcome
        candidates = front.candidates(RULE, 5)
        assert [c.point.number for c in outcome.confirmations] == [p.number for p in candidates]
        assert outcome.seeds == tuple(range(1000, 1020))  # fresh: the search used 0-2
        text = panel.verdict.content
        if not candidates:
            assert "No point of the front qualifies" in text
            return
        assert "On 20 fresh seeds" in text and "dead units (neurons)" in text  # units
        assert "95 % interval" in text and ("Table 1 stands" in text or "the winner" in text)
        for c in outcome.confirmations:
            assert f"trial {c.point.number}: " in text
        winner = outcome.winner
        if winner is None:
            assert "does not beat Table 1" in text and panel.confirmed_config() is None
            return
        assert f"trial {winner.point.number}: " in text and "**winner**" in text
        assert winner.wins and all(r.verdict != "worse" for r in winner.rows)
        assert wait(lambda: panel.point.value == f"trial {winner.point.number}")
        config = panel.confirmed_config()
        assert config.learning.schedule == winner.point.learning.schedule
        assert config.learning.seed == session.exp.config.learning.seed
        probe.click("Use")
        assert wait(lambda: session.exp.config.learning.schedule
                    == winner.point.learning.schedule)
        probe.set_value("Trials", 2.0)  # a new search forgets the confirmation
        assert wait(lambda: panel.trials.value == 2.0)
        probe.click("Start")
        assert wait(lambda: panel.outcome is None and panel.confirmed_config() is None)
        assert wait(lambda: not panel.running)
    finally:
        probe.close()


def test_stop_and_a_closed_tab_end_the_confirmation(app: App) -> None:
    from somik.app.tabs.tune import TuneFolder

    probe, session = open_tab(app, timeout=60.0)
    panel: TuneFolder = session.tabs.learning.tune
    try:
        searched(probe, panel, 8.0, 2.0)
        assert panel.front is not None
        # a front point that beats Table 1 on every count, by hand: there is a candidate
        front = panel.front
        better = dataclasses.replace(front.front[0], number=999, per_seed=tuple(
            {**r, "within_1cm": r["within_1cm"] + 5.0, "dead_units": r["dead_units"] - 2.0}
            for r in front.reference.per_seed))
        panel.front = dataclasses.replace(front, front=(*front.front, better))
        probe.click("Confirm on fresh seeds")
        assert wait(lambda: panel.running)
        probe.click("Stop")
        assert wait(lambda: not panel.running)
        assert "confirmation stopped" in panel.verdict.content
        assert panel.outcome is None and panel.confirmed_config() is None
        probe.click("Confirm on fresh seeds")  # again, then the tab closes
        assert wait(lambda: panel.running)
    finally:
        probe.close()
    assert wait(lambda: session.closed and not panel.job.alive)
    assert panel.outcome is None
