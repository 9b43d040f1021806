"""How a tab's widgets are bound, and the small formatting helpers the tabs share.

Every input widget is bound the same way (:meth:`Binder.bind`): its callback hands the new value
to a command; if that raises :class:`~somik.errors.SomikError`, the tab shows a notification with
the one-line message (what is wrong, what is valid) and the widget gets its last valid value
back, so nothing else is lost. Buttons (:meth:`Binder.button`) call an action and turn a
SomikError into a notification. Degrees appear only in the widgets; the experiment's state is in
radians.

No widget has an icon: viser reads each icon from a zip archive (about 0.1 s apiece), which
would make opening a tab take a second longer.
"""

from __future__ import annotations

import threading
import typing
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from somik.config import field_docs
from somik.errors import SomikError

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
PLOT_PADDING = (14, 16, 0, 4)
"""A plot's padding (top, right, bottom, left), px: room above the top tick's label (half of
it stands above the plot area) and right of the x axis' last label."""
Y_AXIS = {"size": 56, "space": 36}
"""A y axis: wide enough for a label like "-120.5" beside its tick, at least 36 px between
two ticks (a short plot gets fewer labels, none overlapping)."""
LOG_Y_AXIS = {"size": 56, "space": 48}
"""A log y axis: labelled only at the decades' 1, 2, 5 (or 1) where the labels would crowd
(uPlot labels a log tick only where the given spacing leaves room)."""
X_AXIS = {"space": 56}
"""An x axis: at least 56 px between two labelled ticks."""


class Binder:
    """Binds the widgets of one tab to its commands.

    Args:
        submit: Runs a tab's event later on the tab's event thread, in arrival order.
        gui_lock: Held while an event changes the session (re-entrant).
        notify: Shows a notification ``(title, text, error)`` in the tab.
    """

    def __init__(
        self, submit: Callable[[Callable[[], None]], None], gui_lock: threading.RLock,
        notify: Callable[..., None],
    ) -> None:
        self.submit = submit
        self.gui_lock = gui_lock
        self.notify = notify
        self._last: dict[int, dict[str, Any]] = {}

    def on_event(
        self, handle: Any, register: Callable[[Any], Any], run: Callable[[Any], None]
    ) -> None:
        """Call ``run(value)`` for each event of ``handle`` (``register``: its ``on_update``,
        ``on_click`` or ``on_upload``). An event from the tab goes on the tab's event thread
        with the value it carried, at once on the event loop, so the tab's events run one at a
        time in the order they arrived and a stale value never lands after a newer one. A value
        set on the server runs ``run`` at once on the setting thread."""

        async def from_tab(event: Any) -> None:
            if event.client_id is not None:
                value = handle.value  # this event's: nothing else ran since viser set it
                self.submit(lambda: run(value))

        def from_server(event: Any) -> None:
            if event.client_id is None:
                run(handle.value)

        register(from_tab)
        register(from_server)

    def bind(self, handle: Any, apply: Callable[[Any], None], title: str) -> Any:
        """On a new value: ``apply(value)``; on SomikError: notify and restore the last valid
        value (restoring fires this callback again with a value equal to the last: a no-op).
        Returns ``handle``."""
        state = {"last": handle.value}

        def callback(value: Any) -> None:
            if state.get("setting") or value == state["last"]:
                # the session showing its own state (``set``), possibly from a stream that
                # holds the state lock: return without taking ``gui_lock`` (lock order)
                return
            with self.gui_lock:
                if value == state["last"]:
                    return
                wrong = wrong_kind(state["last"], value)
                if wrong is not None:  # the same refusal as a value the configuration refuses
                    self.notify(f"{title}: not accepted", wrong, error=True)
                    handle.value = state["last"]
                    return
                try:
                    apply(value)
                except SomikError as exc:
                    self.notify(f"{title}: not accepted", str(exc), error=True)
                    handle.value = state["last"]
                else:
                    state["last"] = value

        self.on_event(handle, handle.on_update, callback)
        self._last[id(handle)] = state
        return handle

    def button(self, handle: Any, action: Callable[[], None], title: str) -> Any:
        """On a click: ``action()``; a SomikError becomes a notification. Returns ``handle``."""

        def callback(_: Any) -> None:
            with self.gui_lock:
                try:
                    action()
                except SomikError as exc:
                    self.notify(title, str(exc), error=True)

        self.on_event(handle, handle.on_click, callback)
        return handle

    def set(self, handle: Any, value: Any) -> None:
        """Show ``value`` in a bound widget (its callback sees the session already agrees). A
        widget that shows it already is left alone, and the callback this assignment fires is
        not taken for the user's: a value the tab sent meanwhile would otherwise be read back
        from the widget and applied out of its turn."""
        state = self._last.get(id(handle))
        if state is not None:
            state["last"] = value
        if _same(handle.value, value):
            return
        if state is None:
            handle.value = value
            return
        state["setting"] = True
        try:
            handle.value = value
        finally:
            state["setting"] = False

    def forget(self, handle: Any) -> None:
        """Drop a removed widget's last value."""
        self._last.pop(id(handle), None)


def _same(shown: Any, value: Any) -> bool:
    """Whether a widget showing ``shown`` shows ``value`` (a vector as a tuple or a list)."""
    if isinstance(shown, tuple | list) and isinstance(value, tuple | list):
        return tuple(shown) == tuple(value)
    return type(shown) is type(value) and shown == value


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


