"""The GUI of one session: four tabs (Path, Learning, Tracking, Export) of viser widgets.

Every input widget is bound the same way (:meth:`Panels._bind`): its callback hands the new value
to a session method; if that raises :class:`~somik.errors.SomikError`, the tab shows a
notification with the one-line message (what is wrong, what is valid) and the widget gets its last
valid value back, so nothing else is lost. Buttons (:meth:`Panels._button`) call a session method
and turn a SomikError into a notification. Degrees appear here only: the angle widgets are in
degrees, the session's state in radians.

No widget has an icon: viser reads each icon from a zip archive (about 0.1 s apiece), which
would make opening a tab take a second longer.
"""

from __future__ import annotations

import dataclasses
import time
import typing
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import viser

from somik.config import (
    MAX_ITERATIONS,
    MAX_NEURONS,
    LearningConfig,
    Phase,
    WaypointTiming,
    is_derived,
)
from somik.errors import SomikError
from somik.schedule import PRESETS, preset_name

from .tune_panel import TunePanel

if TYPE_CHECKING:
    from .session import Session

SPEED_LABELS = {"0.25x": 0.25, "0.5x": 0.5, "1x": 1.0, "2x": 2.0, "4x": 4.0}
"""Playback speed choices of the Tracking tab."""

SERIES_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


KEY_METRICS = (
    "rms_error_deg", "max_error_deg", "tip_ref_deviation_max_m", "tip_line_deviation_max_m",
    "overshoot_deg", "settling_time_s", "final_tip_error_m", "saturation_fraction",
)
"""Tracking metrics shown at once (the rest are in the "All metrics" folder)."""


def _fmt(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}" if np.isfinite(x) else "-"


def _unlike(last: Any, value: Any) -> str | None:
    """What is wrong with ``value`` sent for a widget whose last valid value is ``last``, if it
    is not of the widget's kind (a tab can send anything): a checkbox takes true or false, a
    number field a number, a vector as many numbers as it has, a text or dropdown a text."""
    def number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool)

    if isinstance(last, bool):
        ok, kind = isinstance(value, bool), "true or false"
    elif number(last):
        ok, kind = number(value), "a number"
    elif isinstance(last, tuple):
        ok = isinstance(value, tuple | list) and len(value) == len(last) and all(
            number(v) for v in value)
        kind = f"{len(last)} numbers"
    elif isinstance(last, str):
        ok, kind = isinstance(value, str), "a text"
    else:
        return None
    return None if ok else f"needs {kind}, got {value!r}"


def _whole(value: Any) -> Any:
    """A whole number typed into a widget, as an ``int``; anything else unchanged, for the
    configuration to refuse with a message that names the valid range.

    The integer widgets (Rows, Cols, Iterations, Seed, Iterations/frame) hold floats with step 1:
    viser converts a value with the type of the widget's value before any callback runs, and
    ``int(nan)`` or ``int(inf)`` would fail inside viser, dropping the value unannounced.
    """
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _metrics_table(metrics: dict[str, float], names: tuple[str, ...]) -> str:
    """Markdown table of the named metrics that exist; lengths in mm (``_m`` -> ``_mm``)."""
    rows = []
    for name in names:
        if name not in metrics:
            continue
        value = float(metrics[name])
        if name.endswith("_m"):
            name, value = name[:-2] + "_mm", 1000.0 * value
        rows.append(f"| {name} | {_fmt(value)} |")
    return "| metric | value |\n|---|---|\n" + "\n".join(rows)


