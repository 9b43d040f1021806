"""One IK branch along the path: every readout of 6- and 7-joint arms, against the refined one.

For panda, xarm7 and ur5 (example-robot-data) on two paths, a line + slerp pose path between
the tool poses of two configurations 54 deg apart (a deterministic draw around a non-singular
pose, certified reachable by dense continuation,
:func:`somik.models.pose_refine.reached_densely`) and the arm's default path
(:func:`somik.arms.default_path`), seeds 0-9 (``--quick``: 0-2) of the 10 x 10 lattice with
Table 1 each give the waypoints, lookup and refined readouts, and the lookup holding each
chosen neuron's angles (``lookup-nearest``, the paper's lookup); each is tracked with the drive
derived from the arm (2 s, the defaults). Per readout this prints the largest joint step
between consecutive samples and the tracked RMS joint error, their medians over the seeds, the
number of seeds within the targets (a step at most :data:`STEP_TARGET` times the refined
readout's, an RMS error at most :data:`RMS_TARGET` times its), each seed's ratios to the
refined readout's, and the samples flagged unreachable. The bundled arm's refined, lookup and
waypoint readouts of the paper's path (seed 0) are printed too: its readouts keep their own
elbow branch (the mirror image) and its lookup the nearest neuron's angles, so these figures
do not move with the passes that keep the other arms on one branch and smooth their lookup.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from somik.arms import ArmSetup, published_urdf, robots_data_root, with_robot
from somik.config import READOUT_METHODS, LearningConfig, SomikConfig
from somik.models.pose_refine import pose_path, reached_densely
from somik.path import PtpPath
from somik.readout import read_out
from somik.robot import home_pose, load_chain
from somik.som import SomEngine
from somik.tracking import simulate

STEP_TARGET = 5.0
"""A readout's largest joint step may be at most this many times the refined readout's."""

RMS_TARGET = 2.0
"""A readout's tracked RMS joint error may be at most this many times the refined readout's."""

APART_DEG = 54.0
"""How far apart (rad norm of the joint difference, deg) the pose path's two configurations
are."""

BASES: dict[str, tuple[float, ...] | None] = {
    "panda": None,  # its home pose (the middle of its limits)
    "xarm7": None,
    "ur5": (0.0, -1.2, 1.5, -1.9, -1.57, 0.0),  # its home pose is stretched (singular)
}
"""Where each arm's pose path is drawn around."""


def pose_path_of(name: str, seed: int = 0) -> PtpPath:
    """The certified line + slerp path of the arm ``name``: the first of a seeded sequence of
    draws (a start near the base pose, an end :data:`APART_DEG` away in a random direction,
    both within the limits) that dense continuation follows."""
    chain = load_chain(*published_urdf(name))
    base = BASES[name]
    base = home_pose(chain) if base is None else np.array(base)
    rng = np.random.default_rng(seed)
    weight = LearningConfig().orientation_weight_m_per_rad
    for _ in range(50):
        qa = np.clip(base + 0.15 * rng.standard_normal(chain.n_joints), chain.lower,
                     chain.upper)
        d = rng.standard_normal(chain.n_joints)
        qb = np.clip(qa + np.radians(APART_DEG) * d / np.linalg.norm(d), chain.lower,
                     chain.upper)
        path = pose_path(chain, qa, qb)
        if reached_densely(chain, path, qa, weight):
            return path
    raise RuntimeError(f"{name}: no reachable pose path found")


@dataclasses.dataclass(frozen=True)
class Run:
    """One readout of one lattice, tracked: largest joint step (deg), tracked RMS joint error
    (deg), samples flagged unreachable."""

    step_deg: float
    rms_deg: float
    unreachable: int


VARIANTS: dict[str, dict[str, object]] = {
    **{method: {"method": method} for method in READOUT_METHODS},
    "lookup-nearest": {"method": "lookup", "lookup_angles": "nearest"},
}
"""The readouts measured: every method with the defaults, and the lookup holding each chosen
neuron's angles (the paper's lookup, ``readout.lookup_angles = nearest``)."""


