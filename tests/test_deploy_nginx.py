"""A classroom on two machines (docs/deploy.md, "Several machines"): a real nginx loaded with the
page's block in front of two ``somik serve``, and headless tabs (:class:`somik.app.probe.Probe`)
through it, each from its own client address (127.0.K.1: nginx's ``ip_hash`` tells clients apart
by the first three numbers of their address). Which server a tab reached is what the tab itself
says at the foot of its panel."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from services import DEPLOY, Classroom, nginx_block, site_for
from somik.app.probe import Probe, start_learning, wait_until

pytestmark = pytest.mark.slow

FRAMES = "/som/tips"
SOURCES = [f"127.0.{k}.1" for k in range(1, 9)]
"""Eight clients, each of its own /24."""


@pytest.fixture(scope="module")
def classroom() -> Iterator[Classroom]:
    room = Classroom("--workers", "1")
    try:
        yield room
    finally:
        log = room.stop()
        assert "[emerg]" not in log and "[alert]" not in log, log


def server_of(tab: Probe, room: Classroom) -> int:
    """The port of the server the tab says it runs on."""
    found = tab.element(lambda p: "Server 127.0.0.1:" in str(p.get("_markdown", "")), 60.0)
    text = tab.elements[found]["props"]["_markdown"]
    (port,) = [s.port for s in room.servers if f"Server 127.0.0.1:{s.port} " in text]
    return port


def open_tabs(room: Classroom, sources: list[str]) -> list[Probe]:
    return [Probe(room.url, timeout=60.0, source=source) for source in sources]


def close(tabs: list[Probe]) -> None:
    for tab in tabs:
        tab.close()


def test_the_tested_block_is_the_page_s_block_with_addresses_replaced() -> None:
    block = nginx_block()
    site = site_for(block, [1111, 2222], 3333)
    back = (site.replace("127.0.0.1:1111", "10.0.0.11:8080")
            .replace("127.0.0.1:2222", "10.0.0.12:8080")
            .replace("listen 127.0.0.1:3333;", "listen 80;"))
    assert back == block
    for line in ("proxy_set_header Upgrade $http_upgrade;", "proxy_http_version 1.1;",
                 'proxy_set_header Connection "upgrade";', "ip_hash;"):
        assert line in block
    classroom_page = (DEPLOY.parent / "classroom.md").read_text(encoding="utf-8")
    assert "```nginx" not in classroom_page  # one copy of the block, the tested one


def test_tabs_reach_both_servers_and_stream_through_the_upgrade(classroom: Classroom) -> None:
    tabs = open_tabs(classroom, SOURCES)
    try:
        for tab in tabs:
            start_learning(tab, iterations_per_frame=10, timeout=120.0)
        assert wait_until(lambda: all(t.count(FRAMES) > 5 for t in tabs), 120.0), \
            [t.count(FRAMES) for t in tabs]
        servers = [server_of(t, classroom) for t in tabs]
        assert set(servers) == {s.port for s in classroom.servers}, servers
        again = open_tabs(classroom, SOURCES)  # each client reloads: the same server
        try:
            assert [server_of(t, classroom) for t in again] == servers
        finally:
            close(again)
        assert [server_of(t, classroom) for t in tabs] == servers  # never moved
    finally:
        close(tabs)


def test_a_stopped_server_leaves_the_other_s_tabs_streaming(classroom: Classroom) -> None:
    tabs = open_tabs(classroom, SOURCES)
    try:
        for tab in tabs:
            start_learning(tab, iterations_per_frame=10, timeout=120.0)
        assert wait_until(lambda: all(t.count(FRAMES) > 3 for t in tabs), 120.0)
        servers = [server_of(t, classroom) for t in tabs]
        stopped, survivor = classroom.servers
        stopped.stop()
        lost = [t for t, s in zip(tabs, servers, strict=True) if s == stopped.port]
        kept = [t for t, s in zip(tabs, servers, strict=True) if s == survivor.port]
        assert lost and kept
        assert wait_until(lambda: all(t.closed for t in lost), 30.0)
        counts = [t.count(FRAMES) for t in kept]
        assert wait_until(lambda: all(t.count(FRAMES) > c + 5
                                      for t, c in zip(kept, counts, strict=True)), 60.0)
        new = open_tabs(classroom, SOURCES)  # every client, those of the stopped server too
        try:
            assert [server_of(t, classroom) for t in new] == [survivor.port] * len(SOURCES)
            for tab in new[:2]:
                start_learning(tab, iterations_per_frame=10, timeout=120.0)
            assert wait_until(lambda: all(t.count(FRAMES) > 3 for t in new[:2]), 120.0)
        finally:
            close(new)
    finally:
        close(tabs)
