"""``somik serve`` with worker processes (:mod:`somik.app.processes`): a real server started as
its own process on port 0, real websocket tabs (:class:`somik.app.probe.Probe`) through its
listening process. Nothing here is timed: the rates are in ``somik bench --only classroom``."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import psutil
import pytest

from somik.app.probe import Probe, start_learning, wait_until
from somik.cli import main
from somik.config import ServeConfig, usable_cores

FRAMES = "/som/tips"


class Served:
    """``somik serve --port 0 ARGS`` as its own process, once it prints its address."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "somik", "serve", "--port", "0", *args],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(iter(self.proc.stdout.readline, "")),
                         daemon=True).start()
        assert wait_until(lambda: "serving at" in self.text, 120.0), self.text
        self.port = int(re.search(r"serving at http://[^:]+:(\d+)", self.text).group(1))
        self.url = f"ws://127.0.0.1:{self.port}"

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def workers(self) -> list[psutil.Process]:
        return psutil.Process(self.proc.pid).children()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=30)


def tabs_on(worker: psutil.Process) -> int:
    """Open connections a worker process serves (each through the listening process)."""
    ports = {c.laddr.port for c in worker.net_connections("tcp")
             if c.status == psutil.CONN_LISTEN}
    return sum(1 for c in worker.net_connections("tcp")
               if c.status == psutil.CONN_ESTABLISHED and c.laddr.port in ports)


def gone(pids: list[int]) -> bool:
    return not any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE
                   for p in pids)


@pytest.fixture(scope="module")
def served() -> Iterator[Served]:
    server = Served("--workers", "2")
    assert wait_until(lambda: "all 2 worker processes ready" in server.text, 120.0)
    yield server
    server.stop()


@pytest.mark.slow
def test_tabs_land_on_different_workers_and_each_receives_frames(served: Served) -> None:
    workers = served.workers()
    assert len(workers) == 2
    assert "2 worker processes" in served.text
    tabs = [Probe(served.url, timeout=60.0) for _ in range(2)]
    try:
        for tab in tabs:
            start_learning(tab, iterations_per_frame=10)
        assert wait_until(lambda: all(t.count(FRAMES) > 5 for t in tabs), 60.0)
        assert sorted(tabs_on(w) for w in workers) == [1, 1]  # one tab each
        places = sorted(place_of(tab) for tab in tabs)  # each says where it runs
        assert places == [f"Server 127.0.0.1:{served.port} (machine {socket.gethostname()}), "
                          f"worker {k} of 2" for k in (1, 2)], places
    finally:
        for tab in tabs:
            tab.close()
    assert wait_until(lambda: all(tabs_on(w) == 0 for w in workers), 30.0)


@pytest.mark.slow
def test_twenty_tabs_each_receive_frames_shared_by_the_workers(served: Served) -> None:
    tabs = [Probe(served.url, timeout=60.0) for _ in range(20)]
    try:
        for tab in tabs:
            start_learning(tab, iterations_per_frame=10, timeout=120.0)
        assert wait_until(lambda: all(t.count(FRAMES) > 3 for t in tabs), 120.0), \
            [t.count(FRAMES) for t in tabs]
        assert sorted(tabs_on(w) for w in served.workers()) == [10, 10]
    finally:
        for tab in tabs:
            tab.close()


def place_of(tab: Probe) -> str:
    """Where the tab says it runs (the foot of its panel)."""
    found = tab.element(lambda p: "Server " in str(p.get("_markdown", "")), 30.0)
    return tab.elements[found]["props"]["_markdown"].removeprefix("<small>").removesuffix(
        "</small>")


def learn_and_open(url: str) -> Probe:
    """A tab learning (it has received frames)."""
    tab = Probe(url, timeout=60.0)
    start_learning(tab, iterations_per_frame=10)
    assert wait_until(lambda: tab.count(FRAMES) > 3, 60.0)
    return tab


@pytest.mark.slow
def test_a_closed_tab_ends_its_session_in_its_worker(served: Served) -> None:
    assert wait_until(lambda: all(tabs_on(w) == 0 for w in served.workers()), 30.0)
    tab = learn_and_open(served.url)
    (worker,) = [w for w in served.workers() if tabs_on(w) == 1]
    threads = worker.num_threads()
    tab.close()
    # its frame loops, event queue and jobs (seven threads) end with it
    assert wait_until(lambda: worker.num_threads() <= threads - 7, 30.0), \
        (worker.num_threads(), threads)


