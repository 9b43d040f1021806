"""Start-up figures: a fresh install (empty numba cache) against a warm one, whole processes.

Each repeat gives numba a new, empty cache folder (``NUMBA_CACHE_DIR``), runs the command once
(cold: every kernel compiled) and then again with the cache that run wrote (warm), so each
cold/warm ratio pairs two runs taken moments apart on the same machine; the medians over the
repeats are printed.

- ``somik learn`` (the paper's scenario, the default output) from start to exit, and the
  processor time it took (its compile helper's included: on a fresh install the command forks
  a process that compiles the learning kernel while the command imports, and runs its small
  kernels interpreted, :mod:`somik._compile_ahead`; on a loaded machine the wall time follows
  the processor time), with the load average after each run: once with the machine as it is
  and once with every core held by a busy process (:func:`every_core_held`: on 2 cores, load
  2 besides the command, so that the helper finds no free core);
- where one cold and one warm run spend their time, phase by phase (:func:`phases`: the
  imports, numba's start, waiting for the learning kernel, learning, readout, writing, and the
  helper's processor time);
- what setting up numba's compiler and compiling each kernel of that command's path costs, in
  a process of its own with an empty cache (processor time; the small ones are not compiled
  by the command);
- ``somik serve`` started as its own process: seconds to its page (HTTP 200), to a tab's Learn
  button (a headless tab, :class:`somik.app.probe.Probe`, connects as soon as the page is
  served; a tab's widgets arrive once its session is built), and from a click of Learn the
  moment the button arrives to the tab's first lattice frame (the initial lattice, drawn again
  by the click) and to its first learning frame (the first frame drawn after a learning step:
  it also marks the step's target). On a fresh install the server is still compiling then: the
  tab learns on the kernels' Python twins until the compile is done (:mod:`somik.app.warmup`).
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from somik.app.probe import Probe
from somik.benchmarks import classroom


def _learn_s(cache_dir: str) -> tuple[float, float]:
    """Wall time and processor time (user + system, the processes it waited for included) of
    one whole ``somik learn`` process with ``cache_dir`` as numba's cache, s."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "somik", "learn"], env=env, capture_output=True,
                   check=True)  # fmt: skip
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


@contextlib.contextmanager
def every_core_held(held: bool) -> Iterator[int]:
    """Within the block, with ``held``, one busy process per core (a loop that never waits),
    so that whatever is measured meanwhile finds no free core (on 2 cores: load 2 besides
    it); yields how many. They are ended and reaped after the block, so that their processor
    time is in no figure taken within it."""
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range((os.cpu_count() or 1) if held else 0)]  # fmt: skip
    try:
        yield len(busy)
    finally:
        for process in busy:
            process.terminate()
        for process in busy:
            process.wait()


_PHASES = """
import contextlib, json, resource, sys, time
start = time.perf_counter(), time.process_time()
marks = []
def mark(name):
    marks.append([name, time.perf_counter(), time.process_time()])
def around(owner, name, label, before="other"):
    function = getattr(owner, name)
    def run(*args, **kwargs):
        mark(before)
        try:
            return function(*args, **kwargs)
        finally:
            mark(label)
    setattr(owner, name, run)
import somik.cli
mark("python, somik.cli")
ahead = somik.cli.compile_ahead_for
@contextlib.contextmanager
def timed(argv):
    with ahead(argv) as helper:
        mark("numba imported and set up, the cache looked in")
        import somik.cli.learn as learn, somik.readout
        mark("somik learn's imports (tyro, trimesh, yourdfpy, ...)")
        around(learn.ArmSetup, "load", "the arm loaded",
               before="the other commands' imports, the options read")
        around(learn, "wait_for_compiles", "waiting for the learning kernel")
        around(learn, "run_learning", "learning")
        around(learn, "read_out", "readout")
        around(somik.readout.Trajectory, "to_csv", "writing the trajectory")
        yield helper
        mark("other")
    mark("the helper reaped")
somik.cli.compile_ahead_for = timed
with contextlib.redirect_stdout(sys.stderr):
    somik.cli.main(["learn", "--out", sys.argv[1]])
helper = resource.getrusage(resource.RUSAGE_CHILDREN)
phases, (wall, cpu) = [], start
for name, w, c in marks:
    phases.append([name, w - wall, c - cpu])
    wall, cpu = w, c
phases.append(["the helper: compiling (its own process)", float("nan"),
               helper.ru_utime + helper.ru_stime])
print(json.dumps(phases))
"""


