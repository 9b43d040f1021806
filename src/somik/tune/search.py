"""The search itself: trials learned seed by seed and pruned between seeds, progress reports,
the points of a study and its Pareto front, parameter importance, and a point as TOML."""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import optuna

from somik.arms import ArmSetup
from somik.config import LearningConfig, Phase, SomikConfig, dumps_config
from somik.errors import SomikError, Stopped

from . import stats
from .family import (
    OPTION_FIELDS,
    PARAM_LABELS,
    TuneConfig,
    measure,
    reference_learning,
    reference_params,
    suggest,
)
from .storage import heartbeat, storage_errors_as_tune_errors, trial_sampler

# --------------------------------------------------------------------------------------------
# Points of a study


@dataclass(frozen=True)
class Point:
    """A finished trial: its number, learning configuration and counts on each seed it learned.

    Attributes:
        number: the trial's number in the study (0-based; 0 is the reference on a new study).
        learning: its learning configuration (schedule, run length, lattice choices).
        per_seed: its counts (:data:`~somik.tune.COUNTS` and the learning time ``learn_s``) on
            each seed, in seed order: all the search's seeds, or fewer if it was pruned.
        pruned: why it was pruned (None: judged on every seed).
    """

    number: int
    learning: LearningConfig
    per_seed: tuple[dict[str, float], ...]
    pruned: str | None = None

    @property
    def means(self) -> dict[str, float]:
        """Its mean counts over the seeds it learned."""
        return stats.means(self.per_seed)


def _point(trial: optuna.trial.FrozenTrial, learning: LearningConfig) -> Point | None:
    attrs = trial.user_attrs
    if "schedule" not in attrs or not attrs.get("per_seed"):
        return None
    schedule = tuple(Phase(int(u), float(n), float(a)) for u, n, a in attrs["schedule"])
    mine = dataclasses.replace(learning, schedule=schedule, **attrs.get("options", {}))
    return Point(trial.number, mine, tuple(attrs["per_seed"]), attrs.get("pruned"))


@dataclass(frozen=True)
class Front:
    """What a study found: the reference, every finished trial and the Pareto front.

    Attributes:
        reference: the reference (Table 1 by default) judged on every seed.
        points: every completed or pruned trial, by number.
        front: the completed trials no other completed trial dominates on ``counts`` (means
            over the search's seeds; :func:`somik.tune.stats.pareto_front`), by number.
        counts: the counts of the objective.
    """

    reference: Point
    points: tuple[Point, ...]
    front: tuple[Point, ...]
    counts: tuple[str, ...]

    @property
    def completed(self) -> tuple[Point, ...]:
        """The trials judged on every seed (not pruned)."""
        return tuple(p for p in self.points if p.pruned is None)

    def candidates(self, rule: str, limit: int | None = None) -> tuple[Point, ...]:
        """The front's points ``rule`` may pick, best first on the search's seeds
        (:func:`somik.tune.stats.ranked`), at most ``limit`` of them (None: all)."""
        keys = stats.ranked(rule, {p.number: p.per_seed for p in self.front},
                            self.reference.per_seed, self.counts)
        by_number = {p.number: p for p in self.front}
        return tuple(by_number[k] for k in keys[:limit])

    def pick(self, rule: str) -> Point | None:
        """The front's point ``rule`` ranks first on the search's seeds, or None."""
        return next(iter(self.candidates(rule, 1)), None)


def front_of(study: optuna.Study, config: SomikConfig, tune: TuneConfig) -> Front | None:
    """The front of ``study`` (any worker's trials) on ``config``'s lattice; None before the
    reference has completed."""
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    with storage_errors_as_tune_errors():
        trials = study.get_trials(deepcopy=False, states=finished)
    pairs = [(t, _point(t, config.learning)) for t in trials]
    points = [p for _, p in pairs if p is not None]
    ref_params = reference_params(config.learning, tune)
    reference = next((p for t, p in pairs if p is not None and p.pruned is None
                      and t.params == ref_params and len(p.per_seed) == tune.seeds), None)
    if reference is None:
        return None
    complete = {p.number: p.means for p in points if p.pruned is None}
    on_front = set(stats.pareto_front(complete, tune.counts))
    return Front(reference, tuple(points), tuple(p for p in points if p.number in on_front),
                 tune.counts)


