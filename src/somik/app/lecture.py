"""``somik serve --lecture``: the lecturer's tab, the class's tabs that follow it, and a class
tab that stops following.

Which a tab is, is decided by the address its page connected its websocket to (viser's client
connects to the page's ``websocket`` parameter, else to the page's own address):

- ``/lecture/SECRET`` (the lecturer's link) with the server's secret, compared in constant
  time: the **lecturer**, a whole session whose frames are published to the followers
  (:class:`~somik.app.broadcast.Publisher`); its page says how many follow. A newer lecturer
  tab takes over from an older one. A wrong secret is refused with one notification, and the
  tab follows as a class tab would;
- ``/own``: a class tab that stopped following: a whole session of its own, started from the
  lecture's configuration and lattice (the same seed learned to the lecture's iteration), with
  a Follow checkbox to follow again;
- anything else (the class's link): a **follower**, with no session: its page is sent the
  lecture's frames as encoded once for every follower (:class:`~somik.app.broadcast.Feed`),
  read-only, and has only a Follow checkbox of its own. Unticking it (or ticking it in an own
  session) loads the page again on the other address, so each student's own session lands on
  any worker, as a tab of a server without ``--lecture`` does.

Without ``--lecture`` the server has no :class:`Lecture` and every tab is a session of its own.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

from somik.config import dumps_config
from somik.experiment import Changed, Experiment

from .broadcast import Feed, Publisher
from .lecture_hub import LECTURE_PATH, OWN_PATH
from .logs import LoggerFilter
from .session import Session
from .viser_bridge import broadcast_buffer, connection, run_javascript, socket, websocket_path

TO_OWN = ("(() => { const u = new URL(location.href); u.searchParams.set('websocket', "
          "(location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + "
          f"location.pathname.replace(/\\/$/, '') + '{OWN_PATH}'); "
          "location.href = u.toString(); })()")
"""Loads the page again as a class tab of its own (the websocket to ``/own``)."""
TO_CLASS = ("(() => { const u = new URL(location.href); u.searchParams.delete('websocket'); "
            "location.href = u.toString(); })()")
"""Loads the page again as a follower (the page's own address)."""
RELOAD = "location.reload()"

FOLLOW_HINT = ("Show the lecturer's screen live. Untick to learn and track on your own, from "
               "the lecture's configuration and lattice as they are now.")


@dataclass(frozen=True)
class LectureSettings:
    """How a server takes part in a lecture."""

    secret: str
    """The lecturer's secret (in the lecturer's link only)."""
    hub_port: int | None = None
    """The port of the hub in the listening process (None: this server holds the whole
    lecture: one process)."""


class SecretFilter(LoggerFilter):
    """Takes the lecturer's secret out of every record of the loggers that could hold it (the
    websockets server's debug log shows each request's path, the lecturer's with it)."""

    LOGGERS = ("websockets", "websockets.server", "websockets.protocol", "asyncio",
               "somik.server")

    def __init__(self, secret: str) -> None:
        super().__init__()
        self.secret = secret

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if self.secret in text:
            record.msg, record.args = text.replace(self.secret, "(the lecturer's secret)"), None
        return True


def role(path: str, secret: str) -> tuple[str, bool]:
    """Which tab a websocket ``path`` is (``lecturer``, ``own`` or ``class``) and whether it
    held a lecturer's secret that was refused."""
    if path.startswith(LECTURE_PATH):
        given = path[len(LECTURE_PATH):].rstrip("/").encode()
        if hmac.compare_digest(given, secret.encode()):
            return "lecturer", False
        return "class", True
    if path.rstrip("/").endswith(OWN_PATH):
        return "own", False
    return "class", False


def lecture_state(exp: Experiment) -> bytes:
    """The lecture's configuration and iteration as a student's own session starts from it."""
    engine = exp.engine
    return json.dumps({
        "toml": dumps_config(exp.config),
        "iteration": 0 if engine is None else int(engine.iteration),
        "read_out": exp.trajectory is not None,
    }).encode()


def adopt(exp: Experiment, state: bytes) -> Changed:
    """Make ``exp`` the lecture's: its configuration, and its lattice learned again from the
    same seed to the lecture's iteration (the same lattice), read out where the lecture's was."""
    lecture = json.loads(state)
    changed = exp.load_config("the lecture's configuration", lecture["toml"].encode())
    assert exp.engine is not None
    n = min(int(lecture["iteration"]), exp.engine.total)
    if n > 0:
        changed |= exp.learn() | exp.learn_slice(n)
        if lecture["read_out"] and not exp.engine.done:
            changed |= exp.pause()
    return changed


class Lecture:
    """The lecture of one server (see the module's docstring).

    Args:
        server: The server's viser server.
        settings: The secret and the hub.
        new_session: Makes a tab's whole session (the server's own way).
    """

    def __init__(self, server: viser.ViserServer, settings: LectureSettings,
                 new_session: Callable[[viser.ClientHandle], Session]) -> None:
        self.settings = settings
        self.new_session = new_session
        self.server = server
        self.loop: asyncio.AbstractEventLoop = server.get_event_loop()
        self.feed = Feed(self.loop, on_total=self._show_total)
        self.feed.on_new_epoch = self._reload
        self._lock = threading.Lock()
        self.lecturer: tuple[Session | None, Publisher, Any] | None = None
        """The lecturer's session here, its publisher, and its "N follow" line."""
        self.clients: dict[int, viser.ClientHandle] = {}
        """The followers' tabs here."""
        self.secret_filter = SecretFilter(settings.secret)
        self.secret_filter.install()
        if settings.hub_port is not None:
            asyncio.run_coroutine_threadsafe(self.feed.link(settings.hub_port), self.loop)

    def close(self) -> None:
        """The server stops."""
        self.secret_filter.remove()

    def connect(self, client: viser.ClientHandle) -> Session | None:
        """Start the tab ``client`` as its address says: its session, or None (a follower)."""
        kind, refused = role(websocket_path(client), self.settings.secret)
        if kind == "lecturer":
            return self._lecturer(client)
        if kind == "own":
            return self._own(client)
        self._follower(client, refused)
        return None

    def _lecturer(self, client: viser.ClientHandle) -> Session:
        holder: list[Session] = []
        publisher = Publisher(  # tapping before the session's widgets and scene are made
            connection(client), self.feed,
            lambda: lecture_state(holder[0].exp) if holder else b"",
        )
        count = client.gui.add_markdown(self._count_text(self.feed.total), order=-1)
        with self._lock:
            previous, self.lecturer = self.lecturer, (None, publisher, count)
        if previous is not None:
            previous[1].close()
            if previous[0] is not None:
                previous[0].notify("Lecture", "another tab opened the lecturer's link and now "
                                   "leads the lecture; this tab is a session of its own")
        session = self.new_session(client)
        holder.append(session)
        with self._lock:
            if self.lecturer is not None and self.lecturer[1] is publisher:
                self.lecturer = (session, publisher, count)
        return session

    def _own(self, client: viser.ClientHandle) -> Session:
        session = self.new_session(client)
        follow = client.gui.add_checkbox("Follow", False, order=-1, hint=FOLLOW_HINT)

        @follow.on_update
        def _(_: Any) -> None:
            if follow.value:
                run_javascript(client, TO_CLASS)

        state = self.feed.state
        if state:
            session.do(lambda e: adopt(e, state))
            session.notify("Lecture", "your own session, from the lecture's configuration and "
                           "lattice; tick Follow to follow the lecturer again")
        return session

    def _follower(self, client: viser.ClientHandle, refused: bool) -> None:
        client.gui.configure_theme(control_width="large", show_share_button=False)
        client.gui.add_markdown("**Following the lecturer** (read-only)", order=-2)
        follow = client.gui.add_checkbox("Follow", True, order=-1, hint=FOLLOW_HINT)

        @follow.on_update
        def _(_: Any) -> None:
            if not follow.value:
                run_javascript(client, TO_OWN)

        if refused:
            client.add_notification(
                "Lecturer's link refused", "its secret is not this lecture's; this tab follows "
                "the lecture as a class tab", color="red", auto_close_seconds=None)
        cid = client.client_id
        with self._lock:
            self.clients[cid] = client
        broadcast = broadcast_buffer(self.server)
        replayed = broadcast.message_counter - 1
        own = connection(client).get_message_buffer()
        queued = own.message_counter - 1
        client.flush()

        def ready() -> bool:
            return (broadcast.generator_cursors.get(cid, -1) >= replayed
                    and own.generator_cursors.get(cid, -1) >= queued)

        def start() -> None:
            sock = socket(self.server, cid)
            if sock is not None:
                self.feed.follow(cid, sock.send, ready)

        self.loop.call_soon_threadsafe(start)

    def disconnect(self, client_id: int) -> None:
        """A tab closed: a follower stops being sent the lecture; the lecturer's tab stops
        publishing (the followers keep its last frame)."""
        with self._lock:
            self.clients.pop(client_id, None)
            lecturer = self.lecturer
            if lecturer is not None and lecturer[0] is not None \
                    and lecturer[0].client.client_id == client_id:
                self.lecturer = None
                lecturer[1].close()
        self.loop.call_soon_threadsafe(self.feed.unfollow, client_id)

    # -- shown ----------------------------------------------------------------------------------

    @staticmethod
    def _count_text(total: int) -> str:
        return f"**Lecture**: {total} follow{'s' if total == 1 else ''} this screen"

    def _show_total(self, total: int) -> None:
        with self._lock:
            lecturer = self.lecturer
        if lecturer is not None:
            lecturer[2].content = self._count_text(total)

    def _reload(self, client_ids: list[int]) -> None:
        """Followers of an earlier lecturer tab: their pages load again (the new lecture)."""
        with self._lock:
            clients = [self.clients.get(cid) for cid in client_ids]
        for client in clients:
            if client is not None:
                run_javascript(client, RELOAD)
