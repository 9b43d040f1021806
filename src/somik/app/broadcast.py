"""The lecture as a stream of frames encoded once: the lecturer's tab taps, the followers send.

A :class:`Publisher` sees every message viser queues for the lecturer's tab (and every widget
value and handle drag the lecturer's page sends the server, which viser does not echo back),
keeps what a follower needs of it (the scene and the widgets; not notifications, downloads,
the camera, the theme), makes it read-only (inputs disabled, the path's handles fixed) and
puts the lecture's scene nodes in a scope of their own (owner ``lecture``, so a follower's
own scene never mixes with them). Each time the lecturer's tab is sent a frame, the publisher
encodes what changed **once**, in viser's wire format (:func:`encode`), and hands the bytes to
its :class:`Feed` and, across worker processes, to the hub (:mod:`somik.app.lecture_hub`).

A :class:`Feed` (one per server) holds the lecture as its followers need it: the last snapshot
(the whole lecture as one frame) and the deltas since, and sends the same bytes to every
follower (:class:`Follower`, one asyncio task each on viser's event loop). A follower that
stops reading is never waited for: its queue holds at most ``max_behind`` frames it has not
taken; beyond them it is dropped and it starts again from the snapshot when it reads again,
so neither the lecturer nor the other followers slow down.
"""

from __future__ import annotations

import asyncio
import contextlib
import copy
import dataclasses
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

import msgspec
import zstandard

from .lecture_hub import ASK, COUNT, DELTA, SNAPSHOT, STATE, TOTAL, pack, read_frame
from .viser_bridge import AsyncMessageBuffer, append_aligned_buffers
from .viser_bridge import messages as viser_messages

LECTURE_OWNER = "lecture"
"""The scene scope of the lecture's nodes in a follower's page."""

_DROPPED = (
    "Notification", "Camera", "FileTransfer", "Theme", "RunJavascript", "Modal", "Panel",
)


def encode(messages: Iterable[Any], zstd: zstandard.ZstdCompressor) -> bytes:
    """``messages`` as one websocket frame of viser's wire format (zstd-compressed msgpack
    followed by the raw array buffers, each 8-byte aligned), as viser's own send loop makes."""
    buffers: list[memoryview] = []
    serialized = tuple(m.as_serializable_dict(buffers) for m in messages)
    inner = msgspec.msgpack.encode({
        "messages": serialized, "timestampSec": time.perf_counter(),
        "binaryBufferLengths": tuple(b.nbytes for b in buffers),
    })
    compressed = zstd.compress(inner)
    parts: list[bytes | memoryview] = [
        len(inner).to_bytes(8, "little"), len(compressed).to_bytes(8, "little"), compressed]
    append_aligned_buffers(parts, buffers, 16 + len(compressed))
    return b"".join(parts)


def read_only(message: Any) -> Any | None:
    """What a follower is sent of a message to the lecturer's tab: None for what is the
    lecturer's own (notifications, downloads, camera, theme, panels, scripts); a scene node in
    the lecture's scope; an input disabled; a transform control fixed."""
    kind = type(message).__name__
    if any(word in kind for word in _DROPPED):
        return None
    entity = getattr(message, "entity_type", None)
    if entity == "scene":
        out = copy.copy(message)
        if hasattr(out, "owner"):
            object.__setattr__(out, "owner", LECTURE_OWNER)
        props = getattr(out, "props", None)
        if isinstance(props, viser_messages.TransformControlsProps):
            out.props = dataclasses.replace(props, disable_axes=True, disable_sliders=True,
                                            disable_rotations=True,
                                            active_axes=(False, False, False))
        return out
    if entity != "gui":
        return None
    if isinstance(message, viser_messages.GuiUpdateMessage):
        if "disabled" not in message.updates:
            return message
        return viser_messages.GuiUpdateMessage(message.uuid, {**message.updates, "disabled": True})
    props = getattr(message, "props", None)
    if props is not None and hasattr(props, "disabled"):
        out = copy.copy(message)
        out.props = dataclasses.replace(props, disabled=True)
        return out
    return message


