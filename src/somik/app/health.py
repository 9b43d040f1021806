"""Whether a worker of ``somik serve --workers N`` still serves: a hung worker (stopped, or its
server's event loop stuck) keeps its process and its port, and the kernel still accepts
connections on that port, so neither its exit nor a connection tells. The listening process
asks each ready worker for a page that does not exist every :attr:`HealthTimes.every_s`; a
worker that answers (``HTTP/1.1 404``) serves. One that has not answered is given no new
connection while another answers, and one that missed :attr:`HealthTimes.missed` answers in a
row is hung: the listening process stops it and starts another (its tabs are lost, as with a
worker that stops)."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from collections.abc import Callable

ASKED = b"GET /somik-alive HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
"""What a worker is asked: a page it does not have, which its server answers at once."""


@dataclasses.dataclass(frozen=True)
class HealthTimes:
    """How the listening process tells a hung worker."""

    every_s: float = 3.0
    """Time between two questions to a ready worker, s."""
    answer_s: float = 5.0
    """Longest wait for an answer, s (a worker streaming to its tabs answers in milliseconds)."""
    missed: int = 3
    """Answers missed in a row that make a worker hung."""

    @property
    def hung_after_s(self) -> float:
        """The longest a hung worker goes unnoticed, s."""
        return self.missed * (self.every_s + self.answer_s)


async def answers(port: int, timeout_s: float) -> bool:
    """Whether the server on 127.0.0.1:``port`` answers an HTTP request within ``timeout_s``."""
    writer = None
    try:
        async with asyncio.timeout(timeout_s):
            reader, writer = await asyncio.open_connection("127.0.0.1", port)
            writer.write(ASKED)
            await writer.drain()
            return (await reader.readline()).startswith(b"HTTP/")
    except (TimeoutError, OSError):
        return False
    finally:
        if writer is not None:
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()


async def watch(port: int, serving: Callable[[], bool], answered: Callable[[bool], None],
                times: HealthTimes) -> bool:
    """Ask the worker on ``port`` every ``times.every_s`` while ``serving()`` (the same process
    runs and has not stopped), telling ``answered`` each result; True once it has missed
    ``times.missed`` answers in a row (hung), False once it no longer serves."""
    missed = 0
    while True:
        await asyncio.sleep(times.every_s)
        if not serving():
            return False
        ok = await answers(port, times.answer_s)
        if not serving():
            return False
        answered(ok)
        missed = 0 if ok else missed + 1
        if missed >= times.missed:
            return True
