"""Exact pose readout: joint vectors that put the tool at a point with an orientation.

The refinement minimises the 6-D residual ``[p_t - p(q); w log(R_t R(q)^T)]`` (metres; ``w`` the
orientation weight in m/rad, as the learning weighs it) by damped least squares
(Levenberg-Marquardt) on the chain's exact forward kinematics, the joint limits enforced by
clipping after every step. Where the pose cannot be reached (an arm of fewer than six joints, a
target past a joint limit, out of reach) it converges to the nearest compromise in that metric,
and :func:`pose_residuals` reports how far it stays; :func:`refine_path` continues the solution
along the path so that consecutive samples stay on one branch (no joint jumps where a nearby
solution exists).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from somik._pose_kernels import pose_error, pose_rows, weighted_jacobian
from somik.models.joints import levenberg_marquardt, unwrap
from somik.path import PtpPath
from somik.robot import Chain


def _poses(chain: Chain, q: np.ndarray, weight: float) -> np.ndarray:
    T = chain.fk(q)[:, -1]
    return pose_rows(T[:, :3, 3], T[:, :3, :3], weight)


def pose_residuals(
    chain: Chain, q: np.ndarray, p_target: np.ndarray, R_target: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """How far each ``q (K, n)`` leaves its target: ``(position m (K,), orientation rad (K,))``,
    the tool point's distance from ``p_target (K, 3)`` and the angle between the tool's
    orientation and ``R_target (K, 3, 3)``."""
    e = pose_error(_poses(chain, q, 1.0), pose_rows(p_target, R_target, 1.0), 1.0)
    return np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)


def refine_poses(
    chain: Chain,
    q0: np.ndarray,
    p_target: np.ndarray,
    R_target: np.ndarray,
    weight: float,
    steps: int,
    damping: float,
    should_stop: Callable[[], bool] | None = None,
) -> np.ndarray:
    """Damped least-squares refinement of a batch of configurations toward their poses.

    Minimises ``|p_t - p(q)|^2 + w^2 |log(R_t R(q)^T)|^2`` over every joint by steps
    ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with ``J = [J_v; w J_w]``, clipped to the joint
    limits. Each sample has its own ``lambda``, starting at ``damping`` (m): a step that lowers
    the cost is taken and ``lambda`` shrinks (not below ``damping``); one that does not is
    refused and ``lambda`` grows tenfold, so an unreachable pose settles at the least-squares
    compromise instead of jumping.

    Args:
        q0: (K, n) start configurations.
        p_target: (K, 3) tool points, m; R_target: (K, 3, 3) tool orientations (world).
        weight: w, m/rad.
        steps: most iterations; damping: the smallest lambda, m.
        should_stop: asked before every iteration; True ends the refinement by raising
            :class:`~somik.errors.Stopped`.

    Returns:
        q (K, n), within the joint limits.
    """
    q = np.clip(np.array(q0, dtype=float), chain.lower, chain.upper)
    target = pose_rows(p_target, R_target, weight)

    def residual(qs: np.ndarray, rows: np.ndarray) -> np.ndarray:
        return pose_error(_poses(chain, qs, weight), target[rows], weight)

    return levenberg_marquardt(
        q, residual, lambda qa: weighted_jacobian(chain, qa, weight),
        np.arange(chain.n_joints), (chain.lower, chain.upper), steps, damping, should_stop,
    )


def continue_along(
    q_seed: np.ndarray,
    solve: Callable[[np.ndarray, int], np.ndarray],
    residual: Callable[[np.ndarray, int], float],
    tolerance: float,
) -> tuple[np.ndarray, int]:
    """Continuation of per-sample solutions ``q_seed (K, n)`` along the path.

    Each sample is solved again from its predecessor's solution (``solve(q (n,), k)``) and
    that solution is kept when it converges at least as well (``residual(q, k)`` at most the
    seed's, or ``tolerance``) and lies nearer the predecessor: the seeds may come from neurons
    on different branches. It runs from the start and from the end; the pass with the smaller
    largest joint step wins (a branch that runs into a joint limit on the way is then avoided
    if the other one is not). Returns ``(q (K, n), samples continued)``.
    """
    K = len(q_seed)
    res_seed = np.array([residual(q_seed[k], k) for k in range(K)])
    passes = []
    for order in (range(K), range(K - 1, -1, -1)):
        q, continued, prev = q_seed.copy(), 0, None
        for k in order:
            if prev is not None:
                qk = solve(q[prev], k)
                nearer = np.max(np.abs(qk - q[prev])) < np.max(np.abs(q[k] - q[prev]))
                if nearer and residual(qk, k) <= max(res_seed[k], tolerance):
                    q[k] = qk
                    continued += 1
            prev = k
        step = float(np.max(np.abs(np.diff(q, axis=0)), initial=0.0))
        passes.append((step, continued, q))
    step, continued, q = min(passes, key=lambda p: p[0])
    return q, continued


def refine_path(
    chain: Chain,
    q_seed: np.ndarray,
    p_target: np.ndarray,
    R_target: np.ndarray,
    weight: float,
    steps: int,
    damping: float,
    tolerance_m: float,
) -> tuple[np.ndarray, int]:
    """Refine the seeds ``q_seed (K, n)`` of the path samples (:func:`refine_poses`), then
    continue the solutions along the path (:func:`continue_along`); ``tolerance_m`` is the
    weighted 6-D residual (m) below which a continued solution counts as converged. Returns
    ``(q (K, n), samples continued)``."""
    lower, upper = chain.lower, chain.upper
    q_som = unwrap(refine_poses(chain, q_seed, p_target, R_target, weight, steps, damping),
                       lower, upper)

    def solve(q_prev: np.ndarray, k: int) -> np.ndarray:
        return refine_poses(chain, q_prev[None], p_target[k : k + 1], R_target[k : k + 1],
                            weight, steps, damping)[0]

    def residual(q: np.ndarray, k: int) -> float:
        e = pose_error(_poses(chain, q[None], weight),
                       pose_rows(p_target[k : k + 1], R_target[k : k + 1], weight), weight)
        return float(np.linalg.norm(e))

    q, continued = continue_along(q_som, solve, residual, tolerance_m)
    return unwrap(q, lower, upper), continued


def reachable_poses(
    chain: Chain,
    q: np.ndarray,
    p_target: np.ndarray,
    R_target: np.ndarray,
    weight: float,
    tolerance_m: float,
) -> np.ndarray:
    """Whether each ``q (K, n)`` meets its pose: the tool point within ``tolerance_m`` of
    ``p_target`` and the orientation within ``tolerance_m / weight`` rad of ``R_target`` (the
    same tolerance in the weighted metric: 1e-4 m and 0.1 m/rad give 1e-3 rad, 0.057 deg);
    ``(K,) bool``."""
    pos, ang = pose_residuals(chain, q, p_target, R_target)
    return (pos <= tolerance_m) & (weight * ang <= tolerance_m)


def reached_densely(
    chain: Chain,
    path: PtpPath,
    q_start: np.ndarray,
    weight: float,
    samples: int = 401,
    tolerance_m: float = 1e-10,
    tolerance_rad: float = 1e-9,
) -> bool:
    """Whether continuation from ``q_start (n,)`` reaches ``samples`` evenly spaced poses of
    ``path`` (each solved from the previous one's solution, within the joint limits, to
    ``tolerance_m`` and ``tolerance_rad``): a certificate that the path's line and slerp can be
    followed, used to build reachable test and benchmark paths."""
    s = path.samples(samples)
    p, R = path.point(s), path.R_world_tool(s)
    if R is None:
        raise ValueError("the path gives no orientation to follow")
    q = np.asarray(q_start, dtype=float)
    for k in range(len(s)):
        q = refine_poses(chain, q[None], p[k : k + 1], R[k : k + 1], weight, 60, 1e-3)[0]
        pos, ang = pose_residuals(chain, q[None], p[k : k + 1], R[k : k + 1])
        if not (pos[0] < tolerance_m and ang[0] < tolerance_rad):
            return False
    return True


def pose_path(chain: Chain, q_start: np.ndarray, q_end: np.ndarray) -> PtpPath:
    """The line + slerp path between the tool poses of two joint vectors ``(n,)``."""
    Ta, Tb = chain.fk(np.stack([q_start, q_end]))[:, -1]
    return PtpPath(Ta[:3, 3], Tb[:3, 3], 0.0, 0.0, Ta[:3, :3], Tb[:3, :3])
