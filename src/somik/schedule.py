"""The learning schedule: neighbourhood radius N(t) and learning rate alpha(t) per iteration.

A schedule is a tuple of :class:`~somik.config.Phase` rows ``(until, radius, alpha)``, Table 1 of
the paper by default. Iteration ``t`` (0-based) uses the first phase with ``t < until``; an
iteration beyond the last ``until`` keeps using the last phase (Table 1's last row reads
"10^4 ~": from 10^4 on, for as long as learning runs).

Presets (:data:`PRESETS`), their N read as a radius (the default ``learning.neighbourhood_n``;
read as widths the same neighbourhoods are twice the numbers):

- ``paper``: Table 1 exactly, meant for 2x10^4 iterations.
- ``fast``: a compressed schedule of 2000 iterations, for re-learning live while a point is
  dragged: 9 x 9, 5 x 5 and 3 x 3 blocks (radius 4, 2, 1), then the BMU alone with a decaying
  learning rate. On the paper's scenario (seeds 0-9, medians) its quantisation error (4.1 mm)
  and lookup tip error p95 (7.7 mm) are *lower* than the paper schedule's (4.9 mm, 10.6 mm)
  with a tenth of the iterations, and it leaves 10 dead units against 34.
- ``unsuitable``: the paper's "unsuitable parameters" (section 3.2): the neighbourhood never
  narrows below the 3 x 3 block (radius 1) and the learning rate never decays (0.9), so every
  sample drags a block of neurons most of the way to itself and the lattice ends bunched around
  the last samples drawn. The neurons lie on the path, but with dense and sparse parts: 2.5
  times the paper schedule's waypoint-spacing variation (CV 1.94 against 0.76), 2.6 times its
  largest gap and 2.4 times its quantisation error (seeds 0-9, medians), and rapid changes in
  the angles between neighbouring waypoints. A teaching example of why the schedule matters.
"""

from __future__ import annotations

import os

import numpy as np

from somik.config import (
    MAX_CONFIG_BYTES,
    TABLE_1,
    Phase,
    check_path_name,
    check_schedule,
    decode_text,
    parse_toml,
    read_user_file,
)
from somik.errors import ConfigError, ScheduleError

PRESETS: dict[str, tuple[Phase, ...]] = {
    "paper": TABLE_1,
    "fast": (
        Phase(100, 4, 0.5),
        Phase(300, 2, 0.3),
        Phase(700, 1, 0.25),
        Phase(1_200, 0, 0.2),
        Phase(1_600, 0, 0.1),
        Phase(2_000, 0, 0.04),
    ),
    "unsuitable": (Phase(20_000, 1, 0.9),),
}
"""Named schedules; each preset's last ``until`` is the run length it is meant for."""


def _preset_list() -> str:
    return ", ".join(PRESETS)


class Schedule:
    """A validated schedule of phases; looks up ``(radius, alpha)`` per iteration.

    Args:
        phases: rows ``(until, radius, alpha)``, ``until`` strictly increasing.
    """

    def __init__(self, phases: tuple[Phase, ...]) -> None:
        phases = tuple(phases)
        for row in phases:
            if not isinstance(row, Phase):
                raise ScheduleError(
                    f"schedule rows must be Phase(until, radius, alpha), got {row!r}"
                )
        self.phases: tuple[Phase, ...] = check_schedule(phases)
        self._until = np.array([p.until for p in self.phases], dtype=np.int64)
        self._radius = np.array([p.radius for p in self.phases], dtype=float)
        self._alpha = np.array([p.alpha for p in self.phases], dtype=float)

    @property
    def length(self) -> int:
        """The last phase's ``until``: the run length the schedule is written for."""
        return int(self._until[-1])

    def _phase_index(self, t: np.ndarray) -> np.ndarray:
        # first phase with t < until; beyond the last until, the last phase
        return np.minimum(np.searchsorted(self._until, t, side="right"), len(self.phases) - 1)

    def at(self, t: int) -> tuple[float, float]:
        """``(radius, alpha)`` of iteration ``t`` (0-based, ``t >= 0``)."""
        if isinstance(t, bool) or not isinstance(t, int | np.integer) or t < 0:
            raise ScheduleError(f"schedule iteration must be an integer >= 0, got {t!r}")
        i = int(self._phase_index(np.array([t]))[0])
        return float(self._radius[i]), float(self._alpha[i])

    def tables(self, total: int, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``radius (total - start,)`` and ``alpha (total - start,)`` of iterations
        ``start .. total-1`` (default: the whole run from iteration 0)."""
        for name, value in (("length", total), ("start", start)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise ScheduleError(f"schedule {name} must be an integer >= 0, got {value!r}")
        if start > total:
            raise ScheduleError(f"schedule start {start} is beyond the length {total}")
        i = self._phase_index(np.arange(int(start), int(total)))
        return self._radius[i], self._alpha[i]

    def __repr__(self) -> str:
        rows = ", ".join(f"({p.until}, {p.radius:g}, {p.alpha:g})" for p in self.phases)
        return f"Schedule([{rows}])"


def preset(name: str) -> tuple[Phase, ...]:
    """The phases of a named preset (``paper``, ``fast``, ``unsuitable``)."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ScheduleError(
            f"unknown schedule preset {name!r}; presets are {_preset_list()}"
        ) from None


def _rows_from_toml(where: str, rows: object) -> tuple[Phase, ...]:
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise ScheduleError(f"{where}: schedule must be an array of tables [[schedule]]")
    phases = []
    for k, row in enumerate(rows, start=1):
        keys = set(row)
        if keys != {"until", "radius", "alpha"}:
            missing = sorted({"until", "radius", "alpha"} - keys)
            unknown = sorted(keys - {"until", "radius", "alpha"})
            what = f"missing {', '.join(missing)}" if missing else f"unknown {', '.join(unknown)}"
            raise ScheduleError(
                f"{where}: schedule row {k} has {what}; each row needs until, radius, alpha"
            )
        try:
            phases.append(Phase(row["until"], row["radius"], row["alpha"]))
        except ConfigError as exc:
            raise ScheduleError(f"{where}: schedule row {k}: {exc}") from None
    return check_schedule(tuple(phases))


def load_schedule(preset_or_path: str | os.PathLike[str]) -> tuple[Phase, ...]:
    """A preset's phases, or the phases of a TOML file.

    The file holds ``[[schedule]]`` tables (or ``[[learning.schedule]]``, as in a whole somik
    config), each with ``until``, ``radius`` and ``alpha``.
    """
    text = os.fspath(preset_or_path)
    if text in PRESETS:
        return PRESETS[text]
    p = check_path_name(text, "schedule", ScheduleError)
    if not p.is_file():
        raise ScheduleError(
            f"schedule {text!r} is neither a preset ({_preset_list()}) nor a TOML file"
        )
    raw = read_user_file(
        p, what="schedule", kind="a TOML file", limit=MAX_CONFIG_BYTES, error=ScheduleError
    )
    what = f"schedule file {p}"
    data = parse_toml(decode_text(raw, what, ScheduleError), what, ScheduleError)
    if "schedule" in data:
        return _rows_from_toml(str(p), data["schedule"])
    learning = data.get("learning")
    if isinstance(learning, dict) and "schedule" in learning:
        return _rows_from_toml(str(p), learning["schedule"])
    raise ScheduleError(
        f"schedule file {p} has no [[schedule]] or [[learning.schedule]] tables; "
        f"give a TOML file with them or a preset ({_preset_list()})"
    )
