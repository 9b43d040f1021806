"""Joint-space helpers every arm model shares: angles into their limits, continuity along a
path, and the damped least-squares refinement on a chain's exact forward kinematics."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from somik.errors import stop_if_asked
from somik.robot import Chain

TWO_PI = 2.0 * math.pi

LM_BLOCK = 8192
"""Most samples of one :func:`levenberg_marquardt` step computed at once, ``should_stop`` asked
between the blocks, so that a large batch can be stopped part-way. Each sample's step is its
own, so the blocks give the numbers of one batch."""


def into_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Shift each angle by a multiple of 2 pi into [lower, upper] if possible, else clip.

    ``q (K, n)``, ``lower, upper (n,)`` (infinite for continuous joints) -> ``(K, n)``.
    """
    inside = (q >= lower) & (q <= upper)
    lo = np.where(np.isfinite(lower), lower, 0.0)
    # the smallest representative above a finite lower limit (continuous joints: q itself)
    shifted = np.where(np.isfinite(lower), lo + np.mod(q - lo, TWO_PI), q)
    fits = shifted <= upper
    return np.where(inside, q, np.where(fits, shifted, np.clip(q, lower, upper)))


def unwrap(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Make each joint continuous along the samples: ``q (K, n) -> (K, n)``.

    Each sample's angle becomes, of all its 2 pi shifts within [lower, upper], the one nearest
    the previous sample's (already unwrapped) angle; an angle with no shift inside is left as
    it is.
    """
    out = np.array(q, dtype=float)
    if len(out) < 2:
        return out
    fast = np.unwrap(out, axis=0)  # the same wherever no shifted angle leaves its limits
    inside = np.all((fast >= lower) & (fast <= upper), axis=0)
    out[:, inside] = fast[:, inside]
    for j in np.flatnonzero(~inside):
        col = out[:, j]
        lo, hi = lower[j], upper[j]
        for k in range(1, len(col)):
            # the shifts col + 2 pi t inside the limits are t in [t_lo, t_hi]; the nearest to the
            # previous angle is the unconstrained nearest turn clipped into that range
            t_lo = math.ceil((lo - col[k]) / TWO_PI) if math.isfinite(lo) else -math.inf
            t_hi = math.floor((hi - col[k]) / TWO_PI) if math.isfinite(hi) else math.inf
            if t_lo > t_hi:
                continue
            t = min(max(round((col[k - 1] - col[k]) / TWO_PI), t_lo), t_hi)
            candidate = col[k] + TWO_PI * t
            if lo <= candidate <= hi:  # round-off at a limit: keep the angle as it is
                col[k] = candidate
    return out


def wrap_pi(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi), rad."""
    return (angle + math.pi) % TWO_PI - math.pi


def dls(
    chain: Chain,
    q0: np.ndarray,
    p_target: np.ndarray,
    cols: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray],
    steps: int,
    damping: float,
    phi_target: np.ndarray | None = None,
    phi_scale: float = 1.0,
    should_stop: Callable[[], bool] | None = None,
) -> np.ndarray:
    """Damped least-squares (Levenberg-Marquardt) refinement of a batch of configurations.

    Minimises ``|p_target - p_tool(q)|^2`` (plus, for the planar arm,
    ``(phi_scale * (phi_target - sum(q[cols])))^2``, ``phi_scale`` in m/rad) over the joints
    ``cols`` by steps ``dq = J^T (J J^T + lambda^2 I)^-1 e``, clipped to ``bounds``. Each
    sample has its own ``lambda``, starting at ``damping``: a step that lowers the residual is
    taken and ``lambda`` shrinks (not below ``damping``); one that does not is refused and
    ``lambda`` grows tenfold. So a target out of reach, where the Jacobian is singular, converges
    to the least-squares compromise instead of jumping.

    Args:
        q0: (K, n) start configurations (within the limits).
        p_target: (K, 3) world targets of the tool tip, m.
        cols: (c,) indices of the joints moved; the others stay.
        bounds: (c,) lower and (c,) upper bounds of those joints, rad (the joint limits, and
            for the planar arm the elbow kept on its branch's side of 0).
        phi_target: (K,) principal axis targets, rad, or None (position only).
        should_stop: asked before every step (a step of a batch of samples takes a few
            milliseconds); when it returns True, :class:`~somik.errors.Stopped` is raised.

    Returns:
        q (K, n).
    """
    rows = 3 if phi_target is None else 4

    def residual(qs: np.ndarray, idx: np.ndarray) -> np.ndarray:
        e = np.empty((len(qs), rows))
        e[:, :3] = p_target[idx] - chain.tool_path(qs)  # in blocks, stoppable
        if phi_target is not None:
            e[:, 3] = phi_scale * (phi_target[idx] - qs[:, cols].sum(axis=1))
        return e

    def jacobian(qa: np.ndarray) -> np.ndarray:
        J = np.empty((len(qa), rows, len(cols)))
        J[:, :3] = chain.jacobian(qa)[:, :3][:, :, cols]
        if phi_target is not None:
            J[:, 3] = phi_scale
        return J

    return levenberg_marquardt(q0, residual, jacobian, cols, bounds, steps, damping,
                               should_stop)


