"""The listening process's copy of a connection (:mod:`somik.app.relay`) and its questions to
its workers (:mod:`somik.app.health`), on real loopback sockets with short times."""

from __future__ import annotations

import asyncio
import time

from somik.app.health import HealthTimes, answers, watch
from somik.app.relay import Ends, RelayTimes, first_bytes, relay


async def pair() -> tuple[Ends, Ends]:
    """Two connected ends: (the proxy's side, the far side)."""
    accepted: asyncio.Future[Ends] = asyncio.get_running_loop().create_future()
    server = await asyncio.start_server(lambda r, w: accepted.set_result((r, w)), "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    near = await asyncio.open_connection("127.0.0.1", port)
    far = await accepted
    server.close()
    return near, far


def run(coroutine):
    return asyncio.run(asyncio.wait_for(coroutine, 30.0))


def test_bytes_go_both_ways_and_both_ends_close_together() -> None:
    async def go() -> tuple[bytes, bytes]:
        (client, browser), (upstream, worker) = await pair(), await pair()
        task = asyncio.create_task(relay(client, upstream, RelayTimes()))
        browser[1].write(b"GET / HTTP/1.1\r\n\r\n")
        got = await worker[0].readexactly(18)
        worker[1].write(b"HTTP/1.1 200 OK\r\n")
        back = await browser[0].readexactly(17)
        worker[1].close()
        browser[1].close()
        await task
        return got, back

    assert run(go()) == (b"GET / HTTP/1.1\r\n\r\n", b"HTTP/1.1 200 OK\r\n")


def test_a_connection_one_side_left_is_given_up_after_the_linger() -> None:
    async def go() -> float:
        (client, _browser), (upstream, worker) = await pair(), await pair()
        task = asyncio.create_task(relay(client, upstream, RelayTimes(linger_s=0.3, idle_s=60)))
        worker[1].close()  # the worker drops it; the browser says nothing and keeps it
        start = time.monotonic()
        await task
        return time.monotonic() - start

    assert 0.2 < run(go()) < 5.0


def test_a_connection_that_carries_nothing_is_given_up_after_idle_s() -> None:
    async def go() -> tuple[float, float]:
        (client, browser), (upstream, worker) = await pair(), await pair()
        task = asyncio.create_task(relay(client, upstream, RelayTimes(idle_s=0.6)))
        start = time.monotonic()
        for _ in range(4):  # traffic every 0.3 s keeps it open
            await asyncio.sleep(0.3)
            browser[1].write(b"ping")
            await worker[0].readexactly(4)
        kept = time.monotonic() - start
        await task
        return kept, time.monotonic() - start

    kept, ended = run(go())
    assert kept >= 1.2 and ended - kept >= 0.5


def test_no_first_bytes_within_the_time_is_nothing() -> None:
    async def go() -> tuple[bytes, bytes]:
        (client, browser), _ = await pair(), None
        silent = await first_bytes(client[0], 0.2)
        browser[1].write(b"hello")
        return silent, await first_bytes(client[0], 5.0)

    assert run(go()) == (b"", b"hello")


def test_a_server_answers_and_a_stopped_one_is_hung() -> None:
    async def go() -> tuple[bool, bool, bool, bool, list[bool]]:
        async def http(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            await reader.readline()
            writer.write(b"HTTP/1.1 404 NOT FOUND\r\n\r\n")
            writer.close()

        alive = await asyncio.start_server(http, "127.0.0.1", 0)
        silent = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)  # accepts only
        ports = [s.sockets[0].getsockname()[1] for s in (alive, silent)]
        seen: list[bool] = []
        times = HealthTimes(every_s=0.05, answer_s=0.2, missed=2)
        hung = await watch(ports[1], lambda: True, seen.append, times)
        gone = await watch(ports[0], lambda: False, seen.append, times)
        return await answers(ports[0], 2.0), await answers(ports[1], 0.2), hung, gone, seen

    ok, silent, hung, gone, seen = run(go())
    assert ok and not silent and hung and not gone and seen == [False, False]
