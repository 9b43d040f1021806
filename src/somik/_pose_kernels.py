"""The learning run of a SOM that learns the tool's position and orientation, JIT-compiled.

The pose of a neuron is its tool point ``p (3,)`` and orientation ``R (3, 3)`` (tool frame in the
world frame), by the forward kinematics of its joint vector. A path sample is a target point
``p_t`` and orientation ``R_t``. Both are stored as rows of 12 numbers, ``(x, y, z, c R00,
c R01, ..., c R22)`` (``pose (N, 12)``, ``target (T, 12)``), the matrix scaled by
``c = w / sqrt(2)`` (:func:`row_scale`): then the plain Euclidean distance of two rows,
``|p_t - p|^2 + w^2 (2 sin(angle / 2))^2``, is the competition's distance below to within
1 % up to 28 deg (the chord of the angle), so the lattice metrics and nearest-neighbour searches
written for points (:func:`somik._kernels.lattice_metrics_part`) measure poses too.

- **Competition** (eq. (9) generalised): the best-matching unit minimises
  ``d^2 = |p_t - p|^2 + w^2 angle(R_t R^T)^2``, ``w`` (m/rad) the orientation weight
  (``LearningConfig.orientation_weight_m_per_rad``), the angle in [0, pi] the geodesic distance
  of the two orientations (:func:`somik.orientation.rotation_error_angle`).
- **Update** (eq. (4) generalised; eq. (10) is its one-axis case): each neuron of the
  neighbourhood, fraction ``h``, moves its pose toward the target by ``h``: its point by
  ``h (p_t - p)`` (linearly) and its orientation by ``h log(R_t R^T)`` (the first ``h`` of the
  slerp from ``R`` to ``R_t``). The joint step realising both is one damped least-squares step of
  the 6-D geometric Jacobian, rows in metres: ``e = [h (p_t - p); w h log(R_t R^T)]``,
  ``J = [J_v; w J_w]``, ``dq = J^T (J J^T + lambda^2 I)^-1 e``, the joint limits kept by
  clamping (a joint the step takes past a limit stops there and the others are solved again,
  :func:`clamped_step`).

:func:`train_pose` is the compiled run (one call for ``T`` iterations, the GIL released) and
:func:`train_pose_reference` the same steps in plain vectorised numpy; the tests check that they
agree to 1e-12. The positional twin is :func:`somik._kernels.train_general`, whose
neighbourhood helpers this module shares.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from somik._kernels import _lattice_weight, _window, neighbourhood_weights
from somik.orientation import NEAR_HALF_TURN_COS, SMALL_ANGLE_RAD, log_map, rotation_angle

POSE_WIDTH = 12
"""Numbers per pose row: the point (3) and the rotation matrix row by row (9)."""


@numba.njit(cache=True, _nrt=False)
def _axis_codes(axes: np.ndarray, codes: np.ndarray) -> None:
    """``codes (n,)`` (out): 0, 1 or 2 for a joint turning about its frame's x, y or z axis
    (the usual URDF joint, whose rotation :func:`_tool_pose` composes with fewer products),
    plus 3 for the negative axis; -1 for any other axis."""
    for i in range(axes.shape[0]):
        codes[i] = -1
        for k in range(3):
            others = 0.0
            for m in range(3):
                if m != k:
                    others += abs(axes[i, m])
            if others == 0.0 and abs(axes[i, k]) == 1.0:
                codes[i] = k if axes[i, k] > 0.0 else k + 3


@numba.njit(cache=True, _nrt=False)
def _origin_codes(T_parent_joint: np.ndarray, codes: np.ndarray) -> None:
    """``codes (n, 3)`` (out): where joint i's origin turns by a signed permutation (URDF's
    origins are mostly turns by multiples of 90 deg), column c of its rotation is row
    ``codes[i, c] % 3`` of the identity, negated when ``codes[i, c] >= 3``, to within 1e-12;
    ``codes[i, 0] = -1`` for any other origin."""
    for i in range(T_parent_joint.shape[0]):
        for c in range(3):
            codes[i, c] = -1
            for r in range(3):
                v = T_parent_joint[i, r, c]
                rest = 0.0
                for m in range(3):
                    if m != r:
                        rest += abs(T_parent_joint[i, m, c])
                if abs(abs(v) - 1.0) <= 1e-12 and rest <= 1e-12:
                    codes[i, c] = r if v > 0.0 else r + 3
        if codes[i, 0] < 0 or codes[i, 1] < 0 or codes[i, 2] < 0:
            codes[i, 0] = -1


@numba.njit(cache=True, _nrt=False)
def _tool_pose(
    q: np.ndarray,
    j: int,
    T_parent_joint: np.ndarray,
    axes: np.ndarray,
    codes: np.ndarray,
    origins: np.ndarray,
    T_last_tool: np.ndarray,
    pose: np.ndarray,
    Z: np.ndarray,
    O: np.ndarray,
    F: np.ndarray,
    A: np.ndarray,
    scale: float,
) -> None:
    """Neuron j's tool pose ``pose[j] (12,)`` (out) of its joints ``q[j]``, composed as
    :meth:`somik.robot.Chain.fk` does (``F <- F @ T_parent_joint[i] @ Rot(axes[i], q_i)``), and
    each joint's world axis ``Z[j, i]`` and origin ``O[j, i]`` (out; the Jacobian's columns are
    ``[Z x (p - O); Z]``). ``F, A (3, 4)`` are scratch: the frame walked so far and the joint's
    frame. ``codes`` are :func:`_axis_codes` of ``axes``: a joint about a coordinate axis turns
    two columns of A by (cos, sin) instead of multiplying by its whole rotation matrix;
    ``origins`` are :func:`_origin_codes`: an origin turned by a signed permutation moves F's
    columns instead of multiplying; and the first joint's frame is ``T_parent_joint[0]`` itself
    (the walk starts at the identity). The
    rotation is stored times ``scale`` (:func:`row_scale`)."""
    n = axes.shape[0]
    for i in range(n):
        P = T_parent_joint[i]
        if i == 0:
            for r in range(3):
                for c in range(4):
                    A[r, c] = P[r, c]
        elif origins[i, 0] >= 0:  # a signed permutation: A's columns are F's, the point moved
            for c in range(3):
                o = origins[i, c]
                src = o % 3
                sign = -1.0 if o >= 3 else 1.0
                for r in range(3):
                    A[r, c] = sign * F[r, src]
            for r in range(3):
                A[r, 3] = F[r, 0] * P[0, 3] + F[r, 1] * P[1, 3] + F[r, 2] * P[2, 3] + F[r, 3]
        else:
            for r in range(3):  # A = F @ P (homogeneous, last row of P is 0 0 0 1)
                f0, f1, f2 = F[r, 0], F[r, 1], F[r, 2]
                for c in range(4):
                    A[r, c] = f0 * P[0, c] + f1 * P[1, c] + f2 * P[2, c]
                A[r, 3] += F[r, 3]
        x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
        sn, cs = math.sin(q[j, i]), math.cos(q[j, i])
        code = codes[i]
        if code >= 0:
            # about +-axis k: the world axis is +-A's column k, the other two columns (a, b),
            # in cyclic order, turn by the angle
            k = code % 3
            sign = 1.0
            if code >= 3:
                sn, sign = -sn, -1.0
            a, b = (k + 1) % 3, (k + 2) % 3
            for r in range(3):
                Z[j, i, r] = sign * A[r, k]
                O[j, i, r] = A[r, 3]
                ua, ub = A[r, a], A[r, b]
                F[r, a] = ua * cs + ub * sn
                F[r, b] = ub * cs - ua * sn
                F[r, k] = A[r, k]
                F[r, 3] = A[r, 3]
            continue
        for r in range(3):
            Z[j, i, r] = A[r, 0] * x + A[r, 1] * y + A[r, 2] * z
            O[j, i, r] = A[r, 3]
        v = 1.0 - cs
        # Rodrigues' rotation about the joint's axis, row by row
        k00, k01, k02 = cs + v * x * x, v * x * y - sn * z, v * x * z + sn * y
        k10, k11, k12 = v * x * y + sn * z, cs + v * y * y, v * y * z - sn * x
        k20, k21, k22 = v * x * z - sn * y, v * y * z + sn * x, cs + v * z * z
        for r in range(3):
            a0, a1, a2 = A[r, 0], A[r, 1], A[r, 2]
            F[r, 0] = a0 * k00 + a1 * k10 + a2 * k20
            F[r, 1] = a0 * k01 + a1 * k11 + a2 * k21
            F[r, 2] = a0 * k02 + a1 * k12 + a2 * k22
            F[r, 3] = A[r, 3]
    L = T_last_tool
    for r in range(3):
        f0, f1, f2 = F[r, 0], F[r, 1], F[r, 2]
        pose[j, r] = f0 * L[0, 3] + f1 * L[1, 3] + f2 * L[2, 3] + F[r, 3]
        for c in range(3):
            pose[j, 3 + 3 * r + c] = scale * (f0 * L[0, c] + f1 * L[1, c] + f2 * L[2, c])


@numba.njit(cache=True)
def tool_poses(
    q: np.ndarray, T_parent_joint: np.ndarray, axes: np.ndarray, T_last_tool: np.ndarray,
    scale: float,
) -> np.ndarray:
    """World tool pose rows of every ``q (N, n)``: ``(N, 12)`` (point, m; rotation row by row
    times ``scale``)."""
    N, n = q.shape
    pose = np.empty((N, POSE_WIDTH))
    Z, O = np.empty((N, n, 3)), np.empty((N, n, 3))
    F, A = np.empty((3, 4)), np.empty((3, 4))
    codes, origins = np.empty(n, dtype=np.int64), np.empty((n, 3), dtype=np.int64)
    _axis_codes(axes, codes)
    _origin_codes(T_parent_joint, origins)
    for j in range(N):
        _tool_pose(q, j, T_parent_joint, axes, codes, origins, T_last_tool, pose, Z, O, F, A,
                   scale)
    return pose


@numba.njit(cache=True, _nrt=False)
def _relative(
    target: np.ndarray, t: int, pose: np.ndarray, j: int, M: np.ndarray, inv_scale2: float
) -> None:
    """``M (3, 3)`` (out) = R_t R_j^T, the turn from neuron j's orientation to target t's (the
    rows hold both times the scale: ``inv_scale2`` is 1 / scale^2)."""
    for r in range(3):
        for c in range(3):
            M[r, c] = inv_scale2 * (target[t, 3 + 3 * r] * pose[j, 3 + 3 * c]
                                    + target[t, 4 + 3 * r] * pose[j, 4 + 3 * c]
                                    + target[t, 5 + 3 * r] * pose[j, 5 + 3 * c])


@numba.njit(cache=True, _nrt=False)
def _angle(M: np.ndarray) -> float:
    """Angle of the rotation M, rad in [0, pi] (:func:`somik.orientation.rotation_angle`)."""
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    v0 = 0.5 * (M[2, 1] - M[1, 2])
    v1 = 0.5 * (M[0, 2] - M[2, 0])
    v2 = 0.5 * (M[1, 0] - M[0, 1])
    return math.atan2(math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), c)


@numba.njit(cache=True, _nrt=False)
def _log(M: np.ndarray, out: np.ndarray) -> None:
    """Rotation vector of M into ``out (3,)`` (:func:`somik.orientation.log_map`, the same
    branches)."""
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    v0 = 0.5 * (M[2, 1] - M[1, 2])
    v1 = 0.5 * (M[0, 2] - M[2, 0])
    v2 = 0.5 * (M[1, 0] - M[0, 1])
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    t = math.atan2(s, c)
    if c < NEAR_HALF_TURN_COS:
        # (M + M^T)/2 - cos(t) I = (1 - cos(t)) axis axis^T: the column of its largest diagonal
        k = 0
        for i in range(1, 3):
            if M[i, i] - c > M[k, k] - c:
                k = i
        a0 = 0.5 * (M[0, k] + M[k, 0]) - (c if k == 0 else 0.0)
        a1 = 0.5 * (M[1, k] + M[k, 1]) - (c if k == 1 else 0.0)
        a2 = 0.5 * (M[2, k] + M[k, 2]) - (c if k == 2 else 0.0)
        norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        sign = -1.0 if a0 * v0 + a1 * v1 + a2 * v2 < 0.0 else 1.0
        f = sign * t / norm
        out[0], out[1], out[2] = f * a0, f * a1, f * a2
        return
    f = 1.0 + t * t / 6.0 if t < SMALL_ANGLE_RAD else t / max(s, 1e-300)
    out[0], out[1], out[2] = f * v0, f * v1, f * v2


@numba.njit(cache=True, _nrt=False)
def _best_pose(
    pose: np.ndarray, target: np.ndarray, t: int, w2: float, M: np.ndarray, inv_scale2: float
) -> int:
    """Eq. (9) generalised: the neuron nearest target t in
    ``|p_t - p|^2 + w^2 angle(R_t R^T)^2`` (the first of equal distances).

    The rows' plain squared distance is ``|p_t - p|^2 + w^2 chord^2`` with the chord
    ``2 sin(angle / 2) <= angle`` (see the module), a lower bound, and its point part
    ``|p_t - p|^2`` a lower bound of that: a neuron whose bound is not below the best so far
    cannot win, and neither its rotation rows nor its angle (an atan2) are looked at. The
    result is the full scan's."""
    best = np.inf
    bmu = 0
    for j in range(pose.shape[0]):
        d0 = target[t, 0] - pose[j, 0]
        d1 = target[t, 1] - pose[j, 1]
        d2 = target[t, 2] - pose[j, 2]
        dp = d0 * d0 + d1 * d1 + d2 * d2
        if dp >= best:
            continue
        bound = dp
        for k in range(3, POSE_WIDTH):
            dk = target[t, k] - pose[j, k]
            bound += dk * dk
        if bound >= best:
            continue
        _relative(target, t, pose, j, M, inv_scale2)
        a = _angle(M)
        d = dp + w2 * a * a
        if d < best:
            best = d
            bmu = j
    return bmu


