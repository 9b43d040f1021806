"""The compile helper of ``somik learn``: on a fresh install, a child process compiles the
SOM learning kernel into numba's cache while the command imports; the command's other kernels
run interpreted, not compiled.

Why a second process. With an empty numba cache (a fresh install) ``somik learn`` spends most
of its time in numba's compiler, and that cost is numba's Python front end (type inference and
the wrappers of each compiled function; LLVM's optimisation is a fifth of it): it holds the
interpreter, so a thread cannot compile while the command's own thread imports (tyro, trimesh,
yourdfpy: about a second of processor time) or learns. Only a second process compiles beside
the command: it compiles :func:`somik._kernels.train_planar` (the largest, about 3 s of processor
time with its helpers) while the command imports.

Why a fork. The helper is a fork of the command (:class:`CompileAhead`), made once the command
has imported numba, set up its compiler's target (the typing and lowering registries, which
numba builds on its first use in a process) and looked in the cache; so the helper starts with
all of that done and does nothing but compile, and a warm run, which finds the kernel cached,
starts no helper at all. A helper started as a new interpreter before that would import numba
and set it up a second time (0.7 s of processor time) and, in a warm run, be started and
ended for nothing. A fork needs Linux (elsewhere a fork that does not exec is not safe with
every system library) and a command with one thread; otherwise the command compiles the
learning kernel itself (:func:`_can_fork`).

Why the rest interpreted. The command's other kernels (the lattice's positions and
:mod:`somik.robot`'s forward kinematics and Jacobian) take 1.5-2 s of processor time to compile
and about 0.2 s run as their twins (:mod:`somik._twin`: the kernels' Python source, the same
numbers to the bit) over a paper-arm run: on a loaded 2-core machine the first run's time is
its processor time, so ``somik learn`` on the paper's arm runs them as twins first, cold cache
or warm (a :class:`somik._twin.TwinsFirst` the command holds), for at most
:data:`TWINS_FIRST_BUDGET_S`, after which they compile (a large lattice). The metrics of a
small lattice are numpy and compile nothing (:func:`somik.lattice_measure.measured_compiled`).

How. :func:`somik.cli.main` calls :func:`compile_ahead_for` first thing, before its other
imports: for a ``somik learn`` on the paper's arm (:func:`learn_path` lists its kernels with
the argument types the command passes them; other arms, named by ``--robot``, ``--urdf`` or
``--config``, compile in the command as before) whose learning kernel is not in the cache
(``NUMBA_CACHE_DIR``), it forks the helper. A thread of the command holds numba's compiler lock
meanwhile, as the server's warm-up does (:mod:`somik.app.warmup`), and loads the kernel once
the helper reports it on its pipe. The command waits for that lock before it learns
(:func:`somik._twin.wait_for_compiles`): learning on the twin instead would take more
processor time than the compile (4 s over a Table 1 run). A cold run's files are a warm run's
to the byte. The helper is not niced: the command waits for it, so on a machine without a free
core a lower priority would only give its share to the other processes.

What is left of a first run's extra time. With every core held by another process (load 2 on
2 cores) a first run costs its processor time: a warm run's (about 2 s: imports 1.1 s, numba's
start and the kernel loaded from the cache 0.7 s, learning and readout 0.25 s) plus the
learning kernel's compile in the helper (3.0-3.2 s), so it takes about 2.5 times a warm run's
processor time (``somik bench --only startup`` prints the phases). Nothing else is compiled or
set up twice, so within 2 times needs that compile to take at most a warm run's processor time
(docs/architecture.md says where the compile's time goes and what was tried).

The helper never outlives the command: a command that ends by an error or Ctrl-C ends it; one
that succeeds waits for it (so that the next run finds the learning kernel cached); and the
helper exits by itself when the command's end of a pipe closes (the command killed). If it
fails, the lock is released and the command compiles the learning kernel itself, as without a
helper.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterator, Sequence
from typing import Any

TWINS_FIRST_BUDGET_S = 0.5
"""Most time ``somik learn`` on the paper's arm runs :func:`_twins_first` interpreted, s;
then they compile (a large lattice's positions take longer interpreted than compiled)."""

_OTHER_ARM_OPTIONS = ("--robot", "--urdf", "--config", "--tool-frame", "--package-path")
"""Options of ``somik learn`` that may name an arm other than the paper's (whose kernels the
helper does not compile)."""


def learn_path() -> list[tuple[str, str, tuple[Any, ...]]]:
    """The kernels ``somik learn`` runs on the paper's arm, the helper's first (the learning
    kernel first): ``(module, function name, argument types)`` as the command passes them
    (C-contiguous float64 arrays, the arm's own arrays read-only; a test checks them against
    a run). The metrics of a small lattice are numpy
    (:func:`somik.lattice_measure.measured_compiled`)."""
    from numba import types

    f8, b1 = types.float64, types.boolean

    def a(ndim: int, readonly: bool = False) -> types.Array:
        return types.Array(f8, ndim, "C", readonly=readonly)

    arm = a(1, readonly=True)  # the arm's lengths and joint limits
    return [
        ("somik._kernels", "train_planar",
         (a(2), a(2), a(2), arm, f8, arm, arm, a(2), a(1), a(1), a(1), b1, b1, f8, b1, b1)),
        ("somik._kernels", "wrist_positions", (a(2), arm, f8)),
        ("somik._kernels", "tip_positions", (a(2), arm, f8)),
        ("somik.robot.chain", "_fk_kernel",
         (a(3, readonly=True), a(2, readonly=True), a(2, readonly=True), a(2), a(4))),
        ("somik.robot.chain", "_jacobian_kernel", (a(4), a(2, readonly=True), a(3))),
    ]  # fmt: skip


def _compiled_by_the_helper() -> list[tuple[str, str, tuple[Any, ...]]]:
    """The part of :func:`learn_path` the helper compiles: the learning kernel, the largest
    (about 3 s of processor time, more than the command takes to import meanwhile)."""
    return learn_path()[:1]


def _twins_first() -> list[tuple[str, str, tuple[Any, ...]]]:
    """The rest of :func:`learn_path`: kernels the command runs as their twins (the lattice's
    positions, :mod:`somik.robot`'s forward kinematics and Jacobian: 0.2 s of a paper-arm run
    interpreted against 1.5-2 s to compile them), :class:`somik._twin.TwinsFirst`."""
    return learn_path()[1:]


def _kernel(module: str, name: str) -> Any:
    return getattr(importlib.import_module(module), name)


class CompileAhead:
    """The helper process, and the command's thread that holds numba's compiler lock until
    the helper is done and loads each kernel the helper reports.

    The helper is a fork of the command (made at construction, while the command has one
    thread and numba imported): it has numba's start behind it already, compiles the
    command's share of :func:`learn_path` into numba's cache, reports each kernel on a pipe
    and exits; it exits by itself when the command's end of a second pipe closes (the command
    killed). :meth:`follow` starts the thread; :meth:`close` ends both (``wait=True``: let the
    helper finish its list first).
    """

    def __init__(self) -> None:
        reports, report = os.pipe()  # the helper writes the names of the kernels it cached
        alive, keep_alive = os.pipe()  # the command holds keep_alive until it ends
        try:
            pid = os.fork()
        except OSError:  # no process to be had (a limit reached)
            for end in (reports, report, alive, keep_alive):
                os.close(end)
            raise
        if pid == 0:  # the helper: never returns into the command's code
            code = 1
            try:
                os.close(reports)
                os.close(keep_alive)
                code = _compile(report, alive)
            finally:
                os._exit(code)
        os.close(report)
        os.close(alive)
        self.pid = pid
        """The helper's process id."""
        self._reports = os.fdopen(reports, "r")
        self._keep_alive = keep_alive
        self._reaped = False
        self._thread: threading.Thread | None = None
        self.ready: list[str] = []
        """The kernels the helper has compiled and this process has loaded, in order."""

    def follow(self) -> None:
        """Start the thread that holds numba's compiler lock (returns once it holds it)."""
        held = threading.Event()
        self._thread = threading.Thread(
            target=self._follow, args=(held,), name="somik-compile-ahead", daemon=True
        )
        self._thread.start()
        held.wait()

    def _follow(self, held: threading.Event) -> None:
        from numba.core.compiler_lock import global_compiler_lock

        signatures = {name: (module, sig) for module, name, sig in _compiled_by_the_helper()}
        with global_compiler_lock:  # a call of an uncompiled kernel runs as its twin meanwhile
            held.set()
            for line in self._reports:
                name = line.strip()
                if name not in signatures:
                    continue
                module, sig = signatures[name]
                with contextlib.suppress(Exception):  # the command compiles it itself then
                    _kernel(module, name).compile(sig)  # from the cache the helper wrote
                    self.ready.append(name)
                if len(self.ready) == len(signatures):
                    return  # the command learns at once, the helper exits meanwhile

    def close(self, wait: bool) -> None:
        """End the helper: with ``wait``, after it has compiled its whole list (and then compile
        here what of :func:`learn_path` this process could not load, so that the next run
        finds all of it cached); else at once."""
        if not wait:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGTERM)
        self._reap(None if wait else 5.0)
        os.close(self._keep_alive)
        if self._thread is not None:
            self._thread.join()
        self._reports.close()
        if wait and self._thread is not None:
            for module, name, sig in _compiled_by_the_helper():
                _kernel(module, name).compile(sig)  # loaded already, or compiled now

    def _reap(self, timeout: float | None) -> None:
        """Wait for the helper to exit (at most ``timeout`` s, then kill it)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._reaped:
            flags = 0 if deadline is None else os.WNOHANG
            try:
                self._reaped = os.waitpid(self.pid, flags)[0] == self.pid
            except ChildProcessError:  # reaped already
                self._reaped = True
            if self._reaped:
                return
            if time.monotonic() >= deadline:  # type: ignore[operator]
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.pid, signal.SIGKILL)
                deadline = None
            else:
                time.sleep(0.01)


def _learns_the_paper_arm(argv: Sequence[str]) -> bool:
    """Whether ``argv`` is a ``somik learn`` run on the paper's arm (not ``--help``)."""
    if not argv or argv[0] != "learn":
        return False
    return not any(
        arg in ("-h", "--help") or arg.split("=")[0] in _OTHER_ARM_OPTIONS for arg in argv
    )


