"""The Tracking tab: Track, playback (Play, time, speed, loop), the metrics in words with units,
reference vs actual per joint, the tracking experiment's settings and the gains. While Compare
has tracked both runs, the metrics are a two-column table (the better marked) and the plots
those of both runs (:mod:`somik.app.tabs.both_plots`)."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from somik import metrics
from somik.compare import rows, run_values
from somik.config import TrackingConfig
from somik.experiment import Changed

from ..view import Shown
from ..widgets import (
    CURSOR_SERIES,
    NO_LIVE_LEGEND,
    PLOT_PADDING,
    SERIES_COLORS,
    SPEED_LABELS,
    X_AXIS,
    Y_AXIS,
    Binder,
    FieldForm,
    significant,
    with_cursor,
)
from .both_plots import BothPlots, joint_range_deg
from .compare import table_markdown
from .controls import Controls

GAIN_FIELDS = ("kp", "kd")
"""The TrackingConfig fields the Gains folder shows (one number per joint)."""
STALE_NOTE = ("⚠ *These results are for the previous tracking settings: press **Track** "
              "again.*\n\n")
"""Above the metrics of a tracking run made with other settings than the current ones."""
EXPERIMENT_LABELS = {
    "duration_s": "Duration (s)", "rate_hz": "Control rate (Hz)", "settle_s": "Settle (s)",
    "gravity_compensation": "Gravity compensation",
    "velocity_feedforward": "Velocity feed-forward",
}
"""Labels of the Experiment folder's widgets other than the field's name in words."""


def experiment_fields() -> tuple[str, ...]:
    """The TrackingConfig fields of the Experiment folder: all but the gains."""
    return tuple(f.name for f in dataclasses.fields(TrackingConfig)
                 if f.name not in GAIN_FIELDS)


class TrackingTab:
    """The tracking widgets."""

    def __init__(self, gui: Any, binder: Binder, ctl: Controls) -> None:
        self.ctl = ctl
        self.binder = binder
        self._last_track_plot = 0.0
        self._track_data: list[tuple[np.ndarray, tuple[np.ndarray, ...]]] = []
        exp = ctl.exp
        tracking = exp.config.tracking
        chain = exp.chain
        bind, button = binder.bind, binder.button

        self.track = button(gui.add_button(
            "Track", color="green",
            hint="Simulate the controlled motors following the learned path",
        ), ctl.track, "Track")
        self.play = button(gui.add_button("Play", hint="Play the tracking run (or pause it)"),
                           ctl.toggle_play, "Play")
        self.timeline = bind(gui.add_slider(
            "Time (s)", min=0.0, max=tracking.duration_s + tracking.settle_s, step=0.01,
            initial_value=0.0, hint="Time of the tracking run to show",
        ), ctl.scrub, "Time")
        self.play_speed = bind(gui.add_dropdown(
            "Speed", tuple(SPEED_LABELS), initial_value="1x", hint="Playback speed"
        ), lambda v: ctl.set_play_speed(SPEED_LABELS[v]), "Speed")
        self.loop = bind(gui.add_checkbox("Loop", False, hint="Play again from the start"),
                         ctl.set_loop, "Loop")
        self.metrics = gui.add_markdown("")  # the registry's tracking view (somik.metrics)
        self._pair: tuple[Any, Any] | None = None
        """The two tracking runs the pair's plots show (None: one run's)."""
        self.plots = gui.add_folder("Plots")
        with self.plots:
            self.joint_plots = [
                gui.add_uplot(
                    with_cursor(np.zeros(1), (np.zeros(1), np.zeros(1)), None),
                    (
                        {"label": "t (s)"},
                        {"label": "reference", "stroke": SERIES_COLORS[0], "width": 2,
                         "scale": "deg"},
                        {"label": "actual", "stroke": SERIES_COLORS[1], "width": 2,
                         "scale": "deg"},
                        CURSOR_SERIES,
                    ),
                    title=f"{name} (deg): reference vs actual",
                    scales={"x": {"time": False}, "deg": {"range": [-1.0, 1.0]},
                            "cursor": {"range": [0, 1]}},
                    axes=({**X_AXIS, "label": "t (s)"}, {**Y_AXIS, "scale": "deg"}),
                    legend=NO_LIVE_LEGEND,
                    padding=PLOT_PADDING,
                    aspect=2.0,
                )
                for name in chain.joint_names
            ]
            self.error_plot_track = gui.add_uplot(
                with_cursor(np.zeros(1), (np.zeros(1),), None),
                (
                    {"label": "t (s)"},
                    {"label": "tip distance from the reference (mm)",
                     "stroke": SERIES_COLORS[2], "width": 2, "scale": "mm"},
                    CURSOR_SERIES,
                ),
                title="Tracking error (mm)",
                scales={"x": {"time": False}, "mm": {"auto": True},
                        "cursor": {"range": [0, 1]}},
                axes=({**X_AXIS, "label": "t (s)"}, {**Y_AXIS, "scale": "mm"}),
                legend=NO_LIVE_LEGEND,
                padding=PLOT_PADDING,
                aspect=2.0,
            )
        self.both = BothPlots(gui, chain.joint_names)
        with gui.add_folder("Experiment"):
            self.experiment = FieldForm(
                gui, binder, TrackingConfig, experiment_fields(), tracking,
                lambda name, v: ctl.do(lambda e: e.set_tracking(**{name: v}),
                                       keeps_lattice=True),
                "tracking", EXPERIMENT_LABELS,
            )
            self.fields = self.experiment.handles
        with gui.add_folder("Gains"):
            drive = exp.gains()
            self.gains_from_arm = bind(gui.add_checkbox(
                "Gains from the arm", exp.gains_from_arm(),
                hint="Kp and Kd chosen for this arm: the paper's for the bundled arm, else "
                "from each joint's inertia along the path (a set bandwidth and damping); the "
                "numbers show them. Editing a number sets the gains by hand.",
            ), lambda on: ctl.do(lambda e: e.set_gains_from_arm(on), keeps_lattice=True),
                "Gains from the arm")
            # the units once, above: "Kp shoulder (N·m/rad)" would wrap inside its unit
            gui.add_markdown("Kp in N·m/rad, Kd in N·m·s/rad, at the joint")

            def gain(kind: str, j: int):
                return lambda v: ctl.do(lambda e: e.set_gain(kind, j, v), keeps_lattice=True)

            self.kp = [
                bind(gui.add_number(
                    f"Kp {name}", significant(drive.kp[j]), min=0.0, step=1.0,
                    hint=f"Proportional gain of the {name} joint, N·m/rad",
                ), gain("kp", j), f"Kp {name}")
                for j, name in enumerate(chain.joint_names)
            ]
            self.kd = [
                bind(gui.add_number(
                    f"Kd {name}", significant(drive.kd[j]), min=0.0, step=0.1,
                    hint=f"Derivative gain of the {name} joint, N·m·s/rad",
                ), gain("kd", j), f"Kd {name}")
                for j, name in enumerate(chain.joint_names)
            ]
        with gui.add_folder("All metrics", expand_by_default=False):
            self.all_metrics = gui.add_markdown("")
        self._clear()

    def show(self, changed: Changed, shown: Shown, streaming: bool) -> None:
        exp = self.ctl.exp
        if changed & Changed.TRACKING_SETTINGS:
            self.experiment.show(exp.config.tracking)
            self.binder.set(self.gains_from_arm, exp.gains_from_arm())
            self._show_gains(exp.gains())
        if changed & Changed.TRACKING:
            if exp.result is None:
                self._clear()
            else:
                self._show_run(exp.result)
        elif changed & Changed.TRACKING_STALE and exp.tracking_stale:
            self.metrics.content = STALE_NOTE + self.metrics.content
        self._show_pair(bool(changed & (Changed.TRACKING | Changed.TRACKING_STALE)))
        if shown & Shown.PLAY_TIME:
            self._show_time(self.ctl.view.play_t, streaming)
        if shown & Shown.PLAYING:
            self.play.label = "Pause" if self.ctl.view.playing else "Play"

    def _show_pair(self, again: bool) -> None:
        """Both runs' plots and metrics while Compare has tracked both (drawn when the pair of
        runs changed, or ``again``), else the one run's."""
        companion = self.ctl.companion
        both = None if companion is None else companion.comparison.experiments
        pair = None if both is None or any(e.result is None for e in both) else \
            tuple(e.result for e in both)
        same = pair is self._pair or (pair is not None and self._pair is not None and all(
            a is b for a, b in zip(pair, self._pair, strict=True)))
        if same and not again:
            return
        self._pair = pair
        if pair is None:
            if self.both.shown:
                self.both.hide()
                self.plots.visible = True
                exp = self.ctl.exp
                if exp.result is not None:
                    self._show_run(exp.result)
            return
        names = companion.comparison.names
        self.both.show_runs(pair, names, self.ctl.options.plot_points)
        self.both.draw(self.ctl.view.play_t)
        self.plots.visible = False
        a, b = (run_values(e) for e in both)
        self.metrics.content = (STALE_NOTE if self.ctl.exp.tracking_stale else "") + \
            table_markdown(rows(metrics.TRACKING, a, b), names)
        self.all_metrics.content = table_markdown(rows(metrics.JSON, a, b), names)

    def _show_gains(self, drive: Any) -> None:
        """Show the gains of ``drive`` (a :class:`somik.tracking.Drive`) in the number widgets."""
        for handle, v in zip(self.kp, drive.kp, strict=True):
            self.binder.set(handle, significant(v))
        for handle, v in zip(self.kd, drive.kd, strict=True):
            self.binder.set(handle, significant(v))

    def _show_run(self, result: Any) -> None:
        """Plots of reference vs actual per joint (each on its own range), the tip error, and
        the metrics in words with units."""
        t = np.asarray(result.t, dtype=float)
        stride = max(1, len(t) // self.ctl.options.plot_points)
        # rounded to 1e-6 deg: a joint that does not move plots as a flat line, not as noise
        q_ref_deg = np.round(np.degrees(np.asarray(result.q_ref)), 6)
        q_deg = np.round(np.degrees(np.asarray(result.q)), 6)
        names = self.ctl.exp.chain.joint_names
        self._track_data = []
        # explicit ranges (a scale's auto range is not redone when only the data change)
        x_scale = {"time": False, "range": [0.0, float(t[-1])]}
        for j, plot in enumerate(self.joint_plots):
            ref, act = q_ref_deg[::stride, j], q_deg[::stride, j]
            self._track_data.append((t[::stride], (ref, act)))
            plot.scales = {
                "x": x_scale, "deg": {"range": joint_range_deg(ref, act)},
                "cursor": {"range": [0, 1]},
            }
            still = np.ptp(q_ref_deg[:, j]) < 1e-6
            plot.title = (
                f"{names[j]} (deg): does not move, held at {q_ref_deg[0, j]:.1f}°" if still
                else f"{names[j]} (deg): reference vs actual"
            )
        p_reference = np.asarray(result.p_tip_ref)
        error_mm = 1000.0 * np.linalg.norm(np.asarray(result.p_tip) - p_reference, axis=1)
        self._track_data.append((t[::stride], (error_mm[::stride],)))
        self.error_plot_track.scales = {
            "x": x_scale, "mm": {"range": [0.0, max(1.05 * float(np.max(error_mm)), 1.0)]},
            "cursor": {"range": [0, 1]},
        }
        self._draw_plots(None)
        self.metrics.content = metrics.markdown(metrics.TRACKING, result.metrics,
                                                "Tracking metric")
        self.all_metrics.content = metrics.markdown(metrics.ALL, result.metrics,
                                                    "Tracking metric")
        self._show_gains(result.drive)
        self.timeline.max = float(t[-1])

    def _draw_plots(self, at: float | None) -> None:
        plots = [*self.joint_plots, self.error_plot_track]
        for plot, (t, curves) in zip(plots, self._track_data, strict=True):
            plot.data = with_cursor(t, curves, at)

    def _clear(self) -> None:
        """No tracking run: empty plots and metrics that say so, the time back at 0."""
        self._track_data = []
        for plot, name in zip(self.joint_plots, self.ctl.exp.chain.joint_names, strict=True):
            plot.title = f"{name} (deg): reference vs actual"
            plot.data = with_cursor(np.zeros(1), (np.zeros(1), np.zeros(1)), None)
        self.error_plot_track.data = with_cursor(np.zeros(1), (np.zeros(1),), None)
        self.metrics.content = (
            "*No tracking run for the learned path on screen: press **Track**.*"
        )
        self.all_metrics.content = ""
        self.binder.set(self.timeline, 0.0)
        self.play.label = "Play"

    def _show_time(self, t: float, streaming: bool) -> None:
        """The playback time on its slider and, as a cursor, on the tracking plots (while
        ``streaming``, at most every ``plot_interval_s``)."""
        self.binder.set(self.timeline, float(t))
        now = time.perf_counter()
        if (self._track_data or self.both.shown) and (
            not streaming or now - self._last_track_plot >= self.ctl.options.plot_interval_s
        ):
            self._last_track_plot = now
            if self.both.shown:
                self.both.draw(float(t))
            else:
                self._draw_plots(float(t))
