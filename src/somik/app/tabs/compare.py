"""The Compare tab: a second run beside the tab's own, learned from the same seed on the same
arm and path (:mod:`somik.compare`), drawn in the same scene (:mod:`somik.app.compare_view`).

Compare on: pick the second configuration (a preset, "another seed", a readout, the Tune
folder's front point, typed settings, or a loaded TOML file; the Export tab's Load config of a
comparison's file of two runs loads both and turns Compare on), Learn both (the Learning tab's
Learn: the second follows the first to the same iteration, and the Learning time slider and
Replay scrub both), Track both (the Tracking tab's Track: the second is tracked too, both play
on the first's time axis). The tab shows both phases, both runs' QE and TE against the
iterations, their metrics in two columns with the better marked, and exports both; the
Tracking tab plots both tracking runs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from somik import metrics
from somik.compare import (
    Row,
    Second,
    dumps_comparison,
    loads_pair,
    rows,
    run_values,
    upload_text,
)
from somik.config import dumps_config
from somik.errors import ConfigError, SomikError
from somik.experiment import Changed, Experiment
from somik.schedule import PRESETS

from ..compare_view import CompareView
from ..view import Shown
from ..widgets import NO_LIVE_LEGEND, Binder
from .both_plots import FIRST_HEX, SECOND_HEX
from .controls import Controls
from .top import phase_text
from .tune import TUNED_FIELDS

TUNED = "the tuned best (Learning tab's Tune)"
"""The choice of the Tune folder's front point (its schedule, run length and lattice
choices)."""

CHOICES: dict[str, str] = {
    **{name: name for name in PRESETS},
    "another seed (seed + 1)": "",
    **{f"readout {m}": f"readout={m}" for m in ("waypoints", "lookup", "refined")},
    "gravity compensation": "gravity_compensation=on",
    TUNED: "",
    "typed settings": "",
    "loaded TOML file": "",
}
"""The second configurations offered, and the settings each is (``""``: worked out when
picked)."""

PLACEMENTS = ("side by side", "overlaid")

BOTH_PLOTS_NOTE = ("*Each joint's reference and actual of both runs, and both tracking "
                   "errors: the Tracking tab.*")


def table_markdown(table: list[Row], names: tuple[str, str]) -> str:
    """The two-column table: each metric's unit in its label (the number columns stay narrow
    enough for a value and its mark on one line), the better of each pair in bold with a check
    mark."""
    if not table:
        return "*No metrics yet: Learn both.*"

    def cell(r: Row, k: int) -> str:  # a no-break space: the mark stays by its value
        return f"**{r.texts[k]}\u00a0✓**" if r.better == k else r.texts[k]

    body = "\n".join(f"| {r.metric.text} | {cell(r, 0)} | {cell(r, 1)} |" for r in table)
    return f"| metric | ① {names[0]} | ② {names[1]} |\n|---|---|---|\n{body}"


def merged_errors(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """Two runs' ``(iteration, QE, TE)`` on one x axis (the union of their iterations; a run
    not measured at an iteration is NaN there): ``(x, qe_a, qe_b, te_a, te_b)``."""
    x = np.union1d(a[0], b[0])
    out = [x]
    for k in (1, 2):
        for run in (a, b):
            y = np.full(len(x), np.nan)
            y[np.searchsorted(x, run[0])] = run[k]
            out.append(y)
    return out[0], out[1], out[3], out[2], out[4]


class CompareTab:
    """The Compare widgets (``tuned``: the Tune folder's front point, None before a search has
    one; :meth:`somik.app.tabs.tune.TuneFolder.chosen`)."""

    def __init__(self, gui: Any, binder: Binder, ctl: Controls,
                 tuned: Callable[[], Any] = lambda: None) -> None:
        self.ctl = ctl
        self.tuned = tuned
        self.binder = binder
        self.view: CompareView | None = None
        self.second = Second.parse("unsuitable")
        self._dirty = True
        self._last_plot = 0.0
        bind, button = binder.bind, binder.button
        self.on = bind(gui.add_checkbox(
            "Compare", False,
            hint="Learn a second run beside this one, from the same seed on the same arm and "
            "path, and show both",
        ), self.set_on, "Compare")
        self.choice = bind(gui.add_dropdown(
            "Second run", tuple(CHOICES), initial_value="unsuitable",
            hint="What the second run changes: a schedule preset, the seed, the readout, the "
            "gravity compensation, the tuned best (the Tune folder's chosen Front point), "
            "typed settings or a loaded TOML file",
        ), self.pick, "Second run")
        self.settings = bind(gui.add_text(
            "Settings", "seed=1",
            hint="Typed settings, comma-separated: seed=1, readout=lookup, kp=40 40 20 10, "
            "or a preset first (unsuitable,samples=50); used with 'typed settings'",
        ), self.type_settings, "Settings")
        self.upload = gui.add_upload_button("Load second config (TOML)",
                                            mime_type=".toml,text/plain")
        self.placement = bind(gui.add_dropdown(
            "Placement", PLACEMENTS, initial_value="side by side",
            hint="Side by side: the second run stands beside the first, along the arm plane's "
            "normal; overlaid: over it",
        ), lambda v: self._with_view(lambda view: view.set_overlaid(v == "overlaid")),
            "Placement")
        self.learn = button(gui.add_button(
            "Learn both", color="green", hint="Learn both runs from the seed's initial lattice"),
            ctl.learn, "Learn both")
        self.track = button(gui.add_button(
            "Track both", hint="Simulate both arms tracking their learned paths; Play "
            "(Tracking tab) plays both on one time axis"), ctl.track, "Track both")
        self.phases = gui.add_markdown("")
        self.table = gui.add_markdown("*Compare is off.*")
        self.error_plot = gui.add_uplot(
            (np.zeros(1), *(np.full(1, np.nan),) * 4),
            ({"label": "iteration"},
             {"label": "① QE (mm)", "stroke": FIRST_HEX, "width": 2, "scale": "mm",
              "spanGaps": True},
             {"label": "② QE (mm)", "stroke": SECOND_HEX, "width": 2, "scale": "mm",
              "spanGaps": True},
             {"label": "① TE", "stroke": FIRST_HEX, "width": 1, "dash": (5.0, 3.0),
              "scale": "te", "spanGaps": True},
             {"label": "② TE", "stroke": SECOND_HEX, "width": 1, "dash": (5.0, 3.0),
              "scale": "te", "spanGaps": True}),
            title="Both runs' errors vs iterations",
            scales={"x": {"time": False, "distr": 4}, "mm": {"auto": True, "distr": 3},
                    "te": {"range": [0, 1]}},
            axes=({"label": "iteration (log scale)"},
                  {"scale": "mm", "label": "QE (mm, log scale)"},
                  {"scale": "te", "side": 1, "label": "TE (dashed)"}),
            legend=NO_LIVE_LEGEND, aspect=1.4,
        )
        with gui.add_folder("Export both", expand_by_default=False):
            self.download_trajectories = button(
                gui.add_button("Download both trajectories (CSV)"),
                lambda: self._download("traj"), "Download")
            self.download_tracking = button(gui.add_button("Download both tracking runs (CSV)"),
                                            lambda: self._download("track"), "Download")
            self.download_config = button(gui.add_button("Download both configs (one TOML)"),
                                          self._download_config, "Download")
            self.save_replay = button(gui.add_button(
                "Save replay of both (HTML)",
                hint="The Export tab's Save replay, with the second run drawn beside the first"),
                ctl.save_replay, "Save replay")

        def on_upload(file: Any) -> None:
            with binder.gui_lock:
                try:
                    self.use(Second.of_file(file.name, file.content))
                    self.binder.set(self.choice, "loaded TOML file")
                except SomikError as exc:
                    ctl.notify("Load second config: not accepted", str(exc), error=True)

        binder.on_event(self.upload, self.upload.on_upload, on_upload)

    # -- the controls ---------------------------------------------------------------------------

    def _with_view(self, act: Any) -> None:
        if self.view is not None:
            with self.ctl.lock, self.ctl.scene_frame():
                act(self.view)

    def set_on(self, on: bool) -> None:
        """Compare on (the second run made, followed and drawn) or off (it goes)."""
        ctl = self.ctl
        ctl.pause()
        with ctl.lock:
            if on and self.view is None:
                self.view = CompareView(ctl, self.second, self._changed)
                ctl.companion = self.view
                with ctl.scene_frame():
                    self.view.draw_lattice()
                    self.view.set_overlaid(self.placement.value == "overlaid")
                    self.view.follow_tracking()
                self.view.frame_both()
            elif not on and self.view is not None:
                ctl.companion = None
                self.view.close()
                self.view = None
            self._dirty = True
            ctl.report(Changed.STATUS)

    def use(self, second: Second) -> None:
        """Compare with ``second`` (ConfigError: refused, the last kept)."""
        ctl = self.ctl
        second.config(ctl.exp.config)  # refused before anything changes
        ctl.pause()
        with ctl.lock:
            self.second = second
            if self.view is not None:
                with ctl.scene_frame():
                    self.view.set_second(second)
            self._dirty = True
            ctl.report(Changed.STATUS)

    def load_both(self, name: str, content: bytes) -> bool:
        """Load an uploaded comparison's file of two runs (:func:`~somik.compare.loads_pair`):
        the first run as Load config loads a file, the second as the loaded TOML file, and
        Compare on. False (nothing done) when the file holds one configuration."""
        pair = loads_pair(*upload_text(name, content))
        if pair is None:
            return False
        first, second = pair
        self.ctl.load_config(name, dumps_config(first).encode("utf-8"))
        self.use(Second.of_pair(name, first, second))
        self.binder.set(self.choice, "loaded TOML file")
        if not self.on.value:
            self.binder.set(self.on, True)
            self.set_on(True)
        return True

    def pick(self, label: str) -> None:
        if label not in CHOICES:
            raise ConfigError(f"second run must be one of {', '.join(CHOICES)}; got {label!r}")
        if label == "loaded TOML file":
            if self.second.loaded is None:
                raise ConfigError("load a TOML file first (Load second config)")
            return
        if label == TUNED:
            self.use(self.tuned_second())
        elif label == "typed settings":
            self.use(Second.parse(self.settings.value))
        elif label.startswith("another seed"):
            self.use(Second.parse(f"seed={self.ctl.exp.config.learning.seed + 1}"))
        else:
            self.use(Second.parse(CHOICES[label]))

    def tuned_second(self) -> Second:
        """The Tune folder's front point as the second run (ConfigError: no search has one)."""
        point = self.tuned()
        if point is None:
            raise ConfigError("no tuned schedule yet: press Start in the Learning tab's Tune "
                              "folder and let a trial finish, then pick the tuned best again")
        name = "Table 1 (tuned trial 0)" if point.number == 0 else \
            f"tuned trial {point.number}"
        return Second.of_learning(name, point.learning, TUNED_FIELDS)

    def type_settings(self, text: str) -> None:
        self.use(Second.parse(text))
        self.binder.set(self.choice, "typed settings")

    def _changed(self) -> None:
        self._dirty = True

    # -- export ---------------------------------------------------------------------------------

    def _both(self) -> tuple[tuple[str, str], tuple[Experiment, Experiment]]:
        if self.view is None:
            raise ConfigError("Compare is off: tick Compare first")
        comparison = self.view.comparison
        return comparison.names, comparison.experiments

    def _download(self, what: str) -> None:
        with self.ctl.lock:
            names, both = self._both()
            files = []
            for k, (name, exp) in enumerate(zip(names, both, strict=True), start=1):
                item = exp.trajectory if what == "traj" else exp.result
                if item is None:
                    raise ConfigError(f"run {k} ({name}) has no {what_words(what)} yet")
                files.append((f"{what}-{k}-{safe(name)}.csv", item.csv_text()))
        for filename, text in files:
            self.ctl.client.send_file_download(filename, text.encode("utf-8"),
                                               save_immediately=True)

    def _download_config(self) -> None:
        with self.ctl.lock:
            names, both = self._both()
            text = dumps_comparison(*(e.shown_config() for e in both), names)
        self.ctl.client.send_file_download("somik-compare.toml", text.encode("utf-8"),
                                           save_immediately=True)

    # -- showing --------------------------------------------------------------------------------

    def show(self, changed: Changed, shown: Shown, streaming: bool) -> None:
        view = self.view
        if view is None:
            if self._dirty:
                self._dirty = False
                self.table.content = "*Compare is off.*"
                self.phases.content = ""
            return
        if changed & (Changed.SETTINGS | Changed.TRAJECTORY | Changed.PATH | Changed.ARM):
            view.draw_lattice()  # a readout or setting the lattice frame did not bring
        if changed & (Changed.TRACKING | Changed.TRACKING_STALE):
            view.follow_tracking()
        now = time.perf_counter()
        busy = streaming and now - self._last_plot < self.ctl.options.plot_interval_s
        if (self._dirty or changed & Changed.LATTICE or shown & Shown.FRAME) and not busy:
            self._last_plot = now
            self._show_learning()
        if self._dirty:
            self._dirty = False
            self._show_tables()

    def _show_learning(self) -> None:
        """Both phases at the iteration on screen, and both runs' errors."""
        view = self.view
        assert view is not None
        names = view.comparison.names
        lines, errors = [], []
        for k, (name, exp) in enumerate(zip(names, view.comparison.experiments, strict=True)):
            snap = exp.snapshot if k == 0 else view.shown_snapshot()
            if k == 0 and self.ctl.view.shown_iteration is not None:
                snap = self.ctl.shown_snapshot()
            if snap is None or exp.engine is None:
                return
            phases = exp.engine.schedule.phases
            index = exp.engine.schedule.phase(max(snap.iteration - 1, 0))
            lines.append(f"{'①②'[k]} **{name}** at {snap.iteration} / {exp.engine.total}: "
                         f"{phase_text(phases, index, snap.iteration > 0)}")
            errors.append(exp.timeline.errors(snap.iteration) if exp.timeline is not None
                          else (np.zeros(0),) * 3)
        self.phases.content = "\n\n".join(lines)
        x, *curves = merged_errors(*errors)
        if len(x):
            self.error_plot.data = (x, *(1000.0 * c if k < 2 else c
                                         for k, c in enumerate(curves)))

    def _show_tables(self) -> None:
        view = self.view
        assert view is not None
        comparison = view.comparison
        names = comparison.names
        a, b = (run_values(e) for e in comparison.experiments)
        readouts = rows(metrics.READOUTS, a, b)
        tracking = rows(metrics.TRACKING, a, b)
        text = table_markdown(readouts, names)
        if tracking:
            text += "\n\n" + table_markdown(tracking, names) + "\n\n" + BOTH_PLOTS_NOTE
        self.table.content = text

    def close(self) -> None:
        if self.view is not None:
            self.view.close()


def what_words(what: str) -> str:
    return "learned trajectory (Learn both)" if what == "traj" else "tracking run (Track both)"


def safe(name: str) -> str:
    """``name`` as part of a file name (letters, digits, dashes)."""
    return "".join(c if c.isalnum() else "-" for c in name).strip("-") or "run"