@numba.njit(cache=True, _nrt=False)
def _cholesky_solve(S: np.ndarray, b: np.ndarray, y: np.ndarray, inv: np.ndarray) -> None:
    """Solve ``S y = b`` for the symmetric positive definite ``S (d, d)`` (overwritten by its
    Cholesky factor, lower triangle); ``inv (d,)`` (scratch) holds the factor's reciprocal
    diagonal, so that the solve divides d times instead of d (d + 3) / 2."""
    d = S.shape[0]
    for i in range(d):
        for k in range(i + 1):
            acc = S[i, k]
            for m in range(k):
                acc -= S[i, m] * S[k, m]
            if i == k:
                S[i, i] = math.sqrt(acc)
                inv[i] = 1.0 / S[i, i]
            else:
                S[i, k] = acc * inv[k]
    for i in range(d):  # L w = b
        acc = b[i]
        for m in range(i):
            acc -= S[i, m] * y[m]
        y[i] = acc * inv[i]
    for i in range(d - 1, -1, -1):  # L^T y = w
        acc = y[i]
        for m in range(i + 1, d):
            acc -= S[m, i] * y[m]
        y[i] = acc * inv[i]


@numba.njit(cache=True, _nrt=False)
def _pose_step(
    q: np.ndarray,
    j: int,
    h: float,
    pose: np.ndarray,
    Z: np.ndarray,
    O: np.ndarray,
    target: np.ndarray,
    t: int,
    lower: np.ndarray,
    upper: np.ndarray,
    lam2: float,
    weight: float,
    J: np.ndarray,
    S: np.ndarray,
    e: np.ndarray,
    y: np.ndarray,
    M: np.ndarray,
    rot: np.ndarray,
    inv_scale2: float,
    free: np.ndarray,
    dq: np.ndarray,
    inv: np.ndarray,
) -> None:
    """Neuron j's step toward target t by the fraction h: ``dq = J^T (J J^T + lam2 I)^-1 e``,
    ``e = [h (p_t - p); weight h log(R_t R^T)]``, ``J = [Z x (p - O); weight Z]``, joint limits
    kept by clamping: a joint the step would take past a limit is set to the limit, its part of
    the step taken from ``e`` and its column from ``J`` (zeroed), and the step is solved again
    for the others (at most n times), so that a neuron against a limit still moves the way the
    others allow instead of stalling. ``J (6, n)``, ``S (6, 6)``, ``e, y (6,)``, ``M (3, 3)``,
    ``rot (3,)``, ``free, dq (n,)``, ``inv (6,)`` are scratch."""
    n = q.shape[1]
    _relative(target, t, pose, j, M, inv_scale2)
    _log(M, rot)
    for r in range(3):
        e[r] = h * (target[t, r] - pose[j, r])
        e[3 + r] = weight * h * rot[r]
    for k in range(n):
        dx = pose[j, 0] - O[j, k, 0]
        dy = pose[j, 1] - O[j, k, 1]
        dz = pose[j, 2] - O[j, k, 2]
        J[0, k] = Z[j, k, 1] * dz - Z[j, k, 2] * dy
        J[1, k] = Z[j, k, 2] * dx - Z[j, k, 0] * dz
        J[2, k] = Z[j, k, 0] * dy - Z[j, k, 1] * dx
        J[3, k] = weight * Z[j, k, 0]
        J[4, k] = weight * Z[j, k, 1]
        J[5, k] = weight * Z[j, k, 2]
        free[k] = 1.0
    for _ in range(n + 1):
        for a in range(6):
            for b in range(a + 1):
                acc = lam2 if a == b else 0.0
                for k in range(n):  # a clamped joint's column is zero
                    acc += J[a, k] * J[b, k]
                S[a, b] = acc
                S[b, a] = acc
        _cholesky_solve(S, e, y, inv)
        clamped = False
        for k in range(n):
            dq[k] = 0.0
            if free[k] == 0.0:
                continue
            for r in range(6):
                dq[k] += J[r, k] * y[r]
            v = q[j, k] + dq[k]
            if v > upper[k] or v < lower[k]:
                limit = upper[k] if v > upper[k] else lower[k]
                for r in range(6):
                    e[r] -= J[r, k] * (limit - q[j, k])
                    J[r, k] = 0.0
                q[j, k] = limit
                free[k] = 0.0
                clamped = True
        if not clamped:
            break
    for k in range(n):
        if free[k] != 0.0:
            q[j, k] = min(max(q[j, k] + dq[k], lower[k]), upper[k])


