"""Schedule search figures (``somik bench --only tune``): ``somik tune`` on the paper's
scenario as a user runs it, its Pareto front and the picked schedule against Table 1 on fresh
seeds.

- Search time: ``somik tune --trials 200 --jobs 2`` (20 with ``quick``) on a fresh SQLite file,
  its default 10 seeds a trial and pruning, as a subprocess: the wall time includes starting
  Python, importing somik, the workers' start and the final comparison on 20 fresh seeds.
  Target: <= 5 minutes for 200 trials on 2 cores. The load average is printed beside it.
- Trials: how many the study holds (each number once), judged on every seed or pruned, and on
  the front.
- The candidates of the pick (``ahead-of-table1``, the default; up to 5) against Table 1 on
  the 20 fresh seeds (1000-1019): how many beat it (better on the neurons within 1 cm, the dead
  units or the spacing CV by more than the 95 % paired interval, worse on none), and the
  winner's paired differences.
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
from somik.config import SomikConfig


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the search figures."""
    import somik

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    trials = 20 if quick else 200
    src = str(Path(somik.__file__).resolve().parents[1])
    paths = [src, *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}
    with tempfile.TemporaryDirectory() as folder:
        url = tune.sqlite_url(str(Path(folder) / "bench.db"))
        load_before = os.getloadavg()[0]
        t0 = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-m", "somik", "tune", "--trials", str(trials), "--jobs", "2",
             "--storage", url, "--study", "bench", "--quiet"],
            env=env, capture_output=True, text=True)
        wall_s = time.perf_counter() - t0
        load_after = os.getloadavg()[0]
        if done.returncode != 0:
            raise RuntimeError(f"somik tune failed: {done.stderr.strip()}")
        study = optuna.load_study(study_name="bench", storage=url)
        config = SomikConfig()
        front = tune.front_of(study, config, tune.TuneConfig())
    assert front is not None
    numbers = sorted(t.number for t in study.trials)
    print(f"somik tune --trials {trials} --jobs 2, paper's scenario: {wall_s:8.1f} s "
          f"(target <= 300 s for 200; load average {load_before:.1f} before, "
          f"{load_after:.1f} after)")
    print(f"trials: {len(numbers)} (each number once: {numbers == list(range(trials))}), "
          f"{len(front.completed)} judged on 10 seeds, "
          f"{len(front.points) - len(front.completed)} pruned, {len(front.front)} on the front")
    print()
    # the temporary folder's name left out: the generated docs read the same from run to run
    print(done.stdout.replace(f"in {tune.safe_url(url)}", "in a temporary SQLite file"))
    outcome = tune.confirm_front(config, front, "ahead-of-table1", tune.TuneConfig())
    winner = outcome.winner
    figures = {
        "search_s": wall_s,
        "trials": float(len(numbers)),
        "judged": float(len(front.completed)),
        "pruned": float(len(front.points) - len(front.completed)),
        "front": float(len(front.front)),
        "candidates": float(len(outcome.confirmations)),
        "confirmed": float(len(outcome.confirmed)),
        "load_before": load_before,
        "load_after": load_after,
    }
    if winner is not None:
        figures["wins"] = 1.0
        for row in winner.rows:
            figures[f"difference[{row.name}]"] = row.difference
    return figures


def main() -> None:
    """Print the search figures."""
    run()


if __name__ == "__main__":
    main()
