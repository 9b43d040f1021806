"""The point model: any serial chain, the tool point only.

A neuron holds every actuated joint ``q (N, n)``; what competes (eq. (9)) is its tool point in
the world, and a learning step moves that point by alpha (X - p) with one damped least-squares
step of the positional Jacobian (eq. (4) in joint space, :func:`somik._kernels.train_general`).
The tool's orientation is not learned. The readout has no named branch: the refined samples are
continued along the path from their neighbour's solution (:meth:`PointModel.refine`), and a
sample is reachable when the refined tool point is within ``readout.reach_tolerance_m``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from somik import _kernels
from somik._twin import runnable
from somik.models.base import ArmModel, Neurons, ShouldStop, Targets
from somik.models.joints import dls, stop_if_asked, unwrap
from somik.robot import Chain

if TYPE_CHECKING:
    from somik.config import LearningConfig, ReadoutConfig
    from somik.path import PtpPath


class PointModel(ArmModel):
    """The tool-point model of any chain (see the module docstring).

    Args:
        chain: the arm.
    """

    kind = "point"
    step_cost = 4
    """A 7-joint arm's step costs some 4 times the planar one per neuron
    (``somik bench --only arms``)."""

    def __init__(self, chain: Chain) -> None:
        self.chain = chain
        self.lower = np.asarray(chain.lower, dtype=float)
        self.upper = np.asarray(chain.upper, dtype=float)

    # ----------------------------------------------------------------------------------------
    # learning

    def targets(self, path: PtpPath, s: np.ndarray) -> Targets:
        """The world path points; they are the match and the tip targets as well."""
        p = path.point(s)
        return Targets(s=np.asarray(s, dtype=float), p_world=p, match=p, tip=p)

    def weights(self, state: np.ndarray) -> np.ndarray:
        """World tool point of every neuron, ``(N, n) -> (N, 3)``."""
        return np.ascontiguousarray(self.chain.tool_position(state))

    def tips(self, state: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """The weights: the tool point is what competes."""
        return weights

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
        """Eq. (9) on the world tool point, eq. (4) by a damped least-squares step."""
        chain = self.chain
        return runnable(_kernels.train_general)(
            state, weights, grid, np.ascontiguousarray(chain.T_parent_joint),
            np.ascontiguousarray(chain.axes), np.ascontiguousarray(chain.T_last_tool),
            self.lower, self.upper, np.ascontiguousarray(targets.match, dtype=float),
            np.asarray(radius, dtype=float), np.asarray(alpha, dtype=float),
            learning.distance == "euclidean", learning.neighbourhood == "gaussian",
            float(learning.damping),
        )

    def joint_q(self, state: np.ndarray, tips: np.ndarray, eval_targets: Targets) -> np.ndarray:
        """The neurons' own joint vectors (a copy)."""
        return state.copy()

    def lattice_positions(
        self, q: np.ndarray, state: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        frames = self.chain.fk(q)
        return frames[:, -2, :3, 3], frames[:, -1, :3, 3]

    # ----------------------------------------------------------------------------------------
    # readout

    def neurons(
        self, q: np.ndarray, path: PtpPath, readout: ReadoutConfig, should_stop: ShouldStop = None
    ) -> Neurons:
        """Every neuron as learned (no branch to move it onto)."""
        tip = self.chain.tool_position(q)
        s, dist = self.project(tip, path)
        ones = np.ones(len(q), dtype=bool)
        return Neurons(q, q, ones, ~ones, s, dist, 0, {"tip": tip})

    def bmu(
        self, neurons: Neurons, targets: Targets, among: np.ndarray | None = None
    ) -> np.ndarray:
        """The nearest world tool point."""
        rows = np.arange(len(neurons.q)) if among is None else np.flatnonzero(among)
        tip = neurons.extra["tip"][rows]
        d2 = np.sum((targets.p_world[:, None] - tip[None]) ** 2, axis=-1)
        return rows[np.argmin(d2, axis=1)]

    def matching_rows(self, neurons: Neurons) -> np.ndarray:
        """The neurons' world tool points."""
        return neurons.extra["tip"]

    def own_targets(self, neurons: Neurons, rows: np.ndarray) -> Targets:
        """The neurons' own tool points."""
        p = neurons.extra["tip"][rows]
        return Targets(s=neurons.s[rows], p_world=p, match=p, tip=p)

    def joint_path(self, state: np.ndarray, targets: Targets) -> np.ndarray:
        return unwrap(state, self.chain.lower, self.chain.upper)

    def _solve(
        self, seed: np.ndarray, p_world: np.ndarray, readout: ReadoutConfig,
        should_stop: ShouldStop = None,
    ) -> np.ndarray:
        chain = self.chain
        return dls(chain, seed, p_world, np.arange(chain.n_joints), (chain.lower, chain.upper),
                   readout.refine_steps, readout.refine_damping, should_stop=should_stop)

    def refine(
        self,
        q0: np.ndarray,
        targets: Targets,
        neurons: Neurons,
        readout: ReadoutConfig,
        should_stop: ShouldStop = None,
        counts: dict[str, float] | None = None,
    ) -> np.ndarray:
        """Refine every joint from the seeds ``q0 (K, n)``, then continue along the path.

        Continuation: each sample is solved again from its predecessor's solution, kept when it
        converges at least as well and lies nearer the predecessor (the SOM's seed may be
        another IK branch). It runs from the start and from the end; the pass with the smaller
        largest joint step wins (a branch that runs into a joint limit on the way is then
        avoided if the other one is not). ``counts["refine_continued"]``: the samples taken
        from the neighbour in the winning pass. ``should_stop`` is asked before every sample.
        """
        chain, p_world = self.chain, targets.p_world

        def residual(qs: np.ndarray, rows: np.ndarray) -> np.ndarray:
            return np.linalg.norm(chain.tool_position(qs) - p_world[rows], axis=1)

        K = len(q0)
        q_som = self._solve(q0, p_world, readout, should_stop)
        res_som = residual(q_som, np.arange(K))
        passes = []
        for order in (range(K), range(K - 1, -1, -1)):
            q, continued, prev = q_som.copy(), 0, None
            for k in order:
                stop_if_asked(should_stop, "refinement")
                if prev is not None:
                    qk = self._solve(q[prev][None], p_world[k][None], readout)
                    rk = float(residual(qk, np.array([k]))[0])
                    nearer = np.max(np.abs(qk[0] - q[prev])) < np.max(np.abs(q[k] - q[prev]))
                    if nearer and rk <= max(res_som[k], readout.reach_tolerance_m):
                        q[k] = qk[0]
                        continued += 1
                prev = k
            q = unwrap(q, chain.lower, chain.upper)
            passes.append((float(np.max(np.abs(np.diff(q, axis=0)), initial=0.0)), continued, q))
        _, continued, q = min(passes, key=lambda p: p[0])
        if counts is not None:
            counts["refine_continued"] = float(continued)
        return q

    def reachable(
        self,
        q: np.ndarray,
        targets: Targets,
        neurons: Neurons,
        readout: ReadoutConfig,
        q_exact: np.ndarray | None = None,
        should_stop: ShouldStop = None,
    ) -> np.ndarray:
        """The refined tool point lies within ``readout.reach_tolerance_m`` of the target: the
        refined readout's test (for a trajectory that is not refined, :meth:`refine` with its
        continuation is run from it for this test only; from the lookup's angles it is the
        refined readout itself, so both flag the same samples)."""
        if q_exact is None:
            q_exact = self.refine(q, targets, neurons, readout, should_stop)
        residual = np.linalg.norm(self.chain.tool_position(q_exact) - targets.p_world, axis=1)
        return residual <= readout.reach_tolerance_m

    def project(self, p_tip: np.ndarray, path: PtpPath) -> tuple[np.ndarray, np.ndarray]:
        """Nearest point of the straight path to world points ``p_tip (N, 3)``."""
        d = path.p_world_end - path.p_world_start
        s = np.clip((p_tip - path.p_world_start) @ d / (d @ d), 0.0, 1.0)
        return s, np.linalg.norm(p_tip - path.point(s), axis=1)
