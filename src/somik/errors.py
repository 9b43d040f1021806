"""The errors somik raises on bad input, and the one rule every message shown to a person obeys.

Every error a user can cause is a :class:`SomikError` with a one-line message that names what is
wrong and what is valid. The CLI turns it into ``somik: error: <message>`` and exit status 2; the
GUI turns it into a notification and keeps the last valid state.

A message echoes what the user gave (a path, a CSV header, a list of gains), and that can hold
anything. :func:`one_line` is the one place that makes any text fit on one readable line: every
character that is not printable is shown escaped (a newline as ``\\n``, an ANSI escape as
``\\x1b``, U+2028 as ``\\u2028``), so the text cannot break the line or drive the terminal, and
a long value is cut: a run without spaces (a path) longer than :data:`MAX_TOKEN_CHARS` keeps its
start and end around an ellipsis, and the whole message keeps its first and last characters
within :data:`MAX_MESSAGE_CHARS`. A :class:`SomikError`'s ``str()`` is already :func:`one_line`;
the CLI and the GUI pass every other message through it too.
"""

from __future__ import annotations

import contextlib
import re
import signal
import threading
from collections.abc import Callable, Iterator

MAX_TOKEN_CHARS = 200
"""Longest run of non-space characters (a path, a name) shown whole; a longer one is cut to its
first and last characters around an ellipsis. Paths up to this length stay pasteable."""

MAX_MESSAGE_CHARS = 600
"""Longest message shown; a longer one keeps its beginning and its end (which says what is
valid) around an ellipsis."""

ELLIPSIS = "\u2026"

_SHORT_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t", "\x1b": "\\x1b"}


def _escape(ch: str) -> str:
    """``ch`` as shown in a message: itself, or an escape if it is not printable (control and
    format characters, line and paragraph separators, spaces other than the plain one), since
    it could break the line, act on the terminal or hide in the text."""
    if ch.isprintable():
        return ch
    if ch in _SHORT_ESCAPES:
        return _SHORT_ESCAPES[ch]
    code = ord(ch)
    if code < 0x100:
        return f"\\x{code:02x}"
    return f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


def _cut(text: str, limit: int) -> str:
    if len(text) <= limit:
        return text
    tail = limit // 3
    return text[: limit - tail - 1] + ELLIPSIS + text[len(text) - tail:]


def one_line(message: str) -> str:
    """``message`` made one readable line (see the module docstring): control characters
    escaped, over-long values and messages cut around an ellipsis."""
    escaped = re.sub(r"[^\x20-\x7e]", lambda m: _escape(m.group(0)), str(message))
    shortened = re.sub(
        rf"\S{{{MAX_TOKEN_CHARS + 1},}}", lambda m: _cut(m.group(0), MAX_TOKEN_CHARS), escaped
    )
    return _cut(shortened, MAX_MESSAGE_CHARS)


class SomikError(ValueError):
    """Base class: bad input, explained in one line (``str()`` is :func:`one_line`)."""

    def __str__(self) -> str:
        return one_line(super().__str__())


class UrdfError(SomikError):
    """A URDF that cannot be read as a serial chain (file, XML, frames, joint types)."""


class ConfigError(SomikError):
    """A configuration value or file that is not valid."""


class ScheduleError(ConfigError):
    """A learning schedule that is not valid."""


class Stopped(Exception):  # noqa: N818 (what happened, not a fault)
    """A long computation ended early because its caller asked it to (Pause, a closed tab):
    not an error; the caller drops the partial work."""


def stop_if_asked(should_stop: Callable[[], bool] | None, what: str) -> None:
    """Raise :class:`Stopped` (``"<what> stopped"``) when ``should_stop`` is given and returns
    True: what a long computation calls between its slices."""
    if should_stop is not None and should_stop():
        raise Stopped(f"{what} stopped")


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Ctrl-C (SIGINT) pressed within the block takes effect when the block ends instead of
    inside it: around the import of a library that catches every exception while it imports
    (trimesh does, KeyboardInterrupt included, which would swallow the Ctrl-C). Off the main
    thread, where no signal handler can be set, the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pressed: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pressed.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if pressed:
        if callable(previous):
            previous(signal.SIGINT, None)  # Python's own handler raises KeyboardInterrupt
        elif previous != signal.SIG_IGN:
            raise KeyboardInterrupt
