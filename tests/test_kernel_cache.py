"""numba's cache of somik's kernels, broken: a corrupt index or data file, or a cache that
cannot be written (a full disk), is bypassed with one warning and the kernel gives the same
result (:mod:`somik._jit`)."""

from __future__ import annotations

import errno
import importlib.util
import sys
import warnings
from pathlib import Path
from types import ModuleType

import numba
import numpy as np
import pytest
from numba.core import caching

from somik._jit import CacheWarning, TolerantCache

SOURCE = '''
import numpy as np
from somik._jit import kernel

@kernel()
def weighted(x, w):
    total = 0.0
    for i in range(x.shape[0]):
        total += np.sin(x[i]) * w
    return total
'''


@pytest.fixture
def cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """numba's cache folder for kernels made from now on; the once-per-process warning reset."""
    folder = tmp_path / "cache"
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(folder))
    monkeypatch.setattr(TolerantCache, "warned", False)
    return folder


def fresh_kernel(source_file: Path, name: str) -> ModuleType:
    """Import ``source_file`` as a new module (a new dispatcher: what a new process sees)."""
    spec = importlib.util.spec_from_file_location(name, source_file)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


X = np.linspace(0.0, 3.0, 101)


def call(module: ModuleType) -> float:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = module.weighted(X, 0.5)
    call.warnings = [str(w.message) for w in caught if issubclass(w.category, CacheWarning)]
    return value


@pytest.mark.parametrize("broken", ["nbi", "nbc"], ids=["index", "data"])
def test_a_corrupt_cache_file_is_bypassed_with_one_warning(
    tmp_path: Path, cache_dir: Path, broken: str
) -> None:
    source = tmp_path / "kernels_under_test.py"
    source.write_text(SOURCE)
    expected = call(fresh_kernel(source, f"k_{broken}_0"))  # compiled and cached
    assert call.warnings == []
    files = list(cache_dir.rglob(f"*.{broken}"))
    assert files
    for file in files:
        file.write_bytes(file.read_bytes()[:40])  # truncated, as by a full disk or a crash
    # a new process: one warning, the same result (compiled), the cache rebuilt
    assert call(fresh_kernel(source, f"k_{broken}_1")) == expected
    assert len(call.warnings) == 1 and "cannot be read" in call.warnings[0]
    TolerantCache.warned = False
    again = fresh_kernel(source, f"k_{broken}_2")  # the next process loads it from the cache
    assert call(again) == expected and call.warnings == []
    assert again.weighted.stats.cache_hits


def test_a_cache_that_cannot_be_written_is_bypassed_with_one_warning(
    tmp_path: Path, cache_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    source = tmp_path / "kernels_full_disk.py"
    source.write_text(SOURCE)

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(caching.IndexDataCacheFile, "_save_data", no_space)
    module = fresh_kernel(source, "k_full")
    value = call(module)
    assert len(call.warnings) == 1 and "No space left on device" in call.warnings[0]
    assert value == pytest.approx(0.5 * np.sin(X).sum(), rel=1e-12)
    assert call(module) == value
    assert call.warnings == []  # compiled once: no second save, no second warning


def test_every_kernel_of_somik_caches_tolerantly() -> None:
    """Each compiled function of somik's modules has the tolerant cache (none was made by
    ``numba.njit(cache=True)`` directly, whose broken cache would fail the run)."""
    from numba.core.registry import CPUDispatcher

    for name in ("somik.som", "somik.readout", "somik.tracking", "somik.models.pose"):
        importlib.import_module(name)  # with what they import: every module with kernels
    modules = [m for name, m in list(sys.modules.items()) if name.split(".")[0] == "somik"]
    kernels = [value for module in modules for value in vars(module).values()
               if isinstance(value, CPUDispatcher) and value.py_func.__module__ == module.__name__]
    assert len(kernels) >= 30
    assert all(isinstance(k._cache, TolerantCache) for k in kernels), [
        k.py_func.__qualname__ for k in kernels if not isinstance(k._cache, TolerantCache)]
