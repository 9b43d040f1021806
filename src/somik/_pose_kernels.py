"""The learning run of a SOM that learns the tool's position and orientation, JIT-compiled.

The pose of a neuron is its tool point ``p (3,)`` and orientation ``R (3, 3)`` (tool frame in the
world frame), by the forward kinematics of its joint vector. A path sample is a target point
``p_t`` and orientation ``R_t``. Both are stored as rows of 12 numbers, ``(x, y, z, c R00,
c R01, ..., c R22)`` (``pose (N, 12)``, ``target (T, 12)``), the matrix scaled by
``c = w / sqrt(2)`` (:func:`row_scale`): then the plain Euclidean distance of two rows,
``|p_t - p|^2 + w^2 (2 sin(angle / 2))^2``, is the competition's distance below to within
1 % up to 28 deg (the chord of the angle), so the lattice metrics and nearest-neighbour searches
written for points (:func:`somik._metrics_kernels.lattice_metrics_part`) measure poses too.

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

import numpy as np

from somik._jit import kernel
from somik._kernels import _lattice_weight, _window, neighbourhood_weights
from somik.orientation import NEAR_HALF_TURN_COS, SMALL_ANGLE_RAD, log_map, rotation_angle

POSE_WIDTH = 12
"""Numbers per pose row: the point (3) and the rotation matrix row by row (9)."""


@kernel(_nrt=False)
def _quarter_turns(P: np.ndarray, out: np.ndarray) -> None:
    """``out (4, 4)`` (out) = ``P (4, 4)``, except where P's rotation is a signed permutation
    to within 1e-12 (a URDF origin turned by multiples of 90 deg, whose rpy of
    1.5707963267948966 leaves 6e-17 where a 0 is meant): then that exact permutation, with P's
    translation."""
    exact = True
    for c in range(3):
        found = False
        for r in range(3):
            rest = 0.0
            for m in range(3):
                if m != r:
                    rest += abs(P[m, c])
            if abs(abs(P[r, c]) - 1.0) <= 1e-12 and rest <= 1e-12:
                found = True
        exact = exact and found
    for r in range(4):
        for c in range(4):
            v = P[r, c]
            if exact and r < 3 and c < 3:
                v = 0.0 if abs(v) < 0.5 else math.copysign(1.0, v)
            out[r, c] = v


@kernel()
def _joint_frames(
    T_parent_joint: np.ndarray, axes: np.ndarray, T_last_tool: np.ndarray,
    frames: np.ndarray, last: np.ndarray,
) -> None:
    """The chain rewritten so that every joint turns about its own frame's z axis:
    ``frames (n, 3, 4)`` and ``last (3, 4)`` (out).

    Joint i's axis ``a`` is the last column of a rotation ``B_i = [b0, b1, a]`` (``b0 = a x
    e_m / |a x e_m|`` for the coordinate axis ``e_m`` least along ``a``, ``b1 = a x b0``), so
    ``Rot(a, q) = B_i Rot_z(q) B_i^T`` and the chain's product ``... T_parent_joint[i]
    Rot(a, q_i) T_parent_joint[i+1] ...`` is ``... frames[i] Rot_z(q_i) frames[i+1] ...`` with
    ``frames[i] = B_{i-1}^T T_parent_joint[i] B_i`` (``B_{-1} = I``; the translation turned by
    ``B_{i-1}^T`` only) and ``last = B_{n-1}^T T_last_tool``. For an axis along a coordinate
    axis (the usual URDF joint) ``B_i`` is a signed permutation and every product is exact;
    an origin turned by quarter turns is taken as exactly that (:func:`_quarter_turns`)."""
    n = axes.shape[0]
    B, Pq = np.empty((3, 3)), np.empty((4, 4))
    prev = np.eye(3)
    for i in range(n + 1):
        if i < n:
            a0, a1, a2 = axes[i, 0], axes[i, 1], axes[i, 2]
            m = 0
            for k in range(1, 3):
                if abs(axes[i, k]) < abs(axes[i, m]):
                    m = k
            e0 = 1.0 if m == 0 else 0.0
            e1 = 1.0 if m == 1 else 0.0
            e2 = 1.0 if m == 2 else 0.0
            c0, c1, c2 = a1 * e2 - a2 * e1, a2 * e0 - a0 * e2, a0 * e1 - a1 * e0
            norm = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            c0, c1, c2 = c0 / norm, c1 / norm, c2 / norm
            B[0, 0], B[1, 0], B[2, 0] = c0, c1, c2
            B[0, 1], B[1, 1], B[2, 1] = a1 * c2 - a2 * c1, a2 * c0 - a0 * c2, a0 * c1 - a1 * c0
            B[0, 2], B[1, 2], B[2, 2] = a0, a1, a2
            _quarter_turns(T_parent_joint[i], Pq)
            P = Pq
            out = frames[i]
        else:
            for r in range(3):
                for c in range(3):
                    B[r, c] = 1.0 if r == c else 0.0
            P = T_last_tool
            out = last
        for r in range(3):
            for c in range(4):
                acc = 0.0
                for k in range(3):  # (prev^T P)[r, c]
                    acc += prev[k, r] * P[k, c]
                out[r, c] = acc
        for r in range(3):
            u0, u1, u2 = out[r, 0], out[r, 1], out[r, 2]
            for c in range(3):
                out[r, c] = u0 * B[0, c] + u1 * B[1, c] + u2 * B[2, c]
        for r in range(3):
            for c in range(3):
                prev[r, c] = B[r, c]


@kernel(_nrt=False)
def _tool_pose(
    q: np.ndarray,
    j: int,
    frames: np.ndarray,
    last: np.ndarray,
    pose: np.ndarray,
    Z: np.ndarray,
    O: np.ndarray,
    scale: float,
) -> None:
    """Neuron j's tool pose ``pose[j] (12,)`` (out) of its joints ``q[j]``, and each joint's
    world axis ``Z[j, i]`` and origin ``O[j, i]`` (out; the Jacobian's columns are
    ``[Z x (p - O); Z]``), by the chain of :func:`_joint_frames` (``frames``, ``last``):
    ``F <- F @ frames[i]`` gives joint i's frame, whose z column is its axis, then
    ``F <- F @ Rot_z(q_i)`` turns the first two columns by (cos, sin). The frame walked so far
    is held in twelve local numbers (registers, not memory). The rotation is stored times
    ``scale`` (:func:`row_scale`)."""
    f00, f01, f02, f03 = 1.0, 0.0, 0.0, 0.0
    f10, f11, f12, f13 = 0.0, 1.0, 0.0, 0.0
    f20, f21, f22, f23 = 0.0, 0.0, 1.0, 0.0
    for i in range(frames.shape[0]):
        P = frames[i]
        p00, p01, p02, p03 = P[0, 0], P[0, 1], P[0, 2], P[0, 3]
        p10, p11, p12, p13 = P[1, 0], P[1, 1], P[1, 2], P[1, 3]
        p20, p21, p22, p23 = P[2, 0], P[2, 1], P[2, 2], P[2, 3]
        # A = F @ P (homogeneous: P's last row is 0 0 0 1)
        a00 = f00 * p00 + f01 * p10 + f02 * p20
        a01 = f00 * p01 + f01 * p11 + f02 * p21
        a02 = f00 * p02 + f01 * p12 + f02 * p22
        a03 = f00 * p03 + f01 * p13 + f02 * p23 + f03
        a10 = f10 * p00 + f11 * p10 + f12 * p20
        a11 = f10 * p01 + f11 * p11 + f12 * p21
        a12 = f10 * p02 + f11 * p12 + f12 * p22
        a13 = f10 * p03 + f11 * p13 + f12 * p23 + f13
        a20 = f20 * p00 + f21 * p10 + f22 * p20
        a21 = f20 * p01 + f21 * p11 + f22 * p21
        a22 = f20 * p02 + f21 * p12 + f22 * p22
        a23 = f20 * p03 + f21 * p13 + f22 * p23 + f23
        Z[j, i, 0], Z[j, i, 1], Z[j, i, 2] = a02, a12, a22
        O[j, i, 0], O[j, i, 1], O[j, i, 2] = a03, a13, a23
        sn, cs = math.sin(q[j, i]), math.cos(q[j, i])
        f00, f01, f02, f03 = a00 * cs + a01 * sn, a01 * cs - a00 * sn, a02, a03
        f10, f11, f12, f13 = a10 * cs + a11 * sn, a11 * cs - a10 * sn, a12, a13
        f20, f21, f22, f23 = a20 * cs + a21 * sn, a21 * cs - a20 * sn, a22, a23
    L = last
    pose[j, 0] = f00 * L[0, 3] + f01 * L[1, 3] + f02 * L[2, 3] + f03
    pose[j, 1] = f10 * L[0, 3] + f11 * L[1, 3] + f12 * L[2, 3] + f13
    pose[j, 2] = f20 * L[0, 3] + f21 * L[1, 3] + f22 * L[2, 3] + f23
    for c in range(3):
        l0, l1, l2 = L[0, c], L[1, c], L[2, c]
        pose[j, 3 + c] = scale * (f00 * l0 + f01 * l1 + f02 * l2)
        pose[j, 6 + c] = scale * (f10 * l0 + f11 * l1 + f12 * l2)
        pose[j, 9 + c] = scale * (f20 * l0 + f21 * l1 + f22 * l2)


@kernel()
def tool_poses(
    q: np.ndarray, T_parent_joint: np.ndarray, axes: np.ndarray, T_last_tool: np.ndarray,
    scale: float,
) -> np.ndarray:
    """World tool pose rows of every ``q (N, n)``: ``(N, 12)`` (point, m; rotation row by row
    times ``scale``)."""
    N, n = q.shape
    pose = np.empty((N, POSE_WIDTH))
    Z, O = np.empty((N, n, 3)), np.empty((N, n, 3))
    frames, last = np.empty((n, 3, 4)), np.empty((3, 4))
    _joint_frames(T_parent_joint, axes, T_last_tool, frames, last)
    for j in range(N):
        _tool_pose(q, j, frames, last, pose, Z, O, scale)
    return pose


@kernel(_nrt=False)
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


@kernel(_nrt=False)
def _angle(M: np.ndarray) -> float:
    """Angle of the rotation M, rad in [0, pi] (:func:`somik.orientation.rotation_angle`)."""
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    v0 = 0.5 * (M[2, 1] - M[1, 2])
    v1 = 0.5 * (M[0, 2] - M[2, 0])
    v2 = 0.5 * (M[1, 0] - M[0, 1])
    return math.atan2(math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), c)


@kernel(_nrt=False)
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


@kernel(_nrt=False)
def _best_pose(
    pose: np.ndarray, target: np.ndarray, t: int, w2: float, M: np.ndarray, inv_scale2: float,
    dp: np.ndarray,
) -> int:
    """Eq. (9) generalised: the neuron nearest target t in
    ``|p_t - p|^2 + w^2 angle(R_t R^T)^2`` (the first of equal distances). ``dp (N,)`` is
    scratch.

    The rows' plain squared distance is ``|p_t - p|^2 + w^2 chord^2`` with the chord
    ``2 sin(angle / 2) <= angle`` (see the module), a lower bound, and its point part
    ``|p_t - p|^2`` a lower bound of that: a neuron whose bound is above the best so far (or
    equal to it, after it in the lattice) cannot win, and neither its rotation rows nor its
    angle (an atan2) are looked at. The best so far starts at the neuron whose tool point is
    nearest (a first pass over the points only): a lattice ordered along the path, scanned
    from its far end, would otherwise improve on nearly every neuron and measure a dozen
    angles per scan instead of one or two. The result is the full scan's."""
    N = pose.shape[0]
    near, near_dp = 0, np.inf
    for j in range(N):
        d0 = target[t, 0] - pose[j, 0]
        d1 = target[t, 1] - pose[j, 1]
        d2 = target[t, 2] - pose[j, 2]
        dj = d0 * d0 + d1 * d1 + d2 * d2
        dp[j] = dj
        if dj < near_dp:
            near, near_dp = j, dj
    _relative(target, t, pose, near, M, inv_scale2)
    a = _angle(M)
    best = near_dp + w2 * a * a
    bmu = near
    for j in range(N):
        dj = dp[j]
        if dj > best or (dj == best and j > bmu) or j == near:
            continue
        bound = dj
        for k in range(3, POSE_WIDTH):
            dk = target[t, k] - pose[j, k]
            bound += dk * dk
        if bound > best or (bound == best and j > bmu):
            continue
        _relative(target, t, pose, j, M, inv_scale2)
        a = _angle(M)
        d = dj + w2 * a * a
        if d < best or (d == best and j < bmu):
            best = d
            bmu = j
    return bmu


