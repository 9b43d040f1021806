"""The pose model: the tool's orientation learned and read out on published arms.

- panda and ur5 on a line + slerp path between the tool poses of two configurations near a
  non-singular pose, certified reachable by dense continuation
  (:func:`somik.models.pose_refine.reached_densely`): the learned lattice's orientation error
  (median over the neurons within 1 cm of the path, each against the path's orientation at its
  nearest point), the refined readout's tip and orientation error (p95) and largest joint step;
- so100 asked for an orientation it cannot reach (its home pose's tool turned 90 deg about the
  vertical, kept along its default path): the share of samples flagged and their residuals;
- the processor time per learning iteration of the pose model and of the point model
  (``orient = "none"``) on panda's default path, 10 x 10 lattice, Table 1.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from somik.arms import ArmSetup, published_urdf, robots_data_root, with_robot
from somik.benchmarks.arms import seconds_per_iteration
from somik.config import LearningConfig, ReadoutConfig, SomikConfig
from somik.models.pose_refine import pose_path, reached_densely
from somik.orientation import exp_map, matrix_to_rpy_deg, rotation_error_angle
from somik.path import PtpPath
from somik.readout import read_out
from somik.robot import home_pose, load_chain
from somik.som import SomEngine

BASES: dict[str, tuple[float, ...] | None] = {
    "panda": None,  # its home pose (the middle of its limits)
    "ur5": (0.0, -1.2, 1.5, -1.9, -1.57, 0.0),  # its home pose is stretched (singular)
}
"""Where the benchmark paths start from, per arm."""

SEEDS = {"panda": 1, "ur5": 2}
"""The seed of each arm's path (two configurations 0.25 rad per joint around the base)."""

WEIGHT = LearningConfig().orientation_weight_m_per_rad


def _certified(name: str) -> tuple[object, PtpPath]:
    chain = load_chain(*published_urdf(name))
    base = BASES[name]
    base = home_pose(chain) if base is None else np.array(base)
    rng = np.random.default_rng(SEEDS[name])
    qa, qb = (np.clip(base + 0.25 * rng.standard_normal(chain.n_joints), chain.lower,
                      chain.upper) for _ in range(2))
    path = pose_path(chain, qa, qb)
    if not reached_densely(chain, path, qa, WEIGHT):
        raise RuntimeError(f"{name}: the benchmark path is not reachable")
    return chain, path


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the figures (``quick``: two timed runs instead of five)."""
    figures: dict[str, float] = {}
    if robots_data_root() is None:
        print("example-robot-data is not installed (pip install 'somik[robots]'); skipped")
        return figures
    for name in BASES:
        chain, path = _certified(name)
        snap = SomEngine(chain, path, LearningConfig()).run()
        q = snap.q.reshape(-1, chain.n_joints)
        T = chain.fk(q)[:, -1]
        s, dist = snap.model.project(T[:, :3, 3], path)
        near = dist <= 0.01
        angle = np.degrees(rotation_error_angle(path.R_world_tool(s), T[:, :3, :3]))
        m = read_out(snap, chain, path, ReadoutConfig()).metrics
        turn = np.degrees(rotation_error_angle(path.R_world_end, path.R_world_start))
        lattice = float(np.median(angle[near])) if near.any() else float("nan")
        print(f"{name}: {path.length:.3f} m line turning the tool {turn:.1f} deg (certified); "
              f"{near.sum()} of {len(q)} neurons within 1 cm, their orientation error median "
              f"{lattice:.3g} deg")
        print(f"  refined: tip p95 {m['tip_error_p95_m']:.2g} m (target <= 1e-6), orientation "
              f"p95 {m['orientation_error_p95_deg']:.2g} deg (target <= 0.01), largest joint "
              f"step {np.degrees(m['max_joint_step_rad']):.2f} deg (target <= 10), "
              f"unreachable {m['unreachable_fraction']:.0%}")
        figures[f"{name}_lattice_orientation_error_deg"] = lattice
        figures[f"{name}_tip_error_p95_m"] = m["tip_error_p95_m"]
        figures[f"{name}_orientation_error_p95_deg"] = m["orientation_error_p95_deg"]
        figures[f"{name}_max_joint_step_deg"] = float(np.degrees(m["max_joint_step_rad"]))
    so100 = ArmSetup.load(with_robot(SomikConfig(), name="so100"))
    chain = so100.chain
    R_home = chain.fk(home_pose(chain)[None])[0, -1, :3, :3]
    rpy = matrix_to_rpy_deg(exp_map([0.0, 0.0, np.pi / 2]) @ R_home)
    config = dataclasses.replace(so100.default_path, rpy_start_deg=rpy, rpy_end_deg=rpy)
    path = PtpPath.from_config(config)
    traj = read_out(SomEngine(chain, path, LearningConfig()).run(), chain, path,
                    ReadoutConfig())
    flagged = float(np.mean(~traj.reachable))
    print(f"so100, tool turned 90 deg about the vertical from its home pose's: {flagged:.0%} "
          f"of the samples flagged unreachable, orientation residual "
          f"{traj.orientation_residual_deg.min():.1f}-{traj.orientation_residual_deg.max():.1f}"
          f" deg, tip residual up to {traj.residual_m.max() * 1e3:.2f} mm")
    figures["so100_unreachable_fraction"] = flagged
    figures["so100_orientation_residual_min_deg"] = float(traj.orientation_residual_deg.min())
    panda = ArmSetup.load(with_robot(SomikConfig(), name="panda"))
    chain, path = panda.chain, panda.path
    pose, point = seconds_per_iteration(
        [(chain, path, LearningConfig(orient=orient)) for orient in ("auto", "none")],
        3 if quick else 9)
    print(f"panda, 10 x 10 lattice, Table 1: {pose * 1e6:.1f} us per iteration learning the "
          f"pose, {point * 1e6:.1f} us the tool point only ({pose / point:.2f}x)")
    figures["panda_pose_s_per_iteration"] = pose
    figures["panda_point_s_per_iteration"] = point
    return figures


def main() -> None:
    """Print the figures."""
    run()


if __name__ == "__main__":
    main()
