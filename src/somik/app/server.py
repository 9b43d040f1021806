"""The somik server: one viser server, one :class:`~somik.app.session.Session` per browser tab.

``serve`` blocks until interrupted; :class:`App` is the same server as an object that tests and
benchmarks start on port 0 and stop again.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

from somik.config import MAX_CONFIG_BYTES, SomikConfig
from somik.errors import ConfigError, one_line

from .address import announce, check_host, check_port, shown_url
from .budget import FrameBudget
from .lecture import Lecture, LectureSettings
from .lecture_hub import lecture_links, new_secret, print_links
from .logs import LoggerFilter
from .options import StreamOptions
from .place import Place
from .session import Session
from .shared import SharedArm
from .viser_bridge import (
    connection,
    input_handle,
    messages,
    server_interface,
    show_value,
    upload_states,
    wrap_dispatch,
)
from .warmup import WarmUp
from .widgets import wrong_kind


@dataclass(frozen=True)
class UploadLimits:
    """Bytes of unfinished uploads the server holds in memory (viser keeps every part of an
    upload until as many parts as the client declared have arrived). An upload counts with the
    larger of its declared size and the bytes it has sent."""

    per_upload: int = MAX_CONFIG_BYTES
    """Most bytes of one upload (the largest config read)."""
    per_tab: int = 2 * MAX_CONFIG_BYTES
    """Most bytes of a tab's unfinished uploads together (two configs at once)."""
    per_server: int = 16 * MAX_CONFIG_BYTES
    """Most bytes of every tab's unfinished uploads together."""


class RateLimit:
    """At most one event per key every ``interval_s`` seconds; the others are counted.

    Args:
        interval_s: Least time between two events of one key let through, s.
    """

    def __init__(self, interval_s: float = 1.0) -> None:
        self.interval_s = interval_s
        self._lock = threading.Lock()
        self._last: dict[object, float] = {}
        self._dropped: dict[object, int] = {}

    def allow(self, key: object) -> tuple[bool, int]:
        """Whether an event of ``key`` goes through now, and how many of its events were held
        back since the last one that went through."""
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(key, -math.inf) < self.interval_s:
                self._dropped[key] = self._dropped.get(key, 0) + 1
                return False, 0
            self._last[key] = now
            return True, self._dropped.pop(key, 0)

    def forget(self, key: object) -> None:
        with self._lock:
            self._last.pop(key, None)
            self._dropped.pop(key, None)


class UploadGuard:
    """Holds every tab's unfinished uploads within :class:`UploadLimits`: an upload that would
    go beyond them is dropped (its parts are no longer kept) and its tab told so."""

    def __init__(self, limits: UploadLimits) -> None:
        self.limits = limits
        self._lock = threading.Lock()
        self._tabs: dict[int, dict[str, Any]] = {}

    @staticmethod
    def _held(states: dict[str, Any]) -> int:
        return sum(max(s["total_bytes"], s["transferred_bytes"]) for s in list(states.values()))

    def held(self, client_id: int | None = None) -> int:
        """Bytes of unfinished uploads held for tab ``client_id`` (or all tabs)."""
        with self._lock:
            tabs = [self._tabs[client_id]] if client_id in self._tabs else (
                [] if client_id is not None else list(self._tabs.values()))
        return sum(self._held(states) for states in tabs)

    def watch(self, client: viser.ClientHandle, notify: Callable[[str, str], None]) -> None:
        """Check each upload message of ``client``'s tab (after viser's own handler has stored
        it); ``notify(title, body)`` tells the tab of a refusal."""
        states = upload_states(client.gui)
        cid = client.client_id
        with self._lock:
            self._tabs[cid] = states
        limits = self.limits

        def refuse(transfer: str, body: str) -> None:
            states.pop(transfer, None)
            notify("Upload refused", body)

        def check(_: int, message: Any) -> None:
            state = states.get(message.transfer_uuid)
            if state is None:
                return
            size = max(state["total_bytes"], state["transferred_bytes"])
            name = one_line(repr(state["filename"]))
            if size > limits.per_upload or state["part_count"] > limits.per_upload:
                refuse(message.transfer_uuid, f"{name} is {size} bytes; at most "
                       f"{limits.per_upload} are read")
            elif isinstance(message, messages.FileTransferStartUpload):
                tab = self._held(states)
                if tab > limits.per_tab:
                    refuse(message.transfer_uuid, f"{name}: this tab's unfinished uploads would "
                           f"hold {tab} bytes; at most {limits.per_tab} (wait for the others)")
                elif (total := self.held()) > limits.per_server:
                    refuse(message.transfer_uuid, f"{name}: the server holds {total} bytes of "
                           f"unfinished uploads; at most {limits.per_server} (try again soon)")

        tab = connection(client)
        tab.register_handler(messages.FileTransferStartUpload, check)
        tab.register_handler(messages.FileTransferPart, check)

    def forget(self, client_id: int) -> None:
        """The tab left (viser drops its uploads)."""
        with self._lock:
            self._tabs.pop(client_id, None)


