"""What somik needs of viser beyond its public API, in one place.

viser's public API (``ViserServer.get_event_loop``, ``on_client_connect``, ``ClientHandle``'s
``gui``, ``scene``, ``flush``, ``atomic``, ``viser.infra``'s connection classes) covers most of
somik; a few things it has no public handle on, and only this module reaches them:

- its **message classes** (``viser._messages``): a headless tab (:mod:`somik.app.probe`) speaks
  them, the server refuses malformed ones, the lecture reads and re-sends them;
- a **tab's own connection** (``ClientHandle._websock_connection``): to queue a message to one
  tab (a script, a recording's camera, a refused value shown again), to tap what a tab is sent
  (the lecturer's, published to the class), to register a handler for one tab's messages
  (uploads checked) and to see its queue (a scene sends no frame while one is queued);
- the **dispatch** of a tab's messages (``WebsockMessageHandler._handle_incoming_message``):
  wrapped so a malformed message is refused before a handler stores it;
- the **websocket a tab opened** (``WebsockServer._live_connections``): the path its page
  connected to (``/present``, the lecturer's ``/lecture/SECRET``, ``/own``) and the socket a
  follower is sent the lecture's frames on;
- a tab's **inputs by id** and **unfinished uploads** (``GuiApi._gui_input_handle_from_uuid``,
  ``GuiApi._current_file_upload_states``);
- the **message buffer** class and viser's frame layout (``AsyncMessageBuffer``,
  ``_append_aligned_buffers``): the lecture keeps its scene by viser's own rules and encodes
  each frame once in viser's wire format.

:func:`missing` checks, without a tab or a server, that every member a use needs is there;
``somik serve`` refuses to start in one line (:func:`check`) if an upgrade of viser removed
one, naming the viser somik was built for, instead of failing once a tab connects.
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Any

import viser
import viser.infra

from somik.errors import SomikError

if TYPE_CHECKING:
    from viser._gui_api import GuiApi

try:  # viser's private modules: if an upgrade moved them, check() says so in one line
    from viser import _messages as messages
    from viser.infra._async_message_buffer import AsyncMessageBuffer
    from viser.infra._infra import _append_aligned_buffers as append_aligned_buffers
except ImportError:
    messages = ModuleType("viser._messages (not in this viser)")
    AsyncMessageBuffer = append_aligned_buffers = None  # type: ignore[assignment,misc]

__all__ = ["AsyncMessageBuffer", "append_aligned_buffers", "messages"]

BUILT_FOR = "viser>=1.1.0,<1.2"
"""The viser somik is built and tested with (its requirement in pyproject.toml)."""


@dataclass(frozen=True)
class Member:
    """Members of one part of viser that somik uses though viser does not document them."""

    owner: str
    """A module (``viser._messages``) or a class in one (``module:Class``)."""
    names: tuple[str, ...]
    used_for: str
    """``serve`` (every server) or ``lecture`` (``somik serve --lecture`` only)."""
    why: str


BUFFER = "viser.infra._async_message_buffer:AsyncMessageBuffer"

MEMBERS = (
    Member("viser._messages", (
        "RunJavascriptMessage", "GuiUpdateMessage", "FileTransferStartUpload",
        "FileTransferPart", "TransformControlsUpdateMessage", "TransformControlsDragEndMessage",
        "ViewerCameraMessage", "SetCameraLookAtMessage", "SetCameraPositionMessage",
        "SetCameraUpDirectionMessage", "SetPositionMessage", "SetOrientationMessage",
        "TransformControlsProps"), "serve",
        "viser's message classes: scripts, uploads, widget values, handles, the camera"),
    Member("viser._viser:ClientHandle", ("_websock_connection", "_viser_server"), "serve",
           "a tab's own connection and server: queue, tap and handle one tab's messages"),
    Member("viser._viser:ViserServer", ("_websock_server",), "serve",
           "the websocket server: its dispatch and its live sockets"),
    Member("viser.infra._infra:WebsockMessageHandler", ("_handle_incoming_message",), "serve",
           "the dispatch of a tab's messages, wrapped to refuse malformed ones"),
    Member("viser.infra._infra:WebsockServer", ("_live_connections",), "serve",
           "the websocket each tab opened: the path its page connected to"),
    Member("viser._gui_api:GuiApi", ("_gui_input_handle_from_uuid",
                                     "_current_file_upload_states"), "serve",
           "a tab's inputs by id (a value of the wrong kind refused) and unfinished uploads"),
    Member(BUFFER, ("generator_cursors", "message_counter", "sanctioned_dead_writes"), "serve",
           "what a tab has been sent: a frame waits for the last to be taken"),
    Member(BUFFER, ("atomic_counter", "message_from_id", "buffer_lock", "push", "atomic_start"),
           "lecture", "the lecture's scene kept by viser's rules and published a frame whole"),
    Member("viser.infra._infra", ("_append_aligned_buffers",), "lecture",
           "viser's frame layout: the lecture's frames encoded once, as viser sends them"),
)
"""Every member this module reaches, with the use that needs it."""


def has_member(owner: str, name: str) -> bool:
    """Whether viser's ``owner`` (a module, or ``module:Class``) exists and has ``name``: an
    attribute, a dataclass field, or set on the instance in its class's source."""
    module_name, _, attr = owner.partition(":")
    try:
        module = importlib.import_module(module_name)
        obj = getattr(module, attr) if attr else module
    except (ImportError, AttributeError):
        return False
    if hasattr(obj, name) or name in getattr(obj, "__dataclass_fields__", {}):
        return True
    try:  # set on the instance in the constructor: read viser's own source
        source = inspect.getsource(obj)
    except (OSError, TypeError):
        return False
    return re.search(rf"self\.{re.escape(name)}\b\s*(:[^=\n]+)?=", source) is not None


