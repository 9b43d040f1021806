"""A comparison's file of two runs (``[first.*]`` and ``[second.*]``, the Compare tab's Download
both configs): read whole, learned and tracked by ``somik learn --config`` and ``somik track
--config`` (both runs' numbers equal two separate runs of the same configurations), written by
``--save-config``, and a partial or inconsistent one refused in one line (exit status 2)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from tests.test_compare import assert_close, separate

from somik.arms import ArmSetup
from somik.cli import run
from somik.compare import Second, dumps_comparison, load_runs, loads_pair, loads_second
from somik.config import SomikConfig
from somik.errors import ConfigError
from somik.metrics import LEARN, TRACK, metric, view


def small(seed: int = 4, iterations: int = 1500) -> SomikConfig:
    config = SomikConfig()
    return dataclasses.replace(config, learning=dataclasses.replace(
        config.learning, rows=4, cols=4, iterations=iterations, seed=seed),
        tracking=dataclasses.replace(config.tracking, duration_s=0.8, settle_s=0.2))


def pair_file(tmp_path: Path, first: SomikConfig, second: SomikConfig,
              name: str = "both.toml") -> Path:
    file = tmp_path / name
    file.write_text(dumps_comparison(first, second, ("paper", "other")))
    return file


FIRST = small()
SECOND = dataclasses.replace(small(seed=7, iterations=900),
                             readout=dataclasses.replace(SomikConfig().readout,
                                                         method="waypoints"))
"""A second run that differs in its seed, run length and readout."""


def test_a_file_of_two_runs_reads_back_both_configurations(tmp_path: Path) -> None:
    file = pair_file(tmp_path, FIRST, SECOND)
    assert loads_pair(file.read_text()) == (FIRST, SECOND)
    first, second = load_runs(file)
    assert first == FIRST and second.config(first) == SECOND  # its own seed kept
    assert second.text == "both.toml"
    same_seed = dataclasses.replace(SECOND, learning=dataclasses.replace(SECOND.learning,
                                                                         seed=4))
    _, follows = load_runs(pair_file(tmp_path, FIRST, same_seed, "same.toml"))
    other_seed = dataclasses.replace(FIRST, learning=dataclasses.replace(FIRST.learning,
                                                                         seed=9))
    assert follows.config(other_seed).learning.seed == 9  # the same seed: the first's
    assert loads_second(file.read_text()) == SECOND  # --compare FILE's reading
    uploaded = Second.of_file("both.toml", file.read_bytes())
    assert uploaded.config(FIRST) == SECOND
    assert loads_pair("[learning]\nrows = 3\n") is None  # one configuration
    # a second without [second.robot] and [second.path] stands on the first's
    text = file.read_text()
    cut = text[:text.index("[second.robot]")] + text[text.index("[second.learning]"):]
    moved = dataclasses.replace(FIRST, path=dataclasses.replace(FIRST.path, phi_end_deg=90.0))
    cut = cut.replace("phi_end_deg = 135.0", "phi_end_deg = 90.0")
    first, second = loads_pair(cut)
    assert first.path == moved.path and second.path == moved.path


def printed_values(out: str, name: str) -> dict[str, tuple[str, str]]:
    """The side-by-side table's two numbers (marks dropped) by metric text."""
    rows = {}
    for line in out.splitlines():
        for m in view(name):
            if line.startswith(m.text + " "):
                rows[m.text] = tuple(v.rstrip("*") for v in line[len(m.text):].split())
    return rows


