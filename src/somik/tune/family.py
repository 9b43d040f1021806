"""The search's settings, the schedule family it searches, and a schedule's quality on
seeds (measured, averaged, scored against Table 1)."""

from __future__ import annotations

import dataclasses
import math
import time
import typing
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
)
from somik.errors import ConfigError, SomikError, Stopped
from somik.metrics_table import run_metrics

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


def choices(name: str) -> tuple[str, ...]:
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
            changes[name] = trial.suggest_categorical(name, choices(name))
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
