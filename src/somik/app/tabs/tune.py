"""The Tune folder of the Learning tab: the multi-objective search of the schedule
(:mod:`somik.tune`) and its Pareto front.

Start runs :func:`somik.tune.search` on the panel's own worker thread (a
:class:`~somik.app.worker.LatestJob`), on the tab's configuration as it is at Start, in an
in-memory study (a browser click writes no file). Each finished trial redraws the front plot
(two counts of the objective, chosen with *Plot*: the trials judged on every seed, the front,
Table 1 marked) and the front's table, and refills *Front point*. *Confirm on fresh seeds*
then runs :func:`somik.tune.confirm_front` on the same thread: the best few candidates of
``ahead-of-table1`` and Table 1 learned on 20 seeds the search never used, each count's paired
difference and verdict shown in words, and the winner (a candidate better than Table 1 beyond
the noise and worse on none; there may be none) chosen in *Front point*. Stop ends a search or
a confirmation within milliseconds, dropping the trial in flight (both ask between the slices
of their learning and tracking runs); closing the tab does the same. Use loads the chosen
front point's schedule (and its run length and lattice choices) into the schedule editor, as a
preset would be; :meth:`TuneFolder.confirmed_config` gives the confirmed winner as a whole
configuration (for another run of the tab).
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
from typing import Any

import numpy as np
import optuna

from somik import tune
from somik.arms import ArmSetup
from somik.config import LearningConfig, SomikConfig
from somik.errors import ConfigError, Stopped
from somik.experiment import Changed

from ..widgets import Binder, whole
from ..worker import LatestJob
from .controls import Controls

PLOT_COLORS = ("#b0b0b0", "#1f77b4", "#d62728")
"""Points of the trials judged on every seed, of the Pareto front, and of Table 1."""

TUNED_FIELDS = ("schedule", "iterations", *tune.OPTION_FIELDS)
"""The learning fields a front point sets (Use, and Compare's tuned best)."""

RULE = "ahead-of-table1"
"""How the folder ranks the front's points (``somik tune``'s default ``--pick``)."""

GUI_TRIALS = 40
"""The Trials the folder starts with (``somik tune``'s 200 take minutes in one tab)."""

WHOLE_N_NOTE = (
    "N is a whole number, as in Table 1: it is compared with whole lattice distances (read as "
    "`learning.neighbourhood_n` says; width: neurons within N / 2 move), so a fractional N "
    "would move the same neurons as a whole one."
)


def plot_pairs(objective: str) -> dict[str, tuple[str, str]]:
    """The *Plot* choices of an objective: "y vs x" -> (x count, y count)."""
    counts = tune.OBJECTIVES[objective]
    pairs = list(itertools.combinations(counts, 2)) or [(counts[0], counts[0])]
    return {f"{tune.COUNTS[y].short} vs {tune.COUNTS[x].short}": (x, y)
            for y, x in pairs}


def front_plot_data(front: tune.Front, x: str, y: str) -> tuple[tuple[np.ndarray, ...],
                                                                  dict[str, Any]]:
    """The plot's series (x ascending; trials, front, Table 1) and scales: a point absent from
    a series is drawn below the y axis' range, outside the plot."""
    judged = list(front.completed)
    xs = np.array([p.means[x] for p in judged])
    ys = np.array([p.means[y] for p in judged])
    order = np.argsort(xs, kind="stable")
    lo, hi = float(ys.min()), float(ys.max())
    pad = 0.15 * (hi - lo) or 0.05 * abs(hi) or 0.05
    xlo, xhi = float(xs.min()), float(xs.max())
    xpad = 0.15 * (xhi - xlo) or 0.05 * abs(xhi) or 0.05
    off = lo - 1e3 * (hi - lo + pad)
    on_front = {p.number for p in front.front}
    series = [np.full(len(judged), off) for _ in range(3)]
    for k, i in enumerate(order):
        p = judged[i]
        which = 2 if p.number == front.reference.number else 1 if p.number in on_front else 0
        series[which][k] = ys[i]
    scales = {"x": {"time": False, "range": (xlo - xpad, xhi + xpad)},
              "y": {"range": (lo - pad, hi + pad)}}
    return (xs[order], *series), scales


def confirmation_words(front: tune.Front, outcome: tune.Outcome) -> str:
    """The confirmation in words: one line per candidate (what it is better and worse on, and
    whether it beats Table 1), the winner's (else the first candidate's) table of counts with
    their units, and the verdict."""
    if not outcome.confirmations:
        return tune.verdict_line(outcome, front)
    seeds = outcome.seeds
    winner = outcome.winner
    lines = [f"**On {len(seeds)} fresh seeds** ({seeds[0]}-{seeds[-1]}, never used by the "
             "search), each candidate against Table 1 seed by seed:", ""]
    for c in outcome.confirmations:
        mark = "**winner**" if c is winner else "beats Table 1" if c.wins else \
            "does not beat Table 1"
        lines.append(f"- {tune.report.point_label(front, c.point)}: "
                     f"{tune.report.how_line(c)}; {mark}")
    shown = winner or outcome.confirmations[0]
    lines += ["", tune.confirmation_markdown(front, shown, short=True),
              tune.verdict_line(outcome, front)]
    return "\n".join(lines)


class TuneFolder:
    """The Tune folder's widgets and the search they run.

    Args:
        gui: Where the widgets go.
        binder: Binds them.
        ctl: The tab's session (its configuration is what is tuned).
    """

    def __init__(self, gui: Any, binder: Binder, ctl: Controls) -> None:
        self.s = ctl
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._searched: tuple[optuna.Study, SomikConfig, tune.TuneConfig, ArmSetup] | None = None
        self.front: tune.Front | None = None
        """The front of the last search (None before its reference trial completes)."""
        self.outcome: tune.Outcome | None = None
        """The last confirmation of the front's candidates on fresh seeds (None: none since
        the last Start)."""
        self._progress: str | None = None
        defaults = tune.TuneConfig()
        with gui.add_folder("Tune", expand_by_default=False):
            gui.add_markdown(
                "Search the schedule with Optuna: each trial learns the path seed by seed and "
                "is judged on several counts at once; Table 1 is trial 0. A trial worse than "
                "Table 1 on a count beyond the seed-to-seed noise and better on none stops "
                "early. The front: the trials no other beats on every count."
            )
            # whole numbers in float-valued widgets, as Rows and Cols (see widgets.whole)
            self.trials = gui.add_number(
                "Trials", float(GUI_TRIALS), min=1.0, max=1000.0, step=1.0,
                hint="Schedules to try",
            )
            self.seeds = gui.add_number(
                "Seeds", float(defaults.seeds), min=1.0, max=20.0, step=1.0,
                hint="Seeds a trial that is not stopped early is judged on (from the "
                "lattice's Seed on)",
            )
            self.objective = gui.add_dropdown(
                "Objective", tuple(tune.OBJECTIVES), initial_value=defaults.objective,
                hint="waypoints: neurons within 1 cm, dead units, spacing CV, largest gap; "
                "tracking: those and the PD RMS joint error; spacing: spacing CV alone",
            )
            self.start = gui.add_button(
                "Start", color="green", hint="Search from the current path, lattice and run "
                "length (the search runs in the background)",
            )
            self.stop = gui.add_button(
                "Stop", hint="End the search now (the trial in flight is dropped)")
            self.progress = gui.add_progress_bar(0.0)
            self.info = gui.add_markdown("")
            pairs = plot_pairs(defaults.objective)
            self.pair = gui.add_dropdown("Plot", tuple(pairs), initial_value=next(iter(pairs)),
                                         hint="The two counts the front is drawn on")
            self.plot = gui.add_uplot(
                (np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1)),
                (
                    {"label": "count"},
                    *({"label": label, "stroke": color, "width": 0,
                       "points": {"show": True, "size": size, "fill": color}}
                      for label, color, size in zip(
                          ("trial", "Pareto front", "Table 1"), PLOT_COLORS, (5, 7, 11),
                          strict=True)),
                ),
                title="Pareto front (means over the seeds)",
                scales={"x": {"time": False}},
                axes=({"label": ""}, {"label": ""}),
                aspect=1.4,
            )
            self.table = gui.add_markdown("")
            self.confirm = gui.add_button(
                "Confirm on fresh seeds", disabled=True,
                hint="Learn the best few front points that beat Table 1 on the search's seeds, "
                "and Table 1, on 20 seeds the search never used; a winner must be better "
                "beyond the noise and worse on nothing (in the background; Stop ends it)")
            self.verdict = gui.add_markdown("")
            self.point = gui.add_dropdown("Front point", ("-",), initial_value="-",
                                          hint="A trial of the front (its counts in the table)")
            self.use = gui.add_button(
                "Use", disabled=True,
                hint="Load the chosen front point's schedule into the schedule editor (after "
                "a confirmation: the winner, when there is one)")
        self.job = LatestJob(f"somik-tune-{ctl.name}", self._run, ctl.report_error)
        binder.button(self.start, self.begin, "Tune")
        binder.button(self.stop, self.end, "Tune")
        binder.button(self.confirm, self.confirm_front, "Tune")
        binder.button(self.use, self.apply_point, "Use")
        binder.on_event(self.pair, self.pair.on_update, lambda _: self._draw())
        binder.on_event(self.objective, self.objective.on_update, self._objective_changed)

    # -- actions (the buttons) ------------------------------------------------------------------

    @property
    def running(self) -> bool:
        """Whether a search is running or about to."""
        return self.job.busy

    def progress_text(self) -> str | None:
        """How far the search is, for the status line (None: no search running)."""
        return self._progress

    def _show_progress(self, text: str | None) -> None:
        self._progress = text
        with self.s.lock:
            self.s.report(Changed.STATUS)

    def _objective_changed(self, objective: str) -> None:
        if objective in tune.OBJECTIVES and not self.running:
            pairs = plot_pairs(objective)
            self.pair.options = tuple(pairs)
            self.pair.value = next(iter(pairs))

    def settings(self) -> tune.TuneConfig:
        """The search the widgets ask for (ConfigError on values out of range)."""
        seeds = whole(self.seeds.value)
        return tune.TuneConfig(
            trials=whole(self.trials.value), seeds=seeds, objective=self.objective.value,
            prune_after=min(tune.TuneConfig().prune_after, seeds) if isinstance(seeds, int)
            else 1,
        )

    def begin(self) -> None:
        """Start a search (refused while one runs)."""
        if self.running:
            raise ConfigError("a search is running: press Stop first")
        settings = self.settings()
        with self.s.lock:
            config: SomikConfig = self.s.exp.config
        tune.schedule_of(tune.REFERENCE_PARAMS, config.learning.schedule,
                         config.learning.iterations)  # the run can hold the phases
        self._stop.clear()
        with self._lock:
            self.front, self.outcome = None, None
        self.use.disabled = self.confirm.disabled = True
        self.table.content = self.verdict.content = ""
        self.progress.value = 0.0
        self.info.content = f"searching: 0 / {settings.trials} trials"
        self._objective_changed(settings.objective)
        self._show_progress(f"0 of {settings.trials} trials")
        self.job.submit(("search", config, settings))

    def confirm_front(self) -> None:
        """Confirm the front's candidates on fresh seeds (refused while a search or a
        confirmation runs, and before a front)."""
        if self.running:
            raise ConfigError("a search or confirmation is running: press Stop first")
        front, searched = self.front, self._searched
        if front is None or searched is None:
            raise ConfigError("no front yet: press Start and let a trial finish")
        settings = searched[2]
        self._stop.clear()
        with self._lock:
            self.outcome = None
        self.progress.value = 0.0
        self.verdict.content = (f"confirming: learning Table 1 on {settings.confirm_seeds} "
                                "fresh seeds")
        self._show_progress("confirming on fresh seeds")
        self.job.submit(("confirm", front))

    def end(self) -> None:
        """Stop the search or the confirmation (within one slice of the run in flight, which
        is dropped)."""
        if not self.running:
            return
        self._stop.set()
        self.info.content = "stopping (the run in flight is dropped)"

    def chosen(self) -> tune.Point | None:
        """The front point *Front point* names (None: none yet)."""
        front = self.front
        if front is None:
            return None
        return next((p for p in front.front if self._label(front, p) == self.point.value), None)

    def confirmed_config(self) -> SomikConfig | None:
        """The configuration the last search ran on, with the confirmed winner's learning
        section (schedule, run length and lattice choices; the configuration's seed kept);
        None until a confirmation of the current front found a winner."""
        outcome, searched = self.outcome, self._searched
        winner = outcome.winner if outcome is not None else None
        if winner is None or searched is None:
            return None
        config = searched[1]
        return dataclasses.replace(config, learning=dataclasses.replace(
            winner.point.learning, seed=config.learning.seed))

    def apply_point(self) -> None:
        """Load the chosen point's schedule (and run length and lattice choices) into the
        editor."""
        point = self.chosen()
        if point is None:
            raise ConfigError("no front point yet: press Start and let a trial finish")
        learning = point.learning
        changes = {f.name: getattr(learning, f.name) for f in dataclasses.fields(LearningConfig)
                   if f.name in TUNED_FIELDS}
        self.s.do(lambda e: e.set_learning(**changes)
                  | e.started_again(f"tuned schedule of trial {point.number} loaded"))

    def close(self) -> None:
        """The tab closed: end the search and its thread."""
        self._stop.set()
        self.job.close()

    # -- the search (on the panel's thread) -----------------------------------------------------

    def _should_stop(self) -> bool:
        return self._stop.is_set() or self.s.closed

    def _run(self, arg: tuple[Any, ...]) -> None:
        kind, *rest = arg
        try:
            (self._search if kind == "search" else self._confirm)(*rest)
        finally:
            if not self.s.closed:
                self._show_progress(None)

    def _search(self, config: SomikConfig, settings: tune.TuneConfig) -> None:
        optuna.logging.set_verbosity(optuna.logging.WARNING)  # no log line per trial
        study = tune.open_study(config, settings, tune.open_storage(None), "tab", "this tab")
        setup = ArmSetup.for_chain(self.s.exp.chain, config)  # the tab's path
        self._searched = (study, config, settings, setup)
        front = tune.search(study, config, settings, self._should_stop, self._on_trial, setup)
        if self.s.closed:
            return
        verb = "stopped" if self._stop.is_set() else "finished"
        if front is None:
            self.info.content = f"search {verb}: no trial completed"
            return
        self._show(front)
        pruned = len(front.points) - len(front.completed)
        lines = [f"search {verb}: {len(front.points)} trials ({pruned} stopped early), "
                 f"{len(front.front)} on the front"]
        weights = tune.importance(study, settings.counts)
        if weights:
            for name, ranked in weights.items():
                lines.append(f"What mattered for {tune.COUNTS[name].short}: " + ", ".join(
                    f"{label} {value:.2f}" for label, value in list(ranked.items())[:2]))
        else:
            lines.append(
                f"What mattered is shown once {tune.IMPORTANCE_MIN_TRIALS} trials are judged "
                f"on every seed ({len(front.completed)} so far): Optuna's importance compares "
                "the best tenth of the trials with all, and a tenth of fewer is one or two.")
        self.info.content = "  \n".join(lines)

    def _on_trial(self, report: tune.TrialReport) -> None:
        if self.s.closed or self._searched is None:
            return
        study, config, settings, _ = self._searched
        self.progress.value = 100.0 * report.done / report.total
        self._show_progress(f"{report.done} of {report.total} trials")
        self.info.content = (
            f"searching: {report.done} / {report.total} trials, "
            f"{report.elapsed_s / max(report.done, 1):.2f} s per trial"
        )
        front = tune.front_of(study, config, settings)
        if front is not None:
            self._show(front)

    @staticmethod
    def _label(front: tune.Front, point: tune.Point) -> str:
        return "Table 1 (trial 0)" if point.number == front.reference.number else \
            f"trial {point.number}"

    def _show(self, front: tune.Front, winner: tune.Point | None = None) -> None:
        """Show ``front``; ``winner``: the confirmed winner, marked and chosen."""
        with self._lock:
            self.front = front
        picked = winner or front.pick(RULE)
        self.table.content = tune.front_markdown(front, picked, short=True) + "\n" + \
            WHOLE_N_NOTE
        labels = tuple(self._label(front, p) for p in front.front)
        keep = self.point.value if self.point.value in labels and winner is None else None
        self.point.options = labels
        self.point.value = keep or (self._label(front, picked) if picked else labels[0])
        self.use.disabled = self.confirm.disabled = False
        self._draw()

    # -- the confirmation (on the panel's thread) -----------------------------------------------

    def _confirm(self, front: tune.Front) -> None:
        assert self._searched is not None  # confirm_front checked
        _, config, settings, setup = self._searched
        try:
            outcome = tune.confirm_front(config, front, RULE, settings, setup,
                                         self._should_stop, self._on_confirmed)
        except Stopped:
            if not self.s.closed:
                self.verdict.content = "confirmation stopped: nothing confirmed"
                self.info.content = "confirmation stopped"
            return
        if self.s.closed:
            return
        with self._lock:
            self.outcome = outcome
        winner = outcome.winner
        self._show(front, winner.point if winner is not None else None)
        self.progress.value = 100.0
        self.info.content = "confirmation finished"
        self.verdict.content = confirmation_words(front, outcome)

    def _on_confirmed(self, done: int, total: int, last: tune.Confirmation | None) -> None:
        if self.s.closed:
            return
        self.progress.value = 100.0 * done / total
        self._show_progress(f"confirming on fresh seeds, {done} of {total} candidates")
        self.verdict.content = (
            f"confirming on fresh seeds: Table 1 learned, {done} of {total} candidates"
            + ("" if last is None else f" (last: trial {last.point.number}, "
               f"{tune.report.how_line(last)})"))

    def _draw(self) -> None:
        front = self.front
        if front is None:
            return
        pair = plot_pairs(self._objective_of(front)).get(self.pair.value)
        if pair is None:
            return
        data, scales = front_plot_data(front, *pair)
        self.plot.scales = scales
        self.plot.axes = ({"label": tune.COUNTS[pair[0]].short},
                          {"label": tune.COUNTS[pair[1]].short})
        self.plot.data = data

    @staticmethod
    def _objective_of(front: tune.Front) -> str:
        return next(name for name, counts in tune.OBJECTIVES.items() if counts == front.counts)
