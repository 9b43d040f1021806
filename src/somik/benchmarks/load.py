"""A cheap load generator: headless tabs learning on a somik server, in a process of their own.

:func:`learning_tabs` starts ``python -m somik.benchmarks.load`` (optionally on the cores it is
given, ``os.sched_setaffinity``), which opens ``n`` tabs (:class:`somik.app.probe.Probe`), sets
each learning as a student would (:func:`somik.app.probe.start_learning`), then only counts the
lattice frames each receives (:meth:`~somik.app.probe.Probe.count_only`: a frame is
decompressed and searched for the lattice's node, not decoded), and prints, as one JSON line,
each tab's frames/s, the processor time the generator used and, given the server's process id,
the processor time the server (its process and its workers) used over the same seconds. So a
benchmark measures the server with the clients' cost known and small, and out of its own
process, and can say what the server spends on one frame: the classroom bench
(:mod:`somik.benchmarks.classroom`) and any other that needs tabs streaming (a lecture's
followers) call :func:`learning_tabs`.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import dataclass

from somik.app.probe import Probe, start_learning

FRAME_NODE = "/som/tips"
"""The scene node every lattice frame updates (the tips of the lattice)."""


@dataclass(frozen=True)
class TabLoad:
    """What the tabs of one :func:`learning_tabs` run received and cost.

    Attributes:
        rates: frames/s each tab received over the measured seconds.
        cpu_s: processor time (user + system) of the generator's process over them, s.
        seconds: the measured wall time, s.
        server_cpu_s: processor time of the server's processes over them, s (None: no
            server process id given).
    """

    rates: list[float]
    cpu_s: float
    seconds: float
    server_cpu_s: float | None = None

    @property
    def cores(self) -> float:
        """Cores the generator used while measuring."""
        return self.cpu_s / self.seconds

    @property
    def frames(self) -> float:
        """Frames all tabs received while measuring."""
        return sum(self.rates) * self.seconds

    @property
    def server_cores(self) -> float:
        """Cores the server used while measuring (nan: not measured)."""
        return float("nan") if self.server_cpu_s is None else self.server_cpu_s / self.seconds

    @property
    def server_ms_per_frame(self) -> float:
        """The server's processor time per frame a tab received, ms (nan: not measured)."""
        if self.server_cpu_s is None or self.frames <= 0:
            return float("nan")
        return 1000.0 * self.server_cpu_s / self.frames


def learning_tabs(
    url: str, n: int, seconds: float, iterations_per_frame: int = 10, settle: float = 1.5,
    cores: set[int] | None = None, node: str = FRAME_NODE, server_pid: int | None = None,
) -> TabLoad:
    """Open ``n`` tabs on the server at ``url`` (``ws://host:port``) in a process of their own
    (on ``cores`` if given), each learning at ``iterations_per_frame``; after ``settle`` s,
    count the frames (updates of ``node``) each receives for ``seconds`` s, and the processor
    time of process ``server_pid`` and its children meanwhile (if given); close them."""
    command = [sys.executable, "-m", "somik.benchmarks.load", url, str(n), str(seconds),
               str(iterations_per_frame), str(settle), node, str(server_pid or 0)]  # fmt: skip
    preexec = None
    if cores:
        def preexec() -> None:
            os.sched_setaffinity(0, cores)
    out = subprocess.run(command, capture_output=True, text=True, check=True,
                         preexec_fn=preexec, timeout=300.0 + settle + seconds)  # fmt: skip
    found = json.loads(out.stdout.strip().splitlines()[-1])
    return TabLoad(found["rates"], found["cpu_s"], found["seconds"], found["server_cpu_s"])


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def process_cpu_s(pid: int) -> float:
    """Processor time (user + system) process ``pid`` and its children (a server's workers)
    have used, s."""
    import psutil

    server = psutil.Process(pid)
    total = 0.0
    for process in (server, *server.children()):
        with contextlib.suppress(psutil.NoSuchProcess):
            times = process.cpu_times()
            total += times.user + times.system
    return total


def _generate(url: str, n: int, seconds: float, iterations_per_frame: int, settle: float,
              node: str, server_pid: int = 0) -> dict[str, object]:  # fmt: skip
    """The generator's process: the tabs, their counts, its processor time and the server's
    (process ``server_pid``, if not 0)."""
    tabs = [Probe(url, timeout=60.0) for _ in range(n)]
    try:
        for probe in tabs:
            start_learning(probe, iterations_per_frame=iterations_per_frame)
        for probe in tabs:
            probe.count_only(node)
        time.sleep(settle)  # every tab streaming
        server0 = process_cpu_s(server_pid) if server_pid else 0.0
        t0, cpu0 = time.perf_counter(), _cpu_s()
        time.sleep(seconds)
        wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
        server = process_cpu_s(server_pid) - server0 if server_pid else None
        rates = [probe.count(node, t0) / wall for probe in tabs]
    finally:
        for probe in tabs:
            probe.close()
    return {"rates": rates, "cpu_s": cpu, "seconds": wall, "server_cpu_s": server}


if __name__ == "__main__":
    url, n, seconds, per_frame, settle, node, pid = sys.argv[1:8]
    print(json.dumps(_generate(url, int(n), float(seconds), int(per_frame), float(settle),
                               node, int(pid))))  # fmt: skip
