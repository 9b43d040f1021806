"""The browser app (the only somik package that imports viser): ``somik serve``.

:func:`serve` runs a viser server with one :class:`Session` per browser tab, in this process or
in worker processes (:mod:`somik.app.processes`); :class:`App` is one such server as an object
(tests, benchmarks). The names are imported when first used, so that the process listening
for a server's workers (:mod:`somik.app.processes`) loads neither viser nor the arm's libraries.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .options import StreamOptions
    from .processes import serve
    from .server import App
    from .session import Session
    from .shared import SharedArm

__all__ = ["App", "Session", "SharedArm", "StreamOptions", "serve"]

_HOMES = {"App": "server", "serve": "processes", "Session": "session", "SharedArm": "shared",
          "StreamOptions": "options"}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_HOMES[name]}", __name__), name)
