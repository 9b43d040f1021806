"""``somik bench``'s areas run and report sane figures: the cheap ones whole (``quick``), the
others through their parts on small lattices. What they measure is not checked here (timings
depend on the machine); that they run, print and return finite figures of the right names is.

Not run by any test: ``startup``, ``serving``, ``classroom`` and ``tune`` (cold starts, served
processes and a two-process study; the properties they time are tested in
tests/test_compile_ahead.py, tests/test_app_processes.py and tests/test_tune.py)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from somik.arms import ArmSetup
from somik.benchmarks import kernel, learning, others, pose, readout, schedule, tracking
from somik.cli.bench import bench
from somik.config import SomikConfig


def _finite(figures: dict[str, float]) -> bool:
    return all(isinstance(v, float | int | bool) and math.isfinite(v) for v in figures.values())


def test_bench_runs_the_areas_it_is_given_in_order(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench(only=("kinematics",), quick=True) == 0
    out = capsys.readouterr().out
    assert out.startswith("== kinematics ==\n") and "speed-up" in out


@pytest.mark.parametrize("other", ["minisom", "numbasom"])
def test_learn_is_measured_against_minisom_and_numbasom(
    other: str, capsys: pytest.CaptureFixture[str]
) -> None:
    figures = others.against(other, (4,), rounds=1)
    assert set(figures) == {"somik_learn_ms_4x4", "somik_no_history_ms_4x4",
                            f"{other}_ms_4x4", f"{other}_ratio_4x4", f"{other}_cpu_ratio_4x4",
                            f"{other}_no_history_cpu_ratio_4x4"}
    assert _finite(figures) and min(figures.values()) > 0
    assert "4x4" in capsys.readouterr().out


def test_the_phases_count_every_neuron_update(capsys: pytest.CaptureFixture[str]) -> None:
    """On 4 x 4, Table 1's first 1000 iterations move the whole lattice (16 updates each); the
    phases are printed as multiples of the update's floor."""
    figures = others.phases((4,), rounds=1)
    assert _finite(figures) and figures["update_floor_ns"] > 0 and figures["libm_floor_ns"] > 0
    out = capsys.readouterr().out
    assert "(    16000, " in out
    early = figures["kernel_ns_per_update_first_1000_4x4"] / figures["update_floor_ns"]
    assert f"{early:4.1f} x)" in out


def test_the_breakdown_splits_a_run_into_kernel_rest_and_history(
    capsys: pytest.CaptureFixture[str],
) -> None:
    figures = others.breakdown((4,), rounds=1)
    assert set(figures) == {"breakdown_kernel_ms_4x4", "breakdown_rest_ms_4x4",
                            "breakdown_history_ms_4x4"}
    assert _finite(figures) and figures["breakdown_kernel_ms_4x4"] > 0
    assert "(39)" in capsys.readouterr().out  # 41 rows every 500 iterations, less the two ends


def test_the_kernel_is_measured_against_minisom(capsys: pytest.CaptureFixture[str]) -> None:
    figures = kernel.kernel_vs_minisom((4,), repeats=1)
    assert set(figures) == {"kernel_iterations_per_s_4x4", "minisom_iterations_per_s_4x4",
                            "kernel_ratio_4x4"}
    assert _finite(figures) and min(figures.values()) > 0
    assert "  4x4  " in capsys.readouterr().out


def test_the_readings_of_n_move_fewer_neurons_row_by_row() -> None:
    # Table 1's rows move no more neurons of a 10 x 10 lattice as N falls, N = 0 only the
    # best-matching unit; N = 20 read as the region's width moves all 100
    for reading, neighbourhood in schedule.READINGS:
        moved = [schedule.mean_moved(n, reading, neighbourhood) for n in schedule.TABLE_1_N]
        assert all(a >= b for a, b in itertools.pairwise(moved)), reading
        assert moved[-1] == 1.0
    assert schedule.mean_moved(20.0, "width", "hard") == 100.0


@pytest.mark.filterwarnings("ignore:Mean of empty slice", "ignore:invalid value")
def test_the_schedule_tables_are_measured_and_printed() -> None:
    setup = ArmSetup.load(SomikConfig())
    # no 30 x 30 seed (its median is nan): one seed of the 10 x 10 lattice is the cheap part
    row = schedule.measure_reading(setup, "width", "hard", range(1), range(0))
    table = schedule.readings_markdown([row])
    assert table.count("\n") == 3 and "| width | 100, " in table
    presets = schedule.measure_presets(setup, range(1))
    assert set(presets) == {"paper", "unsuitable"}
    assert presets_rows(schedule.presets_markdown(presets, "sequence")) >= 1
    assert "`sequence`" in schedule.timing_markdown(presets)


def presets_rows(markdown: str) -> int:
    """The data rows of a markdown table (after its header and rule)."""
    return len(markdown.strip().splitlines()) - 2


@pytest.mark.parametrize("area", [readout, tracking])
def test_the_quick_readout_and_tracking_figures(area, capsys: pytest.CaptureFixture[str]) -> None:
    figures = area.run(quick=True)
    assert figures and _finite(figures)
    assert capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("area", [learning, pose])
def test_the_quick_learning_and_pose_figures(area, capsys: pytest.CaptureFixture[str]) -> None:
    figures = area.run(quick=True)
    assert _finite(figures)
    assert capsys.readouterr().out
    if area is learning:
        assert figures["speed_ratio"] > 0 and 0 <= figures["dead_units_seed0"] <= 100
        assert np.isfinite(figures["compile_cold_s"])


def test_compare_area_measures_a_tab_with_compare_off_and_on(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from somik.benchmarks import compare

    figures = compare.run(quick=True)
    assert set(figures) == {"tab_frames_per_s_alone", "tab_frames_per_s_compare",
                            "tab_frames_per_s_compare_second"}
    assert _finite(figures) and all(v > 0 for v in figures.values())
    out = capsys.readouterr().out
    assert "Compare on" in out and "load average" in out
