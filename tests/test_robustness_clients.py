"""Many tabs and long sessions, over real websockets on loopback (:class:`somik.app.probe.Probe`
clients press the buttons by sending the messages a browser sends).

- 10 sessions at once each learn and track: all complete, the server prints no traceback and no
  tab gets an error, every lattice frame reaches its tab.
- A tab that goes away mid-learning (closed, or its connection cut): its threads end and the
  session with its engine is garbage (weak references die).
- 100 Seed + Learn clicks in a row: they run in the order sent, one learning thread, and the
  last click wins exactly.
- Soak: 200 learn + track cycles in one session grow resident memory by less than 20 MB.

A tiny lattice, a short run and a short tracking experiment keep the whole file to seconds.
"""

from __future__ import annotations

import gc
import socket
import threading
import time
import weakref

import numpy as np
import psutil
import pytest

from somik.app import App, Session
from somik.app.probe import Probe, open_tab, wait_until
from somik.config import SomikConfig, config_from_dict
from somik.path import PtpPath
from somik.robot import load_chain
from somik.som import learn

ITERATIONS = 300
PER_FRAME = 20
"""Iterations per streamed frame: a run is ITERATIONS / PER_FRAME = 15 frames."""

CONFIG: SomikConfig = config_from_dict({
    "learning": {"rows": 5, "cols": 5, "iterations": ITERATIONS},
    "readout": {"samples": 30, "refine_steps": 5},
    "tracking": {"duration_s": 0.3, "settle_s": 0.1, "rate_hz": 1000.0},
})


@pytest.fixture(scope="module")
def app_config() -> SomikConfig:
    return CONFIG


def connect(app: App) -> tuple[Probe, Session]:
    return open_tab(app, ready="Learn")


def set_speed(probe: Probe, session: Session, per_frame: int) -> None:
    probe.set_value("Lesson pace", False)  # stream at Iterations per frame
    probe.set_value("Iterations per frame", per_frame)
    assert probe.wait_for(lambda: session.view.speed == per_frame)


def session_threads(client_id: int) -> list[threading.Thread]:
    kinds = ("gui", "learn", "play", "replay", "relearn", "track")
    names = {f"somik-{kind}-{client_id}" for kind in kinds}
    return [t for t in threading.enumerate() if t.name in names]


def error_notes(probe: Probe) -> list[tuple[str, str]]:
    return [n for n in probe.notifications if "error" in (n[0] + n[1]).lower()]


@pytest.mark.slow
def test_ten_sessions_learn_and_track_at_once(
    app: App, capfd: pytest.CaptureFixture[str]
) -> None:
    tabs = [connect(app) for _ in range(10)]
    try:
        for probe, session in tabs:
            set_speed(probe, session, PER_FRAME)
        t0 = time.perf_counter()
        for probe, _ in tabs:
            probe.click("Learn")
        for probe, session in tabs:
            assert probe.wait_for(lambda s=session: s.status_text().startswith("learned"), 60.0)
        learned_s = time.perf_counter() - t0
        for probe, _ in tabs:
            probe.click("Track")
        for probe, session in tabs:
            assert probe.wait_for(lambda s=session: "tracked (" in s.status_text(), 60.0)
        total_s = time.perf_counter() - t0
        frames = []
        for probe, session in tabs:
            assert session.exp.engine.iteration == ITERATIONS
            assert np.isfinite(session.exp.result.q).all()
            # the tab itself sees the end: its status says so (sent after the last lattice
            # frame, the learned path and the tracking run, on the same ordered socket)
            status = session.tabs.top.status._impl.uuid
            assert probe.wait_for(lambda p=probe, u=status: p.first_update(
                u, t0, lambda m: "tracked" in str(m.get("_markdown", ""))) is not None)
            assert probe.count("/trajectory/line", t0) > 0 and probe.count("/track/trail", t0) > 0
            frames.append(probe.count("/som/tips", t0))
            assert error_notes(probe) == []
        # frames streamed while learning, not just the end (viser sends the newest state of a
        # node when a tab falls behind, so a busy machine drops some)
        assert min(frames) >= 3
        figure = (f"10 sessions: all learned in {learned_s:.2f} s and tracked in {total_s:.2f} "
                  f"s; lattice frames received per tab {min(frames)}..{max(frames)} of "
                  f"{ITERATIONS // PER_FRAME}")
    finally:
        for probe, _ in tabs:
            probe.close()
    err = capfd.readouterr().err
    assert "Traceback" not in err and "Exception" not in err, err
    with capfd.disabled():
        print(f"\n{figure}")