def front_once_reference_done(study: optuna.Study, config: SomikConfig, tune: TuneConfig,
                              poll_s: float = 0.2) -> Front | None:
    """The front of ``study`` (:func:`front_of`), once its reference trial has completed: while
    another process runs it (a process sharing the study may finish its own trials first), wait
    for it; None when no process is running it (it failed, or was killed and is failed here
    once its heartbeats are :data:`~somik.tune.STALE_AFTER_S` old)."""
    reference = reference_params(config.learning, tune)
    while (found := front_of(study, config, tune)) is None:
        with storage_errors_as_tune_errors():
            with warnings.catch_warnings():  # "experimental" in Optuna
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                optuna.storages.fail_stale_trials(study)
            running = study.get_trials(deepcopy=False,
                                       states=(optuna.trial.TrialState.RUNNING,))
        if not any(reference in (t.params, t.system_attrs.get("fixed_params"))
                   for t in running):
            return front_of(study, config, tune)  # None, unless it completed meanwhile
        time.sleep(poll_s)
    return found


# --------------------------------------------------------------------------------------------
# The search


@dataclass(frozen=True)
class TrialReport:
    """One finished trial, as the progress callback receives it.

    Attributes:
        number: the trial's number in the study (0-based).
        means: its mean counts over the seeds it learned (None: it failed or was stopped).
        seeds: the seeds it learned; ``pruned`` why it stopped early (None: it did not).
        done: trials this worker has finished; ``total`` the trials it was asked for.
        elapsed_s: time since this worker started, s.
    """

    number: int
    means: dict[str, float] | None
    seeds: int
    pruned: str | None
    done: int
    total: int
    elapsed_s: float


def measure_seeds(setup: ArmSetup, learning: LearningConfig, seeds: Sequence[int],
                  should_stop: Callable[[], bool] | None = None) -> list[dict[str, float]]:
    """``learning``'s counts on each of ``seeds`` (see :func:`somik.tune.measure`)."""
    out = []
    for seed in seeds:
        quality = measure(setup, dataclasses.replace(learning, seed=seed), should_stop)
        out.append({**quality.counts(), "learn_s": quality.learn_s})
    return out