class Panels:
    """Builds the widgets of one session and keeps them in step with it.

    Args:
        session: The session the widgets drive (its ``client.gui`` holds them).
    """

    def __init__(self, session: Session) -> None:
        self.s = session
        gui = session.client.gui
        self.gui = gui
        config = session.config
        chain = session.chain
        self._last_plot = 0.0
        self._last_readout = 0.0
        self._schedule_rows: list[viser.GuiVector3Handle] = []
        self._restore_state: dict[int, dict[str, Any]] = {}

        gui.configure_theme(control_width="large", show_share_button=False)
        self.status = gui.add_markdown("**somik**: ready")
        self.tabs = gui.add_tab_group()

        # -- Path -----------------------------------------------------------------------------
        with self.tabs.add_tab("Path"):
            self.start = gui.add_vector3(
                "Start (m)", config.path.start, step=0.001,
                hint="Start point P_s (x, y, z), m; or drag the start handle",
            )
            self.end = gui.add_vector3(
                "End (m)", config.path.end, step=0.001,
                hint="Final point P_f (x, y, z), m; or drag the end handle",
            )
            self.phi_start = gui.add_number(
                "φ start (°)", config.path.phi_start_deg, step=1.0,
                hint="Principal axis at the start, degrees from vertical",
            )
            self.phi_end = gui.add_number(
                "φ end (°)", config.path.phi_end_deg, step=1.0,
                hint="Principal axis at the end, degrees from vertical",
            )
            self.tool_frame = None  # only for a branched tree: its end links
            if len(session.arm.tool_frames) > 1:
                self.tool_frame = gui.add_dropdown(
                    "Tool frame", session.arm.tool_frames, initial_value=chain.tool_frame,
                    hint="The link whose origin is the tool point that follows the path (the "
                    "URDF's tree branches; each end link shown ends a chain of the same joints)",
                )
            self.mode_3d = gui.add_checkbox(
                "3D mode", False, hint="Move the handles freely in 3D (else in the arm plane)"
            )
            self.live = gui.add_checkbox(
                "Live re-learn", False,
                hint="While dragging, re-run the fast schedule and show the learned path",
            )
            self.path_info = gui.add_markdown("")

        # -- Learning -------------------------------------------------------------------------
        with self.tabs.add_tab("Learning"):
            learning = config.learning
            self.learn = gui.add_button(
                "Learn", color="green",
                hint="Learn from the seed's initial lattice (restarts while learning; after "
                "Pause or Step, continues)",
            )
            self.pause = gui.add_button("Pause")
            self.step = gui.add_button("Step", hint="One learning iteration")
            self.reset = gui.add_button("Reset", hint="Back to the seed's initial lattice")
            self.speed = gui.add_slider(  # float-valued: see _whole
                "Iterations/frame", min=1.0, max=1000.0, step=1.0,
                initial_value=float(session.speed),
            )
            self.progress = gui.add_progress_bar(0.0)
            self.readouts = gui.add_markdown("")
            self.error_plot = gui.add_uplot(
                (np.zeros(1), np.zeros(1), np.zeros(1)),
                (
                    {"label": "iteration"},
                    {"label": "QE (mm)", "stroke": SERIES_COLORS[0], "width": 2, "scale": "mm"},
                    {"label": "TE", "stroke": SERIES_COLORS[1], "width": 2, "scale": "te"},
                ),
                title="Errors vs iterations",
                scales={"x": {"time": False}, "mm": {"auto": True}, "te": {"range": [0, 1]}},
                axes=({}, {"scale": "mm", "label": "QE (mm)"}, {"scale": "te", "side": 1}),
                aspect=1.6,
            )
            with gui.add_folder("Lattice"):
                # whole numbers in float-valued widgets (see _whole)
                self.rows = gui.add_number(
                    "Rows", float(learning.rows), min=1.0, max=float(MAX_NEURONS), step=1.0
                )
                self.cols = gui.add_number(
                    "Cols", float(learning.cols), min=1.0, max=float(MAX_NEURONS), step=1.0
                )
                self.iterations = gui.add_number(
                    "Iterations", float(learning.iterations), min=1.0,
                    max=float(MAX_ITERATIONS), step=1.0,
                )
                self.seed = gui.add_number("Seed", float(learning.seed), min=0.0, step=1.0)
                self.readout = gui.add_dropdown(
                    "Readout", ("waypoints", "lookup", "refined"),
                    initial_value=config.readout.method,
                    hint="waypoints: every neuron sorted along the path (the paper); lookup: "
                    "best unit per path sample; refined: lookup + exact least squares",
                )
                self.wrist = gui.add_checkbox("Wrist lattice", False)
            with gui.add_folder("Options", expand_by_default=False):
                # every choice of LearningConfig (its Literal and bool fields), named as in TOML
                self.learning_options: dict[str, Any] = {}
                hints = typing.get_type_hints(LearningConfig)
                for f in dataclasses.fields(LearningConfig):
                    value = getattr(learning, f.name)
                    if typing.get_origin(hints[f.name]) is Literal:
                        self.learning_options[f.name] = gui.add_dropdown(
                            f.name, typing.get_args(hints[f.name]), initial_value=value
                        )
                    elif hints[f.name] is bool:
                        self.learning_options[f.name] = gui.add_checkbox(f.name, value)
            with gui.add_folder("Schedule"):
                self.preset = gui.add_dropdown(
                    "Preset", (*PRESETS, "custom"), initial_value=self._preset_name()
                )
                gui.add_markdown("Rows: **until** iteration, **N** radius, **α** rate")
                self.schedule_folder = gui.add_folder("Phases")
                self.add_row = gui.add_button("Add row")
                self.remove_row = gui.add_button("Remove row")
            self._build_schedule_rows()
            self.tune = TunePanel(session, self)

        # -- Tracking -------------------------------------------------------------------------
        with self.tabs.add_tab("Tracking"):
            tracking = config.tracking
            self.track = gui.add_button("Track", color="green")
            self.play = gui.add_button("Play")
            self.timeline = gui.add_slider(
                "Time (s)", min=0.0, max=tracking.duration_s + tracking.settle_s, step=0.01,
                initial_value=0.0,
            )
            self.play_speed = gui.add_dropdown("Speed", tuple(SPEED_LABELS), initial_value="1x")
            self.loop = gui.add_checkbox("Loop", False)
            self.metrics = gui.add_markdown("")
            with gui.add_folder("Plots"):
                self.joint_plots = [
                    gui.add_uplot(
                        (np.zeros(1), np.zeros(1), np.zeros(1)),
                        (
                            {"label": "t (s)"},
                            {"label": "reference (°)", "stroke": SERIES_COLORS[0], "width": 2},
                            {"label": "actual (°)", "stroke": SERIES_COLORS[1], "width": 2},
                        ),
                        title=f"{name}: reference vs actual",
                        scales={"x": {"time": False}},
                        aspect=2.0,
                    )
                    for name in chain.joint_names
                ]
                self.error_plot_track = gui.add_uplot(
                    (np.zeros(1), np.zeros(1)),
                    (
                        {"label": "t (s)"},
                        {"label": "tip error (mm)", "stroke": SERIES_COLORS[2], "width": 2},
                    ),
                    title="Tracking error",
                    scales={"x": {"time": False}},
                    aspect=2.0,
                )
            with gui.add_folder("Experiment"):
                self.duration = gui.add_number(
                    "Duration (s)", tracking.duration_s, min=0.01, max=600.0, step=0.1
                )
                self.rate = gui.add_number(
                    "Control rate (Hz)", tracking.rate_hz, min=50.0, max=100_000.0, step=10.0
                )
                self.settle = gui.add_number(
                    "Settle (s)", tracking.settle_s, min=0.0, max=60.0, step=0.1,
                    hint="Time simulated after the reference stops (overshoot, settling)",
                )
                self.profile = gui.add_dropdown(
                    "Profile", ("constant", "trapezoidal", "quintic"),
                    initial_value=tracking.profile,
                )
                self.waypoint_timing = gui.add_dropdown(
                    "Waypoint timing", typing.get_args(WaypointTiming),
                    initial_value=tracking.waypoint_timing,
                    hint="sequence: one waypoint per equal time step, as the paper plays its "
                    "circle points (dense waypoints crawl, sparse ones jump); s: each waypoint "
                    "at its own place s along the path (gaps become smooth ramps)",
                )
                self.gravity = gui.add_checkbox(
                    "Gravity compensation", tracking.gravity_compensation
                )
                self.feedforward = gui.add_checkbox(
                    "Velocity feed-forward", tracking.velocity_feedforward
                )
            with gui.add_folder("Gains"):
                drive = session.gains()
                kp, kd = drive.kp, drive.kd
                self.gains_from_arm = gui.add_checkbox(
                    "Gains from the arm", is_derived(tracking.kp) and is_derived(tracking.kd),
                    hint="Kp and Kd chosen for this arm: the paper's for the bundled arm, else "
                    "from each joint's inertia along the path (a set bandwidth and damping); the "
                    "numbers show them. Editing a number sets the gains by hand.",
                )
                self.kp = [
                    gui.add_number(f"Kp {name} (N·m/rad)", kp[j], min=0.0, step=1.0)
                    for j, name in enumerate(chain.joint_names)
                ]
                self.kd = [
                    gui.add_number(f"Kd {name} (N·m·s/rad)", kd[j], min=0.0, step=0.1)
                    for j, name in enumerate(chain.joint_names)
                ]
            with gui.add_folder("All metrics", expand_by_default=False):
                self.all_metrics = gui.add_markdown("")

        # -- Export ---------------------------------------------------------------------------
        with self.tabs.add_tab("Export"):
            self.download_trajectory = gui.add_button("Download trajectory CSV")
            self.download_tracking = gui.add_button("Download tracking CSV")
            self.download_config = gui.add_button("Download config (TOML)")
            self.upload = gui.add_upload_button("Load config", mime_type=".toml,text/plain")
            self.record = gui.add_button(
                "Record scene",
                hint="Record the 3D scene; press again to download it as a self-contained HTML",
            )

        self._wire()
        self.show_path_info()

    # -- binding --------------------------------------------------------------------------------

    def _on_event(
        self, handle: Any, register: Callable[[Any], Any], run: Callable[[Any], None]
    ) -> None:
        """Call ``run(value)`` for each event of ``handle`` (``register``: its ``on_update``,
        ``on_click`` or ``on_upload``). An event from the tab goes on the session's
        ``gui_queue`` with the value it carried, at once on the event loop, so the tab's events
        run one at a time in the order they arrived and a stale value never lands after a newer
        one. A value set on the server runs ``run`` at once on the setting thread."""

        async def from_tab(event: Any) -> None:
            if event.client_id is not None:
                value = handle.value  # this event's: nothing else ran since viser set it
                self.s.gui_queue.submit(lambda: run(value))

        def from_server(event: Any) -> None:
            if event.client_id is None:
                run(handle.value)

        register(from_tab)
        register(from_server)

    def _bind(self, handle: Any, apply: Callable[[Any], None], title: str) -> None:
        """On a new value: ``apply(value)``; on SomikError: notify and restore the last valid
        value (restoring fires this callback again with a value equal to the last: a no-op)."""
        state = {"last": handle.value}

        def callback(value: Any) -> None:
            if value == state["last"]:
                # the session showing its own state (``_set``), possibly from a worker that
                # holds the state lock: return without taking ``gui_lock`` (lock order)
                return
            with self.s.gui_lock:
                if value == state["last"]:
                    return
                wrong = _unlike(state["last"], value)
                if wrong is not None:  # the same refusal as a value the configuration refuses
                    self.s.notify(f"{title}: not accepted", wrong, error=True)
                    handle.value = state["last"]
                    return
                try:
                    apply(value)
                except SomikError as exc:
                    self.s.notify(f"{title}: not accepted", str(exc), error=True)
                    handle.value = state["last"]
                else:
                    state["last"] = value

        self._on_event(handle, handle.on_update, callback)
        self._restore_state[id(handle)] = state

    def _set(self, handle: Any, value: Any) -> None:
        """Show ``value`` in a bound widget (its callback sees the session already agrees)."""
        state = self._restore_state.get(id(handle))
        if state is not None:
            state["last"] = value
        handle.value = value

    def _button(self, handle: Any, action: Callable[[], None], title: str) -> None:
        def callback(_: Any) -> None:
            with self.s.gui_lock:
                try:
                    action()
                except SomikError as exc:
                    self.s.notify(title, str(exc), error=True)

        self._on_event(handle, handle.on_click, callback)

    def _wire(self) -> None:
        s = self.s
        self._bind(self.start, lambda v: s.set_path(start=tuple(v)), "Start")
        self._bind(self.end, lambda v: s.set_path(end=tuple(v)), "End")
        self._bind(self.phi_start, lambda v: s.set_path(phi_start_deg=v), "φ start")
        self._bind(self.phi_end, lambda v: s.set_path(phi_end_deg=v), "φ end")
        if self.tool_frame is not None:
            self._bind(self.tool_frame, s.set_tool_frame, "Tool frame")
        self._bind(self.mode_3d, s.set_mode_3d, "3D mode")
        self._bind(self.live, s.set_live_relearn, "Live re-learn")

        self._button(self.learn, s.learn, "Learn")
        self._button(self.pause, s.pause, "Pause")
        self._button(self.step, s.step, "Step")
        self._button(self.reset, s.reset, "Reset")
        self._bind(self.speed, lambda v: s.set_speed(_whole(v)), "Iterations/frame")
        self._bind(self.rows, lambda v: s.set_learning(rows=_whole(v)), "Rows")
        self._bind(self.cols, lambda v: s.set_learning(cols=_whole(v)), "Cols")
        self._bind(self.iterations, lambda v: s.set_learning(iterations=_whole(v)), "Iterations")
        self._bind(self.seed, lambda v: s.set_learning(seed=_whole(v)), "Seed")
        self._bind(self.readout, lambda v: s.set_readout(method=v), "Readout")
        self._bind(self.wrist, s.set_show_wrist, "Wrist lattice")
        for name, handle in self.learning_options.items():
            self._bind(handle, lambda v, name=name: s.set_learning(**{name: v}), name)
        self._bind(self.preset, self._choose_preset, "Preset")
        self._button(self.add_row, self._add_schedule_row, "Add row")
        self._button(self.remove_row, self._remove_schedule_row, "Remove row")

        self._button(self.track, s.track, "Track")
        self._button(self.play, s.toggle_play, "Play")
        self._bind(self.timeline, s.scrub, "Time")
        self._bind(self.play_speed, lambda v: s.set_play_speed(SPEED_LABELS[v]), "Speed")
        self._bind(self.loop, s.set_loop, "Loop")
        self._bind(self.duration, lambda v: s.set_tracking(duration_s=v), "Duration")
        self._bind(self.rate, lambda v: s.set_tracking(rate_hz=v), "Control rate")
        self._bind(self.settle, lambda v: s.set_tracking(settle_s=v), "Settle")
        self._bind(self.profile, lambda v: s.set_tracking(profile=v), "Profile")
        self._bind(
            self.waypoint_timing, lambda v: s.set_tracking(waypoint_timing=v), "Waypoint timing"
        )
        self._bind(self.gravity, lambda v: s.set_tracking(gravity_compensation=v), "Gravity")
        self._bind(
            self.feedforward, lambda v: s.set_tracking(velocity_feedforward=v), "Feed-forward"
        )
        self._bind(self.gains_from_arm, self._gains_from_arm, "Gains from the arm")
        for kind, handles in (("kp", self.kp), ("kd", self.kd)):
            for j, handle in enumerate(handles):
                self._bind(handle, lambda v, k=kind, j=j: self._edit_gain(k, j, v), handle.label)

        self._button(self.download_trajectory, s.download_trajectory, "Download")
        self._button(self.download_tracking, s.download_tracking, "Download")
        self._button(self.download_config, s.download_config, "Download")
        self._button(self.record, s.toggle_record, "Record")

        def on_upload(file: Any) -> None:
            with s.gui_lock:
                try:
                    s.load_config(file.name, file.content)
                except SomikError as exc:
                    s.notify("Load config: not accepted", str(exc), error=True)

        self._on_event(self.upload, self.upload.on_upload, on_upload)

    # -- schedule table -------------------------------------------------------------------------

    def _preset_name(self) -> str:
        return preset_name(self.s.config.learning)

    def _build_schedule_rows(self) -> None:
        for handle in self._schedule_rows:
            self._restore_state.pop(id(handle), None)
            handle.remove()
        self._schedule_rows = []
        with self.schedule_folder:
            for i, phase in enumerate(self.s.config.learning.schedule):
                handle = self.gui.add_vector3(
                    f"Phase {i + 1}", (float(phase.until), phase.radius, phase.alpha),
                    step=0.01, hint="until (iteration), N (radius), α (rate in (0, 1])",
                )
                self._schedule_rows.append(handle)
                self._bind(handle, lambda v, i=i: self._edit_schedule_row(i, v), f"Phase {i + 1}")

    def _edit_schedule_row(self, i: int, value: tuple[float, float, float]) -> None:
        phases = list(self.s.config.learning.schedule)
        phases[i] = Phase(value[0], value[1], value[2])
        self.s.set_learning(schedule=tuple(phases))
        self._set(self.preset, self._preset_name())

    def _choose_preset(self, name: str) -> None:
        if name == "custom":
            return
        self.s.apply_preset(name)

    def _add_schedule_row(self) -> None:
        phases = list(self.s.config.learning.schedule)
        last = phases[-1]
        phases.append(Phase(last.until + max(last.until // 2, 1), last.radius, last.alpha))
        self.s.set_learning(schedule=tuple(phases))
        self.sync_learning()

    def _remove_schedule_row(self) -> None:
        phases = tuple(self.s.config.learning.schedule)[:-1]
        self.s.set_learning(schedule=phases)  # an empty schedule is refused
        self.sync_learning()

    # -- keeping widgets in step with the session ------------------------------------------

    def sync_path(self) -> None:
        path = self.s.config.path
        self._set(self.start, path.start)
        self._set(self.end, path.end)
        self._set(self.phi_start, path.phi_start_deg)
        self._set(self.phi_end, path.phi_end_deg)

    def sync_learning(self) -> None:
        learning = self.s.config.learning
        self._set(self.rows, learning.rows)
        self._set(self.cols, learning.cols)
        self._set(self.iterations, learning.iterations)
        self._set(self.seed, learning.seed)
        self._set(self.readout, self.s.config.readout.method)
        for name, handle in self.learning_options.items():
            self._set(handle, getattr(learning, name))
        self._set(self.preset, self._preset_name())
        self._build_schedule_rows()

    def sync_all(self) -> None:
        """Every widget from the session's configuration (after a config is loaded)."""
        self.sync_path()
        self.sync_learning()
        tracking = self.s.config.tracking
        self._set(self.duration, tracking.duration_s)
        self._set(self.rate, tracking.rate_hz)
        self._set(self.settle, tracking.settle_s)
        self._set(self.profile, tracking.profile)
        self._set(self.waypoint_timing, tracking.waypoint_timing)
        self._set(self.gravity, tracking.gravity_compensation)
        self._set(self.feedforward, tracking.velocity_feedforward)
        self._set(self.gains_from_arm, is_derived(tracking.kp) and is_derived(tracking.kd))
        self.show_gains(self.s.gains())

    def _gains_from_arm(self, on: bool) -> None:
        self.s.set_gains_from_arm(on)
        self.show_gains(self.s.gains())

    def _edit_gain(self, kind: str, joint: int, value: float) -> None:
        """A gain typed in: set by hand from now on (the other gains keep what they show)."""
        self.s.set_gain(kind, joint, value)
        self._set(self.gains_from_arm, is_derived(self.s.config.tracking.kp)
                  and is_derived(self.s.config.tracking.kd))

    def show_gains(self, drive: Any) -> None:
        """Show the gains of ``drive`` (a :class:`somik.tracking.Drive`) in the number widgets."""
        for handle, v in zip(self.kp, drive.kp, strict=True):
            self._set(handle, float(v))
        for handle, v in zip(self.kd, drive.kd, strict=True):
            self._set(handle, float(v))

    def show_status(self) -> None:
        content = f"**somik**: {self.s.status}"
        if self.status.content != content:
            self.status.content = content

    def show_path_info(self) -> None:
        path = self.s.path
        lines = [f"Length **{path.length:.3f} m**"]
        unreachable = self.s._path_unreachable()
        if len(unreachable):
            lines.append(
                f"⚠ {len(unreachable)} path point(s) out of reach (red): the arm gets as close "
                "as it can"
            )
        else:
            lines.append("Whole path within reach")
        self.path_info.content = "  \n".join(lines)

    def show_learning(self, snap: Any, streaming: bool = False) -> None:
        """Progress and readouts (while ``streaming``, at most every ``readout_interval_s``) and
        the error plot (at most every ``plot_interval_s``); the last iteration always."""
        engine = self.s.engine
        total = engine.total if engine is not None else self.s.config.learning.iterations
        options = self.s.options
        now = time.perf_counter()
        last = snap.iteration >= total
        if not streaming or last or now - self._last_readout >= options.readout_interval_s:
            self._last_readout = now
            self.progress.value = float(min(100.0, 100.0 * snap.iteration / max(total, 1)))
            self.readouts.content = (
                "| iteration | α | N | QE (mm) | TE |\n|---|---|---|---|---|\n"
                f"| {snap.iteration} / {total} | {_fmt(snap.alpha, 3)} | {_fmt(snap.radius, 3)} "
                f"| {_fmt(1000.0 * snap.quantisation_error)} | {_fmt(snap.topographic_error, 3)} |"
            )
        if not streaming or last or now - self._last_plot >= options.plot_interval_s:
            self._last_plot = now
            self.error_plot.data = self.s.history.arrays(options.plot_points)
        self.show_status()

    def show_tracking(self, result: Any, p_reference: np.ndarray) -> None:
        """Plots of reference vs actual per joint, the tip error, and the metrics."""
        t = np.asarray(result.t, dtype=float)
        stride = max(1, len(t) // 1000)
        # rounded to 1e-6 deg: a joint that does not move plots as a flat line, not as noise
        q_ref_deg = np.round(np.degrees(np.asarray(result.q_ref)), 6)
        q_deg = np.round(np.degrees(np.asarray(result.q)), 6)
        for j, plot in enumerate(self.joint_plots):
            plot.data = (t[::stride], q_ref_deg[::stride, j], q_deg[::stride, j])
        error_mm = 1000.0 * np.linalg.norm(np.asarray(result.p_tip) - p_reference, axis=1)
        self.error_plot_track.data = (t[::stride], error_mm[::stride])
        self.metrics.content = _metrics_table(result.metrics, KEY_METRICS)
        self.all_metrics.content = _metrics_table(result.metrics, tuple(result.metrics))
        self.show_gains(result.drive)
        self.timeline.max = float(t[-1])

    def show_time(self, t: float) -> None:
        self._set(self.timeline, float(t))

    def show_playing(self, playing: bool) -> None:
        self.play.label = "Pause" if playing else "Play"
        self.show_status()

    def show_recording(self, recording: bool) -> None:
        self.record.label = "Stop recording and download HTML" if recording else "Record scene"
