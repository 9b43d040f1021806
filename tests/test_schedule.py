"""Schedule: Table 1 at every boundary, vectorised tables, presets and TOML files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from somik.config import TABLE_1, LearningConfig, Phase
from somik.errors import ScheduleError
from somik.schedule import (
    PRESETS,
    Preset,
    Schedule,
    apply_preset,
    load_schedule,
    preset,
    preset_name,
    with_schedule,
)

# (iteration, N, alpha) at both sides of every Table 1 boundary, and far beyond the last row.
TABLE_1_BOUNDARIES = [
    (0, 20, 0.35),
    (99, 20, 0.35),
    (100, 16, 0.25),
    (499, 16, 0.25),
    (500, 11, 0.20),
    (999, 11, 0.20),
    (1_000, 7, 0.15),
    (1_999, 7, 0.15),
    (2_000, 3, 0.10),
    (4_999, 3, 0.10),
    (5_000, 0, 0.10),
    (9_999, 0, 0.10),
    (10_000, 0, 0.05),
    (19_999, 0, 0.05),
    (20_000, 0, 0.05),
    (25_000, 0, 0.05),
]


@pytest.mark.parametrize(("t", "radius", "alpha"), TABLE_1_BOUNDARIES)
def test_table_1_at_every_boundary(t: int, radius: float, alpha: float) -> None:
    assert Schedule(TABLE_1).at(t) == (radius, alpha)


def test_tables_agree_with_at() -> None:
    schedule = Schedule(TABLE_1)
    radius, alpha = schedule.tables(25_001)
    assert radius.shape == alpha.shape == (25_001,)
    for t, r, a in TABLE_1_BOUNDARIES:
        assert (radius[t], alpha[t]) == (r, a)
    assert np.count_nonzero(radius == 20) == 100
    assert np.count_nonzero(alpha == 0.05) == 25_001 - 10_000
    assert schedule.length == 20_000
    part_radius, part_alpha = schedule.tables(10_100, start=9_900)
    np.testing.assert_array_equal(part_radius, radius[9_900:10_100])
    np.testing.assert_array_equal(part_alpha, alpha[9_900:10_100])


def test_presets() -> None:
    assert preset("paper") == Preset(TABLE_1) and preset("paper").sampling == "random"
    assert set(PRESETS) == {"paper", "fast", "unsuitable"}
    for p in PRESETS.values():
        Schedule(p.phases)  # valid
    fast = Schedule(PRESETS["fast"].phases)
    assert fast.length == PRESETS["fast"].iterations <= 2_000
    radius, alpha = fast.tables(fast.length)
    assert np.all(np.diff(radius) <= 0) and np.all(np.diff(alpha) <= 0)  # narrows and decays
    assert radius[0] == 8 and radius[-1] == 0  # 9 x 9 blocks (N is a width) down to the BMU
    # unsuitable never narrows below the 3 x 3 block (width 2) nor decays from 0.9, and
    # presents its samples in one direction only
    unsuitable = PRESETS["unsuitable"]
    radius, alpha = Schedule(unsuitable.phases).tables(20_000)
    assert np.all(radius == 2) and np.all(alpha == 0.9)
    assert (unsuitable.sampling, unsuitable.cycle_samples) == ("cycle", 100)
    with pytest.raises(ScheduleError, match="paper, fast, unsuitable"):
        preset("slow")


def test_apply_preset_sets_rows_length_and_order_and_keeps_the_rest() -> None:
    base = LearningConfig(rows=7, cols=8, seed=3, neighbourhood_n="radius", iterations=5)
    unsuitable = apply_preset(base, "unsuitable")
    assert unsuitable.schedule == PRESETS["unsuitable"].phases
    assert (unsuitable.iterations, unsuitable.sampling) == (20_000, "cycle")
    assert (unsuitable.rows, unsuitable.cols, unsuitable.seed) == (7, 8, 3)
    assert unsuitable.neighbourhood_n == "radius"
    back = apply_preset(unsuitable, "paper")
    assert back == dataclasses.replace(base, iterations=20_000)  # the sample order is reset
    assert [preset_name(c) for c in (back, unsuitable, apply_preset(base, "fast"))] == [
        "paper", "unsuitable", "fast"
    ]
    assert preset_name(dataclasses.replace(unsuitable, sampling="random")) == "custom"
    assert preset_name(dataclasses.replace(back, schedule=(Phase(10, 1, 0.5),))) == "custom"


def test_with_schedule_takes_a_preset_whole_or_a_files_rows(tmp_path) -> None:
    base = LearningConfig(seed=2)
    assert with_schedule(base, "unsuitable") == apply_preset(base, "unsuitable")
    f = tmp_path / "s.toml"
    f.write_text("[[schedule]]\nuntil = 10\nN = 2\nalpha = 0.5\n")
    cycled = dataclasses.replace(base, sampling="cycle")
    mine = with_schedule(cycled, f)
    assert mine == dataclasses.replace(cycled, schedule=(Phase(10, 2.0, 0.5),), iterations=10)


def test_bad_schedules_are_refused() -> None:
    with pytest.raises(ScheduleError, match="at least one phase"):
        Schedule(())
    with pytest.raises(ScheduleError, match="increasing"):
        Schedule((Phase(100, 1, 0.1), Phase(100, 0, 0.1)))
    with pytest.raises(ScheduleError, match="Phase"):
        Schedule(((100, 1, 0.1),))  # type: ignore[arg-type]
    with pytest.raises(ScheduleError):
        Schedule(TABLE_1).at(-1)


def test_load_schedule_from_preset_and_toml(tmp_path) -> None:
    assert load_schedule("fast") == PRESETS["fast"].phases
    plain = tmp_path / "plain.toml"
    plain.write_text(
        "[[schedule]]\nuntil = 10\nN = 2\nalpha = 0.5\n"
        "[[schedule]]\nuntil = 30\nN = 0\nalpha = 0.1\n"
    )
    assert load_schedule(plain) == (Phase(10, 2.0, 0.5), Phase(30, 0.0, 0.1))
    nested = tmp_path / "config.toml"
    nested.write_text("[learning]\nrows = 5\n[[learning.schedule]]\nuntil=5\nradius=1\nalpha=1\n")
    assert load_schedule(str(nested)) == (Phase(5, 1.0, 1.0),)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[[schedule]]\nuntil = 10\nN = 2\n", "missing alpha"),
        ("[[schedule]]\nuntil = 10\nN = 2\nalpha = 0.5\nbeta = 1\n", "unknown beta"),
        ("[[schedule]]\nuntil = 10\nN = 2\nalpha = 1.5\n", r"alpha must be in \(0, 1\]"),
        ("[[schedule]]\nuntil = 10\nN = 'x'\nalpha = 0.5\n", "radius N must be a number"),
        ("[learning]\nrows = 5\n", "no \\[\\[schedule\\]\\]"),
        ("schedule = [", "not valid TOML"),
        ("schedule = 3\n", "array of tables"),
    ],
)
def test_bad_schedule_files_give_one_line(tmp_path, text: str, match: str) -> None:
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(ScheduleError, match=match) as info:
        load_schedule(f)
    assert "\n" not in str(info.value)


def test_unknown_name_lists_the_presets(tmp_path) -> None:
    with pytest.raises(ScheduleError, match="paper, fast, unsuitable") as info:
        load_schedule(tmp_path / "missing.toml")
    assert "\n" not in str(info.value)


def test_the_toml_key_of_n_is_n_and_the_old_radius_is_read_with_a_note(tmp_path) -> None:
    from somik.config import SomikConfig, dumps_config, loads_config

    text = dumps_config(SomikConfig())
    assert "\nN = 20.0\n" in text and "radius" not in text
    with pytest.warns(FutureWarning, match=r"key radius is now N \(the same value\)"):
        old = loads_config(text.replace("\nN = ", "\nradius = "))
    assert old == SomikConfig()
    f = tmp_path / "old.toml"
    f.write_text("[[schedule]]\nuntil = 10\nradius = 2\nalpha = 0.5\n")
    with pytest.warns(FutureWarning, match="schedule row 1"):
        assert load_schedule(str(f)) == (Phase(10, 2.0, 0.5),)