class RejectLog(LoggerFilter):
    """The server's log of what tabs send that cannot be used: one line per rejected message
    (a frame that is not a viser message, a widget value of the wrong type), at most one a
    second per kind of failure, with the count of those held back; never a traceback.

    It filters the records of the websockets server (a frame it cannot decode ends that
    connection) and :meth:`rejected` logs a message a handler failed on.
    """

    LOGGERS = ("websockets.server", "asyncio")

    def __init__(self) -> None:
        super().__init__()
        self.limit = RateLimit(1.0)
        self.log = logging.getLogger("somik.server")
        self.lines = 0
        """Lines let through (for tests and the bench)."""

    def _line(self, what: str, exc: BaseException) -> str | None:
        allowed, held = self.limit.allow((what, type(exc).__name__))
        if not allowed:
            return None
        self.lines += 1
        more = f" ({held} more like it not shown)" if held else ""
        return one_line(f"somik: rejected {what}: {type(exc).__name__}: {exc}") + more

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if exc is None:
            return True
        line = self._line("a websocket message", exc)
        if line is None:
            return False
        record.msg, record.args, record.exc_info, record.exc_text = line, None, None, None
        return True

    def rejected(self, what: str, exc: BaseException) -> None:
        line = self._line(what, exc)
        if line is not None:
            self.log.warning(line)


def malformed(message: Any, widgets: Any = None) -> str | None:
    """What is wrong with a message whose fields viser would store without checking them (it
    only warns) or convert to anything, if anything: a transform control's position must be 3
    finite numbers and its orientation 4 (a handle stored at 2 numbers fails every later update
    of it); a value for one of ``widgets``' (a tab's ``client.gui``) inputs must be of its
    kind (:func:`~somik.app.widgets.wrong_kind`: viser makes a checkbox sent 5 or "no" true)."""
    kind = type(message).__name__
    if kind == "GuiUpdateMessage" and widgets is not None:
        handle = input_handle(widgets, message.uuid)
        updates = message.updates
        if handle is None or not isinstance(updates, dict) or "value" not in updates:
            return None
        return wrong_kind(handle.value, updates["value"])
    if kind != "TransformControlsUpdateMessage":
        return None
    for name, size in (("position", 3), ("wxyz", 4)):
        value = getattr(message, name, None)
        ok = isinstance(value, tuple | list) and len(value) == size and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value)
        if not ok:
            return f"a handle {name} must be {size} finite numbers, got {value!r}"
    return None


def guard_handlers(
    interface: Any, on_error: Callable[[int, Any, Exception], None], report: bool = True,
    widgets: Any = None,
) -> None:
    """Make viser's dispatch of the messages a tab sends on ``interface`` (the server's or one
    tab's, whose inputs are ``widgets``) refuse a :func:`malformed` message before any handler
    stores it, and call ``on_error(client_id, message, exc)`` for it or where a handler raises,
    instead of leaving the exception to asyncio (which prints a traceback per message). Every
    message reaches both the server's interface and its tab's: only one of them (``report``)
    reports a malformed one."""
    def wrap(dispatch: Any) -> Any:
        async def guarded(client_id: int, message: Any) -> None:
            problem = malformed(message, widgets)
            if problem is not None:
                if report:
                    on_error(client_id, message, ValueError(problem))
                return
            try:
                await dispatch(client_id, message)
            except Exception as exc:
                on_error(client_id, message, exc)

        return guarded

    wrap_dispatch(interface, wrap)


