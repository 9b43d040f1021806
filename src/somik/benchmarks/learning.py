"""Learning speed: the somik SOM against MiniSom on the same lattice and the same samples.

Measured: iterations per second of a whole default run (the paper's scenario,
10 x 10 lattice, Table 1, 2x10^4 iterations) of :func:`somik.som.learn`, against MiniSom
(the ``bench`` extra) training a 10 x 10 map on the same 2x10^4 wrist targets with its own
``train`` (bubble neighbourhood, one sample per iteration, in the order drawn); their ratio; the
wall-clock time of the whole run after warm-up; and the first-call cost of the JIT kernels, both
cold (compiled from scratch, in a fresh process with an empty numba cache) and warm (a fresh
process loading them from the on-disk cache). The quality of the run (quantisation and
topographic error, dead units) is printed for seeds 0..9 (0..2 with ``quick``).

somik's iteration does more than MiniSom's: besides the best-matching unit and the neighbourhood
update it maps each update into joint space (the closed-form two-link step of eq. (4),
joint limits, eq. (10)); both include their metrics-free training loop only, except that
somik's run also records its metrics history.

The kernel alone against MiniSom at every lattice size is ``somik bench --only kernel``
(:mod:`somik.benchmarks.kernel`); ``somik learn`` and ``somik serve`` from an empty numba cache
against a warm one are ``somik bench --only startup`` (:mod:`somik.benchmarks.startup`).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from somik.config import LearningConfig, PathConfig
from somik.path import PtpPath
from somik.robot import load_chain
from somik.som import SomEngine, learn

_FIRST_CALL = """
import time
t0 = time.perf_counter()
from somik.config import LearningConfig, PathConfig
from somik.path import PtpPath
from somik.robot import load_chain
from somik.som import learn
chain, path = load_chain(), PtpPath.from_config(PathConfig())
t1 = time.perf_counter()
learn(chain, path, LearningConfig(iterations=300))
t2 = time.perf_counter()
learn(chain, path, LearningConfig(iterations=300))
t3 = time.perf_counter()
print((t2 - t1) - (t3 - t2))
"""


def _first_call_s(cache_dir: str | None) -> float:
    """Extra time of the first small run in a fresh process (JIT compile or cache load), s."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run(
        [sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def _minisom_rate(targets: np.ndarray, seed: int) -> float:
    from minisom import MiniSom

    som = MiniSom(
        10, 10, 2, sigma=3.0, learning_rate=0.35, neighborhood_function="bubble", random_seed=seed
    )
    start = time.perf_counter()
    som.train(targets, len(targets))
    return len(targets) / (time.perf_counter() - start)


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the learning figures."""
    repeats = 3 if quick else 10
    chain = load_chain()
    path = PtpPath.from_config(PathConfig())
    cfg = LearningConfig()

    # warm (or compile) the kernels in this process first, then time whole runs
    learn(chain, path, LearningConfig(iterations=300))
    run_s = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        learn(chain, path, cfg)
        run_s = min(run_s, time.perf_counter() - start)
    somik_rate = cfg.iterations / run_s

    # the same 2x10^4 wrist targets the default run draws, for MiniSom
    engine = SomEngine(chain, path, cfg)
    targets = engine.targets(engine.planned_samples()).match
    minisom_rate = max(_minisom_rate(targets, seed) for seed in range(max(1, repeats // 3)))

    with tempfile.TemporaryDirectory() as empty_cache:
        cold_s = _first_call_s(empty_cache)
    warm_s = _first_call_s(None)

    print(
        f"somik, whole default run (2x10^4 iterations):  {run_s * 1e3:8.1f} ms (target <= 100"
        " ms with readout)"
    )
    print(f"somik iterations/s:                            {somik_rate:10.0f}")
    print(f"MiniSom iterations/s (same samples, 10x10):    {minisom_rate:10.0f}")
    print(f"ratio (target >= 5x):                          {somik_rate / minisom_rate:10.1f} x")
    print(f"first call, cold JIT compile:                  {cold_s:10.2f} s")
    print(f"first call, numba cache on disk:               {warm_s:10.2f} s")
    figures = {
        "run_s": run_s,
        "somik_iterations_per_s": somik_rate,
        "minisom_iterations_per_s": minisom_rate,
        "speed_ratio": somik_rate / minisom_rate,
        "compile_cold_s": cold_s,
        "compile_cached_s": warm_s,
    }
    seeds = range(3 if quick else 10)
    quality = np.array(
        [
            (snap.quantisation_error, snap.topographic_error, snap.dead_units)
            for snap in (learn(chain, path, LearningConfig(seed=k)) for k in seeds)
        ]
    )
    for k, (qe, te, dead) in zip(seeds, quality, strict=True):
        print(
            f"seed {k}: quantisation error {qe * 1e3:6.2f} mm, topographic error {te:5.3f}, "
            f"dead units {dead:3.0f}"
        )
    figures["quantisation_error_seed0_m"] = float(quality[0, 0])
    figures["topographic_error_seed0"] = float(quality[0, 1])
    figures["dead_units_seed0"] = float(quality[0, 2])
    figures["quantisation_error_mean_m"] = float(quality[:, 0].mean())
    return figures


def main() -> None:
    """Print the learning figures."""
    run()


if __name__ == "__main__":
    main()
