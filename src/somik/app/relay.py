"""The bytes of one connection of ``somik serve --workers N``, copied between the client and its
worker, and the connections that carry nothing closed.

A connection that stays open without carrying anything holds two descriptors of the listening
process (the client's and the worker's) and counts as a tab of its worker when the next
connection is handed out; a worker drops a connection that has sent no request within 10 s and
pings an open websocket every 20 s, so :class:`RelayTimes` closes one, on the listening side:

- that sends nothing within ``first_bytes_s`` (no worker is chosen for it until it does);
- one of whose directions has ended (its worker or its client closed) while the other has not
  ended ``linger_s`` later;
- that carries nothing either way for ``idle_s`` (a tab's websocket carries a ping every 20 s).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses

Ends = tuple[asyncio.StreamReader, asyncio.StreamWriter]


@dataclasses.dataclass(frozen=True)
class RelayTimes:
    """When the listening process closes a connection that carries nothing, s."""

    first_bytes_s: float = 10.0
    """Longest wait for a new connection's first bytes (a worker waits as long for a request)."""
    linger_s: float = 5.0
    """Longest wait for the other direction to end once one has."""
    idle_s: float = 60.0
    """Longest time a connection carries nothing either way (three of a websocket's pings)."""


async def first_bytes(reader: asyncio.StreamReader, timeout_s: float) -> bytes:
    """The client's first bytes, or ``b""`` if it sends none within ``timeout_s`` or closes."""
    try:
        return await asyncio.wait_for(reader.read(1 << 16), timeout_s)
    except (TimeoutError, OSError):
        return b""


async def relay(client: Ends, upstream: Ends, times: RelayTimes) -> None:
    """Copy bytes both ways between ``client`` and ``upstream`` until both directions have
    ended, or until :class:`RelayTimes` says the connection carries nothing (then the copies
    stop; the caller closes both)."""
    loop = asyncio.get_running_loop()
    seen = [loop.time()]  # when bytes last went either way
    copies = {loop.create_task(_copy(client[0], upstream[1], seen)),
              loop.create_task(_copy(upstream[0], client[1], seen))}
    ended: float | None = None
    try:
        while copies:
            now = loop.time()
            deadline = ended + times.linger_s if ended is not None else seen[0] + times.idle_s
            if now >= deadline:
                return
            done, copies = await asyncio.wait(copies, timeout=deadline - now,
                                              return_when=asyncio.FIRST_COMPLETED)
            if done and ended is None:
                ended = loop.time()
    finally:
        for task in copies:
            task.cancel()
        if copies:
            await asyncio.wait(copies)


async def _copy(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                seen: list[float]) -> None:
    """Bytes from ``reader`` to ``writer`` until the reader's end closes (then the writer's
    sending half is closed too, so the other end sees it at once); ``seen[0]`` is when bytes
    last went."""
    loop = asyncio.get_running_loop()
    try:
        while data := await reader.read(1 << 16):
            seen[0] = loop.time()
            writer.write(data)
            await writer.drain()
    except OSError:  # a connection reset: the other direction ends with it
        pass
    finally:
        with contextlib.suppress(OSError, RuntimeError):
            if writer.can_write_eof():
                writer.write_eof()
            else:
                writer.close()
