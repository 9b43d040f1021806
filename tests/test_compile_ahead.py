"""The start of ``somik learn`` on a fresh install (somik._compile_ahead): the compile helper
compiles exactly what the learn path calls, the command's small kernels run interpreted and
write what compiled ones write, a cold run writes what a warm one writes, the next run compiles
nothing, the helper never outlives the command, and the numpy metrics of small lattices are
the kernel's to the bit."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np
import pytest

from somik import _kernels, _metrics_kernels
from somik._compile_ahead import _learns_the_paper_arm


def _somik(*args: str, cache: Path, **kwargs) -> subprocess.Popen:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop("NUMBA_DISABLE_JIT", None)
    return subprocess.Popen([sys.executable, "-m", "somik", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kwargs)  # fmt: skip


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid``: the compile helper (a fork of the command, the only
    process the command starts)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited


def _wait_for(condition, what: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


def _helper_of(process: subprocess.Popen) -> int:
    """The pid of ``process``'s compile helper, once it has started."""
    found: list[int] = []

    def started() -> bool:
        found[:] = _children(process.pid)
        return bool(found) or process.poll() is not None

    _wait_for(started, "the command started no compile helper")
    assert found, process.communicate()
    return found[0]


def test_only_a_learn_run_on_the_paper_arm_starts_the_helper() -> None:
    assert _learns_the_paper_arm(["learn"])
    assert _learns_the_paper_arm(["learn", "--rows", "5", "--out", "t.csv"])
    assert not _learns_the_paper_arm(["learn", "--robot", "panda"])
    assert not _learns_the_paper_arm(["learn", "--urdf=arm.urdf"])
    assert not _learns_the_paper_arm(["learn", "--config", "a.toml"])
    assert not _learns_the_paper_arm(["learn", "--help"])
    assert not _learns_the_paper_arm(["serve"])
    assert not _learns_the_paper_arm([])


_SIGNATURES = """
import json, sys
import somik._compile_ahead
from somik.cli import run
from somik._compile_ahead import _kernel, learn_path
somik._compile_ahead.TWINS_FIRST_BUDGET_S = 0.0  # every kernel compiled, none interpreted
assert run(["learn", "--quiet", "--iterations", "600"]) == 0
from somik import _kernels
other = sorted(name for name in dir(_kernels)
               if getattr(getattr(_kernels, name), "signatures", None) and name[0] != "_"
               and name not in {entry[1] for entry in learn_path()})
print(json.dumps({
    "same": [[str(s) for s in _kernel(m, n).signatures] == [str(sig)]
             for m, n, sig in learn_path()],
    "other": other,
    "learning_kernel_loaded": not _kernels._learn_region.signatures,  # its helper: elsewhere
}))
"""


