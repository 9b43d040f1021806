"""somik.tune and ``somik tune``: the schedule family on hand-set parameters, a search that
finds the schedule a tiny scenario needs, the Pareto front, the pruning rule and a pruned
trial, the picks and the paired comparison on hand-set counts, seeded trials, --jobs workers
and several processes on one SQLite study, a killed study resumed, the written TOML, and the
one-line errors (bad storage, unwritable --out, a study of another objective)."""

from __future__ import annotations

import dataclasses
import importlib
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import optuna
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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
    loads_config,
)
from somik.errors import SomikError
from somik.schedule import apply_preset, load_schedule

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


def run_study(setup: ArmSetup, settings: tune.TuneConfig, config: SomikConfig = TINY,
              **kwargs) -> tuple[optuna.Study, tune.Front | None]:
    quiet_optuna()
    study = tune.open_study(config, settings, tune.open_storage(None), "test")
    return study, tune.search(study, config, settings, setup=setup, **kwargs)


def test_a_short_study_beats_unsuitable(setup: ArmSetup) -> None:
    settings = tune.TuneConfig(trials=8, seeds=2)
    _, front = run_study(setup, settings)
    seeds = settings.seed_list(TINY.learning)
    unsuitable = tune.stats.means(tune.measure_seeds(
        setup, apply_preset(TINY.learning, "unsuitable"), seeds))
    for point in front.front:  # every point of the front is better on three counts at least
        better = [n for n in settings.counts
                  if tune.COUNTS[n].worse_by(point.means[n], unsuitable[n]) < 0]
        assert len(better) >= 3, (point.number, better)
        assert point.learning.iterations == TINY.learning.iterations


SHORT_ORDERING = (Phase(4, 4.0, 0.6), Phase(1500, 0.0, 0.1), Phase(2000, 0.0, 0.02))
"""A schedule whose neighbourhood (N = 4, the whole 5 x 5 lattice) lasts 4 iterations: the
lattice stays tangled (about 12 of 25 neurons within 1 cm, 12 dead units). Its fix is known: a
neighbourhood that lasts, either a longer ordering phase (the family's phase ends warped below
1: ends at 89 with a warp of 0.5, 20 within 1 cm and 5.5 dead on seeds 0-7) or a floor that
keeps N >= 1 in the later phases."""


def test_a_search_finds_the_longer_ordering_phase_a_tiny_scenario_needs() -> None:
    config = dataclasses.replace(TINY, learning=dataclasses.replace(
        TINY.learning, schedule=SHORT_ORDERING))
    setup = ArmSetup.load(config)
    settings = tune.TuneConfig(trials=10, seeds=3, confirm_seeds=8)
    _, front = run_study(setup, settings, config)
    assert front.reference.number == 0
    assert front.reference.learning.schedule == SHORT_ORDERING
    assert front.reference not in front.front
    for point in front.front:  # each keeps a neighbourhood ten times as long or more
        rows = point.learning.schedule
        assert rows[0].until >= 40 or rows[1].radius >= 1.0, rows
    picked = front.pick("dominates-table1")
    assert picked is not None
    confirmation = tune.confirm(config, front, picked, settings, setup)
    verdicts = {r.name: r.verdict for r in confirmation.rows}
    assert verdicts["within_1cm"] == verdicts["dead_units"] == "better", verdicts
    assert confirmation.wins
    assert set(confirmation.seeds).isdisjoint(settings.seed_list(config.learning))


def test_the_front_holds_no_dominated_point_and_every_other_trial_is_dominated(
    setup: ArmSetup
) -> None:
    settings = tune.TuneConfig(trials=10, seeds=2, prune=False)
    study, front = run_study(setup, settings)
    assert len(front.completed) == 10 and len(front.front) >= 1
    means = {p.number: p.means for p in front.completed}
    on_front = {p.number for p in front.front}
    for a in on_front:
        assert not any(tune.stats.dominates(means[b], means[a], settings.counts)
                       for b in means if b != a)
    for a in set(means) - on_front:  # dominated, or the same counts as a point of the front
        assert any(tune.stats.dominates(means[b], means[a], settings.counts)
                   or means[b] == means[a] for b in on_front)
    for t in study.trials:  # the study's values are the counts' means, in the objective's order
        assert t.values == pytest.approx([means[t.number][n] for n in settings.counts])
    assert study.directions == [optuna.study.StudyDirection.MAXIMIZE,
                                *[optuna.study.StudyDirection.MINIMIZE] * 3]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(*[st.integers(0, 4)] * 3), min_size=1, max_size=25))
