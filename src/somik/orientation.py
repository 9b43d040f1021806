"""Orientations of the tool: roll-pitch-yaw, rotation matrices, quaternions, slerp, errors.

Conventions (the ones URDF uses):

- **Roll-pitch-yaw** ``(roll, pitch, yaw)``, rad, are fixed-axis angles: the frame is turned by
  ``roll`` about the world x axis, then by ``pitch`` about the world y axis, then by ``yaw``
  about the world z axis, so ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. ``R_world_tool`` maps tool
  coordinates to world coordinates (its columns are the tool's axes in the world).
- **Quaternions** are ``(x, y, z, w)`` (scalar last, as ROS and SciPy write them), unit, with
  ``w >= 0`` when returned (``q`` and ``-q`` are the same rotation).
- **Rotation vectors** (the log map) are ``angle * axis`` (rad), angle in ``[0, pi]``.

Everything is vectorised: the leading dimensions of the arguments are kept, ``(..., 3)`` angles
or vectors, ``(..., 3, 3)`` matrices, ``(..., 4)`` quaternions. Plain numpy; the learning kernel
(:mod:`somik._pose_kernels`) has compiled twins of :func:`log_map` and :func:`rotation_angle`,
and the tests check that they agree.
"""

from __future__ import annotations

import math

import numpy as np

NEAR_HALF_TURN_COS = -0.99
"""Below this cosine of the angle (about 172 deg) :func:`log_map` takes the axis from the
rotation's symmetric part: near a half turn ``sin(angle)`` is small and the antisymmetric part
alone would lose digits of the axis."""