class Follower:
    """One follower's tab: the frames it is sent, in order, by one task on viser's loop.

    Args:
        send: Sends one frame to the tab's websocket (a coroutine).
        ready: Whether the tab has taken viser's own first messages (the lecture starts after
            them).
        restart: The frames a follower starts from (the snapshot and the deltas since).
        max_behind: Most frames queued and not yet taken before the follower starts again.
    """

    def __init__(self, send: Callable[[bytes], Any], ready: Callable[[], bool],
                 restart: Callable[[], list[bytes]], max_behind: int) -> None:
        self.send = send
        self.ready = ready
        self.restart = restart
        self.max_behind = max_behind
        self.queue: deque[tuple[bytes, bool]] = deque()
        self._live = 0
        self._wake = asyncio.Event()
        self.frames_sent = 0
        self.restarts = 0
        """Times the follower fell ``max_behind`` frames behind and started again."""
        self.task: asyncio.Task[None] | None = None

    @property
    def behind(self) -> int:
        """Frames queued since the follower (re)started and not yet taken (at most
        ``max_behind``)."""
        return self._live

    def start_from(self, frames: list[bytes]) -> None:
        self.queue = deque((f, False) for f in frames)
        self._live = 0
        self._wake.set()

    def put(self, frame: bytes) -> None:
        if self._live >= self.max_behind:  # not reading: start again from the snapshot
            self.restarts += 1
            self.start_from(self.restart())
            return
        self.queue.append((frame, True))
        self._live += 1
        self._wake.set()

    async def run(self) -> None:
        for _ in range(200):  # viser's own first messages (its replay, the Follow box) first
            if self.ready():
                break
            await asyncio.sleep(0.01)
        while True:
            while not self.queue:
                self._wake.clear()
                await self._wake.wait()
            frame, live = self.queue.popleft()
            if live:
                self._live -= 1
            await self.send(frame)
            self.frames_sent += 1