def test_pareto_front_of_arbitrary_points(rows: list[tuple[int, int, int]]) -> None:
    counts = ("within_1cm", "dead_units", "spacing_cv")
    points = {k: dict(zip(counts, map(float, r), strict=True)) for k, r in enumerate(rows)}
    front = tune.stats.pareto_front(points, counts)
    assert front
    for a in front:
        assert not any(tune.stats.dominates(points[b], points[a], counts) for b in points)
    for a in set(points) - set(front):
        assert any(tune.stats.dominates(points[b], points[a], counts)
                   or points[b] == points[a] for b in front)


def per_seed(**columns: list[float]) -> list[dict[str, float]]:
    names = list(columns)
    return [dict(zip(names, values, strict=True)) for values in zip(*columns.values(),
                                                                     strict=True)]


REFERENCE_RUNS = per_seed(within_1cm=[20, 21, 20, 21, 20, 21], dead_units=[4, 5, 4, 5, 4, 5],
                          spacing_cv=[0.50, 0.52, 0.48, 0.50, 0.51, 0.49])


def test_the_pruning_rule_on_hand_set_counts() -> None:
    counts = ("within_1cm", "dead_units", "spacing_cv")
    same = REFERENCE_RUNS[:3]
    assert tune.stats.prune_reason(counts, same, REFERENCE_RUNS) is None
    far_worse = per_seed(within_1cm=[14, 15, 14], dead_units=[9, 10, 9],
                         spacing_cv=[0.9, 0.95, 0.9])
    reason = tune.stats.prune_reason(counts, far_worse, REFERENCE_RUNS)
    assert reason is not None and "after 3 seeds" in reason and "dead units" in reason
    # as bad on dead units, but clearly better on the spacing CV: a trade-off, kept
    trade = per_seed(within_1cm=[20, 21, 20], dead_units=[9, 10, 9],
                     spacing_cv=[0.30, 0.31, 0.30])
    assert tune.stats.prune_reason(counts, trade, REFERENCE_RUNS) is None
    # worse by a hair less than the noise: kept (one dead unit more on one seed of three)
    slightly = per_seed(within_1cm=[20, 21, 20], dead_units=[5, 5, 4],
                        spacing_cv=[0.50, 0.52, 0.48])
    assert tune.stats.prune_reason(counts, slightly, REFERENCE_RUNS) is None


def test_a_pruned_trial_stops_after_the_seeds_it_needed(setup: ArmSetup) -> None:
    config = dataclasses.replace(TINY, learning=dataclasses.replace(
        TINY.learning, schedule=tune.schedule_of(tune.REFERENCE_PARAMS, TABLE_1, 2000)))
    settings = tune.TuneConfig(trials=12, seeds=6, prune_after=2)
    reports: list[tune.TrialReport] = []
    study, front = run_study(setup, settings, config, on_trial=reports.append)
    pruned = [t for t in study.trials if t.state == optuna.trial.TrialState.PRUNED]
    assert pruned, "no trial of 12 was pruned"
    for t in pruned:
        runs = t.user_attrs["per_seed"]
        assert 2 <= len(runs) < 6 and "worse than the reference" in t.user_attrs["pruned"]
        ref = list(front.reference.per_seed)
        assert tune.stats.prune_reason(settings.counts, runs, ref) is not None
        assert tune.stats.prune_reason(settings.counts, runs[:-1], ref) is None or \
            len(runs) == 2  # pruned at the first seed the rule allowed
    by_number = {r.number: r for r in reports}
    assert all(by_number[t.number].pruned and by_number[t.number].seeds < 6 for t in pruned)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert all(len(t.user_attrs["per_seed"]) == 6 for t in complete)


