"""The statistics of the search: the noise of a count, the rule that prunes a trial between its
seeds, the Pareto front, the picks, and the paired comparison with the reference on fresh
seeds. Pure numpy, no Optuna: each function takes per-seed counts (dicts of :data:`COUNTS`)."""

from __future__ import annotations

import math
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from somik.errors import ConfigError

from .family import COUNTS

PerSeed = Sequence[dict[str, float]]
"""A schedule's counts on each seed, in seed order."""

PRUNE_WORSE_Z = 2.0
"""A trial is pruned when it is worse than the reference on some count by more than this many
standard errors of the paired difference ..."""

PRUNE_BETTER_Z = 1.0
"""... and better on none by more than this many (it cannot dominate the reference, nor trade
one count for another; see :func:`prune_reason`)."""

NO_WORSE_Z = 1.0
"""A mean within this many standard errors on the worse side of the reference's is "no worse
within its noise" (the picks ``best-*``)."""

CONFIDENCE = 0.95
"""The paired bootstrap interval of the final comparison."""

BOOTSTRAP_RESAMPLES = 10_000
"""Resamples of the paired bootstrap (seeded: the interval is the same every run)."""


def worse_by(name: str, mine: PerSeed, reference: PerSeed) -> np.ndarray:
    """Seed by seed, how much worse ``mine`` is than ``reference`` on count ``name`` (negative:
    better); the first ``len(mine)`` seeds of the reference are paired with ``mine``'s."""
    count = COUNTS[name]
    return np.array([count.worse_by(m[name], r[name]) for m, r in zip(mine, reference,
                                                                         strict=False)])


def standard_error(name: str, diffs: np.ndarray, reference: PerSeed) -> float:
    """The standard error of the mean paired difference ``diffs`` on count ``name``: the larger
    of the differences' own spread and the spread two independent runs of the reference would
    show (sqrt(2) times the reference's seed-to-seed standard deviation over all its seeds), a
    count's spread never taken below half its resolution; over sqrt(number of seeds)."""
    n = len(diffs)
    own = float(np.std(diffs, ddof=1)) if n > 1 else 0.0
    values = [r[name] for r in reference]
    ref_sd = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
    spread = max(own, math.sqrt(2.0) * ref_sd, COUNTS[name].resolution / 2.0)
    return spread / math.sqrt(max(n, 1))


def _z(name: str, diffs: np.ndarray, reference: PerSeed) -> float:
    """The mean of ``diffs`` in standard errors (a difference with no noise at all: +-inf)."""
    mean, se = float(np.mean(diffs)), standard_error(name, diffs, reference)
    if se > 0:
        return mean / se
    return 0.0 if mean == 0 else math.copysign(math.inf, mean)


def prune_reason(counts: Sequence[str], mine: PerSeed, reference: PerSeed) -> str | None:
    """Why a trial measured on the seeds of ``mine`` so far cannot win, or None.

    The rule (Optuna's pruners judge one objective; this one judges all the counts at once,
    against the reference measured on the same seeds): prune when, on some count, the running
    mean paired difference is worse than the reference's by more than :data:`PRUNE_WORSE_Z`
    standard errors (:func:`standard_error`), and on no count better by more than
    :data:`PRUNE_BETTER_Z`. Such a trial is worse than the reference somewhere beyond the seed
    to seed noise and nowhere clearly better: it will not dominate the reference, and it is no
    trade-off worth seeing on the front."""
    worse: list[str] = []
    for name in counts:
        z = _z(name, worse_by(name, mine, reference), reference)
        if z < -PRUNE_BETTER_Z:
            return None
        if z > PRUNE_WORSE_Z:
            worse.append(f"{COUNTS[name].label} z = {z:.1f}")
    if not worse:
        return None
    return f"worse than the reference after {len(mine)} seeds: " + ", ".join(worse)


def means(per_seed: PerSeed) -> dict[str, float]:
    """The mean of each count over the seeds."""
    return {name: float(np.mean([s[name] for s in per_seed])) for name in per_seed[0]}


