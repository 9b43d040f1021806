"""``somik track``: the arm under PD (or computed-torque) control following a learned joint
trajectory (the paper's Fig. 7).

Examples::

    somik track --trajectory traj.csv --out track.csv --metrics metrics.json
    somik track --readout waypoints --kp 1500 --kd 5 --duration 3
    somik track --controller computed-torque
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import tyro

from somik.arms import ArmSetup
from somik.cli.flags import (
    LEARNING,
    MOTORS,
    PATH,
    READOUT,
    ROBOT,
    SECTIONS,
    TRACKING,
    LearningOptions,
    MotorOptions,
    PathOptions,
    ReadoutOptions,
    RobotOptions,
    TrackingOptions,
    effective_config,
    given,
)
from somik.cli.options import option
from somik.compare import Comparison, Second, beside, load_runs, side_by_side
from somik.config import PathConfig, SomikConfig, check_outputs, write_output
from somik.errors import SomikError
from somik.experiment import Experiment
from somik.metrics import TRACK, view

if TYPE_CHECKING:
    from somik.robot import Chain


def _learned_trajectory(setup: ArmSetup) -> object:
    """Learn with the configuration's lattice and schedule, then read the trajectory out."""
    from somik.readout import read_out
    from somik.som import learn

    config, chain, path = setup.config, setup.chain, setup.path
    t0 = time.perf_counter()
    snapshot = learn(chain, path, config.learning, model=setup.model(path, config.learning))
    trajectory = read_out(snapshot, chain, path, config.readout)
    print(
        f"learned {config.learning.iterations} iterations on a {config.learning.rows}x"
        f"{config.learning.cols} lattice, {config.readout.method} readout of "
        f"{len(trajectory.s)} samples ({time.perf_counter() - t0:.2f} s)"
    )
    return trajectory


def _within_limits(cfg: SomikConfig, chain: Chain, traj: object, auto: bool) -> SomikConfig:
    """``cfg`` with the duration at which the trajectory's reference needs at most the URDF's
    velocity limits (and its effort limits, for the smooth reference): that duration
    (``auto``), or at least it (a foreign arm's default path)."""
    from somik.tracking import shortest_duration

    needed, limits = shortest_duration(chain, traj.s, traj.q, cfg.tracking, cfg.motors)
    needed = needed if math.isfinite(needed) else cfg.tracking.duration_s
    duration = needed if auto else max(needed, cfg.tracking.duration_s)
    if duration != cfg.tracking.duration_s:
        print(f"duration {duration:g} s: the shortest in which no joint needs more than its "
              f"{limits}")
    return dataclasses.replace(
        cfg, tracking=dataclasses.replace(cfg.tracking, duration_s=duration))


def _track_both(setup: ArmSetup, second: Second, out: Path, metrics: Path | None) -> int:
    """Learn and track both runs of a comparison, print their tracking metrics side by side
    and write each run's CSV (and metrics)."""
    comparison = Comparison(Experiment(setup), second)
    comparison.run()
    comparison.track()
    for name, exp in zip(comparison.names, comparison.experiments, strict=True):
        c = exp.config
        print(f"{name}: {c.learning.rows}x{c.learning.cols} lattice, {c.learning.iterations} "
              f"iterations, seed {c.learning.seed}, readout {c.readout.method}, "
              f"{c.tracking.controller} for {exp.result.t[-1]:.3g} s at {c.tracking.rate_hz:g} Hz")
    print(side_by_side(comparison.table(TRACK), comparison.names))
    written = []
    for k, exp in enumerate(comparison.experiments):
        paths = [p if k == 0 else beside(p) for p in (out, metrics) if p is not None]
        exp.result.to_csv(paths[0])
        if metrics is not None:
            write_output(paths[1], exp.result.metrics_json(), what="metrics")
        written += map(str, paths)
    print(f"wrote {', '.join(written)}")
    return 0


LEARNED_HERE = ("path", "learning", "readout")
"""The sections that set the lattice learned here when no --trajectory is given."""