@numba.njit(cache=True, nogil=True)
def train_pose(
    q: np.ndarray,
    pose: np.ndarray,
    grid: np.ndarray,
    T_parent_joint: np.ndarray,
    axes: np.ndarray,
    T_last_tool: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    target: np.ndarray,
    radius: np.ndarray,
    alpha: np.ndarray,
    euclidean: bool,
    gaussian: bool,
    damping: float,
    weight: float,
) -> int:
    """Run ``T`` pose-learning iterations in place (see the module); return the last BMU.

    Args:
        q: (N, n) joint vectors, rad; updated in place.
        pose: (N, 12) their tool pose rows (:func:`row_scale` of ``weight``); set to the
            forward kinematics of q.
        grid: (N, 2) lattice coordinates (i, j).
        T_parent_joint, axes, T_last_tool: the chain (:class:`somik.robot.Chain`).
        lower, upper: (n,) joint limits, rad (may be infinite).
        target: (T, 12) pose target rows (point, m; rotation row by row, scaled alike).
        radius, alpha: (T,) schedule N(t) (lattice units) and alpha(t).
        euclidean, gaussian: neighbourhood distance and shape.
        damping: lambda of the least-squares step, m.
        weight: w, m/rad, of the orientation in the competition and in the step.
    """
    N, n = q.shape
    rows = int(grid[N - 1, 0]) + 1
    cols = int(grid[N - 1, 1]) + 1
    scale = weight / math.sqrt(2.0)
    inv_scale2 = 1.0 / (scale * scale)
    Z, O = np.empty((N, n, 3)), np.empty((N, n, 3))
    F, A = np.empty((3, 4)), np.empty((3, 4))
    codes, origins = np.empty(n, dtype=np.int64), np.empty((n, 3), dtype=np.int64)
    _axis_codes(axes, codes)
    _origin_codes(T_parent_joint, origins)
    for j in range(N):
        _tool_pose(q, j, T_parent_joint, axes, codes, origins, T_last_tool, pose, Z, O, F, A,
                   scale)
    J, S = np.empty((6, n)), np.empty((6, 6))
    e, y, inv = np.empty(6), np.empty(6), np.empty(6)
    M, rot = np.empty((3, 3)), np.empty(3)
    free, dq = np.empty(n), np.empty(n)
    lam2 = damping * damping
    w2 = weight * weight
    bmu = -1
    for t in range(target.shape[0]):
        bmu = _best_pose(pose, target, t, w2, M, inv_scale2)
        i0, i1, j0, j1 = _window(bmu, radius[t], gaussian, rows, cols)
        for i in range(i0, i1):
            for jj in range(j0, j1):
                j = i * cols + jj
                h = _lattice_weight(grid, j, bmu, radius[t], alpha[t], euclidean, gaussian)
                if h <= 0.0:
                    continue
                _pose_step(q, j, h, pose, Z, O, target, t, lower, upper, lam2, weight,
                           J, S, e, y, M, rot, inv_scale2, free, dq, inv)
                _tool_pose(q, j, T_parent_joint, axes, codes, origins, T_last_tool, pose, Z, O,
                           F, A, scale)
    return bmu


