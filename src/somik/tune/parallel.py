"""``somik tune --jobs N``: N worker processes on one study in a shared storage.

The parent opens the study first (so its record exists) and runs the queued reference trial
itself: SQLite has no row locks, so two workers asking at once could both be handed the queued
trial and both finish it, one trial counted twice. Each worker then opens the study, runs its
share of the other trials with :func:`somik.tune.search` and sends a
:class:`~somik.tune.TrialReport` per finished trial to the parent, which shows the progress.
A trial is told to the storage when it finishes, so whatever ends the run loses no completed
trial: Ctrl-C (the parent asks the workers to stop; each records its trial in flight as failed,
"stopped"), a killed parent (each worker notices it is orphaned between two slices of its
learning and stops the same way) or a killed worker (its trial in flight is failed by the next
process that opens the study once its heartbeats are :data:`~somik.tune.STALE_AFTER_S` old).
Running the same command again resumes the study.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import queue
import signal
from collections.abc import Callable
from typing import Any

import optuna

from somik.arms import ArmSetup
from somik.config import SomikConfig
from somik.errors import SomikError

from .family import TuneConfig, TuneError
from .search import TrialReport, search
from .storage import open_storage, open_study, safe_url


def default_jobs() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def shares(trials: int, jobs: int) -> list[int]:
    """``trials`` split among ``jobs`` workers as evenly as whole trials allow (no worker
    without a trial)."""
    jobs = max(1, min(jobs, trials))
    return [trials // jobs + (k < trials % jobs) for k in range(jobs)]


def _worker(url: str, name: str, config: SomikConfig, tune: TuneConfig, stop: Any,
            reports: Any, parent: int) -> None:
    """One worker process: its share of the study's trials, each report sent to the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent asks, through ``stop``
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        storage = open_storage(url)
        study = open_study(config, tune, storage, name, safe_url(url))
        search(study, config, tune,
               should_stop=lambda: stop.is_set() or os.getppid() != parent,
               on_trial=reports.put, setup=ArmSetup.load(config), storage=storage)
    except SomikError as exc:
        reports.put(("error", str(exc)))
    reports.put(("done", os.getpid()))


def run_jobs(url: str, name: str, config: SomikConfig, tune: TuneConfig, jobs: int,
             on_trial: Callable[[TrialReport], None] | None = None,
             setup: ArmSetup | None = None) -> int:
    """Run ``tune.trials`` trials of the study ``name`` at ``url`` in ``jobs`` worker processes
    (a queued reference trial in this process first); return how many finished. ``on_trial``
    sees each finished trial with ``done``/``total`` counted over all the processes.
    ``setup``: ``config``'s loaded arm and path, for the reference trial (loaded if None).

    Raises:
        TuneError: a worker could not go on (its one-line message).
        KeyboardInterrupt: Ctrl-C, after the workers stopped (their finished trials kept).
    """
    done, errors = 0, []

    def count(message: TrialReport) -> None:
        nonlocal done
        done += 1
        if on_trial is not None:
            on_trial(TrialReport(message.number, message.means, message.seeds,
                                 message.pruned, done, tune.trials, message.elapsed_s))

    storage = open_storage(url)
    study = open_study(config, tune, storage, name, safe_url(url))
    if study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.WAITING,)):
        search(study, config, dataclasses.replace(tune, trials=1), on_trial=count,
               setup=setup, storage=storage)
    left = tune.trials - done
    if left <= 0:
        return done
    context = multiprocessing.get_context("spawn")
    stop, reports = context.Event(), context.Queue()
    workers = [context.Process(
        target=_worker, name=f"somik-tune-{k}", daemon=True,
        args=(url, name, config, dataclasses.replace(tune, trials=share), stop,
              reports, os.getpid()))
        for k, share in enumerate(shares(left, jobs))]
    for w in workers:
        w.start()
    running = len(workers)
    try:
        while running:
            try:
                message = reports.get(timeout=0.5)
            except queue.Empty:
                if not any(w.is_alive() for w in workers):  # one killed: nothing more comes
                    break
                continue
            if isinstance(message, TrialReport):
                count(message)
            elif message[0] == "error":
                errors.append(message[1])
            else:
                running -= 1
    except KeyboardInterrupt:
        stop.set()
        raise
    finally:
        stop.set()
        for w in workers:
            w.join(timeout=60)
    if errors:
        raise TuneError(errors[0])
    return done