class Feed:
    """The lecture on one server: its last snapshot and the deltas since, its followers here,
    and the link to the hub when the server is one of several workers. Every method runs on
    viser's event loop.

    Args:
        loop: viser's event loop.
        max_behind: Most frames a follower may have queued (see :class:`Follower`).
        on_total: Called with the followers on every worker together when that changes.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, max_behind: int = 60,
                 on_total: Callable[[int], None] = lambda total: None) -> None:
        self.loop = loop
        self.max_behind = max_behind
        self.on_total = on_total
        self.epoch = -1
        self.seq = -1
        self.snapshot: bytes | None = None
        self.deltas: list[bytes] = []
        self.state: bytes | None = None
        """The lecture's configuration and iteration (JSON), for a student who stops
        following."""
        self.followers: dict[int, Follower] = {}
        self.total = 0
        self.publisher: Publisher | None = None
        """The lecturer's tab when it is on this server."""
        self.on_new_epoch: Callable[[list[int]], None] = lambda client_ids: None
        """Called with the followers that followed another lecturer tab (their pages reload)."""
        self._link: asyncio.StreamWriter | None = None
        self._asked = False

    # -- frames ---------------------------------------------------------------------------------

    def receive(self, kind: bytes, epoch: int, seq: int, payload: bytes) -> None:
        """A frame of the lecture, from this server's publisher or the hub."""
        if kind == STATE:
            self.state = payload
        elif kind == SNAPSHOT:
            if epoch != self.epoch and self.epoch != -1:  # another lecturer tab
                gone = list(self.followers)
                for client_id in gone:
                    self.unfollow(client_id)
                if gone:
                    self.on_new_epoch(gone)
            started = epoch != self.epoch or self.snapshot is None
            self.epoch, self.seq, self.snapshot, self.deltas = epoch, seq, payload, []
            self._asked = False
            if started:
                for follower in self.followers.values():
                    follower.start_from([payload])
        elif kind == DELTA:
            if epoch != self.epoch or seq != self.seq + 1 or self.snapshot is None:
                self.ask()  # a frame missed: wait for the next snapshot
                return
            self.seq = seq
            self.deltas.append(payload)
            for follower in self.followers.values():
                follower.put(payload)

    def frames(self) -> list[bytes]:
        """What a follower starts from: the snapshot and the deltas since."""
        return [] if self.snapshot is None else [self.snapshot, *self.deltas]

    def ask(self) -> None:
        """Ask the lecturer's worker for a snapshot (once until one arrives)."""
        if self._asked:
            return
        self._asked = True
        if self.publisher is not None:
            self.publisher.snapshot_soon()
        elif self._link is not None:
            self._link.write(pack(ASK, 0, 0))

    # -- followers ------------------------------------------------------------------------------

    def follow(self, client_id: int, send: Callable[[bytes], Any],
               ready: Callable[[], bool]) -> Follower:
        follower = Follower(send, ready, self.frames, self.max_behind)
        self.followers[client_id] = follower
        follower.start_from(self.frames())
        if self.snapshot is None:
            self.ask()
        follower.task = self.loop.create_task(self._run(client_id, follower))
        self._counted()
        return follower

    async def _run(self, client_id: int, follower: Follower) -> None:
        with contextlib.suppress(Exception):  # the tab closed: the connection's own end
            await follower.run()
        if self.followers.get(client_id) is follower:
            self.unfollow(client_id)

    def unfollow(self, client_id: int) -> None:
        follower = self.followers.pop(client_id, None)
        if follower is None:
            return
        if follower.task is not None and not follower.task.done():
            follower.task.cancel()
        self._counted()

    def _counted(self) -> None:
        if self._link is not None:
            self._link.write(pack(COUNT, 0, 0, str(len(self.followers)).encode()))
        else:
            self._total(len(self.followers))

    def _total(self, total: int) -> None:
        if total != self.total:
            self.total = total
            self.on_total(total)

    # -- the hub --------------------------------------------------------------------------------

    def publish(self, kind: bytes, epoch: int, seq: int, payload: bytes) -> None:
        """A frame of this server's publisher: to its followers here and to the hub."""
        self.receive(kind, epoch, seq, payload)
        if self._link is not None:
            self._link.write(pack(kind, epoch, seq, payload))

    async def link(self, port: int) -> None:
        """Stay linked to the hub on ``port`` (the listening process) until it closes."""
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        self._link = writer
        writer.write(pack(ASK, 0, 0))  # a lecture may be on already
        self._counted()
        while (frame := await read_frame(reader)) is not None:
            kind, epoch, seq, payload = frame
            if kind == ASK:
                if self.publisher is not None:
                    self.publisher.snapshot_soon()
            elif kind == TOTAL:
                self._total(int(payload.decode()))
            elif self.publisher is None or self.publisher.epoch != epoch:
                self.receive(kind, epoch, seq, payload)
        self._link = None


