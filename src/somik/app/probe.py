"""A headless viser client: connects to a somik server over a real websocket, like a browser tab.

It decodes what the server streams (viser's wire format: zstd-compressed msgpack followed by the
raw array buffers), remembers the GUI widgets by label and counts the updates of each scene node,
and it can press buttons and drag transform controls by sending the messages a browser sends.
The tests of many sessions and the serving benchmark use it; it has no timing logic of its own
beyond timestamps.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np
import viser
import zstandard
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from .viser_bridge import messages

if TYPE_CHECKING:
    from somik.app.server import App
    from somik.app.session import Session


def decode_frame(data: bytes) -> list[dict[str, Any]]:
    """The messages of one websocket frame from the server, each array in them decoded as a
    flat numpy array of its dtype (viser sends the shape only in the meaning of the field:
    a point cloud's ``points`` is (N, 3))."""
    inner_size = int.from_bytes(data[0:8], "little")
    compressed_size = int.from_bytes(data[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        data[16 : 16 + compressed_size], max_output_size=inner_size
    )
    payload = msgspec.msgpack.decode(inner)
    buffers, offset = [], 16 + compressed_size
    for nbytes in payload.get("binaryBufferLengths", ()):  # each 8-byte aligned
        offset += (8 - offset % 8) % 8
        buffers.append(memoryview(data)[offset : offset + nbytes])
        offset += nbytes
    return [_with_arrays(m, buffers) for m in payload["messages"]]


def count_names(data: bytes, names: tuple[bytes, ...]) -> list[int]:
    """How many times each of ``names`` (each under 32 bytes) is written as a msgpack string in
    one websocket frame from the server, without decoding it (decompressed only): a scene
    node's messages carry its name once, so these are the messages about each node."""
    inner_size = int.from_bytes(data[0:8], "little")
    compressed_size = int.from_bytes(data[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        data[16 : 16 + compressed_size], max_output_size=inner_size
    )
    # msgpack writes a short string as its length in one byte (0xa0 | n), then its bytes
    return [inner.count(bytes([0xA0 | len(name)]) + name) for name in names]


def _with_arrays(value: Any, buffers: list[memoryview]) -> Any:
    """``value`` with viser's binary placeholders (``{"__binary_index": i, "dtype": d}``)
    replaced by the arrays they stand for."""
    if isinstance(value, dict):
        if "__binary_index" in value:
            return np.frombuffer(buffers[value["__binary_index"]], dtype=np.dtype(value["dtype"]))
        return {k: _with_arrays(v, buffers) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_with_arrays(v, buffers) for v in value)
    return value


def wait_until(predicate: Callable[[], bool], timeout: float = 30.0) -> bool:
    """Poll ``predicate`` every 5 ms until it is true (True) or ``timeout`` seconds have passed
    (its last value): how the tests and benchmarks wait for what a tab receives."""
    deadline = time.perf_counter() + timeout
    while time.perf_counter() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()

class Probe:
    """A websocket client of a somik (viser) server at ``url`` (``ws://host:port``).

    Attributes:
        elements: GUI elements seen, uuid -> their creation message, ``props`` kept up to date.
        widgets: the elements with a ``label`` (inputs and buttons).
        node_updates: scene node name -> times (``time.perf_counter()``) a message about it
            arrived (creation and every property update).
        gui_updates: widget uuid -> ``(time, updates)`` of each update of it that arrived.
        notifications: titles and bodies of the notifications shown.
        node_visible: scene node name -> the visibility the server last set for it.
        node_props: scene node name -> its properties as last sent (arrays flat, see
            :func:`decode_frame`).
    """

    def __init__(self, url: str, timeout: float = 10.0, source: str | None = None) -> None:
        """``source``: the local address to connect from (e.g. 127.0.3.1: another client of a
        proxy that tells clients apart by address); any when None."""
        where = {} if source is None else {"source_address": (source, 0)}
        self._ws = connect(
            url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=timeout,
            **where,
        )
        self._lock = threading.Lock()
        self.elements: dict[str, dict[str, Any]] = {}
        self.widgets: dict[str, dict[str, Any]] = {}
        self.node_updates: dict[str, list[float]] = defaultdict(list)
        self.node_owner: dict[str, str] = {}
        self.node_visible: dict[str, bool] = {}
        self.node_props: dict[str, dict[str, Any]] = {}
        self.gui_updates: dict[str, list[tuple[float, dict[str, Any]]]] = defaultdict(list)
        self.notifications: list[tuple[str, str]] = []
        self.bytes_received = 0
        self.closed = False
        self._counted: tuple[bytes, ...] = ()
        self._thread = threading.Thread(target=self._read, name="somik-probe", daemon=True)
        self._thread.start()
        self.send_camera()  # viser counts a client as connected from its first camera message

    def send_camera(self, image_width: int = 1280, image_height: int = 720) -> None:
        """Report a camera as a browser does (on connecting, moving or resizing its view):
        a view of ``image_width`` x ``image_height`` px."""

        self.send(
            messages.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0), position=(2.0, -2.0, 1.5), fov=1.0, near=0.01,
                far=100.0, image_height=image_height, image_width=image_width,
                look_at=(0.0, 0.0, 0.5), up_direction=(0.0, 0.0, 1.0),
            )
        )

    def _read(self) -> None:
        try:
            for data in self._ws:
                now = time.perf_counter()
                assert isinstance(data, bytes)
                with self._lock:
                    self.bytes_received += len(data)
                    if self._counted:
                        self._count_raw(data, now)
                        continue
                    for m in decode_frame(data):
                        self._note(m, now)
        except ConnectionClosed:
            pass
        finally:
            self.closed = True

    def _note(self, m: dict[str, Any], now: float) -> None:
        kind = m.get("type", "")
        if kind.startswith("Gui") and "uuid" in m:
            if isinstance(m.get("props"), dict):
                self.elements[m["uuid"]] = m
                if "label" in m["props"]:
                    self.widgets[m["uuid"]] = m
            elif kind == "GuiUpdateMessage":
                self.gui_updates[m["uuid"]].append((now, m.get("updates", {})))
                element = self.elements.get(m["uuid"])
                if element is not None:
                    element["props"].update(m.get("updates", {}))
        elif kind == "NotificationShowMessage":
            props = m.get("props", {})
            self.notifications.append((props.get("title", ""), props.get("body", "")))
        elif "name" in m:
            self.node_updates[m["name"]].append(now)
            if isinstance(m.get("props"), dict):
                self.node_props[m["name"]] = dict(m["props"])
            elif kind == "SceneNodeUpdateMessage":
                self.node_props.setdefault(m["name"], {}).update(m.get("updates", {}))
            if kind == "TransformControlsMessage":
                self.node_owner[m["name"]] = m.get("owner", "")
            elif kind == "SetSceneNodeVisibilityMessage":
                self.node_visible[m["name"]] = bool(m["visible"])

    def count_only(self, *names: str) -> None:
        """From now on only count the messages about the scene nodes ``names`` (their times in
        ``node_updates``), without decoding them: each frame decompressed and its names
        searched for, a fraction of a full decode (a load generator's tabs)."""
        with self._lock:
            self._counted = tuple(name.encode() for name in names)

    def _count_raw(self, data: bytes, now: float) -> None:
        for name, hits in zip(self._counted, count_names(data, self._counted), strict=True):
            self.node_updates[name.decode()].extend([now] * hits)

    def uuid(self, label: str, timeout: float = 10.0) -> str:
        """The uuid of the (first) widget whose label is ``label`` (waits for it to arrive)."""
        deadline = time.perf_counter() + timeout
        while True:
            with self._lock:
                for uuid, m in self.widgets.items():
                    if m["props"].get("label") == label:
                        return uuid
            if time.perf_counter() > deadline:
                raise KeyError(f"no widget labelled {label!r} within {timeout} s")
            time.sleep(0.005)

    def element(self, test: Callable[[dict[str, Any]], bool], timeout: float = 10.0) -> str:
        """The uuid of the first GUI element whose current ``props`` pass ``test``."""
        deadline = time.perf_counter() + timeout
        while True:
            with self._lock:
                for uuid, m in self.elements.items():
                    if test(m["props"]):
                        return uuid
            if time.perf_counter() > deadline:
                raise KeyError(f"no GUI element matched within {timeout} s")
            time.sleep(0.005)

    def send(self, message: Any) -> None:
        """Send a client -> server message."""
        self._ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def click(self, label: str, timeout: float = 10.0) -> float:
        """Press the button ``label`` (waiting up to ``timeout`` s for it to arrive); returns
        the time it was sent (perf_counter)."""

        uuid = self.uuid(label, timeout)
        t = time.perf_counter()
        self.send(messages.GuiUpdateMessage(uuid, {"value": True}))
        return t

    def set_value(self, label: str, value: Any) -> float:
        """Type ``value`` into the widget ``label``; returns the time it was sent."""

        uuid = self.uuid(label)
        t = time.perf_counter()
        self.send(messages.GuiUpdateMessage(uuid, {"value": value}))
        return t

    def upload(
        self, label: str, filename: str, content: bytes, part_bytes: int = 512 * 1024
    ) -> None:
        """Upload ``content`` as the file ``filename`` through the upload button ``label``."""
        import uuid as uuid_module


        source = self.uuid(label)
        transfer = str(uuid_module.uuid4())
        parts = [content[i : i + part_bytes] for i in range(0, len(content), part_bytes)]
        self.send(
            messages.FileTransferStartUpload(
                source, transfer, filename, "text/plain", len(parts), len(content)
            )
        )
        for i, part in enumerate(parts):
            self.send(messages.FileTransferPart(source, transfer, i, part))

    def drag(
        self, name: str, position: tuple[float, float, float],
        wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
    ) -> float:
        """Move the transform control ``name`` to ``position``, turned to ``wxyz`` (a
        quaternion, scalar first); returns the time it was sent."""

        t = time.perf_counter()
        self.send(
            messages.TransformControlsUpdateMessage(
                name, tuple(map(float, wxyz)), tuple(map(float, position)),
                owner=self.node_owner.get(name, ""),
            )
        )
        return t

    def release(self, name: str) -> float:
        """End a drag of the transform control ``name``; returns the time it was sent."""

        t = time.perf_counter()
        self.send(messages.TransformControlsDragEndMessage(
            name, owner=self.node_owner.get(name, "")))
        return t

    def count(self, name: str, since: float = 0.0) -> int:
        """Messages about the scene node ``name`` received after ``since``."""
        with self._lock:
            return sum(1 for t in self.node_updates.get(name, ()) if t > since)

    def props(self, name: str) -> dict[str, Any]:
        """The properties of scene node ``name`` as the tab has them now (empty if none)."""
        with self._lock:
            return dict(self.node_props.get(name, {}))

    def first_after(self, name: str, since: float) -> float | None:
        """Arrival time of the first message about ``name`` after ``since``."""
        with self._lock:
            return next((t for t in self.node_updates.get(name, ()) if t > since), None)

    def first_update(
        self, uuid: str, since: float, test: Callable[[dict[str, Any]], bool]
    ) -> float | None:
        """Arrival time of the first update of widget ``uuid`` after ``since`` passing ``test``."""
        with self._lock:
            updates = list(self.gui_updates.get(uuid, ()))
        return next((t for t, u in updates if t > since and test(u)), None)

    def wait_for(self, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Poll ``predicate`` until true (True) or ``timeout`` seconds pass (False)."""
        return wait_until(predicate, timeout)

    def close(self) -> None:
        """Close the websocket (the server sees the tab close)."""
        self._ws.close()
        self._thread.join(timeout=5.0)


def start_learning(probe: Probe, iterations_per_frame: int = 10, timeout: float = 60.0) -> float:
    """As a student would: untick Lesson pace, set Iterations per frame and press Learn, once
    the tab's session is built (its first path length shown: a widget's handler is registered
    only after the widget has been sent, so an earlier click could be lost). Returns the time
    Learn was sent."""
    probe.element(lambda props: props.get("_markdown", "").startswith("Length **"), timeout)
    probe.set_value("Lesson pace", False)
    probe.set_value("Iterations per frame", float(iterations_per_frame))
    return probe.click("Learn")


def open_tab(app: App, ready: str | None = "Learn", timeout: float = 60.0) -> tuple[Probe, Session]:
    """Open a tab on ``app``: a :class:`Probe` and the server's new session for it, once the
    session exists and (unless ``ready`` is None) the widget labelled ``ready`` has arrived.
    Raises TimeoutError if the session does not appear within ``timeout`` seconds."""
    before = set(app.sessions)
    probe = Probe(f"ws://127.0.0.1:{app.port}")
    if not probe.wait_for(lambda: bool(set(app.sessions) - before), timeout):
        probe.close()
        raise TimeoutError(f"no session appeared for a new tab within {timeout} s")
    session = app.sessions[max(set(app.sessions) - before)]
    if ready is not None:
        probe.uuid(ready, timeout)
    return probe, session