@kernel(_nrt=False)
def _solve_normal(J: np.ndarray, lam2: float, b: np.ndarray, y: np.ndarray) -> None:
    """Solve ``(J J^T + lam2 I) y = b`` for ``J (6, n)``, ``b, y (6,)``: the 21 numbers of the
    lower triangle summed column by column of J, its Cholesky factor ``L`` (six reciprocals of
    its diagonal, so the solve divides six times), the two triangular solves, all in local
    numbers (registers, not memory). The operations and their order are those of the loops
    over a 6 x 6 array this replaces, so the results are the same to the bit (a
    square-root-free ``L D L^T`` would round differently)."""
    s00 = s11 = s22 = s33 = s44 = s55 = lam2
    s10 = s20 = s21 = s30 = s31 = s32 = 0.0
    s40 = s41 = s42 = s43 = s50 = s51 = s52 = s53 = s54 = 0.0
    for k in range(J.shape[1]):  # a clamped joint's column is zero
        j0, j1, j2, j3, j4, j5 = J[0, k], J[1, k], J[2, k], J[3, k], J[4, k], J[5, k]
        s00 += j0 * j0
        s10 += j1 * j0
        s11 += j1 * j1
        s20 += j2 * j0
        s21 += j2 * j1
        s22 += j2 * j2
        s30 += j3 * j0
        s31 += j3 * j1
        s32 += j3 * j2
        s33 += j3 * j3
        s40 += j4 * j0
        s41 += j4 * j1
        s42 += j4 * j2
        s43 += j4 * j3
        s44 += j4 * j4
        s50 += j5 * j0
        s51 += j5 * j1
        s52 += j5 * j2
        s53 += j5 * j3
        s54 += j5 * j4
        s55 += j5 * j5
    # S = L L^T, row by row: L[i, k] = (S[i, k] - sum_{m < k} L[i, m] L[k, m]) / L[k, k],
    # L[i, i] = sqrt(S[i, i] - sum_{m < i} L[i, m]^2); i_k = 1 / L[k, k]
    l00 = math.sqrt(s00)
    i0 = 1.0 / l00
    l10 = s10 * i0
    l11 = math.sqrt(s11 - l10 * l10)
    i1 = 1.0 / l11
    l20 = s20 * i0
    l21 = (s21 - l20 * l10) * i1
    l22 = math.sqrt(s22 - l20 * l20 - l21 * l21)
    i2 = 1.0 / l22
    l30 = s30 * i0
    l31 = (s31 - l30 * l10) * i1
    l32 = (s32 - l30 * l20 - l31 * l21) * i2
    l33 = math.sqrt(s33 - l30 * l30 - l31 * l31 - l32 * l32)
    i3 = 1.0 / l33
    l40 = s40 * i0
    l41 = (s41 - l40 * l10) * i1
    l42 = (s42 - l40 * l20 - l41 * l21) * i2
    l43 = (s43 - l40 * l30 - l41 * l31 - l42 * l32) * i3
    l44 = math.sqrt(s44 - l40 * l40 - l41 * l41 - l42 * l42 - l43 * l43)
    i4 = 1.0 / l44
    l50 = s50 * i0
    l51 = (s51 - l50 * l10) * i1
    l52 = (s52 - l50 * l20 - l51 * l21) * i2
    l53 = (s53 - l50 * l30 - l51 * l31 - l52 * l32) * i3
    l54 = (s54 - l50 * l40 - l51 * l41 - l52 * l42 - l53 * l43) * i4
    l55 = math.sqrt(s55 - l50 * l50 - l51 * l51 - l52 * l52 - l53 * l53 - l54 * l54)
    i5 = 1.0 / l55
    # L w = b, then L^T y = w
    w0 = b[0] * i0
    w1 = (b[1] - l10 * w0) * i1
    w2 = (b[2] - l20 * w0 - l21 * w1) * i2
    w3 = (b[3] - l30 * w0 - l31 * w1 - l32 * w2) * i3
    w4 = (b[4] - l40 * w0 - l41 * w1 - l42 * w2 - l43 * w3) * i4
    w5 = (b[5] - l50 * w0 - l51 * w1 - l52 * w2 - l53 * w3 - l54 * w4) * i5
    y5 = w5 * i5
    y4 = (w4 - l54 * y5) * i4
    y3 = (w3 - l43 * y4 - l53 * y5) * i3
    y2 = (w2 - l32 * y3 - l42 * y4 - l52 * y5) * i2
    y1 = (w1 - l21 * y2 - l31 * y3 - l41 * y4 - l51 * y5) * i1
    y0 = (w0 - l10 * y1 - l20 * y2 - l30 * y3 - l40 * y4 - l50 * y5) * i0
    y[0], y[1], y[2], y[3], y[4], y[5] = y0, y1, y2, y3, y4, y5


