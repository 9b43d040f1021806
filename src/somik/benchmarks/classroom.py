"""A classroom on one server: many tabs learning at once, what one core holds, a big lattice.

``somik serve`` runs as its own process (optionally pinned to one core with ``taskset``) and
headless tabs connect to it over real websockets from a load generator's process of their own
(:func:`somik.benchmarks.load.learning_tabs`), untick Lesson pace, set 10 iterations a frame
(10x10 lattice) and press Learn, as a student would, then only count the lattice frames they
receive (not decoding them: the generator's own processor time is printed beside the
server's, on the same cores). Measured, in one run:

- many tabs: 1, 5, 10 and 20 tabs learning at once on the default ``somik serve`` (one worker
  process per core this process may use, :mod:`somik.app.processes`) and on ``--workers 1``
  (every session in one process): lattice frames/s each tab receives (slowest and median), all
  tabs together, the cores the server used (the CPU time of its processes, the listening one
  and its workers, over the seconds the tabs count) and the cores the tabs used, the server's
  processor time per frame a tab received, the frames/s per tab that time would give on the
  cores the server can use were they idle (derived, not measured: on a shared machine the
  frames/s measured are the other work's as much as the server's) and the load average;
- one core: the server pinned to core 0 (one usable core: one process, no workers; this
  process kept off it where the machine has more cores), tabs added 5 at a time: the most tabs
  whose slowest tab still receives 15 frames/s;
- one big lattice: one tab streaming a 100x100 lattice (in this process): frames/s received
  from the start of a run (the timeline's snapshots, each measured, are dense in its first
  thousand iterations) and from iteration 3000 on, bytes per frame, metric measurements a
  second (at most 10).

The machine's load average is printed with the figures: on a shared machine they move with it.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from somik.app import App
from somik.app.options import StreamOptions
from somik.app.probe import Probe, open_tab, start_learning, wait_until
from somik.benchmarks import load
from somik.config import SomikConfig

TARGET_FRAMES_PER_S = 15.0
"""The frames/s a student's tab should receive (the target)."""


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


cpu_s = load.process_cpu_s
"""CPU time (user + system) a process and its children (a server's workers) have used, s."""


def load_text() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


@dataclass
class Served:
    """A ``somik serve`` process: its websocket URL and process id, and what it printed."""

    url: str
    pid: int
    lines: list[str]

    @property
    def workers(self) -> int:
        """Worker processes it says it runs (1: every session in the one process)."""
        match = re.search(r"\((\d+) worker processes", "".join(self.lines))
        return int(match.group(1)) if match else 1

    def all_ready(self, timeout: float = 300.0) -> None:
        """Wait until every worker serves (the page is served once the first one does)."""
        if self.workers > 1:
            wait_until(lambda: "worker processes ready" in "".join(self.lines), timeout)


@contextmanager
def served(
    core: int | None = None, env: dict[str, str] | None = None, workers: int | None = None,
    options: tuple[str, ...] = (),
) -> Iterator[Served]:
    """``somik serve`` as its own process (pinned to ``core`` if given, with ``env`` added to
    this process's environment, ``--workers`` if given, and ``options``), once its page is
    served."""
    port = _free_port()
    command = [sys.executable, "-m", "somik", "serve", "--port", str(port), *options]
    if workers is not None:
        command += ["--workers", str(workers)]
    if core is not None:
        command = ["taskset", "-c", str(core), *command]
    server = subprocess.Popen(command, env=dict(os.environ, **(env or {})), text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(server.stdout.readline, "")),
                     daemon=True).start()
    try:
        deadline = time.perf_counter() + 300.0
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5.0):
                    break
            except OSError:
                if time.perf_counter() > deadline or server.poll() is not None:
                    raise RuntimeError("somik serve did not serve its page") from None
                time.sleep(0.02)
        yield Served(f"ws://127.0.0.1:{port}", server.pid, lines)
    finally:
        server.terminate()
        server.wait(timeout=30.0)


def _warm(url: str, pid: int) -> None:
    """One tab learns until its first frame arrives and closes, then the server is left until
    it idles (under a tenth of a core for half a second, at most 60 s): its kernels are ready
    (it compiles or loads them in the background after serving its page)."""
    probe = Probe(url, timeout=60.0)
    try:
        t0 = start_learning(probe, iterations_per_frame=10, timeout=300.0)
        probe.wait_for(lambda: probe.count("/som/tips", t0) > 0, 300.0)
    finally:
        probe.close()
    deadline = time.perf_counter() + 60.0
    while time.perf_counter() < deadline:
        cpu0 = cpu_s(pid)
        time.sleep(0.5)
        if cpu_s(pid) - cpu0 < 0.05:
            break


