"""Above the tabs: the status line, the schedule phase in force, Show and Legend."""

from __future__ import annotations

from typing import Any

from somik.config import Phase
from somik.experiment import Changed
from somik.schedule import PRESETS

from ..scene import SHOW_GROUPS
from ..view import ARM_WHILE_LEARNING, Shown
from ..widgets import Binder
from .controls import Controls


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


def schedule_table(phases: tuple[Phase, ...], index: int | None) -> str:
    """Markdown table of the schedule, the row in force (``index``) in bold."""
    rows = ["| phase | iterations | N | α |", "|---|---|---|---|"]
    first = 0
    for i, p in enumerate(phases):
        span = f"{first}-{p.until - 1}" if i < len(phases) - 1 else f"{first}-"
        cells = [str(i + 1), span, f"{p.radius:g}", f"{p.alpha:g}"]
        if i == index:
            cells = [f"**▶ {cells[0]}**", *(f"**{c}**" for c in cells[1:])]
        rows.append("| " + " | ".join(cells) + " |")
        first = p.until
    return "\n".join(rows)


def _mark(color: str, shape: str = "●") -> str:
    return f'<span style="color:{color};font-size:1.2em">{shape}</span>'


LEGEND = "\n".join((
    "- **Lattice**: one dot per neuron, at the tool tip its angles reach; hue along the "
    "lattice's columns (red to violet), brighter along its rows; thin lines join lattice "
    "neighbours",
    f"- {_mark('#ff0000')} red dot: the **best-matching unit** (BMU) of the last step",
    f"- {_mark('#ffc800', '▦')} yellow mesh: its **neighbourhood**, the neurons the step moved",
    f"- {_mark('#000000', '✦')} black star: the path point the neurons competed for (the "
    "sample X of eq. (7))",
    f"- {_mark('#aa5a00', '━')} brown lines: each neuron's move since the lattice drawn before "
    "(one step at a time under *Slow steps* and early at lesson pace)",
    f"- {_mark('#960000', '■')} dark-red squares: path points **out of reach**",
    f"- {_mark('#282828', '━')} black line: the straight path; {_mark('#fa8c00', '➜')} orange "
    "arrows: the principal axis at its ends (for an arm that learns its tool's orientation, "
    "the tool's z axis; turn a handle to turn it)",
    f"- {_mark('#000000', '◆')} black diamonds (solid, over the lattice's dots) joined by a "
    f"{_mark('#145adc', '━')} blue line: the learned **waypoints** (the readout's, in its "
    "order: the line is the reference Track follows; under the `waypoints` readout a neuron "
    "off the path is a waypoint too)",
    f"- {_mark('#3c963c', '◯')} green outline: the **workspace**, where the tool tip reaches "
    "in the arm plane: its outer edge, and near the shoulder its inner edge (in each direction "
    "from the shoulder, the nearest the tip comes; its spikes are the grid of joint angles it "
    "is sampled on, 25 per joint)",
    "- the solid arm: posed at the best unit while learning (Show > *Arm while learning*: "
    "hidden), at the real pose while a tracking run plays",
    f"- {_mark('#5a96ff', '▮')} translucent blue arm: the **ghost**, the reference pose at "
    "the playback time",
    f"- {_mark('#ff00aa', '━')} thick magenta line: the **trail** of the real tool tip; "
    f"{_mark('#787878', '━')} grey line: the reference tip's path",
    "- the axis gizmos at the path's ends are the **handles**: drag them to move the path",
))
"""What each colour and marker of the 3D view means (the colours of somik.app.scene)."""


