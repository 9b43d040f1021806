"""The headless Experiment: every "nothing stale" rule, without a server or a browser."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from somik.arms import ArmSetup
from somik.config import SomikConfig, dumps_config
from somik.errors import ConfigError
from somik.experiment import Changed, Experiment

SHORT = 300
"""Iterations of the learning runs of these tests (Table 1's first phases)."""


@pytest.fixture(scope="module")
def arm() -> ArmSetup:
    config = SomikConfig()
    config = dataclasses.replace(
        config, learning=dataclasses.replace(config.learning, rows=5, cols=5, iterations=SHORT))
    return ArmSetup.load(config)


@pytest.fixture
def exp(arm: ArmSetup) -> Experiment:
    return Experiment(arm)


def learned(exp: Experiment) -> Changed:
    exp.learn()
    return exp.learn_slice(SHORT)


def tracked(exp: Experiment) -> None:
    learned(exp)
    trajectory = exp.ready_to_track()
    assert exp.accept_tracking(exp.simulate(trajectory), trajectory) & Changed.TRACKING


def test_a_new_experiment_is_at_the_seeds_initial_lattice(exp: Experiment) -> None:
    assert exp.engine.iteration == 0 and exp.snapshot.iteration == 0
    assert exp.trajectory is None and exp.result is None
    assert exp.status == "not learned yet: press Learn"


def test_learning_to_the_end_reads_out(exp: Experiment) -> None:
    changed = learned(exp)
    assert changed & Changed.LATTICE and changed & Changed.TRAJECTORY
    assert exp.engine.done and exp.trajectory is not None
    assert exp.status == f"learned: {SHORT} iterations; press Track"


def test_learn_continues_after_pause_and_restarts_when_done(exp: Experiment) -> None:
    exp.learn()
    exp.learn_slice(100)
    assert exp.pause() & Changed.TRAJECTORY  # the paused lattice is read out
    assert exp.status.startswith(f"paused at iteration 100 of {SHORT}")
    assert exp.trajectory is not None
    exp.learn()
    assert exp.engine.iteration == 100 and exp.trajectory is None  # continued
    exp.learn_slice(SHORT)
    exp.learn()
    assert exp.engine.iteration == 0  # a finished run restarts
    exp.learn_slice(10)
    exp.learn(restart=True)
    assert exp.engine.iteration == 0


def test_step_and_reset(exp: Experiment) -> None:
    assert exp.step() & Changed.LATTICE and exp.engine.iteration == 1
    assert exp.status.startswith(f"paused at iteration 1 of {SHORT}")
    exp.learn_slice(SHORT)
    assert not exp.step() & Changed.LATTICE
    assert exp.notes[-1] == ("Step", "learning is complete: Reset or Learn to start again")
    changed = exp.reset()
    assert changed & Changed.LATTICE and changed & Changed.TRAJECTORY
    assert exp.engine.iteration == 0 and exp.trajectory is None and len(exp.timeline) == 1


def test_a_new_path_starts_a_new_lattice_and_drops_trajectory_and_tracking(
    exp: Experiment,
) -> None:
    tracked(exp)
    changed = exp.set_path(start=(0.45, 0.0, 0.35))
    for flag in (Changed.PATH, Changed.LATTICE, Changed.TRAJECTORY, Changed.TRACKING):
        assert changed & flag
    assert exp.engine.iteration == 0 and exp.trajectory is None and exp.result is None
    assert exp.status == "not learned yet (path changed): press Learn"
    assert exp.set_path(start=(0.45, 0.0, 0.35)) == Changed.NOTHING  # the same path


def test_a_refused_path_changes_nothing(exp: Experiment) -> None:
    learned(exp)
    before = (exp.config, exp.path, exp.engine, exp.trajectory)
    with pytest.raises(ConfigError, match="finite"):
        exp.set_path(start=(float("nan"), 0.0, 0.3))
    with pytest.raises(ConfigError, match="must differ"):
        exp.set_path(end=exp.config.path.start)
    assert (exp.config, exp.path, exp.engine, exp.trajectory) == before


def test_new_learning_settings_start_a_new_lattice(exp: Experiment) -> None:
    tracked(exp)
    changed = exp.set_learning(rows=4)
    assert changed & Changed.LEARNING_SETTINGS and changed & Changed.TRACKING
    assert exp.engine.learning.rows == 4 and exp.result is None and exp.trajectory is None
    assert exp.status == "not learned yet (lattice changed): press Learn"
    assert exp.set_learning(rows=4) == Changed.NOTHING
    config = exp.config
    with pytest.raises(ConfigError, match=r"learning\.rows"):
        exp.set_learning(rows=0)
    assert exp.config is config


def test_a_preset_sets_schedule_and_run_length(exp: Experiment) -> None:
    from somik.schedule import PRESETS

    changed = exp.apply_preset("fast")
    assert changed & Changed.LEARNING_SETTINGS and changed & Changed.LATTICE
    assert exp.config.learning.schedule == PRESETS["fast"].phases
    assert exp.engine.total == PRESETS["fast"].iterations
    with pytest.raises(ConfigError, match="paper, fast, unsuitable"):
        exp.apply_preset("quick")


def test_a_new_readout_reads_the_lattice_again_and_drops_tracking(exp: Experiment) -> None:
    assert exp.set_readout(method="lookup") == Changed.LEARNING_SETTINGS  # nothing to re-read
    tracked(exp)
    first = exp.trajectory
    changed = exp.set_readout(method="waypoints")
    assert changed & Changed.TRAJECTORY and changed & Changed.TRACKING
    assert exp.trajectory is not first and exp.trajectory.method == "waypoints"
    assert exp.result is None


def test_tracking_settings_mark_the_run_stale_until_the_next_track(exp: Experiment) -> None:
    assert exp.set_tracking(duration_s=1.0) == Changed.TRACKING_SETTINGS  # no run yet
    tracked(exp)
    assert not exp.tracking_stale
    changed = exp.set_tracking(duration_s=1.5)
    assert changed & Changed.TRACKING_STALE and exp.tracking_stale
    assert exp.result is not None  # kept, its numbers marked as old
    assert not exp.set_tracking(duration_s=1.2) & Changed.TRACKING_STALE  # already said
    trajectory = exp.ready_to_track()
    exp.accept_tracking(exp.simulate(trajectory), trajectory)
    assert not exp.tracking_stale
    before = exp.config
    with pytest.raises(ConfigError):
        exp.set_tracking(kp=(1.0, 2.0))  # not one value per joint
    assert exp.config is before


def test_a_gain_set_by_hand_keeps_the_others(exp: Experiment) -> None:
    drive = exp.gains()
    assert exp.gains_from_arm()
    exp.set_gain("kp", 1, 123.0)
    assert not exp.gains_from_arm()
    kp = np.array(exp.config.tracking.kp)
    assert kp[1] == 123.0 and np.allclose(np.delete(kp, 1), np.delete(drive.kp, 1))
    exp.set_gains_from_arm(True)
    assert exp.gains_from_arm() and np.allclose(exp.gains().kp, drive.kp)
    with pytest.raises(ConfigError, match="kp or kd"):
        exp.set_gain("ki", 0, 1.0)


def test_a_run_of_a_trajectory_that_changed_meanwhile_is_dropped(exp: Experiment) -> None:
    learned(exp)
    trajectory = exp.ready_to_track()
    result = exp.simulate(trajectory)
    exp.set_readout(method="lookup")  # re-read while "simulating"
    changed = exp.accept_tracking(result, trajectory)
    assert not changed & Changed.TRACKING and exp.result is None
    assert exp.notes[-1][1].startswith("tracking dropped")
    assert exp.status.endswith("; press Track")


def test_track_reads_out_an_unfinished_lattice(exp: Experiment) -> None:
    exp.learn()
    exp.learn_slice(50, draw=False)
    assert exp.trajectory is None
    trajectory = exp.ready_to_track()
    assert trajectory is exp.trajectory


def test_a_loaded_config_replaces_everything_but_the_arm(exp: Experiment) -> None:
    tracked(exp)
    other = dataclasses.replace(
        exp.config, learning=dataclasses.replace(exp.config.learning, rows=3, cols=3),
        robot=dataclasses.replace(exp.config.robot, tool_frame="elsewhere"),
    )
    changed = exp.load_config("other.toml", dumps_config(other).encode())
    assert changed & Changed.SETTINGS and changed & Changed.TRACKING and changed & Changed.PATH
    assert exp.config.learning.rows == 3 and exp.engine.learning.rows == 3 and exp.result is None
    assert exp.config.robot == exp.arm.config.robot  # the arm stays
    assert exp.notes and "[robot] section was ignored" in exp.notes[-1][1]
    assert exp.status == "not learned yet (loaded other.toml): press Learn"
    config = exp.config
    for bad in (b"\xff\xfe", b"[learning]\nrows = 0\n", b"x" * 10**6):
        with pytest.raises(ConfigError):
            exp.load_config("bad.toml", bad)
    assert exp.config is config


def test_live_relearn_keeps_the_lattice_until_it_relearns(exp: Experiment) -> None:
    exp.live_relearn = True
    engine = exp.engine
    changed = exp.set_path(end=(0.7, 0.0, 0.3))
    assert changed & Changed.PATH and not changed & Changed.LATTICE and exp.engine is engine
    changed = exp.relearn(exp.live_learning(dragging=False))
    assert changed & Changed.TRAJECTORY and exp.engine.done and exp.trajectory is not None
    assert exp.status.startswith(f"learned: {SHORT} iterations")
    assert len(exp.timeline) > 2  # every frame recorded


def test_while_dragging_the_fast_schedule_is_learned(exp: Experiment) -> None:
    from somik.schedule import PRESETS

    exp.set_learning(iterations=20_000)
    fast = exp.live_learning(dragging=True)
    assert fast.schedule == PRESETS["fast"].phases and fast.rows == exp.config.learning.rows
    assert exp.live_learning(dragging=False) == exp.config.learning


def test_a_dragged_handle_is_projected_into_the_arm_plane(exp: Experiment) -> None:
    path = exp.config.path
    moved = exp.dragged("start", np.array([0.5, 0.2, 0.3]), None, in_plane=True)
    assert moved.start != path.start and exp.config.path == path  # nothing changed yet
    p = np.array(moved.start)
    assert np.allclose(exp.into_arm_plane(p), p, atol=1e-12)  # on the plane
    free = exp.dragged("start", np.array([0.5, 0.2, 0.3]), None, in_plane=False)
    assert free.start == (0.5, 0.2, 0.3)
    with pytest.raises(ConfigError):
        exp.dragged("start", np.array([np.inf, 0.0, 0.0]), None, in_plane=True)


def test_a_tool_frame_must_be_one_the_arm_offers(exp: Experiment) -> None:
    assert exp.set_tool_frame(exp.chain.tool_frame) == Changed.NOTHING
    with pytest.raises(ConfigError, match="tool frame"):
        exp.set_tool_frame("no_such_link")


def test_orientation_is_only_for_a_model_that_learns_it(exp: Experiment) -> None:
    assert exp.path_orientation() is None and exp.tool_rpy_deg() is None
    with pytest.raises(ConfigError, match="no tool orientation"):
        exp.set_tool_rpy("start", (0.0, 0.0, 0.0))


# -- the status line: derived from the state and the view's activity, never set --------------


def test_the_status_line_follows_the_state_through_a_lesson(exp: Experiment) -> None:
    from somik.status import Activity, status_line

    assert status_line(exp, Activity(learning=True)) == f"learning ({SHORT} iterations)"
    tracked(exp)
    end = float(exp.result.t[-1])
    assert exp.status == f"learned: {SHORT} iterations; tracked ({end:.2f} s): press Play"
    playing = status_line(exp, Activity(playing=True, play_t=0.5))
    assert playing == f"learned: {SHORT} iterations; playing the tracking run ({end:.2f} s)"
    assert status_line(exp, Activity(play_t=end)).endswith("Play again, or scrub Time (s)")
    assert "t = 0.50 of" in status_line(exp, Activity(play_t=0.5))
    exp.set_tracking(duration_s=exp.config.tracking.duration_s + 0.5)
    assert exp.status.endswith("tracking run stale (a tracking setting changed): press Track")
    # a preset drops the lattice, the trajectory and the run: nothing of them is left to say
    exp.apply_preset("unsuitable")
    assert exp.status == "not learned yet (lattice changed): press Learn"
    assert exp.result is None and exp.trajectory is None


def test_the_status_line_says_what_the_view_shows_and_does(exp: Experiment) -> None:
    from somik.status import Activity, status_line

    learned(exp)
    scrubbed = status_line(exp, Activity(shown_iteration=50))
    assert scrubbed.startswith(f"showing the lattice at iteration 50 of the {SHORT} learned")
    assert status_line(exp, Activity(shown_iteration=SHORT)).startswith("learned")
    assert status_line(exp, Activity(replaying=True)).startswith("replaying the learning run")
    line = status_line(exp, Activity(simulating=True, recording_s=12.3, tuning="3 of 20 trials"))
    assert line == (f"learned: {SHORT} iterations; tracking: simulating (Pause stops it); "
                    "recording the scene (12 s so far); tuning: 3 of 20 trials")
    # learning that reached its end is learned, even while the stream winds down
    assert status_line(exp, Activity(learning=True)).startswith("learned")


def test_a_recorded_lattice_is_read_out_on_demand(exp: Experiment) -> None:
    learned(exp)
    assert exp.readout_at(SHORT) is exp.trajectory  # the live lattice: the learned readout
    early = exp.readout_at(20)
    assert early is not None and early is exp.readout_at(20)  # kept for the next question
    # twenty iterations in, the lattice is a clump: farther from the path, covering less of it
    m, final = early.metrics, exp.trajectory.metrics
    assert m["quantisation_error_m"] > final["quantisation_error_m"]
    assert m["coverage"] < final["coverage"]
    exp.set_readout(method="lookup")
    assert exp.readout_at(20) is not early  # another readout: read out again


def test_track_says_once_when_the_reference_needs_more_than_a_velocity_limit(
    exp: Experiment,
) -> None:
    from somik.tracking import speed_factor

    exp.set_tracking(duration_s=0.2)  # far too fast for the arm's motors
    tracked(exp)
    factor, j = speed_factor(exp.result.qd_ref, exp.chain.velocity_limit)
    assert factor > 1.0
    notes = [body for title, body in exp.notes if title == "Track"]
    assert len(notes) == 1
    assert f"{factor:.3g} times joint {exp.chain.joint_names[j]}'s velocity limit" in notes[0]
    assert "in 0.2 s" in notes[0] and "Duration (s)" in notes[0]
    within = float(notes[0].split("; ")[1].split(" s keeps")[0])
    assert within > 0.2
    exp.notes.clear()
    trajectory = exp.ready_to_track()
    exp.accept_tracking(exp.simulate(trajectory), trajectory)
    assert not exp.notes  # the same words are not said again at every Track
    exp.set_tracking(duration_s=within)  # the duration it names keeps within the limits
    trajectory = exp.ready_to_track()
    exp.accept_tracking(exp.simulate(trajectory), trajectory)
    assert speed_factor(exp.result.qd_ref, exp.chain.velocity_limit)[0] <= 1.0 + 1e-9
    assert not exp.notes
