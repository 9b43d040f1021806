"""``somik serve --lecture`` (:mod:`somik.app.lecture`, :mod:`somik.app.broadcast`): a real
server on port 0 with a lecture, real websocket tabs (:class:`somik.app.probe.Probe`) as the
lecturer and as followers. Nothing here is timed: the rates are in ``somik bench --only
classroom``."""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
import threading
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
from viser._messages import GuiUpdateMessage, TransformControlsUpdateMessage, ViewerCameraMessage
from websockets.sync.client import connect

from somik.app import App, broadcast
from somik.app.lecture import LectureSettings, role
from somik.app.probe import Probe, wait_until
from somik.config import ServeConfig, SomikConfig

SECRET = "the-lecturers-secret-for-this-test"
FRAMES = "/som/tips"


@pytest.fixture(scope="module")
def app_options() -> dict[str, Any]:
    return {"lecture": LectureSettings(SECRET)}


def lecturer_tab(app: App) -> tuple[Probe, Any]:
    before = set(app.sessions)
    probe = Probe(f"ws://127.0.0.1:{app.port}/lecture/{SECRET}")
    assert wait_until(lambda: bool(set(app.sessions) - before), 60.0)
    probe.uuid("Learn", 60.0)
    return probe, app.sessions[max(set(app.sessions) - before)]


def follower_tab(app: App, path: str = "/") -> Probe:
    probe = Probe(f"ws://127.0.0.1:{app.port}{path}")
    probe.uuid("Learn", 60.0)  # the lecture's widgets have arrived
    return probe


def widget(probe: Probe, label: str) -> dict[str, Any]:
    return probe.widgets[probe.uuid(label)]["props"]


def value(probe: Probe, label: str) -> Any:
    """The value the tab shows in widget ``label`` (its first, or as last updated)."""
    m = probe.widgets[probe.uuid(label)]
    return m["props"].get("value", m.get("value"))


def test_a_tab_is_the_lecturer_only_with_the_secret() -> None:
    assert role("/lecture/s3cret", "s3cret") == ("lecturer", False)
    assert role("/lecture/s3cret/", "s3cret") == ("lecturer", False)
    assert role("/lecture/s3cre", "s3cret") == ("class", True)
    assert role("/lecture/", "s3cret") == ("class", True)
    assert role("/lecture/s3cretX", "s3cret") == ("class", True)
    assert role("/", "s3cret") == ("class", False)
    assert role("/present", "s3cret") == ("class", False)
    assert role("/own", "s3cret") == ("own", False)


def test_followers_see_the_lecture_read_only_and_cannot_change_it(app: App) -> None:
    lecturer, session = lecturer_tab(app)
    followers = [follower_tab(app) for _ in range(2)]
    try:
        sessions = set(app.sessions)
        for probe in followers:
            assert widget(probe, "Learn")["disabled"] is True  # the lecture's, read-only
            assert value(probe, "Follow") is True and not widget(probe, "Follow")["disabled"]
        assert widget(lecturer, "Learn")["disabled"] is False
        assert wait_until(lambda: any("2 follow" in str(m["props"].get("_markdown"))
                                      for m in list(lecturer.elements.values())), 30.0)
        # a follower sends what a page would to change the lecture: nothing changes
        rows, path = session.exp.config.learning.rows, session.exp.config.path
        intruder = followers[0]
        intruder.send(GuiUpdateMessage(intruder.uuid("Rows"), {"value": rows + 3}))
        intruder.click("Learn")
        intruder.drag("/path/end", (0.3, 0.0, 0.3))
        intruder.send(TransformControlsUpdateMessage("/path/end", (1.0, 0.0, 0.0, 0.0),
                                                     (0.3, 0.0, 0.3), owner="lecture"))
        assert not wait_until(lambda: session.streams.learning
                              or session.exp.config.learning.rows != rows, 2.0)
        assert session.exp.config.path == path
        assert set(app.sessions) == sessions  # a follower has no session to drive
        # the lecturer learns: every follower receives its frames, and its widget values
        t0 = lecturer.set_value("Rows", float(rows + 2))
        assert wait_until(lambda: session.exp.config.learning.rows == rows + 2, 30.0)
        for probe in followers:
            assert probe.wait_for(lambda p=probe: value(p, "Rows") == rows + 2, 30.0)
        lecturer.set_value("Lesson pace", False)
        lecturer.click("Learn")
        assert wait_until(lambda: lecturer.count(FRAMES, t0) >= 20, 60.0)
        for probe in followers:
            assert probe.wait_for(lambda p=probe: p.count(FRAMES, t0) >= 20, 60.0)
            assert probe.props(FRAMES)  # the lattice itself, as the lecturer's tab has it
    finally:
        session.pause()
        for probe in (lecturer, *followers):
            probe.close()


