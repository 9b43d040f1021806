"""``somik tune``: search the learning schedule with Optuna (see :mod:`somik.tune`).

Examples::

    somik tune --trials 30 --seeds 3 --out best.toml
    somik learn --schedule best.toml          # the tuned schedule
    somik tune --storage sqlite:///sweep.db --study arm2 --urdf my_arm.urdf

Several ``somik tune`` processes given the same ``--storage`` and ``--study`` work on one
study: each runs its own ``--trials``. On one machine share the SQLite file; across machines
give each the URL of one PostgreSQL or MySQL database (``postgresql://user:pass@host/db``).
"""

from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path
from typing import Annotated, TextIO

import tyro

from somik.arms import ArmSetup
from somik.cli.flags import (
    LEARNING,
    MOTORS,
    PATH,
    ROBOT,
    TRACKING,
    LearningOptions,
    MotorOptions,
    PathOptions,
    RobotOptions,
    TrackingOptions,
    build,
    effective_config,
    given,
    section,
)
from somik.cli.options import option
from somik.config import SomikConfig, check_outputs, load_config, write_output
from somik.errors import ConfigError, SomikError
from somik.tune import TrialReport, TuneConfig

DEFAULT_STORAGE = "sqlite:///somik-tune.db"
"""The study storage when --storage is not given: an SQLite file in the current folder."""


def _check_out(out: Path | None, inputs: dict[str, str | Path | None]) -> None:
    """Refuse an --out that cannot be written before the search (the project's output checks,
    and a folder this process may write a new file in)."""
    check_outputs({"--out": out}, inputs)
    if out is None or out.exists():
        return
    folder = out.absolute().parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {out} cannot be written: no permission to write in {folder}")


def _bar(stream: TextIO, report: TrialReport, width: int = 30) -> None:
    filled = width * min(report.done, report.total) // report.total
    best = "-" if report.best_value is None else f"{report.best_value:.4g} (trial " \
        f"{report.best_number})"
    per_trial = report.elapsed_s / max(report.done, 1)
    end = "\n" if report.done >= report.total else ""
    stream.write(
        f"\rtrials [{'#' * filled}{'-' * (width - filled)}] {report.done}/{report.total}  "
        f"best {best}  {per_trial:.2f} s/trial{end}"
    )
    stream.flush()


def watch_line(where: str) -> str:
    """How to watch the study live in a browser (``where``: its storage URL, password hidden)."""
    return (f"somik: watch this study live with: optuna-dashboard {shlex.quote(where)}  "
            "(pip install 'somik[dashboard]'; it serves http://127.0.0.1:8080)")


SEARCH = section(TuneConfig)
"""``--trials``, ``--seeds``, ``--objective``, ...: :class:`~somik.tune.TuneConfig`'s fields."""

SearchOptions = SEARCH.annotation


def tune(
    search: SearchOptions = SEARCH.left_out,
    robot: RobotOptions = ROBOT.left_out,
    path: PathOptions = PATH.left_out,
    learning: LearningOptions = LEARNING.left_out,
    tracking: TrackingOptions = TRACKING.left_out,
    motors: MotorOptions = MOTORS.left_out,
    storage: Annotated[str, tyro.conf.arg(metavar="URL")] = DEFAULT_STORAGE,
    study: Annotated[str | None, option("NAME")] = None,
    out: Annotated[Path | None, option("best.toml")] = None,
    config: Annotated[Path | None, option("FILE.toml")] = None,
    quiet: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False,
) -> int:
    """Search the learning schedule (phase ends, N(t), alpha(t)) with Optuna for the configured
    arm and path; print the best schedule against Table 1 on the same seeds.

    Each trial learns the path on --seeds seeds, reads every neuron out as a waypoint and
    tracks that under PD control. Objectives (lower is better, means over the seeds):
    waypoints = the fraction of neurons more than 1 cm off the path + the fraction of dead
    units + the waypoint spacing CV + 10 x the largest waypoint gap (in s); tracking =
    waypoints + the PD-tracked RMS joint error in degrees; spacing = the spacing CV alone.
    The best is the lowest objective among the trials no worse than the configured schedule
    (Table 1 by default, always the study's first trial) on the neurons within 1 cm, the dead
    units and the spacing CV, on the same seeds.

    Options left out come from --config if given, else the defaults named below; the path,
    learning, tracking and motor options set the scenario every trial learns and tracks (its
    learning schedule is the reference the search starts from).

    Args:
        storage: Optuna storage URL of the study: an SQLite file (resumable, shared by the
            processes of one machine) or a PostgreSQL/MySQL URL (shared by many machines).
        study: Study name (default somik-OBJECTIVE); a study belongs to one objective and
            scenario.
        out: Write the best schedule here, as a somik TOML configuration (somik learn
            --schedule or --config, and the app's Load config, read it).
        config: somik TOML configuration: arm, path, lattice, run length, tracking.
        quiet: No progress bar.
    """
    import optuna

    from somik import tune as tuning

    cfg = load_config(config) if config is not None else SomikConfig()
    cfg = effective_config(cfg, **given(robot=robot, path=path, learning=learning,
                                        tracking=tracking, motors=motors))
    settings = build(SEARCH, search)
    objective = settings.objective
    tuning.schedule_of(tuning.REFERENCE_PARAMS, cfg.learning.schedule,
                       cfg.learning.iterations)  # the run can hold the reference's phases
    _check_out(out, {"--config": config, "the URDF": cfg.robot.urdf or None})
    name = study if study is not None else f"somik-{objective}"
    setup = ArmSetup.load(cfg)
    cfg = setup.config
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    where = tuning.safe_url(storage)
    the_study = tuning.open_study(cfg, settings, tuning.open_storage(storage), name, where)
    if not quiet:
        print(watch_line(where), file=sys.stderr, flush=True)
    show = not quiet and sys.stderr.isatty()
    told: list[int] = []  # the trials this process finished

    def on_trial(report: tuning.TrialReport) -> None:
        told.append(report.number)
        if show:
            _bar(sys.stderr, report)

    best = tuning.search(the_study, cfg, settings, on_trial=on_trial, setup=setup)
    if show:
        sys.stderr.write("\n")
    if best is None:
        raise SomikError(f"no trial of study {name!r} completed; nothing to report")
    print(
        f"study {name!r} in {where}: {len(the_study.trials)} trials "
        f"({len(told)} by this process); best: trial {best.number}, "
        f"objective {objective} = {best.value:.4g}"
    )
    print()
    print(tuning.schedule_markdown(best.learning.schedule))
    if settings.options:
        print("lattice choices: " + ", ".join(
            f"{n} = {getattr(best.learning, n)}" for n in tuning.OPTION_FIELDS))
        print()
    seed_list = settings.seed_list(cfg.learning)
    rows = tuning.compare(
        cfg, tuning.reference_candidates(cfg.learning, best.learning, f"tuned (trial "
                                         f"{best.number})"),
        seed_list, objective, setup,
    )
    print(tuning.comparison_markdown(rows, objective, seed_list))
    weights = tuning.importance(the_study)
    if weights:
        print("parameter importance (Optuna PED-ANOVA): " + ", ".join(
            f"{label} {value:.2f}" for label, value in weights.items()))
    if out is not None:
        write_output(out, tuning.best_toml(cfg, best, name, objective), what="--out")
        print(f"best schedule: {out}")
    return 0