@numba.njit(cache=True, nogil=True)
def best_poses(pose: np.ndarray, target: np.ndarray, weight: float) -> np.ndarray:
    """The best-matching unit of each of ``target (K, 12)`` among ``pose (N, 12)`` in the
    learning's distance (:func:`train_pose`'s competition): ``(K,)`` flat indices."""
    out = np.empty(target.shape[0], dtype=np.int64)
    M = np.empty((3, 3))
    scale = weight / math.sqrt(2.0)
    for t in range(target.shape[0]):
        out[t] = _best_pose(pose, target, t, weight * weight, M, 1.0 / (scale * scale))
    return out


# --------------------------------------------------------------------------------------------
# Plain numpy: the same steps, for the tests and for reading


def row_scale(weight: float) -> float:
    """The factor ``w / sqrt(2)`` of the rotation in a pose row (see the module)."""
    return weight / math.sqrt(2.0)


def pose_rows(p: np.ndarray, R: np.ndarray, weight: float) -> np.ndarray:
    """Pose rows of points ``p (K, 3)`` and rotations ``R (K, 3, 3)`` for the orientation
    weight ``weight`` (m/rad): ``(K, 12)``."""
    p = np.asarray(p, dtype=float)
    R9 = row_scale(weight) * np.asarray(R, float).reshape(len(p), 9)
    return np.ascontiguousarray(np.concatenate([p, R9], axis=1))


