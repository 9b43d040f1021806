"""The TOML configuration: round trip, defaults, and errors that name what is valid."""

from __future__ import annotations

import dataclasses

import pytest

from somik.config import (
    TABLE_1,
    LearningConfig,
    PathConfig,
    Phase,
    SomikConfig,
    dumps_config,
    load_config,
    loads_config,
    per_joint,
    save_config,
    write_output,
)
from somik.errors import ConfigError, ScheduleError, SomikError


def test_round_trip_is_exact(tmp_path):
    cfg = dataclasses.replace(
        SomikConfig(),
        learning=LearningConfig(rows=7, cols=3, seed=5, schedule=(Phase(10, 2.5, 0.5),)),
        path=PathConfig(start=(0.1, 0.2, 0.5), end=(0.3, -0.1, 0.4), phi_end_deg=90.0),
    )
    assert loads_config(dumps_config(cfg)) == cfg
    save_config(cfg, tmp_path / "c.toml")
    assert load_config(tmp_path / "c.toml") == cfg


def test_defaults_are_the_paper():
    cfg = SomikConfig()
    assert cfg.learning.rows == cfg.learning.cols == 10
    assert cfg.learning.iterations == 20_000
    assert [(p.until, p.radius, p.alpha) for p in TABLE_1] == [
        (100, 20, 0.35), (500, 16, 0.25), (1000, 11, 0.20), (2000, 7, 0.15),
        (5000, 3, 0.10), (10000, 0, 0.10), (20000, 0, 0.05),
    ]
    assert cfg.path.start == (0.0, 0.0, 1.0) and cfg.path.end == (0.485, 0.0, 0.321)
    assert cfg.path.phi_end_deg == 135.0


def test_partial_toml_takes_defaults():
    cfg = loads_config("[learning]\nrows = 4\n")
    assert cfg.learning.rows == 4 and cfg.learning.cols == 10 and cfg.path == PathConfig()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[learning]\nrowz = 4\n", "unknown key rowz in [learning]; valid keys: rows"),
        ("[lerning]\n", "unknown key lerning in [top level]"),
        ("[learning\n", "not valid TOML"),
        ('[learning]\nrows = "ten"\n', "learning.rows must be an integer"),
        ("[learning]\nrows = 0\n", "learning.rows must be an integer in [1, 10000], got 0"),
        ("[learning]\nrows = 1000\ncols = 1000\n", "at most 10000 are allowed"),
        ("[learning]\niterations = -5\n", "learning.iterations must be an integer"),
        ("[[learning.schedule]]\nuntil = 10\nN = 1\nalpha = 1.5\n", "alpha must be in (0, 1]"),
        ("[[learning.schedule]]\nuntil = 10\nN = -1\nalpha = 0.5\n", "radius N must be in"),
        ("[path]\nstart = [0.0, nan, 1.0]\n", "path.start must be a finite number"),
        ("[path]\nstart = [0.1, 0.0, 0.5]\nend = [0.1, 0.0, 0.5]\n", "must differ"),
        ("[tracking]\nduration_s = 0\n", "tracking.duration_s must be > 0 s"),
        ("[tracking]\nkp = [-1.0]\n", "tracking.kp values must be >= 0"),
        ("[tracking]\nrate_hz = 5\n", "tracking.rate_hz must be in [50, 100000] Hz"),
        ('[readout]\nmethod = "best"\n', "readout.method must be"),
    ],
)
def test_bad_values_name_what_is_valid(text, message):
    with pytest.raises(ConfigError) as err:
        loads_config(text)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_schedule_rows_must_increase():
    with pytest.raises(ScheduleError, match="increasing until: row 2 has until=50 after 100"):
        LearningConfig(schedule=(Phase(100, 2, 0.5), Phase(50, 1, 0.5)))


def test_per_joint_broadcasts_or_fails():
    assert per_joint("kp", (3.0,), 4) == (3.0, 3.0, 3.0, 3.0)
    assert per_joint("kp", (1.0, 2.0), 2) == (1.0, 2.0)
    with pytest.raises(ConfigError, match="kp needs 1 value or 4"):
        per_joint("kp", (1.0, 2.0), 4)


def test_missing_and_oversized_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    big = tmp_path / "big.toml"
    big.write_text("#" * 2_000_000)
    with pytest.raises(ConfigError, match="at most"):
        load_config(big)


def test_atomic_write_leaves_old_file_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "c.toml"
    target.write_text("old")

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("os.replace", boom)
    with pytest.raises(SomikError, match=r"cannot write output .*c\.toml: disk full"):
        write_output(target, "new")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["c.toml"]
