"""``somik learn``: learn the PTP path with the SOM, read out a joint trajectory, print metrics.

With no options: the paper's scenario (start (0, 0, 1.0) m, end (0.485, 0, 0.321) m, principal
axis 0 -> 135 deg), a 10 x 10 lattice, Table 1 over 2x10^4 iterations, the refined readout of
100 samples. Every option left out comes from ``--config`` (a somik TOML file) if given, else
from the default; the options are merged into that configuration, which checks them.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Annotated, TextIO

import tyro

from somik import config as config_io
from somik._twin import wait_for_compiles
from somik.arms import ArmSetup, with_robot
from somik.cli.options import (
    PackagePathOption,
    RobotOption,
    ToolFrameOption,
    choices,
    option,
    readout_option,
)
from somik.config import (
    InitialAngles,
    LatticeDistance,
    NeighbourhoodReading,
    Orient,
    ReadoutMethod,
    Realisation,
    RegionShape,
    Sampling,
    SomikConfig,
)
from somik.readout import Trajectory, read_out
from somik.schedule import PRESETS, with_schedule
from somik.som import Snapshot, SomEngine, eval_samples_for


def effective_config(
    base: SomikConfig,
    *,
    start: tuple[float, float, float] | None = None,
    end: tuple[float, float, float] | None = None,
    phi_start: float | None = None,
    phi_end: float | None = None,
    rpy_start: tuple[float, float, float] | None = None,
    rpy_end: tuple[float, float, float] | None = None,
    orient: str | None = None,
    orientation_weight: float | None = None,
    initial_angles: str | None = None,
    rows: int | None = None,
    cols: int | None = None,
    iterations: int | None = None,
    seed: int | None = None,
    schedule: str | None = None,
    sampling: str | None = None,
    cycle_samples: int | None = None,
    neighbourhood_n: str | None = None,
    neighbourhood: str | None = None,
    distance: str | None = None,
    realisation: str | None = None,
    damping: float | None = None,
    readout: str | None = None,
    samples: int | None = None,
    urdf: Path | None = None,
    robot: str | None = None,
    tool_frame: str | None = None,
    package_path: tuple[Path, ...] = (),
) -> SomikConfig:
    """``base`` with every option that is not None replaced (the sections validate them).

    A ``schedule`` without ``iterations`` also sets the run length to the schedule's last
    ``until`` (the length a preset is written for); a preset's name applies the whole preset
    (:func:`~somik.schedule.apply_preset`: its rows and its sample order), and the learning
    options given with it (``sampling``, ``cycle_samples``, ...) then replace the preset's.
    The learning options are :class:`~somik.config.LearningConfig`'s fields of the same names
    (``orientation_weight`` is ``orientation_weight_m_per_rad``).
    """

    def given(**kwargs: object) -> dict[str, object]:
        return {k: v for k, v in kwargs.items() if v is not None}

    path = dataclasses.replace(
        base.path,
        **given(start=start, end=end, phi_start_deg=phi_start, phi_end_deg=phi_end),
    )
    if rpy_start is not None or rpy_end is not None:  # one alone: the other equals it
        path = dataclasses.replace(
            path, rpy_start_deg=rpy_start or rpy_end, rpy_end_deg=rpy_end or rpy_start
        )
    learning_changes = given(
        rows=rows, cols=cols, iterations=iterations, seed=seed, orient=orient,
        orientation_weight_m_per_rad=orientation_weight, initial_angles=initial_angles,
        sampling=sampling, cycle_samples=cycle_samples, neighbourhood_n=neighbourhood_n,
        neighbourhood=neighbourhood, distance=distance, realisation=realisation,
        damping=damping,
    )
    learning = base.learning if schedule is None else with_schedule(base.learning, schedule)
    learning = dataclasses.replace(learning, **learning_changes)
    readout_cfg = dataclasses.replace(base.readout, **given(method=readout, samples=samples))
    base = with_robot(
        base, urdf=urdf, name=robot, tool_frame=tool_frame, package_path=package_path
    )
    return dataclasses.replace(base, path=path, learning=learning, readout=readout_cfg)


def _progress(stream: TextIO, done: int, total: int, width: int = 40) -> None:
    filled = width * done // total
    bar = "#" * filled + "-" * (width - filled)
    end = "\n" if done >= total else ""
    stream.write(f"\rlearning [{bar}] {done}/{total}{end}")
    stream.flush()


def run_learning(
    setup: ArmSetup,
    progress: TextIO | None = None,
    chunks: int = 50,
) -> tuple[Snapshot, float]:
    """Learn the set-up's path with its configuration; with ``progress``, a text bar there,
    the engine stepped in ``chunks`` pieces (one bar update each), else the engine's one-call
    fast path.

    Returns the final snapshot and the learning time in seconds.
    """
    learning = setup.config.learning
    engine = SomEngine(setup.chain, setup.path, learning,
                       model=setup.model(setup.path, learning))
    t0 = time.perf_counter()
    if progress is None:
        snap = engine.run()
    else:
        chunk = max(1, -(-engine.total // chunks))
        _progress(progress, 0, engine.total)
        snap = engine.snapshot()
        while not engine.done:
            snap = engine.step(chunk)
            _progress(progress, engine.iteration, engine.total)
    return snap, time.perf_counter() - t0


def _mm(value_m: float) -> str:
    return f"{1e3 * value_m:.3g} mm"


def summary(config: SomikConfig, traj: Trajectory, learn_s: float) -> str:
    """A short human summary of a run's metrics (a few lines)."""
    m = traj.metrics
    n = config.learning.rows * config.learning.cols
    lines = [
        f"learned {config.learning.rows}x{config.learning.cols} lattice, "
        f"{config.learning.iterations} iterations, seed {config.learning.seed} "
        f"in {learn_s * 1e3:.0f} ms",
        f"lattice: quantisation error {_mm(m.get('quantisation_error_m', 0.0))}, "
        f"topographic error {m.get('topographic_error', 0.0):.2f}, "
        f"dead units {int(m.get('dead_units', 0))}/{n} (neurons that win none of "
        f"{eval_samples_for(n)} evenly spaced path samples)",
        f"waypoints: {int(m['neurons'])} neurons, {100 * m['neurons_within_1cm_fraction']:.0f} % "
        f"within 1 cm of the path, coverage {m['coverage']:.2f} of the path, "
        f"largest gap {m['waypoint_max_gap_s']:.3f}, spacing CV {m['waypoint_spacing_cv']:.2f}",
        f"readout {traj.method}: {len(traj)} samples, "
        + (f"{traj.branch} branch" if traj.branch != "n/a" else "no named branch (general chain)"),
    ]
    if "tip_error_p95_m" in m:
        line = (
            f"tip error (reachable samples): p50 {_mm(m['tip_error_p50_m'])}, "
            f"p95 {_mm(m['tip_error_p95_m'])}, max {_mm(m['tip_error_max_m'])}"
        )
        if "phi_error_max_deg" in m:
            line += f"; principal axis max {m['phi_error_max_deg']:.3g} deg"
        if "orientation_error_max_deg" in m:
            line += (f"; orientation p95 {m['orientation_error_p95_deg']:.3g} deg, "
                     f"max {m['orientation_error_max_deg']:.3g} deg")
        lines.append(line)
    lines.append(
        f"unreachable: {100 * m['unreachable_fraction']:.0f} % of the samples"
        + (
            f" (largest residual {_mm(m['max_unreachable_residual_m'])})"
            if m["unreachable_fraction"] > 0
            else ""
        )
        + f"; largest joint step {m['max_joint_step_rad'] * 57.29577951308232:.2f} deg"
    )
    return "\n".join(lines)