def missing(lecture: bool = False) -> list[tuple[str, Member]]:
    """The members (``Class.name``) ``somik serve`` (with ``lecture``: ``--lecture`` as well)
    needs that this viser lacks, each with its entry of :data:`MEMBERS`."""
    uses = ("serve", "lecture") if lecture else ("serve",)
    return [(f"{m.owner.rpartition(':')[2].rpartition('.')[2]}.{name}", m)
            for m in MEMBERS if m.used_for in uses
            for name in m.names if not has_member(m.owner, name)]


def check(lecture: bool = False) -> None:
    """Refuse, in one line, to serve with a viser that lacks what somik needs."""
    gone = missing(lecture)
    if gone:
        command = "somik serve --lecture" if lecture else "somik serve"
        raise SomikError(f"{command} needs viser's {', '.join(name for name, _ in gone)} "
                         f"({gone[0][1].why}), which viser {viser.__version__} does not have; "
                         f"somik was built for {BUILT_FOR} (pip install '{BUILT_FOR}')")


# -- a tab --------------------------------------------------------------------------------------

def connection(client: viser.ClientHandle) -> viser.infra.WebsockClientConnection:
    """The tab's own connection (queue a message to it alone, tap it, handle its messages)."""
    return client._websock_connection


def socket(server: viser.ViserServer, client_id: int) -> Any | None:
    """The websocket tab ``client_id`` opened (``websockets``' server connection), None once it
    closed."""
    return server._websock_server._live_connections.get(client_id)


def websocket_path(client: viser.ClientHandle) -> str:
    """The path (no query) the tab's page connected its websocket to ('' if unknown): viser's
    client connects to the page's ``websocket`` parameter, else to the page's own address."""
    sock = socket(client._viser_server, client.client_id)
    if sock is None:
        return ""
    return str(sock.request.path).partition("?")[0]


def run_javascript(client: viser.ClientHandle, source: str) -> None:
    """Run ``source`` in the tab's page, now."""
    connection(client).queue_message(messages.RunJavascriptMessage(source=source))
    client.flush()


def broadcast_buffer(server: viser.ViserServer) -> AsyncMessageBuffer:
    """The messages every tab is sent (viser's replay to a tab that connects)."""
    return server._websock_server.get_message_buffer()


# -- what a tab sends ---------------------------------------------------------------------------

Dispatch = Callable[[int, Any], Coroutine[Any, Any, None]]


def wrap_dispatch(interface: Any, wrap: Callable[[Dispatch], Dispatch]) -> None:
    """Dispatch the messages a tab sends on ``interface`` (the server's or one tab's
    connection) through ``wrap(viser's own dispatch)``."""
    interface._handle_incoming_message = wrap(interface._handle_incoming_message)


def server_interface(server: viser.ViserServer) -> viser.infra.WebsockServer:
    """The server's side of every tab's messages (its handlers see all tabs')."""
    return server._websock_server


def input_handle(gui: GuiApi, uuid: str) -> Any | None:
    """The input of ``gui`` (a tab's ``client.gui``) with id ``uuid``, if any."""
    return gui._gui_input_handle_from_uuid.get(uuid)


BUTTONS = (viser.GuiButtonHandle, viser.GuiUploadButtonHandle, viser.GuiButtonGroupHandle)
"""The inputs that hold no value a tab shows (public classes: no private member needed)."""


def show_value(client: viser.ClientHandle, uuid: str, handle: Any) -> None:
    """Send the tab the value its input ``handle`` (id ``uuid``) holds, a refused value
    replaced (a button: nothing to show)."""
    if not isinstance(handle, BUTTONS):
        connection(client).queue_message(messages.GuiUpdateMessage(uuid, {"value": handle.value}))


def upload_states(gui: GuiApi) -> dict[str, Any]:
    """The tab's unfinished uploads by transfer id (viser's own dict: popping one drops it)."""
    return gui._current_file_upload_states