def test_picks_on_hand_set_points() -> None:
    counts = ("within_1cm", "dead_units", "spacing_cv")
    ref = REFERENCE_RUNS
    shift = lambda **d: [{k: v + d.get(k, 0.0) for k, v in r.items()} for r in ref]  # noqa: E731
    front = {
        1: shift(within_1cm=1.0),  # one neuron more within 1 cm, the rest equal: dominates
        2: shift(within_1cm=3.0, spacing_cv=0.005),  # more within 1 cm, a hair worse CV
        3: shift(spacing_cv=-0.2, dead_units=3.0),  # much better CV, many more dead units
        4: shift(within_1cm=0.5, dead_units=-0.5),  # dominates, by less each
    }
    assert tune.stats.pick("dominates-table1", front, ref, counts) == 1
    assert tune.stats.pick("ahead-of-table1", front, ref, counts) == 2  # a large lead, a hair
    assert tune.stats.pick("best-within-1cm", front, ref, counts) == 2  # CV within its noise
    assert tune.stats.pick("best-spacing-cv", front, ref, counts) is None  # dead: too many
    assert tune.stats.pick("best-dead-units", front, ref, counts) == 4
    assert tune.stats.pick("dominates-table1", {3: front[3]}, ref, counts) is None
    with pytest.raises(SomikError, match="use --objective tracking"):
        tune.stats.pick("best-tracking", front, ref, counts)


def test_the_paired_comparison_says_better_no_different_or_worse() -> None:
    rng = np.random.default_rng(3)
    ref = per_seed(within_1cm=list(rng.integers(88, 95, 20).astype(float)),
                   dead_units=list(rng.integers(8, 12, 20).astype(float)),
                   spacing_cv=list(rng.normal(0.45, 0.03, 20)))
    mine = [{"within_1cm": r["within_1cm"] + 2.0, "dead_units": r["dead_units"] + 1.0,
             "spacing_cv": r["spacing_cv"] + rng.normal(0.0, 0.01)} for r in ref]
    rows = {r.name: r for r in tune.stats.paired_comparison(
        ("within_1cm", "dead_units", "spacing_cv"), mine, ref)}
    assert rows["within_1cm"].verdict == "better" and rows["within_1cm"].difference == 2.0
    assert rows["dead_units"].verdict == "worse"
    assert rows["spacing_cv"].verdict == "no different"
    assert rows["spacing_cv"].low < 0 < rows["spacing_cv"].high
    again = tune.stats.paired_comparison(("spacing_cv",), mine, ref)  # seeded: the same
    assert (again[0].low, again[0].high) == (rows["spacing_cv"].low, rows["spacing_cv"].high)


def test_importance_waits_for_enough_completed_trials(setup: ArmSetup) -> None:
    settings = tune.TuneConfig(trials=4, seeds=1, prune=False)
    study, _ = run_study(setup, settings)
    assert tune.importance(study, settings.counts) == {}
    assert tune.IMPORTANCE_MIN_TRIALS >= 20


def test_n_is_whole_in_every_family_member() -> None:
    params = {**tune.REFERENCE_PARAMS, "radius_scale": 0.73, "radius_floor": 1}
    rows = tune.schedule_of(params, TABLE_1, 20_000)
    assert all(float(p.radius).is_integer() for p in rows)
    assert [p.radius for p in rows][:3] == [15.0, 12.0, 8.0]  # 0.73 x (20, 16, 11), rounded


def test_trials_are_reproducible_with_one_worker(setup: ArmSetup) -> None:
    settings = tune.TuneConfig(trials=4, seeds=1, sampler_seed=7)
    a, _ = run_study(setup, settings)
    b, _ = run_study(setup, settings)
    assert [t.params for t in a.trials] == [t.params for t in b.trials]
    assert [t.values for t in a.trials] == [t.values for t in b.trials]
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

    study, front = run_study(setup, tune.TuneConfig(trials=50, seeds=3),
                             should_stop=should_stop, on_trial=reports.append)
    states = [t.state for t in study.trials]
    assert states == [optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL]
    assert study.trials[1].user_attrs["stopped"]  # stopped, not pruned by the rule
    assert [r.number for r in reports] == [0] and reports[0].means == front.reference.means


