"""Published arms against the bundled one: learning time per iteration and tracking within limits.

For the bundled arm (the paper's planar SOM) and each published arm of ``example-robot-data``
that is installed (panda, ur5, xarm7: general chains, learned by the compiled damped
least-squares step; so100), the same lattice and schedule as the paper (10 x 10, Table 1,
2x10^4 iterations) learn a reachable 0.5 m line (0.25 m for the small so100) from a home pose
of the arm, and this prints:

- the processor time per learning iteration (best of a few whole runs: wall-clock time on a
  shared machine also counts other processes' work) and its ratio to the bundled arm's, whose
  runs are taken in turn with the arm's so that both see the same load (target: at most 3x for
  a 7-joint arm);
- the line solved by damped least squares at 101 samples and tracked in 2 s with the drive
  derived from the arm (gear ratios from the velocity limits, gains from the effective
  inertia), then held 0.5 s: the tracked tip's largest distance from the line (target: 10 mm),
  the peak motor torque against the URDF's effort limit, the control periods beyond a velocity
  limit, the time with a joint on a stop.

The bundled arm tracks the paper's own path and refined readout with somik's gains for it
(Kp 2000, Kd 20; the paper names none).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from somik.arms import ArmSetup, published_urdf, robots_data_root
from somik.config import LearningConfig, MotorConfig, SomikConfig, TrackingConfig
from somik.path import PtpPath
from somik.readout import read_out
from somik.robot import Chain, load_chain
from somik.som import learn
from somik.tracking import JointPath, TrackingResult, simulate

TARGET_RATIO = 3.0
TARGET_LINE_M = 0.010

ARMS: dict[str, tuple[tuple[float, ...], tuple[float, float, float], float]] = {
    # --robot name: (home pose (rad), direction of the line from the home pose's tool point,
    #                its length (m)); URDF and tool frame from somik.arms
    "panda": ((0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785), (0.0, 0.6, -0.8), 0.5),
    "ur5": ((0.0, -1.2, 1.5, -1.9, -1.57, 0.0), (0.0, 0.6, -0.8), 0.5),
    "xarm7": ((0.0, 0.3, 0.0, 1.0, 0.0, 0.7, 0.0), (0.0, 0.6, -0.8), 0.5),
    "so100": ((0.0, 1.5, -1.5, 0.5, 0.0, 0.0), (0.0, 0.6, -0.8), 0.25),
}


def line_trajectory(
    chain: Chain, q_home: np.ndarray, p_end: np.ndarray, samples: int = 101
) -> tuple[JointPath, float]:
    """The straight line from the home pose's tool point to ``p_end`` solved sample by sample
    by damped least squares; the trajectory and its largest tip error, m."""
    p_start = chain.tool_position(q_home)
    s = np.linspace(0.0, 1.0, samples)
    line = p_start + s[:, None] * (p_end - p_start)
    q = np.array(q_home, dtype=float)
    rows = []
    for x in line:
        for _ in range(50):
            J = chain.jacobian(q)[:3]
            step = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(3), x - chain.tool_position(q))
            q = np.clip(q + step, chain.lower, chain.upper)
        rows.append(q.copy())
    q_rows = np.array(rows)
    error = float(np.max(np.linalg.norm(chain.tool_position(q_rows) - line, axis=1)))
    return JointPath(s=s, q=q_rows), error


def seconds_per_iteration(
    runs: list[tuple[Chain, PtpPath, LearningConfig]], repeats: int
) -> list[float]:
    """The processor time per learning iteration of each ``(chain, path, learning)``: the
    best of ``repeats`` whole runs, the runs taken in turn (one of each, again and again), so
    that a ratio of two compares runs made under the same load of the shared machine (wall
    time would add other processes' work; timed one after the other, a change of load between
    them would move the ratio)."""
    for chain, path, learning in runs:  # compile or load the kernels
        learn(chain, path, dataclasses.replace(learning, iterations=300))
    best = [np.inf] * len(runs)
    for _ in range(repeats):
        for k, (chain, path, learning) in enumerate(runs):
            start = time.process_time()
            learn(chain, path, learning)
            best[k] = min(best[k], time.process_time() - start)
    return [b / learning.iterations for b, (_, _, learning) in zip(best, runs, strict=True)]


def _limits_line(result: TrackingResult, chain: Chain) -> str:
    m = result.metrics
    effort = np.asarray(chain.effort_limit)
    peak = np.max(np.abs(result.torque), axis=0)
    worst = int(np.argmax(np.where(np.isfinite(effort), peak / effort, 0.0)))
    return (
        f"peak torque {peak[worst]:.3g} of {effort[worst]:.3g} N m "
        f"({chain.joint_names[worst]}; all joints <= {m['peak_torque_ratio'] * 100:.3g} % of "
        f"their limits), {m['velocity_limit_violations']:.0f} periods beyond a velocity limit, "
        f"a joint on a stop {m['position_limit_fraction'] * 100:.3g} % of the time"
    )


def model_kind(chain: Chain, path: PtpPath) -> str:
    """The kind of arm model the SOM learns ``chain`` with (:meth:`somik.arms.ArmSetup.model`)."""
    return ArmSetup.for_chain(chain).model(path, LearningConfig()).kind


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the figures (``quick``: three timed runs per arm instead of nine)."""
    repeats = 3 if quick else 9
    figures: dict[str, float] = {}
    config = SomikConfig()
    bundled = load_chain()
    paper_path = PtpPath.from_config(config.path)
    paper_run = (bundled, paper_path, config.learning)
    base = seconds_per_iteration([paper_run], repeats)[0]
    figures["bundled_s_per_iteration"] = base
    snapshot = learn(bundled, paper_path, config.learning)
    trajectory = read_out(snapshot, bundled, paper_path, config.readout)
    line = np.array([config.path.start, config.path.end])
    result = simulate(bundled, trajectory, config.tracking, config.motors, p_world_line=line)
    print(f"bundled arm, 4 joints (planar SOM): {base * 1e6:.1f} us per iteration")
    print(f"  paper's path, refined readout, somik's gains for it: tip up to "
          f"{result.metrics['tip_line_deviation_max_m'] * 1e3:.3g} mm from the line (its "
          f"start is out of reach); {_limits_line(result, bundled)}")
    figures["bundled_peak_torque_ratio"] = result.metrics["peak_torque_ratio"]
    for name, (home, direction, length) in ARMS.items():
        if robots_data_root() is None:
            print(f"{name}: example-robot-data is not installed (pip install "
                  "'somik[robots]'); skipped")
            continue
        chain = load_chain(*published_urdf(name))
        q_home = np.array(home)
        p_start = chain.tool_position(q_home)
        p_end = p_start + length * np.asarray(direction) / np.linalg.norm(direction)
        path = PtpPath(p_start, p_end, 0.0, 0.0)
        per_iteration, base_now = seconds_per_iteration(
            [(chain, path, config.learning), paper_run], repeats)
        ratio = per_iteration / base_now  # against the bundled arm's runs made beside them
        joint_path, ik_error = line_trajectory(chain, q_home, p_end)
        result = simulate(chain, joint_path, TrackingConfig(), MotorConfig(),
                          p_world_line=np.stack([p_start, p_end]))
        deviation = result.metrics["tip_line_deviation_max_m"]
        kind = f"{model_kind(chain, path)} model"
        print(f"{name}, {chain.n_joints} joints ({kind}): {per_iteration * 1e6:.1f} us per "
              f"iteration, {ratio:.2f}x the bundled arm's (target <= {TARGET_RATIO:g}x: "
              f"{'met' if ratio <= TARGET_RATIO else 'NOT met'})")
        print(f"  {length:g} m line in 2 s (solved to {ik_error:.1g} m), derived gains: tip up "
              f"to {deviation * 1e3:.3g} mm from the line (target <= {TARGET_LINE_M * 1e3:g} mm:"
              f" {'met' if deviation <= TARGET_LINE_M else 'NOT met'}); "
              f"{_limits_line(result, chain)}")
        drive = result.drive
        print(f"  gear ratios {', '.join(f'{v:.0f}' for v in drive.motors['gear_ratio'])}; "
              f"Kp {', '.join(f'{v:.3g}' for v in drive.kp)} N m/rad; "
              f"Kd {', '.join(f'{v:.3g}' for v in drive.kd)} N m s/rad")
        figures[f"{name}_s_per_iteration"] = per_iteration
        figures[f"{name}_iteration_ratio"] = ratio
        figures[f"{name}_line_deviation_m"] = deviation
        figures[f"{name}_peak_torque_ratio"] = result.metrics["peak_torque_ratio"]
    return figures


def main() -> None:
    """Print the figures."""
    run()


if __name__ == "__main__":
    main()
