"""A runaway worker (issue 14, item 4): the largest learning run a tab can ask for, with live
re-learn on, stops at Pause and when its tab closes, long before its end. The engine learns in
slices bounded by work (iterations x neurons) and asks between slices whether to stop."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from somik.app import App, Session
from somik.app.probe import Probe, open_tab
from somik.config import LearningConfig, PathConfig, SomikConfig
from somik.path import PtpPath
from somik.robot import load_chain
from somik.som import _SLICE_WORK, SomEngine

BIG = 3_000_000


def relearning_a_huge_lattice(app: App) -> tuple[Probe, Session]:
    """The issue's repro: Rows 100, Cols 100, Iterations 3,000,000, Live re-learn on."""
    probe, session = open_tab(app, timeout=60)
    for label, value in (("Rows", 100), ("Cols", 100), ("Iterations", BIG)):
        probe.set_value(label, value)
    assert probe.wait_for(lambda: (session.exp.config.learning.rows,
                                   session.exp.config.learning.cols,
                                   session.exp.config.learning.iterations) == (100, 100, BIG), 60)
    assert session.gui_queue.wait_idle(120)  # a new 100 x 100 engine takes a few seconds
    probe.set_value("Live re-learn", True)
    assert probe.wait_for(lambda: session.exp.live_relearn and held_elsewhere(session.lock), 60)
    return probe, session  # the re-learn runs (it holds the state lock while it learns)


def held_elsewhere(lock: threading.RLock) -> bool:
    if lock.acquire(blocking=False):
        lock.release()
        return False
    return True


def test_pause_stops_a_live_relearn_of_3_million_iterations(app: App) -> None:
    probe, session = relearning_a_huge_lattice(app)
    probe.click("Pause")
    assert probe.wait_for(lambda: not session.streams.relearn.busy, 30), "the re-learn did not stop"
    # Pause then reads the paused lattice out
    assert probe.wait_for(lambda: session.exp.trajectory is not None, 30)
    assert session.status_text().startswith("paused at iteration")
    assert session.exp.engine.iteration < BIG // 100  # stopped long before its end
    probe.close()


def close_and_join(probe: Probe, session: Session, worker: str) -> None:
    """Close the tab; its thread ``somik-<worker>-<client id>`` ends (within 30 s)."""
    threads = [t for t in threading.enumerate()
               if t.name == f"somik-{worker}-{session.client.client_id}"]
    assert len(threads) == 1
    probe.close()
    threads[0].join(timeout=30)
    assert not threads[0].is_alive(), f"the {worker} thread outlived its tab"
    assert session.closed


def test_a_closed_tab_stops_its_live_relearn(app: App) -> None:
    probe, session = relearning_a_huge_lattice(app)
    close_and_join(probe, session, "relearn")


def test_pause_stops_a_learning_frame_within_a_slice(app: App) -> None:
    """1000 iterations per frame on 10^4 neurons is a frame of about a second; Pause stops it
    after the engine's current slice, so the lattice stops off the frame boundary."""
    probe, session = open_tab(app, timeout=60)
    for label, value in (("Rows", 100), ("Cols", 100), ("Iterations", BIG),
                         ("Lesson pace", False), ("Iterations per frame", 1000)):
        probe.set_value(label, value)
    assert probe.wait_for(lambda: session.view.speed == 1000
                          and session.exp.config.learning.iterations == BIG, 60)
    assert session.gui_queue.wait_idle(120)
    probe.click("Learn")
    assert probe.wait_for(lambda: session.exp.engine.iteration > 0, 30)
    probe.click("Pause")
    assert probe.wait_for(lambda: session.status_text().startswith("paused at iteration"), 30)
    assert not session.streams.learner.running and session.exp.engine.iteration < BIG // 100
    probe.close()


def test_a_step_stops_after_one_slice_when_asked() -> None:
    chain = load_chain(None)
    path = PtpPath.from_config(PathConfig())
    engine = SomEngine(chain, path, LearningConfig(rows=100, cols=100, iterations=BIG))
    # go on before the first slice (and while the first history row is measured), stop after
    engine.step(10_000, should_stop=lambda: engine.iteration > 0)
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


# --------------------------------------------------------------------------------------------
# Track: Pause stops a long simulation, Track again starts one, a closed tab ends it

