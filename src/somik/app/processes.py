"""``somik serve`` in worker processes: one listening process, each tab's session in a worker.

One Python process runs one thread of Python at a time: a classroom of tabs learning at once
needs more frames than one interpreter delivers (it stalls near one core, each tab's frame
threads and viser's event loop taking turns). With ``--workers N`` (default: one
per core this process may use) the process the user starts

- checks and binds ``--host``/``--port`` itself (a taken port or an unusable host is one line,
  exit status 2, before any worker starts; ``--port 0`` prints the port taken);
- starts N workers, each ``python -m somik.app.processes``: a whole somik server
  (:class:`~somik.app.server.App`) on 127.0.0.1 and a free port, with ``1/N`` of the frame
  budget (:class:`~somik.app.budget.FrameBudget`), reporting its port on its standard output;
- hands each TCP connection to the ready worker with the fewest open connections and copies the
  bytes both ways (a small asyncio proxy): the page, its files, uploads and the tab's websocket,
  which stays on that worker for its life. Closing a tab closes both connections at once, so
  its session ends as it does without workers. A connection is handed to a worker once it has
  sent something, and one that carries nothing is closed (:mod:`~somik.app.relay`);
- asks each worker every few seconds whether it serves (:mod:`~somik.app.health`): one that
  has not answered gets no new connection, one that missed several answers in a row (hung,
  e.g. stopped) is stopped and replaced.

The page is served as soon as the first worker is ready (the others join when they are; a
worker's kernels compile in the background, as a single server's do, and the numba cache on
disk is shared: a cold start compiles once per worker at worst). A worker that stops is
replaced in the background; the tabs it held are lost, the others carry on.

Workers end with the listening process: each reads its standard input, a pipe from the
listening process, until it closes, which happens when that process exits for any reason
(Ctrl-C, a kill, even ``kill -9``, or a crash), and then stops its server. Workers run in a
session of their own, so a Ctrl-C at the terminal reaches only the listening process, which
stops them in order.

This module imports no viser, numba or mesh library in the listening process: it starts in a
fraction of a second and only the workers load the app.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import os
import signal
import socket
import sys
import threading
import typing
from collections.abc import Callable

from somik.config import ServeConfig, SomikConfig, dumps_config, loads_config, usable_cores
from somik.errors import SomikError, one_line

from . import health
from .address import (
    address_family,
    announce,
    check_host,
    check_port,
    port_taken,
    shown_url,
)
from .lecture_hub import LectureHub, lecture_links, new_secret, print_links
from .place import Place
from .relay import RelayTimes, first_bytes, relay


@dataclasses.dataclass(frozen=True)
class WorkerTimes:
    """How long the listening process waits for its workers, s."""

    start_s: float = 300.0
    """Longest wait for a worker to report its port (a first start on a fresh install loads
    the arm and imports the app: seconds; a slow shared machine more)."""
    stop_s: float = 5.0
    """Longest wait for a worker to stop after its pipe closed (then it is killed)."""
    restart_s: float = 1.0
    """Pause before a worker that stopped is replaced (a worker failing at once does not spin)."""


class Worker:
    """One worker process: its port once ready and its open connections."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.process: asyncio.subprocess.Process | None = None
        self.port: int | None = None
        self.connections = 0
        """TCP connections handed to this worker and still open."""
        self.failed_starts = 0
        """Starts in a row that stopped before the worker was ready."""
        self.answering = True
        """Whether it answered the last question of :mod:`~somik.app.health`."""

    @property
    def ready(self) -> bool:
        return self.port is not None and self.process is not None \
            and self.process.returncode is None