def _rates(url: str, pid: int, n: int, seconds: float) -> load.TabLoad:
    """What ``n`` learning tabs receive (the tabs in a process of their own,
    :func:`somik.benchmarks.load.learning_tabs`) and the processor time the server (process
    ``pid`` and its workers) and the tabs used over the measured seconds."""
    tabs = load.learning_tabs(url, n, seconds, server_pid=pid)
    time.sleep(1.0)  # the closed tabs' sessions end
    return tabs


def idle_cores_rate(tabs: load.TabLoad, n: int, cores: float, tab_rate_hz: float) -> float:
    """Frames/s each of ``n`` tabs would receive from a server given ``cores`` idle cores, at
    the processor time per frame measured in ``tabs`` (at most ``tab_rate_hz``, a tab's own
    rate; nan if not measured): derived, not measured."""
    spent_s = tabs.server_ms_per_frame / 1000.0 * n
    return tab_rate_hz if spent_s == 0.0 else min(tab_rate_hz, cores / spent_s)


def _usable_cores(workers: int) -> float:
    """Cores a server of ``workers`` worker processes can use on this machine's cores (one
    Python process runs on one core at a time)."""
    return float(min(len(os.sched_getaffinity(0)), max(workers, 1)))


def many_tabs(
    counts: tuple[int, ...], seconds: float, workers: int | None = None
) -> dict[str, float]:
    """Frames/s per tab and in total with ``counts`` tabs learning at once on one server of
    ``workers`` worker processes (None: the default, one per core), the processor time the
    server spends per frame a tab receives, and the frames/s per tab that would give on this
    machine's cores idle (derived)."""
    out: dict[str, float] = {}
    tab_rate_hz = StreamOptions().frame_rate_hz
    with served(workers=workers) as server:
        server.all_ready()
        _warm(server.url, server.pid)
        how = (f"{server.workers} worker processes" if server.workers > 1
               else "one process, --workers 1")
        key = "" if workers is None else f"_workers_{workers}"
        usable = _usable_cores(server.workers)
        print(f"tabs learning at once on one somik serve ({how}; 10x10, 10 iterations a "
              f"frame; the tabs in a process of their own on the same cores; "
              f"{load_text()})")  # fmt: skip
        print("tabs  frames/s per tab     all tabs  cores used       server ms   per tab on "
              f"{usable:g} idle")  # fmt: skip
        print("      slowest  median              server  tabs   a frame     cores (derived)"
              "  load")  # fmt: skip
        out[f"workers{key}"] = float(server.workers)
        for n in counts:
            tabs = _rates(server.url, server.pid, n, seconds)
            rates = tabs.rates
            derived = idle_cores_rate(tabs, n, usable, tab_rate_hz)
            out[f"client_cores_{n}_tabs{key}"] = tabs.cores
            out[f"frames_per_s_per_tab_{n}_tabs_min{key}"] = min(rates)
            out[f"frames_per_s_per_tab_{n}_tabs_median{key}"] = statistics.median(rates)
            out[f"frames_per_s_total_{n}_tabs{key}"] = sum(rates)
            out[f"server_cores_{n}_tabs{key}"] = tabs.server_cores
            out[f"server_ms_per_frame_{n}_tabs{key}"] = tabs.server_ms_per_frame
            out[f"frames_per_s_per_tab_{n}_tabs_idle_cores_derived{key}"] = derived
            print(f"{n:4d}  {min(rates):7.1f} {statistics.median(rates):7.1f}  {sum(rates):10.1f}"
                  f"  {tabs.server_cores:6.2f} {tabs.cores:5.2f}   {tabs.server_ms_per_frame:7.2f}"
                  f"     {derived:7.1f}          {os.getloadavg()[0]:5.2f}",
                  flush=True)  # fmt: skip
    print(f"(target: >= {TARGET_FRAMES_PER_S:g} frames/s per tab with 20 tabs; the total "
          "should not fall as tabs are added. \"server ms a frame\": the server's processor "
          "time over the frames all tabs received; \"per tab on idle cores\" is derived from "
          "it, not measured: the cores divided by that time and the tabs, at most a tab's "
          f"{tab_rate_hz:g} frames/s)")  # fmt: skip
    return out


