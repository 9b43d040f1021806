"""The cost of a comparison in the browser app (``somik bench --only compare``).

A server runs in this process; one headless tab (:class:`somik.app.probe.Probe`) learns two
10 x 10 lattices (the paper's schedule and ``unsuitable``) with Compare on, at 10 iterations a
frame, and counts the frames of each lattice it receives a second (``/som/tips`` for the first,
``/compare/som/tips`` for the second: they arrive in the same atomic frame). The same tab with
Compare off is the baseline: a tab that does not compare (the session asks only whether it has a
second run). The machine's load average is printed beside the figures.
"""

from __future__ import annotations

import os
import time

from somik.app import App
from somik.app.probe import open_tab, start_learning
from somik.config import SomikConfig

TARGET_FRAMES_PER_S = 30.0
"""The frames/s a tab comparing two 10 x 10 lattices should keep."""


def _load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the frames/s of one tab learning with Compare off and on."""
    seconds = 3.0 if quick else 8.0
    out: dict[str, float] = {}
    app = App(SomikConfig(), host="127.0.0.1", port=0)
    try:
        app.warm_up.done.wait(300.0)
        probe, session = open_tab(app)
        for compare in (False, True):
            session.pause()
            session.tabs.compare.on.value = compare
            session.reset()
            start_learning(probe, iterations_per_frame=10)
            time.sleep(0.5)  # past the first frames
            t0 = time.perf_counter()
            time.sleep(seconds)
            wall = time.perf_counter() - t0
            first = probe.count("/som/tips", t0) / wall
            key = "compare" if compare else "alone"
            out[f"tab_frames_per_s_{key}"] = first
            line = f"10x10, {'Compare on ' if compare else 'Compare off'}: {first:5.1f} frames/s"
            if compare:
                second = probe.count("/compare/som/tips", t0) / wall
                out["tab_frames_per_s_compare_second"] = second
                line += f" (the second lattice: {second:5.1f})"
            print(f"{line}; {_load()}", flush=True)
        session.pause()
        probe.close()
    finally:
        app.stop()
    print(f"(target: >= {TARGET_FRAMES_PER_S:g} frames/s with Compare on; Compare off is a tab "
          "that does not compare)")
    return out