def test_options_search_the_lattice_choices(setup: ArmSetup) -> None:
    study, front = run_study(setup, tune.TuneConfig(trials=3, seeds=1, options=True))
    for name in tune.OPTION_FIELDS:
        assert name in study.trials[-1].params
        for point in front.points:
            assert getattr(point.learning, name) == study.trials[point.number].params[name]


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
    base = ["--seeds", "2", "--prune-after", "1", "--confirm-seeds", "4", "--config",
            str(tiny_config), "--storage", f"sqlite:///{db}", "--jobs", "1", "--quiet"]
    code, text, err = run_cli(["--trials", "6", *base, "--pick", "best-within-1cm", "--out",
                               str(out), "--plot", str(tmp_path / "front.png"), "--table",
                               str(tmp_path / "results.md")], capsys)
    assert code in (0, 1), err
    assert "| Table 1 (trial 0) |" in text and "waypoint neurons within 1 cm" in text
    assert "judged on 2 seeds" in text
    study = optuna.load_study(study_name="somik-waypoints", storage=f"sqlite:///{db}")
    front = tune.front_of(study, TINY, tune.TuneConfig(seeds=2, prune_after=1))
    candidates = front.candidates("best-within-1cm", 5)
    winner = re.search(r"^--pick best-within-1cm: trial (\d+)$", text, re.MULTILINE)
    if not candidates:
        assert code == 1 and "not written: no point for --pick best-within-1cm" in text
        assert not out.exists() and winner is None
    elif winner is None:  # candidates, none confirmed on the 4 fresh seeds
        assert code == 1 and "Table 1 stands" in text and not out.exists()
        assert "beat Table 1 on 4 fresh seeds" in text
    else:
        picked = next(p for p in candidates if p.number == int(winner[1]))
        assert code == 0 and "95 % interval" in text and "verdict" in text
        assert "# confirmed: better than Table 1 on 4 fresh seeds" in out.read_text()
        assert load_schedule(out) == picked.learning.schedule
        assert load_config(out).learning == dataclasses.replace(picked.learning, seed=0)
        main(["learn", "--schedule", str(out), "--config", str(tiny_config), "--quiet"])
    assert (tmp_path / "front.png").stat().st_size > 10_000
    block = (tmp_path / "results.md").read_text()
    assert block.startswith(tune.report.BEGIN) and "| Table 1 (trial 0) |" in block
    assert "parameter importance is shown once 30 trials" in text
    code, text, err = run_cli(["--trials", "3", *base], capsys)  # resumed: three more trials
    assert code == 0, err
    assert "3 run now by 1 worker" in text
    assert len(optuna.load_study(study_name="somik-waypoints",
                                 storage=f"sqlite:///{db}").trials) == 9


def test_cli_words_count_one_seed_and_one_worker(tmp_path: Path, tiny_config: Path,
                                                 capsys) -> None:
    code, text, err = run_cli(["--trials", "2", "--seeds", "1", "--config", str(tiny_config),
                               "--storage", f"sqlite:///{tmp_path}/s.db", "--jobs", "1",
                               "--quiet"], capsys)
    assert code == 0, err
    assert "judged on 1 seed," in text and "1 seeds" not in text
    assert "by 1 worker in" in text and "judged on 1 seed (" in text


def short_ordering() -> SomikConfig:
    return dataclasses.replace(TINY, learning=dataclasses.replace(
        TINY.learning, schedule=SHORT_ORDERING))


