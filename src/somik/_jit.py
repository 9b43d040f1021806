"""somik's compiled kernels and numba's cache of them, bypassed where it is broken.

:func:`kernel` is ``numba.njit(cache=True, ...)`` with one difference: a cache that cannot be
read (an index or data file truncated or corrupt: numba raises ``UnpicklingError`` or
``EOFError`` on the first call) or written (a full disk, a read-only folder) is bypassed with
one :class:`CacheWarning` per process, and the kernel is compiled instead. Compiling
gives the machine code the cache would have held, so the results are the same; only the start
is slower. A cache that cannot be read gets a new, empty index, so that the next run finds what
this one compiled.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable
from typing import Any, ClassVar

import numba
from numba.core.caching import FunctionCache, NullCache
from numba.core.compiler_lock import global_compiler_lock
from numba.core.registry import CPUDispatcher


class CacheWarning(UserWarning):
    """numba's cache of somik's kernels cannot be used; they are compiled without it."""


class TolerantCache(FunctionCache):
    """numba's cache of one function, bypassed where it cannot be read or written."""

    warned: ClassVar[bool] = False
    """Whether this process has warned about a cache it bypassed (it warns once)."""

    def load_overload(self, sig: Any, target_context: Any) -> Any:
        try:
            return super().load_overload(sig, target_context)
        except Exception as exc:  # a corrupt pickle raises many types
            self.bypassed(str(self.cache_path), "read", exc)
            with contextlib.suppress(Exception):  # a new, empty index: the next run caches
                self.flush()
            return None

    def save_overload(self, sig: Any, data: Any) -> None:
        try:
            super().save_overload(sig, data)
        except Exception as exc:  # OSError (a full disk), or a corrupt index read first
            self.bypassed(str(self.cache_path), "written", exc)

    @classmethod
    def bypassed(cls, folder: str, how: str, exc: BaseException) -> None:
        """Warn, the first time in this process, that the cache in ``folder`` could not be
        ``how`` (read, written)."""
        if cls.warned:
            return
        TolerantCache.warned = True
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        fix = "numba rebuilds it" if how == "read" else (
            "free space or write access there lets numba keep it")
        warnings.warn(
            f"numba's cache in {folder} cannot be {how} ({type(exc).__name__}"
            f"{': ' + reason if reason else ''}); somik compiles without it (same results, "
            f"slower start; {fix})",
            CacheWarning, stacklevel=2,
        )


def kernel(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(cache=True, **options)`` whose cache is a :class:`TolerantCache` (with
    numba's jit disabled, the function itself)."""

    def decorate(function: Callable[..., Any]) -> Any:
        dispatcher = numba.njit(**options)(function)
        if isinstance(dispatcher, CPUDispatcher):
            try:
                cache: Any = TolerantCache(function)
            except Exception as exc:  # no folder numba can cache in (RuntimeError)
                TolerantCache.bypassed("any folder", "used", exc)
                cache = NullCache()
            dispatcher._cache = cache  # what numba.njit(cache=True) sets, tolerant
        return dispatcher

    return decorate


def loaded(dispatcher: Any, *args: Any) -> bool:
    """Whether ``dispatcher`` (a :func:`kernel`) has machine code for arguments like ``args``
    in this process, loading it from numba's cache if it is there (:func:`load_cached`); it
    never compiles. False with numba's jit disabled."""
    if not isinstance(dispatcher, CPUDispatcher):
        return False
    return load_cached(dispatcher, tuple(dispatcher.typeof_pyval(a) for a in args))


def load_cached(dispatcher: CPUDispatcher, signature: tuple[Any, ...]) -> bool:
    """Whether ``dispatcher`` has a compiled version for ``signature`` (numba types) in this
    process or in numba's cache (then it is loaded, as its first call would load it); never
    compiles. False while another thread holds numba's compiler lock (a compile under way:
    asked again later, it may answer True)."""
    if signature in dispatcher.overloads:
        return True
    if not global_compiler_lock._lock.acquire(blocking=False):
        return False
    try:  # what numba's Dispatcher.compile does on a cache hit, without compiling on a miss
        compiled = dispatcher._cache.load_overload(signature, dispatcher.targetctx)
        if compiled is None:
            return False
        dispatcher.targetctx.insert_user_function(
            compiled.entry_point, compiled.fndesc, [compiled.library]
        )
        dispatcher.add_overload(compiled)
        return True
    finally:
        global_compiler_lock._lock.release()