def test_a_frame_is_encoded_once_for_every_follower(app: App, monkeypatch) -> None:
    lecturer, session = lecturer_tab(app)
    followers = [follower_tab(app) for _ in range(4)]
    encoded = []
    real = broadcast.encode
    monkeypatch.setattr(broadcast, "encode", lambda m, z: encoded.append(1) or real(m, z))
    try:
        publisher = app.lecture.feed.publisher
        frames0, t0 = publisher.frames, lecturer.set_value("Lesson pace", False)
        lecturer.click("Learn")
        assert all(p.wait_for(lambda p=p: p.count(FRAMES, t0) >= 30, 60.0) for p in followers)
        session.pause()
        frames = publisher.frames - frames0
        # one encoding a frame (and the odd snapshot), not one per follower
        assert frames >= 30 and len(encoded) <= frames + 5
    finally:
        for probe in (lecturer, *followers):
            probe.close()


def test_a_wrong_secret_is_refused_in_one_line_and_the_tab_follows(app: App) -> None:
    lecturer, _ = lecturer_tab(app)
    sessions = set(app.sessions)
    wrong = follower_tab(app, "/lecture/not-the-secret")
    try:
        assert wrong.wait_for(lambda: len(wrong.notifications) == 1, 10.0)
        title, body = wrong.notifications[0]
        assert title == "Lecturer's link refused" and "\n" not in title + body
        assert "not-the-secret" not in body and SECRET not in body
        assert set(app.sessions) == sessions  # no session: it follows
        assert widget(wrong, "Learn")["disabled"] is True
    finally:
        wrong.close()
        lecturer.close()


def test_a_student_who_stops_following_starts_from_the_lecture(app: App) -> None:
    lecturer, session = lecturer_tab(app)
    try:
        session.do(lambda e: e.set_learning(rows=7, cols=8))
        session.do(lambda e: e.learn() | e.learn_slice(1500), keeps_lattice=True)
        session.do(lambda e: e.pause(), keeps_lattice=True)
        feed = app.lecture.feed
        assert wait_until(lambda: feed.state is not None and b'"iteration": 1500' in feed.state
                          and b'"read_out": true' in feed.state, 10.0)
        before = set(app.sessions)
        own = Probe(f"ws://127.0.0.1:{app.port}/own")
        assert wait_until(lambda: bool(set(app.sessions) - before), 60.0)
        mine = app.sessions[max(set(app.sessions) - before)]
        assert wait_until(lambda: mine.exp.engine.iteration == 1500, 60.0)
        assert mine.exp.config == session.exp.config
        np.testing.assert_allclose(mine.exp.snapshot.p_tip, session.exp.snapshot.p_tip,
                                   atol=1e-9)  # the same seed learned as far: the same lattice
        assert mine.exp.trajectory is not None  # read out, as the lecture's was
        assert value(own, "Follow") is False and not widget(own, "Learn")["disabled"]
        lecture_path = session.exp.config.path
        own.set_value("φ end (°)", 100.0)
        assert wait_until(lambda: mine.exp.config.path.phi_end_deg == 100.0, 30.0)
        assert session.exp.config.path == lecture_path  # the lecturer's is untouched
        own.close()
    finally:
        lecturer.close()