def metrics_json(config: SomikConfig, traj: Trajectory, learn_s: float) -> str:
    """The run's metrics as JSON text (an object: method, branch, learn time and metrics)."""
    data: dict[str, object] = {
        "method": traj.method,
        "branch": traj.branch,
        "iterations": config.learning.iterations,
        "learn_time_s": learn_s,
        **traj.metrics,
    }
    return json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n"


def learn(
    start: Annotated[tuple[float, float, float] | None, option("X Y Z")] = None,
    end: Annotated[tuple[float, float, float] | None, option("X Y Z")] = None,
    phi_start: Annotated[float | None, option("DEG")] = None,
    phi_end: Annotated[float | None, option("DEG")] = None,
    rpy_start: Annotated[tuple[float, float, float] | None, option("ROLL PITCH YAW")] = None,
    rpy_end: Annotated[tuple[float, float, float] | None, option("ROLL PITCH YAW")] = None,
    orient: Annotated[Orient | None, option(choices(Orient))] = None,
    orientation_weight: Annotated[float | None, option("M/RAD")] = None,
    initial_angles: Annotated[InitialAngles | None, option(choices(InitialAngles))] = None,
    rows: Annotated[int | None, option("R")] = None,
    cols: Annotated[int | None, option("C")] = None,
    iterations: Annotated[int | None, option("N")] = None,
    seed: Annotated[int | None, option("S")] = None,
    schedule: Annotated[str | None, option("PRESET_OR_TOML")] = None,
    sampling: Annotated[Sampling | None, option(choices(Sampling))] = None,
    cycle_samples: Annotated[int | None, option("K")] = None,
    neighbourhood_n: Annotated[
        NeighbourhoodReading | None, option(choices(NeighbourhoodReading))
    ] = None,
    neighbourhood: Annotated[RegionShape | None, option(choices(RegionShape))] = None,
    distance: Annotated[LatticeDistance | None, option(choices(LatticeDistance))] = None,
    realisation: Annotated[Realisation | None, option(choices(Realisation))] = None,
    damping: Annotated[float | None, option("M")] = None,
    readout: Annotated[
        ReadoutMethod | None,
        readout_option("How the lattice becomes a trajectory (default refined)."),
    ] = None,
    samples: Annotated[int | None, option("K")] = None,
    urdf: Annotated[Path | None, option("PATH")] = None,
    robot: RobotOption = None,
    tool_frame: ToolFrameOption = None,
    package_path: PackagePathOption = (),
    config: Annotated[Path | None, option("FILE.toml")] = None,
    out: Annotated[Path | None, option("traj.csv")] = None,
    metrics: Annotated[Path | None, option("metrics.json")] = None,
    save_config: Annotated[Path | None, option("FILE.toml")] = None,
    quiet: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False,
) -> int:
    """Learn the PTP path with the SOM, read out a joint trajectory and summarise its metrics.

    Options left out come from --config if given, else the defaults named below (the paper's
    scenario and Table 1).

    Args:
        start: Start point of the path, m (world frame; default the paper's 0 0 1.0).
        end: End point of the path, m (default the paper's 0.485 0 0.321).
        phi_start: Principal axis at the start, degrees from vertical (default 0).
        phi_end: Principal axis at the end, degrees (default 135).
        rpy_start: Tool orientation at the start, degrees: roll, pitch, yaw of the tool frame
            in the world frame (URDF's fixed axes x, y, z); turned at constant speed to the
            end's along the path. Given alone, also the end's. Default: none (arms of 6 or
            more joints keep the orientation they reach the start with from their home pose, the
            paper's arm follows phi).
        rpy_end: Tool orientation at the end, degrees, as --rpy-start; given alone, also the
            start's.
        orient: auto (default): learn the tool's orientation where the arm can (eq. (10) on
            the paper's arm); none: the tool's position only.
        orientation_weight: Where the orientation is learned, how much a turn counts against
            a distance, metres per radian: a neuron's distance to a path sample is
            sqrt(position error^2 + (weight x angle)^2). Default 0.1 (a hand's size: 1 deg
            counts as 1.7 mm).
        initial_angles: Where the neurons' angles start. uniform: the paper's eq. (6), each
            drawn uniformly over its joint's range; middle: drawn in the middle quarter of
            the range; auto (default): uniform, but middle for an arm that learns its tool's
            orientation (from uniform starts a third of the Panda's neurons end against a
            joint limit, off the path).
        rows: Lattice rows (default 10).
        cols: Lattice columns (default 10).
        iterations: Learning iterations (default 20000, or the schedule's length).
        seed: Seed of the initial lattice and of the path samples drawn (default 0).
        schedule: Preset paper (Table 1, the default), fast or unsuitable, or a TOML file.
            A preset also sets how the path samples are presented (unsuitable: in one
            direction only); --sampling and --cycle-samples replace that.
        sampling: How each iteration picks its path point. random (default): anywhere on the
            path, uniformly; cycle: --cycle-samples evenly spaced points from the start to the
            end, again and again (one direction only, the unsuitable preset); sweep: one pass
            from the start to the end over the whole run.
        cycle_samples: Evenly spaced path points of one pass with --sampling cycle (default
            100).
        neighbourhood_n: What the schedule's N(t) measures on the lattice. width (default): the
            side of the square region around the winning neuron (neurons within N/2 move; the
            reading that reproduces the paper's evenly covered trajectory); radius: neurons
            within N move; area: the region holds N neurons; scaled: a width on the paper's
            10 x 10 lattice, scaled to this lattice (docs/algorithm.md measures each).
        neighbourhood: Region shape. hard (default, the paper): every neuron in the region
            moves by alpha; gaussian: by alpha times a Gaussian of its lattice distance (its
            standard deviation the region's half-width).
        distance: Lattice distance of the region. chebyshev (default, the paper): a square;
            euclidean: a disc.
        realisation: How a neuron's move toward the sample becomes joint angles on the paper's
            arm. exact (default): the wrist goes exactly where eq. (4) puts it (closed-form
            two-link IK); dls: one damped least-squares step (always so on other arms).
        damping: Damping of the least-squares steps that move the neurons, m (default 0.05).
        samples: Path samples of the lookup and refined readouts (default 100).
        urdf: URDF of a serial-chain arm (default the bundled arm of the paper).
        robot: A published arm by name, with its tool frame (needs pip install
            'somik[robots]'). Without --start/--end an arm other than the paper's gets a path
            inside its own workspace (see docs/robots.md).
        tool_frame: Link whose origin is the tool point (needed where the URDF branches).
        package_path: Folder searched for the ROS packages the URDF's package:// meshes name
            (also ROS_PACKAGE_PATH); learning needs no mesh, --save-config keeps it for serve.
        config: somik TOML configuration the options are merged into.
        out: Write the trajectory here as CSV (s, joints, x y z, qx qy qz qw of the tool,
            orientation_residual_deg, phi for the paper's arm, reachable, residual_m).
        metrics: Write the metrics here as JSON.
        save_config: Write the effective configuration here as TOML.
        quiet: No progress bar and no summary.
    """
    base = config_io.load_config(config) if config is not None else SomikConfig()
    cfg = effective_config(
        base, start=start, end=end, phi_start=phi_start, phi_end=phi_end,
        rpy_start=rpy_start, rpy_end=rpy_end, orient=orient,
        orientation_weight=orientation_weight, initial_angles=initial_angles, rows=rows,
        cols=cols, iterations=iterations, seed=seed, schedule=schedule, sampling=sampling,
        cycle_samples=cycle_samples, neighbourhood_n=neighbourhood_n,
        neighbourhood=neighbourhood, distance=distance, realisation=realisation,
        damping=damping, readout=readout,
        samples=samples, urdf=urdf, robot=robot, tool_frame=tool_frame,
        package_path=package_path,
    )
    schedule_file = None if schedule is None or schedule in PRESETS else schedule
    config_io.check_outputs(
        {"--out": out, "--metrics": metrics, "--save-config": save_config},
        {"--config": config, "the URDF": cfg.robot.urdf or None, "--schedule": schedule_file},
    )
    if save_config is not None:
        config_io.dumps_config(cfg)  # a value TOML cannot hold is refused before the run
    setup = ArmSetup.load(cfg, warn=lambda m: print(f"somik: warning: {m}", file=sys.stderr))
    cfg = setup.config
    show = not quiet and sys.stderr.isatty()
    wait_for_compiles()  # a fresh install's compile helper (somik._compile_ahead), if any
    snap, learn_s = run_learning(setup, sys.stderr if show else None)
    traj = read_out(snap, setup.chain, setup.path, cfg.readout)
    if out is not None:
        traj.to_csv(out)
    if metrics is not None:
        config_io.write_output(metrics, metrics_json(cfg, traj, learn_s), what="metrics")
    if save_config is not None:  # after the run: a run that fails leaves no config behind
        config_io.save_config(cfg, save_config)
    if not quiet:
        print(summary(cfg, traj, learn_s))
    return 0
