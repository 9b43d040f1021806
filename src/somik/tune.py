"""Searching the learning schedule with Optuna: ``somik tune`` and the GUI's Tune panel.

The paper ends: "to tune parameters suitably is important, however, it is not easy to find its
regularity. Therefore, in tuning the parameters, we must still depend on trial-and-error." Here
the trial and error is done by Optuna's TPE sampler over a small family of schedules, each
trial scored by what the learned lattice measures.

The family (:func:`schedule_of`) is built on a *reference* schedule, the configuration's
``learning.schedule`` (Table 1 by default), and keeps its number of phases; five parameters
(:data:`RANGES`) reshape it over the configured run length ``learning.iterations``:

- ``phase_warp`` w: phase k ends at ``iterations * (until_k / until_last) ** w`` (1: the
  reference's phase ends; above 1 the early phases are shorter, below 1 longer);
- ``radius_scale`` c and ``radius_floor`` f: N_k = max(c N_k, f) (a floor keeps a neighbourhood
  to the end, as ``unsuitable`` does). N is read as the configuration's
  ``learning.neighbourhood_n`` says;
- ``alpha_scale`` a and ``alpha_decay`` d: alpha_k = a alpha_1 (alpha_k / alpha_1) ** d
  (d = 1: the reference's decay; 0: a constant rate; 2: decaying twice as fast), at most 1;
- with ``TuneConfig.options``, the lattice choices of ``LearningConfig`` named in
  :data:`OPTION_FIELDS` too (each over its ``Literal`` choices).

:data:`REFERENCE_PARAMS` (1, 1, 0, 1, 1) give the reference itself: it is the first trial of a
new study, so the search starts from the paper's schedule. (A family of its own shape,
geometric phase ends and a linear N, was tried first: with N read as a width its member nearest
Table 1 scored 1.19 against Table 1's 0.95, so the search started behind the paper and the best
of 30 trials fell back to Table 1's level on fresh seeds.)

Quality (:func:`measure`): each trial learns the path on ``seeds`` seeds (``learning.seed`` ..
``learning.seed + seeds - 1``), reads each lattice out by the ``waypoints`` readout (the
paper's: every neuron a waypoint, :func:`somik.readout.read_out`), and tracks that trajectory
under PD control (:func:`somik.tracking.simulate`, the configuration's ``[tracking]`` and
``[motors]``). Its terms (:data:`TERMS`), means over the seeds:

- ``miss_fraction``: the fraction of the lattice's neurons whose tool tip is farther than 1 cm
  from the path point it is read out at (the readout's ``residual_m``; a neuron off the path is
  no waypoint of it);
- ``dead_fraction``: the SOM's dead units (best-matching unit of no evaluation sample) over the
  number of neurons;
- ``spacing_cv``: the coefficient of variation of the spacing of the waypoints along the path
  (dense and sparse parts, the paper's Fig. 6);
- ``max_gap_s``: the largest gap between waypoints (and to the path's ends), in s;
- ``track_rms_deg``: the PD-tracked arm's RMS joint error along the waypoints trajectory, deg.

Objectives (:data:`OBJECTIVES`, minimised) are weighted sums of the terms:

- ``waypoints`` (default): ``miss_fraction + dead_fraction + spacing_cv + 10 max_gap_s``. Each
  term is about 0.3-0.8 for Table 1 on the paper's scenario; a gap of a tenth of the path
  counts as much as a spacing CV of 1. Lower is a lattice more of whose neurons lie on the path,
  evenly spread, none unused: the waypoints the paper reads out.
- ``tracking``: ``waypoints`` plus ``track_rms_deg`` (per degree): a lattice whose waypoints
  the PD-controlled arm also follows closely when they are played to it.
- ``spacing``: ``spacing_cv`` alone (the evenness the paper's Fig. 6 shows).

The best is no worse than the reference on each guarded term: every trial is also scored
against the reference measured on the same seeds, one Optuna constraint per term of
:data:`GUARDED` (the trial's term minus the reference's; feasible when <= 0, set with
``optuna.Trial.set_constraint``). The TPE sampler then ranks infeasible trials below the
feasible ones, and Optuna's ``best_trial`` is the lowest objective among the feasible trials;
the reference is feasible, so the reported best is never worse than the reference on the
objective nor on any guarded term, on the search's own seeds. (The objective alone, a weighted
sum, let the search trade one term for another: the best of 30 unconstrained trials had more
neurons on the path and fewer dead units than Table 1 on fresh seeds but a larger spacing CV,
0.50 against 0.45.)

Storage: a study lives in an Optuna storage (an SQLite file by default in ``somik tune``, any
Optuna RDB URL such as PostgreSQL or MySQL, or memory in the GUI); several processes given the
same storage and study name share its trials. A study remembers the objective, the seeds and a
fingerprint of the scenario it was made for (:func:`open_study`; only the process that creates
it writes that record), so a study is never extended with trials scored differently. A running
trial sends heartbeats to a shared storage; one whose process was killed is failed by the next
process that opens the study. Each trial's TPE sampler is seeded by ``TuneConfig.sampler_seed``
and the trial's number, so processes sharing a study, and a resumed study, draw different
trials, while one worker on a new study draws the same ones every time (each trial's learning
runs are seeded too). A storage that cannot be read or written (read-only, locked) is a one-line
:class:`TuneError`.

Nothing here prints: :func:`search` reports each finished trial to a callback, and asks a
``should_stop`` callback between the seeds of a trial and within each learning and tracking
run (between their slices), so a Stop takes effect within milliseconds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import threading
import time
import typing
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import optuna

from somik.arms import ArmSetup
from somik.config import (
    MAX_RADIUS,
    LearningConfig,
    Phase,
    SomikConfig,
    dumps_config,
)
from somik.errors import ConfigError, SomikError, Stopped
from somik.metrics_table import run_metrics
from somik.schedule import apply_preset

ObjectiveName = Literal["waypoints", "tracking", "spacing"]

TERMS: dict[str, str] = {
    "miss_fraction": "waypoint neurons farther than 1 cm from the path (fraction)",
    "dead_fraction": "dead units (fraction of the neurons)",
    "spacing_cv": "waypoint spacing CV",
    "max_gap_s": "largest waypoint gap (s)",
    "track_rms_deg": "PD: RMS joint error (deg)",
}
"""Quality term -> what it measures, for a person (see the module docstring)."""

_WAYPOINTS = {"miss_fraction": 1.0, "dead_fraction": 1.0, "spacing_cv": 1.0, "max_gap_s": 10.0}

OBJECTIVES: dict[str, dict[str, float]] = {
    "waypoints": _WAYPOINTS,
    "tracking": {**_WAYPOINTS, "track_rms_deg": 1.0},
    "spacing": {"spacing_cv": 1.0},
}
"""Objective name -> weight of each quality term (the objective is the weighted sum)."""

GUARDED: tuple[str, ...] = ("miss_fraction", "dead_fraction", "spacing_cv")
"""The terms on which the reported best is no worse than the reference on the search's seeds
(waypoint neurons within 1 cm, dead units, spacing CV), besides the objective itself."""

OPTION_FIELDS: tuple[str, ...] = ("sampling", "distance", "neighbourhood")
"""The ``LearningConfig`` choices searched with ``TuneConfig.options``."""

PARAM_LABELS: dict[str, str] = {
    "phase_warp": "phase ends warped (power of the reference's)",
    "radius_scale": "N scaled",
    "radius_floor": "least N",
    "alpha_scale": "alpha scaled",
    "alpha_decay": "alpha's decay (power of the reference's)",
    **{name: f"learning.{name}" for name in OPTION_FIELDS},
}
"""Search parameter -> what it is, for a person (tables, importance)."""


_STUDY_KEY = "somik_tune"
"""The study's user attribute that records what it was made for."""

