"""The command line's options, built from the configuration's own dataclasses.

Every field of a section (:class:`~somik.config.RobotConfig`, :class:`~somik.config.PathConfig`,
:class:`~somik.config.LearningConfig`, ...) becomes one option of each command that takes that
section: ``--rows`` for ``rows``, its help the field's docstring and its default, its metavar the
field's unit. A field whose name ends in a unit drops it (``phi_start_deg`` -> ``--phi-start DEG``,
``duration_s`` -> ``--duration S``); :data:`NAMES` holds the few other names. A true/false field
is a pair, ``--gravity-compensation`` / ``--no-gravity-compensation``.

One rule merges the options into a configuration (:func:`effective_config`): an option given on
the command line replaces the configuration's value (from ``--config`` or the defaults), an option
left out keeps it. Adding a field to a section adds its option to every command that takes the
section; nothing here changes.
"""

from __future__ import annotations

import dataclasses
import os
import re
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from somik.arms import RobotName, with_robot
from somik.config import (
    DERIVED,
    LearningConfig,
    MotorConfig,
    PathConfig,
    ReadoutConfig,
    RobotConfig,
    SomikConfig,
    TrackingConfig,
    field_docs,
)
from somik.errors import ConfigError
from somik.readout_methods import describe_text
from somik.schedule import PRESETS, with_schedule

UNITS: dict[str, str] = {
    "_m_per_rad": "M/RAD", "_deg": "DEG", "_hz": "HZ", "_s": "S", "_m": "M",
}
"""A field name's unit suffix (dropped from its option's name) and the metavar it gives."""

NAMES: dict[tuple[type, str], str] = {
    (ReadoutConfig, "method"): "readout",
    (RobotConfig, "name"): "robot",
}
"""The options not named after their field (less its unit)."""

METAVARS: dict[str, str] = {
    "rows": "R", "cols": "C", "iterations": "N", "seed": "S", "cycle_samples": "K",
    "samples": "K", "damping": "M", "refine_steps": "N", "refine_damping": "LAMBDA",
    "substeps": "N", "kp": "[KP ...]", "kd": "[KD ...]", "damping_ratio": "ZETA",
    "ramp_fraction": "FRACTION", "rate_gain_margin": "FACTOR", "gear_ratio": "[G ...]",
    "torque_constant": "[NM/A ...]", "back_emf_constant": "[VS/RAD ...]",
    "resistance": "[OHM ...]", "rotor_inertia": "[KG_M2 ...]",
    "viscous_friction": "[NMS/RAD ...]", "coulomb_friction": "[NM ...]",
    "coulomb_velocity": "[RAD/S ...]", "supply_voltage": "[V ...]", "urdf": "FILE.urdf",
    "tool_frame": "LINK", "package_path": "DIR", "schedule": "PRESET_OR_TOML", "host": "ADDRESS",
    "port": "PORT", "workers": "N", "trials": "N", "seeds": "N", "sampler_seed": "S",
    "rpy_start_deg": "ROLL PITCH YAW", "rpy_end_deg": "ROLL PITCH YAW", "start": "X Y Z",
    "end": "X Y Z",
}
"""Metavars a person reads, by field name (others: the choices, or the unit of the name)."""

TYPES: dict[tuple[type, str], Any] = {
    (RobotConfig, "urdf"): Path,
    (RobotConfig, "name"): RobotName,
    (RobotConfig, "package_path"): tuple[Path, ...],
    (LearningConfig, "schedule"): str,
    (TrackingConfig, "duration_s"): float | Literal["auto"],
}
"""Options that read something else than their field's type: a file name, a published arm's
name, a schedule preset's name or file, a duration or ``auto`` (``somik track`` works it out
from the trajectory, :func:`somik.tracking.duration_within_limits` and
:func:`somik.tracking.duration_within_effort`)."""

def _schedule_words() -> str:
    return (f"Preset {', '.join(PRESETS)} or a schedule TOML file; a preset also sets how the "
            "path samples are presented and, unless --iterations is given, the run length.")


