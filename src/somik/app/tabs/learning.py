"""The Learning tab: Learn, Pause, Step, Reset, the pace, the recorded timeline (Learning time,
Replay), the readouts and the error plot, the lattice and readout, the learning options, the
schedule editor and the Tune folder."""

from __future__ import annotations

import dataclasses
import time
import typing
from typing import Any

import numpy as np

from somik import metrics
from somik.config import (
    MAX_ITERATIONS,
    MAX_NEURONS,
    LearningConfig,
    Phase,
    ReadoutConfig,
    field_docs,
)
from somik.experiment import Changed
from somik.readout_methods import READOUT_METHODS, describe_text
from somik.schedule import PRESETS, preset_name

from ..view import Shown
from ..widgets import (
    CURSOR_SERIES,
    LOG_Y_AXIS,
    NO_LIVE_LEGEND,
    PLOT_PADDING,
    SERIES_COLORS,
    SPEED_LABELS,
    X_AXIS,
    Y_AXIS,
    Binder,
    FieldForm,
    fmt,
    whole,
    with_cursor,
)
from .controls import Controls
from .top import TopPanel
from .tune import TuneFolder

OPTION_LABELS = {
    "sampling": "Path samples",
    "distance": "Lattice distance",
    "neighbourhood": "Region shape",
    "neighbourhood_n": "N(t) measures",
    "realisation": "Step of eq. (4)",
    "orient": "Tool orientation (eq. 10)",
}
"""Labels of the Learning > Options widgets (their hints are the configuration's docstrings)."""

NUMBER_FIELDS = ("rows", "cols", "iterations", "seed")
"""The LearningConfig fields shown as whole-number fields under Lattice and readout."""
EDITOR_FIELDS = ("schedule",)
"""The LearningConfig fields the schedule editor (Preset and Edit phases) shows."""


READOUT_LABELS = {"samples": "Readout samples", "refine_steps": "Refinement steps",
                  "refine_damping": "Refinement damping",
                  "reach_tolerance_m": "Reach tolerance (m)"}
"""Labels of the readout's number fields."""


def readout_fields() -> tuple[str, ...]:
    """The ReadoutConfig fields shown as numbers under the Readout dropdown (all but it)."""
    return tuple(f.name for f in dataclasses.fields(ReadoutConfig) if f.name != "method")


def option_fields() -> tuple[str, ...]:
    """The LearningConfig fields of the Options folder: all but the lattice's numbers and the
    schedule, choices first (Literal or bool), then numbers."""
    hints = typing.get_type_hints(LearningConfig)
    names = [f.name for f in dataclasses.fields(LearningConfig)
             if f.name not in NUMBER_FIELDS + EDITOR_FIELDS]
    return tuple(sorted(names, key=lambda name: hints[name] in (int, float)))


def trajectory_info(trajectory: Any, neurons: int) -> str:
    """How evenly the learned lattice covers the path (the paper's dense and sparse parts), in
    the words and units of the metric registry (:data:`somik.metrics.READOUTS`), or nothing
    before a trajectory is read out."""
    if trajectory is None:
        return ""
    table = metrics.markdown(metrics.READOUTS, trajectory.metrics, "Learned path")
    if "dead_units" not in trajectory.metrics:
        return table
    return (f"{table}\n\nA dead unit is a neuron that is the best match for no part of the path "
            f"(of {neurons} neurons; the path split exactly between neighbouring winners, so "
            "the count does not depend on how finely the path is sampled).")