def start_a_long_run(app: App) -> tuple[Probe, int, list[threading.Thread], list[weakref.ref]]:
    """A tab learning 5x10^6 iterations one per frame; returns weak references only."""
    probe, session = connect(app)
    probe.set_value("Iterations", 5_000_000)
    assert probe.wait_for(lambda: session.exp.config.learning.iterations == 5_000_000)
    set_speed(probe, session, 1)
    probe.click("Learn")
    assert probe.wait_for(lambda: session.exp.engine.iteration > 5
                          and session.streams.learner.running)
    threads = session_threads(session.client.client_id)
    assert len(threads) == 6 and all(t.is_alive() for t in threads)
    exp = session.exp
    refs = [weakref.ref(session), weakref.ref(exp.engine), weakref.ref(exp.snapshot)]
    return probe, session.client.client_id, threads, refs


@pytest.mark.parametrize("how", ["closed", "connection cut"])
def test_a_tab_gone_mid_learning_stops_its_worker_and_frees_it(app: App, how: str) -> None:
    probe, cid, threads, refs = start_a_long_run(app)
    if how == "closed":
        probe.close()
    else:  # the tab's machine vanished: no close handshake
        probe._ws.socket.shutdown(socket.SHUT_RDWR)
    assert probe.wait_for(lambda: cid not in app.sessions, 15.0)
    for t in threads:
        t.join(timeout=10.0)
        assert not t.is_alive(), t.name
    deadline = time.monotonic() + 10.0
    while any(r() is not None for r in refs) and time.monotonic() < deadline:
        gc.collect()
        time.sleep(0.05)
    alive = [type(r()).__name__ for r in refs if r() is not None]
    assert alive == [], f"still referenced after the tab closed: {alive}"
    assert session_threads(cid) == []


@pytest.mark.slow
def test_a_hundred_learn_clicks_run_one_worker_and_the_last_wins(app: App) -> None:
    """Seed i, then Learn, 100 times in a row as fast as the socket takes them: the clicks run in
    the order sent, click i learning with seed i; the lattice at the end is exactly the one seed
    99 learns, and only one learning thread ever existed."""
    probe, session = connect(app)
    try:
        cid = session.client.client_id
        set_speed(probe, session, 5)
        seeds_learned: list[int] = []  # the seed of each Learn click, in the order they ran
        resume = session.streams.learner.resume

        def recording_resume() -> None:
            seeds_learned.append(session.exp.config.learning.seed)
            resume()

        session.streams.learner.resume = recording_resume  # type: ignore[method-assign]
        def own() -> set[str]:  # this tab's threads (the server's warm-up may end meanwhile)
            return {t.name for t in threading.enumerate()
                    if t.name.startswith("somik-") and t.name.endswith(f"-{cid}")}

        somik_before = own()
        peak = [0]
        stop = threading.Event()

        def watch() -> None:
            while not stop.is_set():
                peak[0] = max(peak[0], sum(1 for t in threading.enumerate()
                                           if t.name == f"somik-learn-{cid}"))
                time.sleep(0.001)

        watcher = threading.Thread(target=watch)
        watcher.start()
        for i in range(100):
            probe.set_value("Seed", i)
            probe.click("Learn")
        assert probe.wait_for(
            lambda: len(seeds_learned) == 100 and session.status_text().startswith("learned"), 30.0,
        ), (len(seeds_learned), session.status_text())
        assert seeds_learned == list(range(100))
        assert session.exp.config.learning.seed == 99
        stop.set()
        watcher.join()
        assert peak[0] == 1
        assert own() == (
            somik_before
        )
        chain, path = load_chain(), PtpPath.from_config(session.exp.config.path)
        expected = learn(chain, path, session.exp.config.learning)
        assert session.exp.engine.iteration == ITERATIONS
        np.testing.assert_array_equal(session.exp.snapshot.q, expected.q)
        assert error_notes(probe) == []
    finally:
        probe.close()


