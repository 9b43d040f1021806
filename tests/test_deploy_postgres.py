"""Searches across processes on a real PostgreSQL (docs/deploy.md, "Searches across machines"):
a throw-away server of its own (:class:`services.Postgres`), then several ``somik tune``
processes on one study through it, as separate machines would run them (each ``--jobs 1``: one
process, one worker), and one ``--jobs 2`` run whose workers share the study. What a command
reports (the Pareto front, each row's counts, the picked trial) is checked against what Optuna
reads back from the database (``optuna.load_study``: ``front_of`` on it, ``best_trials``)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import optuna
import pytest

from services import Postgres, postgres
from somik import tune
from somik.arms import ArmSetup
from somik.config import LearningConfig, SomikConfig, dumps_config, load_config
from somik.schedule import load_schedule

pytestmark = pytest.mark.slow

TINY = SomikConfig(learning=LearningConfig(rows=5, cols=5, iterations=2000))
SRC = str(Path(__file__).resolve().parents[1] / "src")
HEADER = re.compile(r"study '(?P<study>[^']+)' in (?P<where>\S+): (?P<judged>\d+) trials judged "
                    r"on (?P<seeds>\d+) seeds?, (?P<pruned>\d+) pruned early \((?P<mine>\d+) run "
                    r"now by (?P<workers>\d+) workers? in \d+ s\)")
ROW = re.compile(r"^\| (?:Table 1 \()?trial (?P<number>\d+)\)? \| (?P<cells>.*) \| "
                 r"(?P<marks>[^|]*) \|$", re.MULTILINE)
PICKED = re.compile(r"^--pick (?P<rule>\S+): trial (?P<number>\d+)$", re.MULTILINE)
CANDIDATES = re.compile(r"^candidates of --pick \S+ \(the best first on the search's seeds\): "
                        r"trials? ([\d, ]+);", re.MULTILINE)


@dataclass(frozen=True)
class Report:
    """What one ``somik tune`` printed: its first line, the front's table, the candidates of
    the pick and the winner (confirmed on the fresh seeds)."""

    study: str
    judged: int
    pruned: int
    mine: int
    workers: int
    columns: tuple[str, ...]
    rows: dict[int, tuple[tuple[str, ...], str]]
    candidates: tuple[int, ...]
    picked: int | None

    @property
    def front(self) -> set[int]:
        return {n for n, (_, marks) in self.rows.items() if "on the front" in marks}


def reported(out: str) -> Report:
    found = HEADER.search(out)
    assert found is not None, out
    table = out[out.index("Pareto front of"):].split("\n\n")[1]  # the front's table alone
    columns = tuple(c.strip() for c in table.splitlines()[0].strip("|").split("|"))[1:-1]
    rows = {int(m["number"]): (tuple(c.strip() for c in m["cells"].split("|")), m["marks"])
            for m in ROW.finditer(table)}
    listed = CANDIDATES.search(out)
    candidates = () if listed is None else tuple(int(n) for n in listed[1].split(", "))
    picked = PICKED.search(out)
    assert (listed is None) == ("No point of the front qualifies for --pick" in out), out
    assert (picked is None) == (listed is None or "Table 1 stands" in out), out
    return Report(found["study"], int(found["judged"]), int(found["pruned"]),
                  int(found["mine"]), int(found["workers"]), columns, rows, candidates,
                  None if picked is None else int(picked["number"]))


def check_against_database(report: Report, study: optuna.Study, settings: tune.TuneConfig,
                           rule: str = "ahead-of-table1") -> tune.Front:
    """``report`` says what ``study``, read back from the database, holds: the same trials,
    the same front (``front_of`` and Optuna's ``best_trials``), each shown row the trial's
    stored values, the same pick; each front point's schedule what its parameters make."""
    front = tune.front_of(study, TINY, settings)
    assert front is not None
    assert report.study == study.study_name
    assert (report.judged, report.pruned) == (len(front.completed),
                                              len(front.points) - len(front.completed))
    assert report.columns == tuple(tune.COUNTS[c].label for c in settings.counts)
    on_front = {p.number for p in front.front}
    assert report.front == on_front and front.reference.number in report.rows
    assert set(report.rows) == on_front | {front.reference.number}
    best = study.best_trials  # Optuna's own Pareto front of the stored values
    assert on_front <= {t.number for t in best}
    front_values = {tuple(study.trials[n].values) for n in on_front}
    assert {tuple(t.values) for t in best} == front_values  # the rest: ties of a front point
    for number, (cells, _) in report.rows.items():
        assert cells == tuple(f"{v:.3g}" for v in study.trials[number].values), number
    for point in front.front:
        trial = study.trials[point.number]
        assert point.learning.schedule == tune.schedule_of(
            trial.params, TINY.learning.schedule, TINY.learning.iterations)
    candidates = tuple(p.number for p in front.candidates(rule, settings.confirm_points))
    assert report.candidates == candidates
    assert report.picked is None or report.picked in candidates  # the winner: one of them
    return front


@pytest.fixture(scope="module")
def server() -> Iterator[Postgres]:
    with postgres() as pg:
        yield pg


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("pg") / "tiny.toml"
    path.write_text(dumps_config(TINY))
    return path


def tune_command(url: str, study: str, config: Path, *args: str, jobs: int = 1) -> list[str]:
    """``somik tune`` on the tiny scenario: one seed a trial, a short fresh-seed comparison,
    ``jobs`` worker processes (1: the process runs its trials itself, as one machine would)."""
    return [sys.executable, "-m", "somik", "tune", "--seeds", "1", "--confirm-seeds", "2",
            "--config", str(config), "--storage", url, "--study", study, "--jobs", str(jobs),
            *args]


def start(command: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(command, env={**os.environ, "PYTHONPATH": SRC}, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def finish(procs: list[subprocess.Popen[str]]) -> list[tuple[int, str, str]]:
    """Each process's exit status, output and errors once it has ended."""
    outputs = [p.communicate(timeout=900) for p in procs]
    return [(p.returncode, out, err) for p, (out, err) in zip(procs, outputs, strict=True)]


def states(study: optuna.Study) -> list[str]:
    return [t.state.name for t in study.trials]


SETTINGS = tune.TuneConfig(seeds=1)
"""The search settings of :func:`tune_command` that a study's trials are judged by."""


def test_several_processes_complete_every_trial_once(server: Postgres, tiny_config: Path) -> None:
    url = server.url()
    procs = [start(tune_command(url, "shared", tiny_config, "--trials", "3")) for _ in range(3)]
    results = finish(procs)
    reports = []
    for code, out, err in results:
        assert code == 0, err
        assert "Traceback" not in err
        assert f"optuna-dashboard '{url}'" in err or f"optuna-dashboard {url}" in err
        report = reported(out)
        assert (report.mine, report.workers) == (3, 1)
        reports.append(report)
    study = optuna.load_study(study_name="shared", storage=url)
    assert states(study) == ["COMPLETE"] * 9  # none running, failed, waiting or lost
    assert [t.number for t in study.trials] == list(range(9))
    drawn = [tuple(sorted(t.params.items())) for t in study.trials]
    assert len(set(drawn)) == 9  # no trial drawn twice
    reference = tune.reference_params(TINY.learning, SETTINGS)
    assert sum(t.params == reference for t in study.trials) == 1
    # the process whose trial was told last saw all 9 (each reports the study as it finds it)
    last = [r for r in reports if r.judged == 9]
    assert last, [r.judged for r in reports]
    for report in last:
        check_against_database(report, study, SETTINGS)
    assert all(3 <= r.judged <= 9 and r.pruned == 0 for r in reports)
    words = study.user_attrs
    assert words["somik seeds"] == "0" and "5 x 5, 2,000 iterations" in words["somik scenario"]
    assert words["somik_tune"]["objective"] == "waypoints"


def test_a_plain_postgresql_url_takes_the_installed_driver(server: Postgres) -> None:
    url = server.url()
    plain = url.replace("postgresql+psycopg://", "postgresql://")
    storage = tune.open_storage(plain)
    settings = tune.TuneConfig(trials=1, seeds=1)
    study = tune.open_study(TINY, settings, storage, "plain")
    assert optuna.load_study(study_name="plain", storage=url).user_attrs == study.user_attrs


def kill_mid_trial(url: str, name: str, config: Path) -> bool:
    """Start ``somik tune --jobs 1`` on the study ``name`` and ``kill -9`` it once two trials
    are done and a third has drawn its schedule; whether that trial was left running (False:
    it finished between the look and the kill)."""
    first = start(tune_command(url, name, config, "--trials", "1000", "--quiet"))
    try:
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            try:
                trials = optuna.load_study(study_name=name, storage=url).trials
            except KeyError:  # not created yet
                trials = []
            now = [t.state.name for t in trials]
            if now.count("COMPLETE") >= 2 and now[-1] == "RUNNING" and trials[-1].params:
                break
            time.sleep(0.05)
        else:
            pytest.fail(f"no trial under way: {first.communicate(timeout=5)}")
        first.send_signal(signal.SIGKILL)  # --jobs 1: the process that runs the trial
    finally:
        first.kill()
        first.wait()
    return "RUNNING" in states(optuna.load_study(study_name=name, storage=url))


def test_a_process_killed_mid_trial_leaves_the_study_reportable_and_resumable(
    server: Postgres, tiny_config: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    url = server.url()
    name = next((f"killed{k}" for k in range(5) if kill_mid_trial(url, f"killed{k}",
                                                                   tiny_config)), None)
    assert name is not None, "each kill landed between two trials"
    done = states(optuna.load_study(study_name=name, storage=url)).count("COMPLETE")
    # reportable and resumable at once, the killed trial still RUNNING (no heartbeat for < 60 s)
    ((code, out, err),) = finish([start(tune_command(url, name, tiny_config, "--trials", "2",
                                                      "--quiet"))])
    assert code == 0, err
    report = reported(out)
    assert report.mine == 2 and report.judged == done + 2  # the killed trial not among them
    study = optuna.load_study(study_name=name, storage=url)
    assert states(study).count("RUNNING") == 1
    assert states(study).count("COMPLETE") == done + 2
    check_against_database(report, study, SETTINGS)
    # once its heartbeats are older than the grace period, the next open fails it
    monkeypatch.setattr(tune.storage, "STALE_AFTER_S", 1)
    time.sleep(3.0)  # no beat since the kill
    settings = tune.TuneConfig(trials=1, seeds=1)
    again = tune.open_study(TINY, settings, tune.open_storage(url), name)
    assert states(again).count("RUNNING") == 0 and states(again).count("FAIL") == 1
    assert tune.search(again, TINY, settings, setup=ArmSetup.load(TINY)) is not None
    assert states(again).count("COMPLETE") == done + 3


def test_two_objectives_starting_together_cannot_share_a_study(
    server: Postgres, tiny_config: Path,
) -> None:
    url = server.url()
    for attempt in range(3):
        name = f"race{attempt}"
        procs = [start(tune_command(url, name, tiny_config, "--trials", "2", "--quiet",
                                    "--objective", objective))
                 for objective in ("waypoints", "spacing")]
        results = finish(procs)
        codes = sorted(code for code, _, _ in results)
        assert codes == [0, 2], results
        study = optuna.load_study(study_name=name, storage=url)
        owner = study.user_attrs["somik_tune"]["objective"]
        (refused,) = [err for code, _, err in results if code == 2]
        assert f"belongs to objective '{owner}'" in refused and refused.count("\n") == 1
        (winner,) = [out for code, out, _ in results if code == 0]
        settings = tune.TuneConfig(seeds=1, objective=owner)
        report = reported(winner)  # its front's columns are the owner's counts
        assert report.columns == tuple(tune.COUNTS[c].label for c in tune.OBJECTIVES[owner])
        assert states(study) == ["COMPLETE", "COMPLETE"]  # only the owner's trials
        assert len(study.directions) == len(tune.OBJECTIVES[owner])
        check_against_database(report, study, settings)


def test_the_front_reported_is_what_optuna_reads_back(
    server: Postgres, tiny_config: Path, tmp_path: Path,
) -> None:
    """Two worker processes (``--jobs 2``) on the study, then the front, the pick and the
    written schedule read back from the database. Sampler seed 2 draws a trial 2 that
    dominates Table 1 on the development machine, so a point is picked and written; where the
    counts come out otherwise (another CPU) the refusal to write is checked instead."""
    url = server.url()
    out_file = tmp_path / "picked.toml"
    ((code, out, err),) = finish([start(tune_command(
        url, "readback", tiny_config, "--trials", "4", "--sampler-seed", "2", "--quiet",
        "--out", str(out_file), jobs=2))])
    report = reported(out)
    assert code == (1 if report.picked is None else 0), err  # no winner: nothing written
    assert (report.mine, report.workers) == (4, 2)
    study = optuna.load_study(study_name="readback", storage=url)
    assert states(study) == ["COMPLETE"] * 4
    front = check_against_database(report, study, SETTINGS)
    if report.picked is None:
        assert not out_file.exists() and "not written: " in out
        return
    assert f"picked schedule: {out_file}" in out and "95 % interval" in out
    picked = study.trials[report.picked]
    schedule = tune.schedule_of(picked.params, TINY.learning.schedule, TINY.learning.iterations)
    assert load_schedule(out_file) == schedule
    assert [list(row) for row in picked.user_attrs["schedule"]] == [
        [p.until, p.radius, p.alpha] for p in schedule]
    assert load_config(out_file).learning == next(
        p.learning for p in front.front if p.number == report.picked)


def test_a_process_done_before_anothers_reference_trial_waits_for_it(
    server: Postgres, tiny_config: Path,
) -> None:
    """This test runs the study's reference trial (trial 0) as another machine would, slowly;
    a ``somik tune --trials 1`` finishes its own trial meanwhile and waits for the reference
    (the front is judged against it) instead of failing, then reports both."""
    url = server.url()
    storage = tune.open_storage(url)
    study = tune.open_study(TINY, SETTINGS, storage, "waits")
    setup = ArmSetup.load(TINY)
    with warnings.catch_warnings():  # Optuna's note that heartbeats suit optimize()
        warnings.simplefilter("ignore", UserWarning)
        trial = study.ask()  # the reference, queued first
    with tune.heartbeat(storage, study, trial):
        learning = tune.suggest(trial, TINY.learning, SETTINGS)
        assert learning == tune.reference_learning(TINY.learning)
        per_seed = tune.measure_seeds(setup, learning, SETTINGS.seed_list(TINY.learning))
        proc = start(tune_command(url, "waits", tiny_config, "--trials", "1", "--quiet"))
        deadline = time.monotonic() + 300
        while states(study) != ["RUNNING", "COMPLETE"] and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        time.sleep(1.0)
        assert proc.poll() is None  # its trial done, it waits for the reference
        trial.set_user_attr("schedule", [[p.until, p.radius, p.alpha] for p in learning.schedule])
        trial.set_user_attr("per_seed", per_seed)
        means = tune.stats.means(per_seed)
        study.tell(trial, [means[c] for c in SETTINGS.counts])
    ((code, out, err),) = finish([proc])
    assert code == 0, err
    report = reported(out)
    assert (report.mine, report.judged) == (1, 2)
    check_against_database(report, optuna.load_study(study_name="waits", storage=url), SETTINGS)