def _can_fork() -> bool:
    """Whether this process can start the helper: Linux (elsewhere a fork that does not exec
    is not safe with every system library numpy may use), and one thread only (a fork copies
    the locks other threads hold, which the helper could then wait for forever)."""
    return sys.platform.startswith("linux") and threading.active_count() == 1


@contextlib.contextmanager
def compile_ahead_for(argv: Sequence[str]) -> Iterator[CompileAhead | None]:
    """Around a run of the ``somik`` command on ``argv``: the compile helper, where ``argv`` is
    a ``somik learn`` on the paper's arm, some kernel of the helper's part of
    :func:`learn_path` is not in numba's cache and this process can fork (:func:`_can_fork`);
    else None. The helper ends with the block: after its list when the block succeeds, at once
    when it raises (an error, ``--help``, Ctrl-C). For a ``somik learn`` on the paper's arm
    the command's small kernels run as their twins within the block (:func:`_twins_first`,
    :class:`somik._twin.TwinsFirst`)."""
    if not _learns_the_paper_arm(argv):
        yield None
        return
    from somik._twin import TwinsFirst  # numba: the helper is a fork made after this import

    twins = TwinsFirst(((m, n) for m, n, _ in _twins_first()), TWINS_FIRST_BUDGET_S)
    helper = None
    if _needed() and _can_fork():
        with contextlib.suppress(OSError):  # no helper to be had: the command compiles
            helper = CompileAhead()
    with twins.running():
        if helper is None:
            yield None
            return
        try:
            helper.follow()
            yield helper
        except BaseException:
            helper.close(wait=False)
            raise
        helper.close(wait=True)