def levenberg_marquardt(
    q0: np.ndarray,
    residual: Callable[[np.ndarray, np.ndarray], np.ndarray],
    jacobian: Callable[[np.ndarray], np.ndarray],
    cols: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray],
    steps: int,
    damping: float,
    should_stop: Callable[[], bool] | None = None,
) -> np.ndarray:
    """The damped least-squares iteration of :func:`dls` for any residual: per sample, steps
    ``dq = J^T (J J^T + lambda^2 I)^-1 e`` over the joints ``cols``, clipped to ``bounds``,
    a step taken when it lowers ``|e|^2`` (then ``lambda`` shrinks by 0.3, not below
    ``damping``), refused otherwise (``lambda`` tenfold); a sample stops when its cost no
    longer falls beyond round-off or ``lambda`` exceeds 1e6.

    Args:
        q0: (K, n) start configurations.
        residual: ``(q (k, n), sample indices (k,)) -> e (k, r)``, the residual to drive to 0.
        jacobian: ``q (k, n) -> (k, r, c)``, the derivative of the model that ``e`` subtracts
            from its target (so that ``dq`` above lowers ``e``), over the joints ``cols``.

    Returns:
        q (K, n).
    """
    q = np.array(q0, dtype=float)
    if len(q) == 0 or steps == 0:
        return q
    lower, upper = bounds
    stop_if_asked(should_stop, "refinement")
    e = residual(q, np.arange(len(q)))
    stop_if_asked(should_stop, "refinement")
    cost = np.sum(e * e, axis=1)
    lam = np.full(len(q), float(damping))
    eye = np.eye(e.shape[1])
    active = np.arange(len(q))  # samples still moving
    for _ in range(steps):
        if len(active) == 0:
            break
        moving = []
        for a in range(0, len(active), LM_BLOCK):
            stop_if_asked(should_stop, "refinement")
            block = active[a:a + LM_BLOCK]
            qa, ea, la = q[block], e[block], lam[block]
            J = jacobian(qa)
            Jt = J.transpose(0, 2, 1)
            A = J @ Jt + (la * la)[:, None, None] * eye
            dq = (Jt @ np.linalg.solve(A, ea[:, :, None]))[..., 0]
            candidate = qa.copy()
            candidate[:, cols] = np.clip(qa[:, cols] + dq, lower, upper)
            e_new = residual(candidate, block)
            cost_new = np.sum(e_new * e_new, axis=1)
            better = cost_new < cost[block]
            # done: the cost no longer falls beyond round-off (1e-9 relative, (1e-12 m)^2
            # absolute), or the step was refused so often that lambda dwarfs J
            settled = better & (cost[block] - cost_new <= 1e-9 * cost[block] + 1e-24)
            taken = block[better]
            q[taken], e[taken], cost[taken] = candidate[better], e_new[better], cost_new[better]
            la = np.where(better, np.maximum(la * 0.3, damping), la * 10.0)
            lam[block] = la
            moving.append(block[~settled & (la < 1e6)])
        active = np.concatenate(moving)
    return q
