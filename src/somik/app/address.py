"""The address a server listens on: checked before viser binds it, and printed once served."""

from __future__ import annotations

import ipaddress
import os
import socket

from somik.errors import ConfigError


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def address_family(host: str) -> socket.AddressFamily:
    """The socket family of ``host`` (IPv6 when it has a colon)."""
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def check_host(host: str) -> None:
    """Raise :class:`ConfigError` unless ``host`` is an address this machine can listen on
    (viser retries an unusable address forever instead of failing)."""
    try:
        with socket.create_server((host, 0), family=address_family(host)):
            pass
    except (OSError, OverflowError, UnicodeError) as exc:
        reason = (getattr(exc, "strerror", None) or str(exc)).split(" (while")[0].strip()
        raise ConfigError(
            f"cannot listen on host {host!r} ({reason}); use 127.0.0.1 (this machine only), "
            "0.0.0.0 (every interface) or an address of this machine"
        ) from None


def port_taken(host: str, port: int, exc: OSError | None = None) -> ConfigError:
    """The one-line error for a port already in use."""
    reason = f" ({os.strerror(exc.errno)})" if exc is not None and exc.errno else ""
    return ConfigError(f"port {port} on {host} is in use{reason}; give another --port, or "
                       "--port 0 for any free one")


def check_port(host: str, port: int) -> None:
    """Raise :class:`ConfigError` if ``port`` (not 0) is taken on ``host``: viser would quietly
    serve on the next free port, and the address printed or bookmarked would be another
    program's. ``--port 0`` asks for any free port (the one taken is printed)."""
    if port == 0:
        return
    try:
        with socket.socket(address_family(host), socket.SOCK_STREAM) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds
            probe.bind((host, port))
    except OSError as exc:
        raise port_taken(host, port, exc) from None


def shown_url(host: str, port: int) -> str:
    """The address to print for a server bound to ``host``:``port`` (a wildcard address is
    shown as this machine's loopback, which a browser here can open)."""
    shown = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
    return f"http://[{shown}]:{port}" if ":" in shown else f"http://{shown}:{port}"


def announce(url: str, host: str, detail: str = "") -> None:
    """The lines ``somik serve`` prints once its page is served."""
    print(f"somik: serving at {url}  ({detail}Ctrl-C to stop)", flush=True)
    if not is_loopback(host):
        where = host if host.strip() else "every interface (an empty --host)"
        print(
            f"somik: warning: bound to {where}; anyone who can reach this address and port can "
            "open the app and drive a session",
            flush=True,
        )