SMALL_ANGLE_RAD = 1e-6
"""Below this angle :func:`exp_map` and :func:`log_map` use the Taylor series of
``sin(x)/x`` and ``(1 - cos(x))/x^2`` (exact to round-off there)."""


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rotation matrices of roll-pitch-yaw angles: ``(..., 3) -> (..., 3, 3)``, rad,
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    a = np.asarray(rpy, dtype=float)
    cr, cp, cy = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sr, sp, sy = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    R = np.empty((*a.shape[:-1], 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw of rotation matrices: ``(..., 3, 3) -> (..., 3)``, rad, pitch in
    ``[-pi/2, pi/2]``, roll and yaw in ``[-pi, pi]``. At pitch = +-pi/2 (gimbal lock) only
    roll -+ yaw is defined: yaw is given as 0 and roll carries the whole turn."""
    R = np.asarray(R, dtype=float)
    cp = np.hypot(R[..., 0, 0], R[..., 1, 0])
    pitch = np.arctan2(-R[..., 2, 0], cp)
    locked = cp < 1e-9
    yaw = np.where(locked, 0.0, np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    # locked: R01 = sin(roll - yaw), R11 = cos(roll - yaw) at pitch +pi/2; at -pi/2 the sum
    locked_roll = np.arctan2(np.sign(-R[..., 2, 0]) * R[..., 0, 1], R[..., 1, 1])
    roll = np.where(locked, locked_roll, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    return np.stack([roll, pitch, yaw], axis=-1)


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)``, ``w >= 0``, of rotation matrices:
    ``(..., 3, 3) -> (..., 4)`` (Shepperd's method: from the largest of ``w`` and the three
    diagonal terms, so no component is found by a small difference)."""
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # 4 w^2, 4 x^2, 4 y^2, 4 z^2, each from the trace and the diagonal
    four = np.stack([1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22,
                     1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22], axis=-1)
    k = np.argmax(four, axis=-1)
    big = 0.5 * np.sqrt(np.maximum(np.take_along_axis(four, k[..., None], -1)[..., 0], 0.0))
    r21, r12, r02 = R[..., 2, 1], R[..., 1, 2], R[..., 0, 2]
    r20, r10, r01 = R[..., 2, 0], R[..., 1, 0], R[..., 0, 1]
    d21, d02, d10 = r21 - r12, r02 - r20, r10 - r01
    s21, s02, s10 = r21 + r12, r02 + r20, r10 + r01
    f = 0.25 / big
    # each row: (x, y, z, w) when the largest of 4 w^2, 4 x^2, 4 y^2, 4 z^2 is that row's
    by_w = np.stack([d21 * f, d02 * f, d10 * f, big], axis=-1)
    by_x = np.stack([big, s10 * f, s02 * f, d21 * f], axis=-1)
    by_y = np.stack([s10 * f, big, s21 * f, d02 * f], axis=-1)
    by_z = np.stack([s02 * f, s21 * f, big, d10 * f], axis=-1)
    q = np.choose(k[..., None], [by_w, by_x, by_y, by_z])
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions ``(x, y, z, w)``: ``(..., 4) -> (..., 3, 3)`` (the
    quaternion is normalised first; a zero quaternion is an error)."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm == 0.0) or not np.all(np.isfinite(norm)):
        raise ValueError("a quaternion must be finite and not zero")
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[..., 0, 1] = 2.0 * (x * y - z * w)
    R[..., 0, 2] = 2.0 * (x * z + y * w)
    R[..., 1, 0] = 2.0 * (x * y + z * w)
    R[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[..., 1, 2] = 2.0 * (y * z - x * w)
    R[..., 2, 0] = 2.0 * (x * z - y * w)
    R[..., 2, 1] = 2.0 * (y * z + x * w)
    R[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrices ``[v]x`` of vectors: ``(..., 3) -> (..., 3, 3)``."""
    v = np.asarray(v, dtype=float)
    S = np.zeros((*v.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def exp_map(v: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors (Rodrigues): ``(..., 3) -> (..., 3, 3)``,
    ``R = I + sin(t)/t [v]x + (1 - cos(t))/t^2 [v]x^2`` with ``t = |v|``."""
    v = np.asarray(v, dtype=float)
    t = np.linalg.norm(v, axis=-1)
    small = t < SMALL_ANGLE_RAD
    safe = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t * t / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - t * t / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    K = skew(v)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def _angle_parts(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(cos(angle) (...,), sin(angle) axis (..., 3), angle (...,))`` of rotation matrices:
    the cosine from the trace, ``sin(angle) axis`` from the antisymmetric part, the angle as
    their atan2 (accurate at every angle, unlike arccos of the trace near 0)."""
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    v = 0.5 * np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                        R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return c, v, np.arctan2(np.linalg.norm(v, axis=-1), c)


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle of rotation matrices, rad in ``[0, pi]``: ``(..., 3, 3) -> (...,)``."""
    return _angle_parts(np.asarray(R, dtype=float))[2]


def log_map(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (``angle * axis``) of rotation matrices: ``(..., 3, 3) -> (..., 3)``,
    the inverse of :func:`exp_map` for angles below pi (at pi exactly the sign of the axis is
    either; this one gives the axis whose largest component is positive)."""
    R = np.asarray(R, dtype=float)
    c, v, t = _angle_parts(R)
    s = np.linalg.norm(v, axis=-1)
    # generic: v = sin(t) axis, so angle * axis = t / sin(t) v (the series near 0)
    small = t < SMALL_ANGLE_RAD
    factor = np.where(small, 1.0 + t * t / 6.0, t / np.where(small, 1.0, np.maximum(s, 1e-300)))
    out = factor[..., None] * v
    half = c < NEAR_HALF_TURN_COS
    if np.any(half):
        # near a half turn: (R + R^T)/2 - cos(t) I = (1 - cos(t)) axis axis^T; its column of the
        # largest diagonal term gives the axis, the antisymmetric part (v) its sign
        Rh, ch, vh, th = R[half], c[half], v[half], t[half]
        B = 0.5 * (Rh + np.swapaxes(Rh, -1, -2)) - ch[:, None, None] * np.eye(3)
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        col = B[np.arange(len(k)), :, k]
        axis = col / np.linalg.norm(col, axis=-1, keepdims=True)
        dot = np.sum(axis * vh, axis=-1)
        axis = np.where((dot < 0.0)[:, None], -axis, axis)
        out[half] = th[:, None] * axis
    return out


def rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vector (world frame) that turns ``R`` onto ``R_target``:
    ``log(R_target R^T)``, ``(..., 3)``, rad; its norm is the angle between them."""
    return log_map(np.asarray(R_target, dtype=float) @ np.swapaxes(np.asarray(R, float), -1, -2))


def rotation_error_angle(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Angle between two orientations, rad in ``[0, pi]``: ``(...,)``."""
    return rotation_angle(np.asarray(R_target, float) @ np.swapaxes(np.asarray(R, float), -1, -2))


def slerp(R_start: np.ndarray, R_end: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation from ``R_start (3, 3)`` to ``R_end (3, 3)`` at ``s`` (K,)
    in [0, 1]: ``(K, 3, 3)`` (a scalar ``s`` gives (3, 3)).

    ``R(s) = exp(s log(R_end R_start^T)) R_start``: a turn about one fixed (world) axis, by the
    angle between the two, at constant angular speed in ``s``, the shorter way round (a half
    turn exactly has two; one is taken, as :func:`log_map` chooses it). For a rotation about a
    fixed axis the angle is exactly linear in ``s``.
    """
    R0 = np.asarray(R_start, dtype=float)
    v = log_map(np.asarray(R_end, dtype=float) @ R0.T)
    s_arr = np.asarray(s, dtype=float)
    return exp_map(s_arr[..., None] * v) @ R0


def rpy_deg_to_matrix(rpy_deg: tuple[float, float, float]) -> np.ndarray:
    """``(3, 3)`` rotation of roll-pitch-yaw given in degrees (the configuration's unit)."""
    return rpy_to_matrix(np.radians(np.asarray(rpy_deg, dtype=float)))


def matrix_to_rpy_deg(R: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw in degrees of one ``(3, 3)`` rotation (for the configuration and the
    GUI), each rounded to 1e-9 deg so that a round trip prints the numbers typed."""
    r, p, y = (round(math.degrees(float(a)), 9) + 0.0 for a in matrix_to_rpy(R))
    return (r, p, y)