def dominates(a: dict[str, float], b: dict[str, float], counts: Sequence[str]) -> bool:
    """Whether ``a`` is no worse than ``b`` on every count and better on one."""
    diffs = [COUNTS[name].worse_by(a[name], b[name]) for name in counts]
    return all(d <= 0 for d in diffs) and any(d < 0 for d in diffs)


def pareto_front(points: dict[int, dict[str, float]], counts: Sequence[str]) -> list[int]:
    """The keys of the points no other point dominates (on ``counts``), in key order; of points
    with the same counts, the first."""
    front: list[int] = []
    for key in sorted(points):
        me = points[key]
        if any(dominates(points[o], me, counts) for o in points if o != key):
            continue
        if any(all(points[f][n] == me[n] for n in counts) for f in front):
            continue
        front.append(key)
    return front


PICK_COUNTS: dict[str, str] = {
    "within-1cm": "within_1cm",
    "dead-units": "dead_units",
    "spacing-cv": "spacing_cv",
    "largest-gap": "max_gap_s",
    "tracking": "track_rms_deg",
}
"""The ``best-*`` picks' names -> the count each is best on."""

Pick = Literal["ahead-of-table1", "dominates-table1", "best-within-1cm", "best-dead-units",
               "best-spacing-cv", "best-largest-gap", "best-tracking"]
PICKS: tuple[str, ...] = typing.get_args(Pick)
"""The rules that pick one point of the front (:func:`pick`)."""


def check_pick(rule: str, counts: Sequence[str]) -> None:
    """A one-line ConfigError unless ``rule`` can pick a point of a front of ``counts``."""
    if rule not in PICKS:
        raise ConfigError(f"--pick must be one of {', '.join(PICKS)}; got {rule!r}")
    target = PICK_COUNTS.get(rule.removeprefix("best-"))
    if target is not None and target not in counts:
        raise ConfigError(f"--pick {rule}: the objective does not search "
                          f"{COUNTS[target].label} (use --objective tracking)")


def z_scores(counts: Sequence[str], mine: PerSeed, reference: PerSeed) -> dict[str, float]:
    """On each count, the mean paired difference from the reference in standard errors
    (positive: worse)."""
    return {name: _z(name, worse_by(name, mine, reference), reference) for name in counts}


def score(rule: str, mine: PerSeed, reference: PerSeed, counts: Sequence[str]) -> float:
    """How far ahead of ``reference`` ``rule`` ranks ``mine`` (lower is better): for
    ``ahead-of-table1`` and ``dominates-table1`` the sum of its z-scores (:func:`z_scores`,
    positive: worse), for ``best-COUNT`` how much worse it is on that count (negative:
    better)."""
    if rule in ("ahead-of-table1", "dominates-table1"):
        return sum(z_scores(counts, mine, reference).values())
    target = PICK_COUNTS[rule.removeprefix("best-")]
    return COUNTS[target].worse_by(means(mine)[target], means(reference)[target])


def qualifies(rule: str, mine: PerSeed, reference: PerSeed, counts: Sequence[str]) -> bool:
    """Whether ``mine`` may be picked by ``rule`` (see :func:`ranked`)."""
    ref_means, own = means(reference), means(mine)
    if rule == "dominates-table1":
        return dominates(own, ref_means, counts)
    z = z_scores(counts, mine, reference)
    if rule == "ahead-of-table1":
        ahead = any(COUNTS[n].worse_by(own[n], ref_means[n]) < 0 for n in counts)
        return ahead and all(z[n] <= NO_WORSE_Z for n in counts)
    target = PICK_COUNTS[rule.removeprefix("best-")]
    better = COUNTS[target].worse_by(own[target], ref_means[target]) < 0
    return better and all(z[n] <= NO_WORSE_Z for n in counts if n != target)


