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

from . import stats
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
    results_markdown,
    schedule_markdown,
    verdict_line,
)
from .search import (
    IMPORTANCE_MIN_TRIALS,
    Confirmation,
    Front,
    Point,
    TrialReport,
    confirm,
    front_of,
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
    "Point",
    "Quality",
    "TrialReport",
    "TuneConfig",
    "TuneError",
    "choices",
    "confirm",
    "confirmation_markdown",
    "default_jobs",
    "directions",
    "front_markdown",
    "front_of",
    "heartbeat",
    "importance",
    "mean_quality",
    "measure",
    "measure_seeds",
    "open_storage",
    "open_study",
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