def _needed() -> bool:
    """Whether some kernel of the helper's part of :func:`learn_path` is not in numba's cache
    (False as well with numba's jit disabled, or where numba's cache cannot be read as
    :func:`somik._jit.load_cached` reads it: the command then compiles what it needs
    itself). Looking sets
    up numba's compiler (its target), which the helper then has ready."""
    from numba.core.registry import CPUDispatcher

    from somik import _kernels
    from somik._jit import load_cached

    if not isinstance(_kernels.train_planar, CPUDispatcher):
        return False
    try:
        return not all(
            load_cached(_kernel(module, name), sig)
            for module, name, sig in _compiled_by_the_helper()
        )
    except Exception:  # another numba's internals
        return False


def _exit_with_the_command(alive: int) -> None:
    """In the helper: exit when the command's end of the ``alive`` pipe closes (it ended)."""
    while os.read(alive, 1):
        pass
    os._exit(0)


def _compile(report: int, alive: int) -> int:
    """The helper: compile its part of :func:`learn_path` in order into numba's cache, writing
    each kernel's name to the ``report`` pipe once cached; exit status 0. Anything that goes
    wrong ends it (status 1) without a word: the command then compiles and says so itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the command ends the helper
    warnings.simplefilter("ignore")
    gc.disable()  # a short life: the collector's passes over numba's many objects spared
    threading.Thread(target=_exit_with_the_command, args=(alive,), daemon=True).start()
    for module, name, sig in _compiled_by_the_helper():
        _kernel(module, name).compile(sig)
        os.write(report, f"{name}\n".encode())
    return 0
