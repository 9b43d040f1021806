"""The server under the load of a classroom: kernels compiled once at start (a new tab compiles
nothing), many tabs learning at once each receive frames. Real server on port 0, real websocket
clients (:class:`somik.app.probe.Probe`). Nothing here is timed: the rates are in
``somik bench --only serving``."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable

import pytest

from somik.app import App, StreamOptions
from somik.app.budget import FrameBudget, RateLimit
from somik.app.probe import open_tab, wait_until
from somik.config import SomikConfig


def wait(predicate: Callable[[], bool], timeout: float = 30.0) -> bool:
    return wait_until(predicate, timeout)


_FRESH_SERVER = """
import json, sys, time
import numba
from somik.app import App, StreamOptions
from somik.app.budget import FrameBudget, RateLimit
from somik.app.probe import open_tab
from somik.app.probe import open_tab
from somik.config import SomikConfig


def signatures():
    out = {}
    for name, module in list(sys.modules.items()):
        if name.startswith("somik"):
            for attr, value in vars(module).items():
                if isinstance(value, numba.core.registry.CPUDispatcher):
                    out[name + "." + attr] = [str(sig) for sig in value.signatures]
    return out


def wait(predicate, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)


app = App(SomikConfig(), host="127.0.0.1", port=0)
app.warm_up.done.wait(300.0)
before = signatures()
probe, session = open_tab(app)
session.tabs.learning.iterations.value = 300
session.tabs.learning.speed.value = 100
session.tabs.learning.learn.value = True
wait(lambda: session.exp.engine.done and session.exp.trajectory is not None)
session.tabs.tracking.track.value = True
wait(lambda: session.exp.result is not None)
frames = probe.count("/som/tips")
tracked = session.exp.result is not None
probe.close()
app.stop()
print(json.dumps({"error": repr(app.warm_up.error), "before": before, "after": signatures(),
                  "frames": frames, "tracked": tracked}))
"""


@pytest.mark.slow
def test_a_new_tab_compiles_nothing() -> None:
    """In a fresh server process, the warm-up at start runs every kernel a tab uses with the
    tab's array types: a tab that opens, learns, reads out and tracks afterwards adds no numba
    signature (a read-only or strided array passed by a session used to compile
    ``_fk_kernel`` a second time when the first tab opened)."""
    out = subprocess.run(
        [sys.executable, "-c", _FRESH_SERVER], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["error"] == "None"
    assert result["frames"] > 1 and result["tracked"]
    before, after = result["before"], result["after"]
    assert len(before["somik.robot.chain._fk_kernel"]) == 1
    assert len(before["somik._kernels.train_planar"]) == 1
    assert after == before


class Loop:
    """A stand-in frame loop: running or not."""

    def __init__(self, running: bool) -> None:
        self.running = running


def test_frame_budget_is_shared_equally_by_the_streaming_tabs() -> None:
    budget = FrameBudget(frames_per_s=300.0, tab_rate_hz=50.0)
    assert budget.period_s() == pytest.approx(1 / 50)  # nobody streams: a tab's own rate
    loops = [Loop(True) for _ in range(5)]
    for loop in loops:
        budget.add(loop)
    assert budget.streaming == 5 and budget.period_s() == pytest.approx(1 / 50)  # 60 > 50
    loops += [Loop(k % 2 == 0) for k in range(30)]
    for loop in loops[5:]:
        budget.add(loop)
    assert budget.streaming == 20 and budget.period_s() == pytest.approx(20 / 300)
    running = [loop for loop in loops if loop.running]
    for loop in running[:10]:  # ten tabs pause
        loop.running = False
    assert budget.streaming == 10 and budget.period_s() == pytest.approx(10 / 300)
    budget.remove(running[10])
    assert budget.streaming == 9
    del loops, running, loop  # closed sessions' loops are forgotten once they are garbage
    assert budget.streaming == 0


def test_extras_slow_down_together_as_more_tabs_stream() -> None:
    """Up to ``full_extras_tabs`` streaming tabs draw their extras (arm, metrics, readouts,
    plot) at full rate; beyond, each at ``full_extras_tabs / streaming`` of it, so the extras
    of all tabs together cost what ``full_extras_tabs`` tabs' do; the count is refreshed."""
    budget = FrameBudget(frames_per_s=600.0, tab_rate_hz=50.0, full_extras_tabs=4)
    loops = [Loop(True) for _ in range(3)]
    for loop in loops:
        budget.add(loop)
    assert budget.extras_scale() == 1.0
    loops += [Loop(True) for _ in range(17)]
    for loop in loops[3:]:
        budget.add(loop)
    time.sleep(budget.RECOUNT_S + 0.05)
    assert budget.extras_scale() == pytest.approx(4 / 20)
    for loop in loops[:15]:
        loop.running = False
    time.sleep(budget.RECOUNT_S + 0.05)
    assert budget.extras_scale() == pytest.approx(4 / 5)