class LearningTab:
    """The learning widgets."""

    def __init__(self, gui: Any, binder: Binder, ctl: Controls, top: TopPanel) -> None:
        self.ctl = ctl
        self.gui = gui
        self.binder = binder
        self.top = top
        self._last_plot = 0.0
        self._last_readout = 0.0
        self._last_info = 0.0
        self._schedule_rows: list[Any] = []
        learning = ctl.exp.config.learning
        docs = field_docs(LearningConfig)
        bind, button = binder.bind, binder.button

        self.learn = button(gui.add_button(
            "Learn", color="green",
            hint="Learn from the seed's initial lattice (restarts while learning; after "
            "Pause or Step, continues)",
        ), ctl.learn, "Learn")
        self.pause = button(gui.add_button(
            "Pause", hint="Stop learning here (Learn continues); also stops a live re-learn "
            "and a tracking simulation (Track simulates again from the start)",
        ), ctl.pause, "Pause")
        self.step = button(gui.add_button("Step", hint="One learning iteration"), ctl.step,
                           "Step")
        self.reset = button(gui.add_button("Reset", hint="Back to the seed's initial lattice"),
                            ctl.reset, "Reset")
        # the readouts first, under the buttons: at 1366 x 768 they stay above the fold
        self.readouts = gui.add_markdown("")
        self.trajectory_info = gui.add_markdown("")
        self.progress = gui.add_progress_bar(0.0)
        self.learning_time = bind(gui.add_slider(
            "Learning time", min=0.0, max=float(learning.iterations), step=1.0,
            initial_value=0.0,
            hint="Iteration of the recorded run to show (lattice, best unit, neighbourhood, "
            "phase, plot cursor); recorded log-spaced, nothing is learned again",
        ), lambda v: ctl.scrub_learning(whole(v)), "Learning time")
        self.replay = button(gui.add_button(
            "Replay", hint="Play the recorded learning run from the Learning time on"
        ), ctl.toggle_replay, "Replay")
        self.replay_speed = bind(gui.add_dropdown(
            "Replay speed", tuple(SPEED_LABELS), initial_value="1x",
            hint="1x: 25 recorded frames a second (the early iterations are recorded densely)",
        ), lambda v: ctl.set_replay_speed(SPEED_LABELS[v]), "Replay speed")
        self.lesson = bind(gui.add_checkbox(
            "Lesson pace", ctl.view.lesson_pace,
            hint="Give every phase of the schedule the same screen time (Table 1: "
            "iterations 0-1000 in 12 s); untick to learn at Iterations per frame instead "
            "(1000: the fastest run)",
        ), ctl.set_lesson_pace, "Lesson pace")
        self.slow_steps = bind(gui.add_checkbox(
            "Slow steps", ctl.view.slow_steps,
            hint="Learn one iteration at a time, each on screen for a moment: the path sample "
            "(black star), its best unit (red), the neighbourhood (yellow) and each "
            "neuron's move (brown lines); untick to go on at Lesson pace",
        ), ctl.set_slow_steps, "Slow steps")
        self.speed = bind(gui.add_slider(  # float-valued: see widgets.whole
            "Iterations per frame", min=1.0, max=1000.0, step=1.0,
            initial_value=float(ctl.view.speed),
            hint="Learning iterations drawn per frame (50 frames/s) without Lesson pace",
        ), lambda v: ctl.set_speed(whole(v)), "Iterations per frame")
        self.error_plot = gui.add_uplot(
            with_cursor(np.zeros(1), (np.ones(1), np.zeros(1)), None),
            (
                {"label": "iteration"},
                {"label": "QE (mm)", "stroke": SERIES_COLORS[0], "width": 2, "scale": "mm"},
                {"label": "TE", "stroke": SERIES_COLORS[1], "width": 2, "scale": "te"},
                CURSOR_SERIES,
            ),
            title="Errors vs iterations",
            scales={
                # asinh: linear near 0, logarithmic beyond, so 0 has a place
                "x": {"time": False, "distr": 4, "range": [0, float(learning.iterations)]},
                "mm": {"auto": True, "distr": 3},
                "te": {"range": [0, 1]},
                "cursor": {"range": [0, 1]},
            },
            axes=(
                {**X_AXIS, "label": "iteration (log scale)"},
                {**LOG_Y_AXIS, "scale": "mm", "label": "QE (mm, log scale)"},
                {**Y_AXIS, "scale": "te", "side": 1, "label": "TE", "grid": {"show": False}},
            ),
            legend=NO_LIVE_LEGEND,
            padding=PLOT_PADDING,
            aspect=1.4,
        )
        gui.add_markdown(
            "**QE**, quantisation error: mean distance from a path point to the tool tip of "
            "its best unit. **TE**, topographic error: share of path points whose best and "
            "second-best units are not lattice neighbours (0 = the lattice keeps the "
            "path's order)."
        )

        def learning_field(name: str):
            return lambda v: ctl.do(lambda e: e.set_learning(**{name: whole(v)}))

        with gui.add_folder("Lattice and readout"):
            # whole numbers in float-valued widgets (see widgets.whole)
            limits = {"rows": (1.0, float(MAX_NEURONS)), "cols": (1.0, float(MAX_NEURONS)),
                      "iterations": (1.0, float(MAX_ITERATIONS)), "seed": (0.0, None)}
            self.numbers = {
                name: bind(gui.add_number(
                    name.capitalize(), float(getattr(learning, name)), min=limits[name][0],
                    max=limits[name][1], step=1.0, hint=docs.get(name),
                ), learning_field(name), name.capitalize())
                for name in NUMBER_FIELDS
            }
            self.rows, self.cols = self.numbers["rows"], self.numbers["cols"]
            self.iterations, self.seed = self.numbers["iterations"], self.numbers["seed"]
            self.readout = bind(gui.add_dropdown(
                "Readout", READOUT_METHODS, initial_value=ctl.exp.config.readout.method,
                hint=describe_text(),  # what each readout's docstring says
            ), lambda v: ctl.do(lambda e: e.set_readout(method=v), keeps_lattice=True),
                "Readout")
            self.readout_options = FieldForm(
                gui, binder, ReadoutConfig, readout_fields(), ctl.exp.config.readout,
                lambda name, v: ctl.do(lambda e: e.set_readout(**{name: v}),
                                       keeps_lattice=True),
                "readout", READOUT_LABELS,
            )
            self.wrist = bind(gui.add_checkbox(
                "Wrist lattice", False,
                hint="Also draw each neuron's wrist point: what competes for a path point",
            ), ctl.set_show_wrist, "Wrist lattice")
        with gui.add_folder("Options", expand_by_default=False):
            # every other field of LearningConfig, made from its type; the hint is the
            # configuration's own docstring
            self.options = FieldForm(
                gui, binder, LearningConfig, option_fields(), learning,
                lambda name, v: ctl.do(lambda e: e.set_learning(**{name: v})), "learning",
                OPTION_LABELS,
            )
            self.learning_options = self.options.handles
        with gui.add_folder("Schedule"):
            self.preset = bind(gui.add_dropdown(
                "Preset", (*PRESETS, "custom"), initial_value=preset_name(learning),
                hint="paper: Table 1; fast: for live re-learning; unsuitable: the paper's "
                "unsuitable parameters",
            ), self._choose_preset, "Preset")
            self.schedule_table = gui.add_markdown("")
            with gui.add_folder("Edit phases", expand_by_default=False):
                gui.add_markdown(
                    "Each row: **until** (iteration the phase ends), **N** (neighbourhood "
                    "size), **α** (learning rate in (0, 1])"
                )
                self.schedule_folder = gui.add_folder("Phases")
                with self.schedule_folder:  # column headings over the rows' three fields
                    gui.add_markdown(
                        '<div style="display:grid;grid-template-columns:27% 1fr 1fr 1fr;'
                        'font-size:0.85em;font-weight:bold;text-align:center">'
                        "<span></span><span>until</span><span>N</span><span>α</span></div>"
                    )
                self.add_row = button(gui.add_button("Add row", hint="Append a phase"),
                                      self._add_schedule_row, "Add row")
                self.remove_row = button(gui.add_button("Remove row",
                                                        hint="Drop the last phase"),
                                         self._remove_schedule_row, "Remove row")
        self._show_schedule_rows()
        self.tune = TuneFolder(gui, binder, ctl)

    # -- the schedule editor --------------------------------------------------------------------

    def _show_schedule_rows(self) -> None:
        """One row per phase of the schedule: values shown again, rows added or removed only
        when their number changed (a row being edited keeps its widget)."""
        phases = self.ctl.exp.config.learning.schedule
        if len(phases) != len(self._schedule_rows):
            for handle in self._schedule_rows:
                self.binder.forget(handle)
                handle.remove()
            self._schedule_rows = []
            with self.schedule_folder:
                for i, phase in enumerate(phases):
                    handle = self.gui.add_vector3(
                        f"Phase {i + 1}", (float(phase.until), phase.radius, phase.alpha),
                        step=0.01, hint="until (iteration the phase ends), N (neighbourhood "
                        "size), α (learning rate in (0, 1])",
                    )
                    self._schedule_rows.append(handle)
                    self.binder.bind(handle, lambda v, i=i: self._edit_schedule_row(i, v),
                                     f"Phase {i + 1}")
            return
        for handle, phase in zip(self._schedule_rows, phases, strict=True):
            value = (float(phase.until), phase.radius, phase.alpha)
            if tuple(handle.value) != value:
                self.binder.set(handle, value)

    def _edit_schedule_row(self, i: int, value: tuple[float, float, float]) -> None:
        phases = list(self.ctl.exp.config.learning.schedule)
        phases[i] = Phase(value[0], value[1], value[2])
        self.ctl.do(lambda e: e.set_learning(schedule=tuple(phases)))

    def _choose_preset(self, name: str) -> None:
        if name != "custom":
            self.ctl.do(lambda e: e.apply_preset(name))

    def _add_schedule_row(self) -> None:
        phases = list(self.ctl.exp.config.learning.schedule)
        last = phases[-1]
        phases.append(Phase(last.until + max(last.until // 2, 1), last.radius, last.alpha))
        self.ctl.do(lambda e: e.set_learning(schedule=tuple(phases)))

    def _remove_schedule_row(self) -> None:
        phases = tuple(self.ctl.exp.config.learning.schedule)[:-1]
        self.ctl.do(lambda e: e.set_learning(schedule=phases))  # an empty one is refused

    # -- showing the experiment -----------------------------------------------------------------

    def show(self, changed: Changed, shown: Shown, streaming: bool) -> None:
        ctl = self.ctl
        exp = ctl.exp
        if changed & Changed.LEARNING_SETTINGS:
            learning = exp.config.learning
            for name, handle in self.numbers.items():
                self.binder.set(handle, getattr(learning, name))
            self.binder.set(self.readout, exp.config.readout.method)
            self.readout_options.show(exp.config.readout)
            self.options.show(learning)
            self.binder.set(self.preset, preset_name(learning))
            self._show_schedule_rows()
        if changed & (Changed.TRAJECTORY | Changed.LATTICE) or shown & (
                Shown.FRAME | Shown.REPLAYING):
            self._show_trajectory_info()
        if changed & Changed.LATTICE or shown & Shown.FRAME:
            snap = ctl.shown_snapshot()
            if snap is not None:
                self._show_snapshot(snap, streaming)
        if shown & Shown.REPLAYING:
            self.replay.label = "Stop replay" if ctl.view.replaying else "Replay"

    def _show_trajectory_info(self) -> None:
        """The waypoint readouts of the lattice on screen: the learned trajectory's for the live
        lattice; for a recorded one scrubbed or replayed, its own readout (while a replay runs,
        at most every ``scrub_readout_interval_s``), or for a lattice too large to read out
        again, the final lattice's, saying so."""
        ctl = self.ctl
        exp = ctl.exp
        learning = exp.config.learning
        neurons = learning.rows * learning.cols
        shown = ctl.view.shown_iteration
        live = exp.snapshot.iteration if exp.snapshot is not None else 0
        if shown is None or shown >= live:
            self._set_info(trajectory_info(exp.trajectory, neurons))
            return
        if neurons > ctl.options.scrub_readout_neurons:
            self._set_info(
                f"*The numbers below are the lattice's at iteration {live}, not the one "
                f"shown (a lattice of {neurons} neurons is not read out again)*  \n"
                + trajectory_info(exp.trajectory, neurons))
            return
        now = time.perf_counter()
        if ctl.view.replaying and now - self._last_info < ctl.options.scrub_readout_interval_s:
            return
        self._last_info = now
        trajectory = exp.readout_at(shown)
        if trajectory is None:
            return
        self._set_info(
            f"Readout of the lattice shown, **iteration {shown}** (of {live} learned):  \n"
            + trajectory_info(trajectory, neurons))

    def _set_info(self, text: str) -> None:
        if self.trajectory_info.content != text:
            self.trajectory_info.content = text

    def _show_snapshot(self, snap: Any, streaming: bool) -> None:
        """Progress, readouts and the phase (while ``streaming``, at most every
        ``readout_interval_s``), the Learning time slider and the error plot with its cursor
        (at most every ``plot_interval_s``); the last iteration always."""
        ctl = self.ctl
        exp = ctl.exp
        engine = exp.engine
        total = engine.total if engine is not None else exp.config.learning.iterations
        options = ctl.options
        now = time.perf_counter()
        last = snap.iteration >= total
        scale = ctl.budget.extras_scale() if streaming else 1.0  # slower with many tabs
        if not streaming or last or now - self._last_readout >= options.readout_interval_s / scale:
            self._last_readout = now
            self.progress.value = float(min(100.0, 100.0 * snap.iteration / max(total, 1)))
            at = snap.metrics_iteration
            when = "" if at == snap.iteration else f" (at iteration {at})"
            self.readouts.content = (
                "| iteration | α | N | QE (mm) | TE |\n|---|---|---|---|---|\n"
                f"| {snap.iteration} / {total} | {fmt(snap.alpha, 3)} | {fmt(snap.radius, 3)} "
                f"| {fmt(1000.0 * snap.quantisation_error)}{when} "
                f"| {fmt(snap.topographic_error, 3)}{when} |"
            )
            if self.learning_time.max != float(total):
                self.learning_time.max = float(total)
                scales = dict(self.error_plot.scales)
                scales["x"] = {**scales["x"], "range": [0, float(total)]}
                self.error_plot.scales = scales
            self.binder.set(self.learning_time, float(snap.iteration))
            table = self.top.show_phase(snap.iteration)
            if table is not None:
                self.schedule_table.content = table
        if not streaming or last or now - self._last_plot >= options.plot_interval_s / scale:
            self._last_plot = now
            timeline = exp.timeline
            if timeline is not None and len(timeline):
                x, qe, te = timeline.errors()
                if ctl.view.shown_iteration is None:  # live: the recording so far and this
                    keep = x < snap.metrics_iteration  # point, where its metrics were measured
                    x = np.append(x[keep], snap.metrics_iteration)
                    qe = np.append(qe[keep], snap.quantisation_error)
                    te = np.append(te[keep], snap.topographic_error)
                self.error_plot.data = with_cursor(
                    x, (1000.0 * qe, te), float(snap.iteration)
                )