@pytest.mark.slow
def test_an_upload_reaches_the_tab_s_session_through_the_listening_process(
    served: Served,
) -> None:
    tab = Probe(served.url, timeout=60.0)
    try:
        rows = tab.uuid("Rows", 60.0)
        tab.upload("Load config", "small.toml", b"[learning]\nrows = 4\ncols = 3\n")
        assert wait_until(lambda: tab.widgets[rows]["props"].get("value") == 4.0, 30.0)
    finally:
        tab.close()


@pytest.mark.slow
def test_a_worker_that_stops_is_replaced_and_new_tabs_are_served(served: Served) -> None:
    first = served.workers()[0]
    first.kill()
    assert wait_until(lambda: re.search(r"worker \d stopped \(exit status -9\); starting "
                                        "another", served.text) is not None, 30.0), served.text
    assert wait_until(lambda: re.search(r"worker \d ready again", served.text) is not None, 120)
    assert len(served.workers()) == 2 and first not in served.workers()
    tabs = [Probe(served.url, timeout=60.0) for _ in range(2)]
    try:
        for tab in tabs:
            start_learning(tab, iterations_per_frame=10, timeout=120.0)
        assert wait_until(lambda: all(t.count(FRAMES) > 3 for t in tabs), 120.0)
        assert sorted(tabs_on(w) for w in served.workers()) == [1, 1]
    finally:
        for tab in tabs:
            tab.close()


@pytest.mark.slow
def test_a_hung_worker_gets_no_new_tabs_and_is_replaced(served: Served) -> None:
    """A worker stopped with SIGSTOP keeps its process and port (the kernel still accepts
    connections on it): once it has missed an answer, tabs opened together all go to the other
    worker, and after a few missed answers it is stopped and replaced."""
    from somik.app.health import HealthTimes

    times = HealthTimes()
    hung = served.workers()[0]
    replaced = served.text.count("ready again")
    os.kill(hung.pid, signal.SIGSTOP)
    try:
        time.sleep(times.every_s + times.answer_s + 1.0)  # it has missed one answer
        tabs = [Probe(served.url, timeout=30.0) for _ in range(4)]
        try:
            for tab in tabs:
                start_learning(tab, iterations_per_frame=10, timeout=60.0)
            assert wait_until(lambda: all(t.count(FRAMES) > 3 for t in tabs), 60.0)
        finally:
            for tab in tabs:
                tab.close()
        assert wait_until(lambda: "(hung); stopping it" in served.text,
                          times.hung_after_s + 30.0), served.text
    finally:
        with contextlib.suppress(psutil.NoSuchProcess):
            hung.resume()
    assert wait_until(lambda: gone([hung.pid]), 30.0)
    assert wait_until(lambda: served.text.count("ready again") > replaced, 120), served.text
    assert wait_until(lambda: len(served.workers()) == 2 and gone([hung.pid]), 30.0)


def listener_sockets(served: Served, ports: set[int]) -> list[psutil._common.pconn]:
    """The listening process's sockets connected to the client ports ``ports``."""
    return [c for c in psutil.Process(served.proc.pid).net_connections("tcp")
            if c.raddr and c.raddr.port in ports]


@pytest.mark.slow
def test_idle_connections_reach_no_worker_and_are_closed(served: Served) -> None:
    """Connections that send nothing are handed to no worker (they would count as its tabs
    when the next tab is handed out) and the listening process closes them after
    ``first_bytes_s``; tabs opened meanwhile are spread as if they were not there."""
    from somik.app.relay import RelayTimes

    assert wait_until(lambda: all(tabs_on(w) == 0 for w in served.workers()), 30.0)
    idle = [socket.create_connection(("127.0.0.1", served.port)) for _ in range(5)]
    try:
        ports = {s.getsockname()[1] for s in idle}
        assert wait_until(lambda: len(listener_sockets(served, ports)) == 5, 10.0)
        tabs = [Probe(served.url, timeout=60.0) for _ in range(2)]
        try:
            assert sorted(tabs_on(w) for w in served.workers()) == [1, 1]
        finally:
            for tab in tabs:
                tab.close()
        assert wait_until(lambda: listener_sockets(served, ports) == [],
                          RelayTimes().first_bytes_s + 10.0), listener_sockets(served, ports)
        for s in idle:  # each sees its connection closed
            s.settimeout(5.0)
            assert s.recv(1) == b""
    finally:
        for s in idle:
            s.close()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_the_workers_end_with_the_listening_process(sig: signal.Signals) -> None:
    server = Served("--workers", "2")
    try:
        tab = Probe(server.url, timeout=60.0)  # a tab learning when the server goes
        start_learning(tab, iterations_per_frame=10)
        assert wait_until(lambda: tab.count(FRAMES) > 0, 60.0)
        pids = [w.pid for w in server.workers()]
        assert len(pids) == 2
        os.kill(server.proc.pid, sig)
        status = server.proc.wait(timeout=30)
        assert status == (-signal.SIGKILL if sig == signal.SIGKILL else 0)
        assert wait_until(lambda: gone(pids), 30.0), pids  # no orphans
        assert wait_until(lambda: tab.closed, 30.0)
    finally:
        server.stop()