class Publisher:
    """The lecturer's tab as the lecture's frames: taps the tab's viser connection.

    Args:
        connection: The lecturer tab's viser connection
            (:func:`~somik.app.viser_bridge.connection`).
        feed: Where the frames go.
        state: The lecture's configuration and iteration as JSON bytes (asked at most every
            ``state_s`` seconds).
        state_s: Least time between two state frames, s.
    """

    def __init__(self, connection: Any, feed: Feed, state: Callable[[], bytes],
                 state_s: float = 0.5) -> None:
        self.connection = connection
        self.feed = feed
        self.state = state
        self.state_s = state_s
        self.epoch = time.time_ns() // 1_000_000 & 0xFFFFFFFF  # ms: later tabs, larger
        self.seq = 0
        self._lock = threading.Lock()
        self._kept = AsyncMessageBuffer(feed.loop, persistent_messages=True)
        """The lecture as it stands, each message superseded by a later one dropped (viser's
        own rules for its broadcast buffer; held in an atomic block: it wakes no sender)."""
        self._kept.atomic_start()
        self._pending: list[Any] = []
        self._scheduled = False
        self._delta_bytes = 0
        self._snapshot_bytes = 0
        self._state_at = -1e9
        self._state: bytes | None = None
        self._state_later = False
        self._zstd = zstandard.ZstdCompressor(level=1)
        self.frames = 0
        """Frames encoded (each once, whatever the number of followers)."""
        self.closed = False
        self._queue = connection.queue_message
        connection.queue_message = self._tapped
        connection.register_handler(viser_messages.GuiUpdateMessage, self._value_sent)
        connection.register_handler(viser_messages.TransformControlsUpdateMessage, self._dragged)
        feed.publisher = self
        feed.loop.call_soon_threadsafe(self.snapshot_soon)

    def _tapped(self, message: Any) -> None:
        self._queue(message)
        self.take(message)

    def _value_sent(self, _: int, message: viser_messages.GuiUpdateMessage) -> None:
        self.take(viser_messages.GuiUpdateMessage(message.uuid, dict(message.updates)))

    def _dragged(self, _: int, message: viser_messages.TransformControlsUpdateMessage) -> None:
        self.take(viser_messages.SetPositionMessage(message.name, tuple(message.position)))
        self.take(viser_messages.SetOrientationMessage(message.name, tuple(message.wxyz)))

    def take(self, message: Any) -> None:
        """Keep what a follower is sent of ``message`` (any thread); sent with the frame."""
        out = read_only(message)
        if out is None or self.closed:
            return
        with self._lock:
            self._kept.push(out)
            self._pending.append(out)
            if self._scheduled:
                return
            self._scheduled = True
        with contextlib.suppress(RuntimeError):  # the loop closed: the server stopped
            self.feed.loop.call_soon_threadsafe(self._flush)

    def _flush(self) -> None:
        """Encode what the lecturer's tab was sent since the last frame, once the tab's atomic
        update (a whole frame) is complete."""
        if self.connection.get_message_buffer().atomic_counter > 0:
            self.feed.loop.call_later(0.001, self._flush)
            return
        with self._lock:
            self._scheduled = False
            messages, self._pending = self._pending, []
            if not messages or self.closed:
                return
            self.seq += 1
            data = encode(messages, self._zstd)
            seq = self.seq
        self.frames += 1
        self.feed.publish(DELTA, self.epoch, seq, data)
        self._delta_bytes += len(data)
        if self._delta_bytes > max(2 * self._snapshot_bytes, 1 << 20):
            self.snapshot_soon()  # a joining follower's catch-up stays short
        self._publish_state()

    def _publish_state(self) -> None:
        """A state frame if the lecture's configuration or iteration changed, at most every
        ``state_s`` (the last change of a burst is published ``state_s`` after it)."""
        now = time.perf_counter()
        wait = self._state_at + self.state_s - now
        if wait > 0:
            if not self._state_later:
                self._state_later = True
                self.feed.loop.call_later(wait, self._state_due)
            return
        self._state_at = now
        state = self.state()
        if state != self._state and not self.closed:
            self._state = state
            self.feed.publish(STATE, self.epoch, self.seq, state)

    def _state_due(self) -> None:
        self._state_later = False
        self._publish_state()

    def snapshot_soon(self) -> None:
        """Encode the whole lecture as a snapshot (on the loop)."""
        if self.closed:
            return
        with self._lock:
            pending, self._pending = self._pending, []
            if pending:
                self.seq += 1  # what was pending is in the snapshot
            buffer = self._kept
            with buffer.buffer_lock:
                messages = [buffer.message_from_id[i] for i in sorted(buffer.message_from_id)]
            data = encode(messages, self._zstd)
            seq = self.seq
        self._delta_bytes, self._snapshot_bytes = 0, len(data)
        self.feed.publish(SNAPSHOT, self.epoch, seq, data)
        self._state = self.state()
        self.feed.publish(STATE, self.epoch, seq, self._state)

    def close(self) -> None:
        """Stop tapping the tab (it closed, or another took over the lecture)."""
        self.closed = True
        with contextlib.suppress(AttributeError):
            del self.connection.queue_message  # the class's own method again
        if self.feed.publisher is self:
            self.feed.publisher = None
