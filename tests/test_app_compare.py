"""The Compare tab on a real server: the second run follows the tab's own (learned to the same
iteration, scrubbed with it, tracked with it, re-learned with a dragged path), is drawn beside
it, tabulated with the better marked, and exported with it."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from tests.test_app import SHORT, Tab, press, replay_payload
from tests.test_app import wait as app_wait

from somik.app import App
from somik.compare import loads_second
from somik.schedule import apply_preset
from somik.som import SomEngine


def wait(predicate: Callable[[], bool], timeout: float = 90.0) -> bool:
    """Two runs learn and track here: longer than one tab's waits on a loaded machine."""
    return app_wait(predicate, timeout)


@pytest.fixture
def tab(app: App) -> Iterator[Tab]:
    t = Tab(app)
    yield t
    t.close(app)


def compared(t: Tab, choice: str = "unsuitable") -> None:
    """Compare on with ``choice``, learning SHORT iterations at 1000 a frame."""
    t.panels.learning.iterations.value = SHORT
    t.panels.learning.speed.value = 1000
    t.panels.compare.on.value = True
    t.panels.compare.choice.value = choice
    assert t.session.companion is not None


def learned_both(t: Tab) -> None:
    press(t.panels.compare.learn)
    s = t.session
    assert wait(lambda: s.exp.engine.done and not s.streams.learner.running)
    assert wait(lambda: s.companion.second.trajectory is not None)


