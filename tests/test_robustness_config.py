"""Bad input to the configuration and schedule parsers: it loads, or fails with a one-line
SomikError that names what is wrong, never anything else; files are written atomically."""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from somik.config import (
    MAX_NEURONS,
    SomikConfig,
    config_from_dict,
    dumps_config,
    load_config,
    loads_config,
    save_config,
)
from somik.errors import ConfigError, ScheduleError, SomikError
from somik.schedule import Schedule, load_schedule

SECTIONS: dict[str, list[str]] = {
    s.name: [f.name for f in dataclasses.fields(getattr(SomikConfig(), s.name))]
    for s in dataclasses.fields(SomikConfig)
}
"""Section name -> its keys."""

EDGE_NUMBERS = [0, -1, 1, 2, 0.5, 1.0, 1.5, -0.0, math.nan, math.inf, -math.inf, 1e308, 5e-324,
                2**63, 10**30, 101, 10_000, 10_001, 49.9, 50]

numbers = st.one_of(
    st.sampled_from(EDGE_NUMBERS),
    st.integers(-100, 30_000),
    st.floats(-1e4, 1e5, allow_nan=False),
    st.floats(allow_nan=True, allow_infinity=True),
)
junk = st.one_of(
    st.none(), st.booleans(), st.text(max_size=12), st.dates(),
    st.sampled_from(["random", "cycle", "chebyshev", "euclidean", "hard", "gaussian",
                     "waypoints", "lookup", "refined", "constant", "trapezoidal", "quintic",
                     "tool_tip", "", "nan", "1e3"]),
)
leaf = st.one_of(numbers, numbers, junk)
value = st.one_of(
    leaf,
    st.lists(numbers, min_size=0, max_size=7),
    st.lists(leaf, min_size=0, max_size=4),
    st.dictionaries(st.text(max_size=6), leaf, max_size=3),
)
phase_row = st.dictionaries(
    st.sampled_from(["until", "N", "alpha", "until", "N", "alpha", "radius", "extra"]),
    numbers, max_size=4,
)


@st.composite
def config_dicts(draw: st.DrawFn) -> dict[str, Any]:
    """Nested dicts shaped mostly like a somik config, with any values in them."""
    data: dict[str, Any] = {}
    for section in draw(st.lists(st.sampled_from([*SECTIONS, "bogus"]), max_size=4, unique=True)):
        if draw(st.integers(0, 9)) == 0:
            data[section] = draw(leaf)  # a section that is not a table
            continue
        keys = [*SECTIONS.get(section, ["x"]), "unknown_key"]
        table: dict[str, Any] = {}
        for key in draw(st.lists(st.sampled_from(keys), max_size=4, unique=True)):
            if key == "schedule":
                table[key] = draw(st.one_of(st.lists(phase_row, max_size=4), value))
            else:
                table[key] = draw(value)
        data[section] = table
    return data


def assert_one_line(exc: BaseException) -> None:
    message = str(exc)
    assert message and "\n" not in message and "\r" not in message, repr(message)
    assert "Traceback" not in message and len(message) < 600, message


def assert_valid(cfg: SomikConfig) -> None:
    """What every loaded configuration satisfies (the documented ranges)."""
    learning = cfg.learning
    assert 1 <= learning.rows * learning.cols <= MAX_NEURONS
    assert learning.iterations >= 1 and learning.damping > 0
    untils = [p.until for p in learning.schedule]
    assert untils and all(b > a for a, b in itertools.pairwise(untils))
    for p in learning.schedule:
        assert 0.0 < p.alpha <= 1.0 and p.radius >= 0 and math.isfinite(p.radius)
    assert all(math.isfinite(v) for v in (*cfg.path.start, *cfg.path.end))
    assert math.dist(cfg.path.start, cfg.path.end) > 0
    t = cfg.tracking
    assert t.duration_s > 0 and t.rate_hz > 0 and t.substeps >= 1
    assert all(g >= 0 and math.isfinite(g) for g in (*t.kp, *t.kd))
    for f in dataclasses.fields(cfg.motors):
        assert all(math.isfinite(v) and v >= 0 for v in getattr(cfg.motors, f.name))


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(config_dicts())
def test_any_dict_loads_or_fails_with_config_error(data: dict[str, Any]) -> None:
    try:
        cfg = config_from_dict(data)
    except ConfigError as exc:
        assert_one_line(exc)
        return
    assert_valid(cfg)
    assert loads_config(dumps_config(cfg)) == cfg  # what loads can be saved and read back


VALID_TEXT = dumps_config(SomikConfig())


