"""Searching the learning schedule with Optuna: ``somik tune`` and the GUI's Tune panel.

The paper ends: "to tune parameters suitably is important, however, it is not easy to find its
regularity. Therefore, in tuning the parameters, we must still depend on trial-and-error."
Here the trial and error is a multi-objective Optuna study over a small family of schedules,
each trial judged seed by seed on the counts a user cares about, and the answer is a Pareto
front and a comparison with the paper's schedule on seeds the search never saw.

The family (:func:`schedule_of`) is built on a *reference* schedule, the configuration's
``learning.schedule`` (Table 1 by default), and keeps its number of phases; five parameters
(:data:`RANGES`) reshape it over the configured run length ``learning.iterations``:

- ``phase_warp`` w: phase k ends at ``iterations * (until_k / until_last) ** w`` (1: the
  reference's phase ends; above 1 the early phases are shorter, below 1 longer);
- ``radius_scale`` c and ``radius_floor`` f (a whole number): N_k = max(c N_k, f), rounded to a
  whole number (a floor keeps a neighbourhood to the end, as ``unsuitable`` does). N is read as
  the configuration's ``learning.neighbourhood_n`` says; it is compared with whole lattice
  distances, so a fractional N would move the same neurons as a whole one;
- ``alpha_scale`` a and ``alpha_decay`` d: alpha_k = a alpha_1 (alpha_k / alpha_1) ** d
  (d = 1: the reference's decay; 0: a constant rate; 2: decaying twice as fast), at most 1;
- with ``TuneConfig.options``, the lattice choices of ``LearningConfig`` named in
  :data:`OPTION_FIELDS` too (each over its ``Literal`` choices).

:data:`REFERENCE_PARAMS` (1, 1, 0, 1, 1) give the reference itself: it is trial 0 of a new
study, judged on every seed and never pruned.

Counts (:data:`COUNTS`, :func:`measure`): each seed learns the path, reads the lattice out by
the ``waypoints`` readout (the paper's: every neuron a waypoint) and tracks that trajectory
under PD control; it counts the waypoint neurons within 1 cm of the path (more is better), the
dead units, the waypoint spacing CV, the largest waypoint gap (s) and the PD-tracked RMS joint
error (deg). An objective (:data:`OBJECTIVES`) names the counts searched together, each one
objective of the Optuna study (directions :func:`directions`); a completed trial's values are
its means over ``TuneConfig.seeds`` seeds. The sampler is Optuna's multi-objective TPE or
NSGA-II (:func:`trial_sampler`).

Statistics (:mod:`somik.tune.stats`): a trial is pruned between seeds when it is worse than the
reference, measured on the same seeds, on some count by more than the noise and better on none
(:func:`somik.tune.stats.prune_reason`: Optuna's pruners judge one objective, this rule all of
them). The front (:class:`Front`) is the completed trials no other dominates; a rule
(:data:`PICKS`) ranks the points it may pick (:meth:`Front.candidates`), and
:func:`confirm_front` learns the best ``TuneConfig.confirm_points`` of them and the reference on
fresh seeds and reports, for each, every count's paired difference, its bootstrap interval and
the verdict ("better", "no different", "worse"); the winner (:attr:`Outcome.winner`) is chosen
only among the candidates that beat the reference there (:attr:`Confirmation.wins`), and there
may be none. Parameter importance waits for :data:`IMPORTANCE_MIN_TRIALS` completed trials.

Storage: a study lives in an Optuna storage (an SQLite file by default in ``somik tune``, any
Optuna RDB URL such as PostgreSQL or MySQL, or memory in the GUI); several processes given the
same storage and study name share its trials (``somik tune --jobs N``: :func:`run_jobs`). A
study remembers the objective and a fingerprint of the scenario it was made for
(:func:`open_study`; only the process that creates it writes that record), so a study is never
extended with trials judged differently. A running trial sends heartbeats to a shared storage
(:func:`heartbeat`); one whose process was killed is failed by the next process that opens the
study once they are :data:`STALE_AFTER_S` old. Each trial's sampler is seeded by
``TuneConfig.sampler_seed`` and the trial's number, so processes sharing a study, and a resumed
study, draw different trials, while one worker on a new study draws the same ones every time
(each trial's learning runs are seeded too). A storage that cannot be read or written
(read-only, locked) is a one-line :class:`TuneError`.

Nothing here prints: :func:`search` reports each finished trial to a callback, and asks a
``should_stop`` callback between the seeds of a trial and within each learning and tracking
run (between their slices), so a Stop takes effect within milliseconds (the trial in flight is
recorded as failed, "stopped", never as pruned).
"""

from __future__ import annotations

from . import stats
from .confirm import Confirmation, Outcome, confirm, confirm_front
from .family import (
    COUNTS,
    FRESH_SEED_OFFSET,
    OBJECTIVES,
    OPTION_FIELDS,
    PARAM_LABELS,
    RANGES,
    REFERENCE_PARAMS,
    WHOLE,
    Count,
    ObjectiveName,
    Quality,
    TuneConfig,
    TuneError,
    choices,
    mean_quality,
    measure,
    reference_learning,
    reference_params,
    schedule_of,
    suggest,
)
from .parallel import default_jobs, run_jobs, shares
from .report import (
    confirmation_markdown,
    front_markdown,
    outcome_markdown,
    results_markdown,
    schedule_markdown,
    verdict_line,
)
from .search import (
    IMPORTANCE_MIN_TRIALS,
    Front,
    Point,
    TrialReport,
    front_of,
    front_once_reference_done,
    importance,
    measure_seeds,
    point_toml,
    search,
)
from .stats import PICKS
from .storage import (
    HEARTBEAT_S,
    MADE_WAIT_S,
    STALE_AFTER_S,
    STORAGE_ERRORS,
    STUDY_KEY,
    directions,
    heartbeat,
    open_storage,
    open_study,
    safe_url,
    scenario_fingerprint,
    sqlite_url,
    storage_error,
    storage_errors_as_tune_errors,
    trial_sampler,
)

__all__ = [
    "COUNTS",
    "FRESH_SEED_OFFSET",
    "HEARTBEAT_S",
    "IMPORTANCE_MIN_TRIALS",
    "MADE_WAIT_S",
    "OBJECTIVES",
    "OPTION_FIELDS",
    "PARAM_LABELS",
    "PICKS",
    "RANGES",
    "REFERENCE_PARAMS",
    "STALE_AFTER_S",
    "STORAGE_ERRORS",
    "STUDY_KEY",
    "WHOLE",
    "Confirmation",
    "Count",
    "Front",
    "ObjectiveName",
    "Outcome",
    "Point",
    "Quality",
    "TrialReport",
    "TuneConfig",
    "TuneError",
    "choices",
    "confirm",
    "confirm_front",
    "confirmation_markdown",
    "default_jobs",
    "directions",
    "front_markdown",
    "front_of",
    "front_once_reference_done",
    "heartbeat",
    "importance",
    "mean_quality",
    "measure",
    "measure_seeds",
    "open_storage",
    "open_study",
    "outcome_markdown",
    "point_toml",
    "reference_learning",
    "reference_params",
    "results_markdown",
    "run_jobs",
    "safe_url",
    "scenario_fingerprint",
    "schedule_markdown",
    "schedule_of",
    "search",
    "shares",
    "sqlite_url",
    "stats",
    "storage_error",
    "storage_errors_as_tune_errors",
    "suggest",
    "trial_sampler",
    "verdict_line",
]
