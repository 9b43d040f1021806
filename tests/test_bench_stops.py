"""``somik bench --only stops``: the area runs and reports its stretches, and each long
computation asks ``should_stop`` at least as often as its slices say (counted, not timed)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from somik.benchmarks import stops
from somik.config import LearningConfig, ReadoutConfig
from somik.models.base import BMU_PAIRS
from somik.readout import read_out
from somik.som import _SLICE_WORK, SomEngine
from somik.tracking import TICKS_PER_SLICE, simulate

TINY = stops.Sizes(side=6, samples=300, ticks=5000, asks=4, pose_fraction=0.5)


@pytest.fixture(scope="module")
def scenario() -> stops.Scenario:
    return stops.Scenario.load()


@pytest.mark.slow
def test_the_area_reports_every_computations_stretches(capsys: pytest.CaptureFixture) -> None:
    figures = stops.run(quick=True, sizes=TINY, tries=1)
    out = capsys.readouterr().out
    labels = [case.label for case in stops.cases(TINY)]
    assert len(labels) >= 11  # learn, re-learn, readout, track, tune (x2 each), pose
    for k, label in enumerate(labels):
        assert label in out
        assert figures[f"{k}_asks"] >= 2, label  # every computation asked at least twice
        assert figures[f"{k}_first_cpu_ms"] >= 0.0 and figures[f"{k}_between_cpu_ms"] >= 0.0
        stopped = "(stopped)" in label
        assert (f"{k}_last_cpu_ms" in figures) is not stopped  # a stopped run has no tail
        if stopped:
            assert figures[f"{k}_asks"] >= TINY.asks  # asked again while it stops: fine
        assert math.isfinite(figures[f"{k}_load"])
    closed = [key for key in figures if key.startswith("close ")]
    assert len(closed) == 3 and all(figures[key] >= 0.0 for key in closed)
    assert "start -> 1st ask" in out and "load" in out


def test_the_stretches_are_the_gaps_between_the_asks() -> None:
    asks = stops.Asks(asked=3)
    asks.wall[:] = [0.0, 0.010, 0.050, 0.060, 0.200]  # start, three asks, end
    asks.cpu[:] = [0.0, 0.005, 0.045, 0.050, 0.100]
    asks.where[:] = ["start", "a", "b", "c", "end"]
    st = stops.stretches(asks, to_the_end=True)
    assert st.asks == 3
    assert (st.first.wall_ms, st.first.cpu_ms) == pytest.approx((10.0, 5.0))
    assert (st.between.wall_ms, st.between.cpu_ms, st.between.since, st.between.until) == (
        pytest.approx(40.0), pytest.approx(40.0), "a", "b")
    assert (st.last.wall_ms, st.last.cpu_ms, st.last.until) == (
        pytest.approx(140.0), pytest.approx(50.0), "end")
    assert stops.stretches(asks, to_the_end=False).last is None


def test_learning_asks_before_every_slice(scenario: stops.Scenario) -> None:
    learning = scenario.learning(iterations=2000, side=40)
    per_slice = _SLICE_WORK // 1600  # iterations of a 40 x 40 planar lattice in one slice
    asks = stops.record(lambda stop: SomEngine(scenario.chain, scenario.path, learning).run(stop))
    assert asks.asked >= 2000 // per_slice
    assert "som._advance" in " ".join(asks.where)
    stream = stops.record(stops.stream_learn(scenario.chain, scenario.path, learning))
    assert stream.asked >= 2000 // per_slice + 2000 // stops.FRAME_ITERATIONS


def test_a_relearn_asks_before_every_slice(scenario: stops.Scenario) -> None:
    learning = scenario.learning(iterations=1000, side=40)
    for dragging in (False, True):
        asks = stops.record(stops.relearn(scenario.chain, scenario.path, learning, dragging))
        assert asks.asked >= 1000 // (_SLICE_WORK // 1600)


def test_the_readout_asks_between_its_blocks_of_samples(scenario: stops.Scenario) -> None:
    snapshot = SomEngine(scenario.chain, scenario.path, scenario.learning(side=40)).snapshot()
    samples = 2000
    readout = ReadoutConfig(samples=samples)
    asks = stops.record(lambda stop: read_out(snapshot, scenario.chain, scenario.path, readout,
                                         should_stop=stop))
    blocks = math.ceil(samples / (BMU_PAIRS // 1600))
    assert asks.asked >= 2 * blocks  # the branch's search and the lookup's, then refinement
    assert any(w.startswith("models.base.units") for w in asks.where)


def test_tracking_asks_before_every_slice_and_block(scenario: stops.Scenario) -> None:
    ticks = 20_000
    tracking = stops.max_ticks_tracking(scenario.config.tracking, ticks)
    trajectory = stops.default_trajectory(scenario)
    asks = stops.record(lambda stop: simulate(scenario.chain, trajectory, tracking,
                                         scenario.config.motors, should_stop=stop))
    tool_blocks = math.ceil(ticks / (16 * TICKS_PER_SLICE))
    assert asks.asked >= ticks // TICKS_PER_SLICE + 2 * tool_blocks + 15  # + metric groups
    assert np.isclose(tracking.rate_hz * (tracking.duration_s + tracking.settle_s), ticks - 1)


def test_a_tune_trial_asks_inside_its_runs(scenario: stops.Scenario) -> None:
    learning = scenario.learning(iterations=1000, preset="fast", side=30)
    asks = stops.record(stops.tune_trial(scenario, learning, seeds=1))
    ticks = scenario.config.tracking.duration_s + scenario.config.tracking.settle_s
    assert asks.asked >= 1000 // (_SLICE_WORK // 900) + int(ticks * 1000) // TICKS_PER_SLICE
    assert {w.split(".")[0] for w in asks.where} >= {"som", "tracking", "tune"}


def test_the_pose_model_asks_before_every_slice() -> None:
    arm = stops.panda()
    if arm is None:
        pytest.skip("example-robot-data is not installed")
    chain, path, learning = arm
    learning = dataclasses.replace(learning, rows=30, cols=30, iterations=300)
    engine = SomEngine(chain, path, learning)
    per_slice = _SLICE_WORK // engine.model.step_cost // 900
    asks = stops.record(lambda stop: engine.run(stop))
    assert asks.asked >= 300 // per_slice
    stopped = stops.record(stops.stream_learn(chain, path, learning), stop_after=3)
    assert 3 <= stopped.asked <= 4  # stopped at the third ask (the tab's loop asks once more)


def test_a_learning_config_of_the_largest_lattice(scenario: stops.Scenario) -> None:
    learning = scenario.learning()
    assert isinstance(learning, LearningConfig)
    assert (learning.rows, learning.cols) == (stops.SIDE, stops.SIDE)
    assert learning.rows * learning.cols == 10_000
