"""Two experiments side by side: a configuration and a second one learned from the same seed.

The second configuration (:class:`Second`) is the first with something else: a schedule preset
(``unsuitable``), the learning, readout, tracking and motors of a somik TOML file, or a few
settings (``seed=1``, ``readout=lookup``, ``kp=40 40 20 10``), or a preset or file with settings
after it, comma-separated (``unsuitable,samples=50``). The arm and the path are always the
first's, and so is the seed unless a setting names another: the two lattices start from the
same random angles and draw the same path samples, so what differs is what was asked.

A :class:`Comparison` holds the two :class:`~somik.experiment.Experiment` s. The first is
driven as any experiment is (the app's widgets, or :meth:`Comparison.run`); :meth:`follow`
brings the second in step with it: its configuration derived again from the first's, a new
lattice when the first started one, learned to the same iteration, read out where the first
is, re-learned where the first was. :func:`rows` sets the two runs' metrics side by side by
the metric registry (:mod:`somik.metrics`: labels, units, which value is the better), and
:func:`side_by_side` prints them. No viser, no printing.
"""

from __future__ import annotations

import dataclasses
import os
import re
import time
import typing
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from somik.config import (
    MAX_CONFIG_BYTES,
    LearningConfig,
    ReadoutConfig,
    SomikConfig,
    TrackingConfig,
    config_from_dict,
    decode_text,
    dumps_config,
    parse_toml,
    read_user_file,
)
from somik.errors import ConfigError
from somik.experiment import Changed, Experiment
from somik.metrics import Metric, metric, view
from somik.schedule import PRESETS, apply_preset, preset_name

SECTIONS: dict[str, type] = {
    "learning": LearningConfig, "readout": ReadoutConfig, "tracking": TrackingConfig,
}
"""The sections whose fields a setting of :class:`Second` may change (by field name)."""

ALIASES: dict[str, tuple[str, str]] = {"readout": ("readout", "method")}
"""Settings not named after their field."""

NOT_SETTINGS = ("schedule",)
"""Fields a setting cannot change (a schedule is a preset's or a file's)."""


def _setting_fields() -> dict[str, tuple[str, str, Any]]:
    """Setting name -> (section, field, type) of every field a setting may change."""
    out: dict[str, tuple[str, str, Any]] = {}
    for section, cls in SECTIONS.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.name not in NOT_SETTINGS:
                out[f.name] = (section, f.name, hints[f.name])
    for alias, (section, name) in ALIASES.items():
        out[alias] = (section, name, typing.get_type_hints(SECTIONS[section])[name])
    return out


def valid_words() -> str:
    """What the second configuration may be, in words (an error message's second half)."""
    return (f"a schedule preset ({', '.join(PRESETS)}), a somik TOML file, or settings such as "
            "seed=1, readout=lookup or kp=40 40 20 10 (fields of [learning], [readout] and "
            "[tracking]), a preset or file first, comma-separated")


def _value(name: str, text: str, tp: Any) -> Any:
    """``text`` read as a value of type ``tp`` (the field's), or a one-line ConfigError."""
    text = text.strip()
    origin = typing.get_origin(tp)
    try:
        if tp is bool:
            if text.lower() not in ("true", "false", "on", "off", "yes", "no"):
                raise ValueError
            return text.lower() in ("true", "on", "yes")
        if tp is int:
            return int(text)
        if tp is float:
            return float(text)
        if origin is Literal or tp is str:
            return text
        if origin is tuple:
            return tuple(float(v) for v in text.replace(";", " ").split())
    except ValueError:
        pass
    wanted = ("true or false" if tp is bool else "a whole number" if tp is int
              else "a number" if tp is float else "numbers separated by spaces")
    raise ConfigError(f"compare setting {name}={text!r}: {name} is {wanted}")


