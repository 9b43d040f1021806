"""The ``somik`` command: tyro subcommands, one module each under ``somik.cli``.

Every subcommand turns a :class:`~somik.errors.SomikError` (bad input) into one line on stderr,
``somik: error: <message>``, and exit status 2, never a traceback. tyro's own parse errors (an
option that does not exist, ``--rows abc``) exit with status 2 too; tyro draws them as a box,
which :func:`main` condenses into the same one-line form.

This module imports nothing heavy (no tyro, numba, trimesh): :func:`main` first starts the
compile helper of ``somik learn`` (:mod:`somik._compile_ahead`) and only then imports the
subcommands, so that on a fresh install the helper compiles while this process imports.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import re
import sys
import warnings
from collections.abc import Callable, Iterator
from typing import Any

from somik._compile_ahead import compile_ahead_for
from somik.errors import SomikError, one_line

DESCRIPTION = (
    "somik: inverse kinematics of a robot arm by a Kohonen self-organising map "
    "(learn a PTP path, read out a joint trajectory, track it under PD control, or serve the app)"
)


def _args_on_one_line(doc: str | None) -> str | None:
    """``doc`` with each entry of its ``Args:`` section on one line: tyro keeps the line breaks
    of a parameter's description, so a wrapped docstring line would break the help mid-sentence
    (rich wraps the joined line to the terminal instead)."""
    if doc is None:
        return None
    out: list[str] = []
    indent: int | None = None
    in_args = False
    for line in doc.splitlines():
        stripped = line.strip()
        depth = len(line) - len(line.lstrip())
        if stripped in ("Args:", "Arguments:"):
            in_args, indent = True, None
        elif in_args and not stripped:
            in_args = False
        elif in_args:
            indent = depth if indent is None else indent
            if depth > indent and out:
                out[-1] += f" {stripped}"
                continue
            in_args = depth == indent
        out.append(line)
    return "\n".join(out)


def _subcommands() -> dict[str, Callable[..., Any]]:
    """Subcommand name -> function; tyro builds each one's options from its signature."""
    from somik.cli.bench import bench
    from somik.cli.figures import figures
    from somik.cli.flags import refresh_help
    from somik.cli.learn import learn
    from somik.cli.serve import serve
    from somik.cli.track import track
    from somik.cli.tune import tune

    commands: dict[str, Callable[..., Any]] = {
        "bench": bench, "figures": figures, "learn": learn, "serve": serve, "track": track
    }
    commands["tune"] = tune
    refresh_help()  # the options' help as the registries now stand (a readout added since)
    return commands


_PLAIN = (
    (r"no type matching .+? could be instantiated from \[(.*?)\]\.?", r"cannot read \1"),
    (r"tuple\[[^\]]*\]: input length (\d+) did not match expected argument count (\d+) of .*?"
     r"(?=\)|$)", r"\2 values are expected, got \1"),
    (r"tuple\[float, \.\.\.\]: Could not find valid parse for arguments: \[.*?\]",
     "numbers are expected"),
    (r"int: invalid literal for int\(\) with base 10: ('.*?')", r"\1 is not a whole number"),
    (r"float: could not convert string to float: ('.*?')", r"\1 is not a number"),
    (r"invalid choice ('.*?') for argument '(.+?)'\. Expected one of \((.*?)\)\.",
     r"invalid choice \1 for \2; expected one of \3"),
)
"""tyro's words for a value it cannot parse (its internal type names, e.g. ``{None}|INT``), and
what the condensed message says instead."""


