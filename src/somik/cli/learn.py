"""``somik learn``: learn the PTP path with the SOM, read out a joint trajectory, print metrics.

With no options: the paper's scenario (start (0, 0, 1.0) m, end (0.485, 0, 0.321) m, principal
axis 0 -> 135 deg), a 10 x 10 lattice, Table 1 over 2x10^4 iterations, the refined readout of
100 samples. Every option left out comes from ``--config`` (a somik TOML file) if given, else
from the default; the options are merged into that configuration, which checks them.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated, TextIO

import tyro

from somik import config as config_io
from somik._twin import wait_for_compiles
from somik.arms import ArmSetup
from somik.cli.flags import (
    LEARNING,
    PATH,
    READOUT,
    ROBOT,
    LearningOptions,
    PathOptions,
    ReadoutOptions,
    RobotOptions,
    effective_config,
    given,
)
from somik.cli.options import option
from somik.compare import Comparison, Second, beside, dumps_comparison, load_runs, side_by_side
from somik.config import SomikConfig
from somik.errors import ConfigError
from somik.experiment import Experiment
from somik.metrics import LEARN, to_json, view
from somik.readout import Trajectory, read_out
from somik.schedule import PRESETS
from somik.som import Snapshot, SomEngine, eval_samples_for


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


def run_values(config: SomikConfig, traj: Trajectory, learn_s: float) -> dict[str, object]:
    """What a run measured, as its metrics file holds it: method, branch, run length, learning
    time and the trajectory's metrics."""
    return {
        "method": traj.method,
        "branch": traj.branch,
        "iterations": config.learning.iterations,
        "learn_time_s": learn_s,
        **traj.metrics,
    }


def summary(config: SomikConfig, traj: Trajectory, learn_s: float) -> str:
    """A short human summary of a run: what was learned and read out, then each metric of the
    ``somik learn`` view (:mod:`somik.metrics`) of :func:`run_values` as ``label: value unit``,
    one per line."""
    n = config.learning.rows * config.learning.cols
    values = run_values(config, traj, learn_s)
    head = [
        f"learned {config.learning.rows}x{config.learning.cols} lattice, "
        f"{config.learning.iterations} iterations, seed {config.learning.seed}; dead units "
        f"are counted on {eval_samples_for(n)} evenly spaced path samples",
        f"readout {traj.method}: {len(traj)} samples, "
        + (f"{traj.branch} branch" if traj.branch != "n/a" else "no named branch (general chain)"),
    ]
    lines = [f"  {m.label}: {m.format(float(values[m.key]))}"  # type: ignore[arg-type]
             for m in view(LEARN) if m.key in values]
    return "\n".join([*head, *lines])


def comparison_summary(comparison: Comparison) -> str:
    """The two runs of a comparison: what each learned and read out, then the ``somik learn``
    view's metrics side by side (:func:`somik.compare.side_by_side`)."""
    head = []
    for name, exp in zip(comparison.names, comparison.experiments, strict=True):
        learning = exp.config.learning
        head.append(f"{name}: {learning.rows}x{learning.cols} lattice, {learning.iterations} "
                    f"iterations, seed {learning.seed}, readout {exp.config.readout.method}")
    return "\n".join([*head, side_by_side(comparison.table(LEARN), comparison.names)])


def metrics_json(config: SomikConfig, traj: Trajectory, learn_s: float) -> str:
    """The run's metrics as JSON text (:func:`run_values`)."""
    return to_json(run_values(config, traj, learn_s))


def learn(
    robot: RobotOptions = ROBOT.left_out,
    path: PathOptions = PATH.left_out,
    learning: LearningOptions = LEARNING.left_out,
    readout: ReadoutOptions = READOUT.left_out,
    config: Annotated[Path | None, option("FILE.toml")] = None,
    out: Annotated[Path | None, option("traj.csv")] = None,
    metrics: Annotated[Path | None, option("metrics.json")] = None,
    save_config: Annotated[Path | None, option("FILE.toml")] = None,
    quiet: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False,
    compare: Annotated[str | None, option("PRESET|FILE.toml|SETTING=VALUE,...")] = None,
) -> int:
    """Learn the PTP path with the SOM, read out a joint trajectory and summarise its metrics.

    Options left out come from --config if given, else the defaults named below (the paper's
    scenario and Table 1).

    Args:
        config: somik TOML configuration the options are merged into; a comparison's file
            of two runs (the Compare tab's Download both configs) learns both and prints
            them side by side, as --compare does, the options merged into the first.
        out: Write the trajectory here as CSV (s, joints, x y z, qx qy qz qw of the tool,
            orientation_residual_deg, phi for the paper's arm, reachable, residual_m).
        metrics: Write the metrics here as JSON.
        save_config: Write the effective configuration here as TOML (with a second run,
            both, as one file of two runs that --config reads).
        quiet: No progress bar and no summary.
        compare: Learn a second run beside this one, from the same seed on the same arm and
            path, and print the two runs' metrics side by side (the better marked): a schedule
            preset (unsuitable), a somik TOML file (its learning, readout and tracking), or
            settings (seed=1, readout=lookup), comma-separated after a preset or file. --out
            and --metrics hold the first run's, the second's are written beside them with
            -second before the suffix.
    """
    base, second = load_runs(config) if config is not None else (SomikConfig(), None)
    if second is not None and compare is not None:
        raise ConfigError(f"--config {config} holds two runs and --compare names another "
                          "second run: give one of them")
    if compare is not None:
        second = Second.parse(compare)
    options = given(robot=robot, path=path, learning=learning, readout=readout)
    cfg = effective_config(base, **options)
    schedule = options.get("schedule")
    schedule_file = None if schedule is None or schedule in PRESETS else schedule
    outputs = {"--out": out, "--metrics": metrics}
    if second is not None:  # each run's trajectory and metrics
        outputs.update({f"the second run's {flag}": beside(p) for flag, p in outputs.items()
                        if p is not None})
    config_io.check_outputs(
        {**outputs, "--save-config": save_config},
        {"--config": config, "the URDF": cfg.robot.urdf or None, "--schedule": schedule_file},
    )
    if save_config is not None:
        config_io.dumps_config(cfg)  # a value TOML cannot hold is refused before the run
    setup = ArmSetup.load(cfg, warn=lambda m: print(f"somik: warning: {m}", file=sys.stderr))
    cfg = setup.config
    show = not quiet and sys.stderr.isatty()
    wait_for_compiles()  # a fresh install's compile helper (somik._compile_ahead), if any
    if second is not None:
        comparison = Comparison(Experiment(setup), second)
        comparison.run()
        runs = [(e.config, e.trajectory, s) for e, s in
                zip(comparison.experiments, comparison.learn_s, strict=True)]
        configs = [e.config for e in comparison.experiments]
    else:
        snap, learn_s = run_learning(setup, sys.stderr if show else None)
        runs = [(cfg, read_out(snap, setup.chain, setup.path, cfg.readout), learn_s)]
    for k, (run_cfg, traj, learn_s) in enumerate(runs):
        if out is not None:
            traj.to_csv(out if k == 0 else beside(out))
        if metrics is not None:
            config_io.write_output(metrics if k == 0 else beside(metrics),
                                   metrics_json(run_cfg, traj, learn_s), what="metrics")
    if save_config is not None:  # after the run: a run that fails leaves no config behind
        saved = (dumps_comparison(*configs, comparison.names) if second is not None
                 else config_io.dumps_config(cfg))
        config_io.write_output(save_config, saved, what="config")
    if not quiet and second is not None:
        print(comparison_summary(comparison))
    elif not quiet:
        print(summary(*runs[0]))
    return 0
