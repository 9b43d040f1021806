"""The search's settings, the schedule family it searches, and a schedule's counts on one seed
(measured by learning, reading out and tracking)."""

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
SamplerName = Literal["tpe", "nsga2"]


@dataclass(frozen=True)
class Count:
    """One count a trial is judged on.

    Attributes:
        label: what it is, for a person.
        higher_is_better: True for the neurons within 1 cm, False for the rest.
        resolution: the smallest step it moves by on one seed (1 for a count of neurons, 0 for
            a continuous measure); the noise of a count is never taken below half of it.
        short: a short label (plot axes).
    """

    label: str
    higher_is_better: bool
    resolution: float
    short: str

    def worse_by(self, mine: float, reference: float) -> float:
        """How much worse ``mine`` is than ``reference`` (negative: better)."""
        return reference - mine if self.higher_is_better else mine - reference


COUNTS: dict[str, Count] = {
    "within_1cm": Count("waypoint neurons within 1 cm of the path", True, 1.0,
                        "within 1 cm (neurons, higher is better)"),
    "dead_units": Count("dead units (neurons)", False, 1.0, "dead units (neurons)"),
    "spacing_cv": Count("waypoint spacing CV", False, 0.0, "spacing CV"),
    "max_gap_s": Count("largest waypoint gap (s)", False, 0.0, "largest gap (s)"),
    "track_rms_deg": Count("PD: RMS joint error (deg)", False, 0.0, "PD RMS error (deg)"),
}
"""The counts a user cares about, by their :class:`Quality` field (see the package docstring)."""

OBJECTIVES: dict[str, tuple[str, ...]] = {
    "waypoints": ("within_1cm", "dead_units", "spacing_cv", "max_gap_s"),
    "tracking": ("within_1cm", "dead_units", "spacing_cv", "max_gap_s", "track_rms_deg"),
    "spacing": ("spacing_cv",),
}
"""Objective name -> the counts searched together (each one objective of the study)."""

OPTION_FIELDS: tuple[str, ...] = ("sampling", "distance", "neighbourhood", "neighbourhood_n")
"""The ``LearningConfig`` choices searched with ``TuneConfig.options``: sample order, the
neighbourhood's shape (a square or a disc) and kind (hard or Gaussian), and what N(t) measures."""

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

    trials: int = 200
    """Trials (schedules tried) by this command, shared among its worker processes."""
    seeds: int = 10
    """Seeds a trial that is not pruned is judged on (the learning seed, that seed + 1, ...)."""
    prune: bool = True
    """Stop a trial early, between its seeds, once it is worse than the reference (Table 1) on
    a count by more than the noise and better on none."""
    prune_after: int = 3
    """Seeds every trial is learned on before it may be pruned."""
    objective: ObjectiveName = "waypoints"
    """The counts searched together. waypoints: neurons within 1 cm, dead units, spacing CV,
    largest gap; tracking: those and the PD-tracked RMS joint error; spacing: spacing CV alone."""
    options: bool = False
    """Also search the lattice choices: sample order, neighbourhood shape and kind, and what
    N(t) measures."""
    sampler: SamplerName = "tpe"
    """Optuna's multi-objective sampler. tpe: tree-structured Parzen estimator; nsga2: the
    NSGA-II genetic algorithm."""
    sampler_seed: int = 0
    """Seed of the sampler (with one process the trials are then reproducible)."""
    confirm_seeds: int = 20
    """Fresh seeds (never used by the search) the candidates of --pick are compared with the
    reference on, seed by seed."""
    confirm_points: int = 5
    """Candidates of --pick (the best on the search's seeds first) confirmed on the fresh
    seeds; the one written is chosen only among those that beat the reference there."""
    timeout_s: float | None = None
    """Stop starting trials after this many seconds (none: no limit)."""

    def __post_init__(self) -> None:
        for name, lo, hi in (("trials", 1, 100_000), ("seeds", 1, 100),
                             ("prune_after", 1, 100), ("confirm_seeds", 2, 1000),
                             ("confirm_points", 1, 100),
                             ("sampler_seed", 0, 2**32 - 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ConfigError(f"tune {name} must be an integer in [{lo}, {hi}], got {value!r}")
        if self.objective not in OBJECTIVES:
            raise ConfigError(
                f"tune objective must be one of {', '.join(OBJECTIVES)}; got {self.objective!r}"
            )
        if self.sampler not in typing.get_args(SamplerName):
            raise ConfigError(f"tune sampler must be tpe or nsga2, got {self.sampler!r}")
        if self.timeout_s is not None and not (
            isinstance(self.timeout_s, int | float) and math.isfinite(self.timeout_s)
            and self.timeout_s > 0
        ):
            raise ConfigError(f"tune timeout must be a number of seconds > 0, got "
                              f"{self.timeout_s!r}")

    @property
    def counts(self) -> tuple[str, ...]:
        """The counts of the objective (:data:`OBJECTIVES`)."""
        return OBJECTIVES[self.objective]

    def seed_list(self, learning: LearningConfig) -> tuple[int, ...]:
        """The learning seeds of every trial."""
        return tuple(learning.seed + k for k in range(self.seeds))

    def confirm_seed_list(self, learning: LearningConfig) -> tuple[int, ...]:
        """The fresh seeds of the final comparison: from the learning seed + 1000 on, never
        among a search's (at most 100) seeds."""
        return tuple(learning.seed + FRESH_SEED_OFFSET + k for k in range(self.confirm_seeds))


FRESH_SEED_OFFSET = 1000
"""The final comparison's seeds start this far after the learning seed."""


# --------------------------------------------------------------------------------------------
# The family of schedules


RANGES: dict[str, tuple[float, float, bool]] = {
    "phase_warp": (0.3, 3.0, True),
    "radius_scale": (0.25, 2.0, True),
    "radius_floor": (0, 3, False),
    "alpha_scale": (0.2, 2.5, True),
    "alpha_decay": (0.0, 2.0, False),
}
"""Search parameter -> (low, high, log scale); every range holds the reference's value. The
least N is a whole number (:data:`WHOLE`), the others are continuous."""

WHOLE: frozenset[str] = frozenset({"radius_floor"})
"""The search parameters that are whole numbers."""

REFERENCE_PARAMS: dict[str, float] = {
    "phase_warp": 1.0, "radius_scale": 1.0, "radius_floor": 0, "alpha_scale": 1.0,
    "alpha_decay": 1.0,
}
"""The parameters that give the reference schedule itself (the first trial of a study)."""


def schedule_of(
    params: dict[str, Any], reference: tuple[Phase, ...], iterations: int
) -> tuple[Phase, ...]:
    """The family member of ``reference`` (see the module docstring) for search parameters
    ``params`` over a run of ``iterations``. N is rounded to a whole number, as Table 1's are
    (the lattice distances it is compared with are whole, so under the hard neighbourhood a
    fractional N would move the same neurons as a whole one and only look more precise), alpha
    to four significant digits (what is evaluated is exactly what is written);
    :data:`REFERENCE_PARAMS` give a whole-numbered reference's rows back, ended at
    ``iterations``."""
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
        radius = float(round(max(params["radius_scale"] * row.radius, params["radius_floor"])))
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
    params = {name: trial.suggest_int(name, int(lo), int(hi)) if name in WHOLE
              else trial.suggest_float(name, lo, hi, log=log)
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

    def counts(self) -> dict[str, float]:
        """The counts (:data:`COUNTS`) by name."""
        return {name: float(getattr(self, name)) for name in COUNTS}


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