EXTRA_HELP: dict[tuple[type, str], Callable[[], str]] = {
    (ReadoutConfig, "method"): describe_text,
    (LearningConfig, "schedule"): _schedule_words,
}
"""Words added to a field's docstring in its option's help, asked each time the options are
built (:func:`refresh_help`): the readouts' own descriptions, what the schedule option reads."""

APPENDED = ("package_path",)
"""Options given once per value (``--package-path A --package-path B``), added to the
configuration's."""

DEFAULT_WORDS: dict[tuple[type, str], str] = {
    (LearningConfig, "schedule"): "paper",
    (RobotConfig, "urdf"): "the bundled arm of the paper",
}
"""Defaults said in words where the value itself would say nothing."""


@dataclasses.dataclass(frozen=True)
class Option:
    """One option of the command line: ``--name`` sets ``field`` of its section."""

    name: str
    """The option as a Python name (``phi_start``; on the command line ``--phi-start``)."""
    config: type
    """The section's dataclass (:class:`~somik.config.PathConfig`)."""
    field: str
    """The field it sets (``phi_start_deg``)."""

    @property
    def flag(self) -> str:
        """The option as typed: ``--phi-start``."""
        return "--" + self.name.replace("_", "-")


def option_name(config: type, field: str) -> str:
    """The option of ``config``'s ``field``: its name less a unit suffix, or :data:`NAMES`'."""
    if (config, field) in NAMES:
        return NAMES[(config, field)]
    for suffix in UNITS:
        if field.endswith(suffix):
            return field[: -len(suffix)]
    return field


def _metavar(field: str, tp: Any) -> str | None:
    if field in METAVARS:
        return METAVARS[field]
    if typing.get_origin(tp) is Literal:
        return "{" + ",".join(typing.get_args(tp)) + "}"
    for suffix, unit in UNITS.items():
        if field.endswith(suffix):
            return unit
    return "N" if tp is int else "TEXT" if tp is str else "NUMBER"