class App:
    """A running somik server.

    Args:
        config: The configuration every new session starts from (its ``[robot]`` is the arm).
        host: Address to bind; 127.0.0.1 unless the user names another.
        port: TCP port; 0 picks a free one (see :attr:`port`).
        verbose: Let viser print its connection log.
        options: How sessions stream (default :class:`~somik.app.session.StreamOptions`).
        uploads: Bounds of the unfinished uploads held (default :class:`UploadLimits`).
        place: Where its tabs run, shown in each (default: this host and port, no worker).
        lecture: Serve a lecture (``somik serve --lecture``: :mod:`somik.app.lecture`); None,
            every tab is a session of its own.

    Raises:
        UrdfError: the arm's URDF cannot be read.
        ConfigError: this machine cannot listen on ``host``, or ``port`` (not 0) is taken.
    """

    def __init__(
        self,
        config: SomikConfig,
        host: str = "127.0.0.1",
        port: int = 8080,
        verbose: bool = False,
        options: StreamOptions | None = None,
        uploads: UploadLimits | None = None,
        place: Place | None = None,
        lecture: LectureSettings | None = None,
    ) -> None:
        check_host(host)
        check_port(host, port)
        self.arm = SharedArm.load(config)
        self.options = options or StreamOptions()
        self.budget = FrameBudget(self.options.server_frames_per_s, self.options.frame_rate_hz,
                                  self.options.frames_at_once)
        """Frames/s shared by every streaming tab of this server."""
        self.uploads = UploadGuard(uploads or UploadLimits())
        self._lock = threading.Lock()
        self.sessions: dict[int, Session] = {}
        """Live sessions by viser client id."""
        self._quiet: dict[int, contextlib.ExitStack] = {}
        self.server = viser.ViserServer(host=host, port=port, label="somik", verbose=verbose)
        if port != 0 and self.server.get_port() != port:  # taken between the check and now
            self.server.stop()
            raise ConfigError(f"port {port} on {host} is in use; give another --port, or "
                              "--port 0 for any free one")
        self.server.scene.set_up_direction("+z")
        # 1.36 m from the arm's workspace in front of the arm plane, aimed a little right of it
        # so that the arm, lattice and path fill the part of the window the GUI panel leaves
        # (another arm: the same view scaled by its reach over the paper's arm's, 0.97 m)
        scale = self.arm.setup.scale
        self.server.initial_camera.position = tuple(scale * v for v in (0.99, -1.08, 0.93))
        self.server.initial_camera.look_at = tuple(scale * v for v in (0.38, 0.07, 0.55))
        self.rejects = RejectLog()
        self.rejects.install()
        guard_handlers(server_interface(self.server), self._rejected, report=False)
        self.place = place or Place.of(host, self.port)
        """Where its tabs run (each tab shows it)."""
        self.warm_up = WarmUp(self.arm)
        """The kernels compiling in the background (the URL is already served)."""
        self.lecture = None if lecture is None else Lecture(self.server, lecture,
                                                            self._new_session)
        """The lecture this server takes part in (``somik serve --lecture``), if any."""
        # last: a tab connecting meanwhile (the page is served already) gets its session once
        # everything above exists (viser calls a handler added late for the tabs connected)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    @property
    def port(self) -> int:
        """The port actually bound."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        return shown_url(self.server.get_host(), self.port)

    def _connect(self, client: viser.ClientHandle) -> None:
        guard_handlers(connection(client), self._rejected, widgets=client.gui)
        self.uploads.watch(client, lambda title, body: self._notify(client, title, body))
        quiet = contextlib.ExitStack()  # see _close
        quiet.enter_context(connection(client).get_message_buffer()
                            .sanctioned_dead_writes())
        try:
            session = (self._new_session(client) if self.lecture is None
                       else self.lecture.connect(client))
        except Exception as exc:  # a bug: say so in the tab instead of leaving it blank
            quiet.close()
            traceback.print_exc()
            client.add_notification(
                "somik could not start this session", f"{type(exc).__name__}: {exc}", color="red"
            )
            return
        if session is None:  # a follower of the lecture: no session of its own
            quiet.close()
            return
        with self._lock:
            self.sessions[client.client_id] = session
            self._quiet[client.client_id] = quiet

    @staticmethod
    def _close(session: Session, quiet: contextlib.ExitStack) -> None:
        """Close the session of a tab that has gone. A frame under way as the tab closed writes
        the rest of itself to the closed connection (its session learns that the tab went only
        after it): viser warns of such a write ("Queued ... on a closed connection", once a
        tab), and ``quiet``, held since the tab connected, lets it through without a warning
        until the session's threads have ended (a write after that would be a leak: it warns).
        """
        try:
            session.close()
        finally:
            quiet.close()

    def _new_session(self, client: viser.ClientHandle) -> Session:
        # the tab receives the session's widgets once all of them handle events (a click
        # sent the moment its button arrived could reach the session before it was built)
        with client.atomic():
            session = Session(client, self.arm, self.options, self.budget)
            self.place.show(client)
            return session

    def _rejected(self, client_id: int, message: Any, exc: Exception) -> None:
        """A handler failed on a message from tab ``client_id``: one line in the log; a widget
        value is also refused in the tab (the widget keeps its last valid value)."""
        kind = type(message).__name__
        self.rejects.rejected(f"a {kind} from tab {client_id}", exc)
        with self._lock:
            session = self.sessions.get(client_id)
        reason = str(exc) or type(exc).__name__
        if session is not None and kind == "TransformControlsUpdateMessage":
            session.notify("Path: not accepted", reason, error=True)
        uuid = getattr(message, "uuid", None)
        if session is None or kind != "GuiUpdateMessage" or uuid is None:
            return
        handle = input_handle(session.client.gui, uuid)
        label = getattr(handle, "label", None) or "a widget"
        session.notify(f"{label}: not accepted", f"the value sent cannot be read: {reason}",
                       error=True)
        if handle is not None:  # the tab shows the value kept
            show_value(session.client, uuid, handle)

    def _notify(self, client: viser.ClientHandle, title: str, body: str) -> None:
        """An error notification in ``client``'s tab, through its session if it has one."""
        with self._lock:
            session = self.sessions.get(client.client_id)
        if session is not None:
            session.notify(title, body, error=True)
        else:
            client.add_notification(title, body, color="red")

    async def _disconnect(self, client: viser.ClientHandle) -> None:
        # On the event loop, at once: the session stops drawing before its next frame, then
        # its threads are joined off the loop.
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
            quiet = self._quiet.pop(client.client_id, contextlib.ExitStack())
        self.uploads.forget(client.client_id)
        if self.lecture is not None:
            self.lecture.disconnect(client.client_id)
        if session is not None:
            session.closed = True
            threading.Thread(target=self._close, args=(session, quiet), name="somik-close",
                             daemon=True).start()

    def wait_for_session(self, client_id: int | None = None, timeout: float = 10.0) -> Session:
        """The session of ``client_id`` (or the newest one) once it exists."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if client_id is None and self.sessions:
                    return self.sessions[max(self.sessions)]
                if client_id in self.sessions:
                    return self.sessions[client_id]
            time.sleep(0.01)
        raise TimeoutError(f"no session for client {client_id} within {timeout} s")

    def stop(self) -> None:
        """Close every session and stop the server."""
        with self._lock:
            closing = [(self.sessions[k], self._quiet.pop(k)) for k in self.sessions]
            self.sessions.clear()
        for session, quiet in closing:
            self._close(session, quiet)
        self.server.stop()
        self.rejects.remove()
        if self.lecture is not None:
            self.lecture.close()


def serve_here(config: SomikConfig, host: str = "127.0.0.1", port: int = 8080,
               lecture: bool = False) -> None:
    """The browser app in this process, every session in it, until interrupted (Ctrl-C)
    (``somik serve --workers 1``; :func:`somik.app.processes.serve` decides); with
    ``lecture``, a lecture (its two links printed)."""
    secret = new_secret() if lecture else None
    app = App(config, host=host, port=port, verbose=False,
              lecture=None if secret is None else LectureSettings(secret))
    announce(app.url, host, "one process; ")
    if secret is not None:
        print_links(*lecture_links(app.url, secret))
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