@pytest.mark.slow
def test_the_helper_compiles_the_signatures_the_learn_path_calls(tmp_path: Path) -> None:
    """A whole ``somik learn`` run in a fresh process, its small kernels compiled (no time for
    twins), calls each kernel of the list with exactly
    the argument types listed (else the command would compile it itself) and no other kernel
    of somik._kernels (the metrics of its 10 x 10 lattice are numpy); the learning kernel was
    compiled by the helper (its helpers were not compiled here)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", _SIGNATURES], capture_output=True, text=True,
                         env=env, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result == {"same": [True] * 5, "other": [], "learning_kernel_loaded": True}


_TWINS = """
import json, sys
import somik._compile_ahead
from somik._compile_ahead import _kernel, _twins_first
from somik.cli import run
somik._compile_ahead.TWINS_FIRST_BUDGET_S = float(sys.argv[1])
assert run(["learn", "--quiet", "--iterations", "2000", "--out", sys.argv[2]]) == 0
print(json.dumps([bool(_kernel(m, n).signatures) for m, n, _ in _twins_first()]))
"""


@pytest.mark.slow
def test_the_small_kernels_run_interpreted_and_write_what_compiled_ones_write(
    tmp_path: Path,
) -> None:
    """``somik learn`` on the paper's arm, each run in a fresh process with an empty numba
    cache: by default the lattice positions, forward kinematics and Jacobian run as their
    twins (none compiled); with no time for twins all are compiled; the trajectories are the
    same to the byte (the twin is the kernel's own source: the same operations in the same
    order)."""
    found = []
    for budget in ("0.5", "0"):
        csv = tmp_path / f"{budget}.csv"
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / f"cache-{budget}"))
        env.pop("NUMBA_DISABLE_JIT", None)
        out = subprocess.run([sys.executable, "-c", _TWINS, budget, str(csv)],
                             capture_output=True, text=True, env=env, timeout=600)  # fmt: skip
        assert out.returncode == 0, out.stderr
        found.append((json.loads(out.stdout.strip().splitlines()[-1]), csv.read_bytes()))
    (interpreted, twin_csv), (compiled, kernel_csv) = found
    assert interpreted == [False] * 4 and compiled == [True] * 4
    assert twin_csv == kernel_csv


@numba.njit
def _never_compiled(values: np.ndarray) -> float:
    """A kernel no test calls compiled (its ``signatures`` stay empty in any order of tests):
    a sum in a loop, slow enough as its twin to spend a small budget."""
    total = 0.0
    for v in values:
        total += v
    return total


@numba.njit
def _also_never_compiled(values: np.ndarray) -> float:
    """Another kernel that is never compiled, not chosen as a twin."""
    return values.sum()


def _chosen() -> list[tuple[str, str]]:
    return [(_never_compiled.py_func.__module__, _never_compiled.py_func.__name__)]


def test_twins_first_stop_once_their_budget_is_spent() -> None:
    """A kernel chosen runs as its twin until the twins have taken the budget; then the kernel
    itself (compiled on its next call); a kernel not chosen is the kernel."""
    from somik._twin import TwinsFirst, runnable

    values = np.ones(20_000)
    twins = TwinsFirst(_chosen(), 0.05)
    assert runnable(_never_compiled) is _never_compiled  # not running yet
    with twins.running():
        assert runnable(_also_never_compiled) is _also_never_compiled
        twin = runnable(_never_compiled)
        assert twin is not _never_compiled
        assert twin(values) == 20_000.0
        while twins.left_s > 0:
            runnable(_never_compiled)(values)
        assert runnable(_never_compiled) is _never_compiled
    assert twins.left_s <= 0
    assert not _never_compiled.signatures  # only twins ran


def test_twins_first_hold_their_own_budget_and_only_for_their_context() -> None:
    """Two TwinsFirst objects do not share a budget; one running in this thread is not asked
    by another thread, nor after its block (a process that goes on compiles the kernel)."""
    import threading

    from somik._twin import TwinsFirst, runnable

    spent, fresh = TwinsFirst(_chosen(), 0.0), TwinsFirst(_chosen(), 1.0)
    with spent.running():
        assert runnable(_never_compiled) is _never_compiled
        with fresh.running():
            assert runnable(_never_compiled) is not _never_compiled
            other: list[object] = []
            thread = threading.Thread(target=lambda: other.append(runnable(_never_compiled)))
            thread.start()
            thread.join()
            assert other == [_never_compiled]
        assert runnable(_never_compiled) is _never_compiled
    assert fresh.left_s == 1.0 and spent.left_s == 0.0
    assert runnable(_never_compiled) is _never_compiled


_COMPILES = """
import sys
import numba.core.event as ev
compiled = []
class Listener(ev.Listener):
    def on_start(self, event):
        compiled.append(event.data["dispatcher"].py_func.__qualname__)
    def on_end(self, event):
        pass
ev.register("numba:compile", Listener())
import os
forks, fork = [], os.fork
os.fork = lambda: forks.append(fork()) or forks[-1]
from somik.cli import main
try:
    main(sys.argv[1:])
finally:
    print("helpers:", len(forks), file=sys.stderr)  # the helper exits in the fork itself
    print("compiled:", ",".join(compiled), file=sys.stderr)