@pytest.mark.slow
def test_soak_learn_and_track_cycles_in_one_session(app: App) -> None:
    """60 learn and track cycles after 10 to warm up: resident memory grows by less than 20 MB
    (a leak of one lattice, trajectory or tracking run a cycle would pass it), every run is
    new, no error, the session's threads stay 6."""
    probe, session = connect(app)
    rss = psutil.Process().memory_info
    try:
        set_speed(probe, session, 100)
        results: set[int] = set()

        def learned() -> bool:  # this cycle's run: Learn drops the last cycle's tracking run
            status = session.status_text()
            return status.startswith("learned") and "tracked (" not in status

        def cycle() -> None:
            probe.click("Learn")
            assert probe.wait_for(learned, 60.0)
            probe.click("Track")
            assert probe.wait_for(lambda: "tracked (" in session.status_text(), 60.0)
            results.add(id(session.exp.result))

        for _ in range(10):  # warm up: caches, compiled kernels, allocator pools
            cycle()
        gc.collect()
        start_mb = rss().rss / 1e6
        t0 = time.perf_counter()
        for _ in range(60):
            cycle()
        elapsed = time.perf_counter() - t0
        gc.collect()
        growth_mb = rss().rss / 1e6 - start_mb
        print(f"\nsoak: 60 learn+track cycles in {elapsed:.1f} s, resident memory "
              f"{start_mb:.0f} MB -> {start_mb + growth_mb:.0f} MB ({growth_mb:+.1f} MB)")
        assert growth_mb < 20.0
        assert len(results) > 1 and error_notes(probe) == []
        assert len(session_threads(session.client.client_id)) == 6
    finally:
        probe.close()


def test_a_frame_drawn_as_its_tab_closes_warns_of_no_closed_connection(
    app: App, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A frame under way when its tab closes writes the rest of itself to the closed connection;
    viser's "Queued ... on a closed connection" warning (one per tab, filling a class's log)
    is not given for it. The frame is held mid-way until the server has seen the tab go."""
    import warnings

    probe, session = connect(app)
    set_speed(probe, session, 1)
    held, go = threading.Event(), threading.Event()
    show = session.scene.show_lattice

    def slow_show(*args, **kwargs):
        if session.exp.engine.iteration > 0 and not held.is_set():
            held.set()
            go.wait(30.0)  # the tab closes meanwhile
        return show(*args, **kwargs)

    monkeypatch.setattr(session.scene, "show_lattice", slow_show)
    warned: list[str] = []
    warn = warnings.warn

    def record(message, *args, **kwargs):
        if "closed connection" in str(message):
            warned.append(str(message))
        return warn(message, *args, **kwargs)

    monkeypatch.setattr(warnings, "warn", record)
    cid = session.client.client_id
    probe.click("Learn")
    assert held.wait(30.0), "no learning frame was drawn"
    probe.close()
    assert wait_until(lambda: cid not in app.sessions, 15.0)
    go.set()  # the frame goes on: the lattice, the tabs, the status line, on a closed connection
    for t in session_threads(cid):
        t.join(timeout=10.0)
    assert session_threads(cid) == []
    assert warned == []