def whole(value: Any) -> Any:
    """A whole number typed into a widget, as an ``int``; anything else unchanged, for the
    configuration to refuse with a message that names the valid range.

    The integer widgets (Rows, Cols, Iterations, Seed, Iterations/frame) hold floats with step 1:
    viser converts a value with the type of the widget's value before any callback runs, and
    ``int(nan)`` or ``int(inf)`` would fail inside viser, dropping the value unannounced.
    """
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


MM_TENTHS = 4
"""Decimals of a length in m shown in a field: 0.1 mm."""
DEG_HUNDREDTHS = 2
"""Decimals of an angle in degrees shown in a field: 0.01 deg."""


def rounded(value: Any, digits: int) -> Any:
    """``value`` (a number or a tuple of them) rounded to ``digits`` decimals for a field, -0
    shown as 0 (a dragged handle's 1e-7 m off the plane is noise, not a number to read)."""
    if isinstance(value, tuple | list | np.ndarray):
        return tuple(round(float(v), digits) + 0.0 for v in value)
    return round(float(value), digits) + 0.0


def significant(value: float, digits: int = 4) -> float:
    """``value`` to ``digits`` significant digits, its whole-number digits kept (25426.03 ->
    25426, 237.037 -> 237.0, 0.0123456 -> 0.01235); -0 shown as 0."""
    value = float(value)
    if value == 0.0 or not np.isfinite(value):
        return value + 0.0
    decimals = max(0, digits - 1 - int(np.floor(np.log10(abs(value)))))
    return round(value, decimals) + 0.0


def shown_number(name: str, value: float) -> float:
    """A configuration field's number as its widget shows it, rounded to what matters: a
    length (a name ending ``_m``) to 0.1 mm (under 1 mm, to 2 significant digits: a tolerance
    of 0.05 mm stays 0.05 mm), an angle (``_deg``) to 0.01 deg, any other number to 4
    significant digits (a gain of 25426.03 N·m/rad reads 25426; 237.037 reads 237.0)."""
    if name.endswith("_m"):
        return rounded(value, MM_TENTHS) if abs(value) >= 1e-3 else significant(value, 2)
    if name.endswith("_deg"):
        return rounded(value, DEG_HUNDREDTHS)
    return significant(value)


def fmt(x: float, digits: int = 4) -> str:
    """``x`` to ``digits`` significant digits; "-" when it is not finite."""
    return f"{x:.{digits}g}" if np.isfinite(x) else "-"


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


UNIT_SUFFIXES = (("_m_per_rad", "m/rad"), ("_deg", "°"), ("_hz", "Hz"), ("_s", "s"),
                 ("_m", "m"))
"""Field-name endings that name a unit, and the unit shown in the label."""


def field_label(name: str) -> str:
    """A configuration field's name in words with its unit: ``settle_tolerance_m`` ->
    "Settle tolerance (m)"."""
    for suffix, unit in UNIT_SUFFIXES:
        if name.endswith(suffix):
            return f"{name[: -len(suffix)].replace('_', ' ').capitalize()} ({unit})"
    return name.replace("_", " ").capitalize()


class FieldForm:
    """Widgets made from the fields of a configuration section: a dropdown for a field with a
    fixed set of choices (Literal), a checkbox for a bool, a number for an int or float. The
    hint is the field's docstring (what ``--help`` says) and its place in the TOML file.

    Args:
        gui: Where the widgets go.
        binder: Binds them.
        cls: The section's dataclass.
        names: The fields to show, in order.
        values: The section as it is.
        apply: ``apply(name, value)`` changes one field (raises SomikError on a bad value).
        section: The TOML section's name (for the hints).
        labels: Labels other than :func:`field_label`'s.
    """

    def __init__(
        self, gui: Any, binder: Binder, cls: type, names: tuple[str, ...], values: Any,
        apply: Callable[[str, Any], None], section: str, labels: dict[str, str] | None = None,
    ) -> None:
        hints = typing.get_type_hints(cls)
        docs = field_docs(cls)
        labels = labels or {}
        self.binder = binder
        self.handles: dict[str, Any] = {}
        for name in names:
            kind, value = hints[name], getattr(values, name)
            label = labels.get(name, field_label(name))
            hint = f"{docs.get(name, '')} ({section}.{name})"
            if typing.get_origin(kind) is Literal:
                handle = gui.add_dropdown(label, typing.get_args(kind), initial_value=value,
                                          hint=hint)
            elif kind is bool:
                handle = gui.add_checkbox(label, value, hint=hint)
            elif kind is int:
                handle = gui.add_number(label, float(value), step=1.0, hint=hint)
            elif kind is float:
                handle = gui.add_number(label, shown_number(name, value),
                                        step=_step(float(value)), hint=hint)
            else:
                raise TypeError(f"no widget for {cls.__name__}.{name} of type {kind}")
            self.handles[name] = binder.bind(
                handle, lambda v, name=name: apply(name, whole(v)), label)

    def show(self, values: Any) -> None:
        """Show the fields of ``values`` (the section as it is now), each number rounded to
        what matters (:func:`shown_number`; the section keeps its own)."""
        for name, handle in self.handles.items():
            value = getattr(values, name)
            if isinstance(value, float):
                value = shown_number(name, value)
            elif isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            self.binder.set(handle, value)


def _step(value: float) -> float:
    """A number field's step: about a hundredth of its default's size, a power of ten."""
    if value == 0.0 or not np.isfinite(value):
        return 0.01
    return float(10.0 ** (np.floor(np.log10(abs(value))) - 2))
