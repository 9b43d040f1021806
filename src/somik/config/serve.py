"""Where ``somik serve`` listens and how many worker processes it runs."""

from __future__ import annotations

import os
from dataclasses import dataclass

from somik.errors import ConfigError


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system tells it, else every
    core of the machine)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class ServeConfig:
    """Where somik serve listens and how many processes run its tabs (options of the command
    line, not of the TOML configuration).

    A server of several worker processes listens on ``host``:``port`` itself and hands each
    connection to the worker with the fewest open connections; each worker is a whole somik
    server of its own on 127.0.0.1, so a tab stays on its worker for its life.
    """

    host: str = "127.0.0.1"
    """Address to listen on. 127.0.0.1 serves this machine only; any other address lets
    everyone who can reach it drive a session (a warning is printed)."""
    port: int = 8080
    """TCP port. If another program has it, serve stops with one line; 0 takes any free port
    (the address printed says which)."""
    workers: int | None = None
    """Processes that run the tabs (none: one per core this process may use). Each tab stays on
    one of them; 1 runs every tab in the listening process itself. More than the cores is
    allowed, up to four per core, but no faster."""
    lecture: bool = False
    """Serve a lecture: print two links, the lecturer's (it holds a secret: only a tab opened
    with it leads) and the class's (each tab opened with it shows the lecturer's screen live,
    read-only, and can stop following to explore from where the lecture is)."""

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"--port must be in [0, 65535], got {self.port}")
        if self.workers is not None:
            most = 4 * usable_cores()
            if isinstance(self.workers, bool) or not 1 <= self.workers <= most:
                raise ConfigError(
                    f"--workers must be in [1, {most}] (four per core this process may use), "
                    f"got {self.workers}"
                )

    @property
    def worker_count(self) -> int:
        """The worker processes started (``workers``, or one per usable core)."""
        return self.workers if self.workers is not None else usable_cores()
