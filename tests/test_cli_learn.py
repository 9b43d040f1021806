"""``somik learn``: options merged into the config, outputs written, bad input exits with 2."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import re
import subprocess
import sys
import typing
from pathlib import Path

import pytest

from somik.arms import ArmSetup
from somik.cli import main, run
from somik.cli.flags import effective_config
from somik.cli.learn import run_learning
from somik.config import LearningConfig, SomikConfig, load_config, loads_config
from somik.path import PtpPath
from somik.schedule import PRESETS, apply_preset

SHORT = ["--schedule", "fast", "--iterations", "300", "--quiet"]


def test_outputs_are_written(tmp_path: Path) -> None:
    out, metrics = tmp_path / "traj.csv", tmp_path / "metrics.json"
    main(["learn", *SHORT, "--samples", "12", "--out", str(out), "--metrics", str(metrics)])
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 12
    assert list(rows[0]) == [
        "s", "waist", "shoulder", "elbow", "wrist", "x", "y", "z", "qx", "qy", "qz", "qw",
        "orientation_residual_deg", "phi", "reachable", "residual_m",
    ]
    assert [float(r["s"]) for r in rows] == pytest.approx([k / 11 for k in range(12)])
    data = json.loads(metrics.read_text())  # strict JSON: no NaN
    assert data["method"] == "refined"
    assert data["branch"] in ("elbow-up", "elbow-down")
    assert data["iterations"] == 300
    assert data["samples"] == 12
    # the paper's start point is out of reach: flagged, with its 0.03 m residual
    assert rows[0]["reachable"] == "0"
    assert float(rows[0]["residual_m"]) == pytest.approx(0.03, abs=1e-6)
    assert data["unreachable_fraction"] == pytest.approx(
        sum(r["reachable"] == "0" for r in rows) / 12
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "traj.csv"]


def test_waypoints_readout_writes_one_row_per_kept_neuron(tmp_path: Path) -> None:
    out, metrics = tmp_path / "wp.csv", tmp_path / "m.json"
    main(["learn", *SHORT, "--rows", "4", "--cols", "5", "--readout", "waypoints",
          "--out", str(out), "--metrics", str(metrics)])
    rows = list(csv.DictReader(out.open()))
    data = json.loads(metrics.read_text())
    assert data["method"] == "waypoints"
    assert len(rows) == 20 - data["waypoints_dropped"]
    s = [float(r["s"]) for r in rows]
    assert s == sorted(s)


def test_summary_is_printed(capsys: pytest.CaptureFixture[str]) -> None:
    main(["learn", "--schedule", "fast", "--iterations", "200", "--samples", "5"])
    text = capsys.readouterr().out
    assert "learned 10x10 lattice, 200 iterations, seed 0" in text
    assert "readout refined: 5 samples, elbow-" in text
    assert "  Unreachable samples: " in text


def test_flat_options_reach_the_config() -> None:
    cfg = effective_config(
        SomikConfig(), start=(0.1, 0.2, 0.7), end=(0.3, -0.1, 0.4), phi_start=10.0,
        phi_end=90.0, rows=6, cols=7, iterations=1234, seed=5, readout="lookup", samples=33,
        urdf=Path("arm.urdf"),
    )
    assert cfg.path.start == (0.1, 0.2, 0.7) and cfg.path.end == (0.3, -0.1, 0.4)
    assert (cfg.path.phi_start_deg, cfg.path.phi_end_deg) == (10.0, 90.0)
    assert (cfg.learning.rows, cfg.learning.cols) == (6, 7)
    assert (cfg.learning.iterations, cfg.learning.seed) == (1234, 5)
    assert (cfg.readout.method, cfg.readout.samples) == ("lookup", 33)
    assert cfg.robot.urdf == "arm.urdf"
    assert effective_config(SomikConfig()) == SomikConfig()


def test_schedule_sets_its_length_unless_iterations_given(tmp_path: Path) -> None:
    cfg = effective_config(SomikConfig(), schedule="fast")
    assert cfg.learning == apply_preset(SomikConfig().learning, "fast")
    assert cfg.learning.iterations == PRESETS["fast"].iterations
    unsuitable = effective_config(SomikConfig(), schedule="unsuitable", seed=4).learning
    assert (unsuitable.sampling, unsuitable.seed) == ("cycle", 4)  # the whole preset
    assert effective_config(SomikConfig(), schedule="fast", iterations=77).learning.iterations == 77
    table = tmp_path / "s.toml"
    table.write_text("[[schedule]]\nuntil = 50\nN = 2\nalpha = 0.3\n"
                     "[[schedule]]\nuntil = 80\nN = 0\nalpha = 0.1\n")
    cfg = effective_config(SomikConfig(), schedule=str(table))
    assert [p.until for p in cfg.learning.schedule] == [50, 80]
    assert cfg.learning.iterations == 80


def test_config_file_then_options(tmp_path: Path) -> None:
    file = tmp_path / "c.toml"
    file.write_text("[learning]\nrows = 3\nseed = 9\n[readout]\nsamples = 4\n")
    saved = tmp_path / "effective.toml"
    main(["learn", *SHORT, "--config", str(file), "--seed", "2", "--save-config", str(saved)])
    cfg = load_config(saved)
    assert (cfg.learning.rows, cfg.learning.seed) == (3, 2)  # file, then option
    assert cfg.readout.samples == 4
    assert cfg.learning.cols == 10  # neither: the default
    assert cfg == loads_config(saved.read_text())


def test_progress_bar_in_chunks() -> None:
    cfg = effective_config(SomikConfig(), schedule="fast", iterations=90)
    stream = io.StringIO()
    snap, seconds = run_learning(ArmSetup.load(cfg), stream, chunks=4)
    text = stream.getvalue()
    assert snap.iteration == 90 and seconds > 0
    updates = text.split("\r")[1:]
    assert [u.split()[-1] for u in updates] == ["0/90", "23/90", "46/90", "69/90", "90/90"]
    assert text.endswith("90/90\n")
    assert "learning [########################################]" in updates[-1]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--rows", "0"], "learning.rows must be an integer in [1, 10000], got 0"),
        (["--samples", "1"], "readout.samples must be an integer in [2, 100000], got 1"),
        (["--schedule", "slow"], "is neither a preset"),
        (["--start", "0.485", "0", "0.321"], "path.start and path.end must differ"),
        (["--phi-end", "nan"], "path.phi_end_deg must be a finite number"),
        (["--rpy-start", "0", "nan", "0"], "path.rpy_start_deg must be a finite number"),
        (["--rpy-end", "0", "0", "1e9"], "ten turns"),
        (["--orient", "wrist"], "orient"),
        (["--config", "missing.toml"], "config file missing.toml does not exist"),
        (["--urdf", "missing.urdf"], "missing.urdf"),
    ],
)
def test_bad_input_is_one_line_and_status_2(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["learn", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("somik: error: ") and err.count("\n") == 1
    assert message in err
    assert list(tmp_path.iterdir()) == []


def test_out_into_a_directory_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["learn", *SHORT, "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "--out" in capsys.readouterr().err


def test_subprocess_exit_status_and_no_traceback() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "somik", "learn", "--iterations", "0"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "somik: error: learning.iterations must be an integer in [1, 10000000], got 0 (on the "
        "command line: --iterations)"
    ]
    assert proc.stdout == ""


def test_readout_choice_is_checked_by_tyro() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "somik", "learn", "--readout", "nearest"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "nearest" in proc.stderr


def test_degrees_become_radians_in_the_path() -> None:
    cfg = effective_config(SomikConfig(), phi_start=30.0, phi_end=60.0)
    path = PtpPath.from_config(cfg.path)
    assert path.phi_start == pytest.approx(math.radians(30.0))
    assert path.phi_end == pytest.approx(math.radians(60.0))


# --------------------------------------------------------------------------------------------
# Every learning option on the command line


LEARNING_FLAGS = {
    "schedule": "--schedule", "orientation_weight_m_per_rad": "--orientation-weight",
}
"""The learning fields whose flag is not the field's own name (the rest: --rows for rows)."""