def test_a_follower_that_stops_reading_slows_no_one(app: App) -> None:
    lecturer, session = lecturer_tab(app)
    reader = follower_tab(app)
    stalled_socket = socket.create_connection(("127.0.0.1", app.port))
    stalled_socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled = connect(f"ws://127.0.0.1:{app.port}/", sock=stalled_socket,
                      subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
    stalled.send(msgspec.msgpack.encode(ViewerCameraMessage(  # a tab counts from its camera
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(2.0, -2.0, 1.5), fov=1.0, near=0.01, far=100.0,
        image_height=720, image_width=1280, look_at=(0.0, 0.0, 0.5), up_direction=(0.0, 0.0, 1.0),
    ).as_serializable_dict()))
    session.do(lambda e: e.set_learning(rows=40, cols=40))  # 0.1 MB a frame: past any buffer
    feed = app.lecture.feed
    try:  # the stalled tab never reads a byte
        assert wait_until(lambda: len(feed.followers) == 2, 30.0)
        t0 = lecturer.set_value("Lesson pace", False)
        lecturer.click("Learn")
        assert wait_until(lambda: session.exp.engine.done, 120.0)
        session.pause()
        got, sent = reader.count(FRAMES, t0), lecturer.count(FRAMES, t0)
        assert sent >= 100 and got >= 0.9 * sent  # the others keep up
        slow = [f for f in feed.followers.values() if f.frames_sent < 0.5 * sent]
        assert len(slow) == 1 and slow[0].restarts >= 1  # it was dropped, not waited for
        assert slow[0].behind <= feed.max_behind  # and what it holds is bounded
    finally:
        stalled_socket.close()
        reader.close()
        lecturer.close()


def test_without_lecture_every_tab_is_its_own_session() -> None:
    app = App(SomikConfig(), host="127.0.0.1", port=0)
    try:
        assert app.lecture is None and ServeConfig().lecture is False
        tabs = [Probe(f"ws://127.0.0.1:{app.port}{path}") for path in
                ("/", f"/lecture/{SECRET}", "/own")]
        assert wait_until(lambda: len(app.sessions) == 3, 60.0)
        for probe in tabs:
            assert widget(probe, "Learn")["disabled"] is False
            with pytest.raises(KeyError):
                probe.uuid("Follow", 1.0)
            probe.close()
    finally:
        app.stop()


def test_the_secret_is_in_no_log(app: App, caplog) -> None:
    caplog.set_level(logging.DEBUG)
    lecturer, _ = lecturer_tab(app)
    wrong = follower_tab(app, f"/lecture/{SECRET}x")
    lecturer.close()
    wrong.close()
    server = [r for r in caplog.records if r.name != "websockets.client"]  # not the probes'
    assert any("GET /lecture/" in r.getMessage() for r in server)  # each request's path
    assert not any(SECRET in r.getMessage() for r in server)


@pytest.mark.slow
def test_serve_lecture_across_workers_prints_two_links_and_logs_no_secret() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "somik", "serve", "--lecture", "--port", "0", "--workers", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")),
                     daemon=True).start()
    tabs: list[Probe] = []
    try:
        assert wait_until(lambda: "worker processes ready" in "".join(lines), 300.0)
        text = "".join(lines)
        link = next(line for line in lines if "lecturer's link" in line)
        secret = link.rsplit("/lecture/", 1)[1].strip()
        port = int(link.split("websocket=ws://127.0.0.1:")[1].split("/")[0])
        assert len(secret) >= 40 and text.count(secret) == 1
        assert f"class's link (each tab follows the lecturer): http://127.0.0.1:{port}/" in text
        lecturer = Probe(f"ws://127.0.0.1:{port}/lecture/{secret}", timeout=60.0)
        tabs.append(lecturer)
        lecturer.uuid("Learn", 120.0)
        tabs += [Probe(f"ws://127.0.0.1:{port}/", timeout=60.0) for _ in range(3)]  # both workers
        tabs.append(Probe(f"ws://127.0.0.1:{port}/lecture/{secret[:-1]}", timeout=60.0))
        for probe in tabs[1:]:
            probe.uuid("Learn", 120.0)
        assert wait_until(lambda: any("4 follow" in str(m["props"].get("_markdown"))
                                      for m in list(lecturer.elements.values())), 60.0)
        t0 = lecturer.set_value("Lesson pace", False)
        lecturer.click("Learn")
        for probe in tabs[1:]:  # whichever worker each landed on
            assert probe.wait_for(lambda p=probe: p.count(FRAMES, t0) >= 20, 120.0)
    finally:
        for probe in tabs:
            probe.close()
        proc.terminate()
        proc.wait(timeout=30)
    assert "".join(lines).count(secret) == 1  # the link printed, nothing logged
