"""From a trained lattice to a joint trajectory: waypoints, lookup and refined readouts.

Three readouts (:class:`~somik.config.ReadoutConfig` ``method``), each returning ONE continuous
trajectory as a :class:`Trajectory`:

- ``waypoints`` (the paper, section 3.2): every neuron is a waypoint. Its tool tip is projected
  onto the path (``s`` of the nearest path point) and the neurons are sorted by ``s``
  ("rearranged monotonously"). The spacing is whatever the lattice learned: its dense and sparse
  parts show in ``waypoint_spacing_cv`` and ``waypoint_max_gap_s``; nothing is resampled.
- ``lookup``: ``K`` evenly spaced path samples, each takes the angles of its best-matching unit.
- ``refined`` (beyond the paper, the default): lookup, then damped least-squares steps on the
  exact forward kinematics (:meth:`~somik.robot.Chain.jacobian`), started from the SOM's answer,
  joint limits enforced by projection (clipping) after every step.

Branch continuity. The lattice may mix elbow-up and elbow-down neurons and angles that differ by
2 pi. For the paper's arm type (:class:`~somik.robot.PlanarArm`) the branch is the sign of the
elbow angle (the second planar joint): ``elbow-up`` for >= 0, ``elbow-down`` for <= 0 (as in
:meth:`~somik.robot.PlanarArm.ik`). The readout takes the majority branch of the neurons the
path uses (the best-matching units of the ``K`` evenly spaced samples, for every method) and moves
each wrong-branch configuration onto it by its *mirror image*: the first two links reflected
about the line from the shoulder to the end of the second link, the third link turned back to
its old direction. The mirror has the same wrist, tool tip and principal axis, so no accuracy is
lost and every neuron stays a waypoint. A mirror outside the joint limits is not used: a lookup
sample then takes the nearest neuron of the chosen branch instead, a waypoint is dropped (both
counted in ``branch_replaced``/``waypoints_dropped``). The refinement bounds the elbow to the
chosen branch's side of 0, so its steps cannot cross to the other branch. Last,
every joint is unwrapped along the trajectory: each angle is shifted by the multiple of 2 pi that
brings it nearest the previous sample's, when that stays inside the joint limits. General chains
(not of the paper's type with three planar joints) have no named branch (``n/a``): their refined
samples are continued from the neighbouring sample's solution when that converges and lies
nearer than the SOM's, see :func:`_refine_general`.

Reachability. For the paper's arm type a sample is reachable when the closed-form solution
(:meth:`~somik.robot.PlanarArm.ik`) on the chosen branch exists and lies within the joint
limits (up to 2 pi shifts) and the waist can face the point; for general chains when the
refined residual is at most ``reach_tolerance_m`` (lookup and waypoints run the refinement for
this test only). An unreachable sample keeps the nearest configuration the readout finds
(refined: the least-squares compromise of tip position and principal axis, the principal axis
weighted by the last link's length so both are metres; the paper's start point, 0.03 m out of
reach, gives the arm stretched straight up), flagged ``reachable = False`` with its residual
distance. Nothing is ever NaN.

The waist follows the azimuth of each path point (3D targets, :meth:`~somik.path.PtpPath.plane`
in the arm's waist frame, as the SOM learns it), unwrapped along the path. On the waist axis the
azimuth is the path's own limit there, so a path through the axis turns the waist by pi in one
step (the largest joint step reports it) and a path near it turns the waist fast.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field

import numpy as np

from somik.config import ReadoutConfig, write_output
from somik.errors import SomikError
from somik.orientation import matrix_to_quaternion
from somik.path import PtpPath
from somik.robot import Chain, PlanarArm, paper_arm

TWO_PI = 2.0 * math.pi

NEAR_PATH_M = 0.01
"""A neuron whose tool tip lies within this distance of the path (1 cm) counts as on the path
(``neurons_within_1cm_fraction``)."""

BRANCH_NAMES = {1: "elbow-up", -1: "elbow-down", 0: "n/a"}
"""Trajectory.branch per elbow sign (0: a general chain, no named branch)."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A joint trajectory along the path, one row per sample in path order.

    Attributes:
        method: the readout that made it (``waypoints``, ``lookup`` or ``refined``).
        joint_names: (n,) actuated joints of the chain, the columns of ``q``.
        s: (K,) path parameter of each sample, non-decreasing in [0, 1].
        q: (K, n) joint angles, rad, within the joint limits.
        p_tip: (K, 3) tool tip by forward kinematics of ``q``, world frame, m.
        phi: (K,) principal axis of ``q`` (sum of the planar angles), rad, for an arm of the
            paper's type; None for any other (it has no principal axis).
        reachable: (K,) bool, whether the path point at ``s`` can be reached (see the module).
        residual_m: (K,) distance from the tool tip to the path point at ``s``, m.
        branch: ``elbow-up``, ``elbow-down`` or ``n/a``.
        quaternion: (K, 4) the tool's orientation in the world frame by forward kinematics of
            ``q``, unit quaternions ``(x, y, z, w)``, ``w >= 0``.
        orientation_residual_deg: (K,) angle between the tool's orientation and the one the
            path asks at ``s``, degrees (0 where the path asks none).
        metrics: name -> value, see :func:`trajectory_metrics`.
    """

    method: str
    joint_names: tuple[str, ...]
    s: np.ndarray
    q: np.ndarray
    p_tip: np.ndarray
    phi: np.ndarray | None
    reachable: np.ndarray
    residual_m: np.ndarray
    branch: str
    quaternion: np.ndarray
    orientation_residual_deg: np.ndarray
    metrics: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("s", "q", "p_tip", "phi", "reachable", "residual_m", "quaternion",
                     "orientation_residual_deg"):
            if getattr(self, name) is None:
                continue
            array = np.array(getattr(self, name), dtype=bool if name == "reachable" else float)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    def __len__(self) -> int:
        return len(self.s)

    def csv_text(self) -> str:
        """The trajectory as CSV text, one row per sample: ``s``, one column per joint (rad),
        the tool point ``x, y, z`` (m) and orientation ``qx, qy, qz, qw`` (world frame),
        ``orientation_residual_deg``, ``phi`` (rad, only for an arm of the paper's type: the
        achieved principal axis), ``reachable`` (0/1), ``residual_m``."""
        header = ["s", *self.joint_names, "x", "y", "z", "qx", "qy", "qz", "qw",
                  "orientation_residual_deg", *(["phi"] if self.phi is not None else []),
                  "reachable", "residual_m"]
        lines = [",".join(header)]
        for k in range(len(self.s)):
            values = [self.s[k], *self.q[k], *self.p_tip[k], *self.quaternion[k],
                      self.orientation_residual_deg[k]]
            if self.phi is not None:
                values.append(self.phi[k])
            row = [repr(float(v)) for v in values]
            row += ["1" if self.reachable[k] else "0", repr(float(self.residual_m[k]))]
            lines.append(",".join(row))
        return "\n".join(lines) + "\n"

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`csv_text` to ``path`` (``traj.csv``; see
        :func:`~somik.config.write_output`)."""
        write_output(path, self.csv_text(), what="trajectory")