def phases(cache_dir: str) -> list[tuple[str, float, float]]:
    """Where one ``somik learn`` (the paper scenario) with ``cache_dir`` as numba's cache
    spends its time, in a fresh process: each phase's wall and processor time (this
    process's threads), in order, and last the compile helper's processor time, s."""
    with tempfile.TemporaryDirectory() as out:
        done = subprocess.run(
            [sys.executable, "-c", _PHASES, os.path.join(out, "trajectory.csv")],
            capture_output=True, text=True, check=True,
            env=dict(os.environ, NUMBA_CACHE_DIR=cache_dir),
        )  # fmt: skip
    found = json.loads(done.stdout.strip().splitlines()[-1])
    merged: dict[str, list[float]] = {}
    for name, wall, cpu in found:  # "other": what lies between two timed phases
        merged.setdefault(name, [0.0, 0.0])
        merged[name][0] += wall
        merged[name][1] += cpu
    return [(name, wall, cpu) for name, (wall, cpu) in merged.items()]


def learn_phases() -> dict[str, float]:
    """Print :func:`phases` of a cold run (an empty cache) and of the warm run after it."""
    with tempfile.TemporaryDirectory() as cache:
        cold = phases(cache)
        warm = dict((name, (wall, cpu)) for name, wall, cpu in phases(cache))
    print(f"where somik learn's time goes (one pair, in order; {classroom.load_text()})")
    print(f"{'':56s} empty cache: wall  processor   warm: wall  processor")
    out: dict[str, float] = {}
    for name, wall, cpu in cold:
        w_wall, w_cpu = warm.get(name, (0.0, 0.0))
        print(f"  {name:58s} {wall:10.2f} s  {cpu:7.2f} s  {w_wall:9.2f} s  {w_cpu:7.2f} s")
        key = "".join(c if c.isalnum() else "_" for c in name.split(" (")[0]).strip("_")
        out[f"phase_cold_cpu_s_{key}"] = cpu
        out[f"phase_warm_cpu_s_{key}"] = w_cpu
    return out


_COMPILE_EACH = """
import importlib, json, sys, time
from somik._compile_ahead import learn_path
kernels = [(getattr(importlib.import_module(m), n), n, sig) for m, n, sig in learn_path()]
from numba.core.registry import cpu_target
start = time.process_time()
cpu_target.target_context.refresh()
found = [["numba's start", time.process_time() - start]]
for kernel, name, sig in kernels:
    start = time.process_time()
    kernel.compile(sig)
    found.append([name, time.process_time() - start])
print(json.dumps(found))
"""


def compile_each() -> dict[str, float]:
    """Processor time to set up numba's compiler (its target: typing and lowering registries,
    the first use in a process) and then to compile each kernel of ``somik learn``'s path
    with an empty numba cache, in order, in a fresh process (its imports done first), s."""
    with tempfile.TemporaryDirectory() as cache:
        done = subprocess.run([sys.executable, "-c", _COMPILE_EACH], capture_output=True,
                              text=True, check=True, env=dict(os.environ, NUMBA_CACHE_DIR=cache))
    found = json.loads(done.stdout.strip().splitlines()[-1])
    print("compiling somik learn's kernels, empty cache, processor time: "
          + ", ".join(f"{name} {seconds:.2f} s" for name, seconds in found)
          + f" (a run needs numba's start and compiles only the first kernel; "
          f"{classroom.load_text()})")  # fmt: skip
    return {f"compile_cpu_s_{name.strip('_').replace(chr(39), '').replace(' ', '_')}": seconds
            for name, seconds in found}  # fmt: skip


def _serve_s(cache_dir: str) -> tuple[float, float, float, float]:
    """``somik serve`` as a fresh process: seconds to its page, to a tab's Learn button, and
    from the first Learn click to the first lattice frame and to the first learning frame."""
    start = time.perf_counter()
    with classroom.served(env={"NUMBA_CACHE_DIR": cache_dir}) as server:
        page_s, url = time.perf_counter() - start, server.url
        probe = Probe(url, timeout=60.0)
        try:
            probe.uuid("Learn", timeout=300.0)  # a tab's widgets come once its session is built
            tab_s = time.perf_counter() - start
            t0 = probe.click("Learn")
            # the click redraws the initial lattice; a learning frame also marks its target
            probe.wait_for(lambda: probe.first_after("/som/target", t0) is not None, 300.0)
            first = probe.first_after("/som/tips", t0)
            learned = probe.first_after("/som/target", t0)
            frame_s = float("nan") if first is None else first - t0
            learning_s = float("nan") if learned is None else learned - t0
        finally:
            probe.close()
    return page_s, tab_s, frame_s, learning_s