def rotations(rows: np.ndarray, weight: float) -> np.ndarray:
    """The rotation matrices ``(K, 3, 3)`` of pose rows ``(K, 12)``."""
    return rows[:, 3:].reshape(-1, 3, 3) / row_scale(weight)


def pose_distance2(pose: np.ndarray, target: np.ndarray, weight: float) -> np.ndarray:
    """``|p_t - p|^2 + w^2 angle(R_t R^T)^2`` of every neuron to every target:
    ``pose (N, 12), target (K, 12) -> (K, N)``, m^2."""
    dp = target[:, None, :3] - pose[None, :, :3]
    Rt = rotations(target, weight)[:, None]
    R = rotations(pose, weight)[None]
    angle = rotation_angle(Rt @ np.swapaxes(R, -1, -2))
    return np.sum(dp * dp, axis=-1) + weight * weight * angle * angle


def pose_error(pose: np.ndarray, target: np.ndarray, weight: float) -> np.ndarray:
    """The 6-D error of each pose row to its target row, ``(K, 6)``, m:
    ``[p_t - p; w log(R_t R^T)]`` (what one learning step moves by the fraction h)."""
    rot = log_map(rotations(target, weight) @ np.swapaxes(rotations(pose, weight), -1, -2))
    return np.concatenate([target[:, :3] - pose[:, :3], weight * rot], axis=1)