def search(
    study: optuna.Study,
    config: SomikConfig,
    tune: TuneConfig,
    should_stop: Callable[[], bool] = lambda: False,
    on_trial: Callable[[TrialReport], None] | None = None,
    setup: ArmSetup | None = None,
    storage: optuna.storages.BaseStorage | None = None,
) -> Front | None:
    """Run ``tune.trials`` trials of ``study`` (opened by :func:`open_study` for the same
    ``config`` and ``tune``) in this thread; return the study's front.

    Each trial learns its schedule seed by seed; from ``tune.prune_after`` seeds on, with
    ``tune.prune``, it is pruned when :func:`somik.tune.stats.prune_reason` says it cannot win
    against the reference on the same seeds. A completed trial's values are its mean counts
    over all ``tune.seeds``.

    Args:
        should_stop: asked before each learning run and within it (between the engine's
            slices, the tracking's); True ends the search within milliseconds (the trial in
            flight is recorded as failed, "stopped").
        on_trial: called after each trial (progress; never called concurrently).
        setup: the loaded arm and path of ``config`` (loaded here if None).
        storage: the storage ``study`` was opened on: a shared one is told, while a trial
            runs, that its process is alive (see :func:`somik.tune.heartbeat`).
    """
    setup = setup or ArmSetup.load(config)
    seeds = tune.seed_list(config.learning)
    t0 = time.perf_counter()
    done = 0
    reference = reference_learning(config.learning)
    measured: dict[LearningConfig, list[dict[str, float]]] = {}  # this worker's runs
    found = front_of(study, config, tune)
    if found is not None:  # another worker's reference trial
        measured[reference] = list(found.reference.per_seed)

    def runs(learning: LearningConfig, k: int) -> dict[str, float]:
        """``learning``'s counts on seed k (measured once by this worker)."""
        have = measured.setdefault(learning, [])
        while len(have) <= k:
            if should_stop():
                raise Stopped("stopped")
            have += measure_seeds(setup, learning, [seeds[len(have)]], should_stop)
        return have[k]

    def objective(trial: optuna.Trial) -> list[float]:
        learning = suggest(trial, config.learning, tune)
        trial.set_user_attr("schedule", [[p.until, p.radius, p.alpha] for p in learning.schedule])
        if tune.options:
            trial.set_user_attr("options", {n: getattr(learning, n) for n in OPTION_FIELDS})
        per_seed: list[dict[str, float]] = []
        for k in range(len(seeds)):
            per_seed.append(runs(learning, k))
            if (tune.prune and learning != reference and tune.prune_after <= k + 1 < len(seeds)):
                ref = [runs(reference, j) for j in range(len(seeds))]
                reason = stats.prune_reason(tune.counts, per_seed, ref)
                if reason is not None:
                    trial.set_user_attr("per_seed", per_seed)
                    trial.set_user_attr("pruned", reason)
                    raise optuna.TrialPruned(reason)
        trial.set_user_attr("per_seed", per_seed)
        means = stats.means(per_seed)
        return [means[n] for n in tune.counts]

    def after(trial: optuna.trial.FrozenTrial) -> None:
        nonlocal done
        done += 1
        if on_trial is None:
            return
        per_seed = trial.user_attrs.get("per_seed")
        on_trial(TrialReport(
            trial.number, stats.means(per_seed) if per_seed else None,
            len(per_seed or ()), trial.user_attrs.get("pruned"), done, tune.trials,
            time.perf_counter() - t0,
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
        with storage_errors_as_tune_errors():
            with warnings.catch_warnings():  # Optuna's note that heartbeats suit optimize():
                warnings.simplefilter("ignore", UserWarning)  # this loop sends them itself
                trial = study.ask()
            study.sampler = trial_sampler(tune, trial.number)
            try:
                try:
                    with heartbeat(storage, study, trial):
                        values, state = objective(trial), optuna.trial.TrialState.COMPLETE
                except optuna.TrialPruned:
                    values, state = None, optuna.trial.TrialState.PRUNED
                except Stopped:
                    trial.set_user_attr("stopped", True)
                    values, state = None, optuna.trial.TrialState.FAIL
                except SomikError:
                    values, state = None, optuna.trial.TrialState.FAIL
                except BaseException:  # Ctrl-C: the trial failed, not left running
                    study.tell(trial, None, state=optuna.trial.TrialState.FAIL)
                    raise
                finished = study.tell(trial, values, state=state)
                if state != optuna.trial.TrialState.FAIL or not should_stop():
                    after(finished)
            except (ValueError, optuna.exceptions.UpdateFinishedTrialError):
                if not told_elsewhere(trial):
                    raise
    return front_of(study, config, tune)


# --------------------------------------------------------------------------------------------
# Importance, and a point as a file


IMPORTANCE_MIN_TRIALS = 30
"""Fewest trials judged on every seed before parameter importance is reported: PED-ANOVA
compares each parameter's distribution in the best tenth of the trials with its distribution
in all, and under 30 that best tenth holds one or two trials, whose parameters are chance."""


def importance(study: optuna.Study, counts: Sequence[str]) -> dict[str, dict[str, float]]:
    """Optuna's parameter importance (PED-ANOVA) of the completed trials for each count (its
    own target: the counts pull different ways), labelled for a person (:data:`PARAM_LABELS`),
    largest first; empty below :data:`IMPORTANCE_MIN_TRIALS` completed trials."""
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if len(complete) < IMPORTANCE_MIN_TRIALS:
        return {}
    out: dict[str, dict[str, float]] = {}
    for k, name in enumerate(counts):
        sign = -1.0 if stats.COUNTS[name].higher_is_better else 1.0  # the best: the lowest
        with warnings.catch_warnings():  # "experimental", and a note that low is best
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            warnings.simplefilter("ignore", UserWarning)
            raw = optuna.importance.get_param_importances(
                study, evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                target=lambda t, k=k, sign=sign: sign * t.values[k])
        out[name] = {PARAM_LABELS.get(p, p): float(v) for p, v in raw.items()}
    return out


def point_toml(config: SomikConfig, point: Point, study_name: str, rule: str,
               note: str | None = None) -> str:
    """The whole configuration with ``point``'s learning section, as TOML: ``somik learn
    --schedule FILE`` takes its ``[[learning.schedule]]``, ``--config FILE`` and the GUI's Load
    config take all of it. ``note``: a line of comment under the first (what the fresh seeds
    said of it)."""
    tuned = dataclasses.replace(config, learning=dataclasses.replace(
        point.learning, seed=config.learning.seed))
    header = f"# somik tune: trial {point.number} of study {study_name!r} (--pick {rule})\n"
    if note is not None:
        header += "".join(f"# {line}\n" for line in note.splitlines())
    return header + dumps_config(tuned)
