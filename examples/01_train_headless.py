"""Train and read out headless

Learn the paper's PTP path with the self-organising map, read the trained lattice out as a joint
trajectory and track it with the PD-controlled arm: somik from Python, no browser.

    python examples/01_train_headless.py                      # the paper: Table 1, 2x10^4 its
    python examples/01_train_headless.py --schedule unsuitable --readout waypoints
    python examples/01_train_headless.py --out run/           # also write traj.csv, track.csv
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

import numpy as np
import tyro

from somik.config import SomikConfig
from somik.path import PtpPath
from somik.readout import read_out
from somik.robot import load_chain
from somik.schedule import apply_preset
from somik.som import SomEngine
from somik.tracking import simulate


def main(
    schedule: Literal["paper", "fast", "unsuitable"] = "paper",
    readout: Literal["waypoints", "lookup", "refined"] = "refined",
    seed: int = 0,
    iterations: int | None = None,
    reports: int = 5,
    out: Path | None = None,
) -> None:
    """Train, read out and track; print what each stage measured.

    Args:
        schedule: Learning-schedule preset (paper = Table 1).
        readout: How the lattice becomes a trajectory.
        seed: Seed of the initial lattice and of the path samples.
        iterations: Learning iterations (default: the preset's own length).
        reports: How many times to report the lattice's errors while it learns.
        out: Folder to write traj.csv and track.csv into.
    """
    config = SomikConfig()  # the paper's arm, path, lattice, PD gains and motors
    learning = apply_preset(dataclasses.replace(config.learning, seed=seed), schedule)
    if iterations is not None:
        learning = dataclasses.replace(learning, iterations=iterations)
    chain = load_chain()  # the bundled RRRR arm of the paper's Fig. 3
    path = PtpPath.from_config(config.path)

    # 1. Learn, in a few pieces, to watch the lattice's errors fall.
    engine = SomEngine(chain, path, learning, np.random.default_rng(seed))
    print(f"learning {learning.iterations} iterations, schedule '{schedule}', seed {seed}")
    for stop in np.linspace(0, learning.iterations, reports + 1)[1:].astype(int):
        snap = engine.step(int(stop) - engine.iteration)
        print(
            f"  iteration {snap.iteration:>6}: N = {snap.radius:g}, alpha = {snap.alpha:g}, "
            f"quantisation error {1000 * snap.quantisation_error:6.2f} mm, topographic error "
            f"{snap.topographic_error:.3f}, dead units {snap.dead_units}"
        )

    # 2. Read the lattice out as one joint trajectory along the path.
    traj = read_out(snap, chain, path, dataclasses.replace(config.readout, method=readout))
    m = traj.metrics
    print(
        f"readout '{readout}': {len(traj)} samples, branch {traj.branch}, tip error p95 "
        f"{1000 * m.get('tip_error_p95_m', float('nan')):.3g} mm, largest joint step "
        f"{np.degrees(m['max_joint_step_rad']):.1f} deg, "
        f"{100 * m['unreachable_fraction']:.0f} % of the path out of reach"
    )

    # 3. Track it with the PD-controlled arm on DC motors.
    result = simulate(chain, traj, config.tracking, config.motors)
    r = result.metrics
    print(
        f"PD tracking over {config.tracking.duration_s:g} s: RMS joint error "
        f"{r['rms_error_deg']:.2f} deg, tip at most {1000 * r['tip_ref_deviation_max_m']:.1f} mm "
        f"from the reference's, final tip error {1000 * r['final_tip_error_m']:.1f} mm"
    )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        traj.to_csv(str(out / "traj.csv"))
        result.to_csv(out / "track.csv")
        print(f"wrote {out / 'traj.csv'} and {out / 'track.csv'}")


if __name__ == "__main__":
    tyro.cli(main)
