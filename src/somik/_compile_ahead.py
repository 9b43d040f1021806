"""The compile helper of ``somik learn``: on a fresh install, a child process compiles the
SOM learning kernel into numba's cache while the command imports; the command's other kernels
run interpreted, not compiled.

Why a second process. With an empty numba cache (a fresh install) ``somik learn`` spends most
of its time in numba's compiler, and that cost is numba's Python front end (type inference and
the wrappers of each compiled function; LLVM's optimisation is a small part): it holds the
interpreter, so a thread cannot compile while the command's own thread imports (tyro, trimesh,
yourdfpy: 1.5-2.5 s) or learns. Only a second process compiles beside the command: it compiles
:func:`somik._kernels.train_planar` (the largest, 3-4 s of processor time with its helpers)
while the command imports.

Why the rest interpreted. The command's other kernels (the lattice's positions and
:mod:`somik.robot`'s forward kinematics and Jacobian) take 1.5-2 s of processor time to compile
and about 0.2 s run as their twins (:mod:`somik._twin`: the kernels' Python source, the same
numbers to the bit) over a paper-arm run: on a loaded 2-core machine the first run's time is
its processor time, so ``somik learn`` on the paper's arm runs them as twins first, cold cache
or warm (:class:`somik._twin.TwinsFirst`), for at most :data:`TWINS_FIRST_BUDGET_S`, after
which they compile (a large lattice). The metrics of a small lattice are numpy and compile
nothing (:func:`somik.som.lattice_metrics_part_for`).

How. :func:`somik.cli.main` starts the helper first thing, before those imports, when the
command is a ``somik learn`` on the paper's arm (:func:`learn_path` lists its kernels with the
argument types the command passes them; other arms, named by ``--robot``, ``--urdf`` or
``--config``, compile in the command as before), and ends it at once if the command then finds
the learning kernel in the cache (``NUMBA_CACHE_DIR``; it looks after starting the helper,
because importing numba to look takes a few tenths of a second). A thread of the command
(:class:`CompileAhead`) holds numba's compiler lock meanwhile, as the server's warm-up does
(:mod:`somik.app.warmup`), and loads the kernel once the helper reports it on its pipe. The
command waits for that lock before it learns (:func:`somik._twin.wait_for_compiles`): learning
on the twin instead would take the processor the compile needs for a few hundred iterations
that take a millisecond compiled. A cold run's files are a warm run's to the byte.

The helper never outlives the command: a command that ends by an error or Ctrl-C ends it; one
that succeeds waits for it (so that the next run finds the learning kernel cached); and the
helper exits by itself when the command's end of the pipe closes (the command killed). If it
fails, the lock is released and the command compiles the learning kernel itself, as without a
helper.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import subprocess
import sys
import threading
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
    (:func:`somik.som.lattice_metrics_part_for`)."""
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
    (3-4 s of processor time, more than the command takes to import meanwhile)."""
    return learn_path()[:1]


def _twins_first() -> list[tuple[str, str, tuple[Any, ...]]]:
    """The rest of :func:`learn_path`: kernels the command runs as their twins (the lattice's
    positions, :mod:`somik.robot`'s forward kinematics and Jacobian: 0.2 s of a paper-arm run
    interpreted against 1.5-2 s to compile them), :class:`somik._twin.TwinsFirst`."""
    return learn_path()[1:]


def _kernel(module: str, name: str) -> Any:
    return getattr(importlib.import_module(module), name)


def _cached(kernel: Any, signature: tuple[Any, ...]) -> bool:
    """Whether ``kernel`` has a compiled version for ``signature`` in this process or in
    numba's cache (then it is loaded, as its first call would load it)."""
    if signature in kernel.overloads:
        return True
    from numba.core.compiler_lock import global_compiler_lock

    with global_compiler_lock:
        # what numba's Dispatcher.compile does on a cache hit, without compiling on a miss
        compiled = kernel._cache.load_overload(signature, kernel.targetctx)
        if compiled is None:
            return False
        kernel.targetctx.insert_user_function(
            compiled.entry_point, compiled.fndesc, [compiled.library]
        )
        kernel.add_overload(compiled)
        return True


