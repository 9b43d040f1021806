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

import ast
import dataclasses
import functools
import inspect
import itertools
import textwrap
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
from somik.readout_methods import READOUT_METHODS, describe_text
from somik.schedule import PRESETS, preset_name
from somik.som import eval_samples_for
from somik.tracking import metric_label

from .scene import SHOW_GROUPS
from .tune_panel import TunePanel

if TYPE_CHECKING:
    from .session import Session

SPEED_LABELS = {"0.25x": 0.25, "0.5x": 0.5, "1x": 1.0, "2x": 2.0, "4x": 4.0}
"""Playback and replay speed choices."""

SERIES_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
CURSOR_SERIES = {
    "label": "now", "stroke": "#444444", "width": 1, "scale": "cursor", "dash": (4.0, 4.0),
    "points": {"show": False},
}
"""The time cursor of a plot: a vertical line drawn as two points on its own 0..1 scale."""
NO_LIVE_LEGEND = {"live": False}
"""Plot legends name the series only (no value placeholders while the mouse is elsewhere)."""

KEY_METRICS = (
    "rms_error_deg", "max_error_deg", "tip_ref_deviation_max_m", "tip_line_deviation_rms_m",
    "ref_line_deviation_rms_m", "tip_line_deviation_max_m", "ref_line_deviation_max_m",
    "overshoot_deg", "settling_time_s", "final_tip_error_m", "saturation_fraction",
)
"""Tracking metrics shown at once (the rest are in the "All metrics" folder)."""

OPTION_LABELS = {
    "sampling": "Path samples",
    "distance": "Lattice distance",
    "neighbourhood": "Region shape",
    "neighbourhood_n": "N(t) measures",
    "realisation": "Step of eq. (4)",
    "orient": "Tool orientation (eq. 10)",
}
"""Labels of the Learning > Options widgets (their hints are the configuration's docstrings)."""

def _fmt(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}" if np.isfinite(x) else "-"


def wrong_kind(last: Any, value: Any) -> str | None:
    """What is wrong with ``value`` sent for a widget whose last valid value is ``last``, if it
    is not of the widget's kind (a tab can send anything): a checkbox takes true or false, a
    number field a number, a vector as many numbers as it has, a text or dropdown a text. The
    server asks it of every widget value a tab sends, before viser converts the value to the
    widget's type (``bool(5)`` and ``bool("no")`` are true), and a bound widget again."""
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


def _fmt_metric(x: float) -> str:
    """A metric's value: 4 significant digits, a tiny one as "< 0.001" (not 4.36e-05)."""
    if not np.isfinite(x):
        return "-"
    if x != 0.0 and abs(x) < 1e-3:
        return "<\u00a00.001" if x > 0 else ">\u00a0-0.001"  # no break inside
    return f"{x:.4g}" if abs(x) < 1e5 else f"{x:.0f}"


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


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a configuration dataclass (what ``--help`` shows), one line
    each: the GUI's hints say what the configuration says."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs = {}
    for node, nxt in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def metric_text(key: str) -> tuple[str, float]:
    """``(label with its unit, factor from the key's unit)`` of a tracking metric, in the words
    of :func:`somik.tracking.metric_label`."""
    m = metric_label(key)
    return m.text, float(m.scale)


def _metrics_table(metrics: dict[str, float], names: tuple[str, ...]) -> str:
    """Markdown table of the named metrics that exist, in words with units (a metric in rad
    whose twin in deg is there too is shown once, in deg)."""
    rows = []
    for name in names:
        if name not in metrics or ("_rad" in name and name.replace("_rad", "_deg") in metrics):
            continue
        label, factor = metric_text(name)
        rows.append(f"| {label} | {_fmt_metric(factor * float(metrics[name]))} |")
    return "| Tracking metric | value |\n|---|---|\n" + "\n".join(rows)