"""


@pytest.mark.slow
def test_a_cold_run_writes_what_a_warm_run_writes_and_fills_the_cache(tmp_path: Path) -> None:
    """One small run with an empty numba cache (the helper compiles the learning kernel, the
    command's small kernels run as twins) and then the same run warm: the
    trajectory CSV to the byte, the metrics equal but for the learning time; the warm run
    compiles nothing and starts no helper."""
    cache = tmp_path / "cache"
    cache.mkdir()
    outputs = []
    for name in ("cold", "warm"):
        csv, metrics = tmp_path / f"{name}.csv", tmp_path / f"{name}.json"
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
        env.pop("NUMBA_DISABLE_JIT", None)
        run = subprocess.run(
            [sys.executable, "-c", _COMPILES, "learn", "--quiet", "--iterations", "3000",
             "--out", str(csv), "--metrics", str(metrics)],
            capture_output=True, text=True, env=env, timeout=600,
        )  # fmt: skip
        assert run.returncode == 0, run.stderr
        data = json.loads(metrics.read_text())
        data.pop("learn_time_s")
        outputs.append((csv.read_bytes(), data, run.stderr.strip().splitlines()[-2:]))
    (cold_csv, cold_metrics, cold_said), (warm_csv, warm_metrics, warm_said) = outputs
    assert cold_csv == warm_csv
    assert cold_metrics == warm_metrics
    assert cold_said[0] == "helpers: 1"
    assert warm_said == ["helpers: 0", "compiled:"]


@pytest.mark.slow
def test_the_jit_disabled_run_writes_the_compiled_numbers(tmp_path: Path) -> None:
    """``NUMBA_DISABLE_JIT=1`` (every kernel plain Python, no helper) still runs and writes the
    compiled run's trajectory to the byte."""
    outputs = []
    for disabled in (True, False):
        csv = tmp_path / f"{disabled}.csv"
        env = dict(os.environ)
        env.pop("NUMBA_DISABLE_JIT", None)
        if disabled:
            env["NUMBA_DISABLE_JIT"] = "1"
        run = subprocess.run(
            [sys.executable, "-m", "somik", "learn", "--quiet", "--iterations", "300", "--out",
             str(csv)], capture_output=True, text=True, env=env, timeout=600,
        )  # fmt: skip
        assert run.returncode == 0, run.stderr
        outputs.append(csv.read_bytes())
    assert outputs[0] == outputs[1]


def test_the_helper_ends_with_a_killed_command(tmp_path: Path) -> None:
    """The command killed outright (SIGKILL, no clean-up of its own): the helper sees its pipe
    close and exits."""
    process = _somik("learn", "--quiet", "--iterations", "200000", cache=tmp_path)
    helper = _helper_of(process)
    process.kill()
    process.communicate()
    _wait_for(lambda: not _alive(helper), "the helper outlived the killed command")


@pytest.mark.slow
def test_the_helper_ends_with_ctrl_c_and_with_an_error(tmp_path: Path) -> None:
    """Ctrl-C (SIGINT to the command alone) and a run that fails on bad input: the command
    ends its helper before it exits (status 130, and 2 with one line)."""
    process = _somik("learn", "--quiet", "--iterations", "200000", cache=tmp_path / "a")
    helper = _helper_of(process)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    # 130, or killed by the signal itself when it came at the very start (still importing)
    assert process.returncode in (130, -signal.SIGINT), err
    assert process.returncode == -signal.SIGINT or "somik: interrupted" in err, err
    _wait_for(lambda: not _alive(helper), "the helper outlived Ctrl-C", 30.0)
    process = _somik("learn", "--quiet", "--rows", "0", cache=tmp_path / "b")
    helper = _helper_of(process)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 2
    assert err.startswith("somik: error:") and len(err.strip().splitlines()) == 1, err
    _wait_for(lambda: not _alive(helper), "the helper outlived the failed run", 30.0)


def _lattice(points: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
    w = np.asarray(points, dtype=float)
    n = len(w)
    return w, np.stack([np.zeros(n), np.arange(n)], axis=1).astype(float)


def _both(w, tips, queries, query_tips, grid, parts):
    """wins and sums of the kernel and of the numpy part over the same ``parts``."""
    out = []
    for compiled in (True, False):
        wins = np.zeros(len(w), dtype=np.int64)
        sums = np.zeros(2)
        bmus = np.zeros(len(queries), dtype=np.int64)
        second, third = np.zeros(len(queries), dtype=np.int64), np.zeros(len(queries))
        for a, b in parts:
            args = (w, tips, queries, query_tips, grid, a, b, wins, sums, bmus)
            if compiled:
                _metrics_kernels.lattice_metrics_part(*args, second, third)
            else:
                _kernels.lattice_metrics_part_numpy(*args)
        out.append((wins, sums, bmus))
    np.testing.assert_array_equal(out[0][2], out[1][2])  # each sample's BMU
    np.testing.assert_array_equal(np.bincount(out[1][2][out[1][2] >= 0], minlength=len(w)),
                                  out[1][0] - np.bincount([len(w) - 1] * int(np.sum(
                                      out[1][2] < 0)), minlength=len(w)))  # fmt: skip
    return [(wins, sums) for wins, sums, _ in out]


def test_numpy_metrics_on_a_hand_set_lattice_with_ties() -> None:
    """Neurons 1 and 2 coincide (a tie: the lower index wins, the other is second), neuron 3
    lies two cells away; the numbers by hand, and the kernel's."""
    w, grid = _lattice([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    queries = np.array([[1.0, 0.0], [2.0, 0.0], [0.4, 0.0], [3.0, 0.0], [2.5, 0.0]])
    (kw, ks), (nw, ns) = _both(w, w, queries, queries, grid, [(0, 2), (2, 5)])
    # BMUs: 1 (2nd 2), 1 (2nd 2: distances 4, 1, 1, 1), 0 (2nd 1), 3 (2nd 1), 3 (2nd 1)
    np.testing.assert_array_equal(nw, [1, 2, 0, 2])
    # tip distances 0, 1, 0.4, 0, 0.5 added in order; faults: BMUs 3 and 1 are 2 cells apart
    np.testing.assert_array_equal(ns, [((0.0 + 1.0) + 0.4) + 0.0 + 0.5, 2.0])
    np.testing.assert_array_equal(nw, kw)
    np.testing.assert_array_equal(ns, ks)


def test_numpy_metrics_with_nan_and_infinite_neurons_and_samples() -> None:
    """A NaN neuron and an infinite one never win; a NaN sample has no BMU (the kernel counts
    it for the last neuron, and so does the numpy part); one neuron has no second BMU."""
    w, grid = _lattice([[np.nan, 0.0], [0.0, 0.0], [np.inf, 0.0], [0.5, 0.5]])
    queries = np.array([[0.1, 0.0], [np.nan, 0.0], [0.4, 0.6], [1e3, 0.0]])
    (kw, ks), (nw, ns) = _both(w, w, queries, queries, grid, [(0, 4)])
    np.testing.assert_array_equal(nw, kw)
    np.testing.assert_array_equal(ns.view(np.int64), ks.view(np.int64))  # NaN sums too
    one, one_grid = _lattice([[0.2, 0.1]])
    (kw, ks), (nw, ns) = _both(one, one, queries[:1], queries[:1], one_grid, [(0, 1)])
    np.testing.assert_array_equal(nw, kw)
    np.testing.assert_array_equal(ns, ks)


@pytest.mark.parametrize("dims", [2, 3])
def test_numpy_metrics_equal_the_kernel_on_random_lattices_with_repeated_neurons(dims) -> None:
    rng = np.random.default_rng(dims)
    for rows, cols in ((10, 10), (3, 7), (1, 5)):
        w = rng.random((rows * cols, dims))
        w[::3] = w[0]  # many equal distances
        tips = rng.random((rows * cols, dims))
        queries = rng.random((4 * rows * cols, dims))
        queries[::5] = w[0]
        i, j = np.divmod(np.arange(rows * cols), cols)
        grid = np.stack([i, j], axis=1).astype(float)
        K = len(queries)
        (kw, ks), (nw, ns) = _both(w, tips, queries, queries, grid, [(0, K // 3), (K // 3, K)])
        np.testing.assert_array_equal(nw, kw)
        np.testing.assert_array_equal(ns, ks)


_METRICS_CHOICE = """
import hashlib
from somik.arms import ArmSetup
from somik.config import SomikConfig
from somik.lattice_measure import measured_compiled
from somik.som import SomEngine

setup = ArmSetup.load(SomikConfig())
engine = SomEngine(setup.chain, setup.path, setup.config.learning,
                   model=setup.model(setup.path, setup.config.learning))
assert not measured_compiled(400, 100)
assert measured_compiled(4096, 10_000)
engine.step(700)
assert not measured_compiled(400, 100)  # an empty cache: numpy, nothing compiled
def figures(snap):
    return (snap.quantisation_error, snap.topographic_error, snap.dead_units,
            snap.history.tobytes())


before = figures(engine.snapshot())
engine.load_metrics_kernel()
assert measured_compiled(400, 100)
engine.reset()
engine.step(700)
after = figures(engine.snapshot())
assert after == before, (before, after)
print("ok", hashlib.sha256(repr(before).encode()).hexdigest())
"""

_METRICS_CACHED = """
import hashlib
from somik.arms import ArmSetup
from somik.config import SomikConfig
from somik.lattice_measure import measured_compiled
from somik.som import SomEngine

setup = ArmSetup.load(SomikConfig())
engine = SomEngine(setup.chain, setup.path, setup.config.learning,
                   model=setup.model(setup.path, setup.config.learning))
engine.step(700)
assert measured_compiled(400, 100)  # loaded from the cache at the first measurement
snap = engine.snapshot()
print("ok", hashlib.sha256(repr((snap.quantisation_error, snap.topographic_error,
                                 snap.dead_units, snap.history.tobytes())).encode()).hexdigest())
"""


def test_small_lattices_are_measured_in_numpy_until_the_kernels_are_compiled_or_cached(
    tmp_path,
) -> None:
    # a fresh process with an empty numba cache: this one may have compiled the kernels in
    # another test, and the shared cache may hold them (then they are loaded, not compiled)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    done = subprocess.run([sys.executable, "-c", _METRICS_CHOICE], capture_output=True,
                          text=True, timeout=600, env=env)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("ok ")
    # the next process finds them in the cache: the same figures, measured compiled
    cached = subprocess.run([sys.executable, "-c", _METRICS_CACHED], capture_output=True,
                            text=True, timeout=600, env=env)  # fmt: skip
    assert cached.returncode == 0, cached.stderr
    assert cached.stdout == done.stdout


_INFINITE_POINTS = """
import numpy as np
from somik import _kernels, _metrics_kernels

w = np.array([[0.0, 0.0], [np.inf, 0.0], [1.0, 1.0]])
q = np.array([[1e300, 0.0], [0.5, 0.5], [-np.inf, 1.0], [np.nan, 0.0]])
grid = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]])
found = []
for compiled in (True, False):
    wins, sums = np.zeros(3, dtype=np.int64), np.zeros(2)
    args = (w, w, q, q, grid, 0, len(q), wins, sums, np.zeros(len(q), dtype=np.int64))
    with np.errstate(over="ignore", invalid="ignore"):
        if compiled:
            _metrics_kernels.lattice_metrics_part(*args, np.zeros(len(q), dtype=np.int64),
                                                  np.zeros(len(q)))
        else:
            _kernels.lattice_metrics_part_numpy(*args)
    found.append((wins, sums))
with np.errstate(over="ignore", invalid="ignore"):
    _kernels.two_nearest(w, q)  # the search of a lattice with a neuron that is not finite
(kw, ks), (nw, ns) = found
print(np.array_equal(kw, nw) and np.array_equal(ks, ns, equal_nan=True), kw.tolist())
"""


def test_the_metrics_kernel_measures_infinite_points_and_queries_without_reading_past_its_arrays(
) -> None:
    # it read one place past its sorted points (a crash) for an infinite neuron and a query
    # at 1e300; in a process of its own, so that a crash fails this test only
    done = subprocess.run([sys.executable, "-c", _INFINITE_POINTS], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert done.stdout.split() == ["True", "[1,", "0,", "3]"]


_NO_FORK = """
import os, sys
def fork():
    raise BlockingIOError(11, "Resource temporarily unavailable")
os.fork = fork
from somik.cli import run
from somik import _kernels
assert run(["learn", "--quiet", "--iterations", "300", "--out", sys.argv[1]]) == 0
print(len(_kernels.train_planar.signatures))
"""


@pytest.mark.slow
def test_a_command_that_cannot_start_the_helper_compiles_itself(tmp_path: Path) -> None:
    """No process to be had (fork refused) on a fresh install: the command learns anyway,
    compiling the learning kernel itself, and writes what a run with the helper writes."""
    outputs = []
    for script in (_NO_FORK, "from somik.cli import main; import sys; main(sys.argv[2:])"):
        csv = tmp_path / f"{len(outputs)}.csv"
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / f"cache-{len(outputs)}"))
        env.pop("NUMBA_DISABLE_JIT", None)
        done = subprocess.run(
            [sys.executable, "-c", script, str(csv), "learn", "--quiet", "--iterations", "300",
             "--out", str(csv)], capture_output=True, text=True, env=env, timeout=600,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        outputs.append(csv.read_bytes())
        if script == _NO_FORK:
            assert done.stdout.split() == ["1"]
    assert outputs[0] == outputs[1]