@dataclass(frozen=True)
class Second:
    """How the second configuration differs from the first (see the module's docstring)."""

    text: str = "unsuitable"
    """As given (``unsuitable``, ``run.toml``, ``seed=1``)."""
    preset: str | None = "unsuitable"
    """A schedule preset applied to the first's learning, or None."""
    loaded: SomikConfig | None = None
    """A configuration file's: its learning, readout, tracking and motors are the second's."""
    settings: tuple[tuple[str, str, Any], ...] = ()
    """(section, field, value) set on top."""
    name: str | None = None
    """The second run's label (None: its schedule's name, :meth:`names`)."""

    @classmethod
    def parse(cls, text: str, read: Callable[[Path], SomikConfig] | None = None) -> Second:
        """Read ``text`` (see the module's docstring); a file is read by ``read``.

        Raises:
            ConfigError: one line saying what is valid.
        """
        items = [item.strip() for item in str(text).split(",")]
        if not items or not items[0]:
            raise ConfigError(f"compare with what? Give {valid_words()}; got {text!r}")
        preset, loaded = None, None
        first = items[0]
        if "=" not in first:
            items = items[1:]
            if first in PRESETS:
                preset = first
            elif first.endswith(".toml") or os.path.isfile(first):
                if not os.path.isfile(first):
                    raise ConfigError(f"compare file {first!r} does not exist; give "
                                      f"{valid_words()}")
                loaded = (read or load_second)(Path(first))
            else:
                raise ConfigError(f"cannot compare with {first!r}: give {valid_words()}")
        fields = _setting_fields()
        settings = []
        for item in items:
            name, eq, value = item.partition("=")
            name = name.strip().replace("-", "_")
            if not eq or name not in fields:
                raise ConfigError(f"cannot compare with {item!r}: give {valid_words()}")
            section, field, tp = fields[name]
            settings.append((section, field, _value(name, value, tp)))
        second = cls(str(text), preset, loaded, tuple(settings))
        second.config(SomikConfig())  # a value a section refuses: refused now, in one line
        return second

    @classmethod
    def of_file(cls, name: str, content: bytes) -> Second:
        """The second configuration of an uploaded TOML file (its text, UTF-8): a comparison's
        second run (:meth:`of_pair`), or a configuration's learning, readout, tracking and
        motors."""
        text, what = upload_text(name, content)
        pair = loads_pair(text, what)
        return cls(name, None, loads_second(text, what)) if pair is None else \
            cls.of_pair(name, *pair)

    @classmethod
    def of_pair(cls, name: str, first: SomikConfig, second: SomikConfig) -> Second:
        """The second run of a comparison's two configurations (:func:`loads_pair`): the
        second's learning, readout, tracking and motors, and its own seed where it differs from
        the first's."""
        seed = second.learning.seed
        settings = () if seed == first.learning.seed else (("learning", "seed", seed),)
        return cls(name, None, second, settings)

    @classmethod
    def of_learning(cls, name: str, learning: LearningConfig,
                    fields: tuple[str, ...]) -> Second:
        """The first with ``learning``'s ``fields`` (a tuned schedule's ``schedule``,
        ``iterations`` and lattice choices), labelled ``name``."""
        return cls(name, None, None, tuple(("learning", f, getattr(learning, f))
                                           for f in fields), name)

    def config(self, first: SomikConfig) -> SomikConfig:
        """The second configuration of ``first``: its arm and path, its seed unless a setting
        names one."""
        config = first
        if self.loaded is not None:
            config = replace(first, learning=replace(self.loaded.learning,
                                                     seed=first.learning.seed),
                             readout=self.loaded.readout, tracking=self.loaded.tracking,
                             motors=self.loaded.motors)
        if self.preset is not None:
            config = replace(config, learning=apply_preset(config.learning, self.preset))
        changes: dict[str, dict[str, Any]] = {}
        for section, field, value in self.settings:
            changes.setdefault(section, {})[field] = value
        return replace(config, **{section: replace(getattr(config, section), **fields)
                                  for section, fields in changes.items()})

    def names(self, first: SomikConfig) -> tuple[str, str]:
        """The two runs' labels: each one's schedule name (:func:`~somik.schedule.preset_name`;
        the second's :attr:`name` if it has one), the second's with what it was given where the
        two would read the same."""
        a = preset_name(first.learning)
        b = self.name or preset_name(self.config(first).learning)
        return (a, b) if a != b else (a, f"{b} ({self.text})")