def with_cursor(
    x: np.ndarray, ys: tuple[np.ndarray, ...], at: float | None
) -> tuple[np.ndarray, ...]:
    """Plot data ``(x, *ys, cursor)``: the curves with a vertical cursor line at ``x = at``
    (two points inserted there, the curves interpolated; the cursor series is NaN elsewhere, 0
    and 1 at the cursor on its own scale). ``at`` None: no cursor (all NaN)."""
    x = np.asarray(x, dtype=float)
    if at is None or len(x) == 0:
        return (x, *(np.asarray(y, dtype=float) for y in ys), np.full(len(x), np.nan))
    k = int(np.searchsorted(x, at))
    xs = np.insert(x, [k, k], [at, at])
    curves = []
    for y in ys:
        y = np.asarray(y, dtype=float)
        value = float(np.interp(at, x, y)) if len(x) > 1 else float(y[0])
        curves.append(np.insert(y, [k, k], [value, value]))
    cursor = np.full(len(xs), np.nan)
    cursor[k], cursor[k + 1] = 0.0, 1.0
    return (xs, *curves, cursor)


def joint_range_deg(*curves: np.ndarray, least_span: float = 2.0) -> list[float]:
    """A y range (deg) holding the curves with 5 % margins, at least ``least_span`` wide (a
    joint that does not move is a flat line in the middle, not on an arbitrary 0..100 axis)."""
    lo = float(min(np.nanmin(c) for c in curves))
    hi = float(max(np.nanmax(c) for c in curves))
    mid, half = (lo + hi) / 2, max((hi - lo) / 2 * 1.05, least_span / 2)
    return [mid - half, mid + half]


def phase_text(phases: tuple[Phase, ...], index: int, started: bool) -> str:
    """The phase in force, in words: "phase 2 of 7: N = 16, α = 0.25 (iterations 100-499)"."""
    phase = phases[index]
    first = phases[index - 1].until if index else 0
    span = (
        f"iterations {first}-{phase.until - 1}" if index < len(phases) - 1
        else f"iterations from {first}"
    )
    when = "" if started else ", from the first iteration"
    return (
        f"phase {index + 1} of {len(phases)}: N = {phase.radius:g}, α = {phase.alpha:g} "
        f"({span}{when})"
    )


def _mark(color: str, shape: str = "●") -> str:
    return f'<span style="color:{color};font-size:1.2em">{shape}</span>'


