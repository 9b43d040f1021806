"""The metric registry: every metric measured has an entry, and the command line prints each value
as the registry formats it (the app's tables ask the same functions)."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import pytest

from somik import metrics
from somik.cli import run
from somik.metrics import (
    ALL,
    JSON,
    LEARN,
    METRICS,
    PER_JOINT,
    TRACK,
    TRACKING,
    UNITS,
    VIEWS,
    metric,
    rows,
    text,
    to_json,
    view,
)

SHORT = ["--schedule", "fast", "--iterations", "400", "--samples", "15"]


def _summary_lines(out: str) -> list[str]:
    """The metric lines of a summary: ``  label: value``."""
    return [line for line in out.splitlines() if line.startswith("  ")]


def _value(data: dict[str, object], key: str) -> float:
    value = data[key]
    return math.inf if value is None else float(value)  # type: ignore[arg-type]


def _check_printed(out: str, data: dict[str, object], name: str) -> None:
    """Each metric line printed is the registry's label and formatting of the JSON's value, and
    every metric of the view that the JSON holds is printed, in the registry's order."""
    expected = [f"  {m.label}: {m.format(_value(data, m.key))}" for m in view(name)
                if m.key in data]
    assert _summary_lines(out) == expected
    assert len(expected) >= 8


@pytest.fixture(scope="module")
def learned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, dict[str, object]]:
    """One ``somik learn`` run: its trajectory, its printed summary and its metrics file."""
    folder = tmp_path_factory.mktemp("learn")
    traj, data = folder / "traj.csv", folder / "m.json"
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert run(["learn", *SHORT, "--out", str(traj), "--metrics", str(data)]) == 0
    return traj, buffer.getvalue(), json.loads(data.read_text())


def test_learn_prints_the_registrys_text_of_its_json(
    learned: tuple[Path, str, dict[str, object]],
) -> None:
    _, out, data = learned
    _check_printed(out, data, LEARN)
    assert f"  Learning time: {text('learn_time_s', _value(data, 'learn_time_s'))}" in out


def test_track_prints_the_registrys_text_of_its_json(
    learned: tuple[Path, str, dict[str, object]], tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The CLI prints what the app's tracking table shows for the same run: the same keys (the
    app's view is part of the CLI's) and the same formatting (the registry's)."""
    traj, _, _ = learned
    data_file = tmp_path / "track.json"
    capsys.readouterr()
    assert run(["track", "--trajectory", str(traj), "--out", str(tmp_path / "t.csv"),
                "--metrics", str(data_file), "--duration", "1"]) == 0
    out = capsys.readouterr().out
    data = json.loads(data_file.read_text())
    _check_printed(out, data, TRACK)
    gui = rows(TRACKING, {k: _value(data, k) for k in data})
    for heading, number in gui:
        m = next(x for x in view(TRACKING) if x.text == heading)
        assert f"  {m.label}: {number}{' ' + m.unit if m.unit else ''}" in out
    assert {m.key for m in view(TRACKING)} <= {m.key for m in view(TRACK)}


def _has_entry(key: str) -> bool:
    return key in METRICS or any(key.startswith(base + "_") for base in PER_JOINT)


def test_every_metric_measured_has_an_entry(
    learned: tuple[Path, str, dict[str, object]], tmp_path: Path,
) -> None:
    """The keys of the readouts' and lattice's metrics (each readout, with and without a tool
    orientation) and of a tracking run are all in the registry, shown in its JSON view."""
    _, _, data = learned
    keys = set(data) - {"method", "branch"}
    for readout in ("waypoints", "lookup", "refined"):
        file = tmp_path / f"{readout}.json"
        assert run(["learn", *SHORT, "--quiet", "--readout", readout, "--rpy-start", "0", "0",
                    "0", "--metrics", str(file)]) == 0
        keys |= set(json.loads(file.read_text())) - {"method", "branch"}
    track = tmp_path / "track.json"
    traj = learned[0]
    assert run(["track", "--trajectory", str(traj), "--out", str(tmp_path / "t.csv"),
                "--metrics", str(track), "--duration", "0.5"]) == 0
    keys |= set(json.loads(track.read_text()))
    assert {"orientation_error_p95_deg", "waypoints_dropped", "rms_error_deg_elbow",
            "overshoot_deg"} <= keys
    missing = sorted(k for k in keys if not _has_entry(k))
    assert missing == []
    assert all(JSON in metric(k).views for k in keys)


def test_every_entry_reads_in_words_with_a_known_unit() -> None:
    for m in METRICS.values():
        assert m.unit in UNITS, m.key
        assert "_" not in m.label and m.label[0].isupper(), m.key
        assert m.views and m.views <= set(VIEWS), m.key
        assert m.kind in ("number", "count", "yes/no"), m.key
    for name in VIEWS:
        assert view(name), name
    assert all(len(words.split()) >= 1 for words in UNITS.values())
    with pytest.raises(ValueError, match="no metrics view"):
        view("nowhere")


@pytest.mark.parametrize(("key", "value", "shown"), [
    ("tip_ref_deviation_max_m", 0.16062, "160.6 mm"),  # the tip the CLI once printed as 159
    ("overshoot_deg", 4.2113, "4.211 deg"),
    ("overshoot_m", 0.0496, "49.6 mm"),
    ("max_error_rad", math.pi / 2, "90 deg"),
    ("saturation_fraction", 0.25, "25 %"),
    ("dead_units", 10.0, "10 neurons"),
    ("settled", 0.0, "no"),
    ("settling_time_s", math.inf, "n/a"),
    ("tip_error_p95_m", 1e-12, "< 0.001 mm"),
    ("peak_torque_nm", 123456.7, "123457 N m"),
    ("waypoint_max_gap_s", 0.0334, "3.34 % of the path"),
])
def test_text_formats_each_value_once(key: str, value: float, shown: str) -> None:
    assert text(key, value) == shown


def test_rows_of_a_view_and_of_every_metric() -> None:
    values = {"final_tip_error_m": 0.002, "rms_error_deg": 1.5, "rms_error_rad": 0.026,
              "rms_error_deg_elbow": 2.0, "no_such_key": 7.0}
    assert rows(TRACKING, values) == [("RMS joint error (deg)", "1.5"),
                                      ("Final tip error (mm)", "2")]
    everything = rows(ALL, values)
    assert [label for label, _ in everything] == [
        "RMS joint error (deg)", "Final tip error (mm)", "RMS joint error, elbow (deg)",
        "no_such_key"]
    assert metrics.markdown(TRACKING, values, "Tracking metric").splitlines()[:3] == [
        "| Tracking metric | value |", "|---|---|", "| RMS joint error (deg) | 1.5 |"]


def test_json_holds_si_values_and_null_for_inf() -> None:
    data = json.loads(to_json({"settling_time_s": math.inf, "b": 1.0, "a": "x"}))
    assert data == {"settling_time_s": None, "b": 1.0, "a": "x"}
    assert list(data) == ["a", "b", "settling_time_s"]
