"""A compiled kernel's Python twin: the kernel run while numba is still compiling it.

With an empty numba cache (a fresh install) the server compiles its kernels for seconds after it
starts (:mod:`somik.app.warmup`); a tab that learns in that time would wait for them. Instead,
:func:`runnable` hands such a call the kernel's *twin*: the kernel's own Python source run by
the interpreter, every compiled helper it calls replaced by that helper's twin. It is the same
code, not a second implementation, so it gives the compiled kernel's results to the bit: the
same IEEE double operations in the same order (numba compiles without fast-math, so nothing is
reordered or fused) and the same C library for ``math.sin``, ``cos``, ``atan2``, ``acos``,
``exp`` (``sqrt`` is correctly rounded in both). The tests compare twin and kernel to the bit
on whole learning runs. A twin runs at the interpreter's speed, far slower than the compiled
kernel but fast enough for the few iterations of a tab's first frames; the next call after the
compile has finished runs compiled.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import time
import types
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from numba.core.compiler_lock import global_compiler_lock
from numba.core.registry import CPUDispatcher


@functools.cache
def python_twin(kernel: CPUDispatcher) -> Callable[..., Any]:
    """The plain-Python function of ``kernel`` (a ``numba.njit`` function), whose calls of
    other compiled kernels go to their twins (made once per kernel); with numba's jit
    disabled (``NUMBA_DISABLE_JIT=1``) ``kernel`` is a plain function already, its own twin."""
    if not isinstance(kernel, CPUDispatcher):
        return kernel
    return _twin(kernel, {})


def _twin(kernel: CPUDispatcher, made: dict[CPUDispatcher, Callable[..., Any]]) -> Callable:
    if kernel in made:
        return made[kernel]
    f = kernel.py_func
    names = dict(f.__globals__)
    twin = types.FunctionType(f.__code__, names, f.__name__, f.__defaults__, f.__closure__)
    made[kernel] = twin  # before the helpers: a kernel that calls itself finds its twin
    for name in f.__code__.co_names:
        value = names.get(name)
        if isinstance(value, CPUDispatcher):
            names[name] = _twin(value, made)
    return twin


def _another_thread_compiles() -> bool:
    """Whether another thread holds numba's compiler lock (a compile or a cache load)."""
    lock = global_compiler_lock._lock  # numba's re-entrant lock: this thread's own is free
    if lock.acquire(blocking=False):
        lock.release()
        return False
    return True


class TwinsFirst:
    """Kernels run as their twins, not compiled, until their twin calls have taken
    ``budget_s`` of processor time in all (then each compiles, or loads from numba's cache, on
    its next call, as any numba function does): for a short run whose small kernels take less
    time interpreted than compiled (``somik learn`` on the paper's arm,
    :mod:`somik._compile_ahead`). The results are the same to the bit either way.

    The command that makes one holds it; :func:`runnable` asks it only within
    :meth:`running` and only in the thread (the context) that entered that block.

    Args:
        names: The kernels, as (module, function name).
        budget_s: Processor time their twins may take in all, s.
    """

    def __init__(self, names: Iterable[tuple[str, str]], budget_s: float) -> None:
        self.names = frozenset(names)
        """The kernels, as (module, function name)."""
        self.left_s = float(budget_s)
        """Time their twins may still take, s."""

    @contextlib.contextmanager
    def running(self) -> Iterator[TwinsFirst]:
        """Within the block, :func:`runnable` in this context hands out these twins."""
        token = _RUNNING.set(self)
        try:
            yield self
        finally:
            _RUNNING.reset(token)

    def twin(self, kernel: CPUDispatcher) -> Callable[..., Any] | None:
        """A timed twin of ``kernel`` if it is one of :attr:`names` and the budget is not
        spent, else None."""
        f = kernel.py_func
        if self.left_s <= 0.0 or (f.__module__, f.__name__) not in self.names:
            return None
        twin = python_twin(kernel)

        def timed(*args: Any) -> Any:
            start = time.thread_time()  # processor time: a loaded machine's waits not counted
            try:
                return twin(*args)
            finally:
                self.left_s -= time.thread_time() - start

        return timed


_RUNNING: contextvars.ContextVar[TwinsFirst | None] = contextvars.ContextVar(
    "somik_twins_first", default=None
)
"""The :class:`TwinsFirst` whose :meth:`~TwinsFirst.running` block this context is in."""


def runnable(kernel: CPUDispatcher) -> Callable[..., Any]:
    """``kernel`` itself, or its :func:`python_twin` when ``kernel`` has no compiled version
    yet and either it is to run as a twin first (a :class:`TwinsFirst` running) or another
    thread is compiling (the server's warm-up holds numba's compiler lock while it compiles):
    a call then runs at once, interpreted, instead of waiting for the compile. Otherwise (the
    command line) the kernel compiles in this thread on its first call, as any numba function
    does."""
    if not isinstance(kernel, CPUDispatcher):  # numba's jit disabled: a plain function
        return kernel
    if kernel.signatures:
        return kernel
    chosen = _RUNNING.get()
    first = None if chosen is None else chosen.twin(kernel)
    if first is not None:
        return first
    if not _another_thread_compiles():
        return kernel
    return python_twin(kernel)


def wait_for_compiles() -> None:
    """Wait until no other thread holds numba's compiler lock (returns at once where none
    does). For a caller that would rather wait than interpret: ``somik learn``, whose whole run
    compiled is short, waits for its compile helper
    (:mod:`somik._compile_ahead`) instead of learning on the twins, which would take the
    processor the helper's compile runs on."""
    with global_compiler_lock:
        pass
