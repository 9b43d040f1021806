"""Security: loopback unless the user names a host (and then a warning), no user input evaluated,
unpickled or used as a path outside the documented places, uploads parsed in memory with a size
limit that holds even against a client that lies about the size."""

from __future__ import annotations

import ast
import os
import pickle
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

import somik
from somik.app import App, Session
from somik.app.probe import Probe, open_tab
from somik.cli import main
from somik.config import MAX_CONFIG_BYTES, SomikConfig, loads_config
from somik.errors import SomikError
from somik.robot import load_chain

# --------------------------------------------------------------------------------------------
# Binding


def start_serve(*args: str) -> tuple[subprocess.Popen[str], int, list[str]]:
    """``somik serve --port 0 ARGS`` in a process; returns it, its port and the list its output
    lines keep arriving in (read by a thread)."""
    proc = subprocess.Popen([sys.executable, "-m", "somik", "serve", "--port", "0", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")),
                     daemon=True).start()
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and not any("serving at" in x for x in lines):
        time.sleep(0.05)
    match = re.search(r"serving at http://[^:]+:(\d+)", "".join(lines))
    assert match, "".join(lines)
    time.sleep(0.5)  # a warning follows the URL line at once
    return proc, int(match.group(1)), lines


def listening(pid: int, port: int) -> set[str]:
    return {c.laddr.ip for c in psutil.Process(pid).net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN and c.laddr.port == port}


def other_address() -> str | None:
    """An address of this machine that is not loopback, if it has one."""
    for addresses in psutil.net_if_addrs().values():
        for a in addresses:
            if a.family == socket.AF_INET and not a.address.startswith("127."):
                return a.address
    return None


@pytest.mark.slow
def test_serve_binds_loopback_only_by_default() -> None:
    proc, port, lines = start_serve()
    try:
        assert not any("warning" in x.lower() for x in lines), lines
        assert listening(proc.pid, port) == {"127.0.0.1"}
        socket.create_connection(("127.0.0.1", port), timeout=5).close()
        address = other_address()
        if address is not None:  # reachable from this machine only
            with pytest.raises(OSError):
                socket.create_connection((address, port), timeout=2).close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.slow
def test_a_named_non_loopback_host_is_warned_about() -> None:
    proc, port, lines = start_serve("--host", "0.0.0.0")
    try:
        assert listening(proc.pid, port) == {"0.0.0.0"}
        warning = [line for line in lines if "warning" in line]
        assert len(warning) == 1 and "anyone who can reach" in warning[0]
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_every_entry_point_defaults_to_loopback() -> None:
    import inspect

    from somik.app import server
    from somik.cli import serve as cli_serve
    from somik.cli.flags import build
    from somik.config import ServeConfig

    for fn in (server.serve_here, server.App.__init__):
        assert inspect.signature(fn).parameters["host"].default == "127.0.0.1", fn
    default = inspect.signature(cli_serve.serve).parameters["listen"].default
    assert build(cli_serve.LISTEN, default).host == "127.0.0.1"  # somik serve with no --host
    assert ServeConfig().host == "127.0.0.1"  # somik.app.serve's, with or without workers


# --------------------------------------------------------------------------------------------
# Nothing is evaluated or unpickled


@pytest.fixture
def marker(tmp_path: Path) -> Iterator[Path]:
    """A file that any evaluated payload below would create."""
    path = tmp_path / "pwned"
    yield path
    assert not path.exists(), "user input was executed"


def payload(marker: Path) -> str:
    return f"__import__('os').system('touch {marker}')"


class Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_config_values_are_data_not_code(marker: Path, tmp_path: Path) -> None:
    code = payload(marker)
    for text in (f'[learning]\nrows = "{code}"\n', f'[robot]\nurdf = "{code}"\n',
                 f'[path]\nstart = ["{code}", 0, 0]\n', f'[learning]\nsampling = "{code}"\n'):
        try:
            cfg = loads_config(text)
        except SomikError:
            continue
        with pytest.raises(SomikError, match="does not exist"):  # just a (missing) file name
            load_chain(cfg.robot.urdf)


def test_cli_options_are_data_not_code(marker: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["learn", "--start", payload(marker), "0", "0"],
                 ["learn", "--schedule", payload(marker)],
                 ["track", "--kp", payload(marker)],
                 ["learn", "--urdf", payload(marker)]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_files_are_parsed_not_unpickled_or_evaluated(marker: Path, tmp_path: Path) -> None:
    from somik.schedule import load_schedule
    from somik.tracking import read_trajectory_csv

    pickled = pickle.dumps(Evil(marker))
    chain = load_chain()
    for name, content in (("a.toml", pickled), ("b.csv", pickled), ("c.urdf", pickled),
                          ("d.csv", f"s,waist,shoulder,elbow,wrist\n{payload(marker)},0,0,0,0\n"
                                    .encode()),
                          ("e.urdf", f'<robot name="r"><link name="a"/><link name="b"/><joint '
                                     f'name="j" type="revolute"><parent link="a"/><child '
                                     f'link="b"/><origin xyz="{payload(marker)}"/></joint>'
                                     f"</robot>".encode())):
        path = tmp_path / name
        path.write_bytes(content)
        loaders = {"toml": [load_schedule, somik.config.load_config],
                   "csv": [lambda p: read_trajectory_csv(p, chain)],
                   "urdf": [lambda p: load_chain(p, "b")]}[name.rsplit(".", 1)[1]]
        for load in loaders:
            with pytest.raises(SomikError):
                load(path)


CALLS = {"eval", "exec", "compile", "__import__", "execfile", "input"}
ATTRIBUTES = {("pickle", "load"), ("pickle", "loads"), ("marshal", "loads"), ("yaml", "load"),
              ("os", "system"), ("os", "popen"), ("shelve", "open"), ("dill", "loads"),
              ("numpy", "load"), ("np", "load"), ("torch", "load")}


def test_the_source_never_evaluates_unpickles_or_spawns_a_shell() -> None:
    """One static check among the behavioural ones: no call in src/somik that could run data."""
    found = []
    for path in Path(somik.__file__).parent.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                found += [f"{path.name}: import {n}" for n in names
                          if n.split(".")[0] in ("pickle", "marshal", "shelve", "dill", "yaml")]
            if not isinstance(node, ast.Call):
                continue
            func = node.func
            if isinstance(func, ast.Name) and func.id in CALLS:
                found.append(f"{path.name}:{node.lineno} {func.id}()")
            if (isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name)
                    and (func.value.id, func.attr) in ATTRIBUTES):
                found.append(f"{path.name}:{node.lineno} {func.value.id}.{func.attr}()")
            for kw in node.keywords:
                if kw.arg == "shell" and not (isinstance(kw.value, ast.Constant)
                                              and kw.value.value is False):
                    found.append(f"{path.name}:{node.lineno} shell=...")
    assert found == []


# --------------------------------------------------------------------------------------------
# Uploads, and no file written or read outside the documented places by the app


def connect(app: App) -> tuple[Probe, Session]:
    return open_tab(app, ready="Load config")


def notified(probe: Probe, text: str, timeout: float = 10.0) -> bool:
    return probe.wait_for(lambda: any(text in title + " " + body
                                      for title, body in probe.notifications), timeout)


def test_uploads_are_parsed_in_memory_and_never_touch_the_disk(
    app: App, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, marker: Path
) -> None:
    probe, session = connect(app)
    try:
        work = tmp_path / "cwd"
        temp = tmp_path / "tmp"
        work.mkdir()
        temp.mkdir()
        monkeypatch.chdir(work)
        monkeypatch.setattr(tempfile, "tempdir", str(temp))
        good = b"[learning]\nrows = 4\ncols = 6\n[robot]\nurdf = \"/etc/passwd\"\n"
        probe.upload("Load config", "../../../etc/lesson.toml", good)
        assert probe.wait_for(lambda: session.exp.config.learning.cols == 6)
        assert session.exp.config.robot == SomikConfig().robot  # the arm stays the server's
        before = session.exp.config
        probe.upload("Load config", "evil.pkl", pickle.dumps(Evil(marker)))
        assert notified(probe, "not UTF-8") or notified(probe, "not valid TOML")
        probe.upload("Load config", "big.toml", b"#" * (MAX_CONFIG_BYTES + 1))
        assert notified(probe, f"at most {MAX_CONFIG_BYTES} are read")
        assert session.exp.config == before
        assert list(work.iterdir()) == [] and list(temp.iterdir()) == []
        assert not Path("/etc/lesson.toml").exists()
    finally:
        probe.close()


def test_a_client_lying_about_the_upload_size_is_cut_off(app: App) -> None:
    """It declares 100 bytes in 1000 parts, then sends 4 MB parts: the server drops the transfer
    after the first part over the limit and keeps nothing of it."""
    from viser._messages import FileTransferPart, FileTransferStartUpload

    probe, session = connect(app)
    try:
        source = probe.uuid("Load config")
        states = session.client.gui._current_file_upload_states
        probe.send(FileTransferStartUpload(source, "lie", "lie.toml", "text/plain", 1000, 100))
        chunk = b"#" * (4 * 1024 * 1024)
        for i in range(5):
            probe.send(FileTransferPart(source, "lie", i, chunk))
        assert notified(probe, "Upload refused")
        assert probe.wait_for(lambda: "lie" not in states)
        time.sleep(0.3)  # the remaining parts arrive and are ignored
        assert "lie" not in states and session.exp.config == SomikConfig()
        probe.send(FileTransferStartUpload(source, "huge", "huge.toml", "text/plain", 10,
                                           10 * MAX_CONFIG_BYTES))
        assert probe.wait_for(lambda: sum("at most" in b for _, b in probe.notifications) >= 2)
        assert "huge" not in states
    finally:
        probe.close()


@pytest.mark.slow
def test_the_app_writes_no_file_on_the_server(
    app: App, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Learn, track, every download and the recording: all go to the tab, nothing to disk."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    probe, session = connect(app)
    try:
        probe.set_value("Iterations", 200)
        assert probe.wait_for(lambda: session.exp.config.learning.iterations == 200)
        probe.click("Record scene")
        assert probe.wait_for(lambda: session.recorder is not None)
        probe.click("Learn")
        assert probe.wait_for(lambda: session.status_text().startswith("learned"), 20)
        probe.click("Track")
        assert probe.wait_for(lambda: "tracked (" in session.status_text(), 20)
        for label in ("Download trajectory CSV", "Download tracking CSV",
                      "Download config (TOML)"):
            probe.click(label)
        from viser._messages import GuiUpdateMessage

        probe.send(GuiUpdateMessage(session.tabs.export.record._impl.uuid, {"value": True}))
        assert probe.wait_for(lambda: session.recorder is None)  # stopped: the replay is sent
        time.sleep(0.5)
        assert list(tmp_path.iterdir()) == []
    finally:
        probe.close()
