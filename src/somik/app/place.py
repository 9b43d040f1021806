"""Where a tab runs: the server (the address ``somik serve`` listens on, and its machine) and the
worker process, shown at the foot of the tab's panel, so that a lecturer walking a class behind
a proxy sees the spread of its tabs over servers and workers."""

from __future__ import annotations

import dataclasses
import socket
from typing import Any


@dataclasses.dataclass(frozen=True)
class Place:
    """Where a server's tabs run."""

    address: str
    """The host:port its ``somik serve`` listens on (the listening process's, with workers)."""
    worker: int = 0
    """The worker process, from 1 (0: the tabs run in the process that listens)."""
    workers: int = 1
    """The worker processes of that server."""
    machine: str = dataclasses.field(default_factory=socket.gethostname)
    """The machine's name."""

    @staticmethod
    def of(host: str, port: int, worker: int = 0, workers: int = 1) -> Place:
        """The place of a server listening on ``host``:``port`` (IPv6 in brackets)."""
        shown = f"[{host}]" if ":" in host else host or "0.0.0.0"
        return Place(f"{shown}:{port}", worker, workers)

    @property
    def text(self) -> str:
        """In words: "Server 10.0.0.11:8080 (machine lab-3), worker 2 of 2"."""
        where = f"Server {self.address} (machine {self.machine})"
        return f"{where}, worker {self.worker} of {self.workers}" if self.worker else where

    def show(self, client: Any) -> Any:
        """Add the line to ``client``'s panel (a viser ``ClientHandle``), below its tabs."""
        return client.gui.add_markdown(f"<small>{self.text}</small>")
