"""somik.figures and somik.metrics_table: the figures' data, the PNGs, the generated table."""

from __future__ import annotations

import dataclasses
import math
import re
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from somik import metrics_table
from somik.arms import ArmSetup
from somik.cli import main
from somik.config import TABLE_1, LearningConfig, SomikConfig, TrackingConfig
from somik.errors import SomikError
from somik.figures import (
    FIG5_ITERATIONS,
    FIGURE_FILES,
    calculated_trajectories,
    learning_process,
    make_figures,
    pd_tracking,
    plane_coordinates,
    readouts,
    render_calculated_trajectories,
    render_tip_error,
    tip_errors,
    trained,
)
from somik.schedule import Schedule, apply_preset
from somik.som import SomEngine

ROOT = Path(__file__).resolve().parents[1]

QUICK = SomikConfig(
    learning=LearningConfig(iterations=2_000),
    tracking=TrackingConfig(duration_s=0.5, settle_s=0.1, rate_hz=500.0),
)
"""A short run: Table 1 up to 2000 iterations, 0.6 s of tracking at 500 Hz."""


@pytest.fixture(scope="module")
def setup() -> ArmSetup:
    return ArmSetup.load(SomikConfig())


@pytest.fixture(scope="module")
def quick_figures(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The figures of QUICK."""
    return make_figures(QUICK, tmp_path_factory.mktemp("figures"))


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


# ---------------------------------------------------------------------------------------------
# Fig. 5


def test_learning_process_shows_exactly_the_papers_iterations(setup: ArmSetup) -> None:
    data = learning_process(setup)
    assert FIG5_ITERATIONS == (0, 100, 500, 1_000, 2_000, 5_000, 10_000, 20_000)
    assert data.iterations.tolist() == list(FIG5_ITERATIONS)
    assert data.tip.shape == (8, 10, 10, 2) and data.wrist.shape == (8, 10, 10, 2)
    # the schedule of the last iteration done (iteration t-1): Table 1 row by row
    assert data.radius.tolist() == [20, 20, 16, 11, 7, 3, 0, 0]
    assert data.alpha.tolist() == [0.35, 0.35, 0.25, 0.2, 0.15, 0.1, 0.1, 0.05]
    schedule = Schedule(TABLE_1)
    for it, r, a in zip(data.iterations[1:], data.radius[1:], data.alpha[1:], strict=True):
        assert schedule.at(int(it) - 1) == (r, a)
    # learning gets the lattice onto the path: the SOM's own error falls 50-fold
    assert data.quantisation_error[-1] < data.quantisation_error[0] / 50


def test_learning_process_frames_are_the_engines_lattice(setup: ArmSetup) -> None:
    data = learning_process(setup, (0, 100, 700))
    engine = SomEngine(setup.chain, setup.path, setup.config.learning)
    for k, it in enumerate((0, 100, 700)):
        snap = engine.step(it - engine.iteration)
        # the paper's path lies in the x-z plane (waist 0): the arm-plane r is world x
        np.testing.assert_allclose(data.tip[k], snap.p_tip[..., [0, 2]], atol=1e-12)
        np.testing.assert_allclose(data.wrist[k], snap.p_wrist[..., [0, 2]], atol=1e-12)
        tip, wrist = plane_coordinates(setup, snap)
        np.testing.assert_array_equal(data.tip[k], tip)
        np.testing.assert_array_equal(data.wrist[k], wrist)
    # the path drawn runs from the start to the end point (x, z)
    np.testing.assert_allclose(data.path[0], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(data.path[-1], [0.485, 0.321], atol=1e-12)


@pytest.mark.parametrize("iterations", [(), (0, 0), (100, 50), (-1, 5), (0, 20_001)])
def test_learning_process_refuses_bad_iterations(setup: ArmSetup, iterations: tuple) -> None:
    with pytest.raises(SomikError, match=r"increase within \[0, 20000\]"):
        learning_process(setup, iterations)


# ---------------------------------------------------------------------------------------------
# Fig. 6, Fig. 7 and the tip errors


def test_calculated_trajectories_are_the_waypoints_readouts(setup: ArmSetup) -> None:
    data = calculated_trajectories(setup)
    assert data.presets == ("paper", "unsuitable")
    for k, name in enumerate(data.presets):
        assert np.all(np.diff(data.s[k]) >= 0), "waypoints sorted along the path"
        assert data.q[k].shape == (len(data.s[k]), 4)
        assert len(data.s[k]) <= 100  # at most one waypoint per neuron
        learning = apply_preset(setup.config.learning, name)
        assert learning.iterations == learning.schedule[-1].until
        assert learning.seed == setup.config.learning.seed
    # the teaching point of Fig. 6: the unsuitable schedule's waypoints have dense and sparse
    # parts (uneven spacing, large gaps), the paper's are spread evenly along the path
    paper, unsuitable = 0, 1
    assert data.spacing_cv[unsuitable] > 1.5 * data.spacing_cv[paper]
    assert data.max_gap_s[unsuitable] > 1.5 * data.max_gap_s[paper]
    gaps = np.diff(data.s[unsuitable])
    assert data.spacing_cv[unsuitable] == pytest.approx(np.std(gaps) / np.mean(gaps))


def test_tip_errors_follow_the_readouts(setup: ArmSetup) -> None:
    trajectories = readouts(setup, trained(setup))
    data = tip_errors(trajectories)
    assert data.methods == ("waypoints", "lookup", "refined")
    refined = data.residual_m[2][data.reachable[2]]
    assert np.max(refined) < 1e-6  # the refinement solves the reachable samples exactly
    assert np.median(data.residual_m[1]) > 1e-4  # the lookup keeps the lattice's error
    np.testing.assert_array_equal(data.s[0], trajectories["waypoints"].s)


# ---------------------------------------------------------------------------------------------
# The PNGs


def test_figures_are_pngs_of_a_sensible_size(quick_figures: dict[str, Path]) -> None:
    assert set(quick_figures) == set(FIGURE_FILES)
    for name, path in quick_figures.items():
        assert path.name == FIGURE_FILES[name] and path.is_file()
        width, height = _png_size(path)
        assert 500 <= width <= 2500 and 300 <= height <= 1500, (name, width, height)
        assert b"Software" not in path.read_bytes()  # no version or date metadata


def test_same_seed_gives_the_same_data_and_bytes(
    quick_figures: dict[str, Path], tmp_path: Path
) -> None:
    setup = ArmSetup.load(QUICK)
    # the data of every figure, computed again from the seed: identical arrays
    a, b = learning_process(setup, (0, 100, 2_000)), learning_process(setup, (0, 100, 2_000))
    np.testing.assert_array_equal(a.tip, b.tip)
    tracks = [pd_tracking(setup, readouts(setup, trained(setup))) for _ in range(2)]
    for k in range(2):
        np.testing.assert_array_equal(tracks[0].q[k], tracks[1].q[k])
    # and the same PNG bytes (the same installation draws the same pixels)
    path = render_calculated_trajectories(calculated_trajectories(setup), tmp_path / "f6.png")
    assert path.read_bytes() == quick_figures["calculated_trajectories"].read_bytes()
    path = render_tip_error(tip_errors(readouts(setup, trained(setup))), tmp_path / "err.png")
    assert path.read_bytes() == quick_figures["tip_error"].read_bytes()


def test_another_seed_gives_another_lattice() -> None:
    other = dataclasses.replace(QUICK, learning=dataclasses.replace(QUICK.learning, seed=7))
    data = learning_process(ArmSetup.load(other), (0,))
    base = learning_process(ArmSetup.load(QUICK), (0,))
    assert not np.allclose(data.tip, base.tip)


def test_missing_matplotlib_is_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(SomikError, match=r"pip install 'somik\[figures\]'") as info:
        make_figures(QUICK, tmp_path / "figs")
    assert "\n" not in str(info.value)
    assert not (tmp_path / "figs").exists()


def test_out_must_be_a_folder(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(SomikError, match="must be a directory"):
        make_figures(QUICK, tmp_path / "file")


# ---------------------------------------------------------------------------------------------
# The metrics table


def _measurement(preset: str, method: str, seed: int, tip_m: float) -> metrics_table.Measurement:
    keys = [k for k, _, _ in metrics_table.LATTICE_COLUMNS + metrics_table.READOUT_COLUMNS]
    m = dict.fromkeys(keys, 0.5)
    m["tip_error_p95_m"] = tip_m
    return metrics_table.Measurement(preset, method, seed, m)


def test_markdown_takes_medians_and_marks_round_off() -> None:
    rows = [
        _measurement("paper", "lookup", 0, 0.001),
        _measurement("paper", "lookup", 1, 0.004),
        _measurement("paper", "lookup", 2, 0.002),
        _measurement("paper", "refined", 0, 1e-16),
        _measurement("paper", "refined", 1, 2e-16),
        _measurement("paper", "refined", 2, 3e-16),
    ]
    text = metrics_table.markdown(rows)
    assert text.startswith("Medians over 3 seeds (0, 1, 2)")
    lines = text.splitlines()
    lookup = next(line for line in lines if "`lookup`" in line).split(" | ")
    refined = next(line for line in lines if "`refined`" in line).split(" | ")
    assert lookup[2] == "2"  # median of 1, 4, 2 mm
    assert refined[2] == "< 1e-06"
    assert "Learning time" not in text  # machine-dependent, left out of the docs
    assert "Learning time" in metrics_table.markdown(rows, timing=True)
    lattice = next(line for line in lines if line.startswith("| `paper` | 20,000"))
    assert lattice.split(" | ")[2] == "500"  # 0.5 m quantisation error, in mm


def test_replace_block_keeps_the_rest() -> None:
    B, E = metrics_table.BEGIN, metrics_table.END
    text = f"# Title\n\nintro\n{B}\nold\ntable\n{E}\n\nafter\n"
    new = metrics_table.replace_block(text, "new\n")
    assert new == f"# Title\n\nintro\n{B}\nnew\n{E}\n\nafter\n"
    for bad in ("no markers\n", f"{E}\n{B}\n", f"{B}\n{B}\n{E}\n"):
        with pytest.raises(SomikError, match="exactly one line"):
            metrics_table.replace_block(bad, "x\n")


def test_update_file_creates_and_rewrites(tmp_path: Path) -> None:
    target = tmp_path / "metrics.md"
    metrics_table.update_file(target, "one\n")
    assert target.read_text() == f"{metrics_table.BEGIN}\none\n{metrics_table.END}\n"
    metrics_table.update_file(target, "two\n")
    assert "two" in target.read_text() and "one" not in target.read_text()
    with pytest.raises(SomikError, match="is a directory"):
        metrics_table.update_file(tmp_path, "x\n")


def test_measure_is_deterministic_and_ranks_the_presets() -> None:
    a = metrics_table.measure(QUICK, presets=("paper", "unsuitable"), seeds=(0,))
    b = metrics_table.measure(QUICK, presets=("paper", "unsuitable"), seeds=(0,))
    assert [(m.preset, m.method, m.seed) for m in a] == [
        (p, r, 0) for p in ("paper", "unsuitable") for r in ("waypoints", "lookup", "refined")
    ]
    assert metrics_table.markdown(a) == metrics_table.markdown(b)
    by = {(m.preset, m.method): m.metrics for m in a}
    spacing = "waypoint_spacing_cv"
    assert by["unsuitable", "waypoints"][spacing] > by["paper", "waypoints"][spacing]
    assert by["paper", "refined"]["tip_error_p95_m"] < 1e-6


def test_cli_needs_out_or_table(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["figures"])
    assert info.value.code == 2
    assert "needs --out DIR" in capsys.readouterr().err


def test_cli_writes_the_table_into_a_file(tmp_path: Path) -> None:
    target = tmp_path / "doc.md"
    target.write_text(f"text\n{metrics_table.BEGIN}\n{metrics_table.END}\nmore\n")
    main(["figures", "--table", str(target), "--seeds", "1"])
    text = target.read_text()
    assert text.startswith("text\n") and text.endswith("more\n")
    assert "Medians over 1 seed (0)" in text
    assert len(re.findall(r"^\| `(paper|fast|unsuitable)` \| `", text, re.M)) == 9


def test_the_table_needs_no_matplotlib(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    main(["figures", "--table", str(tmp_path / "t.md"), "--seeds", "1"])
    assert (tmp_path / "t.md").read_text().startswith(metrics_table.BEGIN)
    with pytest.raises(SystemExit) as info:
        main(["figures", "--out", str(tmp_path / "figs")])
    assert info.value.code == 2


TABLE_RTOL = 0.05
"""How far a number of docs/algorithm.md's metrics table may be from the one measured now
(relative). The table's medians come from runs whose last bits depend on the CPU's C library
(sin, cos) and BLAS, and the ``unsuitable`` preset's lattice folds chaotically: glibc's non-FMA
variant (``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-AVX``) moved its dead units from 38 to
37 % and its PD RMS joint error from 7.65 to 7.52 deg (under 3 %) and left every other cell as
printed; a change to what is measured moves cells by more."""


def _cells(table: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()]


def _close(a: str, b: str) -> bool:
    """Two cells of the table: the same text, or numbers within :data:`TABLE_RTOL`."""
    try:
        x, y = float(a.replace(",", "")), float(b.replace(",", ""))
    except ValueError:
        return a == b
    return math.isclose(x, y, rel_tol=TABLE_RTOL)


def test_docs_show_what_somik_figures_makes() -> None:
    """docs/algorithm.md embeds exactly the images `somik figures` writes, and its metrics
    table is the one the command generates now, every number to within :data:`TABLE_RTOL`
    (rerun `somik figures --table docs/algorithm.md` after changing what it measures)."""
    text = (ROOT / "docs" / "algorithm.md").read_text(encoding="utf-8")
    images = set(re.findall(r"\]\(figures/([^)]+\.png)\)", text))
    assert images == set(FIGURE_FILES.values())
    assert "somik figures --out docs/figures" in text
    table = metrics_table.markdown(metrics_table.measure(SomikConfig()))
    committed = text.split(metrics_table.BEGIN + "\n", 1)[1].split(metrics_table.END, 1)[0]
    stale = "docs/algorithm.md's metrics table is stale: run somik figures --table " \
            "docs/algorithm.md"
    got, want = _cells(table.strip()), _cells(committed.strip())
    assert [len(row) for row in got] == [len(row) for row in want], stale
    for row, want_row in zip(got, want, strict=True):
        assert all(map(_close, row, want_row)), f"{stale}: {row} != {want_row}"
