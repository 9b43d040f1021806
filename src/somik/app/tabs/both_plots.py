"""The Tracking tab's plots of a comparison's two tracking runs: each joint's reference and
actual of both runs overlaid (run 1 blue, run 2 orange, the references dashed) and both tips'
distance from their references, on one time axis (a shorter run ends early), with the playback
cursor. Shown in a folder of their own while both runs have a tracking run; the one-run plots
stand in for them otherwise."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..compare_scene import FIRST_COLOR, SECOND_COLOR, hex_color
from ..widgets import (
    CURSOR_SERIES,
    NO_LIVE_LEGEND,
    PLOT_PADDING,
    X_AXIS,
    Y_AXIS,
    with_cursor,
)

FIRST_HEX, SECOND_HEX = hex_color(FIRST_COLOR), hex_color(SECOND_COLOR)
"""The two runs' colours in the plots (those of their lattices and arms in the scene)."""

BOTH_Y_AXIS = {**Y_AXIS, "space": 24}
"""A y axis of these short plots: 24 px between labelled ticks (12 px labels, not touching),
so a joint's range reads off at least two labels (at 36 px a wrist's -25..45 deg got only 0)."""


def both_runs_series(what: str, unit: str, dashed_reference: bool) -> tuple[dict, ...]:
    """A plot's series of two runs: x, then per run its reference (dashed, when
    ``dashed_reference``) and its ``what``, then the time cursor."""
    runs = []
    for mark, color in (("①", FIRST_HEX), ("②", SECOND_HEX)):
        if dashed_reference:
            runs.append({"label": f"{mark} reference", "stroke": color, "width": 1,
                         "dash": (4.0, 3.0), "scale": unit})
        runs.append({"label": f"{mark} {what}", "stroke": color, "width": 2, "scale": unit})
    return ({"label": "t (s)"}, *runs, CURSOR_SERIES)


def joint_range_deg(*curves: np.ndarray, least_span: float = 2.0) -> list[float]:
    """A y range (deg) holding the curves with 5 % margins, at least ``least_span`` wide (a
    joint that does not move is a flat line in the middle, not on an arbitrary 0..100 axis)."""
    lo = float(min(np.nanmin(c) for c in curves))
    hi = float(max(np.nanmax(c) for c in curves))
    mid, half = (lo + hi) / 2, max((hi - lo) / 2 * 1.05, least_span / 2)
    return [mid - half, mid + half]


class BothPlots:
    """The folder of both runs' plots.

    Args:
        gui: Where the folder goes.
        joint_names: The arm's joints, one plot each.
    """

    def __init__(self, gui: Any, joint_names: Sequence[str]) -> None:
        self.joint_names = tuple(joint_names)
        self._data: list[tuple[np.ndarray, tuple[np.ndarray, ...]]] = []
        self.folder = gui.add_folder("Plots of both runs", visible=False)
        with self.folder:
            self.joint_plots = [gui.add_uplot(
                with_cursor(np.zeros(1), (np.zeros(1),) * 4, None),
                both_runs_series("actual", "deg", True),
                title=f"{name} (deg): both runs",
                scales={"x": {"time": False}, "deg": {"range": [-1.0, 1.0]},
                        "cursor": {"range": [0, 1]}},
                axes=({**X_AXIS, "label": "t (s)"}, {**BOTH_Y_AXIS, "scale": "deg"}),
                legend=NO_LIVE_LEGEND, padding=PLOT_PADDING, aspect=2.0,
            ) for name in self.joint_names]
            self.error_plot = gui.add_uplot(
                with_cursor(np.zeros(1), (np.zeros(1),) * 2, None),
                both_runs_series("tip distance", "mm", False),
                title="Tracking error of both runs: tip distance from the reference (mm)",
                scales={"x": {"time": False}, "mm": {"range": [0.0, 1.0]},
                        "cursor": {"range": [0, 1]}},
                axes=({**X_AXIS, "label": "t (s)"}, {**BOTH_Y_AXIS, "scale": "mm"}),
                legend=NO_LIVE_LEGEND, padding=PLOT_PADDING, aspect=2.0,
            )

    @property
    def shown(self) -> bool:
        """Whether both runs' plots are on screen (a pair of runs drawn, the folder visible)."""
        return bool(self._data)

    def show_runs(self, runs: Sequence[Any], names: tuple[str, str], points: int) -> None:
        """Draw two tracking runs (:class:`~somik.tracking.TrackingResult`), at most about
        ``points`` samples a curve, and show the folder."""
        t = np.union1d(*(np.asarray(r.t, dtype=float) for r in runs))
        t = t[::max(1, len(t) // points)]
        x_scale = {"time": False, "range": [0.0, float(t[-1])]}

        def on_t(r: Any, y: np.ndarray) -> np.ndarray:  # NaN after a shorter run's end
            return np.interp(t, np.asarray(r.t, dtype=float), y, right=np.nan)

        self._data = []
        for j, (plot, name) in enumerate(zip(self.joint_plots, self.joint_names, strict=True)):
            # rounded to 1e-6 deg: a joint that does not move plots as a flat line
            curves = tuple(on_t(r, np.round(np.degrees(np.asarray(q)[:, j]), 6))
                           for r in runs for q in (r.q_ref, r.q))
            self._data.append((t, curves))
            plot.scales = {"x": x_scale, "deg": {"range": joint_range_deg(*curves)},
                           "cursor": {"range": [0, 1]}}
            still = all(np.ptp(np.asarray(r.q_ref)[:, j]) < 1e-8 for r in runs)
            plot.title = (f"{name} (deg): does not move in either run" if still else
                          f"{name} (deg): ① {names[0]}, ② {names[1]}")
        errors = tuple(on_t(r, 1000.0 * np.linalg.norm(
            np.asarray(r.p_tip) - np.asarray(r.p_tip_ref), axis=1)) for r in runs)
        self._data.append((t, errors))
        self.error_plot.scales = {
            "x": x_scale, "mm": {"range": [0.0, max(1.05 * float(np.nanmax(errors)), 1.0)]},
            "cursor": {"range": [0, 1]},
        }
        self.folder.visible = True

    def draw(self, at: float | None) -> None:
        """The curves with the cursor at ``at`` s (None: no cursor)."""
        plots = [*self.joint_plots, self.error_plot]
        for plot, (t, curves) in zip(plots, self._data, strict=True):
            plot.data = with_cursor(t, curves, at)

    def hide(self) -> None:
        """No pair of runs: the folder goes (its curves dropped)."""
        if self._data:
            self._data = []
            self.folder.visible = False