def fake_fresh_runs(monkeypatch: pytest.MonkeyPatch, reference: LearningConfig,
                    shift: Callable[[LearningConfig], dict[str, float]]) -> list[LearningConfig]:
    """The confirmation's runs replaced by hand-set counts: the reference's from
    REFERENCE_RUNS-like values, a candidate's shifted by ``shift(its learning)``; returns the
    learning configurations measured, in order."""
    measured: list[LearningConfig] = []
    base = [{"within_1cm": 20.0 + k % 2, "dead_units": 4.0 + k % 2,
             "spacing_cv": 0.5 + 0.01 * (k % 3), "max_gap_s": 0.07 + 0.001 * (k % 2),
             "track_rms_deg": 1.0, "learn_s": 0.0} for k in range(40)]

    def measure_seeds(setup, learning, seeds, should_stop=None):
        measured.append(learning)
        d = {} if learning == reference else shift(learning)
        return [{n: v + d.get(n, 0.0) for n, v in base[k].items()} for k in range(len(seeds))]

    monkeypatch.setattr(importlib.import_module("somik.tune.confirm"), "measure_seeds",
                        measure_seeds)
    return measured


def hand_front(points: dict[int, dict[str, float]]) -> tune.Front:
    """A front of hand-set points (number -> shift from the reference on the search's
    seeds), each with a schedule of its own."""
    ref_runs = [{**r, "max_gap_s": 0.07} for r in REFERENCE_RUNS]
    reference = tune.Point(0, TINY.learning, tuple(ref_runs))
    made = [tune.Point(n, dataclasses.replace(TINY.learning, schedule=(
        Phase(10, 4.0, 0.5), Phase(2000, 0.0, 0.01 * n))),
        tuple({k: v + d.get(k, 0.0) for k, v in r.items()} for r in ref_runs))
        for n, d in points.items()]
    return tune.Front(reference, (reference, *made), tuple(made), tune.OBJECTIVES["waypoints"])


def test_the_winner_is_a_confirmed_point_not_a_better_looking_unconfirmed_one(
    monkeypatch: pytest.MonkeyPatch
) -> None:
    front = hand_front({
        1: {"within_1cm": 4.0, "dead_units": -2.0},  # far ahead on the search's seeds
        2: {"within_1cm": 1.0},  # ahead by one neuron
        3: {"spacing_cv": 0.3},  # worse: not a candidate of ahead-of-table1
    })
    settings = tune.TuneConfig(seeds=6, confirm_seeds=20, confirm_points=5)
    assert [p.number for p in front.candidates("ahead-of-table1")] == [1, 2]
    measured = fake_fresh_runs(monkeypatch, TINY.learning, lambda learning: {
        # on fresh seeds trial 1 keeps its lead on the neurons but spaces them worse
        1: {"within_1cm": 3.0, "spacing_cv": 0.1},
        2: {"within_1cm": 1.0},  # a lead of one neuron on every seed: confirmed
    }[round(learning.schedule[1].alpha * 100)])
    outcome = tune.confirm_front(TINY, front, "ahead-of-table1", settings, setup=object())
    assert measured[0] == TINY.learning and measured.count(TINY.learning) == 1  # once
    assert outcome.seeds == tuple(range(1000, 1020))
    first, second = outcome.confirmations
    assert first.point.number == 1 and not first.wins
    assert first.verdicts("better") == ("within_1cm",) and first.verdicts("worse") == (
        "spacing_cv",)
    assert second.wins and outcome.confirmed == (second,)
    assert outcome.winner is second
    words = tune.verdict_line(outcome, front)
    assert "1 beat Table 1; the winner, trial 2" in words
    table = tune.outcome_markdown(front, outcome)
    assert "| trial 1 | +3 [+3, +3] better |" in table and "| winner |" in table
    # with the winner's lead gone too, none is confirmed: Table 1 stands, in words
    fake_fresh_runs(monkeypatch, TINY.learning, lambda learning: {
        1: {"within_1cm": 3.0, "spacing_cv": 0.1}, 2: {}}[
        round(learning.schedule[1].alpha * 100)])
    outcome = tune.confirm_front(TINY, front, "ahead-of-table1", settings, setup=object())
    assert outcome.winner is None
    words = tune.verdict_line(outcome, front)
    assert "None of the 2 candidates of --pick ahead-of-table1 beats Table 1" in words
    assert "trial 1 is better on waypoint neurons within 1 cm of the path and worse on " \
        "waypoint spacing CV" in words and "trial 2 is no different on every count" in words
    assert "Table 1 stands" in words and "Table 1 is off the front" in words


