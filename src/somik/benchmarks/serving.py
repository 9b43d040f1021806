"""Serving figures of the browser app, measured end to end over a real websocket.

A somik server runs in this process on a free loopback port; headless clients
(:class:`somik.app.probe.Probe`) connect like browser tabs, press buttons and drag handles by
sending the messages a browser sends, and time what comes back:

- frames/s: lattice updates (``/som/tips``) arriving at one client while learning at 10
  iterations a frame, and per client with 4 tabs learning at once;
- click-to-effect: Pause sent -> the "paused at iteration ..." status arriving back (the learner
  has stopped by then: the status is written after the frame loop is paused);
- live re-learn: a drag of the end handle sent -> the new learned path (``/trajectory/line``)
  arriving back, with Live re-learn on (while dragging the fast preset runs, see
  :meth:`somik.app.session.Session.live_learning`); and the release of the handle -> the path of
  the paper's whole schedule (2x10^4 iterations, 10x10) arriving back;
- a classroom: :mod:`somik.benchmarks.classroom` (many tabs on one ``somik serve``, what one
  core holds, a 100x100 lattice; also ``somik bench --only classroom``);
- cold start: :mod:`somik.benchmarks.startup` (``somik bench --only startup``: ``somik serve``
  and ``somik learn`` from an empty numba cache against a warm one).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from somik.app import App
from somik.app.probe import Probe, open_tab
from somik.benchmarks import classroom
from somik.config import SomikConfig


def _stream_rate(probe: Probe, seconds: float) -> float:
    t0 = time.perf_counter()
    time.sleep(seconds)
    return probe.count("/som/tips", t0) / (time.perf_counter() - t0)


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the serving figures (rates in frames/s, latencies in ms)."""
    seconds = 1.5 if quick else 4.0
    clicks = 5 if quick else 20
    drags = 5 if quick else 20
    out: dict[str, float] = {}
    app = App(SomikConfig(), host="127.0.0.1", port=0)
    try:
        probe, session = open_tab(app)
        session.tabs.learning.lesson.value = False  # every frame draws: 10 iterations each
        session.tabs.learning.speed.value = 10
        probe.click("Learn")
        probe.wait_for(lambda: probe.count("/som/tips") > 5)
        out["frames_per_s_one_tab"] = _stream_rate(probe, seconds)

        status = probe.element(lambda props: props.get("_markdown", "").startswith("**somik**"))
        latencies = []
        for _ in range(clicks):
            probe.click("Learn")
            time.sleep(0.3)
            t0 = probe.click("Pause")
            probe.wait_for(
                lambda t0=t0: probe.first_update(
                    status, t0, lambda u: "paused at" in u.get("_markdown", "")
                )
                is not None,
                5.0,
            )
            t1 = probe.first_update(status, t0, lambda u: "paused at" in u.get("_markdown", ""))
            if t1 is not None:
                latencies.append(1000.0 * (t1 - t0))
        out["pause_click_to_effect_ms_median"] = statistics.median(latencies)
        out["pause_click_to_effect_ms_max"] = max(latencies)

        session.tabs.path.live.value = True
        probe.wait_for(lambda: "/path/end" in probe.node_owner)
        rng = np.random.default_rng(0)
        relearn, server_side = [], []
        for _ in range(drags):
            target = (0.485 + rng.uniform(-0.05, 0.05), 0.0, 0.321 + rng.uniform(-0.05, 0.05))
            t0 = probe.drag("/path/end", target)
            probe.wait_for(lambda t0=t0: probe.first_after("/trajectory/line", t0) is not None)
            t1 = probe.first_after("/trajectory/line", t0)
            session.streams.relearn.wait_idle()
            if t1 is not None:
                relearn.append(1000.0 * (t1 - t0))
                server_side.append(session.streams.relearn_latency_ms)
            time.sleep(0.1)
        t0 = probe.release("/path/end")
        probe.wait_for(lambda: probe.first_after("/trajectory/line", t0) is not None)
        t1 = probe.first_after("/trajectory/line", t0)
        out["live_relearn_release_ms"] = 1000.0 * (t1 - t0) if t1 is not None else float("nan")
        out["live_relearn_ms_median"] = statistics.median(relearn)
        out["live_relearn_ms_max"] = max(relearn)
        out["live_relearn_server_ms_median"] = statistics.median(server_side)
        probe.close()

        if not quick:
            tabs = [open_tab(app) for _ in range(4)]
            for p, s in tabs:
                s.tabs.learning.lesson.value = False
                s.tabs.learning.speed.value = 10
                p.click("Learn")
            time.sleep(0.5)
            t0 = time.perf_counter()
            time.sleep(seconds)
            rates = [p.count("/som/tips", t0) / (time.perf_counter() - t0) for p, _ in tabs]
            out["frames_per_s_per_tab_4_tabs_min"] = min(rates)
            for p, _ in tabs:
                p.close()
    finally:
        app.stop()

    print(f"lattice frames streamed, one tab:          {out['frames_per_s_one_tab']:6.1f} /s")
    if "frames_per_s_per_tab_4_tabs_min" in out:
        print(
            "lattice frames streamed, 4 tabs (slowest): "
            f"{out['frames_per_s_per_tab_4_tabs_min']:6.1f} /s"
        )
    print(
        f"Pause click -> effect seen by the client:   {out['pause_click_to_effect_ms_median']:6.1f}"
        f" ms median, {out['pause_click_to_effect_ms_max']:.1f} ms max ({clicks} clicks)"
    )
    print(
        f"live re-learn, drag -> new path at client:  {out['live_relearn_ms_median']:6.1f} ms "
        f"median, {out['live_relearn_ms_max']:.1f} ms max ({drags} drags; server side "
        f"{out['live_relearn_server_ms_median']:.1f} ms median; fast preset while dragging)"
    )
    print(
        f"live re-learn, release -> full-schedule path: {out['live_relearn_release_ms']:6.1f} ms "
        "(paper schedule, 2x10^4 iterations)"
    )
    out.update(classroom.run(quick))
    return out