def weighted_jacobian(chain: object, q: np.ndarray, weight: float) -> np.ndarray:
    """``[J_v; w J_w]`` of ``q (K, n)``: ``(K, 6, n)``, every row in metres per radian of joint
    (the chain's geometric Jacobian with its angular rows scaled by the weight)."""
    J = np.array(chain.jacobian(q), dtype=float)
    J[:, 3:] *= weight
    return J


def clamped_step(
    J: np.ndarray, e: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
    lam2: float,
) -> np.ndarray:
    """One damped least-squares step ``J (6, n)``, error ``e (6,)`` from ``q (n,)``, the
    limits kept by clamping as :func:`train_pose` does (numpy twin of its step); the new q."""
    q = np.array(q, dtype=float)
    e = np.array(e, dtype=float)
    free = np.ones(len(q), dtype=bool)
    dq = np.zeros(len(q))
    for _ in range(len(q) + 1):
        Jf = J * free
        y = np.linalg.solve(Jf @ Jf.T + lam2 * np.eye(6), e)
        dq = np.where(free, J.T @ y, 0.0)
        v = q + dq
        over = free & ((v > upper) | (v < lower))
        if not over.any():
            break
        limit = np.where(v > upper, upper, lower)
        e -= J[:, over] @ (limit[over] - q[over])
        q[over] = limit[over]
        free &= ~over
    return np.where(free, np.clip(q + dq, lower, upper), q)


