"""Readout figures on the paper's scenario: accuracy, continuity, limits, speed of a whole run.

For each seed the default lattice learns the default path (Table 1, 2x10^4 iterations), then
the three readouts run with their defaults, and these targets are checked:

- ``refined``: tip error p95 <= 1e-6 m and principal-axis error <= 0.01 deg on reachable
  samples; no step between consecutive samples larger than the closed-form solution's own step
  between the same two path points (same elbow branch) by more than 1 deg; joint limits kept.
- ``lookup``: tip error p95 <= 0.01 m on reachable samples.
- ``waypoints``: at least 90 % of the neurons within 0.01 m of the path; order monotone in s.

Then the time of a whole default run (learn + refined readout) after a warm-up call.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from somik.arms import ArmSetup
from somik.config import ReadoutConfig, SomikConfig
from somik.models.joints import unwrap
from somik.path import PtpPath
from somik.readout import Trajectory, read_out
from somik.robot import Chain, PlanarArm
from somik.som import learn

TARGETS = {
    "refined_tip_p95_m": 1e-6,
    "refined_phi_max_deg": 0.01,
    "refined_step_excess_deg": 1.0,
    "refined_limit_violation_rad": 0.0,
    "lookup_tip_p95_m": 0.01,
    "waypoints_near_fraction": 0.9,
}
"""The targets; every figure is 'at most' the target except the near fraction."""


def _step_excess_deg(traj: Trajectory, chain: Chain, arm: PlanarArm, path: PtpPath) -> float:
    """Largest amount (deg) by which a step of ``traj`` exceeds the closed-form solution's own
    step between the same two path points, on the trajectory's branch (any joint, every pair
    of consecutive samples, unreachable ones included: there the closed form is the pose
    stretched toward the wrist point)."""
    sign = 1 if traj.branch == "elbow-up" else -1
    _, r, z = path.plane(traj.s, arm.waist_xy, arm.forward_xy, arm.waist_sign)
    theta, _ = arm.ik(r, z, path.phi(traj.s), sign)
    exact = arm.to_q(traj.q[:, arm.waist_index], theta)
    exact = unwrap(exact, chain.lower, chain.upper)
    excess = np.abs(np.diff(traj.q, axis=0)) - np.abs(np.diff(exact, axis=0))
    return math.degrees(float(np.max(excess)))


def _limit_violation(traj: Trajectory, chain: Chain) -> float:
    below = np.max(chain.lower - traj.q, initial=0.0)
    above = np.max(traj.q - chain.upper, initial=0.0)
    return float(max(below, above, 0.0))


def _seed_figures(
    setup: ArmSetup, arm: PlanarArm, seed: int
) -> dict[str, float]:
    config, chain, path = setup.config, setup.chain, setup.path
    learning = dataclasses.replace(config.learning, seed=seed)
    snap = learn(chain, path, learning, model=setup.model(path, learning))
    refined = read_out(snap, chain, path, dataclasses.replace(config.readout, method="refined"))
    lookup = read_out(snap, chain, path, dataclasses.replace(config.readout, method="lookup"))
    waypoints = read_out(snap, chain, path, dataclasses.replace(config.readout,
                                                                method="waypoints"))
    elbow = refined.q[:, arm.planar_indices[1]]
    one_branch = bool(np.all(elbow >= 0.0) or np.all(elbow <= 0.0))
    neuron_dist = np.linalg.norm(
        waypoints.p_tip - path.point(waypoints.s), axis=1
    )  # every kept neuron, at its own projection
    n_neurons = config.learning.rows * config.learning.cols
    return {
        "refined_tip_p95_m": refined.metrics["tip_error_p95_m"],
        "refined_phi_max_deg": refined.metrics["phi_error_max_deg"],
        "refined_step_excess_deg": _step_excess_deg(refined, chain, arm, path),
        "refined_limit_violation_rad": _limit_violation(refined, chain),
        "refined_one_branch": float(one_branch),
        "refined_max_step_deg": math.degrees(refined.metrics["max_joint_step_rad"]),
        "unreachable_fraction": refined.metrics["unreachable_fraction"],
        "branch_replaced": refined.metrics["branch_replaced"],
        "lookup_tip_p95_m": lookup.metrics["tip_error_p95_m"],
        "waypoints_near_fraction": float(np.count_nonzero(neuron_dist <= 0.01)) / n_neurons,
        "waypoints_monotone": float(np.all(np.diff(waypoints.s) >= 0.0)),
        "waypoints_dropped": waypoints.metrics["waypoints_dropped"],
        "waypoint_spacing_cv": waypoints.metrics["waypoint_spacing_cv"],
        "dead_units": refined.metrics["dead_units"],
        "is_elbow_up": float(refined.branch == "elbow-up"),
    }


def run(quick: bool = False) -> dict[str, float]:
    """Print per-seed figures, the summary against the targets, and the whole-run time."""
    config = SomikConfig()
    setup = ArmSetup.load(config)
    chain, path = setup.chain, setup.path
    arm = setup.model(path, config.learning).arm  # the bundled arm's planar view (eq. (8))
    seeds = range(3) if quick else range(10)
    rows = []
    print(
        "seed  branch      ref_tip_p95_m  ref_phi_max_deg  step_excess_deg  lookup_p95_m  "
        "near_frac  monotone  cv    dead"
    )
    for seed in seeds:
        f = _seed_figures(setup, arm, seed)
        rows.append(f)
        branch = "elbow-up" if f["is_elbow_up"] else "elbow-down"
        print(
            f"{seed:4d}  {branch:10s}  {f['refined_tip_p95_m']:13.2e}  "
            f"{f['refined_phi_max_deg']:15.2e}  {f['refined_step_excess_deg']:15.3f}  "
            f"{f['lookup_tip_p95_m']:12.4f}  {f['waypoints_near_fraction']:9.2f}  "
            f"{int(f['waypoints_monotone']):8d}  {f['waypoint_spacing_cv']:.2f}  "
            f"{int(f['dead_units']):4d}",
            flush=True,
        )
    out: dict[str, float] = {}
    print("summary over seeds (worst case; target):")
    for name, target in TARGETS.items():
        values = np.array([r[name] for r in rows])
        if name == "waypoints_near_fraction":
            worst, ok = float(values.min()), bool(values.min() >= target)
            passed = int(np.count_nonzero(values >= target))
            rel = ">="
        else:
            worst, ok = float(values.max()), bool(values.max() <= target)
            passed = int(np.count_nonzero(values <= target))
            rel = "<="
        out[f"{name}_worst"] = worst
        out[f"{name}_seeds_passing"] = float(passed)
        print(
            f"  {name:30s} worst {worst:.3g} (median {float(np.median(values)):.3g}), target "
            f"{rel} {target:g}: {'PASS' if ok else 'FAIL'} ({passed}/{len(rows)} seeds)"
        )
    for name in ("refined_one_branch", "waypoints_monotone"):
        ok = all(r[name] == 1.0 for r in rows)
        out[name] = float(ok)
        print(f"  {name:30s} {'PASS' if ok else 'FAIL'} (all seeds)")
    for name in ("refined_max_step_deg", "unreachable_fraction", "branch_replaced",
                 "dead_units", "waypoint_spacing_cv"):
        values = np.array([r[name] for r in rows])
        out[f"{name}_median"] = float(np.median(values))
        print(f"  {name:30s} median {float(np.median(values)):.3g}, "
              f"range {values.min():.3g} .. {values.max():.3g}")

    # the whole default run: learn + refined readout, after a warm-up (JIT compile, caches)
    readout = ReadoutConfig()
    snap = learn(chain, path, config.learning)
    read_out(snap, chain, path, readout)
    times, ro_times = [], []
    for _ in range(3 if quick else 7):
        t0 = time.perf_counter()
        snap = learn(chain, path, config.learning)
        t1 = time.perf_counter()
        read_out(snap, chain, path, readout)
        t2 = time.perf_counter()
        times.append(t2 - t0)
        ro_times.append(t2 - t1)
    out["whole_run_ms"] = 1e3 * float(np.median(times))
    out["readout_ms"] = 1e3 * float(np.median(ro_times))
    print(
        f"whole default run (learn 2x10^4 + refined readout of 100 samples): "
        f"{out['whole_run_ms']:.1f} ms median (readout {out['readout_ms']:.1f} ms); "
        f"target <= 100 ms: {'PASS' if out['whole_run_ms'] <= 100 else 'FAIL'}"
    )
    return out


def main() -> None:
    run()


if __name__ == "__main__":
    main()