def track(
    robot: RobotOptions = ROBOT.left_out,
    tracking: TrackingOptions = TRACKING.left_out,
    motors: MotorOptions = MOTORS.left_out,
    path: PathOptions = PATH.left_out,
    learning: LearningOptions = LEARNING.left_out,
    readout: ReadoutOptions = READOUT.left_out,
    trajectory: Annotated[Path | None, option("traj.csv")] = None,
    out: Annotated[Path, tyro.conf.arg(metavar="track.csv")] = Path("track.csv"),
    metrics: Annotated[Path | None, option("metrics.json")] = None,
    config: Annotated[Path | None, option("FILE.toml")] = None,
) -> int:
    """Simulate the arm's DC-motor joints under PD (or computed-torque) control along a joint
    trajectory.

    Options left out come from --config if given, else the defaults named below (somik's set-up for
    the bundled arm: maxon RE 30 motors behind 100:1 gears, Kp 2000, Kd 20; the paper's Fig. 7 says
    only that a DC motor under PD control drives each joint). Without --trajectory the path is
    learned first (the path, learning and readout options) and its readout is tracked.

    Args:
        trajectory: Joint trajectory to track, a CSV as somik learn --out writes it (default:
            learn with the configuration first and track its readout); its joint columns must
            be the arm's joints.
        out: Where to write the tracked run as CSV (time, reference, angles, velocities,
            voltages, torques and tip position per control tick).
        metrics: Also write the tracking metrics here as JSON.
        config: somik TOML configuration (arm, path, lattice, readout, tracking, motors); a
            comparison's file of two runs (the Compare tab's Download both configs) learns and
            tracks both, each with its own settings (the options merged into the first), and
            prints their metrics side by side; --out and --metrics hold the first run's, the
            second's are written beside them with -second before the suffix.
    """
    from somik.tracking import check_limits, read_trajectory_csv, simulate

    sections = dict(robot=robot, tracking=tracking, motors=motors, path=path,
                    learning=learning, readout=readout)
    options = given(**sections)
    auto = options.get("duration") == "auto"  # worked out from the trajectory, below
    if auto:
        del options["duration"]
    learned = [o.flag for key in LEARNED_HERE for o in SECTIONS[key].options
               if o.name in options]
    if trajectory is not None and learned:
        raise SomikError(
            f"{', '.join(learned)} set{'s' if len(learned) == 1 else ''} the lattice learned "
            "here; it cannot be used with --trajectory (drop one of them)"
        )
    base, second = load_runs(config) if config is not None else (SomikConfig(), None)
    if second is not None and (trajectory is not None or auto):
        raise SomikError(f"--config {config} holds two runs, each learned here with its own "
                         "duration; drop " + ("--trajectory" if trajectory is not None
                                              else "--duration auto (give seconds)"))
    cfg = effective_config(base, **options)
    outputs = {"--out": out, "--metrics": metrics}
    if second is not None:
        outputs.update({f"the second run's {flag}": beside(path) for flag, path in
                        outputs.items() if path is not None})
    check_outputs(
        outputs,
        {"--trajectory": trajectory, "--config": config, "the URDF": cfg.robot.urdf or None},
    )
    on_default_path = cfg.path == PathConfig()
    setup = ArmSetup.load(cfg, warn=lambda m: print(f"somik: warning: {m}", file=sys.stderr))
    cfg, chain = setup.config, setup.chain
    on_default_path &= setup.foreign and trajectory is None
    if second is not None:
        return _track_both(setup, second, out, metrics)
    if trajectory is None:
        traj = _learned_trajectory(setup)
        line = np.array([cfg.path.start, cfg.path.end])
    else:
        traj = read_trajectory_csv(trajectory, chain)
        # the trajectory's own PTP line: from its first sample's tool point to its last's
        # (its s = 0 and s = 1 targets wherever those are reached), not the configured path
        line = chain.tool_position(np.asarray(traj.q)[[0, -1]])
    if auto or (on_default_path and "duration" not in options):
        cfg = _within_limits(cfg, chain, traj, auto)
    t0 = time.perf_counter()
    result = simulate(chain, traj, cfg.tracking, cfg.motors, p_world_line=line)
    elapsed = time.perf_counter() - t0
    too_fast = check_limits(chain, traj.s, traj.q, result.qd_ref, cfg.tracking,
                            cfg.motors).words("--duration auto")
    if too_fast:
        print(f"somik: warning: {too_fast}", file=sys.stderr)
    print(
        f"tracked {chain.n_joints} joints ({cfg.tracking.controller}) for {result.t[-1]:.3g} s "
        f"at {cfg.tracking.rate_hz:g} Hz ({len(result.t)} ticks) in {elapsed:.2f} s"
    )
    for x in view(TRACK):
        if x.key in result.metrics:
            print(f"  {x.label}: {x.format(float(result.metrics[x.key]))}")
    print(
        f"Kp {', '.join(f'{v:.4g}' for v in result.drive.kp)} N m/rad, Kd "
        f"{', '.join(f'{v:.4g}' for v in result.drive.kd)} N m s/rad"
        f"{' (from the arm)' if 'kp' in result.drive.derived else ''}"
    )
    written = [str(out)]
    result.to_csv(out)
    if metrics is not None:
        write_output(metrics, result.metrics_json(), what="metrics")
        written.append(str(metrics))
    print(f"wrote {', '.join(written)}")
    return 0