@st.composite
def mangled_toml(draw: st.DrawFn) -> str:
    """The default config's TOML with lines dropped, cut short, or characters replaced."""
    lines = VALID_TEXT.splitlines()
    for _ in range(draw(st.integers(1, 4))):
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        action = draw(st.sampled_from(["drop", "cut", "replace", "value", "duplicate"]))
        if action == "drop":
            del lines[i]
        elif action == "cut":
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
        elif action == "duplicate":
            lines.insert(i, lines[i])
        elif action == "value" and "=" in lines[i]:
            key = lines[i].split("=")[0]
            lines[i] = key + "= " + draw(st.sampled_from(
                ["nan", "inf", "-inf", "-1", "0", "1e400", '"x"', "[]", "[nan]", "true", "{}",
                 "1979-05-27", "[1, 2]", "[[1]]", "0x10", "1_000_000_000"]))
        else:
            text = lines[i]
            if text:
                j = draw(st.integers(0, len(text) - 1))
                lines[i] = text[:j] + draw(st.characters()) + text[j + 1:]
    return "\n".join(lines)


@settings(max_examples=400, deadline=None)
@given(st.one_of(mangled_toml(), st.text(max_size=200)))
def test_any_text_loads_or_fails_with_config_error(text: str) -> None:
    try:
        cfg = loads_config(text)
    except ConfigError as exc:
        assert_one_line(exc)
        return
    assert_valid(cfg)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[learning]\niterations = nan\n", "learning.iterations must be an integer, got nan"),
        ("[learning]\niterations = inf\n", "learning.iterations must be an integer, got inf"),
        ('[learning]\niterations = "ten"\n', "learning.iterations must be an integer, got 'ten'"),
        ("[learning]\niterations = 0\n", "learning.iterations must be an integer in [1, "),
        ("[learning]\nrows = 101\ncols = 100\n", f"at most {MAX_NEURONS} are allowed"),
        ("[learning]\nrows = true\n", "learning.rows must be an integer, got True"),
        ("[[learning.schedule]]\nuntil = 10\nN = 1\nalpha = 0\n", "alpha must be in (0, 1]"),
        ("[[learning.schedule]]\nuntil = 10\nN = 1\nalpha = nan\n",
         "schedule alpha must be a finite number"),
        ("[[learning.schedule]]\nuntil = 0\nN = 1\nalpha = 0.5\n",
         "until must be in [1, 10000000]"),
        ("[[learning.schedule]]\nuntil = 10\nN = 1\nalpha = 0.5\n"
         "[[learning.schedule]]\nuntil = 10\nN = 1\nalpha = 0.5\n",
         "learning.schedule rows must have increasing until: row 2 has until=10 after 10"),
        ("[[learning.schedule]]\nuntil = 10\nN = 1\n",
         "missing key alpha in [learning.schedule[0]]; each needs until, N, alpha"),
        ("[path]\nstart = [0.1, 0.0, inf]\n", "path.start must be a finite number, got inf"),
        ('[path]\nend = "far"\n', "path.end must be an array"),
        ("[path]\nend = [1.0, 2.0]\n", "path.end must have 3 values, got 2"),
        ("[path]\nstart = [1e300, 0, 0]\n", "path.start coordinates must be within +-1000 m"),
        ("[path]\nphi_end_deg = 1e20\n", "path.phi_end_deg must be within +-3600 deg"),
        ("[tracking]\nduration_s = -1\n", "tracking.duration_s must be > 0 s, got -1.0"),
        ("[tracking]\nkd = -2\n", "tracking.kd values must be >= 0, got -2"),
        ("[motors]\nresistance = []\n",
         "motors.resistance needs one value for all joints or one per joint"),
        ("[motors]\nresistance = [0]\n", "motors.resistance values must be > 0"),
        ("[tracking]\nduration_s = 1979-05-27\n", "tracking.duration_s must be a number"),
        ("learning = 3\n", "learning must be a table, got 3"),
        ("[robot]\nurdf = 3\n", "robot.urdf must be a string"),
        ("[learning]\nrows = \n", "not valid TOML"),
        ("[[learning.schedule]]\nuntil = 5635707876\nN = 0\nalpha = 1\n",
         "schedule until must be in [1, 10000000] (an iteration), got 5635707876"),
    ],
)
def test_bad_values_are_named_in_one_line(text: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        loads_config(text)
    assert message in str(info.value)
    assert_one_line(info.value)


def test_unknown_keys_are_named_and_valid_ones_listed() -> None:
    with pytest.raises(ConfigError) as info:
        loads_config("[learning]\nrows = 4\nlatice = 3\nspeed = 1\n")
    assert str(info.value).startswith("unknown keys latice, speed in [learning]; valid keys: rows")
    with pytest.raises(ConfigError, match=r"unknown key colour in \[learning.schedule\[1\]\]"):
        loads_config("[[learning.schedule]]\nuntil = 5\nN = 0\nalpha = 1\n"
                     "[[learning.schedule]]\nuntil = 9\nN = 0\nalpha = 1\ncolour = 2\n")


def test_partial_config_takes_defaults_everywhere_else() -> None:
    cfg = loads_config("[tracking]\nkp = 100\n[learning]\nrows = 3\n")
    default = SomikConfig()
    assert cfg.tracking.kp == (100.0,) and cfg.learning.rows == 3
    assert cfg.learning.cols == default.learning.cols and cfg.path == default.path
    assert cfg.motors == default.motors and cfg.readout == default.readout
    assert loads_config("") == default


def test_config_file_errors_are_one_line(tmp_path: Path) -> None:
    cases = {
        tmp_path / "missing.toml": "does not exist",
        tmp_path: "is a directory",
    }
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    cases[binary] = "is not UTF-8 text"
    truncated = tmp_path / "truncated.toml"
    truncated.write_text(VALID_TEXT[: len(VALID_TEXT) // 2 + 3], encoding="utf-8")
    for path, message in cases.items():
        with pytest.raises(ConfigError, match=message) as info:
            load_config(path)
        assert_one_line(info.value)
    try:  # cut in the middle of a value it is a TOML error, at a line end a partial config
        load_config(truncated)
    except ConfigError as exc:
        assert_one_line(exc)


def test_a_device_is_not_read_without_end() -> None:
    with pytest.raises(ConfigError, match="config /dev/zero is not a regular file"):
        load_config("/dev/zero")
    with pytest.raises(ScheduleError, match="neither a preset"):
        load_schedule("/dev/zero")


def test_a_path_with_a_nul_byte_is_a_config_error() -> None:
    with pytest.raises(ConfigError) as info:
        load_config("bad\0name.toml")
    assert_one_line(info.value)


# --------------------------------------------------------------------------------------------
# load_schedule


@st.composite
def schedule_texts(draw: st.DrawFn) -> str:
    rows = draw(st.lists(phase_row, max_size=5))
    table = draw(st.sampled_from(["schedule", "learning.schedule", "sched"]))
    out = []
    for row in rows:
        out.append(f"[[{table}]]")
        for key, v in row.items():
            if isinstance(v, float) and math.isnan(v):
                text = "nan"
            elif isinstance(v, float) and math.isinf(v):
                text = "inf" if v > 0 else "-inf"
            else:
                text = repr(v)
            out.append(f"{key} = {text}")
    text = "\n".join(out)
    if draw(st.booleans()):
        text = text[: draw(st.integers(0, len(text)))]
    return text


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(schedule_texts(), st.text(max_size=80)))
def test_any_schedule_file_loads_or_fails_with_schedule_error(text: str) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "schedule.toml"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            phases = load_schedule(path)
        except ScheduleError as exc:
            assert_one_line(exc)
            return
    schedule = Schedule(phases)
    radius, alpha = schedule.tables(schedule.length + 3)
    assert len(radius) == schedule.length + 3
    assert ((alpha > 0) & (alpha <= 1)).all() and (radius >= 0).all()


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=40))
def test_any_preset_name_or_path_loads_or_fails_with_schedule_error(name: str) -> None:
    try:
        load_schedule(name)
    except ScheduleError as exc:
        assert_one_line(exc)