LEGEND = "\n".join((
    "- **Lattice**: one dot per neuron, at the tool tip its angles reach; hue along the "
    "lattice's columns (red to violet), brighter along its rows; thin lines join lattice "
    "neighbours",
    f"- {_mark('#ff0000')} red dot: the **best-matching unit** (BMU) of the last step",
    f"- {_mark('#ffc800', '▦')} yellow mesh: its **neighbourhood**, the neurons the step moved",
    f"- {_mark('#000000', '◆')} black diamond: the path point the neurons competed for",
    f"- {_mark('#960000', '■')} dark-red squares: path points **out of reach**",
    f"- {_mark('#282828', '━')} black line: the straight path; {_mark('#fa8c00', '➜')} orange "
    "arrows: the principal axis at its ends (for an arm that learns its tool's orientation, "
    "the tool's z axis; turn a handle to turn it)",
    f"- {_mark('#145adc', '◆')} blue diamonds and line: the learned **waypoints** (readout)",
    f"- {_mark('#3c963c', '◯')} green outline: the **workspace**, where the tool tip reaches "
    "in the arm plane",
    f"- {_mark('#5a96ff', '▮')} translucent blue arm: the **ghost**, the reference pose at "
    "the playback time",
    f"- {_mark('#ff00aa', '━')} thick magenta line: the **trail** of the real tool tip; "
    f"{_mark('#787878', '━')} grey line: the reference tip's path",
    "- the axis gizmos at the path's ends are the **handles**: drag them to move the path",
))
"""What each colour and marker of the 3D view means (the colours of somik.app.scene)."""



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
        self._last_track_plot = 0.0
        self._schedule_rows: list[viser.GuiVector3Handle] = []
        self._restore_state: dict[int, dict[str, Any]] = {}
        self._track_data: list[tuple[np.ndarray, tuple[np.ndarray, ...]]] = []
        self._phase_shown: tuple[Any, ...] | None = None
        docs = field_docs(LearningConfig)

        gui.configure_theme(control_width="large", show_share_button=False)
        self.status = gui.add_markdown("**somik**: ready")
        self.phase = gui.add_markdown("")
        with gui.add_folder("Show", expand_by_default=False):
            self.show = {
                label: gui.add_checkbox(
                    label, session.shown[label],
                    hint=f"Show or hide the {label.lower()} in the 3D view",
                )
                for label in SHOW_GROUPS
            }
        with gui.add_folder("Legend", expand_by_default=False):
            gui.add_markdown(LEGEND)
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
            self.rpy_start = gui.add_vector3(
                "Tool roll, pitch, yaw at start (°)", (0.0, 0.0, 0.0), step=0.1,
                hint="The tool's orientation at the start: roll, pitch, yaw in degrees (turn "
                "by roll about the world x axis, then pitch about y, then yaw about z); or turn "
                "the start handle. Along the path the tool turns at constant speed to the end's",
            )
            self.rpy_end = gui.add_vector3(
                "Tool roll, pitch, yaw at end (°)", (0.0, 0.0, 0.0), step=0.1,
                hint="The tool's orientation at the end: roll, pitch, yaw in degrees (as at the "
                "start); or turn the end handle",
            )
            self.orientation_inputs = {
                "phi_start_deg": self.phi_start, "phi_end_deg": self.phi_end,
                "rpy_start_deg": self.rpy_start, "rpy_end_deg": self.rpy_end,
            }
            """The widget of each orientation field of the path; only those the arm model
            learns from are shown (:attr:`~somik.models.base.ArmModel.orientation_inputs`)."""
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
            self.pause = gui.add_button(
                "Pause", hint="Stop learning here (Learn continues); also stops a live re-learn "
                "and a tracking simulation (Track simulates again from the start)",
            )
            self.step = gui.add_button("Step", hint="One learning iteration")
            self.reset = gui.add_button("Reset", hint="Back to the seed's initial lattice")
            self.lesson = gui.add_checkbox(
                "Lesson pace", session.lesson_pace,
                hint="Give every phase of the schedule the same screen time (Table 1: "
                "iterations 0-1000 in 12 s); untick to learn at Iterations per frame instead "
                "(1000: the fastest run)",
            )
            self.speed = gui.add_slider(  # float-valued: see _whole
                "Iterations per frame", min=1.0, max=1000.0, step=1.0,
                initial_value=float(session.speed),
                hint="Learning iterations drawn per frame (50 frames/s) without Lesson pace",
            )
            self.progress = gui.add_progress_bar(0.0)
            self.learning_time = gui.add_slider(
                "Learning time", min=0.0, max=float(learning.iterations), step=1.0,
                initial_value=0.0,
                hint="Iteration of the recorded run to show (lattice, best unit, neighbourhood, "
                "phase, plot cursor); recorded log-spaced, nothing is learned again",
            )
            self.replay = gui.add_button(
                "Replay", hint="Play the recorded learning run from the Learning time on"
            )
            self.replay_speed = gui.add_dropdown(
                "Replay speed", tuple(SPEED_LABELS), initial_value="1x",
                hint="1x: 25 recorded frames a second (the early iterations are recorded densely)",
            )
            self.readouts = gui.add_markdown("")
            self.trajectory_info = gui.add_markdown("")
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
                    {"label": "iteration (log scale)"},
                    {"scale": "mm", "label": "QE (mm, log scale)"},
                    {"scale": "te", "side": 1, "label": "TE"},
                ),
                legend=NO_LIVE_LEGEND,
                aspect=1.4,
            )
            gui.add_markdown(
                "**QE**, quantisation error: mean distance from a path point to the tool tip of "
                "its best unit. **TE**, topographic error: share of path points whose best and "
                "second-best units are not lattice neighbours (0 = the lattice keeps the "
                "path's order)."
            )
            with gui.add_folder("Lattice and readout"):
                # whole numbers in float-valued widgets (see _whole)
                self.rows = gui.add_number(
                    "Rows", float(learning.rows), min=1.0, max=float(MAX_NEURONS), step=1.0,
                    hint=docs.get("rows"),
                )
                self.cols = gui.add_number(
                    "Cols", float(learning.cols), min=1.0, max=float(MAX_NEURONS), step=1.0,
                    hint=docs.get("cols"),
                )
                self.iterations = gui.add_number(
                    "Iterations", float(learning.iterations), min=1.0,
                    max=float(MAX_ITERATIONS), step=1.0, hint=docs.get("iterations"),
                )
                self.seed = gui.add_number(
                    "Seed", float(learning.seed), min=0.0, step=1.0, hint=docs.get("seed")
                )
                self.readout = gui.add_dropdown(
                    "Readout", READOUT_METHODS,
                    initial_value=config.readout.method,
                    hint=describe_text(),  # what each readout's docstring says
                )
                self.wrist = gui.add_checkbox(
                    "Wrist lattice", False,
                    hint="Also draw each neuron's wrist point: what competes for a path point",
                )
            with gui.add_folder("Options", expand_by_default=False):
                # every choice of LearningConfig (its Literal and bool fields); the hint is the
                # configuration's own docstring
                self.learning_options: dict[str, Any] = {}
                hints = typing.get_type_hints(LearningConfig)
                for f in dataclasses.fields(LearningConfig):
                    value = getattr(learning, f.name)
                    label = OPTION_LABELS.get(f.name, f.name.replace("_", " ").capitalize())
                    hint = f"{docs.get(f.name, '')} (learning.{f.name})"
                    if typing.get_origin(hints[f.name]) is Literal:
                        self.learning_options[f.name] = gui.add_dropdown(
                            label, typing.get_args(hints[f.name]), initial_value=value, hint=hint
                        )
                    elif hints[f.name] is bool:
                        self.learning_options[f.name] = gui.add_checkbox(label, value, hint=hint)
            with gui.add_folder("Schedule"):
                self.preset = gui.add_dropdown(
                    "Preset", (*PRESETS, "custom"), initial_value=self._preset_name(),
                    hint="paper: Table 1; fast: for live re-learning; unsuitable: the paper's "
                    "unsuitable parameters",
                )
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
                    self.add_row = gui.add_button("Add row", hint="Append a phase")
                    self.remove_row = gui.add_button("Remove row", hint="Drop the last phase")
            self._build_schedule_rows()
            self.tune = TunePanel(session, self)

        # -- Tracking -------------------------------------------------------------------------
        with self.tabs.add_tab("Tracking"):
            tracking = config.tracking
            self.track = gui.add_button(
                "Track", color="green",
                hint="Simulate the PD-controlled motors following the learned path",
            )
            self.play = gui.add_button("Play", hint="Play the tracking run (or pause it)")
            self.timeline = gui.add_slider(
                "Time (s)", min=0.0, max=tracking.duration_s + tracking.settle_s, step=0.01,
                initial_value=0.0, hint="Time of the tracking run to show",
            )
            self.play_speed = gui.add_dropdown(
                "Speed", tuple(SPEED_LABELS), initial_value="1x", hint="Playback speed"
            )
            self.loop = gui.add_checkbox("Loop", False, hint="Play again from the start")
            self.metrics = gui.add_markdown("")
            with gui.add_folder("Plots"):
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
                        axes=({"label": "t (s)"}, {"scale": "deg"}),
                        legend=NO_LIVE_LEGEND,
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
                    axes=({"label": "t (s)"}, {"scale": "mm"}),
                    legend=NO_LIVE_LEGEND,
                    aspect=2.0,
                )
            with gui.add_folder("Experiment"):
                self.duration = gui.add_number(
                    "Duration (s)", tracking.duration_s, min=0.01, max=600.0, step=0.1,
                    hint="Time to travel the path from start to end, s",
                )
                self.rate = gui.add_number(
                    "Control rate (Hz)", tracking.rate_hz, min=50.0, max=100_000.0, step=10.0,
                    hint="How often the PD controller runs, Hz",
                )
                self.settle = gui.add_number(
                    "Settle (s)", tracking.settle_s, min=0.0, max=60.0, step=0.1,
                    hint="Time simulated after the reference stops (overshoot, settling)",
                )
                self.profile = gui.add_dropdown(
                    "Profile", ("constant", "trapezoidal", "quintic"),
                    initial_value=tracking.profile,
                    hint="constant: the paper's constant tip speed; trapezoidal or quintic: a "
                    "smooth start and stop",
                )
                self.waypoint_timing = gui.add_dropdown(
                    "Waypoint timing", typing.get_args(WaypointTiming),
                    initial_value=tracking.waypoint_timing,
                    hint="sequence: one waypoint per equal time step, as the paper plays its "
                    "circle points (dense waypoints crawl, sparse ones jump); s: each waypoint "
                    "at its own place s along the path (gaps become smooth ramps)",
                )
                self.gravity = gui.add_checkbox(
                    "Gravity compensation", tracking.gravity_compensation,
                    hint="Add the model's gravity torque to the PD command",
                )
                self.feedforward = gui.add_checkbox(
                    "Velocity feed-forward", tracking.velocity_feedforward,
                    hint="Add the reference joint velocity to the command",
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
                # the units once, above: "Kp shoulder (N·m/rad)" would wrap inside its unit
                gui.add_markdown("Kp in N·m/rad, Kd in N·m·s/rad, at the joint")
                self.kp = [
                    gui.add_number(
                        f"Kp {name}", kp[j], min=0.0, step=1.0,
                        hint=f"Proportional gain of the {name} joint, N·m/rad",
                    )
                    for j, name in enumerate(chain.joint_names)
                ]
                self.kd = [
                    gui.add_number(
                        f"Kd {name}", kd[j], min=0.0, step=0.1,
                        hint=f"Derivative gain of the {name} joint, N·m·s/rad",
                    )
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
        self.clear_tracking()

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
                wrong = wrong_kind(state["last"], value)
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
        self._bind(self.rpy_start, lambda v: s.set_tool_rpy("start", tuple(v)), "Tool at start")
        self._bind(self.rpy_end, lambda v: s.set_tool_rpy("end", tuple(v)), "Tool at end")
        if self.tool_frame is not None:
            self._bind(self.tool_frame, s.set_tool_frame, "Tool frame")
        self._bind(self.mode_3d, s.set_mode_3d, "3D mode")
        self._bind(self.live, s.set_live_relearn, "Live re-learn")

        self._button(self.learn, s.learn, "Learn")
        self._button(self.pause, s.pause, "Pause")
        self._button(self.step, s.step, "Step")
        self._button(self.reset, s.reset, "Reset")
        self._bind(self.lesson, s.set_lesson_pace, "Lesson pace")
        self._bind(self.speed, lambda v: s.set_speed(_whole(v)), "Iterations per frame")
        self._bind(self.learning_time, lambda v: s.scrub_learning(_whole(v)), "Learning time")
        self._button(self.replay, s.toggle_replay, "Replay")
        self._bind(
            self.replay_speed, lambda v: s.set_replay_speed(SPEED_LABELS[v]), "Replay speed"
        )
        for label, handle in self.show.items():
            self._bind(handle, lambda v, label=label: s.set_shown(label, v), label)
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
                    step=0.01, hint="until (iteration the phase ends), N (neighbourhood size), "
                    "α (learning rate in (0, 1])",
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

    def show_orientation_inputs(self) -> None:
        """Show the path's orientation widgets the arm model learns from, the others hidden,
        and the tool's roll, pitch, yaw at the ends (the kept orientation's until one is set)."""
        inputs = self.s.path_model().orientation_inputs
        for name, handle in self.orientation_inputs.items():
            if handle.visible != (name in inputs):
                handle.visible = name in inputs
        rpy = self.s.tool_rpy_deg()
        if rpy is not None:
            for handle, angles in zip((self.rpy_start, self.rpy_end), rpy, strict=True):
                shown = tuple(round(float(a), 6) + 0.0 for a in angles)
                if handle.value != shown:
                    self._set(handle, shown)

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
                f"⚠ {len(unreachable)} path point(s) out of reach (dark-red squares): the arm "
                "gets as close as it can"
            )
        else:
            lines.append("Whole path within reach")
        if self.s.tool_rpy_deg() is not None and not self.s.config.path.has_orientation:
            lines.append("Tool orientation: the one it has on reaching the start from the home "
                         "pose, kept along the path (type or turn a handle to set it)")
        self.show_orientation_inputs()
        self.path_info.content = "  \n".join(lines)

    def show_phase(self, snap: Any) -> None:
        """The schedule phase in force at ``snap`` (the line under the status, and the schedule
        table's row in bold); sent only when it changes."""
        engine = self.s.engine
        phases = engine.schedule.phases if engine is not None else self.s.config.learning.schedule
        started = snap.iteration > 0
        index = engine.schedule.phase(max(snap.iteration - 1, 0)) if engine is not None else 0
        key = (phases, index, started)
        if key == self._phase_shown:
            return
        self._phase_shown = key
        name = "Table 1 " if tuple(phases) == PRESETS["paper"].phases else "Schedule "
        self.phase.content = f"**{name}{phase_text(phases, index, started)}**"
        rows = ["| phase | iterations | N | α |", "|---|---|---|---|"]
        first = 0
        for i, p in enumerate(phases):
            span = f"{first}-{p.until - 1}" if i < len(phases) - 1 else f"{first}-"
            cells = [str(i + 1), span, f"{p.radius:g}", f"{p.alpha:g}"]
            if i == index:
                cells = [f"**▶ {cells[0]}**", *(f"**{c}**" for c in cells[1:])]
            rows.append("| " + " | ".join(cells) + " |")
            first = p.until
        self.schedule_table.content = "\n".join(rows)

    def show_learning(self, snap: Any, streaming: bool = False) -> None:
        """Progress, readouts and the phase (while ``streaming``, at most every
        ``readout_interval_s``), the Learning time slider and the error plot with its cursor
        (at most every ``plot_interval_s``); the last iteration always."""
        s = self.s
        engine = s.engine
        total = engine.total if engine is not None else s.config.learning.iterations
        options = s.options
        now = time.perf_counter()
        last = snap.iteration >= total
        if not streaming or last or now - self._last_readout >= options.readout_interval_s:
            self._last_readout = now
            self.progress.value = float(min(100.0, 100.0 * snap.iteration / max(total, 1)))
            at = snap.metrics_iteration
            when = "" if at == snap.iteration else f" (at iteration {at})"
            self.readouts.content = (
                "| iteration | α | N | QE (mm) | TE |\n|---|---|---|---|---|\n"
                f"| {snap.iteration} / {total} | {_fmt(snap.alpha, 3)} | {_fmt(snap.radius, 3)} "
                f"| {_fmt(1000.0 * snap.quantisation_error)}{when} "
                f"| {_fmt(snap.topographic_error, 3)}{when} |"
            )
            if self.learning_time.max != float(total):
                self.learning_time.max = float(total)
                scales = dict(self.error_plot.scales)
                scales["x"] = {**scales["x"], "range": [0, float(total)]}
                self.error_plot.scales = scales
            self._set(self.learning_time, float(snap.iteration))
            self.show_phase(snap)
        if not streaming or last or now - self._last_plot >= options.plot_interval_s:
            self._last_plot = now
            timeline = s.timeline
            if timeline is not None and len(timeline):
                x, qe, te = timeline.errors()
                if s.shown_iteration is None:  # live: the recording so far and this point
                    keep = x < snap.metrics_iteration  # where its metrics were measured
                    x = np.append(x[keep], snap.metrics_iteration)
                    qe = np.append(qe[keep], snap.quantisation_error)
                    te = np.append(te[keep], snap.topographic_error)
                self.error_plot.data = with_cursor(
                    x, (1000.0 * qe, te), float(snap.iteration)
                )
        self.show_status()

    def show_trajectory_info(self, trajectory: Any) -> None:
        """How evenly the learned lattice covers the path (the paper's dense and sparse parts),
        or nothing before a trajectory is read out."""
        if trajectory is None:
            self.trajectory_info.content = ""
            return
        m = trajectory.metrics
        neurons = self.s.config.learning.rows * self.s.config.learning.cols
        lines = []
        if "waypoint_spacing_cv" in m:
            lines.append(
                f"Waypoint spacing: variation (CV) **{m['waypoint_spacing_cv']:.2f}**, largest "
                f"gap **{100 * m['waypoint_max_gap_s']:.1f} %** of the path"
            )
        if "dead_units" in m:
            lines.append(
                f"Dead units: **{m['dead_units']:.0f}** of {neurons} neurons win none of "
                f"{eval_samples_for(neurons)} evenly spaced path samples (a count that means "
                "something only with more samples than neurons, as here)"
            )
        if "neurons_within_1cm_fraction" in m:
            lines.append(
                f"Neurons within 1 cm of the path: **{100 * m['neurons_within_1cm_fraction']:.0f} "
                "%**"
            )
        self.trajectory_info.content = "  \n".join(lines)

    def show_tracking(self, result: Any, p_reference: np.ndarray) -> None:
        """Plots of reference vs actual per joint (each on its own range), the tip error, and
        the metrics in words with units."""
        t = np.asarray(result.t, dtype=float)
        stride = max(1, len(t) // self.s.options.plot_points)
        # rounded to 1e-6 deg: a joint that does not move plots as a flat line, not as noise
        q_ref_deg = np.round(np.degrees(np.asarray(result.q_ref)), 6)
        q_deg = np.round(np.degrees(np.asarray(result.q)), 6)
        names = self.s.chain.joint_names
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
        error_mm = 1000.0 * np.linalg.norm(np.asarray(result.p_tip) - p_reference, axis=1)
        self._track_data.append((t[::stride], (error_mm[::stride],)))
        self.error_plot_track.scales = {
            "x": x_scale, "mm": {"range": [0.0, max(1.05 * float(np.max(error_mm)), 1.0)]},
            "cursor": {"range": [0, 1]},
        }
        self._draw_track_plots(None)
        self.metrics.content = _metrics_table(result.metrics, KEY_METRICS)
        self.all_metrics.content = _metrics_table(result.metrics, tuple(result.metrics))
        self.show_gains(result.drive)
        self.timeline.max = float(t[-1])

    def _draw_track_plots(self, at: float | None) -> None:
        plots = [*self.joint_plots, self.error_plot_track]
        for plot, (t, curves) in zip(plots, self._track_data, strict=True):
            plot.data = with_cursor(t, curves, at)

    def clear_tracking(self) -> None:
        """No tracking run: empty plots and metrics that say so, the time back at 0."""
        self._track_data = []
        for plot, name in zip(self.joint_plots, self.s.chain.joint_names, strict=True):
            plot.title = f"{name} (deg): reference vs actual"
            plot.data = with_cursor(np.zeros(1), (np.zeros(1), np.zeros(1)), None)
        self.error_plot_track.data = with_cursor(np.zeros(1), (np.zeros(1),), None)
        self.metrics.content = (
            "*No tracking run for the learned path on screen: press **Track**.*"
        )
        self.all_metrics.content = ""
        self._set(self.timeline, 0.0)
        self.play.label = "Play"

    def mark_tracking_stale(self) -> None:
        """The tracking settings changed after the run on screen: say its numbers are old."""
        self.metrics.content = (
            "⚠ *These results are for the previous tracking settings: press **Track** again.*"
            "\n\n" + self.metrics.content
        )

    def show_time(self, t: float, streaming: bool = False) -> None:
        """The playback time on its slider and, as a cursor, on the tracking plots (while
        ``streaming``, at most every ``plot_interval_s``)."""
        self._set(self.timeline, float(t))
        now = time.perf_counter()
        if self._track_data and (
            not streaming or now - self._last_track_plot >= self.s.options.plot_interval_s
        ):
            self._last_track_plot = now
            self._draw_track_plots(float(t))

    def show_playing(self, playing: bool) -> None:
        self.play.label = "Pause" if playing else "Play"
        self.show_status()

    def show_replaying(self, replaying: bool) -> None:
        self.replay.label = "Stop replay" if replaying else "Replay"
        self.show_status()

    def show_recording(self, recording: bool) -> None:
        self.record.label = "Stop recording and download HTML" if recording else "Record scene"