def _default_words(config: type, f: dataclasses.Field[Any]) -> str:
    if (config, f.name) in DEFAULT_WORDS:
        return DEFAULT_WORDS[(config, f.name)]
    value = f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
    if value is None or value == "":
        return ""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, tuple) and f.name in APPENDED:
        return ""
    if isinstance(value, tuple):
        return "from the arm" if value == DERIVED else " ".join(f"{v:g}" for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _help(config: type, f: dataclasses.Field[Any]) -> str:
    text = field_docs(config).get(f.name, "")
    extra = EXTRA_HELP.get((config, f.name))
    return f"{text} {extra()}" if extra else text


@dataclasses.dataclass(frozen=True)
class Section:
    """The options of one configuration dataclass: :attr:`options_class`, the dataclass tyro
    reads (every field optional, None when left out), and what each of its fields sets."""

    config: type
    """The configuration's dataclass (:class:`~somik.config.LearningConfig`)."""
    options_class: type
    """The dataclass of its options that a command takes (tyro builds the options from it)."""
    options: tuple[Option, ...]
    """One per field of :attr:`config`."""
    left_out: Any
    """The :attr:`options_class` of no option given (a command parameter's default)."""

    @property
    def annotation(self) -> Any:
        """The type of a command's parameter holding these options (no ``learning.`` prefix)."""
        return Annotated[self.options_class, tyro.conf.OmitArgPrefixes]

    def refresh(self) -> None:
        """Build the options' help again (:data:`EXTRA_HELP`'s words may have changed: a
        readout registered after this module was imported)."""
        for name, tp, _ in _specs(self.config)[0]:
            self.options_class.__annotations__[name] = tp
            self.options_class.__dataclass_fields__[name].type = tp

    def given(self, values: object) -> dict[str, object]:
        """The options given in ``values`` (an :attr:`options_class`), by option name; a
        true/false pair given both ways is a one-line :class:`~somik.errors.ConfigError`."""
        hints = typing.get_type_hints(self.config)
        out: dict[str, object] = {}
        for opt in self.options:
            value = getattr(values, opt.name)
            if hints[opt.field] is bool:
                off = getattr(values, "no_" + opt.name)
                if value and off:
                    raise ConfigError(f"{opt.flag} and --no-{opt.flag[2:]} both given; give one")
                if value or off:
                    out[opt.name] = bool(value)
            elif value is not None and not (value == () and opt.field in APPENDED):
                out[opt.name] = value  # () is --kp alone: from the arm
        return out


def _specs(config: type) -> tuple[list[tuple[str, Any, Any]], list[Option]]:
    """The fields of the options dataclass of ``config`` (name, type, field) and its options."""
    hints = typing.get_type_hints(config)
    specs: list[tuple[str, Any, Any]] = []
    options = []
    for f in dataclasses.fields(config):
        name = option_name(config, f.name)
        tp = TYPES.get((config, f.name), hints[f.name])
        options.append(Option(name, config, f.name))
        words = _default_words(config, f)
        hint = f"(default: {words})" if words else ""
        if tp is bool:
            on = tyro.conf.arg(help=_help(config, f), help_behavior_hint=hint)
            off = tyro.conf.arg(help=f"Undo {'--' + name.replace('_', '-')} (as a config file's "
                                "true).", help_behavior_hint="")
            specs.append((name, Annotated[bool, tyro.conf.FlagCreatePairsOff, on],
                          dataclasses.field(default=False)))
            specs.append(("no_" + name, Annotated[bool, tyro.conf.FlagCreatePairsOff, off],
                          dataclasses.field(default=False)))
            continue
        marker = tyro.conf.arg(metavar=_metavar(f.name, tp), help=_help(config, f),
                               help_behavior_hint=hint)
        if f.name in APPENDED:
            specs.append((name, Annotated[tp, tyro.conf.UseAppendAction, marker],
                          dataclasses.field(default=())))
        elif typing.get_origin(tp) is Literal:
            specs.append((name, Annotated[tp | None, marker, _choice(tp)],
                          dataclasses.field(default=None)))
        else:
            specs.append((name, Annotated[tp | None, marker], dataclasses.field(default=None)))
    return specs, options


def _choice(tp: Any) -> tyro.constructors.PrimitiveConstructorSpec:
    """How an option of a ``Literal`` type left out by default reads its value: one of the
    names, which an error and the help list in their declared order (tyro's own reading of
    ``Literal[...] | None`` lists them in the order of a set, another at every run)."""
    names = typing.get_args(tp)
    return tyro.constructors.PrimitiveConstructorSpec(
        nargs=1, metavar="{" + ",".join(names) + "}", instance_from_str=lambda args: args[0],
        is_instance=lambda value: value is None or value in names,
        str_from_instance=lambda value: [str(value)], choices=names)


def section(config: type) -> Section:
    """The options of ``config``'s fields (see the module's docstring for the names)."""
    specs, options = _specs(config)
    names = [o.name for o in options]
    if len(set(names)) != len(names):
        raise TypeError(f"{config.__name__} has two fields with one option name: {names}")
    cls = dataclasses.make_dataclass(f"{config.__name__}Options", specs, frozen=True)
    cls.__doc__ = (config.__doc__ or "").split("\n\n")[0]  # its first paragraph
    cls.__module__ = __name__
    return Section(config, cls, tuple(options), cls())


ROBOT = section(RobotConfig)
PATH = section(PathConfig)
LEARNING = section(LearningConfig)
READOUT = section(ReadoutConfig)
TRACKING = section(TrackingConfig)
MOTORS = section(MotorConfig)

SECTIONS: dict[str, Section] = {
    "robot": ROBOT, "path": PATH, "learning": LEARNING, "readout": READOUT,
    "tracking": TRACKING, "motors": MOTORS,
}
"""The options of each section of :class:`~somik.config.SomikConfig`, by section name."""


def flag_of(key: str) -> str | None:
    """The command-line option of a configuration key ``section.field`` (``tracking.substeps``
    -> ``--substeps``), or None when the key is no field of a section."""
    section_name, _, field_name = key.partition(".")
    sec = SECTIONS.get(section_name)
    for o in sec.options if sec is not None else ():
        if o.field == field_name:
            return o.flag
    return None


def with_flags(message: str) -> str:
    """``message`` with the command-line options of the configuration keys it names added at
    its end (``tracking.substeps = 1 ...; use tracking.substeps >= 2`` -> ``...; use
    tracking.substeps >= 2 (on the command line: --substeps)``): a refusal names the key a TOML
    file sets, and the command line's words for it follow. Options the message already names
    are not added again."""
    flags = []
    for key in re.findall(r"\b[a-z]+\.[a-z_]+\b", message):
        flag = flag_of(key)
        if flag is not None and flag not in flags and not re.search(
                re.escape(flag) + r"(?![\w-])", message):
            flags.append(flag)
    return f"{message} (on the command line: {', '.join(flags)})" if flags else message


def refresh_help() -> None:
    """Build every section's help again (:meth:`Section.refresh`), before a command parses."""
    for sec in SECTIONS.values():
        sec.refresh()


RobotOptions = ROBOT.annotation
PathOptions = PATH.annotation
LearningOptions = LEARNING.annotation
ReadoutOptions = READOUT.annotation
TrackingOptions = TRACKING.annotation
MotorOptions = MOTORS.annotation


def given(**sections: object) -> dict[str, object]:
    """The options given, by option name, of the section options a command received
    (``robot=..., learning=...``; the names of :data:`SECTIONS`)."""
    out: dict[str, object] = {}
    for name, values in sections.items():
        out.update(SECTIONS[name].given(values))
    return out


def build(sec: Section, values: object) -> Any:
    """The dataclass of ``sec`` (a command's own: :class:`~somik.config.ServeConfig`,
    :class:`~somik.tune.TuneConfig`) from its options: given ones replace its defaults."""
    by_name = {o.name: o.field for o in sec.options}
    return sec.config(**{by_name[k]: v for k, v in sec.given(values).items()})


def effective_config(base: SomikConfig, **options: object) -> SomikConfig:
    """``base`` with every option given replaced (by option name: ``rows=6``,
    ``phi_start=30.0``, ``readout="lookup"``, ``urdf=Path(...)``); the sections check them.

    Three options do more than set their field. ``schedule`` (a preset's name or a schedule
    TOML file) is applied first (:func:`~somik.schedule.with_schedule`: a preset's rows and
    sample order and the run length), so the learning options given with it replace the
    preset's. ``rpy_start`` or ``rpy_end`` given alone sets both ends (the orientation stays).
    The arm options go through :func:`~somik.arms.with_robot` (``--urdf`` or ``--robot``
    replaces the arm the configuration names; ``--package-path`` folders come first).
    """
    where = {o.name: (key, o.field) for key, sec in SECTIONS.items() for o in sec.options}
    unknown = sorted(set(options) - set(where))
    if unknown:
        raise TypeError(f"effective_config: no option {', '.join(unknown)}")
    changes: dict[str, dict[str, object]] = {key: {} for key in SECTIONS}
    for name, value in options.items():
        key, field = where[name]
        changes[key][field] = value
    config = with_robot(base, **changes.pop("robot"))  # type: ignore[arg-type]
    learning = changes["learning"]
    if "schedule" in learning:
        schedule = learning.pop("schedule")
        assert isinstance(schedule, str | os.PathLike)
        config = dataclasses.replace(config, learning=with_schedule(config.learning, schedule))
    path = changes["path"]
    if ("rpy_start_deg" in path) != ("rpy_end_deg" in path):  # one alone: the other equals it
        one = path.get("rpy_start_deg", path.get("rpy_end_deg"))
        path.update(rpy_start_deg=one, rpy_end_deg=one)
    return dataclasses.replace(config, **{
        key: dataclasses.replace(getattr(config, key), **fields)
        for key, fields in changes.items() if fields
    })