def _learn_help(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("COLUMNS", "100")  # one column of groups (wider, rich puts two side by side)
    assert run(["learn", "--help"]) == 0
    return " ".join(capsys.readouterr().out.replace("│", " ").split())


def test_every_learning_option_has_a_flag_with_its_choices(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each LearningConfig field is a flag of somik learn; a field with a list of choices shows
    that list (the configuration's Literal, the one the check accepts) and every choice is
    explained in words."""
    text = _learn_help(capsys, monkeypatch)
    hints = typing.get_type_hints(LearningConfig)
    for field in dataclasses.fields(LearningConfig):
        flag = LEARNING_FLAGS.get(field.name, "--" + field.name.replace("_", "-"))
        assert f" {flag} " in text, flag
        if typing.get_origin(hints[field.name]) is typing.Literal:
            names = typing.get_args(hints[field.name])
            assert f"{flag} {{{','.join(names)}}}" in text
            said = text.split(f"{flag} {{{','.join(names)}}}", 1)[1][:700]
            for name in names:  # "name: ..." or "name (default...): ..."
                assert re.search(rf"\b{name}( \(default[^)]*\))?:", said), (flag, name)
    assert "--orientation-weight M/RAD" in text and "--damping M " in text


def _run(args: list[str], tmp_path: Path, name: str) -> tuple[dict, SomikConfig]:
    metrics, saved = tmp_path / f"{name}.json", tmp_path / f"{name}.toml"
    assert run(["learn", "--quiet", "--readout", "lookup", "--samples", "20", *args,
                "--metrics", str(metrics), "--save-config", str(saved)]) == 0
    data = json.loads(metrics.read_text())
    data.pop("learn_time_s")
    return data, load_config(saved)


@pytest.mark.parametrize(("args", "field", "value"), [
    (["--initial-angles", "middle"], "initial_angles", "middle"),
    (["--sampling", "sweep"], "sampling", "sweep"),
    (["--sampling", "cycle", "--cycle-samples", "7"], "cycle_samples", 7),
    (["--neighbourhood-n", "area"], "neighbourhood_n", "area"),
    (["--neighbourhood", "gaussian"], "neighbourhood", "gaussian"),
    (["--distance", "euclidean"], "distance", "euclidean"),
    (["--realisation", "dls"], "realisation", "dls"),
    (["--realisation", "dls", "--damping", "0.3"], "damping", 0.3),
])
def test_a_learning_flag_reaches_the_config_and_changes_the_run(
    args: list[str], field: str, value: object, tmp_path: Path
) -> None:
    default, _ = _run(["--iterations", "2000"], tmp_path, "default")
    changed, cfg = _run(["--iterations", "2000", *args], tmp_path, "changed")
    assert getattr(cfg.learning, field) == value
    assert changed != default
    if field == "damping":  # against dls with its default damping
        assert changed != _run(["--iterations", "2000", "--realisation", "dls"], tmp_path,
                               "dls")[0]


def test_a_flag_replaces_the_presets_sample_order(tmp_path: Path) -> None:
    _, cfg = _run(["--schedule", "unsuitable", "--sampling", "random"], tmp_path, "mixed")
    assert cfg.learning.sampling == "random"
    assert cfg.learning.schedule == PRESETS["unsuitable"].phases  # the rest of the preset


def test_neighbourhood_n_radius_leaves_more_dead_units_as_documented(tmp_path: Path) -> None:
    """docs/algorithm.md: width (default) leaves about 10 % dead units, radius about a third."""
    width, _ = _run([], tmp_path, "width")
    radius, _ = _run(["--neighbourhood-n", "radius"], tmp_path, "radius")
    assert width["dead_units"] <= 12 and radius["dead_units"] >= 2 * width["dead_units"]
    assert radius["neurons_within_1cm_fraction"] < width["neurons_within_1cm_fraction"]


def test_initial_angles_flag_does_what_its_help_says(tmp_path: Path) -> None:
    """auto is uniform (eq. (6)) on the paper's arm and middle on an arm that learns its
    tool's orientation; from uniform starts many of the Panda's neurons end off the path."""
    bundled_auto, _ = _run([], tmp_path, "bundled_auto")
    assert _run(["--initial-angles", "uniform"], tmp_path, "bundled_uniform")[0] == bundled_auto
    assert _run(["--initial-angles", "middle"], tmp_path, "bundled_middle")[0] != bundled_auto
    pytest.importorskip("cmeel", reason="the Panda comes from example-robot-data")
    auto, _ = _run(["--robot", "panda"], tmp_path, "panda_auto")
    assert _run(["--robot", "panda", "--initial-angles", "middle"], tmp_path,
                "panda_middle")[0] == auto
    uniform, cfg = _run(["--robot", "panda", "--initial-angles", "uniform"], tmp_path,
                        "panda_uniform")
    assert cfg.learning.initial_angles == "uniform"
    assert auto["neurons_within_1cm_fraction"] >= 0.95 and auto["dead_units"] <= 10
    assert uniform["neurons_within_1cm_fraction"] < 0.8 and uniform["dead_units"] >= 30


def test_orientation_weight_counts_only_where_the_orientation_is_learned(
    tmp_path: Path,
) -> None:
    """The paper's arm learns its principal axis by eq. (10), not by the weight; on the Panda
    a larger weight matches the tool's orientation more closely."""
    assert (_run(["--orientation-weight", "1.0"], tmp_path, "bundled_heavy")[0]
            == _run([], tmp_path, "bundled")[0])
    pytest.importorskip("cmeel", reason="the Panda comes from example-robot-data")
    # the neurons' own orientations (the lookup holding each): what the weight learns
    nearest = ["--robot", "panda", "--lookup-angles", "nearest"]
    light, _ = _run(nearest, tmp_path, "panda")
    heavy, cfg = _run([*nearest, "--orientation-weight", "1.0"], tmp_path, "panda_heavy")
    assert cfg.learning.orientation_weight_m_per_rad == 1.0
    assert heavy["orientation_error_p95_deg"] < 0.1 * light["orientation_error_p95_deg"]
