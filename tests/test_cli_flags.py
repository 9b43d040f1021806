"""The command line's options come from the configuration's fields: every field of a section a
command takes is one of its options, reaches that field, and is described for a person."""

from __future__ import annotations

import dataclasses
import re
import typing
from pathlib import Path

import pytest
import tyro

from somik.cli import run
from somik.cli import serve as cli_serve
from somik.cli import tune as cli_tune
from somik.cli.flags import (
    ROBOT,
    SECTIONS,
    TYPES,
    Section,
    build,
    effective_config,
    given,
    option_name,
    section,
)
from somik.config import DERIVED, SomikConfig, field_docs, loads_config
from somik.schedule import PRESETS

COMMANDS: dict[str, tuple[tuple[str, ...], tuple[Section, ...], tuple[str, ...]]] = {
    "learn": (("robot", "path", "learning", "readout"), (),
              ("--config", "--out", "--metrics", "--save-config", "--quiet", "--compare")),
    "track": (("robot", "path", "learning", "readout", "tracking", "motors"), (),
              ("--trajectory", "--out", "--metrics", "--config")),
    "tune": (("robot", "path", "learning", "tracking", "motors"), (cli_tune.SEARCH,),
             ("--storage", "--study", "--jobs", "--pick", "--out", "--plot", "--table",
              "--config", "--quiet", "--out-anyway")),
    "serve": (("robot",), (cli_serve.LISTEN,), ("--config",)),
}
"""Each command: the configuration sections it takes, its own dataclasses' options, and the
options of its own (files, output)."""


def _flags(sec: Section) -> set[str]:
    hints = typing.get_type_hints(sec.config)
    out = set()
    for opt in sec.options:
        out.add(opt.flag)
        if hints[opt.field] is bool:
            out.add("--no-" + opt.flag[2:])
    return out