def one_core(seconds: float, step: int = 5, most: int = 60) -> dict[str, float]:
    """The most tabs a server pinned to one core streams at 15 frames/s each (slowest tab)."""
    if shutil.which("taskset") is None:
        print("one core: taskset is not available here; not measured")
        return {}
    others = set(os.sched_getaffinity(0)) - {0}
    mine = os.sched_getaffinity(0)
    if others:
        os.sched_setaffinity(0, others)  # the tabs off the server's core
    print(f"somik serve pinned to core 0 (taskset -c 0; tabs on cores {sorted(others) or [0]};"
          f" {load_text()})")  # fmt: skip
    print("tabs  frames/s per tab (slowest, median)  all tabs  server cores used")
    held = 0
    try:
        with served(core=0) as server:  # one usable core: one process (--workers 1)
            _warm(server.url, server.pid)
            for n in range(step, most + 1, step):
                tabs = _rates(server.url, server.pid, n, seconds)
                rates, cores, clients = tabs.rates, tabs.server_cores, tabs.cores
                print(f"{n:4d}  {min(rates):10.1f} {statistics.median(rates):10.1f}"
                      f"              {sum(rates):8.1f}  {cores:6.2f}  (tabs {clients:.2f})",
                      flush=True)  # fmt: skip
                if min(rates) < TARGET_FRAMES_PER_S:
                    break
                held = n
    finally:
        os.sched_setaffinity(0, mine)
    print(f"one core holds {held} tabs at >= {TARGET_FRAMES_PER_S:g} frames/s each (slowest "
          f"tab; tried in steps of {step})")  # fmt: skip
    return {"tabs_one_core_at_15_frames_per_s": float(held)}


def big_lattice(seconds: float) -> dict[str, float]:
    """One tab streaming a 100x100 lattice: frames/s from the start and from iteration 3000."""
    out: dict[str, float] = {}
    app = App(SomikConfig(), host="127.0.0.1", port=0)
    try:
        app.warm_up.done.wait(300.0)
        probe, session = open_tab(app)
        session.do(lambda e: e.set_learning(rows=100, cols=100))
        for label, skip in (("from the start", 0), ("from iteration 3000", 3000)):
            session.pause()
            session.reset()
            if skip:
                with session.lock:
                    session.exp.timeline.advance(skip)
                    session.exp.snapshot = session.exp.engine.snapshot()
            start_learning(probe, iterations_per_frame=10)
            t0, b0 = time.perf_counter(), probe.bytes_received
            m0, engine = session.streams.metrics_rate.count, session.exp.engine
            n0 = engine.measurements
            time.sleep(seconds)
            wall = time.perf_counter() - t0
            frames = probe.count("/som/tips", t0)
            key = "start" if not skip else "from_3000"
            out[f"big_lattice_frames_per_s_{key}"] = frames / wall
            measured_drawn = session.streams.metrics_rate.count - m0
            out[f"big_lattice_metrics_per_s_{key}"] = measured_drawn / wall
            # every measurement: the drawn frames', the history rows', the timeline's (if any)
            measured = session.exp.engine.measurements - (n0 if session.exp.engine is engine else 0)
            out[f"big_lattice_all_metrics_per_s_{key}"] = measured / wall
            out[f"big_lattice_kb_per_frame_{key}"] = (
                (probe.bytes_received - b0) / max(frames, 1) / 1e3)
            print(f"100x100 lattice, one tab, {label:20s}: {frames / wall:5.1f} frames/s, "
                  f"{out[f'big_lattice_kb_per_frame_{key}']:4.0f} kB a frame, "
                  f"{out[f'big_lattice_metrics_per_s_{key}']:4.1f} metric measurements/s "
                  f"for drawn frames, {out[f'big_lattice_all_metrics_per_s_{key}']:4.1f} in all "
                  f"(compact frame: {session.scene.compact}; {load_text()})", flush=True)
        print(f"(target: >= 25 frames/s; metrics at most {session.options.metrics_rate_hz:g}/s)")
        probe.close()
    finally:
        app.stop()
    return out


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the classroom figures."""
    seconds = 2.0 if quick else 5.0
    counts = (1, 5) if quick else (1, 5, 10, 20)
    out = many_tabs(counts, seconds)  # the default: one worker process per core
    if out["workers"] > 1:
        out.update(many_tabs(counts, seconds, workers=1))  # every session in one process
    out.update(big_lattice(seconds))
    from somik.benchmarks import follow  # the lecture (somik serve --lecture)

    out.update(follow.run(quick))
    if not quick:
        out.update(one_core(seconds))
    return out