PAIR = ("first", "second")
"""The tables of a file holding both configurations of a comparison (:func:`dumps_comparison`)."""


def dumps_comparison(first: SomikConfig, second: SomikConfig, names: tuple[str, str]) -> str:
    """Both configurations of a comparison as one TOML text: each a whole somik configuration
    under ``[first.*]`` and ``[second.*]`` (``[first.learning]``, ...), the runs' names in a
    comment. ``somik learn --config``, ``somik track --config`` and the app's Load config read
    both (:func:`loads_pair`); ``--compare`` and Load second config read its ``[second]``
    (:func:`loads_second`)."""
    parts = [f"# two runs of a comparison: first {names[0]!r}, second {names[1]!r}\n"]
    for table, config in zip(PAIR, (first, second), strict=True):
        text = dumps_config(config)
        parts.append(re.sub(r"^\[(\[?)", rf"[\1{table}.", text, flags=re.MULTILINE))
    return "\n".join(parts)


def _pair_data(data: dict[str, Any], what: str) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """The ``[first]`` and ``[second]`` tables of a parsed TOML text, or None when it holds
    neither (a whole somik configuration); a file with one of them and not the other, or with
    other tables beside them, is a one-line ConfigError."""
    tables = [k for k in PAIR if k in data]
    if not tables:
        return None
    others = sorted(set(data) - set(PAIR))
    if len(tables) < 2 or others or not all(isinstance(data[k], dict) for k in PAIR):
        found = ", ".join(f"[{k}]" for k in [*tables, *others])
        raise ConfigError(f"{what} is not a two-run file: it needs [first] and [second] tables "
                          f"and nothing else (as Compare's Download both configs writes), "
                          f"found {found}")
    return data["first"], data["second"]


def _config_of(data: dict[str, Any], what: str) -> SomikConfig:
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{what}: {exc}") from None


def _pair_of(data: dict[str, Any], what: str) -> tuple[SomikConfig, SomikConfig] | None:
    pair = _pair_data(data, what)
    if pair is None:
        return None
    shared = {k: v for k, v in pair[0].items() if k in ("robot", "path")}
    pair = (pair[0], {**shared, **pair[1]})  # the second's arm and path: the first's if unsaid
    first, second = (_config_of(d, f"{what} [{k}]") for d, k in zip(pair, PAIR, strict=True))
    for section in ("robot", "path"):
        if getattr(first, section) != getattr(second, section):
            raise ConfigError(f"{what}: [second.{section}] differs from [first.{section}]; "
                              f"both runs of a comparison are on the first's {section} "
                              f"(drop [second.{section}] or make it the same)")
    return first, second


def loads_pair(text: str, what: str = "the config") -> tuple[SomikConfig, SomikConfig] | None:
    """Both configurations of a comparison's TOML text (:func:`dumps_comparison`), or None when
    the text is one somik configuration. The second stands on the first's arm and path (a
    ``[second.robot]`` or ``[second.path]`` left out is the first's); a file whose second
    differs there, or that lacks a table, is a one-line ConfigError."""
    return _pair_of(parse_toml(text, what), what)


def upload_text(name: str, content: bytes) -> tuple[str, str]:
    """An uploaded configuration's text (at most ``MAX_CONFIG_BYTES``, UTF-8) and its name for
    messages."""
    what = f"config {name!r}"
    if len(content) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{what} is {len(content)} bytes; at most {MAX_CONFIG_BYTES} are read")
    try:
        return content.decode("utf-8"), what
    except UnicodeDecodeError:
        raise ConfigError(f"{what} is not UTF-8 text") from None


def read_config_text(path: Path) -> tuple[str, str]:
    """A configuration file's text (at most ``MAX_CONFIG_BYTES``, UTF-8) and its name for
    messages."""
    raw = read_user_file(path, what="config", kind="a TOML file", limit=MAX_CONFIG_BYTES)
    what = f"config {path}"
    return decode_text(raw, what), what