def _pairs(measure: Callable[[str], Any], repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """``measure(cache_dir)`` with a new, empty numba cache (cold) and then again with the
    cache that run wrote (warm), ``repeats`` times: the cold and the warm results."""
    cold, warm = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(measure(cache))
            warm.append(measure(cache))
    return np.asarray(cold, dtype=float), np.asarray(warm, dtype=float)


def learn_cold_start(repeats: int, held: bool = False) -> dict[str, float]:
    """``somik learn`` with an empty numba cache against the same with that cache warm; with
    ``held``, every core held by a busy process meanwhile (:func:`every_core_held`)."""
    loads: list[float] = []

    def measure(cache_dir: str) -> tuple[float, float]:
        found = _learn_s(cache_dir)
        loads.append(os.getloadavg()[0])
        return found

    with every_core_held(held) as busy:
        if busy:
            time.sleep(5.0)  # the busy processes started, the load average on its way up
        cold_both, warm_both = _pairs(measure, repeats)
    (cold, cold_cpu), (warm, warm_cpu) = cold_both.T, warm_both.T
    ratio = np.median(cold / warm)
    where = (f"every core held by a busy process ({busy})" if busy
             else "the machine as it is")  # fmt: skip
    print(f"somik learn, whole process ({repeats} pairs), {where}")
    print(f"{'':40s} empty numba cache   warm cache   cold/warm")
    print(f"{'  paper scenario, start to exit':40s} {np.median(cold):10.2f} s  "
          f"{np.median(warm):9.2f} s  {ratio:7.2f} x   (target <= 2x)")  # fmt: skip
    print(f"{'    min of the pairs':40s} {np.min(cold):10.2f} s  {np.min(warm):9.2f} s  "
          f"{np.min(cold / warm):7.2f} x")  # fmt: skip
    print(f"{'  processor time (helper included)':40s} {np.median(cold_cpu):10.2f} s  "
          f"{np.median(warm_cpu):9.2f} s  {np.median(cold_cpu / warm_cpu):7.2f} x")  # fmt: skip
    print(f"{'  load average (1 min) after each run':40s} "
          f"{' '.join(f'{x:.1f}' for x in loads[0::2]):>12s}  "
          f"{' '.join(f'{x:.1f}' for x in loads[1::2]):>11s}")  # fmt: skip
    tail = "_held" if busy else ""
    return {f"learn_cold_s{tail}": float(np.median(cold)),
            f"learn_warm_s{tail}": float(np.median(warm)),
            f"learn_cold_over_warm{tail}": float(ratio),
            f"learn_cold_cpu_s{tail}": float(np.median(cold_cpu)),
            f"learn_warm_cpu_s{tail}": float(np.median(warm_cpu)),
            f"learn_cold_over_warm_cpu{tail}": float(np.median(cold_cpu / warm_cpu))}  # fmt: skip


def serve_cold_start(repeats: int) -> dict[str, float]:
    """``somik serve`` with an empty numba cache and then warm (medians of ``repeats``)."""
    cold, warm = _pairs(_serve_s, repeats)
    c, w = np.median(cold, axis=0), np.median(warm, axis=0)
    ratio = np.median(cold / warm, axis=0)
    print(f"somik serve, own process ({repeats} pairs)      empty numba cache   warm cache"
          "   cold/warm")  # fmt: skip
    labels = (
        "  start to its page (target <= 2x)",
        "  start to a tab's Learn button",
        "  Learn click to first lattice frame",
        "  Learn click to first learning frame",
    )
    for k, label in enumerate(labels):
        print(f"{label:40s} {c[k]:10.2f} s  {w[k]:9.2f} s  {ratio[k]:7.2f} x")
    print("  (target: the first Learn of a fresh server streams within 0.3 s)")
    keys = ("page", "tab", "first_frame", "first_learning_frame")
    out: dict[str, float] = {}
    for k, key in enumerate(keys):
        out[f"serve_{key}_cold_s"] = float(c[k])
        out[f"serve_{key}_warm_s"] = float(w[k])
    out["serve_page_cold_over_warm"] = float(ratio[0])
    return out


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the start-up figures."""
    repeats = 1 if quick else 3
    if hasattr(os, "getloadavg"):
        print(f"load average at start: {os.getloadavg()[0]:.1f} (the ratios pair runs moments "
              "apart)")  # fmt: skip
    out = learn_cold_start(repeats)
    out.update(learn_cold_start(repeats, held=True))
    out.update(learn_phases())
    out.update(compile_each())
    out.update(serve_cold_start(repeats))
    return out
