"""The page ``somik bench --write FILE`` writes: every area's printed figures and table, the
machine they were measured on and when.

:func:`run_area` runs one area, printing as it goes and keeping a copy of what it printed;
:func:`page` turns the runs into markdown (the machine, the date, the load average, the areas
not run in this generation); :func:`write_page` writes it atomically through
:func:`somik.config.write_output`, so a page is never left half written.
"""

from __future__ import annotations

import contextlib
import io
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from somik.config import write_output


@dataclass(frozen=True)
class AreaRun:
    """One area as measured: its figures (name -> value, as the area returns them), what it
    printed, how long it took (s) and the 1-, 5- and 15-minute load averages before and after
    (None where the system has none)."""

    area: str
    figures: dict[str, float]
    printed: str
    seconds: float
    load_start: tuple[float, float, float] | None
    load_end: tuple[float, float, float] | None


class _Tee(io.TextIOBase):
    """A text stream that writes to ``stream`` and keeps a copy."""

    def __init__(self, stream: io.TextIOBase) -> None:
        self.stream, self.copy = stream, io.StringIO()

    def write(self, text: str) -> int:
        self.copy.write(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()


def load_average() -> tuple[float, float, float] | None:
    """The system's 1-, 5- and 15-minute load averages, or None where it has none."""
    if not hasattr(os, "getloadavg"):
        return None
    one, five, fifteen = os.getloadavg()
    return one, five, fifteen


def run_area(area: str, measure: Callable[[bool], dict[str, float]], quick: bool) -> AreaRun:
    """Run ``measure(quick)`` (an area's ``run``), printing as it prints, and return what it
    measured and printed."""
    tee = _Tee(sys.stdout)
    load_start, start = load_average(), time.perf_counter()
    with contextlib.redirect_stdout(tee):
        figures = measure(quick)
    seconds = time.perf_counter() - start
    return AreaRun(area, dict(figures), tee.copy.getvalue(), seconds, load_start, load_average())


def _cpu_model() -> str:
    """The processor's model name (Linux's /proc/cpuinfo, else what ``platform`` says)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Hardware", "Processor") and value.strip():
                return value.strip()
    return platform.processor() or platform.machine() or "unknown"


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def machine() -> dict[str, str]:
    """What the figures were measured on: processor, cores, system, Python and the versions
    of somik, numpy and numba (label -> text)."""
    cores = os.cpu_count() or 0
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cores
    return {
        "processor": f"{_cpu_model()} ({platform.machine()})",
        "cores": f"{cores} ({usable} usable by the process)",
        "system": platform.platform(),
        "Python": f"{platform.python_version()} ({platform.python_implementation()})",
        "somik": _version("somik"),
        "numpy": _version("numpy"),
        "numba": _version("numba"),
    }


def _load_text(load: tuple[float, float, float] | None) -> str:
    return "not known" if load is None else ", ".join(f"{v:.2f}" for v in load)


def _printed_markdown(printed: str) -> list[str]:
    """An area's printed text as markdown: its markdown tables as they are, every other run
    of lines in a text block."""
    out: list[str] = []
    block: list[str] = []
    table: list[str] = []

    def flush_block() -> None:
        while block and not block[-1].strip():
            block.pop()
        if block:
            out.extend(["```text", *block, "```", ""])
        block.clear()

    def flush_table() -> None:
        if table:
            out.extend([*table, ""])
        table.clear()

    for line in printed.splitlines():
        if line.lstrip().startswith("|"):
            flush_block()
            table.append(line.strip())
        else:
            flush_table()
            if block or line.strip():
                block.append(line.rstrip())
    flush_block()
    flush_table()
    return out


def _code(name: str) -> str:
    """``name`` as inline code in a table cell (a name holding backticks gets a double fence)."""
    name = name.replace("|", "\\|")
    return f"`` {name} ``" if "`" in name else f"`{name}`"


def _value(value: object) -> str:
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int | float):
        return f"{value:.4g}"
    return str(value)


def page(
    runs: Sequence[AreaRun],
    command: str,
    not_run: Sequence[str] = (),
    quick: bool = False,
    when: datetime | None = None,
    on: dict[str, str] | None = None,
) -> str:
    """The markdown page of ``runs``: how it was generated (``command``, ``when``, default now
    in UTC), the machine (``on``, default :func:`machine`), the areas not run, then each area's
    printed figures and its table of figures."""
    when = datetime.now(UTC) if when is None else when
    on = machine() if on is None else on
    first = runs[0].load_start if runs else load_average()
    lines = [
        "# Measured figures",
        "",
        "This page is generated by `somik bench --write`: do not edit it by hand. Measure again, "
        "best on a machine with nothing else running, with",
        "",
        "```bash",
        "somik bench --write docs/benchmarks.md",
        "```",
        "",
        "or one area at a time with `--only AREA ...`. Every figure depends on the machine and "
        "its load: compare figures of one page, not across machines.",
        "",
        "## This generation",
        "",
        "| | |",
        "|---|---|",
        f"| command | `{command}` |",
        f"| date | {when.astimezone(UTC):%Y-%m-%d %H:%M} UTC |",
    ]
    lines += [f"| {label} | {text} |" for label, text in on.items()]
    lines.append(f"| load average at the start (1, 5, 15 min) | {_load_text(first)} |")
    if quick:
        lines.append("| repetitions | `--quick`: fewer repetitions and seeds, noisier figures |")
    lines.append("")
    if not_run:
        names = ", ".join(f"`{name}`" for name in not_run)
        lines += [
            f"Not run in this generation: {names}. This page has no figures of "
            f"{'that area' if len(not_run) == 1 else 'those areas'}; "
            "`somik bench --only AREA --write FILE` measures them.",
            "",
        ]
    for run in runs:
        lines += [
            f"## {run.area}",
            "",
            f"Measured in {run.seconds:.1f} s; load average {_load_text(run.load_start)} at the "
            f"start, {_load_text(run.load_end)} at the end.",
            "",
            *_printed_markdown(run.printed),
            "| figure | value |",
            "|---|---|",
            *(f"| {_code(name)} | {_value(value)} |" for name, value in run.figures.items()),
            "",
        ]
    return "\n".join(lines)


def write_page(
    path: str | os.PathLike[str],
    runs: Sequence[AreaRun],
    command: str,
    not_run: Sequence[str] = (),
    quick: bool = False,
) -> Path:
    """Write :func:`page` of ``runs`` to ``path`` atomically (:func:`somik.config.write_output`)
    and return the path written."""
    return write_output(path, page(runs, command, not_run, quick), what="benchmark page")
