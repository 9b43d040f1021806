"""The learning schedule: neighbourhood N(t) and learning rate alpha(t) per iteration, and the
named presets.

A schedule is a tuple of :class:`~somik.config.Phase` rows ``(until, radius, alpha)``, Table 1 of
the paper by default. Iteration ``t`` (0-based) uses the first phase with ``t < until``; an
iteration beyond the last ``until`` keeps using the last phase (Table 1's last row reads
"10^4 ~": from 10^4 on, for as long as learning runs). What the number N(t) measures on the
lattice is ``learning.neighbourhood_n`` (default ``width``: the neurons within N/2 of the
best-matching unit move, so Table 1's rows 20, 16, 11, 7, 3, 0 each move a different
neighbourhood on the paper's 10 x 10 lattice; docs/algorithm.md compares the readings).

A preset (:data:`PRESETS`, :class:`Preset`) is a schedule together with the learning options it
is meant with (the order the path samples are presented in) and its run length; the CLI
(``--schedule NAME``) and the GUI both apply one by :func:`apply_preset`. Their N are widths (the
default reading):

- ``paper``: Table 1 exactly, 2x10^4 iterations, path samples drawn uniformly at random (from
  every direction).
- ``fast``: a compressed schedule of 2000 iterations, for re-learning live while a point is
  dragged: 9 x 9, 5 x 5 and 3 x 3 blocks (N = 8, 4, 2), then the best-matching unit alone with a
  decaying learning rate.
- ``unsuitable``: the paper's "unsuitable parameters" (section 3.2) and the cause it gives for
  their failure, "output data tends to deflect to first output position when neuron value
  increases from one direction only": the path samples are presented in one direction only
  (``sampling = cycle``: 100 evenly spaced samples from the start to the end, again and again),
  with a neighbourhood that never narrows below the 3 x 3 block (N = 2) and a learning rate that
  never decays (0.9). Each sample drags the block that won the previous one a little further
  along, and every new pass starts again at the start, so the neurons pile up where the passes
  begin: the waypoints lie on the path but with a dense part at the start and sparse parts
  after. Played to the PD loop as the paper does (one waypoint per equal time step,
  ``tracking.waypoint_timing = sequence``), the arm crawls through the dense part and jumps
  across the sparse ones. With the samples in random order the same rows spread far more
  evenly: making the directions uniform avoids the deflection, as the paper says
  (docs/algorithm.md has the figures, ``somik bench --only schedule`` measures them).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np

from somik.config import (
    MAX_CONFIG_BYTES,
    TABLE_1,
    LearningConfig,
    Phase,
    Sampling,
    check_path_name,
    check_schedule,
    decode_text,
    parse_toml,
    read_user_file,
    renamed_keys,
)
from somik.errors import ConfigError, ScheduleError


@dataclass(frozen=True)
class Preset:
    """A named learning set-up: schedule rows, the sample order they are meant with, run length.

    Attributes:
        phases: the schedule rows ``(until, N, alpha)``; the last ``until`` is the run length.
        sampling: ``learning.sampling`` (random: uniformly drawn path samples; cycle: evenly
            spaced samples presented from start to end, again and again).
        cycle_samples: ``learning.cycle_samples`` (samples per pass when sampling = cycle).
    """

    phases: tuple[Phase, ...]
    sampling: Sampling = "random"
    cycle_samples: int = 100

    @property
    def iterations(self) -> int:
        """The run length the preset is meant for (its last ``until``)."""
        return self.phases[-1].until


PRESETS: dict[str, Preset] = {
    "paper": Preset(TABLE_1),
    "fast": Preset((
        Phase(100, 8, 0.5),
        Phase(300, 4, 0.3),
        Phase(700, 2, 0.25),
        Phase(1_200, 0, 0.2),
        Phase(1_600, 0, 0.1),
        Phase(2_000, 0, 0.04),
    )),
    "unsuitable": Preset((Phase(20_000, 2, 0.9),), sampling="cycle", cycle_samples=100),
}
"""Named presets (see the module docstring)."""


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

    def phase(self, t: int) -> int:
        """Index (0-based) of the phase in force at iteration ``t`` (``t >= 0``)."""
        if isinstance(t, bool) or not isinstance(t, int | np.integer) or t < 0:
            raise ScheduleError(f"schedule iteration must be an integer >= 0, got {t!r}")
        return int(self._phase_index(np.array([t]))[0])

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


def preset(name: str) -> Preset:
    """The named preset (``paper``, ``fast``, ``unsuitable``)."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ScheduleError(
            f"unknown schedule preset {name!r}; presets are {_preset_list()}"
        ) from None


def apply_preset(learning: LearningConfig, name: str) -> LearningConfig:
    """``learning`` with preset ``name``'s schedule, run length and sample order (the lattice,
    seed and neighbourhood options kept). The one way the CLI and the GUI apply a preset."""
    p = preset(name)
    return dataclasses.replace(
        learning, schedule=p.phases, iterations=p.iterations, sampling=p.sampling,
        cycle_samples=p.cycle_samples,
    )


def with_schedule(
    learning: LearningConfig, preset_or_path: str | os.PathLike[str]
) -> LearningConfig:
    """``learning`` with a preset applied (:func:`apply_preset`) or with the rows of a schedule
    TOML file (:func:`load_schedule`) and their run length (the last ``until``)."""
    if os.fspath(preset_or_path) in PRESETS:
        return apply_preset(learning, os.fspath(preset_or_path))
    phases = load_schedule(preset_or_path)
    return dataclasses.replace(learning, schedule=phases, iterations=phases[-1].until)


def preset_name(learning: LearningConfig) -> str:
    """The name of the preset ``learning`` follows (schedule and sample order; any run length),
    or ``custom``."""
    for name, p in PRESETS.items():
        same_order = learning.sampling == p.sampling and (
            p.sampling == "random" or learning.cycle_samples == p.cycle_samples
        )
        if learning.schedule == p.phases and same_order:
            return name
    return "custom"


def _rows_from_toml(where: str, rows: object) -> tuple[Phase, ...]:
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise ScheduleError(f"{where}: schedule must be an array of tables [[schedule]]")
    phases = []
    for k, row in enumerate(rows, start=1):
        row = renamed_keys(Phase, row, f"{where}: schedule row {k}")  # N, or the old radius
        keys = set(row)
        if keys != {"until", "radius", "alpha"}:
            missing = sorted({"until", "N", "alpha"} - {"N" if x == "radius" else x for x in keys})
            unknown = sorted(keys - {"until", "radius", "alpha"})
            what = f"missing {', '.join(missing)}" if missing else f"unknown {', '.join(unknown)}"
            raise ScheduleError(
                f"{where}: schedule row {k} has {what}; each row needs until, N, alpha"
            )
        try:
            phases.append(Phase(row["until"], row["radius"], row["alpha"]))
        except ConfigError as exc:
            raise ScheduleError(f"{where}: schedule row {k}: {exc}") from None
    return check_schedule(tuple(phases))


def load_schedule(preset_or_path: str | os.PathLike[str]) -> tuple[Phase, ...]:
    """A preset's phases (its schedule rows only: :func:`apply_preset` applies a whole preset),
    or the phases of a TOML file.

    The file holds ``[[schedule]]`` tables (or ``[[learning.schedule]]``, as in a whole somik
    config), each with ``until``, ``N`` and ``alpha`` (an old file's ``radius`` is read as N).
    """
    text = os.fspath(preset_or_path)
    if text in PRESETS:
        return PRESETS[text].phases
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