class WorkerPool:
    """The workers of one listening server and the proxy that hands them connections.

    Args:
        config: The configuration every session starts from (sent to each worker).
        count: Worker processes.
        times: How long to wait for them.
        on_line: Prints a line of the server's log (a worker stopped, a worker replaced).
        checks: How a hung worker is told (:mod:`~somik.app.health`).
        idle: When a connection that carries nothing is closed (:mod:`~somik.app.relay`).
        address: The host:port the listening process serves on (each worker's tabs show it).
        lecture: The lecturer's secret and the lecture hub's port (``--lecture``), given to
            every worker.
    """

    def __init__(
        self, config: SomikConfig, count: int, times: WorkerTimes | None = None,
        on_line: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True),
        checks: health.HealthTimes | None = None, idle: RelayTimes | None = None,
        address: str = "", lecture: tuple[str, int] | None = None,
    ) -> None:
        self.config = config
        self.address = address
        """The host:port the listening process serves on (each worker's tabs show it)."""
        self.lecture = lecture
        self.times = times or WorkerTimes()
        self.checks = checks or health.HealthTimes()
        self.idle = idle or RelayTimes()
        self.workers = [Worker(i) for i in range(count)]
        self.on_line = on_line
        self._any_ready: asyncio.Event | None = None
        self._failed: asyncio.Future[str] | None = None
        self.given_up: asyncio.Future[str] | None = None
        """Done, with the reason, once no worker is left (each failed to start twice in a row
        after it stopped)."""
        self._tasks: set[asyncio.Task[None]] = set()
        self._closing = False

    # -- workers ------------------------------------------------------------------------------

    async def start(self) -> None:
        """Start every worker; return once one is ready. Raises :class:`SomikError` with the
        first worker's reason if a worker cannot start (a URDF that cannot be read) before any
        is ready."""
        loop = asyncio.get_running_loop()
        self._any_ready = asyncio.Event()
        self._failed = loop.create_future()
        self.given_up = loop.create_future()
        for worker in self.workers:
            self._spawn(worker, delay=0.0)
        ready = loop.create_task(self._any_ready.wait())
        done, _ = await asyncio.wait({ready, self._failed}, timeout=self.times.start_s,
                                     return_when=asyncio.FIRST_COMPLETED)
        if self._failed.done():
            ready.cancel()
            raise SomikError(self._failed.result())
        if not done:
            ready.cancel()
            raise SomikError(f"no worker process started within {self.times.start_s:g} s")

    def _spawn(self, worker: Worker, delay: float) -> None:
        self._task(self._run(worker, delay))

    def _task(self, work: typing.Coroutine[None, None, None]) -> None:
        task = asyncio.get_running_loop().create_task(work)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _watch(self, worker: Worker, process: asyncio.subprocess.Process) -> None:
        """Stop ``process`` (so that it is replaced) once :func:`health.watch` finds it hung."""
        port = worker.port
        assert port is not None

        def serving() -> bool:
            return worker.process is process and worker.port == port and not self._closing

        def answered(ok: bool) -> None:
            worker.answering = ok

        if await health.watch(port, serving, answered, self.checks):
            self.on_line(f"somik: worker {worker.index + 1} has not answered for "
                         f"{self.checks.hung_after_s:g} s (hung); stopping it")
            with contextlib.suppress(ProcessLookupError):
                process.kill()

    async def _run(self, worker: Worker, delay: float) -> None:
        """Run ``worker`` until it exits; replace it unless the pool is closing."""
        await asyncio.sleep(delay)
        if self._closing:
            return
        replacing = worker.process is not None
        toml = dumps_config(self.config).encode()  # the configuration's own text form
        lecture = "" if self.lecture is None else " {} {}".format(*self.lecture)
        head = _header(len(self.workers), len(toml), worker.index + 1, self.address)
        payload = head.rstrip(b"\n") + lecture.encode() + b"\n" + toml
        process = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "somik.app.processes", env=_worker_environment(),
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            start_new_session=True,  # a Ctrl-C at the terminal reaches the listening process only
        )
        worker.process, worker.port, worker.connections = process, None, 0
        assert process.stdin is not None and process.stdout is not None
        process.stdin.write(payload)  # the pipe stays open: its end is the worker's signal
        with contextlib.suppress(ConnectionError):
            await process.stdin.drain()
        error = None
        while line := (await process.stdout.readline()).decode(errors="replace").strip():
            kind, _, rest = line.partition(" ")
            if kind == "ready":
                worker.port, worker.answering = int(rest), True
                worker.failed_starts = 0
                self._task(self._watch(worker, process))
                assert self._any_ready is not None
                self._any_ready.set()
                if replacing:
                    self.on_line(f"somik: worker {worker.index + 1} ready again")
                elif all(w.ready for w in self.workers):
                    self.on_line(f"somik: all {len(self.workers)} worker processes ready")
            elif kind == "error":
                error = rest
        status = await process.wait()
        if worker.port is None:  # stopped before it was ready
            worker.failed_starts += 1
        worker.port = None
        if self._closing:
            return
        assert self._failed is not None
        reason = error or f"exit status {status}"
        if not self._any_ready.is_set():  # none has started: neither will another
            if not self._failed.done():
                self._failed.set_result(error or f"a worker process stopped as it started "
                                        f"({reason})")
            return
        if worker.failed_starts >= 2:  # it would fail again: not started in a loop
            serving = [w for w in self.workers if w.failed_starts < 2]  # or restarting
            left = f"serving on the other {len(serving)}" if serving else "no worker is left"
            self.on_line(f"somik: worker {worker.index + 1} failed to start twice in a row "
                         f"({reason}); it is not started again, {left}")
            if not serving and not self.given_up.done():
                self.given_up.set_result(f"every worker process failed to start twice in a row "
                                         f"({reason})")
            return
        self.on_line(f"somik: worker {worker.index + 1} stopped ({reason}); starting another")
        self._spawn(worker, self.times.restart_s)

    async def close(self) -> None:
        """Stop every worker: close its pipe (it stops its server), kill it if it has not
        exited within ``times.stop_s``."""
        self._closing = True
        processes = [w.process for w in self.workers if w.process is not None]
        for process in processes:
            if process.stdin is not None:
                process.stdin.close()
        waits = [p.wait() for p in processes if p.returncode is None]
        if waits:
            await asyncio.wait([asyncio.ensure_future(w) for w in waits],
                               timeout=self.times.stop_s)
            for process in processes:
                if process.returncode is None:
                    with contextlib.suppress(ProcessLookupError):
                        process.kill()
            for process in processes:
                await process.wait()
        for task in list(self._tasks):
            task.cancel()

    # -- connections --------------------------------------------------------------------------

    def pick(self) -> Worker | None:
        """The ready worker with the fewest open connections (the first of equals), if any;
        one that has not answered :mod:`~somik.app.health` only when none else is ready."""
        ready = [w for w in self.workers if w.ready]
        ready = [w for w in ready if w.answering] or ready
        return min(ready, key=lambda w: w.connections) if ready else None

    async def _wait_for_worker(self) -> Worker | None:
        """:meth:`pick`, waiting up to ``times.start_s`` while no worker is ready (each is
        being replaced)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.times.start_s
        while (worker := self.pick()) is None and loop.time() < deadline and not self._closing:
            await asyncio.sleep(0.05)
        return worker

    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """Copy one client connection to and from the worker :meth:`pick` chooses (another
        one if that worker has just stopped)."""
        upstream: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None
        held: tuple[Worker, asyncio.subprocess.Process | None] | None = None
        try:
            sent = await first_bytes(reader, self.idle.first_bytes_s)
            for _ in self.workers if sent else ():  # no worker for a connection that sends none
                worker = await self._wait_for_worker()
                if worker is None:
                    break
                held = worker, worker.process
                worker.connections += 1
                try:
                    upstream = await asyncio.open_connection("127.0.0.1", worker.port)
                    break
                except OSError:
                    worker.connections -= 1
                    held = None
            if upstream is not None:
                upstream[1].write(sent)
                await relay((reader, writer), upstream, self.idle)
        finally:
            if held is not None and held[0].process is held[1]:  # not since replaced
                held[0].connections -= 1
            for w in (writer, upstream[1] if upstream else None):
                if w is not None:
                    w.close()
                    with contextlib.suppress(OSError):
                        await w.wait_closed()


def _header(count: int, size: int, index: int, address: str) -> bytes:
    """The first line a worker reads: the worker count, the configuration's size, and where
    its tabs run (its number and the listening address, :class:`~somik.app.place.Place`)."""
    return f"{count} {size} {index} {address}\n".encode()


def _worker_environment() -> dict[str, str]:
    """This process's environment, with the folder this somik was imported from first on the
    module path: a worker runs the same somik as the process that starts it (a checkout's, not
    another installed one)."""
    import somik

    root = os.path.dirname(os.path.dirname(os.path.abspath(somik.__file__)))
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": root + (os.pathsep + path if path else "")}


async def _listen(config: SomikConfig, serve: ServeConfig) -> None:
    count = serve.worker_count
    try:  # bound and listening: a connection waits in the queue until a worker is ready
        listener = socket.create_server((serve.host, serve.port), family=address_family(serve.host))
    except OSError as exc:
        raise port_taken(serve.host, serve.port, exc) from None
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        loop.add_signal_handler(sig, stop.set)
    hub, lecture = None, None
    if serve.lecture:  # the secret goes to the workers by their pipes, never to a log
        hub = LectureHub(lambda line: print(line, file=sys.stderr, flush=True))
        lecture = new_secret(), await hub.start()
    pool = WorkerPool(config, count, address=Place.of(serve.host, listener.getsockname()[1])
                      .address, lecture=lecture)
    try:
        starting = loop.create_task(pool.start())
        stopped = loop.create_task(stop.wait())
        await asyncio.wait({starting, stopped}, return_when=asyncio.FIRST_COMPLETED)
        if not starting.done():  # interrupted while the workers start
            starting.cancel()
            return
        stopped.cancel()
        starting.result()  # a worker's reason it could not start
        async with await asyncio.start_server(pool.handle, sock=listener):
            cores = usable_cores()
            url = shown_url(serve.host, listener.getsockname()[1])
            announce(url, serve.host, f"{count} worker processes on {cores} cores; ")
            if lecture is not None:
                print_links(*lecture_links(url, lecture[0]))
            if count > cores:
                print(f"somik: warning: {count} workers share {cores} cores: no faster than "
                      f"{cores}", flush=True)
            stopped = loop.create_task(stop.wait())
            assert pool.given_up is not None
            await asyncio.wait({stopped, pool.given_up}, return_when=asyncio.FIRST_COMPLETED)
            stopped.cancel()
            if pool.given_up.done():
                raise SomikError(pool.given_up.result())
    finally:
        await pool.close()
        if hub is not None:
            await hub.close()
        listener.close()


def serve(config: SomikConfig, listen: ServeConfig | None = None) -> None:
    """Run the browser app until interrupted (Ctrl-C).

    Args:
        config: Starting configuration of every session; ``config.robot`` picks the arm.
        listen: Where to listen and how many worker processes run the sessions (default
            :class:`~somik.config.ServeConfig`: 127.0.0.1:8080, one worker per core); with one
            worker every session runs in this process
            (:func:`~somik.app.server.serve_here`), else in workers (:func:`serve_workers`).
    """
    listen = listen or ServeConfig()
    if listen.worker_count == 1:
        from .server import serve_here

        serve_here(config, listen.host, listen.port, lecture=listen.lecture)
    else:
        serve_workers(config, listen)


def serve_workers(config: SomikConfig, serve: ServeConfig) -> None:
    """Run ``somik serve`` with ``serve.worker_count`` worker processes until interrupted
    (Ctrl-C, SIGTERM or SIGHUP), then stop them.

    Raises:
        ConfigError: ``serve.host`` cannot be listened on, or ``serve.port`` is taken.
        SomikError: a worker could not start its server (the arm's URDF cannot be read).
    """
    check_host(serve.host)
    check_port(serve.host, serve.port)
    asyncio.run(_listen(config, serve))


# -- the worker side ---------------------------------------------------------------------------


def run_worker() -> int:
    """A worker's life (``python -m somik.app.processes``): read the worker count and the
    configuration (TOML, :func:`~somik.config.dumps_config`) from standard input, start a
    somik server on 127.0.0.1 and a free port with its share of the frame budget, say
    ``ready PORT`` (or ``error REASON``) on standard output, and serve until standard input
    closes (the listening process stopped it or is gone)."""
    report = os.fdopen(os.dup(1), "w", buffering=1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # viser's banner and prints go nowhere; the report pipe stays
    os.close(devnull)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the listening process decides when to stop
    head = sys.stdin.buffer.readline().decode().split()
    if len(head) < 2:  # the listening process went before it sent the configuration
        return 0
    count, size = int(head[0]), int(head[1])
    config = loads_config(sys.stdin.buffer.read(size).decode())
    index, address = (int(head[2]), head[3]) if len(head) >= 4 else (0, "")

    from .lecture import LectureSettings
    from .options import StreamOptions
    from .server import App

    lecture = LectureSettings(head[4], int(head[5])) if len(head) >= 6 else None

    defaults = StreamOptions()
    options = dataclasses.replace(
        defaults, server_frames_per_s=defaults.server_frames_per_s / count)
    serving = threading.Event()
    gone = threading.Event()

    def watch() -> None:  # the pipe closes: the listening process stopped this worker or died
        sys.stdin.buffer.read()
        gone.set()
        if not serving.is_set():
            os._exit(0)  # still starting: nobody is left to serve

    threading.Thread(target=watch, name="somik-listener-pipe", daemon=True).start()
    try:
        try:
            place = Place(address, index, count) if address else None
            app = App(config, host="127.0.0.1", port=0, options=options, place=place,
                      lecture=lecture)
        except SomikError as exc:
            report.write(f"error {one_line(str(exc))}\n")
            report.flush()
            sys.stderr.flush()
            os._exit(2)  # the pipe's watcher is still reading: no interpreter shutdown
        serving.set()
        report.write(f"ready {app.port}\n")
    except BrokenPipeError:  # the listening process is gone (killed while this one started)
        os._exit(0)
    gone.wait()
    stopping = threading.Thread(target=app.stop, name="somik-stop", daemon=True)
    stopping.start()  # the sessions end (their threads joined), at most half the parent's wait
    stopping.join(WorkerTimes().stop_s / 2)
    sys.stderr.flush()
    os._exit(0)  # viser's threads are not waited for


if __name__ == "__main__":
    sys.exit(run_worker())