def load_runs(path: Path) -> tuple[SomikConfig, Second | None]:
    """A ``--config`` file's configuration, and the second run when it holds two
    (:func:`loads_pair`; the second named after the file)."""
    text, what = read_config_text(path)
    data = parse_toml(text, what)
    pair = _pair_of(data, what)
    if pair is None:
        return config_from_dict(data), None
    return pair[0], Second.of_pair(path.name, *pair)


def loads_second(text: str, what: str = "the config") -> SomikConfig:
    """The configuration of a TOML text: a whole somik configuration, or the ``[second]`` of
    a comparison's file (:func:`dumps_comparison`)."""
    data = parse_toml(text, what)
    pair = _pair_data(data, what)
    return config_from_dict(data if pair is None else pair[1])


def load_second(path: Path) -> SomikConfig:
    """:func:`loads_second` of a file (at most ``MAX_CONFIG_BYTES``)."""
    return loads_second(*read_config_text(path))


def beside(path: Path) -> Path:
    """Where a comparison's second run's output goes beside the first run's ``path``
    (``track.csv``: ``track-second.csv``)."""
    return path.with_name(f"{path.stem}-second{path.suffix}")


def run_values(exp: Experiment) -> dict[str, float]:
    """What an experiment measured: its run length, its trajectory's metrics, and its tracking
    run's (when there is one for the current settings)."""
    values: dict[str, float] = {}
    if exp.engine is not None:
        values["iterations"] = float(exp.engine.total)
    if exp.trajectory is not None:
        values.update(exp.trajectory.metrics)
    if exp.result is not None and not exp.tracking_stale:
        values.update({k: float(v) for k, v in exp.result.metrics.items()
                       if isinstance(v, int | float)})
    return values


@dataclass(frozen=True)
class Row:
    """One metric of two runs."""

    metric: Metric
    texts: tuple[str, str]
    """Each run's value as shown (without the unit; ``-`` where a run has none)."""
    better: int | None
    """Which run's value is the better (0, 1), or None (the same, or no better direction)."""


def rows(name: str, a: dict[str, float], b: dict[str, float]) -> list[Row]:
    """The metrics of view ``name`` (:func:`somik.metrics.view`) that either run has, in the
    view's order, each run's value and the better one marked."""
    out = []
    for m in view(name):
        if m.key not in a and m.key not in b:
            continue
        texts = tuple(m.number(float(v[m.key])) if m.key in v else "-" for v in (a, b))
        better = (m.better_of(float(a[m.key]), float(b[m.key]))
                  if m.key in a and m.key in b else None)
        out.append(Row(metric(m.key), texts, better))  # type: ignore[arg-type]
    return out


BETTER_MARK = "*"
"""What marks the better of two values in text."""


def side_by_side(table: list[Row], names: tuple[str, str]) -> str:
    """The rows as aligned text: a heading of the two names, then ``label (unit)  a  b`` per
    metric, the better value followed by :data:`BETTER_MARK`."""
    cells = [[r.metric.text, *(t + (BETTER_MARK if r.better == k else "")
                               for k, t in enumerate(r.texts))] for r in table]
    head = ["metric", *names]
    widths = [max(len(c[k]) for c in [head, *cells]) for k in range(3)]
    lines = ["  ".join(c[k].ljust(widths[k]) if k == 0 else c[k].rjust(widths[k])
                       for k in range(3)).rstrip() for c in [head, *cells]]
    return "\n".join([*lines, f"({BETTER_MARK}: the better of the two)"])


def _fields(section: Any) -> dict[str, Any]:
    return {f.name: getattr(section, f.name) for f in dataclasses.fields(section)}


