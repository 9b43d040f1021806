"""Robustness sweep over seeds and schedules

The paper tuned its learning parameters "by trial and error". How robust is each schedule? Train
every schedule with many seeds (each seed: another random initial lattice and other path
samples) and print the spread of what the lattice achieves: the median and the worst seed.

    python examples/03_robustness_sweep.py                        # 3 presets x 10 seeds
    python examples/03_robustness_sweep.py --schedules paper my_schedule.toml --seeds 20
"""

from __future__ import annotations

import dataclasses

import numpy as np
import tyro

from somik.config import SomikConfig
from somik.path import PtpPath
from somik.readout import read_out
from somik.robot import load_chain
from somik.schedule import with_schedule
from somik.som import SomEngine

COLUMNS = (
    # (heading, metric key, scale to the heading's unit); the worst seed has the largest value
    ("QE (mm)", "quantisation_error_m", 1000.0),
    ("dead units", "dead_units", 1.0),
    ("spacing CV", "waypoint_spacing_cv", 1.0),
    ("largest gap (s)", "waypoint_max_gap_s", 1.0),
    ("lookup tip p95 (mm)", "lookup_tip_error_p95_m", 1000.0),
    ("waypoints step (deg)", "waypoints_max_joint_step_deg", 1.0),
)


def sweep(schedule: str, seeds: range) -> list[dict[str, float]]:
    """Train ``schedule`` (a preset name or a TOML file) once per seed; the metrics of each."""
    config = SomikConfig()
    chain = load_chain()
    path = PtpPath.from_config(config.path)
    base = with_schedule(config.learning, schedule)
    rows = []
    for seed in seeds:
        learning = dataclasses.replace(base, seed=seed)
        snap = SomEngine(chain, path, learning, np.random.default_rng(seed)).run()
        waypoints = read_out(snap, chain, path, dataclasses.replace(config.readout,
                                                                      method="waypoints"))
        lookup = read_out(snap, chain, path, dataclasses.replace(config.readout, method="lookup"))
        m = dict(waypoints.metrics)  # the lattice's own metrics, and the waypoints' spacing
        m["lookup_tip_error_p95_m"] = lookup.metrics["tip_error_p95_m"]
        m["waypoints_max_joint_step_deg"] = float(np.degrees(m["max_joint_step_rad"]))
        rows.append(m)
    return rows


def main(
    schedules: tuple[str, ...] = ("paper", "fast", "unsuitable"),
    seeds: int = 10,
    first_seed: int = 0,
    tolerance_mm: float = 10.0,
) -> None:
    """Print one row per schedule: median [worst seed] of each metric over the seeds.

    Args:
        schedules: Schedule presets or TOML files (rows of until, radius, alpha).
        seeds: Number of seeds per schedule.
        first_seed: The first seed; the sweep uses first_seed .. first_seed + seeds - 1.
        tolerance_mm: A seed "succeeds" when its lookup readout's tip error p95 is within this.
    """
    header = ["schedule", *(c[0] for c in COLUMNS), f"seeds within {tolerance_mm:g} mm"]
    lines = [header]
    for schedule in schedules:
        rows = sweep(schedule, range(first_seed, first_seed + seeds))
        cells = [schedule]
        for _, key, scale in COLUMNS:
            values = scale * np.array([r[key] for r in rows])
            cells.append(f"{np.median(values):.3g} [{np.max(values):.3g}]")
        ok = sum(r["lookup_tip_error_p95_m"] <= tolerance_mm / 1000 for r in rows)
        cells.append(f"{ok}/{len(rows)}")
        lines.append(cells)
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    print(f"median [worst] over seeds {first_seed}..{first_seed + seeds - 1}")
    for k, line in enumerate(lines):
        print("  ".join(cell.ljust(w) for cell, w in zip(line, widths, strict=True)).rstrip())
        if k == 0:
            print("  ".join("-" * w for w in widths))


if __name__ == "__main__":
    tyro.cli(main)
