"""Where a study is kept: Optuna storages by URL, a study opened for one objective and
scenario, and the heartbeats that fail a killed trial."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import threading
import time
import typing
import warnings
from typing import Any

import numpy as np
import optuna

from somik.config import (
    SomikConfig,
    dumps_config,
)

from .describe import study_words
from .family import (
    COUNTS,
    OPTION_FIELDS,
    RANGES,
    TuneConfig,
    TuneError,
    choices,
    reference_params,
)

STUDY_KEY = "somik_tune"
"""The study's user attribute that records what it was made for."""

HEARTBEAT_S = 10
"""How often a running trial tells a shared storage that its process is alive, s."""

STALE_AFTER_S = 60
"""A running trial whose process has not been heard of for this long (killed) is failed by the
next process that opens the study, s."""

MADE_WAIT_S = 10.0
"""How long a process opening a study another has just created waits for it to record what it
was made for, s."""



# --------------------------------------------------------------------------------------------
# Studies


def safe_url(url: str) -> str:
    """``url`` with any password hidden (for messages)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # not a URL at all: show it as given
        return url


def sqlite_url(path: str) -> str:
    """The Optuna storage URL of an SQLite file."""
    return f"sqlite:///{path}"


def driver_url(url: str) -> str:
    """``url`` with the PostgreSQL driver somik installs (``somik[cluster]``: psycopg 3) named
    when it names none: SQLAlchemy reads a plain ``postgresql://`` as psycopg2's."""
    import importlib.util

    scheme, sep, rest = url.partition("://")
    if sep and scheme in ("postgresql", "postgres") and importlib.util.find_spec(
            "psycopg2") is None and importlib.util.find_spec("psycopg") is not None:
        return f"postgresql+psycopg://{rest}"
    return url


def open_storage(url: str | None) -> optuna.storages.BaseStorage:
    """The Optuna storage at ``url`` (None: in memory; a plain ``postgresql://`` through
    :func:`driver_url`). A bad URL, a missing database driver or a server that cannot be
    reached is a one-line :class:`TuneError`."""
    if url is None:
        return optuna.storages.InMemoryStorage()
    import sqlalchemy.exc

    given, url = url, driver_url(url)

    kwargs: dict[str, Any] = {}
    if url.startswith("sqlite"):
        # several processes on one file: wait for a writer's lock instead of failing at once
        kwargs["engine_kwargs"] = {"connect_args": {"timeout": 60.0}}
    # a trial's process tells the storage it is alive; one killed is failed on the next open
    kwargs.update(heartbeat_interval=HEARTBEAT_S, grace_period=STALE_AFTER_S)
    try:
        with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            for attempt in range(2):
                try:
                    return optuna.storages.RDBStorage(url, **kwargs)
                except (sqlalchemy.exc.OperationalError, sqlalchemy.exc.IntegrityError):
                    # another worker creating the tables of a new storage at the same moment
                    # ("table already exists", a duplicate schema version): they exist now
                    time.sleep(0.2 * (attempt + 1))
            return optuna.storages.RDBStorage(url, **kwargs)
    except (ImportError, ValueError, RuntimeError, OSError, sqlalchemy.exc.SQLAlchemyError) as exc:
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise TuneError(
            f"cannot open the study storage {safe_url(given)!r}: {reason} (give an Optuna "
            "storage URL such as sqlite:///somik-tune.db or postgresql://user@host/db, "
            "whose driver pip install 'somik[cluster]' installs)"
        ) from None


def scenario_fingerprint(config: SomikConfig, tune: TuneConfig) -> str:
    """A short hash of everything a trial's score depends on besides its own parameters: the
    arm, path, lattice, readout, tracking and motors, the seeds, the search space and the terms
    the best is guarded on (:data:`GUARDED`)."""
    learning = config.learning
    if tune.options:
        learning = dataclasses.replace(
            learning, **{name: choices(name)[0] for name in OPTION_FIELDS}
        )
    text = dumps_config(dataclasses.replace(config, learning=learning))
    text += (f"\nseeds={tune.seeds} options={tune.options} ranges={sorted(RANGES.items())} "
             f"counts={','.join(tune.counts)} whole-N")
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def storage_error(exc: BaseException) -> TuneError:
    """A storage that failed while the search used it (read-only, locked, gone) as one line."""
    cause = exc.__cause__ or exc
    reason = (str(cause).strip().splitlines() or [type(cause).__name__])[0]
    return TuneError(f"the study storage cannot be used: {reason} (a read-only or locked "
                     "database, or a server gone; the study keeps what was told before)")


STORAGE_ERRORS: tuple[type[BaseException], ...] = (optuna.exceptions.StorageInternalError,)
"""What a storage raises when it cannot be read or written (besides sqlalchemy's own)."""


@contextlib.contextmanager
def storage_errors_as_tune_errors() -> typing.Iterator[None]:
    try:
        yield
    except STORAGE_ERRORS as exc:
        raise storage_error(exc) from None
    except Exception as exc:
        if type(exc).__module__.split(".")[0] != "sqlalchemy":
            raise
        raise storage_error(exc) from None


def directions(tune: TuneConfig) -> list[str]:
    """The study's directions: one per count of the objective, in order."""
    return ["maximize" if COUNTS[n].higher_is_better else "minimize" for n in tune.counts]


