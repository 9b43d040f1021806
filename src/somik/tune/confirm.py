"""The final word on fresh seeds: the front points a rule may pick (the best few on the search's
seeds), each learned with the reference on seeds the search never used and compared with it
seed by seed, and the winner chosen only among the points that beat the reference there.

Which trials a search with several workers draws depends on the workers' timing, and the best
point on the search's ten seeds is often ahead by luck. Confirming several candidates on the
same fresh seeds (the reference learned once for all of them) and keeping only those that are
better on a count by more than its paired interval and worse on none makes the answer depend
on what the schedules do, not on which one happened to lead."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from somik.arms import ArmSetup
from somik.config import SomikConfig

from . import stats
from .family import TuneConfig
from .search import Front, Point, measure_seeds


@dataclass(frozen=True)
class Confirmation:
    """One point and the reference on the same fresh seeds.

    Attributes:
        point: the point (from the search).
        seeds: the fresh seeds.
        rows: each count's paired difference and verdict.
        per_seed: the point's counts on each fresh seed.
        rule: the ``--pick`` rule it was a candidate of (it decides the counts it may win on,
            :func:`somik.tune.stats.win_counts`).
    """

    point: Point
    seeds: tuple[int, ...]
    rows: tuple[stats.Paired, ...]
    per_seed: tuple[dict[str, float], ...] = ()
    rule: str = "ahead-of-table1"

    def verdicts(self, verdict: str) -> tuple[str, ...]:
        """The counts whose verdict is ``verdict`` ("better", "no different", "worse")."""
        return tuple(r.name for r in self.rows if r.verdict == verdict)

    @property
    def wins(self) -> bool:
        """Better than the reference on one of the counts it may win on (within 1 cm, dead
        units, spacing CV, or the count of a ``best-*`` rule) by more than its interval, and
        worse on none."""
        return bool(set(self.verdicts("better")) & set(stats.win_counts(self.rule))) and \
            not self.verdicts("worse")


@dataclass(frozen=True)
class Outcome:
    """The candidates of a rule confirmed on fresh seeds, and the winner among them.

    Attributes:
        rule: the ``--pick`` rule.
        seeds: the fresh seeds.
        reference: the reference's counts on each of them.
        confirmations: each candidate's comparison, in the rule's order on the search's seeds
            (the best first).
        counts: the counts of the objective.
    """

    rule: str
    seeds: tuple[int, ...]
    reference: tuple[dict[str, float], ...]
    confirmations: tuple[Confirmation, ...]
    counts: tuple[str, ...]

    @property
    def confirmed(self) -> tuple[Confirmation, ...]:
        """The candidates that beat the reference on the fresh seeds."""
        return tuple(c for c in self.confirmations if c.wins)

    @property
    def winner(self) -> Confirmation | None:
        """Of the confirmed candidates, the one ``rule`` ranks first on the fresh seeds
        (:func:`somik.tune.stats.score`: more seeds than the search's, and none of them chose
        the candidates); None when none is confirmed."""
        confirmed = self.confirmed
        if not confirmed:
            return None
        return min(confirmed, key=lambda c: (stats.score(self.rule, c.per_seed,
                                                         self.reference, self.counts),
                                             c.point.number))


def _compared(point: Point, seeds: tuple[int, ...], mine: Sequence[dict[str, float]],
              reference: Sequence[dict[str, float]], counts: tuple[str, ...],
              rule: str) -> Confirmation:
    rows = tuple(stats.paired_comparison(counts, mine, reference))
    return Confirmation(point, seeds, rows, tuple(mine), rule)


def confirm(config: SomikConfig, front: Front, point: Point, tune: TuneConfig,
            setup: ArmSetup | None = None, should_stop: Callable[[], bool] | None = None,
            rule: str = "ahead-of-table1") -> Confirmation:
    """``point`` and the reference measured on ``tune.confirm_seeds`` fresh seeds
    (:meth:`TuneConfig.confirm_seed_list`, never among the search's), compared seed by seed
    (:func:`somik.tune.stats.paired_comparison`)."""
    setup = setup or ArmSetup.load(config)
    seeds = tune.confirm_seed_list(config.learning)
    mine = measure_seeds(setup, point.learning, seeds, should_stop)
    ref = measure_seeds(setup, front.reference.learning, seeds, should_stop)
    return _compared(point, seeds, mine, ref, front.counts, rule)


def confirm_front(config: SomikConfig, front: Front, rule: str, tune: TuneConfig,
                  setup: ArmSetup | None = None,
                  should_stop: Callable[[], bool] | None = None,
                  on_point: Callable[[int, int, Confirmation | None], None] | None = None,
                  ) -> Outcome:
    """The best ``tune.confirm_points`` candidates of ``rule`` on the search's seeds
    (:meth:`Front.candidates`; all of them when fewer qualify), each learned on the
    ``tune.confirm_seeds`` fresh seeds and compared with the reference learned once on the
    same seeds.

    Args:
        should_stop: asked within each learning and tracking run; True raises
            :class:`~somik.errors.Stopped`.
        on_point: progress, called with (candidates done, candidates, the last comparison):
            once with (0, n, None) after the reference's runs, then after each candidate.
    """
    setup = setup or ArmSetup.load(config)
    seeds = tune.confirm_seed_list(config.learning)
    points = front.candidates(rule, tune.confirm_points)
    reference: tuple[dict[str, float], ...] = ()
    done: list[Confirmation] = []
    if points:
        reference = tuple(measure_seeds(setup, front.reference.learning, seeds, should_stop))
        if on_point is not None:
            on_point(0, len(points), None)
    for point in points:
        mine = measure_seeds(setup, point.learning, seeds, should_stop)
        done.append(_compared(point, seeds, mine, reference, front.counts, rule))
        if on_point is not None:
            on_point(len(done), len(points), done[-1])
    return Outcome(rule, seeds, reference, tuple(done), front.counts)