def train_pose_reference(
    q: np.ndarray,
    grid: np.ndarray,
    chain: object,
    lower: np.ndarray,
    upper: np.ndarray,
    target: np.ndarray,
    radius: np.ndarray,
    alpha: np.ndarray,
    euclidean: bool,
    gaussian: bool,
    damping: float,
    weight: float,
) -> np.ndarray:
    """Plain-numpy reference of :func:`train_pose` (vectorised over the moving neurons, the
    chain's own ``fk`` and ``jacobian``); returns the new ``q (N, n)`` (the input is kept)."""
    q = np.array(q, dtype=float)
    lam2 = damping * damping

    def poses(qs: np.ndarray) -> np.ndarray:
        T = chain.fk(qs)[:, -1]
        return pose_rows(T[:, :3, 3], T[:, :3, :3], weight)

    pose = poses(q)
    for t in range(len(target)):
        b = int(np.argmin(pose_distance2(pose, target[t : t + 1], weight)[0]))
        h = neighbourhood_weights(grid, b, radius[t], alpha[t], euclidean, gaussian)
        moving = np.flatnonzero(h > 0.0)
        e = h[moving, None] * pose_error(pose[moving], np.repeat(target[t : t + 1], len(moving),
                                                                 axis=0), weight)
        J = weighted_jacobian(chain, q[moving], weight)
        for i, k in enumerate(moving):
            q[k] = clamped_step(J[i], e[i], q[k], lower, upper, lam2)
        pose[moving] = poses(q[moving])
    return q
