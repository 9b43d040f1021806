"""The browser app (the only somik package that imports viser): ``somik serve``.

:func:`serve` runs a viser server with one :class:`Session` per browser tab; :class:`App` is the
same server as an object (tests, benchmarks).
"""

from .server import App, serve
from .session import Session, SharedArm, StreamOptions

__all__ = ["App", "Session", "SharedArm", "StreamOptions", "serve"]