def readouts(setup: ArmSetup, path: PtpPath, seed: int) -> dict[str, Run]:
    """Every readout of :data:`VARIANTS` of the lattice of ``seed`` on ``path``, each tracked."""
    config = setup.config
    learning = dataclasses.replace(config.learning, seed=seed)
    snapshot = SomEngine(setup.chain, path, learning, model=setup.model(path, learning)).run()
    line = np.stack([path.p_world_start, path.p_world_end])
    out = {}
    for name, fields in VARIANTS.items():
        traj = read_out(snapshot, setup.chain, path,
                        dataclasses.replace(config.readout, **fields))
        result = simulate(setup.chain, traj, config.tracking, config.motors, p_world_line=line)
        out[name] = Run(float(np.degrees(traj.metrics["max_joint_step_rad"])),
                        result.metrics["rms_error_deg"], int(np.count_nonzero(~traj.reachable)))
    return out


def table(label: str, runs: list[dict[str, Run]], figures: dict[str, float]) -> None:
    """Print one arm and path's figures over the seeds and add them to ``figures``."""
    ref = [r["refined"] for r in runs]
    print(f"{label} ({len(runs)} seeds): refined step median "
          f"{np.median([r.step_deg for r in ref]):.2f} deg, RMS "
          f"{np.median([r.rms_deg for r in ref]):.3f} deg")
    for method in VARIANTS:
        mine = [r[method] for r in runs]
        step_ok = sum(m.step_deg <= STEP_TARGET * f.step_deg for m, f in zip(mine, ref,
                                                                              strict=True))
        rms_ok = sum(m.rms_deg <= RMS_TARGET * f.rms_deg for m, f in zip(mine, ref, strict=True))
        steps = [m.step_deg for m in mine]
        print(f"  {method:9s} step median {np.median(steps):6.2f} deg (largest "
              f"{max(steps):6.2f}; within {STEP_TARGET:g}x refined on {step_ok}/{len(runs)}), "
              f"RMS median {np.median([m.rms_deg for m in mine]):6.3f} deg (largest "
              f"{max(m.rms_deg for m in mine):.3f}; within {RMS_TARGET:g}x on "
              f"{rms_ok}/{len(runs)}), unreachable {sum(m.unreachable for m in mine)} samples")
        if method != "refined":
            pairs = list(zip(mine, ref, strict=True))
            print("    per seed, step / refined's: "
                  + " ".join(f"{m.step_deg / f.step_deg:.2f}" for m, f in pairs)
                  + "; RMS / refined's: "
                  + " ".join(f"{m.rms_deg / f.rms_deg:.2f}" for m, f in pairs))
        key = f"{label.replace(' ', '_')}_{method}"
        figures[f"{key}_step_median_deg"] = float(np.median(steps))
        figures[f"{key}_step_within_target_seeds"] = float(step_ok)
        figures[f"{key}_rms_within_target_seeds"] = float(rms_ok)


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the figures (``quick``: seeds 0-2 instead of 0-9)."""
    figures: dict[str, float] = {}
    bundled = ArmSetup.load(SomikConfig())
    for method, run_ in readouts(bundled, bundled.path, 0).items():
        print(f"bundled arm, paper's path, seed 0, {method}: largest joint step "
              f"{run_.step_deg:.3f} deg, tracked RMS {run_.rms_deg:.4f} deg, unreachable "
              f"{run_.unreachable}")
        figures[f"bundled_{method}_step_deg"] = run_.step_deg
    if robots_data_root() is None:
        print("example-robot-data is not installed (pip install 'somik[robots]'); skipped")
        return figures
    seeds = range(3 if quick else 10)
    for name in BASES:
        setup = ArmSetup.load(with_robot(SomikConfig(), name=name))
        for label, path in ((f"{name} pose path", pose_path_of(name)),
                            (f"{name} default path", setup.path)):
            table(label, [readouts(setup, path, seed) for seed in seeds], figures)
    return figures


def main() -> None:
    """Print the figures."""
    run()


if __name__ == "__main__":
    main()
