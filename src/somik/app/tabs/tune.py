"""The Tune folder of the Learning tab: an Optuna search of the schedule (:mod:`somik.tune`).

Start runs :func:`somik.tune.search` on the panel's own worker thread (a
:class:`~somik.app.worker.LatestJob`), on the tab's configuration as it is at Start, in an
in-memory study (a browser click writes no file). Each finished trial adds a point to the plot
(objective per trial, and the best so far) and, when it is the new best, its schedule to the
table. Stop ends the search within milliseconds, dropping the trial in flight (the search asks
between the slices of its learning and tracking runs); closing the tab does the same. Use best
loads the best schedule (and its run length) into the schedule editor, as a preset would be.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Any

import numpy as np
import optuna

from somik import tune
from somik.arms import ArmSetup
from somik.config import LearningConfig, SomikConfig
from somik.errors import ConfigError
from somik.experiment import Changed

from ..widgets import Binder, whole
from ..worker import LatestJob
from .controls import Controls

PLOT_COLORS = ("#1f77b4", "#d62728")
"""Strokes of the objective per trial and of the best so far."""


def fractional_n_note(learning: LearningConfig) -> str:
    """What a tuned, fractional N means under ``learning``'s region and reading of N(t)."""
    if all(float(p.radius).is_integer() for p in learning.schedule):
        return ""
    if learning.neighbourhood == "gaussian":
        return "N need not be whole: the Gaussian region's width follows it as it is."
    return (
        f"N need not be whole: it sets the region's radius (learning.neighbourhood_n = "
        f"{learning.neighbourhood_n}: the radius is N / 2 for a width), and a neuron moves when "
        "its lattice distance from the best unit is within it, so a fractional N moves the "
        "same neurons as a whole N that reaches the same lattice distances (under width, "
        "N = 14.59 as 14)."
    )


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
        self._trial: list[float] = []
        self._value: list[float] = []
        self._best_so_far: list[float] = []
        self._searched: tuple[Any, SomikConfig] | None = None
        self.best: tune.Best | None = None
        """The best trial of the last search (None before one completes)."""
        self._progress: str | None = None
        defaults = tune.TuneConfig()
        with gui.add_folder("Tune", expand_by_default=False):
            gui.add_markdown(
                "Search the schedule with Optuna: each trial learns the path on every seed; "
                "lower objective is better."
            )
            # whole numbers in float-valued widgets, as Rows and Cols (see widgets.whole)
            self.trials = gui.add_number(
                "Trials", float(defaults.trials), min=1.0, max=1000.0, step=1.0,
                hint="Schedules to try",
            )
            self.seeds = gui.add_number(
                "Seeds", float(defaults.seeds), min=1.0, max=20.0, step=1.0,
                hint="Seeds each trial learns on (from the lattice's Seed on)",
            )
            self.objective = gui.add_dropdown(
                "Objective", tuple(tune.OBJECTIVES), initial_value=defaults.objective,
                hint="waypoints: neurons off the path + dead units + spacing CV + 10 x largest "
                "gap; tracking: that + PD RMS joint error (deg); spacing: spacing CV alone",
            )
            self.start = gui.add_button(
                "Start", color="green", hint="Search from the current path, lattice and run "
                "length (the search runs in the background)",
            )
            self.stop = gui.add_button(
                "Stop", hint="End the search now (the trial in flight is dropped)")
            self.progress = gui.add_progress_bar(0.0)
            self.info = gui.add_markdown("")
            self.plot = gui.add_uplot(
                (np.zeros(1), np.zeros(1), np.zeros(1)),
                (
                    {"label": "trial"},
                    {"label": "objective", "stroke": PLOT_COLORS[0], "width": 1,
                     "points": {"show": True, "size": 5}},
                    {"label": "best so far", "stroke": PLOT_COLORS[1], "width": 2},
                ),
                title="Objective per trial",
                scales={"x": {"time": False}},
                axes=({"label": "trial", "incrs": [1, 2, 5, 10, 20, 50, 100, 200, 500]},
                      {"label": "objective"}),
                aspect=1.6,
            )
            self.table = gui.add_markdown("")
            self.use_best = gui.add_button(
                "Use best", disabled=True, hint="Load the best schedule into the schedule editor"
            )
        self.job = LatestJob(f"somik-tune-{ctl.name}", self._run, ctl.report_error)
        binder.button(self.start, self.begin, "Tune")
        binder.button(self.stop, self.end, "Tune")
        binder.button(self.use_best, self.apply_best, "Use best")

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

    def settings(self) -> tune.TuneConfig:
        """The search the widgets ask for (ConfigError on values out of range)."""

        return tune.TuneConfig(
            trials=whole(self.trials.value), seeds=whole(self.seeds.value),
            objective=self.objective.value,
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
            self._trial, self._value, self._best_so_far = [], [], []
            self.best = None
        self.use_best.disabled = True
        self.table.content = ""
        self.progress.value = 0.0
        self.info.content = f"searching: 0 / {settings.trials} trials"
        self._show_progress(f"0 of {settings.trials} trials")
        self.job.submit((config, settings))

    def end(self) -> None:
        """Stop the search (within one slice of the trial in flight, which is dropped)."""
        if not self.running:
            return
        self._stop.set()
        self.info.content = "stopping (the trial in flight is dropped)"

    def apply_best(self) -> None:
        """Load the best schedule (and its run length and lattice choices) into the editor."""
        best = self.best
        if best is None:
            raise ConfigError("no tuned schedule yet: press Start and let a trial finish")
        learning = best.learning
        changes = {f.name: getattr(learning, f.name) for f in dataclasses.fields(LearningConfig)
                   if f.name in ("schedule", "iterations", *tune.OPTION_FIELDS)}
        self.s.do(lambda e: e.set_learning(**changes)
                  | e.started_again(f"tuned schedule of trial {best.number} loaded"))

    def close(self) -> None:
        """The tab closed: end the search and its thread."""
        self._stop.set()
        self.job.close()

    # -- the search (on the panel's thread) -----------------------------------------------------

    def _should_stop(self) -> bool:
        return self._stop.is_set() or self.s.closed

    def _run(self, arg: tuple[SomikConfig, tune.TuneConfig]) -> None:
        try:
            self._search(*arg)
        finally:
            if not self.s.closed:
                self._show_progress(None)

    def _search(self, config: SomikConfig, settings: tune.TuneConfig) -> None:
        optuna.logging.set_verbosity(optuna.logging.WARNING)  # no log line per trial
        study = tune.open_study(config, settings, tune.open_storage(None), "tab", "this tab")
        self._searched = (study, config)
        setup = ArmSetup.for_chain(self.s.exp.chain, config)  # the tab's path
        best = tune.search(study, config, settings, self._should_stop, self._on_trial, setup)
        if self.s.closed:
            return
        done = len(self._trial)
        verb = "stopped" if self._stop.is_set() else "finished"
        if best is None:
            self.info.content = f"search {verb}: no trial completed"
            return
        self._show_best(best)
        lines = [
            f"search {verb}: {done} trials; best **{best.value:.4g}** (trial {best.number})"
        ]
        least = self.s.options.importance_trials
        weights = tune.importance(study) if done >= least else {}
        if weights:
            lines.append("What mattered (Optuna importance): " + ", ".join(
                f"{label} {value:.2f}" for label, value in list(weights.items())[:3]))
        elif done < least:
            lines.append(f"What mattered is shown after {least} trials or more (over {done} "
                         "it would mean little)")
        self.info.content = "  \n".join(lines)

    def _on_trial(self, report: tune.TrialReport) -> None:
        if self.s.closed:
            return
        with self._lock:
            if report.value is not None and math.isfinite(report.value):
                self._trial.append(float(report.number))
                self._value.append(report.value)
                self._best_so_far.append(min(self._value))
            data = (np.array(self._trial), np.array(self._value), np.array(self._best_so_far))
        if len(data[0]):
            self.plot.data = data
        self.progress.value = 100.0 * report.done / report.total
        self._show_progress(f"{report.done} of {report.total} trials")
        best = "-" if report.best_value is None else f"{report.best_value:.4g}"
        self.info.content = (
            f"searching: {report.done} / {report.total} trials, best {best}, "
            f"{report.elapsed_s / max(report.done, 1):.2f} s per trial"
        )
        if report.best_number == report.number and self._searched is not None:
            study, config = self._searched
            found = tune.best_of(study, config.learning)
            if found is not None:
                self._show_best(found)

    def _show_best(self, best: tune.Best) -> None:
        self.best = best
        q = best.quality
        self.table.content = (
            f"**Best: trial {best.number}**, objective {best.value:.4g}; "
            f"{q.within_1cm:.1f} / {q.neurons} waypoints within 1 cm, spacing CV "
            f"{q.spacing_cv:.3g}, {q.dead_units:.1f} dead units (means over the seeds)\n\n"
            + tune.schedule_markdown(best.learning.schedule)
            + "\n" + fractional_n_note(best.learning)
        )
        self.use_best.disabled = False
