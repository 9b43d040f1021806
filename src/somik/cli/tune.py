"""``somik tune``: search the learning schedule with Optuna (see :mod:`somik.tune`).

Examples::

    somik tune --trials 200 --out best.toml --plot front.png
    somik learn --schedule best.toml          # the picked schedule
    somik tune --pick best-spacing-cv --out even.toml   # the same study, another point
    somik tune --storage sqlite:///sweep.db --study arm2 --urdf my_arm.urdf

``--jobs N`` runs N worker processes on the study (one per core by default). Several ``somik
tune`` commands given the same ``--storage`` and ``--study`` work on one study too: each runs
its own ``--trials``. On one machine share the SQLite file; across machines give each the URL
of one PostgreSQL or MySQL database (``postgresql://user:pass@host/db``). An interrupted study
(Ctrl-C, ``kill -9``) keeps every finished trial; the same command goes on with it.
"""

from __future__ import annotations

import os
import resource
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
from somik.tune.report import counted
from somik.tune.stats import Pick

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
    end = "\n" if report.done >= report.total else ""
    seeds = counted(report.seeds, "seed")
    how = f"pruned after {seeds}" if report.pruned else (
        "failed" if report.means is None else f"judged on {seeds}")
    stream.write(
        f"\rtrials [{'#' * filled}{'-' * (width - filled)}] {report.done}/{report.total}  "
        f"trial {report.number} {how}, {report.elapsed_s:.0f} s{' ' * 8}{end}"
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
    jobs: Annotated[int | None, option("N")] = None,
    pick: Annotated[Pick, tyro.conf.arg(metavar="RULE")] = "ahead-of-table1",
    out: Annotated[Path | None, option("best.toml")] = None,
    out_anyway: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False,
    plot: Annotated[Path | None, option("front.png")] = None,
    table: Annotated[Path | None, option("FILE.md")] = None,
    config: Annotated[Path | None, option("FILE.toml")] = None,
    quiet: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False,
) -> int:
    """Search the learning schedule (phase ends, N(t), alpha(t)) with Optuna's
    multi-objective samplers for the configured arm and path; print the Pareto front, pick a
    point and compare it with Table 1 on fresh seeds.

    Each trial learns the path seed by seed, reads every neuron out as a waypoint and tracks
    that under PD control; it is judged on the counts of --objective at once (waypoints: the
    neurons within 1 cm of the path, the dead units, the waypoint spacing CV and the largest
    gap; tracking: those and the PD-tracked RMS joint error). A trial worse than Table 1
    (always trial 0) on a count by more than the seed-to-seed noise and better on none is
    pruned between seeds; the rest are judged on all --seeds. The front is the trials no other
    dominates. --pick ranks the points of it that beat Table 1 on the search's seeds; the best
    --confirm-points of them and Table 1 are then learned on --confirm-seeds fresh seeds, and
    each count's paired difference is reported with its 95 % bootstrap interval and a verdict:
    better, no different or worse. A candidate beats Table 1 when it is better on the neurons
    within 1 cm, the dead units or the spacing CV and worse on none; the winner is chosen only
    among those, and there may be none.

    Options left out come from --config if given, else the defaults named below; the path,
    learning, tracking and motor options set the scenario every trial learns and tracks (its
    learning schedule is the reference the search starts from).

    Args:
        storage: Optuna storage URL of the study: an SQLite file (resumable, shared by the
            processes of one machine) or a PostgreSQL/MySQL URL (shared by many machines).
        study: Study name (default somik-OBJECTIVE); a study belongs to one objective and
            scenario.
        jobs: Worker processes running the trials on the study (default: one per core).
        pick: How the front's points are ranked for the fresh seeds. ahead-of-table1: of the points
            better than Table 1 on a count and at most one standard error worse on any, the
            one ahead by most standard errors summed over the counts; dominates-table1: the
            same among the points no worse than Table 1 on any count; best-within-1cm,
            best-dead-units, best-spacing-cv, best-largest-gap, best-tracking: the best on
            that count among the points better than Table 1 on it and no worse than it within
            their noise on the others.
        out: Write the winner here (a candidate that beat Table 1 on the fresh seeds), as a
            somik TOML configuration (somik learn --schedule or --config, and the app's Load
            config, read it). Without a winner nothing is written and the exit status is 1.
        out_anyway: Without a winner, write the best candidate to --out all the same, its
            comment lines saying it did not beat Table 1 (the exit status is still 1).
        plot: Draw the front here as a PNG (needs matplotlib: pip install 'somik[figures]').
        table: Markdown file whose generated tune block (between its marker lines) is
            rewritten with the front, the picked schedule and its comparison.
        config: somik TOML configuration: arm, path, lattice, run length, tracking.
        quiet: No progress bar.
    """
    import time

    import optuna

    from somik import tune as tuning

    t0, load_start = time.perf_counter(), os.getloadavg()[0]
    cfg = load_config(config) if config is not None else SomikConfig()
    cfg = effective_config(cfg, **given(robot=robot, path=path, learning=learning,
                                        tracking=tracking, motors=motors))
    settings = build(SEARCH, search)
    if jobs is not None and not 1 <= jobs <= 256:
        raise ConfigError(f"--jobs must be in [1, 256], got {jobs}")
    workers = min(jobs or tuning.default_jobs(), settings.trials)
    tuning.stats.check_pick(pick, settings.counts)
    tuning.schedule_of(tuning.REFERENCE_PARAMS, cfg.learning.schedule,
                       cfg.learning.iterations)  # the run can hold the reference's phases
    _check_out(out, {"--config": config, "the URDF": cfg.robot.urdf or None})
    check_outputs({"--plot": plot, "--table": table}, {"--config": config})
    if plot is not None:
        from somik.figures import matplotlib_figure

        matplotlib_figure()  # missing matplotlib: said before the search
    name = study if study is not None else f"somik-{settings.objective}"
    setup = ArmSetup.load(cfg)
    cfg = setup.config
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    where = tuning.safe_url(storage)
    opened = tuning.open_storage(storage)
    the_study = tuning.open_study(cfg, settings, opened, name, where)
    if not quiet:
        print(watch_line(where), file=sys.stderr, flush=True)
    show = not quiet and sys.stderr.isatty()

    def on_trial(report: tuning.TrialReport) -> None:
        if show:
            _bar(sys.stderr, report)

    try:
        if workers > 1:
            ran = tuning.run_jobs(storage, name, cfg, settings, workers, on_trial, setup)
        else:
            ran = 0

            def count(report: tuning.TrialReport) -> None:
                nonlocal ran
                ran += 1
                on_trial(report)

            tuning.search(the_study, cfg, settings, on_trial=count, setup=setup,
                          storage=opened)
    except KeyboardInterrupt:
        sys.stderr.write(f"\ninterrupted: the study {name!r} in {where} keeps every finished "
                         "trial; run the same command to go on\n")
        return 130
    if show:
        sys.stderr.write("\n")
    front = tuning.front_once_reference_done(the_study, cfg, settings)  # another's, maybe
    if front is None:
        raise SomikError(f"the reference trial of study {name!r} has not completed; nothing "
                         "to report")
    search_s = time.perf_counter() - t0
    print(f"study {name!r} in {where}: {len(front.completed)} trials judged on "
          f"{counted(settings.seeds, 'seed')}, {len(front.points) - len(front.completed)} "
          f"pruned early ({ran} run now by {counted(workers, 'worker')} in {search_s:.0f} s)")
    print()
    print(tuning.front_markdown(front))
    candidates = front.candidates(pick, settings.confirm_points)
    outcome, confirm_s, confirm_cpu = None, 0.0, 0.0
    if candidates:
        print(f"candidates of --pick {pick} (the best first on the search's seeds): "
              f"trial{'s' if len(candidates) > 1 else ''} "
              f"{', '.join(str(p.number) for p in candidates)}; each is learned with Table 1 "
              f"on {counted(settings.confirm_seeds, 'fresh seed')}")
        print()
        t1, cpu1 = time.perf_counter(), time.process_time()
        outcome = tuning.confirm_front(cfg, front, pick, settings, setup)
        confirm_s, confirm_cpu = time.perf_counter() - t1, time.process_time() - cpu1
        print(tuning.outcome_markdown(front, outcome))
        print(f"(the confirmation took {confirm_s:.1f} s, {confirm_cpu:.1f} s of processor "
              "time)")
        print()
    winner = outcome.winner if outcome is not None else None
    if winner is not None:
        print(f"--pick {pick}: trial {winner.point.number}")
        print()
        print(tuning.schedule_markdown(winner.point.learning.schedule))
        if settings.options:
            print(tuning.report.choices_line(winner.point))
            print()
        print(tuning.confirmation_markdown(front, winner))
    print(tuning.verdict_line(outcome, front))
    weights = tuning.importance(the_study, settings.counts)
    if weights:
        print()
        for count_name, ranked in weights.items():
            print(f"what mattered for {tuning.COUNTS[count_name].label} (Optuna PED-ANOVA): "
                  + ", ".join(f"{label} {value:.2f}" for label, value in list(
                      ranked.items())[:3]))
    else:
        print(f"(parameter importance is shown once {tuning.IMPORTANCE_MIN_TRIALS} trials are "
              f"judged on every seed; this study has {len(front.completed)})")
    if plot is not None:
        from somik.tune.figure import render_front

        print(f"front: {render_front(front, plot, winner.point if winner else None)}")
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = time.process_time() + children.ru_utime + children.ru_stime
    if table is not None:
        import datetime

        from somik import metrics_table
        from somik.benchmarks.report import machine

        day = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
        how = (f"Generated by `somik tune --trials {settings.trials} --jobs {workers} --pick "
               f"{pick} --table FILE` (objective {settings.objective}, seeds "
               f"{cfg.learning.seed}-{cfg.learning.seed + settings.seeds - 1} in the search, "
               f"sampler seed {settings.sampler_seed}) on {day}, {machine()['processor']}, "
               f"{os.cpu_count()} cores shared with other work, load average "
               f"{load_start:.1f} at the start and {os.getloadavg()[0]:.1f} at the end: the "
               f"search took {search_s:.0f} s and the confirmation of "
               f"{counted(len(candidates), 'candidate')} {confirm_s:.0f} s "
               f"({confirm_cpu:.0f} s of processor time), {time.perf_counter() - t0:.0f} s "
               f"and {cpu_s:.0f} s of processor time in all.")
        text = tuning.results_markdown(front, outcome, how)
        marks = (tuning.report.BEGIN, tuning.report.END)
        print(f"tune results: {metrics_table.update_file(table, text, *marks)}")
    print(f"took {time.perf_counter() - t0:.0f} s ({cpu_s:.0f} s of processor time, the "
          f"workers' included; load average {os.getloadavg()[0]:.1f})")
    if out is None:
        return 0
    if winner is not None:
        note = (f"confirmed: better than Table 1 on {settings.confirm_seeds} fresh seeds "
                f"({', '.join(tuning.COUNTS[n].label for n in winner.verdicts('better'))}), "
                "worse on none")
        write_output(out, tuning.point_toml(cfg, winner.point, name, pick, note),
                     what="--out")
        print(f"picked schedule: {out}")
        return 0
    if not candidates:
        print(f"--out {out} not written: no point for --pick {pick}")
        return 1
    best = outcome.confirmations[0]
    if out_anyway:
        note = (f"NOT CONFIRMED: it did not beat Table 1 on {settings.confirm_seeds} fresh "
                f"seeds ({tuning.report.how_line(best)}); written by --out-anyway")
        write_output(out, tuning.point_toml(cfg, best.point, name, pick, note), what="--out")
        print(f"--out-anyway: {out} holds trial {best.point.number}, which did NOT beat "
              "Table 1 on the fresh seeds (its first lines say so)")
        return 1
    which = ("the one candidate" if len(candidates) == 1 else
             f"none of the {len(candidates)} candidates")
    print(f"--out {out} not written: {which} of --pick {pick} beat Table 1 on "
          f"{counted(settings.confirm_seeds, 'fresh seed')} (--out-anyway writes the best of "
          "them, marked)")
    return 1