# --------------------------------------------------------------------------------------------
# Small geometric helpers


def _into_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Shift each angle by a multiple of 2 pi into [lower, upper] if possible, else clip.

    ``q (K, n)``, ``lower, upper (n,)`` (infinite for continuous joints) -> ``(K, n)``.
    """
    inside = (q >= lower) & (q <= upper)
    lo = np.where(np.isfinite(lower), lower, 0.0)
    # the smallest representative above a finite lower limit (continuous joints: q itself)
    shifted = np.where(np.isfinite(lower), lo + np.mod(q - lo, TWO_PI), q)
    fits = shifted <= upper
    return np.where(inside, q, np.where(fits, shifted, np.clip(q, lower, upper)))


def _unwrap(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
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


def _elbow_sign(theta: np.ndarray) -> np.ndarray:
    """Branch of each planar configuration: sign of the elbow angle, ``(N, m) -> (N,)`` in
    {-1, 0, 1} (0: straight elbow, on both branches)."""
    return np.sign(np.sin(theta[:, 1])).astype(int)


def _mirror(arm: PlanarArm, theta: np.ndarray) -> np.ndarray:
    """The other elbow branch of each configuration with the same wrist, tip and principal
    axis: ``theta (N, 3) -> (N, 3)``, angles not yet in limits."""
    L1, L2 = arm.lengths[0], arm.lengths[1]
    t1, t2 = theta[:, 0], theta[:, 1]
    # end of the second link relative to the shoulder, in the convention r = L sin, z = L cos
    dr = L1 * np.sin(t1) + L2 * np.sin(t1 + t2)
    dz = L1 * np.cos(t1) + L2 * np.cos(t1 + t2)
    beta = np.arctan2(dr, dz)
    out = np.array(theta, dtype=float)
    out[:, 0] = 2.0 * beta - t1
    out[:, 1] = -t2
    out[:, 2] = theta[:, 2] + 2.0 * (t1 + t2) - 2.0 * beta
    return out


def _majority(signs: np.ndarray) -> int:
    """+1 or -1: the branch most of ``signs (N,)`` are on (ties and all-straight: +1)."""
    return -1 if np.count_nonzero(signs < 0) > np.count_nonzero(signs > 0) else 1


def _wrap_pi(angle: np.ndarray) -> np.ndarray:
    return (angle + math.pi) % TWO_PI - math.pi


# --------------------------------------------------------------------------------------------
# The readout's view of the problem: path samples in the arm plane (planar arm) or in the world


@dataclass(frozen=True, eq=False)
class _Targets:
    """Path samples: ``s, azimuth, r, z, phi (K,)`` and ``p_world (K, 3)``."""

    s: np.ndarray
    p_world: np.ndarray
    phi: np.ndarray
    azimuth: np.ndarray
    r: np.ndarray
    z: np.ndarray

    def take(self, rows: np.ndarray) -> _Targets:
        """The samples ``rows`` only."""
        return _Targets(self.s[rows], self.p_world[rows], self.phi[rows], self.azimuth[rows],
                        self.r[rows], self.z[rows])


def _targets(path: PtpPath, arm: PlanarArm | None, s: np.ndarray) -> _Targets:
    p_world = path.point(s)
    phi = path.phi(s)
    if arm is None:
        zeros = np.zeros(len(s))
        return _Targets(s, p_world, phi, zeros, zeros, p_world[:, 2].copy())
    # the arm plane as the SOM sees it (PtpPath.plane gives an on-axis point the path's limit)
    facing, rho, z = path.plane(s, arm.waist_xy, arm.forward_xy, arm.waist_sign)
    azimuth, r = arm.arm_plane(facing, rho)
    return _Targets(s, p_world, phi, np.unwrap(azimuth), r, z)


def _project_planar(
    arm: PlanarArm, path: PtpPath, tip_plane: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest path point of each arm-plane point: ``tip_plane (N, 2) -> s (N,), dist (N,)``.

    The path in the arm plane is ``(r(s), z(s))``, a straight line for a path in a vertical
    plane through the waist axis and a hyperbola-like curve otherwise: a grid of 257 points
    brackets the nearest one, then golden-section search narrows the bracket to 1e-10 in s.
    """
    grid = np.linspace(0.0, 1.0, 257)
    _, r, z = arm.to_plane(path.point(grid))
    d2 = (tip_plane[:, None, 0] - r[None]) ** 2 + (tip_plane[:, None, 1] - z[None]) ** 2
    i = np.argmin(d2, axis=1)
    a = grid[np.maximum(i - 1, 0)]
    b = grid[np.minimum(i + 1, len(grid) - 1)]

    p0, d = path.p_world_start, path.p_world_end - path.p_world_start

    def dist2(s: np.ndarray) -> np.ndarray:
        # arm-plane (r, z) of the path point at s, as PlanarArm.to_plane computes it
        p = p0 + s[:, None] * d
        rs = arm.plane_r(np.hypot(p[:, 0] - arm.waist_xy[0], p[:, 1] - arm.waist_xy[1]))
        return (tip_plane[:, 0] - rs) ** 2 + (tip_plane[:, 1] - p[:, 2]) ** 2

    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d_ = b - g * (b - a), a + g * (b - a)
    fc, fd = dist2(c), dist2(d_)
    for _ in range(40):  # bracket 2/256 * 0.618^40 < 1e-10 in s
        left = fc < fd
        b = np.where(left, d_, b)
        a = np.where(left, a, c)
        c, d_ = b - g * (b - a), a + g * (b - a)
        fc, fd = dist2(c), dist2(d_)
    s = 0.5 * (a + b)
    return s, np.sqrt(dist2(s))


