"""The figures of docs/deploy.md, measured on this machine with the throw-away servers the tests
use (tests/services.py: Debian's postgresql and nginx):

- trials/s of 1, 2 and 4 ``somik tune --jobs 1`` processes on one study (one worker each, as
  separate machines run them), on SQLite and on PostgreSQL (a small scenario, 5 x 5 lattice,
  2000 iterations, one seed, so that the storage's share shows);
- frames/s per tab with 10 and 20 headless tabs learning (10 x 10, 10 iterations a frame), on one
  ``somik serve`` (its workers behind its own listening process) and on two ``somik serve
  --workers 1`` behind nginx (docs/deploy.md's block), with the proxy's CPU.

    python tests/deploy_figures.py [--only tune|classroom] [--trials 8] [--seconds 10]

Every line says the machine's load average when it was measured.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import optuna
import psutil

from services import Classroom, Somik, postgres
from somik.app.probe import Probe, start_learning, wait_until
from somik.config import LearningConfig, SomikConfig, dumps_config

TINY = SomikConfig(learning=LearningConfig(rows=5, cols=5, iterations=2000))
SOURCES = [f"127.0.{k}.1" for k in range(1, 21)]
"""A client address per tab (nginx's ip_hash tells clients apart by address)."""


def load() -> str:
    return "load {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())


def trials_per_s(url: str, processes: int, trials: int, config: Path) -> float:
    """Completed trials per second of ``processes`` tune processes of ``trials`` trials each
    on one new study, from the first trial's start to the last one's end (the processes'
    imports and their final fresh-seed comparison left out)."""
    command = [sys.executable, "-m", "somik", "tune", "--trials", str(trials), "--seeds", "1",
               "--jobs", "1", "--confirm-seeds", "2", "--config", str(config), "--storage",
               url, "--study", "rate", "--quiet"]
    procs = [subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True) for _ in range(processes)]
    for proc in procs:
        _, err = proc.communicate(timeout=1800)
        assert proc.returncode == 0, err
    trials = [t for t in optuna.load_study(study_name="rate", storage=url).trials
              if t.state == optuna.trial.TrialState.COMPLETE]
    span = max(t.datetime_complete for t in trials) - min(t.datetime_start for t in trials)
    return len(trials) / span.total_seconds()


def tune_figures(trials: int) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    folder = Path(tempfile.mkdtemp(prefix="somik-rates-"))
    config = folder / "tiny.toml"
    config.write_text(dumps_config(TINY))
    print(f"trials/s of somik tune --jobs 1 processes on one study ({trials} trials each, 5x5, "
          "2000 iterations, 1 seed)")
    print("processes  SQLite  PostgreSQL (fsync on, as installed)")
    with postgres(durable=True) as pg:
        for n in (1, 2, 4):
            sqlite = trials_per_s(f"sqlite:///{folder}/rate{n}.db", n, trials, config)
            pgsql = trials_per_s(pg.url(), n, trials, config)
            print(f"{n:9d}  {sqlite:6.2f}  {pgsql:10.2f}   ({load()})", flush=True)


def cpu_s(pids: list[int]) -> float:
    total = 0.0
    for pid in pids:
        with contextlib.suppress(psutil.NoSuchProcess):
            times = psutil.Process(pid).cpu_times()
            total += times.user + times.system
    return total


def tree(pid: int) -> list[int]:
    return [pid, *(c.pid for c in psutil.Process(pid).children(recursive=True))]


def rates(url: str, n: int, seconds: float, proxy: list[int], servers: list[int]
          ) -> tuple[list[float], float, float]:
    """Frames/s of each of ``n`` learning tabs, the proxy's and the servers' cores used."""
    tabs = [Probe(url, timeout=60.0, source=SOURCES[k % len(SOURCES)]) for k in range(n)]
    try:
        for tab in tabs:
            start_learning(tab, iterations_per_frame=10, timeout=120.0)
        time.sleep(1.5)
        t0, p0, s0 = time.perf_counter(), cpu_s(proxy), cpu_s(servers)
        time.sleep(seconds)
        wall = time.perf_counter() - t0
        return ([t.count("/som/tips", t0) / wall for t in tabs], (cpu_s(proxy) - p0) / wall,
                (cpu_s(servers) - s0) / wall)
    finally:
        for tab in tabs:
            tab.close()
        time.sleep(2.0)


def warm(url: str) -> None:
    """Tabs from several clients learn until their first frames (every server's kernels)."""
    tabs = [Probe(url, timeout=60.0, source=s) for s in SOURCES[:6]]
    for tab in tabs:
        t0 = start_learning(tab, iterations_per_frame=10, timeout=300.0)
        wait_until(lambda tab=tab, t0=t0: tab.count("/som/tips", t0) > 0, 300.0)
    for tab in tabs:
        tab.close()
    time.sleep(5.0)


def classroom_figures(seconds: float) -> None:
    print(f"frames/s per tab (slowest, median) with tabs learning (10x10, 10 iterations a "
          f"frame), measured over {seconds:g} s")
    print("set-up                                tabs  slowest  median  proxy cores  "
          "server cores")
    direct = Somik()
    try:
        wait_until(lambda: "worker processes ready" in direct.text, 300.0)
        url = f"ws://127.0.0.1:{direct.port}"
        warm(url)
        listener = [direct.proc.pid]
        workers = [c.pid for c in psutil.Process(direct.proc.pid).children()]
        for n in (10, 20):
            got, proxy, servers = rates(url, n, seconds, listener, workers)
            print(f"direct: somik serve (2 workers)      {n:4d}  {min(got):7.1f}  "
                  f"{statistics.median(got):6.1f}  {proxy:11.2f}  {servers:12.2f}   ({load()})",
                  flush=True)
    finally:
        direct.stop()
    room = Classroom("--workers", "1")
    try:
        warm(room.url)
        assert room.nginx is not None
        proxy = room.nginx.pids()
        servers = [p for s in room.servers for p in tree(s.proc.pid)]
        for n in (10, 20):
            got, proxy_cores, server_cores = rates(room.url, n, seconds, proxy, servers)
            print(f"nginx: 2 x somik serve --workers 1   {n:4d}  {min(got):7.1f}  "
                  f"{statistics.median(got):6.1f}  {proxy_cores:11.2f}  {server_cores:12.2f}"
                  f"   ({load()})", flush=True)
    finally:
        room.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", choices=("tune", "classroom"))
    parser.add_argument("--trials", type=int, default=8, help="trials of each tune process")
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    if args.only in (None, "tune"):
        tune_figures(args.trials)
    if args.only in (None, "classroom"):
        classroom_figures(args.seconds)


if __name__ == "__main__":
    main()