class Comparison:
    """Two experiments on one arm and path, from one seed (see the module's docstring).

    Args:
        first: The experiment the second follows (a browser tab's own, or a new one).
        second: How the second configuration differs (:class:`Second`).
        timeline_frames, timeline_bytes: The second's timeline (default: the first's).
    """

    def __init__(self, first: Experiment, second: Second, *,
                 timeline_frames: int | None = None, timeline_bytes: float | None = None) -> None:
        self.first = first
        self.spec = second
        self.second = Experiment(
            first.arm, cancelled=first.cancelled,
            timeline_frames=timeline_frames or first.timeline_frames,
            timeline_bytes=timeline_bytes or first.timeline_bytes,
        )
        self.second.use_config(second.config(first.config))
        self._followed: Any = first.engine
        self._at = 0
        self.learn_s: tuple[float, float] | None = None
        """Each run's learning time, s (:meth:`run` only)."""

    @property
    def experiments(self) -> tuple[Experiment, Experiment]:
        return self.first, self.second

    @property
    def names(self) -> tuple[str, str]:
        """The two runs' labels (:meth:`Second.names`)."""
        return self.spec.names(self.first.config)

    def set_second(self, second: Second) -> Changed:
        """Compare with another second configuration: the second run starts again (a value its
        sections refuse: ConfigError, nothing changed)."""
        config = second.config(self.first.config)
        self.spec = second
        self._followed = None
        return self.second.use_config(config)

    def follow(self, should_stop: Callable[[], bool] | None = None, *,
               measure: bool = True) -> Changed:
        """Bring the second run in step with the first (what changed in the second); its new
        snapshot's lattice metrics are measured when ``measure`` (and at the end of its run)."""
        first, second = self.first, self.second
        changed = Changed.NOTHING
        if second.arm is not first.arm:
            second.arm = first.arm
            self._followed = None
        wanted = self.spec.config(first.config)
        kept = second.config
        if replace(wanted, readout=kept.readout, tracking=kept.tracking) == kept:
            changed |= second.set_readout(**_fields(wanted.readout))  # the lattice kept
            changed |= second.set_tracking(**_fields(wanted.tracking))
        elif wanted != kept:
            changed |= second.use_config(wanted)
            self._followed = None
        engine = first.engine
        if engine is None or second.engine is None:
            return changed
        if engine is not self._followed:
            self._followed, self._at = engine, 0
            if engine.total != first.config.learning.iterations:  # a dragged path's re-learn
                return changed | second.relearn(second.live_learning(True), keep_frames=False,
                                                should_stop=should_stop)
            changed |= second.new_run()
        elif engine.iteration < self._at:  # the first went back (a reset)
            changed |= second.new_run()
        self._at = engine.iteration
        target = second.engine.total if engine.done else min(engine.iteration, second.engine.total)
        if target > second.engine.iteration:
            changed |= second.learn_slice(target - second.engine.iteration, should_stop,
                                          measure=measure)
        if (first.trajectory is not None and second.trajectory is None
                and second.engine.iteration > 0):
            changed |= second.pause() if not second.engine.done else second.read_out()
        return changed

    def run(self) -> None:
        """Learn both runs from the seed's initial lattice to the end and read them out
        (timed: :attr:`learn_s`)."""
        first = self.first
        first.learn(restart=True)
        t0 = time.perf_counter()
        first.learn_slice(first.engine.total)
        t1 = time.perf_counter()
        self.follow()
        self.learn_s = (t1 - t0, time.perf_counter() - t1)

    def track(self) -> None:
        """Simulate tracking both learned trajectories (each with its own settings)."""
        for exp in self.experiments:
            trajectory = exp.ready_to_track()
            exp.accept_tracking(exp.simulate(trajectory), trajectory)

    def values(self) -> tuple[dict[str, float], dict[str, float]]:
        """Each run's :func:`run_values`, with its learning time where :meth:`run` timed it."""
        out = tuple(run_values(e) for e in self.experiments)
        if self.learn_s is not None:
            for values, s in zip(out, self.learn_s, strict=True):
                values["learn_time_s"] = s
        return out  # type: ignore[return-value]

    def table(self, name: str) -> list[Row]:
        """The two runs' metrics of view ``name`` side by side (:func:`rows`)."""
        return rows(name, *self.values())