def _project_line(path: PtpPath, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest path point of world points: ``p_world (N, 3) -> s (N,), dist (N,)``."""
    d = path.p_world_end - path.p_world_start
    s = np.clip((p_world - path.p_world_start) @ d / (d @ d), 0.0, 1.0)
    return s, np.linalg.norm(p_world - path.point(s), axis=1)


# --------------------------------------------------------------------------------------------
# Exact refinement: damped least squares on the chain's forward kinematics


def _dls(
    chain: Chain,
    q0: np.ndarray,
    p_target: np.ndarray,
    cols: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray],
    steps: int,
    damping: float,
    phi_target: np.ndarray | None = None,
    phi_scale: float = 1.0,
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

    Returns:
        q (K, n).
    """
    q = np.array(q0, dtype=float)
    if len(q) == 0 or steps == 0:
        return q
    lower, upper = bounds
    rows = 3 if phi_target is None else 4

    def residual(qs: np.ndarray, idx: np.ndarray) -> np.ndarray:
        e = np.empty((len(qs), rows))
        e[:, :3] = p_target[idx] - chain.tool_position(qs)
        if phi_target is not None:
            e[:, 3] = phi_scale * (phi_target[idx] - qs[:, cols].sum(axis=1))
        return e

    e = residual(q, np.arange(len(q)))
    cost = np.sum(e * e, axis=1)
    lam = np.full(len(q), float(damping))
    eye = np.eye(rows)
    active = np.arange(len(q))  # samples still moving
    for _ in range(steps):
        if len(active) == 0:
            break
        qa, ea, la = q[active], e[active], lam[active]
        J = np.empty((len(active), rows, len(cols)))
        J[:, :3] = chain.jacobian(qa)[:, :3][:, :, cols]
        if phi_target is not None:
            J[:, 3] = phi_scale
        Jt = J.transpose(0, 2, 1)
        A = J @ Jt + (la * la)[:, None, None] * eye
        dq = (Jt @ np.linalg.solve(A, ea[:, :, None]))[..., 0]
        candidate = qa.copy()
        candidate[:, cols] = np.clip(qa[:, cols] + dq, lower, upper)
        e_new = residual(candidate, active)
        cost_new = np.sum(e_new * e_new, axis=1)
        better = cost_new < cost[active]
        # done: the cost no longer falls beyond round-off (1e-9 relative, (1e-12 m)^2
        # absolute), or the step was refused so often that lambda dwarfs J
        settled = better & (cost[active] - cost_new <= 1e-9 * cost[active] + 1e-24)
        taken = active[better]
        q[taken], e[taken], cost[taken] = candidate[better], e_new[better], cost_new[better]
        la = np.where(better, np.maximum(la * 0.3, damping), la * 10.0)
        lam[active] = la
        active = active[~settled & (la < 1e6)]
    return q


# --------------------------------------------------------------------------------------------
# The readouts


def _lattice_q(snapshot: object, chain: Chain) -> np.ndarray:
    q = np.asarray(getattr(snapshot, "q", None), dtype=float)
    if q.ndim != 3 or q.shape[2] != chain.n_joints:
        raise SomikError(
            f"snapshot q must have shape (rows, cols, {chain.n_joints}) for joints "
            f"{', '.join(chain.joint_names)}; got {q.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise SomikError("snapshot q holds non-finite joint angles")
    return q.reshape(-1, chain.n_joints)


@dataclass(frozen=True, eq=False)
class _Lattice:
    """The neurons in the readout's terms: ``q (N, n)``, tip/wrist points ``(N, d)`` (arm plane
    d = 2, or world d = 3), ``phi (N,)``, their projection on the path ``s, dist (N,)``."""

    q: np.ndarray
    tip: np.ndarray
    wrist: np.ndarray
    s: np.ndarray
    dist: np.ndarray


def _lattice(chain: Chain, arm: PlanarArm | None, path: PtpPath, Q: np.ndarray) -> _Lattice:
    if arm is None:
        tip = chain.tool_position(Q)
        s, dist = _project_line(path, tip)
        return _Lattice(Q, tip, tip, s, dist)
    theta = Q[:, arm.planar_indices]
    tip = arm.tip(theta)
    s, dist = _project_planar(arm, path, tip)
    return _Lattice(Q, tip, arm.wrist(theta), s, dist)


def _bmu(lat: _Lattice, arm: PlanarArm | None, t: _Targets) -> np.ndarray:
    """Best-matching unit of each sample: ``(K,)`` flat neuron indices.

    Planar arm: the sum of the squared tip and wrist distances in the arm plane (eq. (9) with
    a = 0 and a = 1 together: position and principal axis, both in metres). General chain: the
    tool-point distance.
    """
    if arm is None:
        d2 = np.sum((t.p_world[:, None] - lat.tip[None]) ** 2, axis=-1)
        return np.argmin(d2, axis=1)
    tip_t = np.stack([t.r, t.z], axis=1)
    L = arm.lengths[-1]
    wrist_t = tip_t - L * np.stack([np.sin(t.phi), np.cos(t.phi)], axis=1)
    d2 = np.sum((tip_t[:, None] - lat.tip[None]) ** 2, axis=-1)
    d2 += np.sum((wrist_t[:, None] - lat.wrist[None]) ** 2, axis=-1)
    return np.argmin(d2, axis=1)


def _on_branch(arm: PlanarArm, theta: np.ndarray, sign: int) -> tuple[np.ndarray, np.ndarray]:
    """Put each configuration on branch ``sign`` by its mirror where needed.

    ``theta (N, m) -> (theta (N, m), ok (N,) bool)``; ``ok`` False where the mirror would leave
    the joint limits (that row is returned unchanged, still on the wrong branch).
    """
    wrong = _elbow_sign(theta) == -sign
    out = np.array(theta, dtype=float)
    ok = np.ones(len(theta), dtype=bool)
    if np.any(wrong):
        mirrored = _into_limits(_mirror(arm, theta[wrong]), arm.lower, arm.upper)
        # _into_limits clips what no 2 pi shift brings inside: such a row's tip has moved
        fits = np.all(np.isclose(arm.tip(mirrored), arm.tip(theta[wrong]), atol=1e-9), axis=1)
        rows = np.flatnonzero(wrong)
        out[rows[fits]] = mirrored[fits]
        ok[rows[~fits]] = False
    return out, ok


def _closed_form_reachable(arm: PlanarArm, t: _Targets, sign: int) -> np.ndarray:
    """Per-sample reachability by the closed form on branch ``sign``: ``(K,) bool``."""
    theta, reachable = arm.ik(t.r, t.z, t.phi, sign)
    shifted = _into_limits(theta, arm.lower, arm.upper)  # clips what no turn brings inside
    turned = np.abs(_wrap_pi(shifted - theta)) <= 1e-12
    return reachable & np.all(turned, axis=1) & arm.within_limits(shifted)


@dataclass(frozen=True, eq=False)
class _Result:
    s: np.ndarray
    q: np.ndarray
    reachable: np.ndarray
    branch_sign: int
    counts: dict[str, float]


def _planar_readout(
    chain: Chain, arm: PlanarArm, path: PtpPath, lat: _Lattice, cfg: ReadoutConfig
) -> tuple[_Result, _Targets]:
    theta_n = lat.q[:, arm.planar_indices]
    signs_n = _elbow_sign(theta_n)
    # the branch: the majority of the neurons the path uses, the best-matching units of the K
    # evenly spaced samples (the same for every method)
    t_samples = _targets(path, arm, path.samples(cfg.samples))
    bmu = _bmu(lat, arm, t_samples)
    sign = _majority(signs_n[bmu])
    if cfg.method == "waypoints":
        theta, ok = _on_branch(arm, theta_n, sign)
        order = np.argsort(lat.s[ok], kind="stable")
        keep = np.flatnonzero(ok)[order]
        t = _targets(path, arm, lat.s[keep])
        counts = {
            "branch_replaced": float(np.count_nonzero(signs_n == -sign) - np.count_nonzero(~ok)),
            "waypoints_dropped": float(np.count_nonzero(~ok)),
        }
        theta = theta[keep]
    else:
        t = t_samples
        theta, ok = _on_branch(arm, theta_n[bmu], sign)
        if not np.all(ok):  # mirror out of limits: nearest neuron of the chosen branch
            branch_theta, branch_ok = _on_branch(arm, theta_n, sign)
            sub = _Lattice(
                lat.q[branch_ok], lat.tip[branch_ok], lat.wrist[branch_ok],
                lat.s[branch_ok], lat.dist[branch_ok],
            )
            bad = np.flatnonzero(~ok)
            theta[bad] = branch_theta[branch_ok][_bmu(sub, arm, t.take(bad))]
        counts = {"branch_replaced": float(np.count_nonzero(signs_n[bmu] == -sign))}
    waist = _into_limits(
        t.azimuth[:, None], np.array([arm.waist_lower]), np.array([arm.waist_upper])
    )[:, 0]
    q = _into_limits(arm.to_q(waist, theta), chain.lower, chain.upper)
    q = _unwrap(q, chain.lower, chain.upper)
    if cfg.method == "refined":
        q = _refine_planar(chain, arm, t, q, sign, cfg)
    # reachable: the closed form on the branch, and the waist can face the point
    waist_ok = np.abs(_wrap_pi(q[:, arm.waist_index] - t.azimuth)) <= 1e-9
    reachable = _closed_form_reachable(arm, t, sign) & waist_ok
    return _Result(t.s, q, reachable, sign, counts), t


def _refine_planar(
    chain: Chain, arm: PlanarArm, t: _Targets, q0: np.ndarray, sign: int, cfg: ReadoutConfig
) -> np.ndarray:
    """Refine the planar joints (the waist stays on the path's azimuth); the elbow is bounded
    to its branch's side of 0, so the steps never leave the branch: ``(K, n) -> (K, n)``."""
    cols = arm.planar_indices
    lower, upper = np.array(arm.lower), np.array(arm.upper)
    if sign > 0:
        lower[1] = max(lower[1], 0.0)
    else:
        upper[1] = min(upper[1], 0.0)
    seed = q0.copy()
    seed[:, cols] = np.clip(seed[:, cols], lower, upper)
    # a seed with the elbow exactly straight sits on the singularity, where the Jacobian has no
    # radial direction and the bounded steps cannot bend the elbow: start 1 mrad inside the branch
    # (the bound itself stays at 0, so out-of-reach samples still stretch fully)
    elbow = cols[1]
    inside = 1e-3 * sign
    seed[:, elbow] = np.where(np.abs(seed[:, elbow]) < 1e-3, inside, seed[:, elbow])
    seed[:, cols] = np.clip(seed[:, cols], lower, upper)
    q = _dls(chain, seed, t.p_world, cols, (lower, upper), cfg.refine_steps, cfg.refine_damping,
             t.phi, float(arm.lengths[-1]))
    return _unwrap(q, chain.lower, chain.upper)


def _refine_general(
    chain: Chain, t: _Targets, q0: np.ndarray, cfg: ReadoutConfig, counts: dict[str, float]
) -> np.ndarray:
    """Refine every joint from the lookup seeds ``q0 (K, n)``, then continue along the path.

    Continuation: each sample is solved again from its predecessor's solution, kept when it
    converges at least as well and lies nearer the predecessor (the SOM's seed may be another
    IK branch). It runs from the start and from the end; the pass with the smaller largest joint
    step wins (a branch that runs into a joint limit on the way is then avoided if the other
    one is not).
    """
    cols = np.arange(chain.n_joints)
    bounds = (chain.lower, chain.upper)

    def solve(seed: np.ndarray, rows: np.ndarray) -> np.ndarray:
        return _dls(chain, seed, t.p_world[rows], cols, bounds, cfg.refine_steps,
                    cfg.refine_damping)

    def residual(qs: np.ndarray, rows: np.ndarray) -> np.ndarray:
        return np.linalg.norm(chain.tool_position(qs) - t.p_world[rows], axis=1)

    K = len(q0)
    q_som = solve(q0, np.arange(K))
    res_som = residual(q_som, np.arange(K))
    passes = []
    for order in (range(K), range(K - 1, -1, -1)):
        q, continued, prev = q_som.copy(), 0, None
        for k in order:
            if prev is not None:
                qk = solve(q[prev][None], np.array([k]))
                rk = float(residual(qk, np.array([k]))[0])
                nearer = np.max(np.abs(qk[0] - q[prev])) < np.max(np.abs(q[k] - q[prev]))
                if nearer and rk <= max(res_som[k], cfg.reach_tolerance_m):
                    q[k] = qk[0]
                    continued += 1
            prev = k
        q = _unwrap(q, chain.lower, chain.upper)
        passes.append((float(np.max(np.abs(np.diff(q, axis=0)), initial=0.0)), continued, q))
    _, continued, q = min(passes, key=lambda p: p[0])
    counts["refine_continued"] = float(continued)
    return q


def _general_readout(
    chain: Chain, path: PtpPath, lat: _Lattice, cfg: ReadoutConfig
) -> tuple[_Result, _Targets]:
    """General chain: no branch; reachable where the refined residual is within tolerance (for
    waypoints and lookup the refinement is run for that test only, its angles unused)."""
    counts: dict[str, float] = {}
    if cfg.method == "waypoints":
        order = np.argsort(lat.s, kind="stable")
        t = _targets(path, None, lat.s[order])
        q = _unwrap(lat.q[order], chain.lower, chain.upper)
        counts["waypoints_dropped"] = 0.0
    else:
        t = _targets(path, None, path.samples(cfg.samples))
        q = _unwrap(lat.q[_bmu(lat, None, t)], chain.lower, chain.upper)
    if cfg.method == "refined":
        q = _refine_general(chain, t, q, cfg, counts)
        q_exact = q
    else:
        bounds = (chain.lower, chain.upper)
        q_exact = _dls(chain, q, t.p_world, np.arange(chain.n_joints), bounds, cfg.refine_steps,
                       cfg.refine_damping)
    residual = np.linalg.norm(chain.tool_position(q_exact) - t.p_world, axis=1)
    return _Result(t.s, q, residual <= cfg.reach_tolerance_m, 0, counts), t


def read_out(
    snapshot: object, chain: Chain, path: PtpPath, readout: ReadoutConfig
) -> Trajectory:
    """A trained lattice as one continuous joint trajectory along the path.

    Args:
        snapshot: a :class:`~somik.som.Snapshot` (its ``q (rows, cols, n)`` is read).
        chain: the arm the lattice was trained for.
        path: the PTP path.
        readout: method, number of samples and refinement settings.

    Returns:
        The :class:`Trajectory` with its metrics (see :func:`trajectory_metrics`).
    """
    Q = _lattice_q(snapshot, chain)
    arm = paper_arm(chain)
    if arm is not None and not arm.plain:
        # pitch joints with signs or zero-pose offsets: read out on the same arm with its
        # planar angles as joints, then back to the URDF's joint angles
        plain = arm.plain_chain(chain)
        traj = _read_out(snapshot, arm.plain_q(Q), plain, arm.plain_arm(), path, readout)
        return dataclasses.replace(traj, q=np.clip(arm.real_q(traj.q), chain.lower, chain.upper))
    return _read_out(snapshot, Q, chain, arm, path, readout)


def _read_out(
    snapshot: object, Q: np.ndarray, chain: Chain, arm: PlanarArm | None, path: PtpPath,
    readout: ReadoutConfig,
) -> Trajectory:
    """:func:`read_out` of the neurons ``Q (N, n)`` (``snapshot`` gives the lattice figures)."""
    lat = _lattice(chain, arm, path, Q)
    if arm is not None:
        res, t = _planar_readout(chain, arm, path, lat, readout)
    else:
        res, t = _general_readout(chain, path, lat, readout)
    p_tip = chain.tool_position(res.q) if len(res.q) else np.zeros((0, 3))
    residual = np.linalg.norm(p_tip - t.p_world, axis=1)
    reachable = res.reachable
    phi = res.q[:, arm.planar_indices].sum(axis=1) if arm is not None else None
    R_tool = chain.fk(res.q)[:, -1, :3, :3] if len(res.q) else np.zeros((0, 3, 3))
    traj = Trajectory(
        method=readout.method,
        joint_names=chain.joint_names,
        s=res.s,
        q=res.q,
        p_tip=p_tip,
        phi=phi,
        reachable=reachable,
        residual_m=residual,
        branch=BRANCH_NAMES[res.branch_sign],
        quaternion=matrix_to_quaternion(R_tool),
        orientation_residual_deg=np.zeros(len(res.q)),
        metrics={},
    )
    metrics = trajectory_metrics(traj, t.phi if arm is not None else None)
    metrics.update(_lattice_metrics(snapshot, lat))
    metrics.update(res.counts)
    metrics["branch_sign"] = float(res.branch_sign)
    traj.metrics.update(metrics)
    return traj


# --------------------------------------------------------------------------------------------
# Metrics


def trajectory_metrics(traj: Trajectory, phi_target: np.ndarray | None) -> dict[str, float]:
    """Accuracy and smoothness of a trajectory.

    Keys: ``samples``; ``tip_error_p50_m``, ``tip_error_p95_m``, ``tip_error_max_m`` and (planar
    arm, ``phi_target (K,)`` given) ``phi_error_p95_deg``, ``phi_error_max_deg`` over the
    reachable samples (absent if none is); ``unreachable_fraction`` of the samples;
    ``max_unreachable_residual_m``; ``max_joint_step_rad``, the largest change of any joint
    between consecutive samples.
    """
    out: dict[str, float] = {"samples": float(len(traj))}
    reach = traj.reachable
    if np.any(reach):
        err = traj.residual_m[reach]
        out["tip_error_p50_m"] = float(np.percentile(err, 50))
        out["tip_error_p95_m"] = float(np.percentile(err, 95))
        out["tip_error_max_m"] = float(np.max(err))
        if phi_target is not None:
            e_phi = np.degrees(np.abs(_wrap_pi(traj.phi - phi_target)))[reach]
            out["phi_error_p95_deg"] = float(np.percentile(e_phi, 95))
            out["phi_error_max_deg"] = float(np.max(e_phi))
    out["unreachable_fraction"] = float(np.mean(~reach)) if len(traj) else 0.0
    out["max_unreachable_residual_m"] = (
        float(np.max(traj.residual_m[~reach])) if np.any(~reach) else 0.0
    )
    steps = np.abs(np.diff(traj.q, axis=0))
    out["max_joint_step_rad"] = float(np.max(steps)) if steps.size else 0.0
    return out


def _lattice_metrics(snapshot: object, lat: _Lattice) -> dict[str, float]:
    """Metrics of the lattice itself (the same for every readout method): the SOM's own
    ``quantisation_error_m``, ``topographic_error`` and ``dead_units`` (neurons that win none of
    the engine's evaluation samples, at least 4 per neuron), every neuron's tip distance from
    the path (p50, p90, max; ``neurons_within_1cm_fraction``, the share within
    :data:`NEAR_PATH_M`), ``coverage``, ``waypoint_max_gap_s`` and ``waypoint_spacing_cv``."""
    out: dict[str, float] = {}
    # the lattice's own figures, measured by the SOM on its evaluation samples
    for name, key in (("quantisation_error", "quantisation_error_m"),
                      ("topographic_error", "topographic_error"), ("dead_units", "dead_units")):
        value = getattr(snapshot, name, None)
        if value is not None:
            out[key] = float(value)
    out["neurons"] = float(len(lat.s))
    out["neuron_path_distance_p50_m"] = float(np.percentile(lat.dist, 50))
    out["neuron_path_distance_p90_m"] = float(np.percentile(lat.dist, 90))
    out["neuron_path_distance_max_m"] = float(np.max(lat.dist))
    out["neurons_within_1cm_fraction"] = float(np.mean(lat.dist <= NEAR_PATH_M))
    s = np.sort(lat.s)
    out["coverage"] = float(s[-1] - s[0])
    gaps = np.diff(np.concatenate([[0.0], s, [1.0]]))
    out["waypoint_max_gap_s"] = float(np.max(gaps))
    inner = np.diff(s)
    mean = float(np.mean(inner)) if inner.size else 0.0
    out["waypoint_spacing_cv"] = float(np.std(inner) / mean) if mean > 0 else 0.0
    return out


def snapshot_metrics(
    snapshot: object, chain: Chain, path: PtpPath, readout: ReadoutConfig
) -> dict[str, float]:
    """The metrics of :func:`read_out` for a snapshot during learning (live plots)."""
    return read_out(snapshot, chain, path, readout).metrics
