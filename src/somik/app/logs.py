"""A log filter installed on a few named loggers at once (the server's log of rejected
messages, the lecture's secret filter)."""

from __future__ import annotations

import logging


class LoggerFilter(logging.Filter):
    """A filter of the records of the loggers named in ``LOGGERS``."""

    LOGGERS: tuple[str, ...] = ()

    def install(self) -> None:
        for name in self.LOGGERS:
            logging.getLogger(name).addFilter(self)

    def remove(self) -> None:
        for name in self.LOGGERS:
            logging.getLogger(name).removeFilter(self)
