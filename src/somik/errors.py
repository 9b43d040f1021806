"""The errors somik raises on bad input.

Every error a user can cause is a :class:`SomikError` with a one-line message that names what is
wrong and what is valid. The CLI turns it into ``somik: error: <message>`` and exit status 2; the
GUI turns it into a notification and keeps the last valid state.
"""

from __future__ import annotations


class SomikError(ValueError):
    """Base class: bad input, explained in one line."""


class UrdfError(SomikError):
    """A URDF that cannot be read as a serial chain (file, XML, frames, joint types)."""


class ConfigError(SomikError):
    """A configuration value or file that is not valid."""


class ScheduleError(ConfigError):
    """A learning schedule that is not valid."""