def test_compare_learns_both_from_one_seed_and_draws_both(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    compared(tab)
    second = s.companion.second
    assert second.config.learning.seed == s.exp.config.learning.seed
    assert wait(lambda: tab.probe.props("/compare/label"))  # the second run is in the scene
    learned_both(tab)
    # the second lattice is the one a separate run of the same seed learns
    learning = apply_preset(s.exp.config.learning, "unsuitable")
    alone = SomEngine(s.exp.chain, s.exp.path, learning,
                      model=s.arm.setup.model(s.exp.path, learning)).run()
    assert second.engine.total == learning.iterations
    np.testing.assert_allclose(second.snapshot.q, alone.q, rtol=1e-9, atol=1e-12)
    # drawn beside the first, along the arm plane's normal (+y on the paper's path)
    root = s.companion.scene.root
    assert root.position[1] > 0.5 and abs(root.position[0]) < 1e-9
    panels.compare.placement.value = "overlaid"
    assert np.allclose(root.position, 0.0)
    # the table: both columns, the better marked
    table = panels.compare.table.content
    assert "① paper" in table and "② unsuitable" in table and "✓" in table
    assert "Quantisation error" in table
    assert "① **paper** at" in panels.compare.phases.content
    assert "② **unsuitable** at" in panels.compare.phases.content


def test_one_timeline_scrubs_both(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    compared(tab)
    learned_both(tab)
    s.scrub_learning(100)
    shown = s.companion.shown_snapshot()
    assert shown.iteration <= 100 and shown.iteration == s.shown_snapshot().iteration
    assert "at 100 /" in panels.compare.phases.content or (
        f"at {shown.iteration} /" in panels.compare.phases.content)


def test_track_both_plays_both_and_exports_both(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    compared(tab, "gravity compensation")
    panels.tracking.fields["duration_s"].value = 0.3
    learned_both(tab)
    press(panels.compare.track)
    second = s.companion.second
    assert wait(lambda: s.exp.result is not None and second.result is not None, 120.0)
    assert second.config.tracking.gravity_compensation
    assert wait(lambda: "RMS joint error" in panels.compare.table.content)
    assert wait(lambda: panels.tracking.both.shown)  # both runs' joint plots, after the table
    s.scrub(0.2)
    assert wait(lambda: s.companion.scene.trail.visible)
    for button in (panels.compare.download_trajectories, panels.compare.download_tracking,
                   panels.compare.download_config):
        press(button)
    names = set(tab.downloads)
    assert {"traj-1-paper.csv", "track-1-paper.csv", "somik-compare.toml"} <= names
    assert any(n.startswith("traj-2-") for n in names)
    both = tab.downloads["somik-compare.toml"].decode()
    assert loads_second(both).tracking.gravity_compensation
    press(panels.export.save_replay)
    payload = replay_payload(tab.downloads["somik-replay.html"])
    recorded = [m.get("name") for _, m in payload["messages"]]
    assert recorded.count("/compare/som/tips") >= len(second.timeline) // 2
    assert "/compare/track/trail" in recorded


def test_a_dragged_path_relearns_both(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    compared(tab)
    learned_both(tab)
    panels.path.live.value = True
    end = np.array(s.exp.path.p_world_end) + np.array([0.0, 0.0, 0.03])
    s.streams.drag("end", end, released=True)
    assert wait(lambda: abs(s.exp.path.p_world_end[2] - end[2]) < 1e-9
                and not s.streams.relearn.busy, 120.0)
    second = s.companion.second
    assert wait(lambda: second.trajectory is not None and second.engine.done)
    assert second.config.path == s.exp.config.path


def test_a_bad_second_configuration_is_refused_and_the_last_kept(tab: Tab) -> None:
    panels = tab.panels
    compared(tab)
    panels.compare.settings.value = "speed=3"
    assert "cannot compare with 'speed=3'" in tab.notes[-1][1]
    assert panels.compare.settings.value == "seed=1"
    assert tab.session.companion.comparison.spec.text == "unsuitable"
    t0 = time.perf_counter()
    panels.compare.on.value = False
    assert tab.session.companion is None
    assert wait(lambda: tab.probe.count("/compare", t0) > 0)  # its nodes removed


def test_compare_works_on_a_published_arm_and_follows_its_tool_frame() -> None:
    from somik.app.probe import open_tab
    from somik.arms import published_urdf, robots_data_root
    from somik.config import LearningConfig, RobotConfig, SomikConfig

    if robots_data_root() is None:
        pytest.skip("example-robot-data is not installed (pip install 'somik[robots]')")
    urdf, _ = published_urdf("kinova")  # a 6-joint arm whose tree branches: the point model
    config = SomikConfig(robot=RobotConfig(urdf=str(urdf)),
                         learning=LearningConfig(rows=4, cols=4, iterations=200))
    app = App(config, host="127.0.0.1", port=0)
    try:
        probe, s = open_tab(app)
        try:
            s.tabs.compare.on.value = True
            s.tabs.compare.choice.value = "another seed (seed + 1)"
            second = s.companion.second
            assert second.config.learning.seed == 1 and second.chain is s.exp.chain
            s.tabs.learning.lesson.value = False
            press(s.tabs.compare.learn)
            assert wait(lambda: s.exp.trajectory is not None and second.trajectory is not None
                        and not s.streams.learner.running, 120.0)
            assert second.engine.total == 200
            s.tabs.path.tool_frame.value = "j2s6s200_link_finger_tip_1"
            assert wait(lambda: s.exp.chain.tool_frame == "j2s6s200_link_finger_tip_1")
            with s.lock:
                assert second.chain is s.exp.chain
                assert second.config.path == s.exp.config.path
        finally:
            probe.close()
    finally:
        app.stop()


def test_the_tracking_tab_plots_both_runs_and_tables_both(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    tracking = panels.tracking
    compared(tab)
    panels.learning.readout.value = "waypoints"  # the refined readout: the same IK for both
    tracking.fields["duration_s"].value = 0.3
    learned_both(tab)
    press(panels.compare.track)
    second = s.companion.second
    assert wait(lambda: s.exp.result is not None and second.result is not None, 120.0)
    assert wait(lambda: tracking.both.shown and not tracking.plots.visible
                and "② unsuitable" in tracking.all_metrics.content)
    assert tracking.both.folder.visible  # both runs' plots, not the first's alone
    table = tracking.metrics.content
    assert "① paper" in table and "② unsuitable" in table and "✓" in table
    assert "RMS joint error (deg)" in table
    # each joint plot: run 1's reference and actual, run 2's, the cursor; run 2 orange
    plot = tracking.both.joint_plots[1]
    x, ref1, act1, ref2, act2, _cursor = plot.data
    assert [series.get("stroke") for series in plot.series[1:5]] == [
        "#1f77b4", "#1f77b4", "#e66e00", "#e66e00"]
    for result, ref, act in ((s.exp.result, ref1, act1), (second.result, ref2, act2)):
        t = np.asarray(result.t)
        inside = (x <= t[-1]) & np.isfinite(act)
        np.testing.assert_allclose(
            act[inside], np.interp(x[inside], t, np.degrees(np.asarray(result.q)[:, 1])),
            atol=1e-5)
        np.testing.assert_allclose(
            ref[inside], np.interp(x[inside], t, np.degrees(np.asarray(result.q_ref)[:, 1])),
            atol=1e-5)
    errors = tracking.both.error_plot.data
    assert len(errors) == 4 and np.nanmax(errors[2]) > 0.0
    s.scrub(0.2)  # the cursor on both runs' plots
    assert wait(lambda: np.nanmax(tracking.both.joint_plots[0].data[-1]) == 1.0)
    panels.compare.on.value = False  # one run again: its plots and its table
    assert wait(lambda: not tracking.both.shown and tracking.plots.visible)
    assert "| Tracking metric | value |" in tracking.metrics.content


def test_the_tuned_best_is_compare_s_second_run(tab: Tab) -> None:
    from somik.app.tabs.compare import TUNED
    from somik.tune import Point

    s, panels = tab.session, tab.panels
    compared(tab)
    panels.compare.choice.value = TUNED  # no search yet: refused, the last kept
    assert "no tuned schedule yet" in tab.notes[-1][1]
    assert panels.compare.choice.value == "unsuitable"
    assert s.companion.comparison.spec.text == "unsuitable"
    tune = panels.learning.tune
    tune.trials.value, tune.seeds.value = 2.0, 1.0
    press(tune.start)
    assert wait(lambda: tune.front is not None and not tune.running, 120.0)
    point = tune.chosen()
    panels.compare.choice.value = TUNED
    second = s.companion.second
    assert second.config.learning.schedule == point.learning.schedule
    assert second.config.learning.iterations == point.learning.iterations
    assert second.config.learning.seed == s.exp.config.learning.seed
    assert s.companion.comparison.names[1] == (
        "Table 1 (tuned trial 0)" if point.number == 0 else f"tuned trial {point.number}")
    # a point of another trial: its schedule, named after its trial
    learning = dataclasses.replace(point.learning, schedule=apply_preset(
        point.learning, "fast").schedule)
    panels.compare.tuned = lambda: Point(5, learning, ())
    panels.compare.choice.value = "unsuitable"
    panels.compare.choice.value = TUNED
    assert s.companion.comparison.names == ("paper", "tuned trial 5")
    assert second.config.learning.schedule == learning.schedule


def test_loading_a_file_of_two_runs_starts_a_comparison(tab: Tab) -> None:
    from somik.compare import dumps_comparison
    from somik.config import SomikConfig

    s, panels = tab.session, tab.panels
    base = SomikConfig()
    first = dataclasses.replace(base, learning=dataclasses.replace(
        base.learning, rows=5, cols=6, iterations=SHORT, seed=3))
    second = dataclasses.replace(first, learning=dataclasses.replace(
        apply_preset(first.learning, "unsuitable"), seed=8),
        readout=dataclasses.replace(base.readout, method="lookup"))
    text = dumps_comparison(first, second, ("paper", "unsuitable")).encode()
    n = len(tab.notes)
    tab.probe.upload("Load config", "both.toml", text)
    assert wait(lambda: s.companion is not None)
    assert s.exp.config.learning == first.learning
    assert s.companion.second.config.learning == second.learning  # its own seed, 8
    assert s.companion.second.config.readout.method == "lookup"
    assert panels.compare.on.value and panels.compare.choice.value == "loaded TOML file"
    assert len(tab.notes) == n  # nothing refused
    before = s.exp.config
    bad = text.decode().replace("[second.path]\nstart = [0.0, 0.0, 1.0]",
                                "[second.path]\nstart = [0.0, 0.0, 0.9]")
    tab.probe.upload("Load config", "bad.toml", bad.encode())
    assert wait(lambda: len(tab.notes) > n)
    assert "[second.path] differs from [first.path]" in tab.notes[-1][1]
    assert s.exp.config == before
