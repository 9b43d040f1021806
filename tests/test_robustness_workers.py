"""A runaway worker (issue 14, item 4): the largest learning run a tab can ask for, with live
re-learn on, stops at Pause and when its tab closes, long before its end. The engine learns in
slices bounded by work (iterations x neurons) and asks between slices whether to stop."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import numpy as np
import pytest

from somik.app import App, Session
from somik.app.probe import Probe, open_tab
from somik.config import LearningConfig, PathConfig, SomikConfig
from somik.path import PtpPath
from somik.robot import load_chain
from somik.som import _SLICE_WORK, SomEngine

BIG = 3_000_000


@pytest.fixture(scope="module")
def app() -> Iterator[App]:
    app = App(SomikConfig(), host="127.0.0.1", port=0)
    yield app
    app.stop()


def relearning_a_huge_lattice(app: App) -> tuple[Probe, Session]:
    """The issue's repro: Rows 100, Cols 100, Iterations 3,000,000, Live re-learn on."""
    probe, session = open_tab(app, timeout=60)
    for label, value in (("Rows", 100), ("Cols", 100), ("Iterations", BIG)):
        probe.set_value(label, value)
    assert probe.wait_for(lambda: (session.config.learning.rows, session.config.learning.cols,
                                   session.config.learning.iterations) == (100, 100, BIG), 60)
    assert session.gui_queue.wait_idle(120)  # a new 100 x 100 engine takes a few seconds
    probe.set_value("Live re-learn", True)
    assert probe.wait_for(lambda: session.live_relearn and held_elsewhere(session.lock), 60)
    return probe, session  # the re-learn runs (it holds the state lock while it learns)


def held_elsewhere(lock: threading.RLock) -> bool:
    if lock.acquire(blocking=False):
        lock.release()
        return False
    return True


def test_pause_stops_a_live_relearn_of_3_million_iterations(app: App) -> None:
    probe, session = relearning_a_huge_lattice(app)
    probe.click("Pause")
    assert probe.wait_for(lambda: not session.relearn.busy, 30), "the re-learn did not stop"
    # Pause then reads the paused lattice out
    assert probe.wait_for(lambda: session.trajectory is not None, 30)
    assert session.status.startswith("paused at iteration")
    assert session.engine.iteration < BIG // 100  # stopped long before its end
    probe.close()


def test_a_closed_tab_stops_its_live_relearn(app: App) -> None:
    probe, session = relearning_a_huge_lattice(app)
    threads = [t for t in threading.enumerate()
               if t.name == f"somik-relearn-{session.client.client_id}"]
    assert len(threads) == 1
    probe.close()
    threads[0].join(timeout=30)
    assert not threads[0].is_alive(), "the re-learn thread outlived its tab"
    assert session.closed


def test_pause_stops_a_learning_frame_within_a_slice(app: App) -> None:
    """1000 iterations per frame on 10^4 neurons is a frame of about a second; Pause stops it
    after the engine's current slice, so the lattice stops off the frame boundary."""
    probe, session = open_tab(app, timeout=60)
    for label, value in (("Rows", 100), ("Cols", 100), ("Iterations", BIG),
                         ("Lesson pace", False), ("Iterations per frame", 1000)):
        probe.set_value(label, value)
    assert probe.wait_for(lambda: session.speed == 1000
                          and session.config.learning.iterations == BIG, 60)
    assert session.gui_queue.wait_idle(120)
    probe.click("Learn")
    assert probe.wait_for(lambda: session.engine.iteration > 0, 30)
    probe.click("Pause")
    assert probe.wait_for(lambda: session.status.startswith("paused at iteration"), 30)
    assert not session.learner.running and session.engine.iteration < BIG // 100
    probe.close()


def test_a_step_stops_after_one_slice_when_asked() -> None:
    chain = load_chain(None)
    path = PtpPath.from_config(PathConfig())
    engine = SomEngine(chain, path, LearningConfig(rows=100, cols=100, iterations=BIG))
    answers = iter([False, True])  # go on before the first slice, stop before the second
    engine.step(10_000, should_stop=lambda: next(answers))
    assert engine.iteration == _SLICE_WORK // 10_000  # one slice of work, not 10^4 iterations
    engine.step(10_000, should_stop=lambda: True)
    assert engine.iteration == _SLICE_WORK // 10_000  # asked before any work: none done


def test_slicing_and_stopping_do_not_change_the_result() -> None:
    chain = load_chain(None)
    path = PtpPath.from_config(PathConfig())
    learning = LearningConfig(rows=30, cols=30, iterations=3000)
    whole = SomEngine(chain, path, learning).run()
    engine = SomEngine(chain, path, learning)
    asked = []
    while not engine.done:
        asked.append(engine.iteration)
        engine.run(should_stop=lambda: engine.iteration > asked[-1])  # one slice per call
    assert len(asked) > 3
    np.testing.assert_array_equal(engine.snapshot().q, whole.q)