def test_a_win_must_be_on_within_1cm_dead_units_or_spacing_cv(
    monkeypatch: pytest.MonkeyPatch
) -> None:
    front = hand_front({1: {"max_gap_s": -0.01}})  # better on the largest gap alone
    settings = tune.TuneConfig(seeds=6, confirm_seeds=20)
    fake_fresh_runs(monkeypatch, TINY.learning, lambda _: {"max_gap_s": -0.01})
    for rule, wins in (("ahead-of-table1", False), ("best-largest-gap", True)):
        outcome = tune.confirm_front(TINY, front, rule, settings, setup=object())
        (only,) = outcome.confirmations
        assert only.verdicts("better") == ("max_gap_s",) and only.wins is wins, rule


def test_cli_writes_nothing_when_no_candidate_is_confirmed(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A search whose front beats Table 1 on the search's seeds (the tiny scenario's short
    ordering phase), its candidates made worse than Table 1 on the fresh seeds by hand: exit
    1, no file, and the words name the counts; --out-anyway writes the best, marked."""
    config = short_ordering()
    path = tmp_path / "short.toml"
    path.write_text(dumps_config(config))
    fake_fresh_runs(monkeypatch, tune.reference_learning(config.learning),
                    lambda _: {"within_1cm": 2.0, "dead_units": 1.0})
    out = tmp_path / "best.toml"
    base = ["--trials", "8", "--seeds", "3", "--config", str(path), "--storage",
            f"sqlite:///{tmp_path}/s.db", "--jobs", "1", "--quiet", "--confirm-points", "2",
            "--out", str(out)]
    code, text, err = run_cli(base, capsys)
    assert code == 1, err
    assert not out.exists()
    assert "none of the 2 candidates of --pick ahead-of-table1 beat Table 1 on 20 fresh " \
        "seeds" in text
    assert "is better on waypoint neurons within 1 cm of the path and worse on dead units " \
        "(neurons)" in text
    assert "Table 1 stands. Table 1 is off the front of the search's seeds" in text
    assert "of processor time" in text and "the confirmation took" in text
    assert not re.search(r"^--pick \S+: trial \d+$", text, re.MULTILINE)
    code, text, err = run_cli([*base[:1], "1", *base[2:], "--out-anyway"], capsys)
    assert code == 1, err
    written = out.read_text()
    assert written.splitlines()[1].startswith("# NOT CONFIRMED: it did not beat Table 1 on "
                                              "20 fresh seeds")
    assert load_schedule(out) != config.learning.schedule
    assert "did NOT beat Table 1" in text


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--storage", "notaurl"], "cannot open the study storage 'notaurl'"),
        (["--out", "{tmp}/file.txt/best.toml"], "Not a directory"),
        (["--out", "{tmp}"], "is a directory"),
        (["--out", "{tmp}/tiny.toml", "--config", "{tmp}/tiny.toml"], "same file as --config"),
        (["--config", "{tmp}/short.toml"], "at least 7 learning iterations"),
        (["--pick", "best-tracking"], "use --objective tracking"),
        (["--jobs", "0"], "--jobs must be in [1, 256]"),
        (["--plot", "{tmp}"], "is a directory"),
    ],
)
def test_cli_bad_input_is_one_line(tmp_path: Path, capsys, args, expected) -> None:
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "tiny.toml").write_text(dumps_config(TINY))
    (tmp_path / "short.toml").write_text("[learning]\niterations = 5\n")  # Table 1 has 7 rows
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    code, _, err = run_cli(["--trials", "1", "--seeds", "1", "--jobs", "1", "--storage",
                            f"sqlite:///{tmp_path}/s.db", *args], capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("somik: error: ") and expected in err
    assert not (tmp_path / "best.toml").exists()


def test_cli_study_of_another_objective_is_one_line(
    tmp_path: Path, tiny_config: Path, capsys
) -> None:
    base = ["--trials", "1", "--seeds", "1", "--config", str(tiny_config), "--storage",
            f"sqlite:///{tmp_path}/s.db", "--study", "mine", "--jobs", "1", "--quiet"]
    assert run_cli(base, capsys)[0] == 0
    code, _, err = run_cli([*base, "--objective", "spacing"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "study 'mine'" in err and "belongs to objective 'waypoints'" in err


@pytest.mark.slow
def test_two_processes_share_one_sqlite_study(tmp_path: Path, tiny_config: Path) -> None:
    url = f"sqlite:///{tmp_path}/shared.db"
    command = [sys.executable, "-m", "somik", "tune", "--trials", "4", "--seeds", "1",
               "--config", str(tiny_config), "--storage", url, "--study", "shared", "--jobs",
               "1", "--quiet"]
    env = {**os.environ, "PYTHONPATH": SRC}
    workers = [subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True) for _ in range(2)]
    results = [w.communicate(timeout=600) for w in workers]
    for w, (_, err) in zip(workers, results, strict=True):
        assert w.returncode == 0, err
    study = optuna.load_study(study_name="shared", storage=url)
    finished = [t for t in study.trials if t.state in FINISHED]
    assert len(finished) == 8
    assert sorted(t.number for t in finished) == list(range(8))


FINISHED = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)


def test_jobs_2_completes_the_asked_trials_once_each(tmp_path: Path, tiny_config: Path) -> None:
    url = f"sqlite:///{tmp_path}/jobs.db"
    done = subprocess.run(
        [sys.executable, "-m", "somik", "tune", "--trials", "6", "--seeds", "2", "--config",
         str(tiny_config), "--storage", url, "--study", "jobs", "--jobs", "2", "--quiet",
         "--confirm-seeds", "2"],
        env={**os.environ, "PYTHONPATH": SRC}, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "6 run now by 2 workers" in done.stdout
    study = optuna.load_study(study_name="jobs", storage=url)
    assert sorted(t.number for t in study.trials) == list(range(6))
    assert all(t.state in FINISHED for t in study.trials)
    params = [tuple(sorted(t.params.items())) for t in study.trials]
    assert len(set(params)) == 6  # each worker drew its own


@pytest.mark.parametrize("how", ["SIGKILL", "SIGINT"])
def test_a_killed_or_interrupted_study_resumes_with_every_finished_trial(
    tmp_path: Path, tiny_config: Path, how: str
) -> None:
    """``kill -9`` of the command and its workers mid-search (no goodbye), or Ctrl-C (SIGINT
    to them all, as a terminal sends it), then the same command again: the trials finished
    before are all there, and the new run adds its own."""
    import signal

    url = f"sqlite:///{tmp_path}/killed.db"
    command = [sys.executable, "-m", "somik", "tune", "--seeds", "2", "--config",
               str(tiny_config), "--storage", url, "--study", "k", "--jobs", "2", "--quiet",
               "--confirm-seeds", "2"]
    env = {**os.environ, "PYTHONPATH": SRC}
    first = subprocess.Popen(  # Ctrl-C as in a terminal: SIGINT not ignored, as it is in the
        [*command, "--trials", "1000"], env=env, start_new_session=True,  # background
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    quiet_optuna()

    def finished() -> list[int]:
        try:
            study = optuna.load_study(study_name="k", storage=url)
        except (KeyError, ValueError, optuna.exceptions.StorageInternalError):
            return []
        return sorted(t.number for t in study.trials if t.state in FINISHED)

    deadline = time.monotonic() + 300
    while len(finished()) < 4 and time.monotonic() < deadline and first.poll() is None:
        time.sleep(0.2)
    os.killpg(first.pid, getattr(signal, how))
    _, err = first.communicate(timeout=120)
    before = finished()
    assert len(before) >= 4
    study = optuna.load_study(study_name="k", storage=url)
    if how == "SIGINT":  # the workers stopped: their trials in flight failed, "stopped"
        assert first.returncode == 130 and "keeps every finished trial" in err
        failed = [t for t in study.trials if t.state == optuna.trial.TrialState.FAIL]
        assert all(t.user_attrs.get("stopped") for t in failed)
        assert not [t for t in study.trials if t.state == optuna.trial.TrialState.RUNNING]
    again = subprocess.run([*command, "--trials", "3"], env=env, capture_output=True,
                           text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    after = finished()
    assert set(before) <= set(after) and len(after) == len(before) + 3


def test_a_foreign_arm_is_tuned_and_is_part_of_the_scenario(
    tmp_path: Path, tiny_config: Path, capsys
) -> None:
    from somik.arms import robots_data_root

    if robots_data_root() is None:
        pytest.skip("example-robot-data (the robots extra) is not installed")
    base = ["--trials", "2", "--seeds", "1", "--config", str(tiny_config), "--storage",
            f"sqlite:///{tmp_path}/s.db", "--study", "arm", "--jobs", "1", "--quiet"]
    out = tmp_path / "b.toml"
    code, _, err = run_cli([*base, "--robot", "so100", "--out", str(out)], capsys)
    assert code in (0, 1), err  # 1: no point beat the reference, nothing written
    from somik.cli.flags import effective_config

    config = effective_config(TINY, robot="so100")
    study = optuna.load_study(study_name="arm", storage=f"sqlite:///{tmp_path}/s.db")
    front = tune.front_of(study, config, tune.TuneConfig(seeds=1))
    written = out.read_text() if code == 0 else tune.point_toml(config, front.reference, "arm",
                                                                "dominates-table1")
    robot = loads_config(written).robot  # the arm by its name, or its URDF's path
    assert "so100" in (robot.name + robot.urdf).lower()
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
    storage = tune.open_storage(url)
    study = tune.open_study(TINY, settings, storage, "k")
    with pytest.warns(UserWarning, match="Heartbeat"):  # Optuna: heartbeats suit optimize()
        running = study.ask()  # the reference trial, then its process killed: no tell
    with tune.heartbeat(storage, study, running):
        pass  # one beat, the last
    time.sleep(2.2)  # SQLite's clock counts whole seconds: 2 of them past the 1 s grace
    again = tune.open_study(TINY, settings, tune.open_storage(url), "k")
    states = [t.state for t in again.trials]
    assert states == [optuna.trial.TrialState.FAIL, optuna.trial.TrialState.WAITING]
    front = tune.search(again, TINY, settings, setup=setup)
    assert front is not None and front.reference.number == 1  # the reference, run again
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


def test_the_docs_hold_one_generated_tune_block_with_its_front_and_comparison() -> None:
    """docs/algorithm.md's results come from ``somik tune --table`` (200 trials: too slow to
    run here); the block is there once, whole, and rewritable between its markers."""
    from somik.metrics_table import replace_block

    text = (Path(__file__).resolve().parents[1] / "docs" / "algorithm.md").read_text()
    assert text.count(tune.report.BEGIN) == 1 and text.count(tune.report.END) == 1
    block = text[text.index(tune.report.BEGIN):text.index(tune.report.END)]
    assert "Generated by `somik tune --trials 200" in block
    assert "| Table 1 (trial 0) |" in block and "95 % interval" in block
    assert "fresh seeds" in block and "load average" in block and "processor time" in block
    assert "the winner, trial" in block or "Table 1 stands" in block
    again = replace_block(text, "x\n", tune.report.BEGIN, tune.report.END)
    assert tune.report.BEGIN + "\nx\n" + tune.report.END in again


def test_the_study_words_show_the_reference_schedule_it_used() -> None:
    """A run shorter than Table 1's 20,000 iterations is measured against Table 1's rows with
    their phase ends scaled to the run: the study's words say those, not Table 1's."""
    from somik.tune.describe import study_words

    words = study_words(TINY, tune.TuneConfig(seeds=1))
    used = tune.reference_learning(TINY.learning).schedule
    assert words["somik reference schedule"].startswith(f"until {used[0].until:,}: N 20")
    assert "until 2,000: N 0" in words["somik reference schedule"]
    assert "20,000" not in words["somik reference schedule"]
    assert "on up to 1 seed (0)" in words["somik trial"]
