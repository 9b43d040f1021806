"""Searches across processes on a real PostgreSQL (docs/deploy.md, "Searches across machines"):
a throw-away server of its own (:class:`services.Postgres`), then several ``somik tune``
processes on one study through it, as separate machines would run them."""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import optuna
import pytest

from services import Postgres, postgres
from somik import tune
from somik.arms import ArmSetup
from somik.config import LearningConfig, SomikConfig, dumps_config

pytestmark = pytest.mark.slow

TINY = SomikConfig(learning=LearningConfig(rows=5, cols=5, iterations=2000))
SRC = str(Path(__file__).resolve().parents[1] / "src")
BEST = re.compile(r"study '(?P<study>[^']+)' in .*?: (?P<trials>\d+) trials \((?P<mine>\d+) by "
                  r"this process\); best: trial (?P<number>\d+), objective (?P<objective>\w+) = "
                  r"(?P<value>\S+)")


@pytest.fixture(scope="module")
def server() -> Iterator[Postgres]:
    with postgres() as pg:
        yield pg


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("pg") / "tiny.toml"
    path.write_text(dumps_config(TINY))
    return path


def tune_command(url: str, study: str, config: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "somik", "tune", "--seeds", "1", "--config", str(config),
            "--storage", url, "--study", study, *args]


def start(command: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(command, env={**os.environ, "PYTHONPATH": SRC}, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def finish(procs: list[subprocess.Popen[str]]) -> list[tuple[int, str, str]]:
    """Each process's exit status, output and errors once it has ended."""
    outputs = [p.communicate(timeout=900) for p in procs]
    return [(p.returncode, out, err) for p, (out, err) in zip(procs, outputs, strict=True)]


def reported(out: str) -> re.Match[str]:
    found = BEST.search(out)
    assert found is not None, out
    return found


def states(study: optuna.Study) -> list[str]:
    return [t.state.name for t in study.trials]


def test_several_processes_complete_every_trial_once(server: Postgres, tiny_config: Path) -> None:
    url = server.url()
    procs = [start(tune_command(url, "shared", tiny_config, "--trials", "3")) for _ in range(3)]
    results = finish(procs)
    for p, (_, out, err) in zip(procs, results, strict=True):
        assert p.returncode == 0, err
        assert "Traceback" not in err
        assert f"optuna-dashboard '{url}'" in err or f"optuna-dashboard {url}" in err
        assert reported(out)["mine"] == "3"
    study = optuna.load_study(study_name="shared", storage=url)
    assert states(study) == ["COMPLETE"] * 9  # none running, failed, waiting or lost
    assert [t.number for t in study.trials] == list(range(9))
    drawn = [tuple(sorted(t.params.items())) for t in study.trials]
    assert len(set(drawn)) == 9  # no trial drawn twice
    reference = tune.reference_params(TINY.learning, tune.TuneConfig(seeds=1))
    assert sum(t.params == reference for t in study.trials) == 1
    best = tune.best_of(study, TINY.learning)
    for _, out, _ in results:  # the last to finish saw all 9; each reports the study's best then
        found = reported(out)
        if found["trials"] == "9":
            assert int(found["number"]) == best.number
            assert float(found["value"]) == pytest.approx(best.value, rel=1e-3)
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


def test_a_process_killed_mid_trial_leaves_the_study_reportable_and_resumable(
    server: Postgres, tiny_config: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    url = server.url()
    first = start(tune_command(url, "killed", tiny_config, "--trials", "1000", "--quiet"))
    try:
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:  # two trials done, the third under way
            try:
                now = states(optuna.load_study(study_name="killed", storage=url))
            except KeyError:  # not created yet
                now = []
            if now.count("COMPLETE") >= 2 and now[-1] == "RUNNING":
                break
            time.sleep(0.05)
        else:
            pytest.fail(f"no trial under way: {first.communicate(timeout=5)}")
        first.send_signal(signal.SIGKILL)
    finally:
        first.kill()
        first.wait()
    done = states(optuna.load_study(study_name="killed", storage=url)).count("COMPLETE")
    # reportable and resumable at once, the killed trial still RUNNING (no heartbeat for < 60 s)
    ((code, out, err),) = finish([start(tune_command(url, "killed", tiny_config, "--trials", "2",
                                                      "--quiet"))])
    assert code == 0, err
    found = reported(out)
    assert found["mine"] == "2" and int(found["trials"]) == done + 3
    study = optuna.load_study(study_name="killed", storage=url)
    assert states(study).count("RUNNING") == 1
    best = tune.best_of(study, TINY.learning)
    assert int(found["number"]) == best.number
    assert float(found["value"]) == pytest.approx(best.value, rel=1e-3)
    # once its heartbeats are older than the grace period, the next open fails it
    monkeypatch.setattr(tune.storage, "STALE_AFTER_S", 1)
    time.sleep(tune.HEARTBEAT_S + 2)
    settings = tune.TuneConfig(trials=1, seeds=1)
    again = tune.open_study(TINY, settings, tune.open_storage(url), "killed")
    assert states(again).count("RUNNING") == 0 and states(again).count("FAIL") == 1
    assert tune.search(again, TINY, settings, setup=ArmSetup.load(TINY)) is not None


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
        assert reported(winner)["objective"] == owner
        assert states(study) == ["COMPLETE", "COMPLETE"]  # only the owner's trials


def test_the_best_reported_is_what_optuna_reads_back(server: Postgres, tiny_config: Path) -> None:
    url = server.url()
    ((code, out, err),) = finish([start(tune_command(url, "readback", tiny_config, "--trials",
                                                      "4", "--quiet"))])
    assert code == 0, err
    found = reported(out)
    study = optuna.load_study(study_name="readback", storage=url)
    best = tune.best_of(study, TINY.learning)
    assert int(found["number"]) == best.number == study.best_trial.number
    assert float(found["value"]) == pytest.approx(study.best_trial.value, rel=1e-3)
    schedule = [list(map(float, row)) for row in study.best_trial.user_attrs["schedule"]]
    assert schedule == [[float(p.until), p.radius, p.alpha]
                        for p in dataclasses.replace(best.learning).schedule]
