"""The somik server: one viser server, one :class:`~somik.app.session.Session` per browser tab.

``serve`` blocks until interrupted; :class:`App` is the same server as an object that tests and
benchmarks start on port 0 and stop again.
"""

from __future__ import annotations

import ipaddress
import socket
import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

import viser

from somik.config import MAX_CONFIG_BYTES, SomikConfig
from somik.errors import ConfigError

from .session import Session, SharedArm, StreamOptions


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_host(host: str) -> None:
    """Raise :class:`ConfigError` unless ``host`` is an address this machine can listen on
    (viser retries an unusable address forever instead of failing)."""
    try:
        with socket.create_server((host, 0), family=socket.AF_INET6 if ":" in host else
                                  socket.AF_INET):
            pass
    except (OSError, OverflowError, UnicodeError) as exc:
        reason = (getattr(exc, "strerror", None) or str(exc)).split(" (while")[0].strip()
        raise ConfigError(
            f"cannot listen on host {host!r} ({reason}); use 127.0.0.1 (this machine only), "
            "0.0.0.0 (every interface) or an address of this machine"
        ) from None


def limit_uploads(
    client: viser.ClientHandle,
    notify: Callable[[str, str], None],
    max_bytes: int = MAX_CONFIG_BYTES,
) -> None:
    """Drop an upload of this tab as soon as it declares or has sent more than ``max_bytes``.

    viser keeps every part of an upload in memory until as many parts as the client declared
    have arrived, whatever their size, so a tab could make the server hold any amount. This
    handler runs after viser's own for each upload message of the tab and forgets the transfer
    (later parts are ignored) once it is too large, and calls ``notify(title, body)``.
    """
    from viser import _messages

    states = client.gui._current_file_upload_states

    def check(_: int, message: Any) -> None:
        state = states.get(message.transfer_uuid)
        if state is None:
            return
        size = max(state["total_bytes"], state["transferred_bytes"])
        if size > max_bytes or state["part_count"] > max_bytes:
            states.pop(message.transfer_uuid, None)
            notify("Upload refused", f"{state['filename']!r} is {size} bytes; at most "
                   f"{max_bytes} are read")

    connection = client._websock_connection
    connection.register_handler(_messages.FileTransferStartUpload, check)
    connection.register_handler(_messages.FileTransferPart, check)


class App:
    """A running somik server.

    Args:
        config: The configuration every new session starts from (its ``[robot]`` is the arm).
        host: Address to bind; 127.0.0.1 unless the user names another.
        port: TCP port; 0 picks a free one (see :attr:`port`).
        verbose: Let viser print its connection log.
        options: How sessions stream (default :class:`~somik.app.session.StreamOptions`).

    Raises:
        UrdfError: the arm's URDF cannot be read.
        ConfigError: this machine cannot listen on ``host``.
    """

    def __init__(
        self,
        config: SomikConfig,
        host: str = "127.0.0.1",
        port: int = 8080,
        verbose: bool = False,
        options: StreamOptions | None = None,
    ) -> None:
        check_host(host)
        self.arm = SharedArm.load(config)
        self.options = options or StreamOptions()
        self._lock = threading.Lock()
        self.sessions: dict[int, Session] = {}
        """Live sessions by viser client id."""
        self.server = viser.ViserServer(host=host, port=port, label="somik", verbose=verbose)
        self.server.scene.set_up_direction("+z")
        # 1.36 m from the arm's workspace in front of the arm plane, aimed a little right of it
        # so that the arm, lattice and path fill the part of the window the GUI panel leaves
        self.server.initial_camera.position = (0.99, -1.08, 0.93)
        self.server.initial_camera.look_at = (0.38, 0.07, 0.55)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    @property
    def port(self) -> int:
        """The port actually bound."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
        return f"http://{shown}:{self.port}"

    def _connect(self, client: viser.ClientHandle) -> None:
        limit_uploads(client, lambda title, body: self._notify(client, title, body))
        try:
            session = Session(client, self.arm, self.options)
        except Exception as exc:  # a bug: say so in the tab instead of leaving it blank
            traceback.print_exc()
            client.add_notification(
                "somik could not start this session", f"{type(exc).__name__}: {exc}", color="red"
            )
            return
        with self._lock:
            self.sessions[client.client_id] = session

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
        if session is not None:
            session.closed = True
            threading.Thread(target=session.close, name="somik-close", daemon=True).start()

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
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for session in sessions:
            session.close()
        self.server.stop()


def serve(config: SomikConfig, host: str = "127.0.0.1", port: int = 8080) -> None:
    """Run the browser app until interrupted (Ctrl-C).

    Args:
        config: Starting configuration of every session; ``config.robot`` picks the arm.
        host: Address to bind (127.0.0.1: this machine only).
        port: TCP port.
    """
    app = App(config, host=host, port=port, verbose=False)
    print(f"somik: serving at {app.url}  (Ctrl-C to stop)", flush=True)
    if not is_loopback(host):
        print(
            f"somik: warning: bound to {host}; anyone who can reach this address and port can "
            "open the app and drive a session",
            flush=True,
        )
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