def test_the_listening_process_loads_no_viser() -> None:
    code = ("import sys, somik.app.processes, somik.cli.serve; "
            "print(sorted(m for m in sys.modules if m.startswith(('viser', 'somik.app.s'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == "[]"  # neither viser nor the app's server and sessions


@pytest.mark.slow
def test_a_worker_that_cannot_load_the_arm_is_one_line_and_status_2(tmp_path) -> None:
    urdf = tmp_path / "broken.urdf"
    urdf.write_text("<robot name='x'><link")
    out = subprocess.run(
        [sys.executable, "-m", "somik", "serve", "--port", "0", "--workers", "2",
         "--urdf", str(urdf)], capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 2
    assert out.stderr.startswith("somik: error: ") and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr


@pytest.mark.parametrize("count", ["0", "-1", str(4 * usable_cores() + 1)])
def test_a_worker_count_out_of_range_is_one_line_and_status_2(
    count: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(["serve", "--port", "0", "--workers", count])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err == (f"somik: error: --workers must be in [1, {4 * usable_cores()}] (four per "
                   f"core this process may use), got {count}\n")


def test_the_default_is_one_worker_per_usable_core() -> None:
    assert ServeConfig().worker_count == len(os.sched_getaffinity(0)) == usable_cores()
    assert ServeConfig(workers=3).worker_count == 3


@pytest.mark.slow
def test_more_workers_than_cores_are_started_with_a_warning() -> None:
    count = usable_cores() + 1
    server = Served("--workers", str(count))
    try:
        assert wait_until(lambda: "worker processes ready" in server.text, 120.0), server.text
        assert f"({count} worker processes on {usable_cores()} cores" in server.text
        assert (f"somik: warning: {count} workers share {usable_cores()} cores: no faster than "
                f"{usable_cores()}") in server.text
        assert len(server.workers()) == count
    finally:
        server.stop()


@pytest.mark.slow
def test_a_worker_that_fails_to_start_twice_is_not_restarted_in_a_loop(tmp_path) -> None:
    """The URDF is deleted while serving: a worker that stops then fails to start twice is
    said once and left stopped, the other keeps serving; once none is left the server exits
    with status 2 and the reason."""
    from somik.data import bundled_urdf

    urdf = tmp_path / "arm.urdf"
    urdf.write_text(bundled_urdf().read_text(encoding="utf-8"), encoding="utf-8")
    server = Served("--workers", "2", "--urdf", str(urdf))
    try:
        assert wait_until(lambda: "all 2 worker processes ready" in server.text, 120.0)
        urdf.unlink()
        first, second = server.workers()
        first.kill()
        assert wait_until(lambda: "it is not started again, serving on the other 1"
                          in server.text, 120.0), server.text
        assert server.text.count("starting another") == 2  # the kill, then one failed start
        assert server.proc.poll() is None and second.is_running()
        second.kill()
        assert server.proc.wait(timeout=120) == 2
        assert "no worker is left" in server.text
        assert "every worker process failed to start twice in a row" in server.text
        assert server.text.count("starting another") == 4 and "Traceback" not in server.text
    finally:
        server.stop()


def test_a_worker_whose_listener_dies_as_it_starts_exits_quietly() -> None:
    """The listening process killed (kill -9) while a worker starts: its pipes close; the
    worker exits at once, printing no BrokenPipeError."""
    from somik.config import SomikConfig, dumps_config

    toml = dumps_config(SomikConfig()).encode()
    worker = subprocess.Popen(
        [sys.executable, "-m", "somik.app.processes"], stdin=subprocess.PIPE,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )
    worker.stdin.write(f"2 {len(toml)}\n".encode() + toml)
    worker.stdin.flush()
    worker.stdin.close()  # what the listening process's death does to both pipes
    worker.stdout.close()
    err = worker.stderr.read()
    assert worker.wait(timeout=120) == 0
    assert b"Traceback" not in err and b"BrokenPipe" not in err, err