def _one_line(box: str, argv: list[str]) -> str:
    """Condense tyro's boxed parse error into one line: its title and first paragraph, the
    reasons it lists (without the ``None`` of options that default to the config), and where
    the help is. A value of ``argv`` that the box wrapped over lines (a long path) is put back
    whole, so that it can be pasted."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", box)
    lines = [line.strip().strip("│╭╮╰╯").strip() for line in text.splitlines()]

    def rule(line: str) -> bool:  # a box's inner rule, or the dashes of tyro's plain style
        return len(line) >= 3 and set(line) <= {"─", "-"}

    title, help_hint, body, reasons = "", "", [], []
    section = "body"
    for k, line in enumerate(lines):
        if not title and not body and line:
            if line.startswith("─") and line.strip("─ "):  # ╭─ Title ───╮
                title = line.strip("─ ")
                continue
            if not rule(line) and k + 1 < len(lines) and rule(lines[k + 1]):  # Title / ----
                title = line
                continue
        if rule(line) or not line:
            if rule(line) and (body or reasons):
                section = "after"
            elif section == "body" and body:
                section = "more"
            continue
        if line.startswith("For full helptext"):
            help_hint = line.replace("For full helptext, run", "see").replace(
                "For full helptext, see", "see"
            )
        elif section == "body":
            body.append(line)
        elif section == "more" and line.startswith("- ") and "NoneType" not in line:
            reasons.append(re.sub(r"<class '(\w+)'>", r"\1", line[2:]))
        elif section == "more" and reasons and not line.startswith("- "):
            reasons[-1] += f" {line}"
    message = " ".join(body)
    if reasons:
        message += " (" + "; ".join(reasons) + ")"
    message = re.sub(r"'None', |, 'None'", "", message)  # options that default to the config
    if title and not message.lower().startswith(title.lower()):  # not "Invalid choice: invalid .."
        message = f"{title}: {message}"
    message = re.sub(r"\s+", " ", message).strip()
    for pattern, plain in _PLAIN:
        message = re.sub(pattern, plain, message)
    for value in sorted({v for v in argv if 20 < len(v) <= 4096 and " " not in v}, key=len,
                        reverse=True):
        wrapped = r"\s?".join(map(re.escape, value))
        message = re.sub(wrapped, lambda _, v=value: v, message)
    return f"{message}; {help_hint}" if help_hint else message


def _real_stderr(fn: Callable[..., Any], stream: Any) -> Callable[..., Any]:
    """``fn`` run with ``stream`` as stderr (undoing :func:`main`'s capture of tyro's output)."""

    @functools.wraps(fn)
    def run(*args: Any, **kwargs: Any) -> Any:
        with contextlib.redirect_stderr(stream):
            return fn(*args, **kwargs)

    return run


@contextlib.contextmanager
def _somik_warnings_on_one_line() -> Iterator[None]:
    """Within the block, a warning of somik's own (a category defined in somik) is one line
    ``somik: warning: <message>``; others are shown as Python shows them."""
    shown = warnings.showwarning

    def show(message: Warning | str, category: type[Warning], *args: Any, **kwargs: Any) -> None:
        if category.__module__.split(".")[0] != "somik":
            shown(message, category, *args, **kwargs)
        else:
            print(one_line(f"somik: warning: {message}"), file=sys.stderr)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = shown


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``somik`` console script and of ``python -m somik``."""
    args = sys.argv[1:] if argv is None else argv
    try:
        with _somik_warnings_on_one_line(), compile_ahead_for(args):
            _main(argv, args)
    except KeyboardInterrupt:
        print("somik: interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    except BrokenPipeError:  # the reader of the output went (somik ... | head): say nothing
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # what is still buffered goes nowhere at exit
        raise SystemExit(1) from None


def _main(argv: list[str] | None, args: list[str]) -> None:
    import tyro

    stderr = sys.stderr
    commands = {}
    for name, fn in _subcommands().items():
        fn.__doc__ = _args_on_one_line(fn.__doc__)  # tyro reads the function's own docstring
        commands[name] = _real_stderr(fn, stderr)
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            result = tyro.extras.subcommand_cli_from_dict(
                commands, prog="somik", args=argv, description=DESCRIPTION
            )
    except SystemExit as exc:
        text = captured.getvalue()
        if exc.code == 2 and text.strip():
            print(f"somik: error: {one_line(_one_line(text, args))}", file=stderr)
        elif text:
            print(text, end="", file=stderr)
        raise
    except SomikError as exc:
        from somik.cli.flags import with_flags  # imported by every command by now

        print(f"somik: error: {with_flags(str(exc))}", file=sys.stderr)
        raise SystemExit(2) from None
    except BrokenPipeError:
        raise
    except OSError as exc:  # a file the user named, where no check above caught it
        where = f" {exc.filename}" if exc.filename is not None else ""
        print(one_line(f"somik: error: cannot use{where}: {exc.strerror or exc}"), file=stderr)
        raise SystemExit(2) from None
    if isinstance(result, int) and result != 0:
        raise SystemExit(result)


def run(argv: list[str]) -> int:
    """Run the ``somik`` command on ``argv`` and return its exit status (0; 2 for bad input)
    instead of exiting: :func:`main` for scripts and tests."""
    try:
        main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0