@kernel(_nrt=False)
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
    e: np.ndarray,
    y: np.ndarray,
    M: np.ndarray,
    rot: np.ndarray,
    inv_scale2: float,
    free: np.ndarray,
    dq: np.ndarray,
) -> None:
    """Neuron j's step toward target t by the fraction h: ``dq = J^T (J J^T + lam2 I)^-1 e``,
    ``e = [h (p_t - p); weight h log(R_t R^T)]``, ``J = [Z x (p - O); weight Z]``, joint limits
    kept by clamping: a joint the step would take past a limit is set to the limit, its part of
    the step taken from ``e`` and its column from ``J`` (zeroed), and the step is solved again
    for the others (at most n times), so that a neuron against a limit still moves the way the
    others allow instead of stalling. ``J (6, n)``, ``e, y (6,)``, ``M (3, 3)``, ``rot (3,)``,
    ``free, dq (n,)`` are scratch."""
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
        _solve_normal(J, lam2, e, y)
        clamped = False
        for k in range(n):
            dq[k] = 0.0
            if free[k] == 0.0:
                continue
            step = 0.0
            for r in range(6):
                step += J[r, k] * y[r]
            dq[k] = step
            v = q[j, k] + step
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


@kernel(nogil=True)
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
        pose: (N, 12) their tool pose rows (:func:`row_scale` of ``weight``): the forward
            kinematics of q as :func:`tool_poses` gives them (the SOM keeps them so between
            calls); kept so. A neuron's joint axes and origins (its Jacobian) are computed
            when it first moves in the call, so that a short call on a large lattice does not
            walk the chain of every neuron (a 100 x 100 lattice learnt one iteration per call
            spent 90 % of its time there).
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
    frames, last = np.empty((n, 3, 4)), np.empty((3, 4))
    _joint_frames(T_parent_joint, axes, T_last_tool, frames, last)
    walked = np.zeros(N, dtype=np.bool_)  # Z and O of the neuron are its q's
    J = np.empty((6, n))
    e, y = np.empty(6), np.empty(6)
    M, rot = np.empty((3, 3)), np.empty(3)
    free, dq = np.empty(n), np.empty(n)
    dp = np.empty(N)
    lam2 = damping * damping
    w2 = weight * weight
    bmu = -1
    for t in range(target.shape[0]):
        bmu = _best_pose(pose, target, t, w2, M, inv_scale2, dp)
        i0, i1, j0, j1 = _window(bmu, radius[t], gaussian, rows, cols)
        for i in range(i0, i1):
            for jj in range(j0, j1):
                j = i * cols + jj
                h = _lattice_weight(grid, j, bmu, radius[t], alpha[t], euclidean, gaussian)
                if h <= 0.0:
                    continue
                if not walked[j]:  # the same numbers as the rows it was given
                    _tool_pose(q, j, frames, last, pose, Z, O, scale)
                    walked[j] = True
                _pose_step(q, j, h, pose, Z, O, target, t, lower, upper, lam2, weight,
                           J, e, y, M, rot, inv_scale2, free, dq)
                _tool_pose(q, j, frames, last, pose, Z, O, scale)
    return bmu


@kernel(nogil=True)
def best_poses(pose: np.ndarray, target: np.ndarray, weight: float) -> np.ndarray:
    """The best-matching unit of each of ``target (K, 12)`` among ``pose (N, 12)`` in the
    learning's distance (:func:`train_pose`'s competition): ``(K,)`` flat indices."""
    out = np.empty(target.shape[0], dtype=np.int64)
    M, dp = np.empty((3, 3)), np.empty(pose.shape[0])
    scale = weight / math.sqrt(2.0)
    for t in range(target.shape[0]):
        out[t] = _best_pose(pose, target, t, weight * weight, M, 1.0 / (scale * scale), dp)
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