def ranked(rule: str, front: dict[int, PerSeed], reference: PerSeed,
           counts: Sequence[str]) -> list[int]:
    """The keys of the points of ``front`` (key -> its counts on the search's seeds) that
    ``rule`` may pick, best first (ties: the lower key first).

    - ``ahead-of-table1``: the points better than the reference on one count or more and
      no worse on any within its noise (at most :data:`NO_WORSE_Z` standard errors worse),
      ranked by the sum of z-scores of improvement (:func:`z_scores`), so a lead of several
      standard errors counts more than a lead of a hair on each count, and a hair's
      shortfall does not rule out a large lead.
    - ``dominates-table1``: the same among the points whose means dominate the reference's
      (no worse on any count, better on one).
    - ``best-COUNT`` (``within-1cm``, ``dead-units``, ``spacing-cv``, ``largest-gap``,
      ``tracking``): the points better than the reference on that count and no worse on
      the others within their noise (at most :data:`NO_WORSE_Z` standard errors worse),
      the best on it first.
    """
    check_pick(rule, counts)
    scored = sorted((score(rule, per_seed, reference, counts), key)
                    for key, per_seed in front.items()
                    if qualifies(rule, per_seed, reference, counts))
    return [key for _, key in scored]


def pick(rule: str, front: dict[int, PerSeed], reference: PerSeed,
         counts: Sequence[str]) -> int | None:
    """The first of :func:`ranked`: the point of ``front`` that ``rule`` names, or None when
    none qualifies."""
    order = ranked(rule, front, reference, counts)
    return order[0] if order else None


WIN_COUNTS: tuple[str, ...] = ("within_1cm", "dead_units", "spacing_cv")
"""The counts a schedule must be better on, on the fresh seeds, to beat the reference (one of
them, or the count a ``best-*`` rule names): the ones the path's waypoints are judged by."""


def win_counts(rule: str) -> tuple[str, ...]:
    """The counts a point picked by ``rule`` may win on (:data:`WIN_COUNTS`, and the count of
    a ``best-*`` rule)."""
    target = PICK_COUNTS.get(rule.removeprefix("best-"))
    return WIN_COUNTS + ((target,) if target is not None and target not in WIN_COUNTS else ())


@dataclass(frozen=True)
class Paired:
    """One count of the final comparison: both schedules on the same fresh seeds.

    Attributes:
        name: the count (:data:`COUNTS`).
        reference: the reference's mean; ``mine`` the picked schedule's.
        difference: the mean of mine minus the reference's, seed by seed.
        low, high: its paired bootstrap interval (:data:`CONFIDENCE`).
        verdict: "better", "no different" or "worse" (the interval wholly on the better side,
            containing 0, or wholly on the worse side).
    """

    name: str
    reference: float
    mine: float
    difference: float
    low: float
    high: float
    verdict: str


def paired_comparison(counts: Sequence[str], mine: PerSeed, reference: PerSeed,
                      seed: int = 0) -> list[Paired]:
    """Each count of ``mine`` against ``reference`` on the same seeds: the mean difference and
    its percentile bootstrap interval (the seeds resampled with replacement, both schedules'
    values of a seed kept together), and the verdict."""
    if len(mine) != len(reference) or len(mine) < 2:
        raise ConfigError("a paired comparison needs the same seeds, two or more, for both")
    rng = np.random.default_rng(seed)
    n = len(mine)
    picks = rng.integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))
    tail = (1.0 - CONFIDENCE) / 2.0
    out = []
    for name in counts:
        d = np.array([m[name] - r[name] for m, r in zip(mine, reference, strict=True)])
        boot = d[picks].mean(axis=1)
        low, high = (float(v) for v in np.quantile(boot, [tail, 1.0 - tail]))
        sign = 1.0 if COUNTS[name].higher_is_better else -1.0  # + : mine better
        gain = sorted((sign * low, sign * high))
        verdict = "better" if gain[0] > 0 else "worse" if gain[1] < 0 else "no different"
        out.append(Paired(name, float(np.mean([r[name] for r in reference])),
                          float(np.mean([m[name] for m in mine])), float(d.mean()), low, high,
                          verdict))
    return out
