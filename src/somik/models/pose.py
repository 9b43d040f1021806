"""The pose model: any serial chain learning its tool's position and orientation.

A neuron holds every actuated joint ``q (N, n)``; what competes (eq. (9) generalised) is its tool
pose, the point and the orientation, at the distance ``|p_t - p|^2 + w^2 angle(R_t R^T)^2``
(``w = learning.orientation_weight_m_per_rad``), and a learning step moves the pose toward the
target by alpha (eq. (4) and (10) generalised: the point linearly, the orientation along the
slerp) with one damped least-squares step of the 6-D Jacobian (:mod:`somik._pose_kernels`,
docs/algorithm.md). The orientation targets are the path's (``path.rpy_start_deg`` /
``rpy_end_deg``), or, where the path gives none, the orientation the tool has when the arm reaches
the path's start from its home pose (:func:`somik.robot.home_pose`), kept along the whole path
(:meth:`PoseModel.kept_orientation`).

The readout refines the 6-D residual by damped least squares with continuation along the path
(:mod:`somik.models.pose_refine`); a sample is reachable when the tool point is within
``readout.reach_tolerance_m`` of its target and ``w`` times the orientation's angle is too. An arm
that cannot reach an orientation (fewer than six joints, a joint limit) gets the nearest pose,
flagged, its residuals reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from somik import _pose_kernels as pk
from somik.models.base import ArmModel, Neurons, ShouldStop, Targets
from somik.models.joints import stop_if_asked, unwrap
from somik.models.point import PointModel
from somik.models.pose_refine import continue_along, reachable_poses, refine_poses
from somik.orientation import rotation_error_angle
from somik.robot import Chain, home_pose, position_ik

if TYPE_CHECKING:
    from somik.config import LearningConfig, ReadoutConfig
    from somik.path import PtpPath


@dataclass(frozen=True, eq=False)
class PoseTargets(Targets):
    """:class:`~somik.models.base.Targets` whose ``R_world_tool (K, 3, 3)`` is always given;
    ``match (K, 12)`` are the pose rows of :mod:`somik._pose_kernels`."""


class PoseModel(ArmModel):
    """The tool-pose model of any chain (see the module docstring).

    Args:
        chain: the arm.
        weight: w, m/rad, the orientation's weight (``learning.orientation_weight_m_per_rad``).
    """

    kind = "pose"
    step_cost = 8
    """A pose neuron is compared on 12 numbers (the planar model's on 2): the lattice metrics
    of a pose neuron cost some 8 planar ones, and the SOM measures and learns that many times
    fewer per slice. Its learning step alone is a 6 x 6 solve and the forward kinematics of
    the chain (``somik bench --only arms`` measures it against the planar model's)."""
    orientation_inputs = ("rpy_start_deg", "rpy_end_deg")
    initial_angles = "middle"
    """From eq. (6)'s uniform starts a third of panda's neurons end against a joint limit,
    their tool turned tens of degrees from the path's, and half the lattice is dead; from the
    middle quarter of the range all reach the path (docs/algorithm.md, the tool's
    orientation)."""

    def __init__(self, chain: Chain, weight: float) -> None:
        self.chain = chain
        self.weight = float(weight)
        self.lower = np.asarray(chain.lower, dtype=float)
        self.upper = np.asarray(chain.upper, dtype=float)
        self._scale = pk.row_scale(self.weight)
        self._point = PointModel(chain)  # the same chain's projections and snapshot positions
        self._kept: tuple[PtpPath, np.ndarray] | None = None

    def kept_orientation(self, path: PtpPath) -> np.ndarray:
        """The orientation kept along a path that gives none, ``(3, 3)``: the tool's when the
        arm reaches the path's start from its home pose (:func:`somik.robot.home_pose`, the
        tool point moved there by damped least squares, :func:`somik.robot.position_ik`)."""
        if self._kept is None or self._kept[0] is not path:
            q = position_ik(self.chain, home_pose(self.chain), path.p_world_start)
            self._kept = (path, self.chain.fk(q[None])[0, -1, :3, :3])
        return self._kept[1]

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.chain
        return (np.ascontiguousarray(c.T_parent_joint), np.ascontiguousarray(c.axes),
                np.ascontiguousarray(c.T_last_tool))

    # ----------------------------------------------------------------------------------------
    # learning

    def targets(self, path: PtpPath, s: np.ndarray) -> PoseTargets:
        """The world path points and the path's orientations (else the home pose's)."""
        s = np.asarray(s, dtype=float)
        p = path.point(s)
        if path.has_orientation:
            R = path.R_world_tool(s)
            match = pk.pose_rows(p, R, self.weight)
        else:  # one orientation for every sample: a read-only view of it (no copies)
            R_kept = self.kept_orientation(path)
            R = np.broadcast_to(R_kept, (len(s), 3, 3))
            match = np.empty((len(s), pk.POSE_WIDTH))  # pose_rows(p, R), one rotation row
            match[:, :3] = p
            match[:, 3:] = self._scale * R_kept.reshape(9)
        return PoseTargets(s=s, p_world=p, match=match, tip=p, R_world_tool=R)

    def weights(self, state: np.ndarray) -> np.ndarray:
        """The tool pose row of every neuron, ``(N, n) -> (N, 12)``."""
        q = np.require(state, np.float64, ("C",))
        return pk.tool_poses(q, *self._arrays(), self._scale)

    def tips(self, state: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """The tool points: the first three numbers of each pose row."""
        return np.ascontiguousarray(weights[:, :3])

    def learn(
        self,
        state: np.ndarray,
        weights: np.ndarray,
        grid: np.ndarray,
        targets: Targets,
        radius: np.ndarray,
        alpha: np.ndarray,
        learning: LearningConfig,
    ) -> int:
        """Eq. (9) on the pose, eq. (4)/(10) by one 6-D damped least-squares step."""
        return pk.train_pose(
            state, weights, grid, *self._arrays(), self.lower, self.upper,
            np.ascontiguousarray(targets.match, dtype=float), np.asarray(radius, dtype=float),
            np.asarray(alpha, dtype=float), learning.distance == "euclidean",
            learning.neighbourhood == "gaussian", float(learning.damping), self.weight,
        )

    def joint_q(self, state: np.ndarray, tips: np.ndarray, eval_targets: Targets) -> np.ndarray:
        """The neurons' own joint vectors (a copy)."""
        return state.copy()

    def lattice_positions(
        self, q: np.ndarray, state: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        return self._point.lattice_positions(q, state)

    # ----------------------------------------------------------------------------------------
    # readout

    def neurons(
        self, q: np.ndarray, path: PtpPath, readout: ReadoutConfig, should_stop: ShouldStop = None
    ) -> Neurons:
        """Every neuron as learned (no named branch), with its pose rows."""
        pose = self.weights(q)
        s, dist = self.project(pose[:, :3], path)
        ones = np.ones(len(q), dtype=bool)
        return Neurons(q, q, ones, ~ones, s, dist, 0, {"pose": pose})

    def bmu(
        self, neurons: Neurons, targets: Targets, among: np.ndarray | None = None
    ) -> np.ndarray:
        """The nearest pose in the learning's distance."""
        rows = np.arange(len(neurons.q)) if among is None else np.flatnonzero(among)
        pose = np.ascontiguousarray(neurons.extra["pose"][rows])
        return rows[pk.best_poses(pose, np.ascontiguousarray(targets.match), self.weight)]

    def own_targets(self, neurons: Neurons, rows: np.ndarray) -> PoseTargets:
        """The neurons' own tool poses."""
        pose = neurons.extra["pose"][rows]
        p = np.ascontiguousarray(pose[:, :3])
        return PoseTargets(s=neurons.s[rows], p_world=p, match=pose, tip=p,
                           R_world_tool=pk.rotations(pose, self.weight))

    def matching_rows(self, neurons: Neurons) -> np.ndarray:
        """The neurons' pose rows: their Euclidean distance from a sample's is the learning's
        distance with the orientation's angle measured by its chord, ``2 sin(angle / 2)``."""
        return neurons.extra["pose"]

    def joint_path(self, state: np.ndarray, targets: Targets) -> np.ndarray:
        return unwrap(state, self.chain.lower, self.chain.upper)

    def _solve(
        self, seed: np.ndarray, targets: Targets, readout: ReadoutConfig,
        should_stop: ShouldStop = None,
    ) -> np.ndarray:
        return refine_poses(self.chain, seed, targets.p_world, targets.R_world_tool,
                            self.weight, readout.refine_steps, readout.refine_damping,
                            should_stop)

    def refine(
        self,
        q0: np.ndarray,
        targets: Targets,
        neurons: Neurons,
        readout: ReadoutConfig,
        should_stop: ShouldStop = None,
        counts: dict[str, float] | None = None,
    ) -> np.ndarray:
        """Refine the 6-D residual from the seeds ``q0 (K, n)``, then continue along the path
        (:func:`somik.models.pose_refine.continue_along`; ``counts["refine_continued"]``);
        ``should_stop`` is asked before every sample."""
        chain = self.chain
        q_som = unwrap(self._solve(q0, targets, readout, should_stop), chain.lower,
                       chain.upper)

        def solve(q_prev: np.ndarray, k: int) -> np.ndarray:
            stop_if_asked(should_stop, "refinement")
            return self._solve(q_prev[None], targets.take(np.array([k])), readout)[0]

        def residual(q: np.ndarray, k: int) -> float:
            e = pk.pose_error(self.weights(q[None]), targets.match[k : k + 1], self.weight)
            return float(np.linalg.norm(e))

        q, continued = continue_along(q_som, solve, residual, readout.reach_tolerance_m)
        if counts is not None:
            counts["refine_continued"] = float(continued)
        return unwrap(q, chain.lower, chain.upper)

    def reachable(
        self,
        q: np.ndarray,
        targets: Targets,
        neurons: Neurons,
        readout: ReadoutConfig,
        q_exact: np.ndarray | None = None,
        should_stop: ShouldStop = None,
    ) -> np.ndarray:
        """The refined pose meets the target: the point within ``readout.reach_tolerance_m``
        and ``w`` times the orientation's angle too: the refined readout's test (a trajectory
        that is not refined is refined, with the continuation, for this test only; from the
        lookup's angles that is the refined readout itself, so both flag the same samples)."""
        if q_exact is None:
            q_exact = self.refine(q, targets, neurons, readout, should_stop)
        return reachable_poses(self.chain, q_exact, targets.p_world, targets.R_world_tool,
                               self.weight, readout.reach_tolerance_m)

    def orientation_residual_deg(self, q: np.ndarray, targets: Targets) -> np.ndarray:
        """Angle between the tool's orientation at ``q (K, n)`` and the samples' targets,
        degrees, ``(K,)``."""
        if len(q) == 0:
            return np.zeros(0)
        R = self.chain.fk(q)[:, -1, :3, :3]
        return np.degrees(rotation_error_angle(targets.R_world_tool, R))

    def project(self, p_tip: np.ndarray, path: PtpPath) -> tuple[np.ndarray, np.ndarray]:
        """Nearest point of the straight path to world points ``p_tip (N, 3)``."""
        return self._point.project(p_tip, path)
