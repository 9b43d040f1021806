"""``somik serve --lecture``: its secret, its two links, and the hub that carries the lecture
between worker processes.

The lecturer's tab runs on one worker; its followers may be on any. The worker holding the
lecturer encodes each frame of the lecture once (:mod:`somik.app.broadcast`) and sends it to
the hub, a small asyncio server in the listening process (127.0.0.1, a free port, told to
every worker); the hub copies each frame, as bytes, to the other workers, each of which sends
the same bytes to its own followers. Nothing here decodes a frame, and nothing here imports
viser: the listening process stays light.

Wire format of a hub link (both ways): frames of ``kind`` (1 byte), ``epoch`` (4 bytes, the
lecturer tab's number: a new lecturer tab starts a new epoch), ``seq`` (8 bytes, the frame's
number in its epoch), ``length`` (4 bytes), then ``length`` bytes. Kinds:

- ``S`` snapshot: the whole lecture as one viser frame at ``seq`` (a follower joining starts
  from it); ``D`` delta: what changed since frame ``seq - 1``; ``C`` the lecture's
  configuration and iteration (JSON; a student who stops following starts from it). From the
  lecturer's worker, copied to every other worker.
- ``A`` ask for a snapshot (a worker with followers and none, or one that missed a frame):
  passed to the lecturer's worker.
- ``N`` this worker's followers (decimal text); the hub answers every worker with ``T``, the
  followers on all workers together.
"""

from __future__ import annotations

import asyncio
import contextlib
import secrets
import struct
from collections.abc import Callable

HEADER = struct.Struct("!cIQI")
"""kind, epoch, seq, payload length."""

SNAPSHOT, DELTA, STATE, ASK, COUNT, TOTAL = b"S", b"D", b"C", b"A", b"N", b"T"

MAX_FRAME_BYTES = 256 << 20
"""Largest frame a link accepts (a lecture whose snapshot is larger cannot be carried)."""

MAX_LINK_BACKLOG_BYTES = 64 << 20
"""Bytes the hub holds for a worker that does not read: beyond them it gets no more deltas (and
asks for a snapshot once it reads again, seeing a frame missing)."""

LECTURE_PATH = "/lecture/"
"""The websocket path of the lecturer's link (followed by the secret)."""
OWN_PATH = "/own"
"""The websocket path of a class tab that stopped following (its own session)."""


def new_secret() -> str:
    """A fresh lecturer's secret (URL-safe, 32 random bytes)."""
    return secrets.token_urlsafe(32)


def lecture_links(url: str, secret: str) -> tuple[str, str]:
    """The lecturer's link and the class's link of a server at ``url`` (``http://HOST:PORT``).

    The lecturer's page connects its websocket to ``/lecture/SECRET`` (viser's client connects
    to the ``websocket`` parameter's address); the class opens the plain address."""
    ws = "ws" + url.removeprefix("http")
    return f"{url}/?websocket={ws}{LECTURE_PATH}{secret}", f"{url}/"


def print_links(lecturer: str, learners: str) -> None:
    """The lines ``somik serve --lecture`` prints once served (the only place the secret is
    shown: no log line holds it)."""
    print(f"somik: lecturer's link (yours alone: it leads the lecture): {lecturer}", flush=True)
    print(f"somik: the class's link (each tab follows the lecturer): {learners}", flush=True)


def pack(kind: bytes, epoch: int, seq: int, payload: bytes | memoryview = b"") -> bytes:
    return HEADER.pack(kind, epoch, seq, len(payload)) + bytes(payload)


async def read_frame(reader: asyncio.StreamReader) -> tuple[bytes, int, int, bytes] | None:
    """The next frame of a link (kind, epoch, seq, payload), None once it closes."""
    try:
        head = await reader.readexactly(HEADER.size)
        kind, epoch, seq, length = HEADER.unpack(head)
        if length > MAX_FRAME_BYTES:
            return None
        return kind, epoch, seq, await reader.readexactly(length)
    except (asyncio.IncompleteReadError, ConnectionError):
        return None


class LectureHub:
    """The listening process's relay of one lecture between its workers.

    Args:
        on_line: Prints a line of the server's log.
    """

    def __init__(self, on_line: Callable[[str], None]) -> None:
        self.on_line = on_line
        self.links: dict[asyncio.StreamWriter, int] = {}
        """Each worker's link and its followers."""
        self.publisher: asyncio.StreamWriter | None = None
        """The link of the worker holding the lecturer (the last to start an epoch)."""
        self.epoch = -1
        self._server: asyncio.Server | None = None

    async def start(self) -> int:
        """Listen on 127.0.0.1 and a free port; return the port."""
        self._server = await asyncio.start_server(self._link, "127.0.0.1", 0)
        return int(self._server.sockets[0].getsockname()[1])

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
        for writer in list(self.links):
            writer.close()

    def _send(self, writer: asyncio.StreamWriter, data: bytes, droppable: bool) -> None:
        if droppable and writer.transport.get_write_buffer_size() > MAX_LINK_BACKLOG_BYTES:
            return  # a worker not reading: it sees the gap and asks for a snapshot later
        with contextlib.suppress(ConnectionError, RuntimeError):
            writer.write(data)

    def _count(self) -> None:
        total = pack(TOTAL, 0, 0, str(sum(self.links.values())).encode())
        for writer in self.links:
            self._send(writer, total, droppable=False)

    async def _link(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.links[writer] = 0
        try:
            while (frame := await read_frame(reader)) is not None:
                kind, epoch, seq, payload = frame
                if kind in (SNAPSHOT, DELTA, STATE):
                    if kind == SNAPSHOT and epoch > self.epoch:  # a new lecturer tab
                        self.epoch, self.publisher = epoch, writer
                    if writer is not self.publisher or epoch != self.epoch:
                        continue  # a lecturer tab replaced by a newer one
                    data = pack(kind, epoch, seq, payload)
                    for other in self.links:
                        if other is not writer:
                            self._send(other, data, droppable=kind == DELTA)
                elif kind == ASK and self.publisher is not None:
                    self._send(self.publisher, pack(ASK, 0, 0), droppable=False)
                elif kind == COUNT:
                    with contextlib.suppress(ValueError):
                        self.links[writer] = max(0, int(payload.decode()))
                        self._count()
        finally:
            self.links.pop(writer, None)
            if writer is self.publisher:
                self.publisher = None
            self._count()
            writer.close()