class CompileAhead:
    """The helper process, and the command's thread that holds numba's compiler lock until
    both are done: it compiles the command's share of :func:`learn_path` and loads each kernel
    the helper reports.

    Started by :func:`compile_ahead_for`; :meth:`close` ends both (``wait=True``: let the
    helper finish its list first).
    """

    def __init__(self) -> None:
        self._process = subprocess.Popen(
            [sys.executable, "-m", "somik._compile_ahead"], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, text=True, env=os.environ.copy(),
        )  # fmt: skip
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self.ready: list[str] = []
        """The kernels the helper has compiled and this process has loaded, in order."""

    def follow(self) -> None:
        """Start the thread that holds numba's compiler lock (returns once it holds it)."""
        from numba.core.compiler_lock import global_compiler_lock

        self._lock = global_compiler_lock
        held = threading.Event()
        self._thread = threading.Thread(
            target=self._follow, args=(held,), name="somik-compile-ahead", daemon=True
        )
        self._thread.start()
        held.wait()

    @property
    def pid(self) -> int:
        return self._process.pid

    def _follow(self, held: threading.Event) -> None:
        signatures = {name: (module, sig) for module, name, sig in _compiled_by_the_helper()}
        with self._lock:  # a call of an uncompiled kernel runs as its twin meanwhile
            held.set()
            assert self._process.stdout is not None
            for line in self._process.stdout:
                name = line.strip()
                if name not in signatures:
                    continue
                module, sig = signatures[name]
                with contextlib.suppress(Exception):  # the command compiles it itself then
                    _kernel(module, name).compile(sig)  # from the cache the helper wrote
                    self.ready.append(name)

    def close(self, wait: bool) -> None:
        """End the helper: with ``wait``, after it has compiled its whole list (and then compile
        here what of :func:`learn_path` this process could not load, so that the next run
        finds all of it cached); else at once."""
        if not wait:
            self._closing.set()
            if self._process.poll() is None:
                self._process.terminate()
        try:
            self._process.wait(timeout=None if wait else 5.0)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        with contextlib.suppress(OSError):  # after the helper: its end of the pipe ends it
            self._process.stdin.close()  # type: ignore[union-attr]
        if self._thread is not None:
            self._thread.join()
        self._process.stdout.close()  # type: ignore[union-attr]
        if wait and self._thread is not None:
            for module, name, sig in _compiled_by_the_helper():
                _kernel(module, name).compile(sig)  # loaded already, or compiled now


def _learns_the_paper_arm(argv: Sequence[str]) -> bool:
    """Whether ``argv`` is a ``somik learn`` run on the paper's arm (not ``--help``)."""
    if not argv or argv[0] != "learn":
        return False
    return not any(
        arg in ("-h", "--help") or arg.split("=")[0] in _OTHER_ARM_OPTIONS for arg in argv
    )


@contextlib.contextmanager
def compile_ahead_for(argv: Sequence[str]) -> Iterator[CompileAhead | None]:
    """Around a run of the ``somik`` command on ``argv``: the compile helper, where ``argv`` is
    a ``somik learn`` on the paper's arm and some kernel of the helper's part of
    :func:`learn_path` is not in numba's cache; else None (a helper started is ended at once).
    The helper ends with the block: after its list when the block succeeds, at once when it
    raises (an error, ``--help``, Ctrl-C). For a ``somik learn`` on the paper's arm the
    command's small kernels run as their twins within the block (:func:`_twins_first`)."""
    if not _learns_the_paper_arm(argv):
        yield None
        return
    try:
        helper: CompileAhead | None = CompileAhead()  # it compiles while this process looks
    except OSError:  # no interpreter to start (an embedded Python): the command compiles
        helper = None
    try:
        from somik._twin import TwinsFirst  # numba: imported once the helper runs
    except BaseException:  # Ctrl-C meanwhile
        if helper is not None:
            helper.close(wait=False)
        raise
    TwinsFirst.choose(((m, n) for m, n, _ in _twins_first()), TWINS_FIRST_BUDGET_S)
    try:
        if helper is not None:
            try:
                if _needed():
                    helper.follow()
                else:
                    helper.close(wait=False)
                    helper = None
            except BaseException:
                helper.close(wait=False)
                raise
        try:
            yield helper
        except BaseException:
            if helper is not None:
                helper.close(wait=False)
            raise
        if helper is not None:
            helper.close(wait=True)
    finally:
        TwinsFirst.choose((), 0.0)  # a process that goes on (a script, a test) compiles them


def _needed() -> bool:
    """Whether some kernel of the helper's part of :func:`learn_path` is not in numba's cache
    (False as well with numba's jit disabled, or where numba's cache cannot be read as
    :func:`_cached` reads it: the command then compiles what it needs itself)."""
    from numba.core.registry import CPUDispatcher

    from somik import _kernels  # numba's target is made here, before the lock is held

    if not isinstance(_kernels.train_planar, CPUDispatcher):
        return False
    try:
        return not all(
            _cached(_kernel(module, name), sig) for module, name, sig in _compiled_by_the_helper()
        )
    except Exception:  # another numba's internals
        return False


def _exit_with_the_command() -> None:
    """In the helper: exit when the command's end of the pipe closes (the command ended)."""
    sys.stdin.read()
    os._exit(0)


def _compile() -> None:
    """The helper process: compile its part of :func:`learn_path` in order into numba's cache
    (loaded from it where it is there already), printing each kernel's name once written."""
    from somik._jit import CacheWarning

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the command ends the helper
    warnings.simplefilter("ignore", CacheWarning)  # a broken cache: the command says so
    threading.Thread(target=_exit_with_the_command, daemon=True).start()
    for module, name, sig in _compiled_by_the_helper():
        _kernel(module, name).compile(sig)
        print(name, flush=True)


if __name__ == "__main__":
    _compile()
