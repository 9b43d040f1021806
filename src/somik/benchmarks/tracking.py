"""Tracking figures on the paper's scenario: simulation speed and the waypoints/refined contrast.

The default lattice learns the default path (seed 0), the ``waypoints`` and ``refined``
readouts are tracked with the default controller and motors (2 s along the path at 1 kHz, then
the 0.5 s hold), and this prints:

- the numba compile time of the simulation, separately: a fresh process with an empty numba
  cache (not in the quick run), and the first call in this process (usually a cache load);
- the time of a whole ``simulate`` call after that (reference, compiled loop, forward kinematics
  of the result, metrics) and the real-time factor, simulated seconds per wall-clock second
  (target: at least 100);
- the tracking metrics of the two readouts side by side.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from somik.config import SomikConfig
from somik.path import PtpPath
from somik.readout import read_out
from somik.robot import load_chain
from somik.som import learn
from somik.tracking import simulate

TARGET_REALTIME_FACTOR = 100.0

ROWS = (
    ("rms_error_deg", "joint error RMS", "deg", 1.0),
    ("max_error_deg", "joint error max", "deg", 1.0),
    ("tip_ref_deviation_rms_m", "tip from reference RMS", "mm", 1e3),
    ("tip_ref_deviation_max_m", "tip from reference max", "mm", 1e3),
    ("tip_line_deviation_max_m", "tip from PTP line max", "mm", 1e3),
    ("ref_line_deviation_max_m", "reference from line max", "mm", 1e3),
    ("overshoot_m", "overshoot at the end", "mm", 1e3),
    ("settling_time_s", "settling (1 mm band)", "s", 1.0),
    ("final_tip_error_m", "final tip error", "mm", 1e3),
    ("saturation_fraction", "voltage saturated", "%", 100.0),
    ("torque_limited_fraction", "torque at the effort limit", "%", 100.0),
    ("peak_torque_ratio", "peak torque / effort limit", "", 1.0),
)


_COLD = """
import time
import numpy as np
from somik.config import MotorConfig, TrackingConfig
from somik.robot import load_chain
from somik.tracking import JointPath, simulate
chain = load_chain()
chain.tool_position(np.zeros((2, chain.n_joints)))  # the robot's kernels are not ours
trajectory = JointPath(s=np.array([0.0, 1.0]), q=np.zeros((2, chain.n_joints)))
t0 = time.perf_counter()
simulate(chain, trajectory, TrackingConfig(duration_s=0.01, settle_s=0.0), MotorConfig())
print(time.perf_counter() - t0)
"""


def cold_compile_s() -> float:
    """Seconds of the first ``simulate`` call in a new process with an empty numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run([sys.executable, "-c", _COLD], env=env, capture_output=True,
                             text=True, check=True, timeout=600)
    return float(out.stdout.strip().splitlines()[-1])


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the figures (``quick``: 3 timed runs instead of 20)."""
    config = SomikConfig()
    chain = load_chain()
    path = PtpPath.from_config(config.path)
    snapshot = learn(chain, path, config.learning)
    trajectories = {
        method: read_out(snapshot, chain, path, dataclasses.replace(config.readout,
                                                                    method=method))
        for method in ("waypoints", "refined")
    }
    line = np.array([config.path.start, config.path.end])
    tracking, motors = config.tracking, config.motors
    simulated_s = tracking.duration_s + tracking.settle_s

    t0 = time.perf_counter()
    simulate(chain, trajectories["refined"], tracking, motors, p_world_line=line)
    first_s = time.perf_counter() - t0
    times = []
    for _ in range(3 if quick else 20):
        t0 = time.perf_counter()
        simulate(chain, trajectories["refined"], tracking, motors, p_world_line=line)
        times.append(time.perf_counter() - t0)
    median_s, best_s = float(np.median(times)), float(np.min(times))
    figures = {
        "first_call_s": first_s,
        "run_median_s": median_s,
        "realtime_factor_median": simulated_s / median_s,
        "realtime_factor_best": simulated_s / best_s,
    }
    if not quick:
        figures["cold_compile_s"] = cold_compile_s()
        print(f"numba compile of the simulation (empty cache): {figures['cold_compile_s']:.1f} s")
    print(f"first simulate call in this process (compile or cache load): {first_s:.2f} s")
    print(
        f"{simulated_s:g} s simulated at {tracking.rate_hz:g} Hz x {tracking.substeps} RK4 "
        f"substep(s), {chain.n_joints} joints: median {median_s * 1e3:.1f} ms, best "
        f"{best_s * 1e3:.1f} ms over {len(times)} runs"
    )
    ok = figures["realtime_factor_median"] >= TARGET_REALTIME_FACTOR
    print(
        f"real-time factor: median {figures['realtime_factor_median']:.0f}x, best "
        f"{figures['realtime_factor_best']:.0f}x (target >= {TARGET_REALTIME_FACTOR:.0f}x: "
        f"{'met' if ok else 'NOT met'})"
    )

    runs = {
        method: simulate(chain, traj, tracking, motors, p_world_line=line)
        for method, traj in trajectories.items()
    }
    results = {method: run.metrics for method, run in runs.items()}
    drive = runs["refined"].drive
    print(
        f"default scenario, Kp {', '.join(f'{v:g}' for v in drive.kp)} Kd "
        f"{', '.join(f'{v:g}' for v in drive.kd)}, {tracking.duration_s:g} s "
        f"path + {tracking.settle_s:g} s hold:"
    )
    print(f"  {'':28s} {'waypoints':>10s} {'refined':>10s}")
    for key, label, unit, scale in ROWS:
        cells = [results[m][key] * scale for m in ("waypoints", "refined")]
        name = f"{label} ({unit})" if unit else label
        print(f"  {name:28s} {cells[0]:10.3g} {cells[1]:10.3g}")
        for method in ("waypoints", "refined"):
            figures[f"{method}_{key}"] = results[method][key]
    return figures


def main() -> None:
    """Print the tracking figures."""
    run()


if __name__ == "__main__":
    main()