LONG_TRACK = (("Control rate (Hz)", 100_000.0), ("Duration (s)", 9.0))
"""The longest run a tab can ask for: 10^6 control ticks (977 slices; seconds of work)."""


def tracking_a_long_run(app: App) -> tuple[Probe, Session, list[int]]:
    """A tab whose Track simulates 10^6 ticks, with the simulation under way (it has asked
    whether to stop at least twice: in its loop of slices). Returns the count of those asks."""
    probe, session = open_tab(app, timeout=60)
    for label, value in LONG_TRACK:
        probe.set_value(label, value)
    assert probe.wait_for(lambda: session.exp.config.tracking.duration_s == 9.0
                          and session.exp.config.tracking.rate_hz == 100_000.0, 30)
    asked: list[int] = []
    stop_tracking = session.streams._stop_tracking
    session.streams._stop_tracking = lambda press: asked.append(press) or stop_tracking(press)
    probe.click("Track")
    assert probe.wait_for(lambda: len(asked) >= 2, 120), "the simulation did not start"
    return probe, session, asked


def test_pause_stops_a_tracking_simulation_and_track_simulates_again(app: App) -> None:
    probe, session, asked = tracking_a_long_run(app)
    probe.click("Pause")
    stopped = probe.wait_for(lambda: not session.streams.tracker.busy, 30)
    assert stopped, "the simulation did not stop"
    assert session.status_text().endswith("; press Track")  # the partial run dropped
    assert session.exp.result is None  # the partial run is dropped
    assert len(asked) < 900  # 10^6 ticks are 977 slices: it stopped long before its end
    probe.set_value("Duration (s)", 0.2)  # a short run: Track again completes it
    probe.set_value("Control rate (Hz)", 1000.0)
    assert probe.wait_for(lambda: session.exp.config.tracking.rate_hz == 1000.0, 30)
    probe.click("Track")
    assert probe.wait_for(lambda: "tracked (" in session.status_text(), 120), session.status_text()
    ticks = round((0.2 + session.exp.config.tracking.settle_s) * 1000.0) + 1
    assert session.exp.result is not None and len(session.exp.result.t) == ticks
    probe.close()


def test_track_again_stops_the_simulation_in_progress_and_starts_anew(app: App) -> None:
    probe, session, asked = tracking_a_long_run(app)
    first = asked[-1]  # the number of the Track press being simulated
    probe.click("Track")
    assert probe.wait_for(lambda: asked.count(first + 1) >= 2, 120), "no new simulation"
    assert asked.count(first) < 900  # the first one stopped long before its 977 slices
    assert session.status_text().endswith("tracking: simulating (Pause stops it)")
    probe.click("Pause")
    assert probe.wait_for(lambda: not session.streams.tracker.busy, 30)
    probe.close()


def test_a_closed_tab_stops_its_tracking_simulation(app: App) -> None:
    probe, session, asked = tracking_a_long_run(app)
    close_and_join(probe, session, "track")
    assert len(asked) < 900 and session.exp.result is None