# --------------------------------------------------------------------------------------------
# Atomic writes

WRITER = """
import sys
from somik.config import write_output
target, a, b = sys.argv[1], "A" * 2_000_000, "B" * 3_000_000
print("ready", flush=True)
while True:
    write_output(target, a)
    write_output(target, b)
"""


def test_a_killed_writer_never_leaves_half_a_file(tmp_path: Path) -> None:
    """A process killed (SIGKILL) while it rewrites a file leaves the old or the new content."""
    target = tmp_path / "somik.toml"
    seen = set()
    for delay in (0.05, 0.11, 0.17, 0.23, 0.31, 0.37):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target)],
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        if target.exists():
            text = target.read_text(encoding="utf-8")
            assert text in ("A" * 2_000_000, "B" * 3_000_000), f"{len(text)} characters"
            seen.add(text[0])
        for leftover in tmp_path.glob(".somik-*.tmp"):
            leftover.unlink()  # a killed writer may leave its temporary file; never the target
    assert seen, "the writer never finished a single file"


def test_save_config_replaces_the_whole_file(tmp_path: Path) -> None:
    target = tmp_path / "c.toml"
    target.write_text("x" * 100_000, encoding="utf-8")
    cfg = config_from_dict({"learning": {"rows": 3, "cols": 4}})
    save_config(cfg, target)
    assert target.read_text(encoding="utf-8") == dumps_config(cfg)
    assert load_config(target) == cfg
    assert [p.name for p in tmp_path.iterdir()] == ["c.toml"]


def test_somik_error_is_the_documented_base() -> None:
    assert issubclass(ConfigError, SomikError) and issubclass(ScheduleError, ConfigError)
