"""``somik bench``: somik's speed and accuracy, measured on this machine."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Annotated, Literal, get_args

from somik.benchmarks import report
from somik.cli.options import option
from somik.config import check_output

Area = Literal[
    "kinematics", "learning", "kernel", "minisom", "numbasom", "startup", "readout", "tracking",
    "serving", "classroom", "schedule", "tune", "arms", "pose", "stops", "branches", "compare",
]
AREAS: tuple[Area, ...] = (
    "kinematics", "learning", "kernel", "minisom", "numbasom", "startup", "readout", "tracking",
    "serving", "schedule", "tune", "arms", "pose", "stops", "branches", "compare",
)
"""The areas a full ``somik bench`` runs (serving includes classroom)."""


def not_run(only: tuple[Area, ...]) -> list[str]:
    """The areas a run of ``only`` leaves out (classroom is run by serving)."""
    covered = set(only) | ({"classroom"} if "serving" in only else set())
    return [area for area in get_args(Area) if area not in covered]


def command_line(only: tuple[Area, ...], quick: bool, write: Path) -> str:
    """The ``somik bench`` command that measures ``only`` and writes the page ``write``."""
    words = ["somik", "bench"]
    if only != AREAS:
        words += ["--only", *only]
    if quick:
        words.append("--quick")
    return " ".join([*words, "--write", str(write)])


def bench(
    only: tuple[Area, ...] = AREAS,
    quick: bool = False,
    write: Annotated[Path | None, option("FILE.md")] = None,
) -> int:
    """Measure and print somik's speed and accuracy on this machine, area by area.

    Args:
        only: Areas to measure, in this order.
        quick: Fewer repetitions and seeds (a smoke run; the figures are noisier).
        write: Also write the figures as a markdown page to this file (e.g.
            docs/benchmarks.md), with the machine, the date and the load average; written
            once every area has run (default: print only).
    """
    if write is not None:
        check_output(write, "--write")
    runs = []
    for area in only:
        module = importlib.import_module(f"somik.benchmarks.{area}")
        print(f"== {area} ==", flush=True)
        runs.append(report.run_area(area, module.run, quick))
        print(flush=True)
    if write is not None:
        path = report.write_page(write, runs, command_line(only, quick, write), not_run(only),
                                 quick)
        print(f"wrote {path}")
    return 0
