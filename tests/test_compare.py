"""The comparison of two experiments: the second configuration, the runs against separate runs
of the same seeds, the two-column table with the better value marked, and the second run
following the first (without a server)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from somik.arms import ArmSetup
from somik.compare import Comparison, Second, rows, side_by_side
from somik.config import SomikConfig, dumps_config
from somik.errors import ConfigError
from somik.experiment import Experiment
from somik.metrics import LEARN, TRACK, metric
from somik.readout import read_out
from somik.schedule import apply_preset
from somik.som import SomEngine
from somik.tracking import simulate

RTOL, ATOL = 1e-9, 1e-12
"""How close a comparison's numbers are to separate runs': the same computation in the same
order, so equal up to round-off of a differently sliced run (relative, absolute)."""


@pytest.fixture(scope="module")
def arm() -> ArmSetup:
    config = SomikConfig()
    learning = dataclasses.replace(config.learning, rows=5, cols=5, iterations=3000, seed=4)
    return ArmSetup.load(dataclasses.replace(config, learning=learning))


def separate(arm: ArmSetup, config: SomikConfig) -> tuple[dict[str, float], dict[str, float]]:
    """A run of ``config`` on its own: learned in one call, read out, tracked."""
    model = arm.model(arm.path, config.learning)
    snap = SomEngine(arm.chain, arm.path, config.learning, model=model).run()
    traj = read_out(snap, arm.chain, arm.path, config.readout)
    line = np.array([config.path.start, config.path.end], dtype=float)
    result = simulate(arm.chain, traj, config.tracking, config.motors, p_world_line=line)
    return dict(traj.metrics), dict(result.metrics)


def assert_close(got: dict[str, float], want: dict[str, float]) -> None:
    for key, value in want.items():
        if isinstance(value, int | float) and np.isfinite(value):
            assert got[key] == pytest.approx(value, rel=RTOL, abs=ATOL), key


@pytest.mark.parametrize("text", ["unsuitable", "seed=7", "readout=lookup,samples=40",
                                  "fast,kp=30 30 20 10"])
def test_both_runs_equal_separate_runs_of_the_same_seeds(arm: ArmSetup, text: str) -> None:
    comparison = Comparison(Experiment(arm), Second.parse(text))
    comparison.run()
    comparison.track()
    first, second = comparison.values()
    second_config = Second.parse(text).config(arm.config)
    for got, config in ((first, arm.config), (second, second_config)):
        readout, tracking = separate(arm, config)
        assert_close(got, readout)
        assert_close(got, tracking)
    assert comparison.second.config.learning.seed == (7 if "seed" in text else 4)
    assert comparison.second.path is not None
    assert comparison.second.config.path == arm.config.path


def test_the_second_configuration_of_each_kind(arm: ArmSetup, tmp_path) -> None:
    first = arm.config
    second = Second.parse("unsuitable").config(first)
    assert second.learning == apply_preset(first.learning, "unsuitable")
    assert Second.parse("seed=2").config(first).learning.seed == 2
    assert Second.parse("readout=waypoints").config(first).readout.method == "waypoints"
    assert Second.parse("gravity_compensation=on").config(first).tracking.gravity_compensation
    assert Second.parse("kp=1 2 3 4").config(first).tracking.kp == (1.0, 2.0, 3.0, 4.0)
    # a file: its learning, readout and tracking; the first's arm, path and seed
    other = dataclasses.replace(
        SomikConfig(), learning=dataclasses.replace(SomikConfig().learning, rows=7, seed=99),
        readout=dataclasses.replace(SomikConfig().readout, method="lookup"),
        path=dataclasses.replace(SomikConfig().path, phi_end_deg=90.0))
    file = tmp_path / "other.toml"
    file.write_text(dumps_config(other))
    loaded = Second.parse(str(file)).config(first)
    assert loaded.learning.rows == 7 and loaded.readout.method == "lookup"
    assert loaded.learning.seed == first.learning.seed and loaded.path == first.path
    uploaded = Second.of_file("other.toml", file.read_bytes()).config(first)
    assert uploaded == loaded
    assert Second.parse(f"{file},seed=5").config(first).learning.seed == 5


@pytest.mark.parametrize(("text", "words"), [
    ("suitable", "paper, fast, unsuitable"),
    ("", "compare with what"),
    ("missing.toml", "does not exist"),
    ("seed=x", "seed='x': seed is a whole number"),
    ("speed=3", "cannot compare with 'speed=3'"),
    ("rows=0", "learning.rows"),
    ("unsuitable,unsuitable", "cannot compare"),
])
def test_a_bad_second_configuration_is_one_line_saying_what_is_valid(text, words) -> None:
    with pytest.raises(ConfigError) as info:
        Second.parse(text)
    message = str(info.value)
    assert words in message and "\n" not in message


def test_the_better_value_is_marked_by_the_metrics_direction() -> None:
    a = {"quantisation_error_m": 0.002, "coverage": 0.9, "neurons": 100.0,
         "topographic_error": 0.1}
    b = {"quantisation_error_m": 0.010, "coverage": 0.95, "neurons": 100.0,
         "topographic_error": 0.1}
    table = {r.metric.key: r for r in rows(LEARN, a, b)}
    assert table["quantisation_error_m"].better == 0  # lower is better
    assert table["coverage"].better == 1  # higher is better
    assert table["neurons"].better is None  # neither
    assert table["topographic_error"].better is None  # the same
    assert table["quantisation_error_m"].texts == ("2", "10")
    assert metric("settling_time_s").better_of(float("inf"), 0.3) == 1  # never settled
    text = side_by_side(rows(LEARN, a, b), ("paper", "unsuitable"))
    assert "Quantisation error (mm)" in text and "2*" in text and "10*" not in text
    only_one = rows(TRACK, {"rms_error_deg": 1.0}, {})
    assert only_one[0].texts == ("1", "-") and only_one[0].better is None


def test_the_second_run_follows_the_first(arm: ArmSetup) -> None:
    first = Experiment(arm)
    comparison = Comparison(first, Second.parse("unsuitable"))
    second = comparison.second
    first.learn()
    first.learn_slice(500)
    comparison.follow()
    assert second.engine.iteration == 500 and second.snapshot.iteration == 500
    first.pause()
    comparison.follow()
    assert second.trajectory is not None  # read out where the first is
    first.reset()
    comparison.follow()
    assert second.engine.iteration == 0 and second.trajectory is None
    lattice = second.engine
    first.set_tracking(duration_s=1.5)  # a tracking setting: the second's lattice kept
    first.set_readout(samples=30)
    comparison.follow()
    assert second.engine is lattice and second.config.tracking.duration_s == 1.5
    assert second.config.readout.samples == 30
    first.set_learning(rows=4)  # the first's settings: the second's derived again
    comparison.follow()
    assert second.config.learning.rows == 4 and second.engine.iteration == 0
    first.set_path(phi_end_deg=120.0)
    comparison.follow()
    assert second.config.path == first.config.path
    assert second.path.phi_end == pytest.approx(first.path.phi_end)
    first.relearn(first.live_learning(True), keep_frames=False)  # a dragged path's re-learn
    comparison.follow()
    assert second.engine.done and second.trajectory is not None
    first.learn(restart=True)
    first.learn_slice(first.engine.total)
    comparison.follow()
    assert second.engine.done and second.engine.total == 20_000  # the preset's own length
    assert comparison.names == ("paper", "unsuitable")
    assert Second.parse("seed=1").names(first.config) == ("paper", "paper (seed=1)")


def test_learn_compare_prints_both_runs_side_by_side(capsys) -> None:
    from somik.cli import run

    assert run(["learn", "--rows", "4", "--cols", "4", "--compare", "unsuitable,seed=3"]) == 0
    out = capsys.readouterr().out
    assert "paper: 4x4 lattice, 20000 iterations, seed 0" in out
    assert "unsuitable: 4x4 lattice, 20000 iterations, seed 3" in out
    heading = next(line for line in out.splitlines() if line.startswith("metric"))
    assert heading.split() == ["metric", "paper", "unsuitable"]
    assert "Quantisation error (mm)" in out and "*" in out


@pytest.mark.parametrize("value", ["nope", "seed=x", "nothere.toml"])
def test_learn_compare_refuses_a_bad_value_in_one_line(value, capsys) -> None:
    from somik.cli import run

    assert run(["learn", "--compare", value]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("somik: error: ") and "\n" not in err and "compare" in err


def test_every_metric_says_which_value_is_the_better() -> None:
    from somik.metrics import BETTER, HIGHER, LOWER, METRICS

    assert all(m.better in BETTER for m in METRICS.values())
    assert METRICS["coverage"].better == HIGHER and METRICS["settled"].better == HIGHER
    assert METRICS["quantisation_error_m"].better == LOWER
    assert METRICS["neurons"].better == "" and METRICS["iterations"].better == ""
    assert metric("rms_error_deg_elbow").better == LOWER  # a per-joint metric: its metric's
