"""Schedule search figures (``somik bench --only tune``): 30 trials x 3 seeds of the paper's
scenario, two processes on one SQLite study, and the tuned schedule against Table 1 and
``unsuitable`` on seeds the search never saw.

- Search time: an in-memory study of the default configuration (10 x 10 lattice, 2x10^4
  iterations, seeds 0-2 per trial), after one warm-up trial so that the JIT kernels are compiled
  or loaded; the time per trial (mean and slowest) and of all 30.
- Two processes: two ``somik tune`` processes started at once on one fresh SQLite file, each
  asked for N trials of the same study (N = 5, 3 with ``quick``); the study then holds 2 N
  completed trials. Their wall time includes starting Python and importing somik.
- Unseen seeds: the best schedule of the 30-trial search, Table 1 (preset ``paper``) and
  ``unsuitable``, each measured on seeds 100-109 (100-102 with ``quick``); the search used 0-2.
  The best is the lowest objective among the trials no worse than Table 1 (trial 0) on the
  neurons within 1 cm, the dead units and the spacing CV on seeds 0-2; printed: how many trials
  were, and whether the best is at least as good as Table 1 on each on the unseen seeds.
  Printed as the table of docs/algorithm.md, with Optuna's parameter importance of the search.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import optuna

from somik import tune
from somik.arms import ArmSetup
from somik.config import SomikConfig


def _two_processes(trials: int) -> tuple[int, float]:
    """Completed trials of one study after two processes each ran ``trials``; wall time, s."""
    import somik

    src = str(Path(somik.__file__).resolve().parents[1])
    paths = [src, *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}
    with tempfile.TemporaryDirectory() as folder:
        url = tune.sqlite_url(str(Path(folder) / "shared.db"))
        command = [sys.executable, "-m", "somik", "tune", "--trials", str(trials), "--seeds", "3",
                   "--storage", url, "--study", "shared", "--quiet"]
        t0 = time.perf_counter()
        workers = [subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE, text=True) for _ in range(2)]
        errors = [w.communicate()[1] for w in workers]
        wall_s = time.perf_counter() - t0
        for w, err in zip(workers, errors, strict=True):
            if w.returncode != 0:
                raise RuntimeError(f"somik tune failed: {err.strip()}")
        study = optuna.load_study(study_name="shared", storage=url)
        done = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    return done, wall_s


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the search figures."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = SomikConfig()
    setup = ArmSetup.load(config)
    settings = tune.TuneConfig(trials=30, seeds=3)
    tune.measure(setup, config.learning)  # compile or load the kernels first

    times: list[float] = []
    study = tune.open_study(config, settings, tune.open_storage(None), "bench")
    t0 = time.perf_counter()
    best = tune.search(study, config, settings, setup=setup,
                       on_trial=lambda r: times.append(r.elapsed_s))
    total_s = time.perf_counter() - t0
    per_trial = [b - a for a, b in zip([0.0, *times[:-1]], times, strict=True)]
    assert best is not None
    print(f"30 trials x 3 seeds, paper's scenario:      {total_s:8.1f} s (target <= 180 s)")
    print(f"time per trial, mean / slowest:            {total_s / len(times):8.2f} s / "
          f"{max(per_trial):.2f} s")
    print(f"best: trial {best.number}, objective {settings.objective} = {best.value:.4g}")
    feasible = [t for t in study.trials if t.constraints and max(t.constraints.values()) <= 0]
    print(f"trials no worse than Table 1 on {', '.join(tune.GUARDED)} (seeds 0-2): "
          f"{len(feasible)} of {len(study.trials)} (trial 0 is Table 1)")

    n = 3 if quick else 5
    done, wall_s = _two_processes(n)
    print(f"two processes x {n} trials on one SQLite study: {done} completed "
          f"(expected {2 * n}) in {wall_s:.1f} s")

    unseen = tuple(range(100, 103 if quick else 110))
    rows = tune.compare(config, tune.reference_candidates(config.learning, best.learning),
                        unseen, settings.objective, setup)
    print()
    print("tuned schedule:")
    print(tune.schedule_markdown(best.learning.schedule))
    print("on seeds the search never saw:")
    print(tune.comparison_markdown(rows, settings.objective, unseen))
    tuned, table_1 = rows[0], rows[1]
    verdict = {
        "objective": tuned.value <= table_1.value,
        "within 1 cm": tuned.quality.within_1cm >= table_1.quality.within_1cm,
        "spacing CV": tuned.quality.spacing_cv <= table_1.quality.spacing_cv,
        "dead units": tuned.quality.dead_units <= table_1.quality.dead_units,
    }
    print("tuned at least as good as Table 1 on unseen seeds: " + ", ".join(
        f"{name} {'yes' if ok else 'NO'}" for name, ok in verdict.items()))
    weights = tune.importance(study)
    print("parameter importance (Optuna PED-ANOVA): " + ", ".join(
        f"{label} {value:.2f}" for label, value in weights.items()))
    figures = {
        "search_30x3_s": total_s,
        "trial_mean_s": total_s / len(times),
        "trial_max_s": max(per_trial),
        "two_process_trials": float(done),
        "two_process_expected": float(2 * n),
        "two_process_wall_s": wall_s,
        "feasible_trials": float(len(feasible)),
        "tuned_at_least_table_1": float(all(verdict.values())),
    }
    for r in rows:
        figures[f"unseen_objective[{r.label}]"] = r.value
    return figures


def main() -> None:
    """Print the search figures."""
    run()


if __name__ == "__main__":
    main()
