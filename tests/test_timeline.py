"""The learning timeline: log-spaced snapshots, their memory bound, scrubbing without learning,
and the lesson pace's iterations per frame (computed, not timed)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from somik.config import TABLE_1, LearningConfig
from somik.errors import SomikError
from somik.schedule import PRESETS, Schedule
from somik.som import SomEngine
from somik.timeline import Timeline, lesson_pace, log_iterations, snapshot_bytes


def test_log_spacing_gives_the_first_thousand_iterations_half_the_frames() -> None:
    t = log_iterations(20_000, 400)
    assert t[0] == 0 and t[-1] == 20_000
    assert np.all(np.diff(t) > 0)
    assert np.all(t[:40] == np.arange(40))  # early on, every iteration
    early, late = np.sum(t <= 1000), np.sum(t > 1000)
    assert early >= late > 50
    # evenly spaced in log(1 + t) in each half, where the rounding does not bite
    for part in (t[(t > 200) & (t <= 1000)], t[t >= 1000]):
        gaps = np.diff(np.log1p(part))
        assert gaps.max() < 1.5 * gaps.min()
    for total in (2_000, 100_000, 10_000_000):
        t = log_iterations(total, 400)
        assert np.sum(t <= 1000) >= np.sum(t > 1000)
    np.testing.assert_array_equal(log_iterations(3, 400), [0, 1, 2, 3])
    with pytest.raises(SomikError):
        log_iterations(0, 10)


def test_memory_is_bounded_by_frames_and_bytes(chain, paper_path) -> None:
    engine = SomEngine(chain, paper_path, LearningConfig(iterations=3000))
    timeline = Timeline(engine, max_frames=50)
    timeline.run()
    assert len(timeline) <= 50 and timeline.last == 3000
    per_frame = snapshot_bytes(engine.snapshot())
    engine.reset()
    small = Timeline(engine, max_frames=400, max_bytes=10 * per_frame)
    small.run()
    assert len(small) <= 10
    assert small.nbytes <= 10 * per_frame
    assert all(small.frame(k).history.shape == (0, 4) for k in range(len(small)))


def test_scrub_is_bit_equal_to_a_fresh_engine_and_never_learns(chain, paper_path) -> None:
    learning = LearningConfig(iterations=2000, schedule=PRESETS["fast"].phases)
    engine = SomEngine(chain, paper_path, learning)
    timeline = Timeline(engine, max_frames=120)
    for n in (7, 1, 250, 999, 5000):  # frames of any size, as the stream makes them
        timeline.advance(n)
    assert engine.done
    np.testing.assert_array_equal(timeline.iterations, timeline.planned)

    def no_learning(*args, **kwargs):
        raise AssertionError("scrubbing stepped the SOM")

    engine.step = no_learning  # type: ignore[method-assign]
    for t in (0, 1, 33, 150, 640, 1999, 2000):
        k = timeline.index(t)
        shown = timeline.at(t)
        assert shown.iteration == timeline.iterations[k] <= t
        fresh = SomEngine(chain, paper_path, learning)
        expected = fresh.step(shown.iteration) if shown.iteration else fresh.snapshot()
        for name in ("q", "p_wrist", "p_tip", "neighbourhood"):
            np.testing.assert_array_equal(getattr(shown, name), getattr(expected, name))
        assert shown.bmu == expected.bmu
        assert shown.quantisation_error == expected.quantisation_error
    assert timeline.at(-5).iteration == 0
    x, qe, te = timeline.errors()
    np.testing.assert_array_equal(x, timeline.iterations)
    assert qe[-1] < qe[0] and np.all((te >= 0) & (te <= 1))
    assert len(timeline.errors(upto=150)[0]) == timeline.index(150) + 1


def test_the_scrubbed_lattice_changes_with_the_iteration(chain, paper_path) -> None:
    learning = LearningConfig(iterations=2000, schedule=PRESETS["fast"].phases)
    engine = SomEngine(chain, paper_path, learning)
    timeline = Timeline(engine)
    timeline.run()
    a, b = timeline.at(10).p_tip, timeline.at(1500).p_tip
    assert np.abs(a - b).max() > 0.01


def test_lesson_pace_gives_every_phase_the_same_screen_time() -> None:
    fps, phase_s = 50.0, 4.0
    ends = lesson_pace(TABLE_1, 20_000, phase_s, fps)
    assert ends[-1] == 20_000 and np.all(np.diff(ends) >= 0)
    per_phase = int(np.ceil(phase_s * fps))
    assert len(ends) == len(TABLE_1) * per_phase
    schedule = Schedule(TABLE_1)
    phase_of_frame = [schedule.phase(max(int(e) - 1, 0)) for e in ends]
    counts = np.bincount(phase_of_frame, minlength=len(TABLE_1))
    assert counts.max() - counts.min() <= 1
    # iterations 0-1000 (Table 1's first three rows) take at least 10 s on screen
    assert np.sum(ends <= 1000) / fps >= 10.0
    # iterations per frame grow with t: constant within a phase, larger in the longer ones
    steps = np.diff(np.concatenate([[0], ends])).reshape(len(TABLE_1), per_phase).mean(axis=1)
    lengths = np.diff([0, *[p.until for p in TABLE_1]])
    np.testing.assert_allclose(steps, lengths / per_phase)


def test_lesson_pace_cuts_the_schedule_at_the_run_length() -> None:
    ends = lesson_pace(TABLE_1, 700, 1.0, 10.0)  # three phases reached: 0-100, 100-500, 500-700
    assert len(ends) == 30 and ends[-1] == 700
    longer = lesson_pace(PRESETS["fast"].phases, 5000, 1.0, 10.0)  # the last phase runs to the end
    assert longer[-1] == 5000 and len(longer) == 10 * len(PRESETS["fast"].phases)
    one = lesson_pace((dataclasses.replace(TABLE_1[0], until=50),), 20, 1.0, 4.0)
    np.testing.assert_array_equal(one, [5, 10, 15, 20])
    with pytest.raises(SomikError):
        lesson_pace(TABLE_1, 100, 0.0, 50.0)


def test_advance_stops_between_kept_frames_when_asked(chain, paper_path) -> None:
    engine = SomEngine(chain, paper_path, LearningConfig(iterations=2000))
    timeline = Timeline(engine)
    asked = []

    def stop() -> bool:
        asked.append(engine.iteration)
        return engine.iteration >= 5

    timeline.advance(1000, should_stop=stop)
    assert engine.iteration == 5  # every early iteration is kept: it stops at the first >= 5
    assert timeline.last == 5


def test_a_large_lattice_keeps_its_frames_unmeasured_and_the_same_lattices(
    chain, paper_path
) -> None:
    learning = LearningConfig(iterations=2000, schedule=PRESETS["fast"].phases)
    measured = Timeline(SomEngine(chain, paper_path, learning), max_frames=120)
    engine = SomEngine(chain, paper_path, learning)
    timeline = Timeline(engine, max_frames=120, measure_pairs=0)  # as if it were large
    assert measured.measures_frames and not timeline.measures_frames
    for n in (7, 1, 250, 999, 5000):
        measured.advance(n, snapshot=False)
    start = engine.measurements
    for n in (7, 1, 250, 999, 5000):  # a stream that draws no frame
        timeline.advance(n, snapshot=False)
    assert engine.done and len(timeline) == len(measured) > 100
    # measured only for the history rows (500, 1000, 1500, 2000), none for the kept frames
    assert engine.measurements - start == 4
    assert measured.engine.measurements > len(measured)
    rows = {int(r[0]): (r[1], r[2]) for r in engine.history()}  # the engine's own record
    assert sorted(rows) == [0, 500, 1000, 1500, 2000]
    for k in range(len(timeline)):
        a, b = timeline.frame(k), measured.frame(k)
        assert a.iteration == b.iteration
        for name in ("q", "p_wrist", "p_tip", "neighbourhood"):  # metrics do not feed learning
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        # the values of the iteration they say they were measured at
        at = a.metrics_iteration
        assert at <= a.iteration and (a.quantisation_error, a.topographic_error) == rows[at]
        if at in measured.iterations:
            assert a.quantisation_error == measured.at(at).quantisation_error
    assert timeline.frame(5).iteration == 5 and timeline.frame(5).measured_at == 0
    assert measured.frame(5).metrics_iteration == 5
    x, qe, _ = timeline.errors()  # each measurement once, where it was made
    np.testing.assert_array_equal(x, [0, 500, 1000, 1500, 2000])
    assert qe[-1] < qe[0]


def test_a_100x100_lattice_does_not_measure_its_kept_frames(chain, paper_path) -> None:
    engine = SomEngine(chain, paper_path, LearningConfig(rows=100, cols=100, iterations=100))
    timeline = Timeline(engine)
    assert not timeline.measures_frames
    start = engine.measurements
    timeline.advance(40, snapshot=False)  # 40 planned frames early in the run
    assert len(timeline) == 41 and engine.measurements == start
    shown = timeline.advance(10)  # a frame drawn: measured, its own iteration
    assert engine.measurements == start + 1 and shown.metrics_iteration == shown.iteration == 50
