"""Bad CLI input: exit status 2, one line on stderr (``somik: error: ...``), no traceback, and the
files a previous run saved are left as they were."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from somik.cli import run
from somik.data import bundled_urdf

SENTINEL = "saved by an earlier run\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A good traj.csv from a tiny run, and a collection of bad input files."""
    folder = tmp_path_factory.mktemp("inputs")
    traj = folder / "traj.csv"
    assert run(["learn", "--rows", "3", "--cols", "3", "--iterations", "300", "--schedule",
                "fast", "--out", str(traj), "--quiet"]) == 0
    header, *rows = traj.read_text(encoding="utf-8").splitlines()
    made = {"traj": traj}

    def write(name: str, text: str | bytes) -> None:
        path = folder / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        made[name] = path

    write("nan.csv", "\n".join([header, rows[0].replace(rows[0].split(",")[2], "nan", 1),
                                *rows[1:]]) + "\n")
    write("reversed.csv", "\n".join([header, *reversed(rows)]) + "\n")
    write("header.csv", "\n".join(["s,a,b,c,d", *rows]) + "\n")
    write("short.csv", "\n".join([header, rows[0][: len(rows[0]) // 2], *rows[1:]]) + "\n")
    write("empty.csv", "")
    write("binary.csv", b"\x00\xff\xfe" * 100)
    write("corrupt.toml", "[learning\nrows = 3\n")
    write("unknown.toml", "[learning]\nrowz = 3\n")
    write("badgain.toml", "[tracking]\nkp = -1\n")
    write("nonincreasing.toml", "[[schedule]]\nuntil = 10\nN = 1\nalpha = 0.5\n"
          "[[schedule]]\nuntil = 5\nN = 0\nalpha = 0.5\n")
    write("alpha0.toml", "[[schedule]]\nuntil = 10\nN = 1\nalpha = 0\n")
    write("notxml.urdf", "this is not xml")
    write("truncated.urdf", bundled_urdf().read_text(encoding="utf-8")[:3000])
    write("fixed.urdf", '<robot name="r"><link name="a"/><link name="b"/><joint name="j" '
          'type="fixed"><parent link="a"/><child link="b"/></joint></robot>')
    write("secret.txt", "TOP-SECRET-4711")
    write("xxe.urdf", f'<!DOCTYPE robot [<!ENTITY x SYSTEM "{(folder / "secret.txt").as_uri()}">]>'
          '<robot name="&x;"><link name="a"/></robot>')
    return made



def F(name: str) -> str:
    """Placeholder for the path of the input file ``name`` (filled in by the test)."""
    return f"@{name}"


BAD = [
    # somik learn
    (["learn", "--rows", "0"], "learning.rows must be an integer in [1, 10000], got 0"),
    (["learn", "--rows", "200", "--cols", "200"], "has 40000 neurons; at most 10000"),
    (["learn", "--iterations", "0"], "learning.iterations must be an integer in [1, "),
    (["learn", "--iterations", "-5"], "got -5"),
    (["learn", "--start", "0.3", "0", "0.5", "--end", "0.3", "0", "0.5"], "must differ"),
    (["learn", "--start", "nan", "0", "0.5"], "path.start must be a finite number, got nan"),
    (["learn", "--end", "inf", "0", "0.5"], "path.end must be a finite number, got inf"),
    (["learn", "--phi-end", "nan"], "path.phi_end_deg must be a finite number"),
    (["learn", "--start", "1e300", "0", "0"], "within +-1000 m"),
    (["learn", "--schedule", "bogus"], "neither a preset (paper, fast, unsuitable)"),
    (["learn", "--schedule", F("nonincreasing.toml")], "row 2 has until=5 after 10"),
    (["learn", "--schedule", F("alpha0.toml")], "alpha must be in (0, 1]"),
    (["learn", "--samples", "1"], "readout.samples must be an integer in [2, "),
    (["learn", "--seed", "-1"], "learning.seed must be an integer in [0, "),
    (["learn", "--urdf", "/nonexistent/arm.urdf"], "does not exist"),
    (["learn", "--urdf", F("notxml.urdf")], "not well-formed XML"),
    (["learn", "--urdf", F("truncated.urdf")], "not well-formed XML"),
    (["learn", "--urdf", F("fixed.urdf")], "has no revolute or continuous joint"),
    (["learn", "--urdf", F("xxe.urdf")], "declares XML entities; they are not allowed"),
    (["learn", "--urdf", "/dev/zero"], "is not a regular file"),
    (["learn", "--config", "/nonexistent.toml"], "config file /nonexistent.toml does not exist"),
    (["learn", "--config", F("corrupt.toml")], "not valid TOML"),
    (["learn", "--config", F("unknown.toml")], "unknown key rowz in [learning]; valid keys"),
    (["learn", "--out", "/"], "is a directory; give a file name"),
    # somik track
    (["track", "--duration", "0"], "tracking.duration_s must be > 0 s, got 0.0"),
    (["track", "--duration", "-1"], "tracking.duration_s must be > 0 s, got -1.0"),
    (["track", "--duration", "nan"], "tracking.duration_s must be a finite number"),
    (["track", "--kp", "-1"], "tracking.kp values must be >= 0, got -1.0"),
    (["track", "--kd", "-1"], "tracking.kd values must be >= 0, got -1.0"),
    (["track", "--kp", "1", "2", "--trajectory", F("traj")], "needs 1 value or 4 (one per joint)"),
    (["track", "--rate", "0"], "tracking.rate_hz must be in [50, 100000] Hz"),
    (["track", "--rate", "nan"], "tracking.rate_hz must be a finite number"),
    (["track", "--rate", "200", "--trajectory", F("traj")],
     "is too low for these motors and gains: the sampled PD loop of joint"),
    (["track", "--config", F("badgain.toml")], "tracking.kp values must be >= 0"),
    (["track", "--trajectory", "/nonexistent.csv"], "does not exist"),
    (["track", "--trajectory", "/dev/zero"], "is not a regular file"),
    (["track", "--trajectory", F("nan.csv")], ""),
    (["track", "--trajectory", F("reversed.csv")], "non-decreasing"),
    (["track", "--trajectory", F("header.csv")], "the header must start with s,waist,"),
    (["track", "--trajectory", F("short.csv")], ""),
    (["track", "--trajectory", F("empty.csv")], ""),
    (["track", "--trajectory", F("binary.csv")], ""),
    (["track", "--trajectory", F("traj"), "--out", "/"], ""),
    # somik figures
    (["figures"], "needs --out DIR (figures) or --table FILE"),
    (["figures", "--out", "/tmp", "--seeds", "0"], "--seeds must be in [1, 100], got 0"),
    (["figures", "--out", "/proc/no/such/figs"], "cannot write figure /proc/no"),
    (["figures", "--table", "/"], "is a directory"),
    # somik serve (fails before it listens)
    (["serve", "--port", "-1"], "--port must be in [0, 65535], got -1"),
    (["serve", "--port", "70000"], "--port must be in [0, 65535], got 70000"),
    (["serve", "--urdf", F("notxml.urdf")], "not well-formed XML"),
    (["serve", "--config", F("corrupt.toml")], "not valid TOML"),
    (["serve", "--host", "no such host!", "--port", "0"], "cannot listen on host"),
    (["serve", "--host", "192.0.2.77", "--port", "0"], "cannot listen on host '192.0.2.77'"),
]


def fill(argv: list[str], files: dict[str, Path]) -> list[str]:
    return [str(files[a[1:]]) if a.startswith("@") else a for a in argv]


@pytest.mark.parametrize(("argv", "message"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_line_and_status_2(
    argv: list[str], message: str, files: dict[str, Path], tmp_path: Path,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)  # somik track writes track.csv here by default
    saved = {name: tmp_path / name for name in ("traj.csv", "metrics.json", "somik.toml",
                                                 "track.csv")}
    for path in saved.values():
        path.write_text(SENTINEL, encoding="utf-8")
    extra = {
        "learn": ["--out", str(saved["traj.csv"]), "--metrics", str(saved["metrics.json"]),
                  "--save-config", str(saved["somik.toml"])],
        "track": ["--metrics", str(saved["metrics.json"])],
    }.get(argv[0], [])
    full = fill(argv, files)
    if "--out" not in full:
        full += extra
    capsys.readouterr()
    assert run(full) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("somik: error: ") and message in lines[0], lines[0]
    assert "Traceback" not in captured.err + captured.out and "TOP-SECRET" not in captured.err
    for path in saved.values():
        assert path.read_text(encoding="utf-8") == SENTINEL, f"{path.name} was touched"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(saved)  # no temporary left


TYRO_BAD = [
    ["learn", "--rows", "abc"],
    ["learn", "--rows"],
    ["learn", "--bogus", "1"],
    ["learn", "--start", "1", "2"],
    ["learn", "--readout", "best"],
    ["track", "--kp", "x"],
    ["bench", "--only", "nothing"],
    ["nosuchcommand"],
]


@pytest.mark.parametrize("argv", TYRO_BAD, ids=[" ".join(a) for a in TYRO_BAD])
def test_unparsable_options_exit_2_without_traceback(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    """tyro rejects these before somik sees them: status 2, its box condensed to one line."""
    assert run(argv) == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err + captured.out
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("somik: error: "), captured.err
    assert "╭" not in lines[0] and "│" not in lines[0] and "'None'" not in lines[0]
    assert "--help" in lines[0]


@pytest.mark.slow
def test_bad_input_in_a_real_process(files: dict[str, Path], tmp_path: Path) -> None:
    """The console script itself: status 2, one line, no traceback (no pytest in between)."""
    for argv in (["learn", "--iterations", "0"], ["track", "--rate", "nan"],
                 ["learn", "--urdf", str(files["xxe.urdf"])], ["serve", "--port", "70000"]):
        proc = subprocess.run([sys.executable, "-m", "somik", *argv], capture_output=True,
                              text=True, cwd=tmp_path, timeout=120)
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.splitlines()) == 1 and proc.stderr.startswith("somik: error: ")
        assert proc.stdout == ""


def test_an_unwritable_output_is_one_line(
    files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["learn", "--rows", "3", "--cols", "3", "--iterations", "50", "--quiet",
            "--out", "/proc/no/such/folder/traj.csv"]
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("somik: error: cannot write") and len(err.splitlines()) == 1


def test_a_wrong_choice_lists_the_choices_in_their_order_once() -> None:
    """A wrong ``--robot`` names the choices in the order the help lists them, whatever the
    interpreter's string hashing (tyro's reading of an optional choice went through a set),
    and says "invalid choice" once."""
    from somik.arms import PUBLISHED_ARMS

    lines = set()
    for seed in ("1", "2", "3"):
        out = subprocess.run(
            [sys.executable, "-m", "somik", "learn", "--robot", "nope"], capture_output=True,
            text=True, timeout=120, env={**os.environ, "PYTHONHASHSEED": seed})
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
        lines.add(out.stderr.strip())
    (line,) = lines  # the same line every run
    assert line.lower().count("invalid choice") == 1, line
    assert ", ".join(repr(name) for name in PUBLISHED_ARMS) in line, line