PRESENTATION_CSS = (
    "<style>:root{--mantine-font-size-xs:15px;--mantine-font-size-sm:18px;"
    "--mantine-font-size-md:20px;--mantine-font-size-lg:22px}"
    ".u-legend,.u-title{font-size:16px!important}"
    # a slider's number box is 3 rem wide (viser): at 18 px it would cut "20000" to "2000("
    ".mantine-Slider-root+.mantine-NumberInput-root{width:4.6em!important}"
    # a laptop's 768 px: one step smaller, so the readouts stay above the fold
    "@media (max-height:900px){:root{--mantine-font-size-xs:14px;"
    "--mantine-font-size-sm:16px;--mantine-font-size-md:18px;--mantine-font-size-lg:20px}}"
    "</style>"
)
"""Presentation mode's text sizes (Mantine's font-size variables, the plots' titles; one step
smaller on a screen under 900 px high) and the sliders' number boxes wide enough for their
values."""
CONTROL_WIDTH_PX = 384.0
"""The panel's width outside presentation mode, px (viser's "large" control width: 24 em)."""


class TopPanel:
    """The status line, the phase line, Show (a checkbox per part of the 3D view) and Legend."""

    def __init__(self, gui: Any, binder: Binder, ctl: Controls) -> None:
        self.ctl = ctl
        self.gui = gui
        self.binder = binder
        self.status = gui.add_markdown("**somik**: ready")
        self.style = gui.add_html("")
        """Presentation mode's larger text (a style sheet; empty otherwise)."""
        self.presenting = binder.bind(gui.add_checkbox(
            "Presentation mode", ctl.view.presenting,
            hint="For a projector: the camera head-on on the arm plane, the arm and path "
            "filling most of the view, larger text and plots (or open the page as "
            "?websocket=ws://HOST:PORT/present)",
        ), ctl.set_presenting, "Presentation mode")
        self.phase = gui.add_markdown("")
        self._phase_shown: tuple[Any, ...] | None = None
        with gui.add_folder("Show", expand_by_default=False):
            self.show_groups = {
                label: binder.bind(
                    gui.add_checkbox(label, ctl.view.shown[label],
                                     hint=f"Show or hide the {label.lower()} in the 3D view"),
                    lambda v, label=label: ctl.set_shown(label, v), label,
                )
                for label in SHOW_GROUPS
            }
            self.arm_while_learning = binder.bind(
                gui.add_dropdown(
                    "Arm while learning", tuple(ARM_WHILE_LEARNING),
                    initial_value=ctl.view.arm_while_learning,
                    hint="; ".join(f"{k}: {v}" for k, v in ARM_WHILE_LEARNING.items()),
                ), ctl.set_arm_while_learning, "Arm while learning")
        with gui.add_folder("Legend", expand_by_default=False):
            gui.add_markdown(LEGEND)

    def show_presenting(self, on: bool) -> None:
        """Larger text and a wider panel (presentation mode), or the defaults."""
        self.style.content = PRESENTATION_CSS if on else ""
        if self.presenting.value != on:
            self.binder.set(self.presenting, on)
        width = self.ctl.options.presentation_panel_px if on else CONTROL_WIDTH_PX
        self.gui.main_panel.set_width(width)

    def show_status(self, status: str) -> None:
        content = f"**somik**: {status}"
        if self.status.content != content:
            self.status.content = content

    def show_phase(self, iteration: int) -> str | None:
        """The schedule phase in force at ``iteration`` (the line under the status); returns
        the schedule table with that row in bold when it changed, else None."""
        engine = self.ctl.exp.engine
        phases = engine.schedule.phases if engine is not None else (
            self.ctl.exp.config.learning.schedule)
        started = iteration > 0
        index = engine.schedule.phase(max(iteration - 1, 0)) if engine is not None else 0
        key = (tuple(phases), index, started)
        if key == self._phase_shown:
            return None
        self._phase_shown = key
        name = "Table 1 " if tuple(phases) == PRESETS["paper"].phases else "Schedule "
        self.phase.content = f"**{name}{phase_text(phases, index, started)}**"
        return schedule_table(tuple(phases), index)

    def show(self, changed: Changed, shown: Shown, streaming: bool) -> None:
        """Nothing of its own to show again (the learning tab asks for the phase)."""
