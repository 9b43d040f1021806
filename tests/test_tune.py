"""somik.tune and ``somik tune``: the schedule family on hand-set parameters, a short study that
beats ``unsuitable``, seeded trials, two processes on one SQLite study, the written TOML, and
the one-line errors (bad storage, unwritable --out, a study of another objective)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import optuna
import pytest

from somik import tune
from somik.arms import ArmSetup
from somik.cli import main, run
from somik.config import (
    TABLE_1,
    LearningConfig,
    Phase,
    SomikConfig,
    dumps_config,
    load_config,
)
from somik.errors import SomikError
from somik.schedule import load_schedule

TINY = SomikConfig(learning=LearningConfig(rows=5, cols=5, iterations=2000))
"""A small lattice and a short run: a trial of two seeds takes a few tens of milliseconds."""

SRC = str(Path(__file__).resolve().parents[1] / "src")


@pytest.fixture(scope="module")
def setup() -> ArmSetup:
    return ArmSetup.load(TINY)


def quiet_optuna() -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)


# -- the family of schedules -------------------------------------------------------------------


REFERENCE = (Phase(10, 4.0, 0.5), Phase(100, 2.0, 0.2), Phase(1000, 0.0, 0.05))


def test_the_reference_parameters_give_the_reference_back() -> None:
    assert tune.schedule_of(tune.REFERENCE_PARAMS, TABLE_1, 20_000) == TABLE_1
    assert tune.schedule_of(tune.REFERENCE_PARAMS, REFERENCE, 1000) == REFERENCE
    for name, (lo, hi, _) in tune.RANGES.items():  # the reference is inside every range
        assert lo <= tune.REFERENCE_PARAMS[name] <= hi


def test_schedule_of_hand_set_parameters() -> None:
    params = {**tune.REFERENCE_PARAMS, "phase_warp": 0.5, "radius_scale": 2.0,
              "radius_floor": 1.0, "alpha_scale": 0.5, "alpha_decay": 0.0}
    rows = tune.schedule_of(params, REFERENCE, 4000)
    assert [p.until for p in rows] == [400, 1265, 4000]  # 4000 * (0.01, 0.1, 1) ** 0.5
    assert [p.radius for p in rows] == [8.0, 4.0, 1.0]  # doubled, floored at 1
    assert [p.alpha for p in rows] == [0.25, 0.25, 0.25]  # halved, no decay
    params.update(alpha_scale=4.0, alpha_decay=2.0)
    assert [p.alpha for p in tune.schedule_of(params, REFERENCE, 4000)] == [1.0, 0.32, 0.02]


def test_schedule_of_keeps_phases_distinct_on_a_short_run() -> None:
    params = {**tune.REFERENCE_PARAMS, "phase_warp": 3.0}
    assert [p.until for p in tune.schedule_of(params, TABLE_1, 7)] == [1, 2, 3, 4, 5, 6, 7]
    with pytest.raises(SomikError, match="at least 7 learning iterations"):
        tune.schedule_of(params, TABLE_1, 6)


# -- studies -------------------------------------------------------------------------------------


def run_study(setup: ArmSetup, settings: tune.TuneConfig, **kwargs) -> tuple[optuna.Study, object]:
    quiet_optuna()
    study = tune.open_study(TINY, settings, tune.open_storage(None), "test")
    return study, tune.search(study, TINY, settings, setup=setup, **kwargs)


def test_a_short_study_beats_unsuitable(setup: ArmSetup) -> None:
    settings = tune.TuneConfig(trials=8, seeds=2)
    _, best = run_study(setup, settings)
    seeds = settings.seed_list(TINY.learning)
    rows = tune.compare(TINY, tune.reference_candidates(TINY.learning, best.learning), seeds,
                        settings.objective, setup)
    by_label = {r.label: r for r in rows}
    assert by_label["tuned"].value == pytest.approx(best.value)  # re-measured: the same runs
    assert best.value < by_label["`unsuitable`"].value
    assert best.learning.iterations == TINY.learning.iterations


def test_the_best_is_no_worse_than_the_reference_on_each_guarded_term(setup: ArmSetup) -> None:
    settings = tune.TuneConfig(trials=8, seeds=2)
    study, best = run_study(setup, settings)
    reference = study.trials[0]
    assert reference.params == tune.REFERENCE_PARAMS and best is not None
    reference_quality = tune.Quality(**reference.user_attrs["quality"])
    for trial in study.trials:  # each trial's constraints: its terms minus the reference's
        shortfall = tune.shortfalls(tune.Quality(**trial.user_attrs["quality"]),
                                    reference_quality)
        assert trial.constraints == pytest.approx(shortfall)
    assert any(max(t.constraints.values()) > 0 for t in study.trials)  # some were infeasible
    feasible = [t for t in study.trials if max(t.constraints.values()) <= 0]
    assert best.number == min(feasible, key=lambda t: t.value).number
    # measured again on the search's seeds, the best against the reference itself
    seeds = settings.seed_list(TINY.learning)
    tuned, ref = tune.compare(TINY, {"tuned": best.learning,
                                     "reference": tune.reference_learning(TINY.learning)},
                              seeds, settings.objective, setup)
    assert tuned.value <= ref.value
    for name in tune.GUARDED:
        assert tuned.quality.terms()[name] <= ref.quality.terms()[name], name


def test_best_of_skips_a_lower_objective_that_is_worse_than_the_reference() -> None:
    quiet_optuna()
    study = optuna.create_study()
    quality = tune.Quality(neurons=25, within_1cm=20.0, dead_units=2.0, spacing_cv=0.5,
                           max_gap_s=0.05, track_rms_deg=3.0, learn_s=0.1)
    worse_cv = dataclasses.replace(quality, spacing_cv=0.6, dead_units=0.0)
    better = dataclasses.replace(quality, within_1cm=21.0)
    rows = [[p.until, p.radius, p.alpha] for p in TINY.learning.schedule]

    def objective(trial: optuna.Trial) -> float:
        q = (quality, worse_cv, better)[trial.number]
        trial.set_user_attr("schedule", rows)
        trial.set_user_attr("quality", dataclasses.asdict(q))
        for name, value in tune.shortfalls(q, quality).items():
            trial.set_constraint(name, value)
        return (1.0, 0.5, 0.9)[trial.number]

    study.optimize(objective, n_trials=1)
    assert tune.best_of(study, TINY.learning).number == 0
    study.optimize(objective, n_trials=1)  # lower objective, larger spacing CV: not the best
    assert tune.shortfalls(worse_cv, quality) == pytest.approx(
        {"miss_fraction": 0.0, "dead_fraction": -0.08, "spacing_cv": 0.1})
    assert tune.best_of(study, TINY.learning).number == 0
    study.optimize(objective, n_trials=1)  # one more neuron on the path, the rest equal
    best = tune.best_of(study, TINY.learning)
    assert (best.number, best.value, best.quality) == (2, 0.9, better)


def test_trials_are_reproducible_with_one_worker(setup: ArmSetup) -> None:
    settings = tune.TuneConfig(trials=4, seeds=1, sampler_seed=7)
    a, _ = run_study(setup, settings)
    b, _ = run_study(setup, settings)
    assert [t.params for t in a.trials] == [t.params for t in b.trials]
    assert [t.value for t in a.trials] == [t.value for t in b.trials]
    c, _ = run_study(setup, dataclasses.replace(settings, sampler_seed=8))
    assert [t.params for t in c.trials][1:] != [t.params for t in a.trials][1:]


def test_stop_ends_the_search_within_one_trial(setup: ArmSetup) -> None:
    asked = []
    reports = []

    def should_stop() -> bool:
        # asked before the search, before each seed, within each learning and tracking run
        # and after each trial: True once trial 1 is in flight (asked 3 times since trial 0)
        asked.extend([1] if reports else [])
        return len(asked) > 3

    study, best = run_study(setup, tune.TuneConfig(trials=50, seeds=3), should_stop=should_stop,
                            on_trial=reports.append)
    states = [t.state for t in study.trials]
    assert states == [optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED]
    assert [r.number for r in reports] == [0, 1] and reports[0].value == best.value


def test_options_search_the_lattice_choices(setup: ArmSetup) -> None:
    study, best = run_study(setup, tune.TuneConfig(trials=3, seeds=1, options=True))
    for name in tune.OPTION_FIELDS:
        assert name in study.trials[-1].params
        assert getattr(best.learning, name) == study.best_trial.params[name]


def test_a_study_refuses_another_objective_or_scenario(setup: ArmSetup) -> None:
    storage = tune.open_storage(None)
    settings = tune.TuneConfig(trials=1, seeds=1)
    tune.open_study(TINY, settings, storage, "s")
    with pytest.raises(tune.TuneError, match="belongs to objective 'waypoints', not 'spacing'"):
        tune.open_study(TINY, dataclasses.replace(settings, objective="spacing"), storage, "s")
    with pytest.raises(tune.TuneError, match="another scenario"):
        tune.open_study(TINY, dataclasses.replace(settings, seeds=2), storage, "s")
    other = dataclasses.replace(TINY, learning=dataclasses.replace(TINY.learning, rows=6))
    with pytest.raises(tune.TuneError, match="another scenario"):
        tune.open_study(other, settings, storage, "s")
    tune.open_study(TINY, settings, storage, "s")  # the same again: resumed


def test_bad_storage_urls_are_one_line_errors() -> None:
    for url in ("notaurl", "foo://bar", "sqlite:////no/such/folder/x.db",
                "postgresql://user:secret@127.0.0.1:1/db"):
        with pytest.raises(tune.TuneError) as info:
            tune.open_storage(url)
        message = str(info.value)
        assert "\n" not in message and "cannot open the study storage" in message
        assert "secret" not in message


# -- the command -----------------------------------------------------------------------------


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    code = run(["tune", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture
def tiny_config(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(dumps_config(TINY))
    return path


def test_cli_writes_a_schedule_that_learn_and_load_config_read(
    tmp_path: Path, tiny_config: Path, capsys
) -> None:
    out = tmp_path / "best.toml"
    db = tmp_path / "study.db"
    code, text, err = run_cli(
        ["--trials", "3", "--seeds", "1", "--config", str(tiny_config), "--storage",
         f"sqlite:///{db}", "--out", str(out), "--quiet"], capsys,
    )
    assert code == 0, err
    assert "| tuned (trial" in text and "| Table 1 (`paper`) |" in text
    assert "waypoint neurons within 1 cm" in text
    schedule = load_schedule(out)
    study = optuna.load_study(study_name="somik-waypoints", storage=f"sqlite:///{db}")
    best = tune.best_of(study, TINY.learning)
    assert schedule == best.learning.schedule
    assert load_config(out).learning == dataclasses.replace(best.learning, seed=0)
    code, text, err = run_cli(  # resumed: three more trials in the same study
        ["--trials", "3", "--seeds", "1", "--config", str(tiny_config), "--storage",
         f"sqlite:///{db}", "--quiet"], capsys,
    )
    assert code == 0 and "6 trials (3 by this process)" in text
    main(["learn", "--schedule", str(out), "--config", str(tiny_config), "--quiet"])


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--storage", "notaurl"], "cannot open the study storage 'notaurl'"),
        (["--out", "{tmp}/file.txt/best.toml"], "Not a directory"),
        (["--out", "{tmp}"], "is a directory"),
        (["--out", "{tmp}/tiny.toml", "--config", "{tmp}/tiny.toml"], "same file as --config"),
        (["--config", "{tmp}/short.toml"], "at least 7 learning iterations"),
    ],
)
def test_cli_bad_input_is_one_line(tmp_path: Path, capsys, args, expected) -> None:
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "tiny.toml").write_text(dumps_config(TINY))
    (tmp_path / "short.toml").write_text("[learning]\niterations = 5\n")  # Table 1 has 7 rows
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    code, _, err = run_cli(["--trials", "1", "--seeds", "1", "--storage",
                            f"sqlite:///{tmp_path}/s.db", *args], capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("somik: error: ") and expected in err
    assert not (tmp_path / "best.toml").exists()


def test_cli_study_of_another_objective_is_one_line(
    tmp_path: Path, tiny_config: Path, capsys
) -> None:
    base = ["--trials", "1", "--seeds", "1", "--config", str(tiny_config), "--storage",
            f"sqlite:///{tmp_path}/s.db", "--study", "mine", "--quiet"]
    assert run_cli(base, capsys)[0] == 0
    code, _, err = run_cli([*base, "--objective", "spacing"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "study 'mine'" in err and "belongs to objective 'waypoints'" in err


@pytest.mark.slow
def test_two_processes_share_one_sqlite_study(tmp_path: Path, tiny_config: Path) -> None:
    url = f"sqlite:///{tmp_path}/shared.db"
    command = [sys.executable, "-m", "somik", "tune", "--trials", "4", "--seeds", "1",
               "--config", str(tiny_config), "--storage", url, "--study", "shared", "--quiet"]
    env = {**os.environ, "PYTHONPATH": SRC}
    workers = [subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True) for _ in range(2)]
    results = [w.communicate(timeout=600) for w in workers]
    for w, (_, err) in zip(workers, results, strict=True):
        assert w.returncode == 0, err
    study = optuna.load_study(study_name="shared", storage=url)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 8
    assert sorted(t.number for t in complete) == list(range(8))


def test_a_foreign_arm_is_tuned_and_is_part_of_the_scenario(
    tmp_path: Path, tiny_config: Path, capsys
) -> None:
    from somik.arms import robots_data_root

    if robots_data_root() is None:
        pytest.skip("example-robot-data (the robots extra) is not installed")
    base = ["--trials", "2", "--seeds", "1", "--config", str(tiny_config), "--storage",
            f"sqlite:///{tmp_path}/s.db", "--study", "arm", "--quiet"]
    code, _, err = run_cli([*base, "--robot", "so100", "--out", str(tmp_path / "b.toml")],
                              capsys)
    assert code == 0, err
    assert "so100" in load_config(tmp_path / "b.toml").robot.urdf.lower()
    code, _, err = run_cli(base, capsys)  # the paper's arm on the SO-100's study
    assert code == 2 and "another scenario" in err


# -- studies that stay whole ---------------------------------------------------------------------


def test_a_study_made_by_another_process_keeps_its_objective(tmp_path: Path) -> None:
    """A process opening a study another has just created (its record not written yet) waits
    for the record and refuses another objective instead of writing its own."""
    quiet_optuna()
    url = f"sqlite:///{tmp_path}/race.db"
    made = optuna.create_study(storage=url, study_name="race", direction="minimize")
    settings = tune.TuneConfig(trials=1, seeds=1, objective="spacing")
    record = {"objective": "spacing", "scenario": tune.scenario_fingerprint(TINY, settings)}
    writer = threading.Timer(0.3, made.set_user_attr, ("somik_tune", record))
    writer.start()
    with pytest.raises(tune.TuneError, match="belongs to objective 'spacing', not 'waypoints'"):
        tune.open_study(TINY, dataclasses.replace(settings, objective="waypoints"),
                        tune.open_storage(url), "race")
    writer.join()
    assert made.user_attrs["somik_tune"]["objective"] == "spacing"


def test_a_killed_trial_is_failed_on_the_next_open_and_the_reference_runs_again(
    tmp_path: Path, setup: ArmSetup, monkeypatch: pytest.MonkeyPatch
) -> None:
    quiet_optuna()
    monkeypatch.setattr(tune.storage, "STALE_AFTER_S", 1)
    url = f"sqlite:///{tmp_path}/killed.db"
    settings = tune.TuneConfig(trials=1, seeds=1)
    study = tune.open_study(TINY, settings, tune.open_storage(url), "k")
    running = study.ask()  # the reference trial, then its process killed: no tell, no beats
    study._storage.record_heartbeat(running._trial_id)
    time.sleep(2.2)  # SQLite's clock counts whole seconds: 2 of them past the 1 s grace
    again = tune.open_study(TINY, settings, tune.open_storage(url), "k")
    states = [t.state for t in again.trials]
    assert states == [optuna.trial.TrialState.FAIL, optuna.trial.TrialState.WAITING]
    best = tune.search(again, TINY, settings, setup=setup)
    assert best is not None and best.number == 1  # the reference, run again
    assert again.trials[1].params == tune.reference_params(TINY.learning, settings)


def test_resumed_and_shared_studies_draw_different_trials(tmp_path: Path, setup: ArmSetup) -> None:
    quiet_optuna()
    url = f"sqlite:///{tmp_path}/shared.db"
    settings = tune.TuneConfig(trials=3, seeds=1)
    first = tune.open_study(TINY, settings, tune.open_storage(url), "r")
    second = tune.open_study(TINY, settings, tune.open_storage(url), "r")  # another process
    tune.search(first, TINY, settings, setup=setup)
    tune.search(second, TINY, settings, setup=setup)  # resumed by the other
    drawn = [tuple(sorted(t.params.items())) for t in first.trials][1:]  # after the reference
    assert len(drawn) == 5 and len(set(drawn)) == 5


def test_a_read_only_study_database_is_one_line(tmp_path: Path, setup: ArmSetup) -> None:
    quiet_optuna()
    path = tmp_path / "ro.db"
    settings = tune.TuneConfig(trials=1, seeds=1)
    tune.open_study(TINY, settings, tune.open_storage(f"sqlite:///{path}"), "ro")
    read_only = tune.open_storage(f"sqlite:///file:{path}?mode=ro&uri=true")
    with pytest.raises(tune.TuneError) as info:
        tune.search(tune.open_study(TINY, settings, read_only, "ro"), TINY, settings,
                    setup=setup)
    assert "readonly database" in str(info.value) and "\n" not in str(info.value)