def _create_or_load(storage: optuna.storages.BaseStorage, name: str,
                    tune: TuneConfig) -> tuple[optuna.Study, bool]:
    """The study ``name``, and whether this call created it (the storage creates a name once:
    of processes creating it at the same moment, one does and the others load it)."""
    try:
        return optuna.create_study(storage=storage, study_name=name,
                                   directions=directions(tune)), True
    except optuna.exceptions.DuplicatedStudyError:
        return optuna.load_study(study_name=name, storage=storage), False


def open_study(
    config: SomikConfig,
    tune: TuneConfig,
    storage: optuna.storages.BaseStorage,
    name: str,
    where: str = "memory",
) -> optuna.Study:
    """The study ``name`` in ``storage`` (created if new) for ``config`` and ``tune``.

    Only the process that creates the study records what it was made for (objective and
    scenario) and queues the reference trial; one opening it meanwhile waits for that record
    (:data:`MADE_WAIT_S`). A trial whose process was killed (no heartbeat for
    :data:`STALE_AFTER_S` on a shared storage) is failed, and the reference trial queued again
    when none has completed or is queued.

    Raises:
        TuneError: the study was made for another objective or another scenario (arm, path,
            lattice, seeds or search space), is not a somik study, or the storage cannot be
            used.
    """
    if not name or len(name) > 200:
        raise TuneError(f"study name must be 1 to 200 characters, got {name!r}")
    made_for = {"objective": tune.objective, "scenario": scenario_fingerprint(config, tune)}
    with storage_errors_as_tune_errors():
        study, created = _create_or_load(storage, name, tune)
        if created:  # the reference first: a process that sees the record sees it queued
            study.enqueue_trial(reference_params(config.learning, tune))
            with warnings.catch_warnings():  # "experimental" in Optuna
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                study.set_metric_names([COUNTS[c].short for c in tune.counts])  # dashboard axes
            for key, words in study_words(config, tune).items():
                study.set_user_attr(key, words)
            study.set_user_attr(STUDY_KEY, made_for)
        waited = time.monotonic() + MADE_WAIT_S
        while STUDY_KEY not in study.user_attrs and time.monotonic() < waited and all(
                t.state == optuna.trial.TrialState.WAITING for t in study.trials):
            time.sleep(0.05)  # its creator is recording what it was made for
        found = study.user_attrs.get(STUDY_KEY)
        if found is None:
            raise TuneError(f"study {name!r} in {where} is not a somik tune study; "
                            "give another --study")
        if found["objective"] != tune.objective:
            raise TuneError(
                f"study {name!r} in {where} belongs to objective {found['objective']!r}, "
                f"not {tune.objective!r}; give another --study or --objective "
                f"{found['objective']}"
            )
        if found["scenario"] != made_for["scenario"]:
            raise TuneError(
                f"study {name!r} in {where} was made for another scenario (arm, path, "
                "lattice, tracking, seeds or search space differ); give another --study"
            )
        with warnings.catch_warnings():  # "experimental" in Optuna
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)  # killed trials (shared storages only)
        reference = reference_params(config.learning, tune)
        live = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.WAITING,
                optuna.trial.TrialState.RUNNING)
        if not any(reference in (t.params, t.system_attrs.get("fixed_params"))
                   or t.state == optuna.trial.TrialState.WAITING
                   for t in study.get_trials(deepcopy=False, states=live)):
            study.enqueue_trial(reference)  # the reference trial was killed: again
    return study


def trial_sampler(tune: TuneConfig, number: int) -> optuna.samplers.BaseSampler:
    """The sampler of trial ``number`` (``tune.sampler``: multi-objective TPE or NSGA-II),
    seeded by the sampler seed and the trial's number, so that processes sharing a study (each
    trial number is drawn once) and a resumed study draw different trials, and one process on
    a new study draws the same ones every time."""
    seed = int(np.random.SeedSequence([tune.sampler_seed, number]).generate_state(1)[0])
    if tune.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed)


@contextlib.contextmanager
def heartbeat(storage: optuna.storages.BaseStorage | None, study: optuna.Study,
              trial: optuna.Trial) -> typing.Iterator[None]:
    """While the block runs, tell ``storage`` (the one ``study`` was opened on; None or one in
    memory: nothing to tell) every :data:`HEARTBEAT_S` that ``trial``'s process is alive
    (Optuna's ask-and-tell does not; its optimize loop does the same)."""
    if not isinstance(storage, optuna.storages.RDBStorage) or \
            storage.get_heartbeat_interval() is None:
        yield
        return
    trial_id = storage.get_trial_id_from_study_id_trial_number(
        storage.get_study_id_from_name(study.study_name), trial.number)
    done = threading.Event()
    # the first beat before the trial's work: a trial killed without one is never failed
    with contextlib.suppress(Exception):  # a locked database: the thread's beats
        storage.record_heartbeat(trial_id)

    def beat() -> None:
        while not done.wait(HEARTBEAT_S):
            with contextlib.suppress(Exception):  # a locked database: the next beat
                storage.record_heartbeat(trial_id)

    thread = threading.Thread(target=beat, name=f"somik-heartbeat-{trial.number}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
