"""``somik bench``: somik's speed and accuracy, measured on this machine."""

from __future__ import annotations

import importlib
from typing import Literal

Area = Literal[
    "kinematics", "learning", "kernel", "startup", "readout", "tracking", "serving",
    "classroom", "schedule", "tune", "arms", "pose", "stops",
]
AREAS: tuple[Area, ...] = (
    "kinematics", "learning", "kernel", "startup", "readout", "tracking", "serving", "schedule",
    "tune", "arms", "pose", "stops",
)
"""The areas a full ``somik bench`` runs (serving includes classroom)."""


def bench(only: tuple[Area, ...] = AREAS, quick: bool = False) -> int:
    """Measure and print somik's speed and accuracy on this machine, area by area.

    Args:
        only: Areas to measure, in this order.
        quick: Fewer repetitions and seeds (a smoke run; the figures are noisier).
    """
    for area in only:
        module = importlib.import_module(f"somik.benchmarks.{area}")
        print(f"== {area} ==", flush=True)
        module.run(quick=quick)
        print(flush=True)
    return 0