HEARTBEAT_S = 10
"""How often a running trial tells a shared storage that its process is alive, s."""

STALE_AFTER_S = 60
"""A running trial whose process has not been heard of for this long (killed) is failed by the
next process that opens the study, s."""

MADE_WAIT_S = 10.0
"""How long a process opening a study another has just created waits for it to record what it
was made for, s."""


class TuneError(SomikError):
    """A search that cannot run as asked (storage, study, output)."""


@dataclass(frozen=True)
class TuneConfig:
    """How the schedule is searched."""

    trials: int = 30
    """Trials (schedules tried) by this process."""
    seeds: int = 3
    """Seeds each trial learns the path on (the learning seed, that seed + 1, ...)."""
    objective: ObjectiveName = "waypoints"
    """What a trial minimises (the objectives are described above)."""
    options: bool = False
    """Also search the lattice choices sampling, distance and neighbourhood."""
    sampler_seed: int = 0
    """Seed of Optuna's TPE sampler (with one process the trials are then reproducible)."""
    timeout_s: float | None = None
    """Stop starting trials after this many seconds (none: no limit)."""

    def __post_init__(self) -> None:
        for name, lo, hi in (("trials", 1, 100_000), ("seeds", 1, 100),
                             ("sampler_seed", 0, 2**32 - 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ConfigError(f"tune {name} must be an integer in [{lo}, {hi}], got {value!r}")
        if self.objective not in OBJECTIVES:
            raise ConfigError(
                f"tune objective must be one of {', '.join(OBJECTIVES)}; got {self.objective!r}"
            )
        if self.timeout_s is not None and not (
            isinstance(self.timeout_s, int | float) and math.isfinite(self.timeout_s)
            and self.timeout_s > 0
        ):
            raise ConfigError(f"tune timeout must be a number of seconds > 0, got "
                              f"{self.timeout_s!r}")

    def seed_list(self, learning: LearningConfig) -> tuple[int, ...]:
        """The learning seeds of every trial."""
        return tuple(learning.seed + k for k in range(self.seeds))


# --------------------------------------------------------------------------------------------
# The family of schedules


RANGES: dict[str, tuple[float, float, bool]] = {
    "phase_warp": (0.3, 3.0, True),
    "radius_scale": (0.25, 2.0, True),
    "radius_floor": (0.0, 3.0, False),
    "alpha_scale": (0.2, 2.5, True),
    "alpha_decay": (0.0, 2.0, False),
}
"""Search parameter -> (low, high, log scale); every range holds the reference's value."""

REFERENCE_PARAMS: dict[str, float] = {
    "phase_warp": 1.0, "radius_scale": 1.0, "radius_floor": 0.0, "alpha_scale": 1.0,
    "alpha_decay": 1.0,
}
"""The parameters that give the reference schedule itself (the first trial of a study)."""


def schedule_of(
    params: dict[str, Any], reference: tuple[Phase, ...], iterations: int
) -> tuple[Phase, ...]:
    """The family member of ``reference`` (see the module docstring) for search parameters
    ``params`` over a run of ``iterations``. N is rounded to 0.01, alpha to four significant
    digits (what is evaluated is exactly what is written); :data:`REFERENCE_PARAMS` give the
    reference rows back, ended at ``iterations``."""
    P = len(reference)
    if iterations < P:
        raise ConfigError(
            f"tuning a schedule of {P} phases needs at least {P} learning iterations, got "
            f"{iterations}"
        )
    end, a0 = reference[-1].until, reference[0].alpha
    rows: list[Phase] = []
    for k, row in enumerate(reference):
        until = round(iterations * (row.until / end) ** params["phase_warp"])
        until = max(until, rows[-1].until + 1 if rows else 1)
        until = iterations if k == P - 1 else min(until, iterations - (P - 1 - k))
        radius = round(max(params["radius_scale"] * row.radius, params["radius_floor"]), 2)
        alpha = params["alpha_scale"] * a0 * (row.alpha / a0) ** params["alpha_decay"]
        rows.append(Phase(until, min(radius, MAX_RADIUS), float(f"{min(alpha, 1.0):.4g}")))
    return tuple(rows)


def _choices(name: str) -> tuple[str, ...]:
    return typing.get_args(typing.get_type_hints(LearningConfig)[name])


def suggest(
    trial: optuna.Trial, learning: LearningConfig, tune: TuneConfig
) -> LearningConfig:
    """The learning configuration of ``trial``: ``learning`` with a member of its schedule's
    family (and, with ``tune.options``, lattice choices) asked from the trial."""
    params = {name: trial.suggest_float(name, lo, hi, log=log)
              for name, (lo, hi, log) in RANGES.items()}
    changes: dict[str, Any] = {
        "schedule": schedule_of(params, learning.schedule, learning.iterations)
    }
    if tune.options:
        for name in OPTION_FIELDS:
            changes[name] = trial.suggest_categorical(name, _choices(name))
    return dataclasses.replace(learning, **changes)


def reference_params(learning: LearningConfig, tune: TuneConfig) -> dict[str, Any]:
    """The search parameters of the reference itself (with its lattice choices)."""
    params: dict[str, Any] = dict(REFERENCE_PARAMS)
    if tune.options:
        params.update({name: getattr(learning, name) for name in OPTION_FIELDS})
    return params


def reference_learning(learning: LearningConfig) -> LearningConfig:
    """The learning configuration of the reference trial (:data:`REFERENCE_PARAMS`)."""
    return dataclasses.replace(learning, schedule=schedule_of(
        REFERENCE_PARAMS, learning.schedule, learning.iterations))


# --------------------------------------------------------------------------------------------
# Measuring a schedule


@dataclass(frozen=True)
class Quality:
    """What one learned lattice measures (see the module docstring).

    Attributes:
        neurons: neurons of the lattice.
        within_1cm: waypoint neurons whose tip is within 1 cm of the path.
        dead_units: the SOM's dead units.
        spacing_cv: waypoint spacing CV.
        max_gap_s: largest waypoint gap, s.
        track_rms_deg: PD-tracked RMS joint error along the waypoints, deg.
        learn_s: learning time, s.
    """

    neurons: int
    within_1cm: float
    dead_units: float
    spacing_cv: float
    max_gap_s: float
    track_rms_deg: float
    learn_s: float

    def terms(self) -> dict[str, float]:
        """The objective's terms (:data:`TERMS`)."""
        return {
            "miss_fraction": 1.0 - self.within_1cm / self.neurons,
            "dead_fraction": self.dead_units / self.neurons,
            "spacing_cv": self.spacing_cv,
            "max_gap_s": self.max_gap_s,
            "track_rms_deg": self.track_rms_deg,
        }


def measure(
    setup: ArmSetup, learning: LearningConfig, should_stop: Callable[[], bool] | None = None
) -> Quality:
    """Learn ``setup``'s path with ``learning``, read it out by waypoints and track it; the
    metrics are those of the docs' metrics table (:func:`somik.metrics_table.run_metrics`).

    Raises:
        Stopped: ``should_stop()`` said stop (asked between the learning's slices and the
            tracking's, see :meth:`somik.som.SomEngine.step`).
    """
    from somik.som import SomEngine

    t0 = time.perf_counter()
    engine = SomEngine(setup.chain, setup.path, learning,
                       model=setup.model(setup.path, learning))
    snapshot = engine.run(should_stop)
    if not engine.done:
        raise Stopped(f"learning stopped at iteration {engine.iteration}")
    learn_s = time.perf_counter() - t0
    m = run_metrics(setup, snapshot, "waypoints", learn_s, should_stop)
    neurons = learning.rows * learning.cols
    return Quality(
        neurons=neurons,
        within_1cm=neurons * float(m["neurons_within_1cm_fraction"]),
        dead_units=float(m["dead_units"]),
        spacing_cv=float(m["waypoint_spacing_cv"]),
        max_gap_s=float(m["waypoint_max_gap_s"]),
        track_rms_deg=float(m["track_rms_error_deg"]),
        learn_s=learn_s,
    )


def mean_quality(qualities: list[Quality]) -> Quality:
    """The mean of several seeds' qualities."""
    if not qualities:
        raise SomikError("no qualities to average")
    fields = [f.name for f in dataclasses.fields(Quality) if f.name != "neurons"]
    means = {name: float(np.mean([getattr(q, name) for q in qualities])) for name in fields}
    return Quality(neurons=qualities[0].neurons, **means)


def shortfalls(quality: Quality, reference: Quality) -> dict[str, float]:
    """How much worse ``quality`` is than ``reference`` on each :data:`GUARDED` term (its term
    minus the reference's: <= 0 is no worse)."""
    mine, theirs = quality.terms(), reference.terms()
    return {name: mine[name] - theirs[name] for name in GUARDED}


def score(objective: str, quality: Quality) -> float:
    """The objective ``objective`` (:data:`OBJECTIVES`) of a (mean) quality; lower is better."""
    try:
        weights = OBJECTIVES[objective]
    except KeyError:
        raise ConfigError(
            f"objective must be one of {', '.join(OBJECTIVES)}; got {objective!r}"
        ) from None
    terms = quality.terms()
    return float(sum(w * terms[name] for name, w in weights.items()))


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


def open_storage(url: str | None) -> optuna.storages.BaseStorage:
    """The Optuna storage at ``url`` (None: in memory). A bad URL, a missing database driver or
    a server that cannot be reached is a one-line :class:`TuneError`."""
    if url is None:
        return optuna.storages.InMemoryStorage()
    import sqlalchemy.exc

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
            f"cannot open the study storage {safe_url(url)!r}: {reason} (give an Optuna "
            "storage URL such as sqlite:///somik-tune.db or postgresql://user@host/db)"
        ) from None


def scenario_fingerprint(config: SomikConfig, tune: TuneConfig) -> str:
    """A short hash of everything a trial's score depends on besides its own parameters: the
    arm, path, lattice, readout, tracking and motors, the seeds, the search space and the terms
    the best is guarded on (:data:`GUARDED`)."""
    learning = config.learning
    if tune.options:
        learning = dataclasses.replace(
            learning, **{name: _choices(name)[0] for name in OPTION_FIELDS}
        )
    text = dumps_config(dataclasses.replace(config, learning=learning))
    # the guarded terms too: a study of trials without these constraints is not extended
    text += f"\nseeds={tune.seeds} options={tune.options} guarded={','.join(GUARDED)}"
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
def _storage_errors_as_tune_errors() -> typing.Iterator[None]:
    try:
        yield
    except STORAGE_ERRORS as exc:
        raise storage_error(exc) from None
    except Exception as exc:
        if type(exc).__module__.split(".")[0] != "sqlalchemy":
            raise
        raise storage_error(exc) from None


def _create_or_load(storage: optuna.storages.BaseStorage, name: str) -> tuple[optuna.Study, bool]:
    """The study ``name``, and whether this call created it (the storage creates a name once:
    of processes creating it at the same moment, one does and the others load it)."""
    try:
        return optuna.create_study(storage=storage, study_name=name, direction="minimize"), True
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
    with _storage_errors_as_tune_errors():
        study, created = _create_or_load(storage, name)
        if created:  # the reference first: a process that sees the record sees it queued
            study.enqueue_trial(reference_params(config.learning, tune))
            study.set_user_attr(_STUDY_KEY, made_for)
        waited = time.monotonic() + MADE_WAIT_S
        while _STUDY_KEY not in study.user_attrs and time.monotonic() < waited and all(
                t.state == optuna.trial.TrialState.WAITING for t in study.trials):
            time.sleep(0.05)  # its creator is recording what it was made for
        found = study.user_attrs.get(_STUDY_KEY)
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


def _trial_sampler(tune: TuneConfig, number: int) -> optuna.samplers.BaseSampler:
    """The sampler of trial ``number``: TPE seeded by the sampler seed and the trial's number,
    so that processes sharing a study (each trial number is drawn once) and a resumed study
    draw different trials, and one process on a new study draws the same ones every time."""
    seed = int(np.random.SeedSequence([tune.sampler_seed, number]).generate_state(1)[0])
    return optuna.samplers.TPESampler(seed=seed)


@contextlib.contextmanager
def _heartbeat(study: optuna.Study, trial: optuna.Trial) -> typing.Iterator[None]:
    """While the block runs, tell a shared storage every :data:`HEARTBEAT_S` that ``trial``'s
    process is alive (Optuna's ask-and-tell does not; its optimize loop does the same)."""
    storage = study._storage  # Optuna's: the storage the study was opened on
    if getattr(storage, "get_heartbeat_interval", lambda: None)() is None:  # in memory
        yield
        return
    done = threading.Event()

    def beat() -> None:
        while True:
            with contextlib.suppress(Exception):  # a locked database: the next beat
                storage.record_heartbeat(trial._trial_id)  # Optuna's id of the trial
            if done.wait(HEARTBEAT_S):
                return

    thread = threading.Thread(target=beat, name=f"somik-heartbeat-{trial.number}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


# --------------------------------------------------------------------------------------------
# The search


@dataclass(frozen=True)
class TrialReport:
    """One finished trial, as the progress callback receives it.

    Attributes:
        number: the trial's number in the study (0-based).
        value: its objective (None for a trial that did not complete).
        best_value: the study's best objective so far (None if no trial completed).
        best_number: the trial that has it.
        done: trials this worker has finished; ``total`` the trials it was asked for.
        elapsed_s: time since this worker started, s.
    """

    number: int
    value: float | None
    best_value: float | None
    best_number: int | None
    done: int
    total: int
    elapsed_s: float


@dataclass(frozen=True)
class Best:
    """The best trial of a study: its number, objective, learning configuration and quality."""

    number: int
    value: float
    learning: LearningConfig
    quality: Quality


def _quality_attr(quality: Quality) -> dict[str, float]:
    return dataclasses.asdict(quality)


def best_of(study: optuna.Study, learning: LearningConfig) -> Best | None:
    """The best completed trial of ``study`` (any worker's; the lowest objective among those no
    worse than the reference on each :data:`GUARDED` term), on ``learning``'s lattice; None if
    no such trial has completed."""
    try:
        trial = study.best_trial
    except ValueError:
        return None
    rows = trial.user_attrs["schedule"]
    options = trial.user_attrs.get("options", {})
    best = dataclasses.replace(
        learning, schedule=tuple(Phase(int(u), float(n), float(a)) for u, n, a in rows),
        **options,
    )
    return Best(trial.number, float(trial.value), best, Quality(**trial.user_attrs["quality"]))


def search(
    study: optuna.Study,
    config: SomikConfig,
    tune: TuneConfig,
    should_stop: Callable[[], bool] = lambda: False,
    on_trial: Callable[[TrialReport], None] | None = None,
    setup: ArmSetup | None = None,
) -> Best | None:
    """Run ``tune.trials`` trials of ``study`` (opened by :func:`open_study` for the same
    ``config`` and ``tune``) in this thread; return the study's best.

    Args:
        should_stop: asked before each learning run and within it (between the engine's
            slices, the tracking's); True ends the search within milliseconds (the trial in
            flight is recorded as pruned).
        on_trial: called after each trial (progress; never called concurrently).
        setup: the loaded arm and path of ``config`` (loaded here if None).
    """
    setup = setup or ArmSetup.load(config)
    seeds = tune.seed_list(config.learning)
    t0 = time.perf_counter()
    done = 0
    reference = reference_learning(config.learning)
    # the reference's quality on these seeds: another worker's completed reference trial, or
    # measured by the first trial that needs it (trial 0 of a new study is the reference)
    measured: dict[LearningConfig, Quality] = {}
    for old in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        if old.params == reference_params(config.learning, tune) and "quality" in old.user_attrs:
            measured[reference] = Quality(**old.user_attrs["quality"])
            break

    def quality_of(trial: optuna.Trial, learning: LearningConfig) -> Quality:
        if learning not in measured:
            qualities = []
            for seed in seeds:
                if should_stop():
                    raise optuna.TrialPruned("stopped")
                try:
                    qualities.append(
                        measure(setup, dataclasses.replace(learning, seed=seed), should_stop))
                except Stopped:
                    raise optuna.TrialPruned("stopped") from None
            measured[learning] = mean_quality(qualities)
        return measured[learning]

    def objective(trial: optuna.Trial) -> float:
        learning = suggest(trial, config.learning, tune)
        reference_quality = quality_of(trial, reference)
        quality = quality_of(trial, learning)
        trial.set_user_attr("schedule", [[p.until, p.radius, p.alpha] for p in learning.schedule])
        if tune.options:
            trial.set_user_attr("options", {n: getattr(learning, n) for n in OPTION_FIELDS})
        trial.set_user_attr("quality", _quality_attr(quality))
        for name, value in shortfalls(quality, reference_quality).items():
            trial.set_constraint(name, value)
        return score(tune.objective, quality)

    def after(trial: optuna.trial.FrozenTrial) -> None:
        nonlocal done
        done += 1
        if on_trial is not None:
            try:
                best = study.best_trial
                best_value, best_number = float(best.value), best.number
            except ValueError:
                best_value = best_number = None
            on_trial(TrialReport(
                trial.number, None if trial.value is None else float(trial.value), best_value,
                best_number, done, tune.trials, time.perf_counter() - t0,
            ))

    # ask and tell rather than study.optimize: on SQLite two workers can both be handed the
    # same queued trial (the reference); the one that finishes second finds it told already
    # (a ValueError from tell, or UpdateFinishedTrialError from writing its attributes) and
    # goes on with a trial of its own, so each worker still completes its share
    def told_elsewhere(trial: optuna.Trial) -> bool:
        return study.get_trials(deepcopy=False)[trial.number].state.is_finished()

    deadline = None if tune.timeout_s is None else time.monotonic() + tune.timeout_s
    while done < tune.trials and not should_stop() and (
        deadline is None or time.monotonic() < deadline
    ):
        with _storage_errors_as_tune_errors():
            with warnings.catch_warnings():  # Optuna's note that heartbeats suit optimize():
                warnings.simplefilter("ignore", UserWarning)  # this loop sends them itself
                trial = study.ask()
            study.sampler = _trial_sampler(tune, trial.number)
            try:
                try:
                    with _heartbeat(study, trial):
                        value, state = objective(trial), optuna.trial.TrialState.COMPLETE
                except optuna.TrialPruned:
                    value, state = None, optuna.trial.TrialState.PRUNED
                except SomikError:
                    value, state = None, optuna.trial.TrialState.FAIL
                after(study.tell(trial, value, state=state))
            except (ValueError, optuna.exceptions.UpdateFinishedTrialError):
                if not told_elsewhere(trial):
                    raise
    with _storage_errors_as_tune_errors():
        return best_of(study, config.learning)


def importance(study: optuna.Study) -> dict[str, float]:
    """Optuna's parameter importance of the completed trials (PED-ANOVA: how much each
    parameter's distribution in the best trials differs from its distribution in all), labelled
    for a person (:data:`PARAM_LABELS`), largest first; empty with fewer than two completed
    trials."""
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if len(complete) < 2:
        return {}
    evaluator = optuna.importance.PedAnovaImportanceEvaluator()
    raw = optuna.importance.get_param_importances(study, evaluator=evaluator)
    return {PARAM_LABELS.get(k, k): float(v) for k, v in raw.items()}


# --------------------------------------------------------------------------------------------
# Comparing schedules and writing the best


@dataclass(frozen=True)
class Comparison:
    """One schedule measured on seeds: its label, run length, objective and mean quality."""

    label: str
    iterations: int
    value: float
    quality: Quality


def compare(
    config: SomikConfig,
    candidates: dict[str, LearningConfig],
    seeds: tuple[int, ...],
    objective: str,
    setup: ArmSetup | None = None,
) -> list[Comparison]:
    """Measure each candidate (label -> learning configuration) on ``seeds``."""
    setup = setup or ArmSetup.load(config)
    out = []
    for label, learning in candidates.items():
        quality = mean_quality(
            [measure(setup, dataclasses.replace(learning, seed=s)) for s in seeds]
        )
        out.append(Comparison(label, learning.iterations, score(objective, quality), quality))
    return out


def reference_candidates(
    learning: LearningConfig, best: LearningConfig | None, label: str = "tuned"
) -> dict[str, LearningConfig]:
    """The tuned schedule (if any), Table 1 (preset ``paper``) and the ``unsuitable`` preset,
    each preset as :func:`somik.schedule.apply_preset` sets it (its run length and sample
    order), on ``learning``'s lattice."""
    out: dict[str, LearningConfig] = {}
    if best is not None:
        out[label] = best
    out["Table 1 (`paper`)"] = apply_preset(learning, "paper")
    out["`unsuitable`"] = apply_preset(learning, "unsuitable")
    return out


def _fmt(value: float) -> str:
    return f"{value:.3g}" if math.isfinite(value) else "n/a"


def comparison_markdown(rows: list[Comparison], objective: str, seeds: tuple[int, ...]) -> str:
    """The comparison as a markdown table (means over the seeds)."""
    header = [
        "schedule", "iterations", f"objective ({objective})", "waypoint neurons within 1 cm",
        "waypoint spacing CV", "largest waypoint gap (s)", "dead units",
        "PD: RMS joint error (deg)",
    ]
    lines = [
        f"Means over {len(seeds)} seed{'s' if len(seeds) > 1 else ''} "
        f"({', '.join(map(str, seeds))}); lower objective is better.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for r in rows:
        q = r.quality
        cells = [
            r.label, f"{r.iterations:,}", _fmt(r.value), f"{q.within_1cm:.1f} / {q.neurons}",
            _fmt(q.spacing_cv), _fmt(q.max_gap_s), f"{q.dead_units:.1f}", _fmt(q.track_rms_deg),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def schedule_markdown(schedule: tuple[Phase, ...]) -> str:
    """A schedule as a markdown table (phase, until, N, alpha)."""
    lines = ["| phase | until (iteration) | N | α |", "|---|---|---|---|"]
    lines += [f"| {k} | {p.until:,} | {p.radius:g} | {p.alpha:g} |"
              for k, p in enumerate(schedule, start=1)]
    return "\n".join(lines) + "\n"


def best_toml(config: SomikConfig, best: Best, study_name: str, objective: str) -> str:
    """The whole configuration with the tuned learning section, as TOML: ``somik learn
    --schedule FILE`` takes its ``[[learning.schedule]]``, ``--config FILE`` and the GUI's Load
    config take all of it."""
    tuned = dataclasses.replace(config, learning=dataclasses.replace(
        best.learning, seed=config.learning.seed))
    header = (
        f"# somik tune: the best schedule of study {study_name!r} (trial {best.number}, "
        f"objective {objective} = {best.value:.4g})\n"
    )
    return header + dumps_config(tuned)