def test_learn_config_of_two_runs_learns_both_as_two_separate_runs(tmp_path: Path,
                                                                    capsys) -> None:
    file = pair_file(tmp_path, FIRST, SECOND)
    saved = tmp_path / "saved.toml"
    assert run(["learn", "--config", str(file), "--out", str(tmp_path / "traj.csv"),
                "--metrics", str(tmp_path / "m.json"), "--save-config", str(saved)]) == 0
    out = capsys.readouterr().out
    assert "paper: 4x4 lattice, 1500 iterations, seed 4, readout refined" in out
    assert "seed 7, readout waypoints" in out
    heading = next(line for line in out.splitlines() if line.startswith("metric"))
    assert heading.split()[:2] == ["metric", "paper"]
    assert heading.endswith("paper (both.toml)")  # the same schedule: named with the file
    arm = ArmSetup.load(FIRST)
    got = [json.loads((tmp_path / name).read_text()) for name in ("m.json", "m-second.json")]
    for values, config in zip(got, (FIRST, SECOND), strict=True):
        readout, _ = separate(arm, config)
        assert_close(values, readout)
        assert values["iterations"] == config.learning.iterations
    printed = printed_values(out, LEARN)
    qe = metric("quantisation_error_m")
    assert printed[qe.text] == tuple(qe.number(v["quantisation_error_m"]) for v in got)
    assert (tmp_path / "traj.csv").is_file() and (tmp_path / "traj-second.csv").is_file()
    assert loads_pair(saved.read_text()) == (FIRST, SECOND)  # --save-config: both


def test_track_config_of_two_runs_tracks_both_as_two_separate_runs(tmp_path: Path,
                                                                    capsys) -> None:
    second = dataclasses.replace(SECOND, tracking=dataclasses.replace(
        SECOND.tracking, gravity_compensation=True))
    file = pair_file(tmp_path, FIRST, second)
    out_csv = tmp_path / "track.csv"
    assert run(["track", "--config", str(file), "--out", str(out_csv),
                "--metrics", str(tmp_path / "t.json")]) == 0
    out = capsys.readouterr().out
    assert "RMS joint error (deg)" in out and "(*: the better of the two)" in out
    arm = ArmSetup.load(FIRST)
    got = [json.loads((tmp_path / name).read_text()) for name in ("t.json", "t-second.json")]
    for values, config in zip(got, (FIRST, second), strict=True):
        _, tracking = separate(arm, config)
        assert_close(values, tracking)
    rms = metric("rms_error_deg")
    assert printed_values(out, TRACK)[rms.text] == tuple(
        rms.number(v["rms_error_deg"]) for v in got)
    assert out_csv.is_file() and (tmp_path / "track-second.csv").is_file()
    assert f"wrote {out_csv}, " in out


def cut_from(text: str, table: str) -> str:
    return text[:text.index(table)]


@pytest.mark.parametrize(("edit", "args", "words"), [
    (lambda t: cut_from(t, "[second.robot]"), (), "needs [first] and [second] tables"),
    (lambda t: t + "[learning]\nrows = 3\n", (), "found [first], [second], [learning]"),
    (lambda t: t.replace("[second.learning]\n", "[second.learning]\nbogus = 1\n"), (),
     "[second]: unknown key bogus in [learning]"),
    (lambda t: t.replace("[second.path]\nstart = [0.0, 0.0, 1.0]",
                         "[second.path]\nstart = [0.0, 0.0, 0.9]"), (),
     "[second.path] differs from [first.path]"),
    (lambda t: t, ("--compare", "unsuitable"), "holds two runs and --compare"),
    (lambda t: t.replace("[first.learning]", "[first.learnin]"), (),
     "[first]: unknown key learnin"),
])
def test_a_bad_file_of_two_runs_is_one_line_and_exit_2(tmp_path: Path, capsys, edit, args,
                                                       words) -> None:
    file = tmp_path / "bad.toml"
    file.write_text(edit(dumps_comparison(FIRST, SECOND, ("a", "b"))))
    for command in (["learn", "--quiet"], ["track"]):
        if args and command[0] == "track":
            continue
        assert run([*command, "--config", str(file), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("somik: error: ") and "\n" not in err, err
        assert words in err, err
    if not args:
        with pytest.raises(ConfigError, match=r"bad\.toml"):
            load_runs(file)


def test_track_config_of_two_runs_refuses_what_tracks_one(tmp_path: Path, capsys) -> None:
    file = pair_file(tmp_path, FIRST, SECOND)
    for extra in (["--trajectory", str(file)], ["--duration", "auto"]):
        assert run(["track", "--config", str(file), *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert "holds two runs" in err and "\n" not in err
