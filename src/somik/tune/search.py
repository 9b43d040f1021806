"""The search itself (trials on seeds, progress reports, the best trial), parameter
importance, and the comparison of schedules on fresh seeds."""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import optuna

from somik.arms import ArmSetup
from somik.config import (
    LearningConfig,
    Phase,
    SomikConfig,
    dumps_config,
)
from somik.errors import SomikError, Stopped
from somik.schedule import apply_preset

from .family import (
    OPTION_FIELDS,
    PARAM_LABELS,
    Quality,
    TuneConfig,
    mean_quality,
    measure,
    reference_learning,
    reference_params,
    score,
    shortfalls,
    suggest,
)
from .storage import heartbeat, storage_errors_as_tune_errors, trial_sampler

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
        with storage_errors_as_tune_errors():
            with warnings.catch_warnings():  # Optuna's note that heartbeats suit optimize():
                warnings.simplefilter("ignore", UserWarning)  # this loop sends them itself
                trial = study.ask()
            study.sampler = trial_sampler(tune, trial.number)
            try:
                try:
                    with heartbeat(study, trial):
                        value, state = objective(trial), optuna.trial.TrialState.COMPLETE
                except optuna.TrialPruned:
                    value, state = None, optuna.trial.TrialState.PRUNED
                except SomikError:
                    value, state = None, optuna.trial.TrialState.FAIL
                after(study.tell(trial, value, state=state))
            except (ValueError, optuna.exceptions.UpdateFinishedTrialError):
                if not told_elsewhere(trial):
                    raise
    with storage_errors_as_tune_errors():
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
