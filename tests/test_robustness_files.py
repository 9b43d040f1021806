"""Hostile input, round two (issue 14): the files somik writes, and the input that used to reach
a traceback or break a later step. Special files live in a temporary folder (a FIFO, a symlink,
and character devices only where the test may create them); no real /dev node is touched."""

from __future__ import annotations

import os
import shutil
import stat
import threading
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from somik.cli import run
from somik.config import (
    MAX_TOML_DEPTH,
    SomikConfig,
    check_outputs,
    config_from_dict,
    dumps_config,
    load_config,
    loads_config,
    write_output,
)
from somik.data import bundled_urdf
from somik.errors import ConfigError, ScheduleError, SomikError, one_line
from somik.schedule import load_schedule

TINY = ["--rows", "3", "--cols", "3", "--iterations", "300", "--schedule", "fast", "--quiet"]



def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("somik: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


# --------------------------------------------------------------------------------------------
# 1. special files are written through, never replaced; a symlink is followed


def test_a_fifo_is_written_through_and_stays_a_fifo(tmp_path: Path) -> None:
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    payload = b"a" * 200_000  # more than a pipe's buffer: the writer must wait for the reader
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # a reader is there from now on
    got = bytearray()

    def drain() -> None:
        while len(got) < len(payload):
            try:
                got.extend(os.read(reader, 65536))
            except BlockingIOError:
                threading.Event().wait(0.001)

    thread = threading.Thread(target=drain, daemon=True)
    thread.start()
    try:
        write_output(fifo, payload)
        thread.join(timeout=30)
    finally:
        os.close(reader)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and bytes(got) == payload


def test_a_fifo_nobody_reads_is_one_line_and_no_run_is_saved(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The issue's repro (``--out f`` on a FIFO); --save-config is written only after the run
    and its outputs succeed, so this run leaves no config behind."""
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    saved = tmp_path / "somik.toml"
    assert run(["learn", *TINY, "--out", str(fifo), "--save-config", str(saved)]) == 2
    assert "is a FIFO that no process is reading" in one_error_line(capsys)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert not saved.exists()


def test_a_symlink_is_followed_and_its_target_written(tmp_path: Path) -> None:
    target = tmp_path / "real.csv"
    target.write_text("old")
    target.chmod(0o640)
    link = tmp_path / "link.csv"
    link.symlink_to(target.name)
    assert run(["learn", *TINY, "--out", str(link)]) == 0
    assert link.is_symlink() and os.readlink(link) == target.name
    assert target.read_text().startswith("s,")
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to("made-by-somik.csv")
    write_output(dangling, "x")
    assert dangling.is_symlink() and (tmp_path / "made-by-somik.csv").read_text() == "x"


def make_device(tmp_path: Path, name: str, minor: int) -> Path:
    """A character device node in ``tmp_path`` with the numbers of /dev/null (1, 3) or /dev/full
    (1, 7), where this process may create and open one (root, a folder without nodev)."""
    node = tmp_path / name
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, minor))
        os.close(os.open(node, os.O_WRONLY))
    except OSError as exc:
        pytest.skip(f"cannot make a character device here: {exc.strerror}")
    return node


def test_a_character_device_is_written_through(tmp_path: Path) -> None:
    null = make_device(tmp_path, "null", 3)
    assert run(["learn", *TINY, "--out", str(null), "--metrics", str(null)]) == 0
    assert stat.S_ISCHR(os.lstat(null).st_mode)


def test_a_full_disk_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    full = make_device(tmp_path, "full", 7)
    assert run(["learn", *TINY, "--out", str(full)]) == 2
    line = one_error_line(capsys)
    assert f"cannot write trajectory {full}: No space left on device" in line
    assert "None" not in line and stat.S_ISCHR(os.lstat(full).st_mode)


def test_a_full_disk_on_a_regular_file_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "traj.csv"
    target.write_text("old")

    def full(fd: int, data: object) -> int:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "write", full)
    with pytest.raises(SomikError, match=r"cannot write output .* No space left on device"):
        write_output(target, "new")
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["traj.csv"]


@pytest.mark.slow
def test_dev_stdout_is_written_through(tmp_path: Path) -> None:
    """/dev/stdout (a descriptor link) is written through, in a real process whose stdout is a
    regular file: that file gets the trajectory after the summary, and is not replaced."""
    import subprocess
    import sys

    out = tmp_path / "stdout.txt"
    with open(out, "w") as fh:
        proc = subprocess.run(
            [sys.executable, "-m", "somik", "learn", *TINY[:-1], "--out", "/dev/stdout"],
            stdout=fh, stderr=subprocess.PIPE, text=True, timeout=120,
            env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")},
        )
    assert proc.returncode == 0, proc.stderr
    csv, summary = out.read_text().split("\nlearned 3x3 lattice")
    assert csv.startswith("s,") and len(csv.splitlines()) == 101  # the header, 100 samples
    assert summary.startswith(", 300 iterations")


@pytest.mark.parametrize("kind", ["block device", "socket"])
def test_a_block_device_or_socket_is_refused(tmp_path: Path, kind: str) -> None:
    import socket

    node = tmp_path / "node"
    if kind == "socket":
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(node))
    else:
        try:
            os.mknod(node, stat.S_IFBLK | 0o600, os.makedev(7, 200))
        except OSError as exc:
            pytest.skip(f"cannot make a block device here: {exc.strerror}")
    with pytest.raises(SomikError, match=f"is a {kind}; somik writes regular files"):
        write_output(node, "x")


# --------------------------------------------------------------------------------------------
# 2. a replaced file keeps its mode and owner; a new one follows the umask


def test_a_replaced_file_keeps_its_mode(tmp_path: Path) -> None:
    target = tmp_path / "traj.csv"
    target.write_text("x")
    target.chmod(0o664)
    assert run(["learn", *TINY, "--out", str(target)]) == 0
    assert stat.S_IMODE(target.stat().st_mode) == 0o664


def test_a_new_file_follows_the_umask(tmp_path: Path, umask_022: None) -> None:
    assert stat.S_IMODE(write_output(tmp_path / "new.csv", "x").stat().st_mode) == 0o644
    os.umask(0o002)
    assert stat.S_IMODE(write_output(tmp_path / "new2.csv", "x").stat().st_mode) == 0o664


@pytest.mark.skipif(os.geteuid() != 0, reason="only root can give a file to another user")
def test_a_replaced_file_keeps_its_owner(tmp_path: Path) -> None:
    target = tmp_path / "owned.toml"
    target.write_text("x")
    os.chown(target, 12345, 23456)
    write_output(target, "y")
    st_ = target.stat()
    assert (st_.st_uid, st_.st_gid) == (12345, 23456) and target.read_text() == "y"


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write any file")
def test_a_read_only_file_is_named(tmp_path: Path) -> None:
    target = tmp_path / "ro.csv"
    target.write_text("old")
    target.chmod(0o444)
    with pytest.raises(SomikError, match=f"cannot write output {target}: Permission denied"):
        write_output(target, "new")
    assert target.read_text() == "old"


def test_an_unwritable_folder_names_the_target_not_the_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "traj.csv"
    real_open = os.open

    def read_only_folder(path: object, flags: int, *args: object) -> int:
        if flags & os.O_CREAT:
            raise PermissionError(13, "Permission denied", str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(os, "open", read_only_folder)
    with pytest.raises(SomikError) as info:
        write_output(target, "x")
    assert str(info.value).startswith(f"cannot write output {target}: Permission denied")
    assert ".tmp" not in str(info.value)


# --------------------------------------------------------------------------------------------
# 3. an output that is an input, or another output, is refused before the run


def test_an_output_that_is_an_input_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    traj = tmp_path / "in.csv"
    assert run(["learn", *TINY, "--out", str(traj)]) == 0
    before = traj.read_text()
    assert run(["track", "--trajectory", str(traj), "--out", str(traj)]) == 2
    assert "--out" in (line := one_error_line(capsys)) and "same file as --trajectory" in line
    alias = tmp_path / "alias.csv"
    alias.symlink_to(traj)
    assert run(["track", "--trajectory", str(traj), "--out", str(alias)]) == 2
    assert "same file as --trajectory" in one_error_line(capsys)
    cfg = tmp_path / "c.toml"
    cfg.write_text("[learning]\nrows = 3\ncols = 3\niterations = 300\n")
    assert run(["learn", "--config", str(cfg), "--save-config", str(cfg), "--quiet"]) == 2
    assert "same file as --config" in one_error_line(capsys)
    assert traj.read_text() == before
    with pytest.raises(SomikError, match=r"--metrics .* is the same file as --out"):
        check_outputs({"--out": tmp_path / "new.csv", "--metrics": tmp_path / "new.csv"})


# --------------------------------------------------------------------------------------------
# 5. tracebacks where one line is promised


def nested(depth: int) -> str:
    return "[robot]\nurdf = " + "[" * depth + "1" + "]" * depth + "\n"


@pytest.mark.parametrize("depth", [MAX_TOML_DEPTH + 1, 500, 5_000, 100_000])
def test_deeply_nested_toml_is_one_line(
    tmp_path: Path, depth: int, capsys: pytest.CaptureFixture[str]
) -> None:
    text = nested(depth)
    with pytest.raises(ConfigError, match=f"{depth} levels deep; at most {MAX_TOML_DEPTH}"):
        loads_config(text)
    config = tmp_path / "deep.toml"
    config.write_text(text)
    assert run(["learn", "--config", str(config), "--quiet"]) == 2
    assert "levels deep" in one_error_line(capsys)
    schedule = tmp_path / "deep-schedule.toml"
    schedule.write_text("[[schedule]]\nuntil = " + "{a = " * depth + "1" + "}" * depth + "\n")
    with pytest.raises(ScheduleError, match="levels deep"):
        load_schedule(schedule)
    assert run(["learn", "--schedule", str(schedule), "--quiet"]) == 2
    assert "levels deep" in one_error_line(capsys)


def test_brackets_in_strings_and_comments_do_not_count_as_nesting() -> None:
    text = ('# [[[[[[[[[[' * 100 + "\n[robot]\nurdf = \"" + "[" * 1000 + '"\n'
            "tool_frame = '''" + "{" * 1000 + "'''\n")
    cfg = loads_config(text)
    assert cfg.robot.urdf == "[" * 1000 and cfg.robot.tool_frame == "{" * 1000


@pytest.mark.parametrize("option", ["--out", "--metrics", "--save-config", "--schedule",
                                    "--config", "--urdf"])
def test_a_path_part_over_255_bytes_is_one_line(
    tmp_path: Path, option: str, capsys: pytest.CaptureFixture[str]
) -> None:
    long = str(tmp_path / ("x" * 300) / "f.csv")
    assert run(["learn", *TINY, option, long]) == 2
    line = one_error_line(capsys)
    assert "has a name of 300 bytes" in line or "is not a preset" in line, line


def test_a_non_utf8_urdf_name_with_save_config_is_one_line_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    urdf = Path(os.fsdecode(bytes(tmp_path) + b"/arm-\xff\xfe.urdf"))
    shutil.copy(bundled_urdf(), urdf)
    saved = tmp_path / "somik.toml"
    assert run(["learn", *TINY, "--urdf", str(urdf), "--save-config", str(saved)]) == 2
    line = one_error_line(capsys)
    assert "robot.urdf" in line and "not UTF-8" in line and "\\udcff" in line
    assert not saved.exists()
    assert run(["learn", *TINY, "--urdf", str(urdf)]) == 0  # without --save-config: fine


# --------------------------------------------------------------------------------------------
# 6. values that pass validation and break later


@pytest.mark.parametrize("radius", [1e19, 1e308, 10_000.5])
def test_a_huge_schedule_radius_is_refused(radius: float) -> None:
    with pytest.raises(ScheduleError, match=r"radius N must be in \[0, 10000\]"):
        config_from_dict({"learning": {"schedule": [{"until": 10, "radius": radius,
                                                     "alpha": 0.5}]}})


def test_the_largest_radius_moves_every_neuron() -> None:
    from somik.path import PtpPath
    from somik.robot import load_chain
    from somik.som import SomEngine

    cfg = config_from_dict({"learning": {"rows": 4, "cols": 4, "iterations": 1, "schedule": [
        {"until": 1, "radius": 10_000, "alpha": 0.5}]}})
    engine = SomEngine(load_chain(None), PtpPath.from_config(cfg.path), cfg.learning)
    q0 = engine.snapshot().q.copy()
    snap = engine.step(1)
    assert snap.neighbourhood.all()
    assert (abs(snap.q - q0).sum(axis=-1) > 0).all()


CONTROL = "a\x01b\nc\x1b[31m\x7fd\u2028e\"f\\g\tz"


def test_control_characters_in_names_round_trip_through_save_config(tmp_path: Path) -> None:
    cfg = config_from_dict({"robot": {"urdf": CONTROL, "tool_frame": CONTROL}})
    text = dumps_config(cfg)
    assert "\x01" not in text and "\x1b" not in text and "\x7f" not in text
    assert loads_config(text) == cfg
    path = write_output(tmp_path / "c.toml", text)
    assert load_config(path) == cfg


# --------------------------------------------------------------------------------------------
# 7. the one-line rule


@pytest.mark.parametrize("bad", ["\n", "\r", "\u2028", "\u2029", "\x1b[2J", "\x85", "\x00"])
def test_control_characters_are_escaped_in_every_message(bad: str) -> None:
    message = str(SomikError(f"trajectory x{bad}y.csv does not exist"))
    assert len(message.splitlines()) == 1 and "\x1b" not in message and bad not in message
    assert message.startswith("trajectory x\\") and message.endswith("y.csv does not exist")


def test_a_newline_in_a_path_or_a_csv_header_stays_on_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run(["track", "--trajectory", str(tmp_path / "a\nb\u2028c\x1b[31m.csv")]) == 2
    line = one_error_line(capsys)
    assert "a\\nb\\u2028c\\x1b[31m.csv" in line
    bad = tmp_path / "header.csv"
    bad.write_text("s,shoulder\n\x1b[2Jjunk\u2028,1\n0,0\n")
    assert run(["track", "--trajectory", str(bad)]) == 2
    one_error_line(capsys)


def test_huge_values_are_cut_to_a_readable_length(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    long = "/tmp/" + "p" * 900_000
    assert run(["track", "--trajectory", long]) == 2
    line = one_error_line(capsys)
    assert len(line) < 700 and "\u2026" in line
    assert run(["track", "--kp", *(["1.0"] * 100_000), "--duration", "0.1"]) == 2
    line = one_error_line(capsys)
    assert len(line) < 700 and "100000" in line


def test_long_paths_in_parse_errors_can_be_pasted_back(capsys: pytest.CaptureFixture[str]) -> None:
    """tyro wraps its error box at 80 columns; the condensed line has the path whole."""
    path = "/tmp/" + "a" * 120 + "/" + "b" * 50 + ".csv"
    assert run(["learn", "--readout", path]) == 2
    assert f"'{path}'" in one_error_line(capsys)


@given(st.text(min_size=0, max_size=3000))
@settings(max_examples=200, deadline=None)
def test_one_line_is_always_one_short_line(text: str) -> None:
    shown = one_line(text)
    assert len(shown.splitlines()) <= 1 and len(shown) <= 600
    assert all(ch.isprintable() or ch == " " for ch in shown)


# --------------------------------------------------------------------------------------------
# 9. small ones: a CSV with a byte-order mark


def test_a_csv_with_a_bom_is_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    traj = tmp_path / "traj.csv"
    assert run(["learn", *TINY, "--out", str(traj)]) == 0
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + traj.read_bytes())
    assert run(["track", "--trajectory", str(bom), "--out", str(tmp_path / "t.csv"),
                "--duration", "0.2"]) == 0
    config = tmp_path / "bom.toml"
    config.write_bytes(b"\xef\xbb\xbf[learning]\nrows = 3\n")
    assert load_config(config).learning.rows == 3


# --------------------------------------------------------------------------------------------
# fuzzing: nested TOML, long and control-character paths


@st.composite
def nested_values(draw: st.DrawFn) -> str:
    depth = draw(st.integers(0, 3 * MAX_TOML_DEPTH) | st.integers(400, 3000))
    opens = draw(st.lists(st.sampled_from(["[", "{a = "]), min_size=depth, max_size=depth))
    closes = ["]" if o == "[" else "}" for o in reversed(opens)]
    return "".join(opens) + draw(st.sampled_from(["1", '"x"', "[]", "{}"])) + "".join(closes)


@given(nested_values(), st.sampled_from(["robot", "learning", "tracking", "path"]),
       st.sampled_from(["urdf", "kp", "rows", "start", "x"]))
@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_any_nesting_loads_or_fails_in_one_line(value: str, section: str, key: str) -> None:
    try:
        cfg = loads_config(f"[{section}]\n{key} = {value}\n")
    except ConfigError as exc:
        assert len(str(exc).splitlines()) == 1 and len(str(exc)) <= 600
    else:
        assert isinstance(cfg, SomikConfig)


@given(nested_values(), st.sampled_from(["until", "radius", "alpha", "x"]))
@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
def test_any_nesting_in_a_schedule_file_loads_or_fails_in_one_line(
    tmp_path: Path, value: str, key: str
) -> None:
    schedule = tmp_path / "nested.toml"
    schedule.write_text(f"[[schedule]]\n{key} = {value}\n")
    try:
        load_schedule(schedule)
    except ScheduleError as exc:
        assert len(str(exc).splitlines()) == 1 and len(str(exc)) <= 600


path_parts = st.text(
    st.characters(blacklist_categories=("Cs",), blacklist_characters="/\0"), min_size=1,
    max_size=300,
)


@given(st.lists(path_parts, min_size=1, max_size=3) | st.lists(path_parts, min_size=14,
                                                                max_size=20),
       st.sampled_from(["--out", "--metrics", "--save-config", "--config", "--schedule",
                        "--urdf"]))
@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@pytest.mark.slow
def test_any_path_is_written_or_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], parts: list[str], option: str
) -> None:
    """Parts of up to 300 characters of any kind but '/' and NUL (control characters, U+2028,
    ANSI escapes), up to 20 of them (paths over the 4096 bytes a path may have)."""
    target = os.path.join(str(tmp_path), *parts)
    capsys.readouterr()
    code = run(["learn", *TINY, option, target])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    if code != 0:
        assert code == 2 and len(captured.err.splitlines()) == 1, captured.err
        assert captured.err.startswith("somik: error: ")
        assert captured.err.rstrip("\n").isprintable(), captured.err  # escaped, not raw
        assert len(captured.err) <= 700


# --------------------------------------------------------------------------------------------
# --help is written for a person (issue 10, part 5)


@pytest.mark.parametrize("command", ["learn", "track", "serve", "figures", "bench"])
def test_help_has_readable_metavars_and_no_internal_words(
    command: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COLUMNS", "100")
    assert run([command, "--help"]) == 0
    text = capsys.readouterr().out
    assert "{None}" not in text and "(default: None)" not in text and "FLOAT" not in text
    assert "the issues" not in text and "tracking.duration_s" not in text


def test_docstring_args_are_joined_for_tyro() -> None:
    """tyro keeps the line breaks of a parameter's description: each entry is put on one line
    (the rest of the docstring is left as it is)."""
    from somik.cli import _args_on_one_line

    doc = """Do it.

    More text
    on two lines.

    Args:
        seed: Seed of the run. The table uses seeds seed to
            seed + seeds - 1.
        table: Markdown file.
    """
    joined = _args_on_one_line(doc)
    lines = joined.splitlines()
    assert "        seed: Seed of the run. The table uses seeds seed to seed + seeds - 1." in lines
    assert "        table: Markdown file." in lines
    assert "    More text" in lines and "    on two lines." in lines


@pytest.mark.parametrize(("argv", "said"), [
    (["track", "--kp", "x"], "cannot read 'x' (numbers are expected)"),
    (["learn", "--rows", "x"], "cannot read 'x' ('x' is not a whole number)"),
    (["learn", "--start", "1", "2"], "(3 values are expected, got 2)"),
])
def test_parse_errors_name_no_internal_types(
    argv: list[str], said: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run(argv) == 2
    line = one_error_line(capsys)
    assert said in line and "{None}" not in line and "tuple[" not in line