def test_a_run_stops_while_it_is_measured(monkeypatch: pytest.MonkeyPatch) -> None:
    """The tool path of 10^6 ticks and the run's metrics take seconds after the last slice:
    the run asks between their blocks and groups too, and the blocks give the numbers of one
    call."""
    import somik.tracking.simulation as tracking_module
    from somik.config import TrackingConfig
    from somik.errors import Stopped

    monkeypatch.setattr(tracking_module, "TICKS_PER_SLICE", 10)  # tool path blocks of 160
    chain = load_chain(None)
    q_ref = np.linspace([0.0, 1.0, -0.5, 0.2], [0.3, 1.5, -1.0, 0.4], 1500)
    args = (chain, q_ref, np.zeros_like(q_ref), TrackingConfig(), SomikConfig().motors)
    asked: list[int] = []
    result = tracking_module.simulate_reference(
        *args, should_stop=lambda: asked.append(1) and False)
    np.testing.assert_array_equal(result.p_tip, chain.tool_position(result.q))
    np.testing.assert_array_equal(result.p_tip_ref, chain.tool_position(q_ref))
    stopped = []
    for stop_at in range(1, len(asked) + 1):  # stop at each ask in turn
        calls = iter(range(1, len(asked) + 1))
        with pytest.raises(Stopped) as info:
            tracking_module.simulate_reference(
                *args, should_stop=lambda c=calls, k=stop_at: next(c) >= k)
        stopped.append(str(info.value) == "measuring the tracking run stopped")
    # the set-up's asks (before each block of 160 rows of the two copies of the reference,
    # then after its checks), then the slices of 10 ticks, each starting on the last tick of
    # the one before
    slices = 2 * -(-1500 // 160) + 1 + 1500 // 9
    assert stopped == [False] * slices + [True] * (len(asked) - slices)
    assert len(asked) - slices >= 2 * 1500 // 160 + 5  # the tool path blocks and the groups


def test_a_history_record_stops_between_its_parts_and_is_made_later_the_same() -> None:
    """A 100 x 100 lattice's history record measures 40,000 samples (0.1-0.35 s under load):
    it asks should_stop between parts of the samples, and a record stopped there is made
    before the lattice learns on, with the numbers of one uninterrupted run."""
    from somik.lattice_measure import METRICS_PART

    chain = load_chain(None)
    path = PtpPath.from_config(PathConfig())
    learning = LearningConfig(rows=40, cols=40, iterations=1500)  # 6400 samples: 2 parts
    whole = SomEngine(chain, path, learning, history_every=500)  # records at 0, 500, ... 1500
    assert len(whole._eval) > METRICS_PART
    final = whole.run()
    engine = SomEngine(chain, path, learning, history_every=500)
    asks, inside = [0], []

    def stop_in_each_record_and_every_fifth_ask() -> bool:
        asks[0] += 1
        if engine._unrecorded and engine.iteration not in inside:  # a record's parts asking
            inside.append(engine.iteration)
            return True
        return asks[0] % 5 == 0

    while not engine.done or engine._unrecorded:
        engine.step(learning.iterations, should_stop=stop_in_each_record_and_every_fifth_ask,
                    snapshot=False)
    assert inside == [0, 500, 1000, 1500]  # each record was stopped once, then made
    np.testing.assert_array_equal(engine.history(), whole.history())
    snap = engine.snapshot()
    np.testing.assert_array_equal(snap.q, final.q)
    assert (snap.quantisation_error, snap.topographic_error, snap.dead_units) == (
        final.quantisation_error, final.topographic_error, final.dead_units)


# --------------------------------------------------------------------------------------------
# Tune: a trial's learning and tracking runs stop within a slice


@pytest.mark.slow
def test_a_tune_trial_stops_inside_its_learning_readout_and_tracking_runs() -> None:
    """A trial learns the tab's lattice for each seed (a 100 x 100 lattice for minutes):
    Stop and a closed tab end it inside the learning run, the readout and the tracking run,
    at whichever of their asks it comes."""
    from somik import tune
    from somik.arms import ArmSetup
    from somik.errors import Stopped

    config = SomikConfig(learning=LearningConfig(rows=30, cols=30, iterations=3000))
    setup = ArmSetup.load(config)
    asked: list[int] = []
    tune.measure(setup, config.learning, should_stop=lambda: asked.append(1) and False)
    stopped_in = set()
    for stop_at in range(1, len(asked) + 1):
        calls = iter(range(1, len(asked) + 1))
        with pytest.raises(Stopped) as info:
            tune.measure(setup, config.learning,
                         should_stop=lambda c=calls, k=stop_at: next(c) >= k)
        stopped_in.add(next(w for w in ("learning", "readout", "tracking") if w in str(info.value)))
    assert stopped_in == {"learning", "readout", "tracking"}


# --------------------------------------------------------------------------------------------
# The cuts somik bench --only stops measured: the same numbers in smaller pieces


def test_the_lookup_searches_in_blocks_with_the_units_of_one_search(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """100,000 readout samples of a 100 x 100 lattice compared at once took 24 GB (the server
    died): the best-matching units are searched in blocks of samples, asking between them,
    and the readout is the one of a single search to the bit."""
    import somik.models.base as base
    from somik.config import ReadoutConfig
    from somik.readout import read_out

    chain = load_chain(None)
    path = PtpPath.from_config(PathConfig())
    snapshot = SomEngine(chain, path, LearningConfig(rows=20, cols=20, iterations=2000)).run()
    readout = ReadoutConfig(samples=3000, refine_steps=3)
    monkeypatch.setattr(base, "BMU_PAIRS", 10**12)  # one block: the search of all at once
    whole = read_out(snapshot, chain, path, readout)
    monkeypatch.setattr(base, "BMU_PAIRS", 400 * 7)  # blocks of 7 samples
    asked: list[int] = []
    blocked = read_out(snapshot, chain, path, readout,
                       should_stop=lambda: asked.append(1) and False)
    assert len(asked) >= 2 * 3000 // 7  # the branch's search and the lookup's, block by block
    np.testing.assert_array_equal(blocked.q, whole.q)
    np.testing.assert_array_equal(blocked.reachable, whole.reachable)
    assert blocked.metrics == whole.metrics


def test_the_pose_models_metrics_ask_in_smaller_parts_with_the_same_numbers(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A pose neuron costs 8 planar ones to compare: its lattice metrics are measured in parts
    of 4096 / 8 samples (4096 took 250 ms on a 100 x 100 lattice), the numbers of one call."""
    import somik.lattice_measure as lattice_measure
    from somik.arms import ArmSetup, robots_data_root, with_robot

    if robots_data_root() is None:
        pytest.skip("example-robot-data is not installed")
    setup = ArmSetup.load(with_robot(SomikConfig(), name="panda"))
    config, chain, path = setup.config, setup.chain, setup.path
    learning = LearningConfig(rows=30, cols=30, iterations=300, orient=config.learning.orient)
    engine = SomEngine(chain, path, learning)
    assert engine.model.step_cost == 8 and len(engine._eval) == 3600
    in_record: list[bool] = []  # for each ask, whether a history record's parts asked it
    parts = engine.run(should_stop=lambda: in_record.append(engine._unrecorded) and False)
    monkeypatch.setattr(lattice_measure, "METRICS_PART", 10**9)  # one part
    whole = SomEngine(chain, path, learning).run()
    assert sum(in_record) >= 2 * (3600 // 512 - 1)  # the first record's parts, the last's
    np.testing.assert_array_equal(parts.history, whole.history)
    assert (parts.quantisation_error, parts.topographic_error, parts.dead_units) == (
        whole.quantisation_error, whole.topographic_error, whole.dead_units)


@pytest.mark.slow
@pytest.mark.parametrize("arm", ["paper", "panda"])
def test_the_refinement_steps_in_blocks_of_samples_with_the_numbers_of_one_batch(
    monkeypatch: pytest.MonkeyPatch, arm: str,
) -> None:
    """A refinement step of 100,000 samples took 250 ms in one batch: the step is taken in
    blocks of samples with should_stop asked between them, and gives the trajectory of one
    batch to the bit (the planar model's refinement and the pose model's)."""
    import somik.models.joints as joints
    from somik.arms import ArmSetup, robots_data_root, with_robot
    from somik.config import ReadoutConfig
    from somik.readout import read_out

    config = SomikConfig()
    if arm != "paper":
        if robots_data_root() is None:
            pytest.skip("example-robot-data is not installed")
        config = with_robot(config, name=arm)
    setup = ArmSetup.load(config)
    config, chain, path = setup.config, setup.chain, setup.path
    learning = dataclasses.replace(config.learning, rows=12, cols=12, iterations=1500)
    snapshot = SomEngine(chain, path, learning).run()
    readout = ReadoutConfig(samples=1000, refine_steps=6)
    monkeypatch.setattr(joints, "LM_BLOCK", 10**9)
    whole = read_out(snapshot, chain, path, readout)
    monkeypatch.setattr(joints, "LM_BLOCK", 37)
    asked: list[str] = []
    blocked = read_out(snapshot, chain, path, readout,
                       should_stop=lambda: asked.append("") and False)
    assert len(asked) >= 1000 // 37  # at least one step's blocks
    np.testing.assert_array_equal(blocked.q, whole.q)
    np.testing.assert_array_equal(blocked.reachable, whole.reachable)
    assert blocked.metrics == whole.metrics


def test_a_tool_path_in_blocks_is_the_forward_kinematics_of_one_call() -> None:
    """The tool path of a readout's or a run's samples is made in blocks (10^5 at once took
    150-200 ms: every link's frames first), asking between them; the same numbers as one call,
    and the tool's orientation likewise."""
    from somik.errors import Stopped
    from somik.models import model_for
    from somik.orientation import matrix_to_quaternion

    chain = load_chain(None)
    rng = np.random.default_rng(3)
    q = rng.uniform(chain.lower, chain.upper, (20_000, chain.n_joints))
    asked: list[int] = []
    p = chain.tool_path(q, should_stop=lambda: asked.append(1) and False, block=700)
    np.testing.assert_array_equal(p, chain.tool_position(q))
    assert len(asked) == -(-20_000 // 700)
    with pytest.raises(Stopped, match="readout stopped"):
        chain.tool_path(q, should_stop=lambda: True, what="readout")
    model = model_for(chain, PtpPath.from_config(PathConfig()), LearningConfig())
    np.testing.assert_array_equal(model.orientation(q),
                                  matrix_to_quaternion(chain.fk(q)[:, -1, :3, :3]))


def test_the_planar_readout_projects_its_neurons_in_blocks_as_in_one_call() -> None:
    """10^4 neurons projected on the path at once took 80-160 ms: the readout projects them
    in blocks, asking between, with the numbers of one projection."""
    from somik.benchmarks.stops import Asks
    from somik.config import ReadoutConfig

    chain = load_chain(None)
    path = PtpPath.from_config(PathConfig())
    snapshot = SomEngine(chain, path, LearningConfig(rows=50, cols=50)).snapshot()
    model = snapshot.model.readout_view()
    q = model.from_joint(snapshot.q.reshape(-1, chain.n_joints))
    asks = Asks()
    neurons = model.neurons(q, path, ReadoutConfig(), asks)
    s, dist = model.project(model.arm.tip(q[:, model.arm.planar_indices]), path)
    np.testing.assert_array_equal(neurons.s, s)
    np.testing.assert_array_equal(neurons.dist, dist)
    # before each block of 2048 neurons, after the projection and after the samples' targets
    assert sum(w.startswith("models.planar.neurons") for w in asks.where) >= 2 + 2


def test_the_distance_from_the_line_in_parts_is_the_one_of_one_expression() -> None:
    """A 10^6-tick run's distance from the PTP line took 100-250 ms in one expression: it is
    made in parts and blocks of rows, asking between, with the numbers of the expression."""
    from somik.tracking.metrics import _segment_distance

    rng = np.random.default_rng(5)
    p = rng.standard_normal((600_000, 3))
    a, b = np.array([0.1, 0.2, 0.3]), np.array([0.7, -0.4, 0.9])
    ab = b - a
    asked: list[int] = []
    d = _segment_distance(p, a, b, lambda: asked.append(1) and False)
    one = np.concatenate([_segment_distance(p[k:k + 1], a, b) for k in range(0, 600_000, 997)])
    np.testing.assert_array_equal(d[::997], one)  # a row alone has the numbers it has in a block
    u = np.clip((p - a) @ ab / float(ab @ ab), 0.0, 1.0)
    np.testing.assert_allclose(d, np.linalg.norm(p - (a + u[:, None] * ab), axis=1),
                               rtol=1e-13, atol=1e-15)  # the segment distance
    assert len(asked) == -(-600_000 // (1 << 17))  # one ask per block of 2^17 rows


def test_a_new_lattice_is_measured_asking_whether_its_tab_closed(
    app: App, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first measurement of a new engine's lattice (0.1-0.35 s on 100 x 100 under load)
    asks the tab's closed flag between its parts."""
    probe, session = open_tab(app, timeout=60)
    asked: list[object] = []
    snapshot = SomEngine.snapshot

    def spy(engine: SomEngine, metrics: bool = True, should_stop: object = None) -> object:
        asked.append(should_stop)
        return snapshot(engine, metrics, should_stop)

    monkeypatch.setattr(SomEngine, "snapshot", spy)
    with session.lock:
        session.exp.new_run()
    assert asked and callable(asked[0]) and asked[0]() is False
    probe.close()
    assert probe.wait_for(lambda: session.closed, 30)
    assert asked[0]() is True


def test_the_tracking_reference_is_copied_in_blocks_asking_between_them() -> None:
    """simulate_reference copies a 10^6-tick reference in blocks (its first touch of fresh
    memory took up to 0.1 s of CPU in one copy): the same numbers, an ask per block."""
    from somik.tracking.simulation import TICKS_PER_SLICE, _copy_in_blocks

    rows = 16 * TICKS_PER_SLICE
    a = np.random.default_rng(0).random((2 * rows + 5, 4))
    asks = []
    out = _copy_in_blocks(a[::1], lambda: asks.append(1) is not None and False)
    assert np.array_equal(out, a) and out.flags.c_contiguous and out.flags.writeable
    assert out is not a and not np.shares_memory(out, a)
    assert len(asks) == 3