def _help(command: str, capsys: pytest.CaptureFixture[str],
          monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("COLUMNS", "100")
    capsys.readouterr()
    assert run([command, "--help"]) == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("command", COMMANDS)
def test_every_field_of_a_commands_sections_is_one_of_its_options(
    command: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The options in --help are exactly the fields' (walked from the dataclasses) and the
    command's own: a field without an option, or an option without a field, fails."""
    keys, own_sections, own = COMMANDS[command]
    expected = {"--help", *own}
    for sec in (*(SECTIONS[k] for k in keys), *own_sections):
        assert [f.name for f in dataclasses.fields(sec.config)] == [o.field for o in sec.options]
        expected |= _flags(sec)
    shown = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", _help(command, capsys, monkeypatch)))
    mentioned = {"--iterations", "--trajectory", "--schedule", "--readout", "--rpy-start"}
    assert expected <= shown
    assert shown - expected <= mentioned  # named in a description only


def _other_value(sec: Section, field: str) -> object:
    """A valid value of ``field`` that differs from its default."""
    f = next(f for f in dataclasses.fields(sec.config) if f.name == field)
    tp = TYPES.get((sec.config, field), typing.get_type_hints(sec.config)[field])
    default = f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
    special = {"schedule": "fast", "urdf": Path("arm.urdf"), "name": "panda",
               "package_path": (Path("pkgs"),), "host": "0.0.0.0", "workers": 1,
               "timeout_s": 5.0, "tool_frame": "flange"}
    if field in special:
        return special[field]
    if typing.get_origin(tp) is typing.Literal:
        return next(c for c in typing.get_args(tp) if c != default)
    if tp is bool:
        return not default
    if default is None:
        return (10.0, 20.0, 30.0)
    if default == DERIVED:
        return (123.0,)
    if isinstance(default, tuple):
        return tuple(0.5 + 1.5 * v for v in default)
    if isinstance(default, int):
        return default + 1
    return default * 1.5 if default else 0.5


def _argv(flag: str, value: object) -> list[str]:
    if isinstance(value, bool):
        return [flag] if value else ["--no-" + flag[2:]]
    if isinstance(value, tuple):
        return [flag, *(str(v) for v in value)]
    return [flag, str(value)]


def _as_config(sec: Section, field: str, value: object) -> object:
    if field == "schedule":
        return PRESETS[str(value)].phases
    if isinstance(value, Path):
        return str(value)
    if field == "package_path":
        return tuple(str(v) for v in value)  # type: ignore[union-attr]
    return value


@pytest.mark.parametrize(("key", "field"), [
    (key, f.name) for key, sec in SECTIONS.items() for f in dataclasses.fields(sec.config)
])
def test_each_option_reaches_its_field(key: str, field: str) -> None:
    """The option parsed from the command line sets its field and nothing else."""
    sec = SECTIONS[key]
    opt = next(o for o in sec.options if o.field == field)
    value = _other_value(sec, field)
    parsed = tyro.cli(sec.options_class, args=_argv(opt.flag, value))
    options = sec.given(parsed)
    assert list(options) == [opt.name]
    if field == "name":  # a published arm: no URDF to name the arm with
        return
    cfg = effective_config(SomikConfig(), **options)
    assert getattr(getattr(cfg, key), field) == _as_config(sec, field, value)
    others = [k for k in SECTIONS if k != key]
    assert all(getattr(cfg, k) == getattr(SomikConfig(), k) for k in others)


@pytest.mark.parametrize("sec", [cli_serve.LISTEN, cli_tune.SEARCH], ids=["serve", "tune"])
def test_a_commands_own_settings_are_built_from_its_options(sec: Section) -> None:
    assert build(sec, sec.left_out) == sec.config()  # nothing given: the defaults
    for f in dataclasses.fields(sec.config):
        opt = next(o for o in sec.options if o.field == f.name)
        value = _other_value(sec, f.name)
        built = build(sec, tyro.cli(sec.options_class, args=_argv(opt.flag, value)))
        assert getattr(built, f.name) == value


def test_a_given_option_replaces_the_file_a_left_out_one_keeps_it() -> None:
    base = loads_config("[learning]\nrows = 3\nseed = 9\n[tracking]\n"
                        "gravity_compensation = true\nkp = [700.0]\n")
    parsed = tyro.cli(SECTIONS["learning"].options_class, args=["--seed", "2"])
    tracking = tyro.cli(SECTIONS["tracking"].options_class,
                        args=["--no-gravity-compensation", "--kp"])
    cfg = effective_config(base, **given(learning=parsed, tracking=tracking))
    assert (cfg.learning.rows, cfg.learning.seed) == (3, 2)
    assert cfg.tracking.gravity_compensation is False  # the file's true undone
    assert cfg.tracking.kp == DERIVED  # --kp alone: from the arm
    assert effective_config(base) == base


def test_a_new_field_is_a_new_option_with_its_unit_and_words() -> None:
    """What adding an option costs: the field (here a dataclass of the test's own)."""

    @dataclasses.dataclass(frozen=True)
    class Toy:
        """A toy section."""

        top_speed_m_per_rad: float = 0.25
        """How far a turn goes."""
        steps: int = 3
        """How many steps."""

    toy = section(Toy)
    assert [(o.name, o.field) for o in toy.options] == [
        ("top_speed", "top_speed_m_per_rad"), ("steps", "steps")]
    parsed = tyro.cli(toy.options_class, args=["--top-speed", "0.5"])
    assert build(toy, parsed) == Toy(top_speed_m_per_rad=0.5)
    assert option_name(Toy, "steps") == "steps"


def _all_field_names() -> set[str]:
    names = set()
    for sec in (*SECTIONS.values(), cli_serve.LISTEN, cli_tune.SEARCH):
        names |= {f.name for f in dataclasses.fields(sec.config) if "_" in f.name}
    return names


@pytest.mark.parametrize("sec", [*SECTIONS.values(), cli_serve.LISTEN, cli_tune.SEARCH],
                         ids=lambda s: s.config.__name__)
def test_option_help_is_words_for_a_person(sec: Section) -> None:
    """Every field has a docstring (its help) naming no field, module or markup: the words a
    student reads in --help and in the app's hints."""
    docs = field_docs(sec.config)
    internal = _all_field_names()
    for f in dataclasses.fields(sec.config):
        text = docs.get(f.name, "")
        assert len(text) > 10, f.name
        words = set(re.findall(r"[a-z_]+", text))
        assert not words & internal, (f.name, words & internal)
        assert "somik." not in text and "``" not in text and "None" not in text, f.name


@pytest.mark.parametrize(("argv", "said"), [
    (["track", "--gravity-compensation", "--no-gravity-compensation"],
     "--gravity-compensation and --no-gravity-compensation both given"),
    (["learn", "--rows", "0"], "learning.rows must be an integer in [1, 10000], got 0"),
    (["serve", "--port", "70000"], "--port must be in [0, 65535]"),
    (["tune", "--trials", "0"], "tune trials must be an integer"),
])
def test_bad_values_are_one_line_and_status_2(
    argv: list[str], said: str, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("somik: error: ") and err.count("\n") == 1 and said in err


def test_track_refuses_learning_options_with_a_trajectory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    traj = tmp_path / "t.csv"
    traj.write_text("s,waist,shoulder,elbow,wrist\n0,0,0,0,0\n1,0,0.1,0,0\n")
    capsys.readouterr()
    assert run(["track", "--trajectory", str(traj), "--seed", "3", "--rows", "4",
                "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "--rows, --seed set the lattice learned here" in err
    assert "cannot be used with --trajectory" in err and not (tmp_path / "o.csv").exists()


def test_robot_options_name_the_arm_once() -> None:
    parsed = tyro.cli(ROBOT.options_class, args=["--urdf", "a.urdf", "--robot", "panda"])
    with pytest.raises(Exception, match="give one of them"):
        effective_config(SomikConfig(), **ROBOT.given(parsed))