def test_a_rate_limit_at_a_scale_lets_through_that_share() -> None:
    limit = RateLimit(10.0)
    assert limit.ready(0.25)
    start = time.perf_counter()
    time.sleep(0.15)  # past 1/10 s, not past 1/2.5 s (unless this machine stalled meanwhile)
    at_a_quarter = limit.ready(0.25)
    if time.perf_counter() - start < 0.35:
        assert not at_a_quarter
        assert limit.ready(1.0)  # at the full rate, 0.1 s is enough
        assert limit.count == 2


def test_rate_limit_counts_what_it_lets_through() -> None:
    limit = RateLimit(10.0)
    start = time.perf_counter()
    passed = sum(limit.ready() for _ in range(20_000))
    elapsed = time.perf_counter() - start
    assert passed == limit.count and 1 <= passed <= 10 * elapsed + 1


def test_frames_not_drawn_take_no_snapshot_and_metrics_are_measured_at_most_10_per_s(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A lattice over its stream budget is drawn only on some learning frames (a budget of
    100 kB/s makes the 6 kB 10x10 lattice one of those): frames not drawn take no snapshot,
    and the metrics are measured for at most 10 drawn frames a second; pausing shows the
    lattice where it stopped."""
    app = App(SomikConfig(), host="127.0.0.1", port=0,
              options=StreamOptions(max_stream_bytes_per_s=1e5))  # fmt: skip
    probe, session = open_tab(app)
    try:
        session.tabs.learning.speed.value = 10
        session.set_lesson_pace(False)  # 10 iterations every frame
        session.learn()
        session.streams.learner.pause()
        calls = {"measured": 0, "snapshots": 0}
        engine = session.exp.engine
        snapshot = engine.snapshot

        def counted_snapshot(metrics: bool = True, **kwargs):
            calls["snapshots"] += 1
            calls["measured"] += metrics
            return snapshot(metrics, **kwargs)

        monkeypatch.setattr(engine, "snapshot", counted_snapshot)
        monkeypatch.setattr(session.streams, "_stop_learning", lambda: False)  # frames run by hand
        drawn0, measured0 = session.scene.frames, session.streams.metrics_rate.count
        start = time.perf_counter()
        for _ in range(40):
            session.streams._learn_frame()
        elapsed = time.perf_counter() - start
        drawn = session.scene.frames - drawn0
        measured = session.streams.metrics_rate.count - measured0
        assert 1 <= drawn < 40
        assert drawn <= elapsed * 1e5 / session.scene.lattice_bytes() + 1
        assert calls["snapshots"] == drawn
        assert 1 <= measured <= min(drawn, 10 * elapsed + 1)
        assert calls["measured"] == measured
        session.pause()
        assert session.exp.snapshot.iteration == engine.iteration == 400
    finally:
        probe.close()
        app.stop()


@pytest.mark.slow
def test_twenty_tabs_learning_at_once_each_receive_frames(app: App) -> None:
    """20 headless tabs press Learn over their websockets: all 20 stream at once, each at its
    share of the server's frame budget, and every one of them receives lattice frames."""
    tabs = [open_tab(app, timeout=60.0) for _ in range(20)]
    try:
        for _, session in tabs:
            session.tabs.learning.speed.value = 10
        start = time.perf_counter()
        for probe, _ in tabs:
            probe.click("Learn")
        assert wait(lambda: app.budget.streaming == 20, 60.0)
        assert app.budget.period_s() == pytest.approx(20 / app.options.server_frames_per_s)
        for probe, _ in tabs:
            assert wait(lambda probe=probe: probe.count("/som/tips", start) >= 3, 60.0)
    finally:
        for probe, _ in tabs:
            probe.close()
    assert wait(lambda: app.budget.streaming == 0)


def test_a_click_sent_as_soon_as_the_button_arrives_is_not_lost(
    app: App, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A tab receives its session's widgets once the session is built: Learn pressed the moment
    its button reaches the tab starts learning, in each of 3 tabs, even where the session makes
    its frame loops 0.3 s after its widgets (the click ran before and raised AttributeError on
    the session's thread: it was lost)."""
    from somik.app import streams as streams_module
    from somik.app.probe import Probe

    class SlowFrameLoop(streams_module.FrameLoop):
        def __init__(self, *args, **kwargs) -> None:
            time.sleep(0.1)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(streams_module, "FrameLoop", SlowFrameLoop)
    before = set(app.sessions)
    probes = [Probe(f"ws://127.0.0.1:{app.port}") for _ in range(3)]
    try:
        for probe in probes:
            probe.click("Learn", timeout=60.0)  # waits for the button only
        assert wait(lambda: len(set(app.sessions) - before) == 3, 60.0)
        sessions = [app.sessions[k] for k in set(app.sessions) - before]
        for session in sessions:
            assert wait(lambda session=session: session.streams.learner.frames > 0, 30.0)
    finally:
        for probe in probes:
            probe.close()
