"""Rigid-body dynamics of a serial chain of revolute joints, from the URDF's inertials.

The equations of motion of the chain are

    M(q) qdd + b(q, qd) = tau,    b(q, qd) = C(q, qd) qd + g(q),

with ``M`` the joint-space mass matrix, ``C qd`` the Coriolis and centrifugal torques and ``g`` the
gravity torques. They are computed for any serial chain that :func:`somik.robot.load_chain`
reads (revolute joints with arbitrary axes and origins), not only the paper's arm:

- inverse dynamics by the recursive Newton-Euler algorithm (RNEA; Craig, *Introduction to
  Robotics*, ch. 6; Featherstone, *Rigid Body Dynamics Algorithms*, ch. 5), each body's motion and
  forces expressed in its own moving frame; gravity enters as an upward acceleration of the base;
- the mass matrix by the composite-rigid-body algorithm (CRBA; Featherstone ch. 6);
- forward dynamics by solving ``(M + diag(armature)) qdd = tau - b`` with a Cholesky factorisation.

The kernels are numba functions over plain arrays (the chain's ``axes (n, 3)``, joint origins
``T_parent_joint (n, 4, 4)``, body ``mass (n,)``, ``com (n, 3)`` and ``inertia (n, 3, 3)`` about the
com in the joint's moving frame), so that :mod:`somik.tracking` can run a whole simulation inside
one compiled loop. :class:`RigidBodyModel` is the thin numpy wrapper for everything else.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from somik._jit import kernel
from somik._twin import runnable
from somik.errors import SomikError

# --------------------------------------------------------------------------------------------
# numba kernels (plain arrays; every output and workspace array is passed in, none allocated)


@kernel()
def joint_frames(axes, T_parent_joint, q, R, p):
    """Pose of each body in its parent's frame at ``q``.

    Args:
        axes: (n, 3) unit joint axes in the joint frames.
        T_parent_joint: (n, 4, 4) joint origins in the parent body's frame.
        q: (n,) joint angles, rad.
        R: (n, 3, 3) out: rotation taking body-i coordinates to parent coordinates.
        p: (n, 3) out: origin of body i in the parent frame, m.
    """
    n = q.shape[0]
    for i in range(n):
        x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
        c = math.cos(q[i])
        s = math.sin(q[i])
        v = 1.0 - c
        r00 = c + x * x * v
        r01 = x * y * v - z * s
        r02 = x * z * v + y * s
        r10 = y * x * v + z * s
        r11 = c + y * y * v
        r12 = y * z * v - x * s
        r20 = z * x * v - y * s
        r21 = z * y * v + x * s
        r22 = c + z * z * v
        for r in range(3):
            a0 = T_parent_joint[i, r, 0]
            a1 = T_parent_joint[i, r, 1]
            a2 = T_parent_joint[i, r, 2]
            R[i, r, 0] = a0 * r00 + a1 * r10 + a2 * r20
            R[i, r, 1] = a0 * r01 + a1 * r11 + a2 * r21
            R[i, r, 2] = a0 * r02 + a1 * r12 + a2 * r22
            p[i, r] = T_parent_joint[i, r, 3]


@kernel()
def rnea(axes, R, p, mass, com, inertia, qd, qdd, a_base, rws, tau):
    """Recursive Newton-Euler inverse dynamics at the poses ``R, p`` from :func:`joint_frames`.

    Args:
        axes, mass, com, inertia: the chain's (n, 3), (n,), (n, 3), (n, 3, 3) arrays.
        R, p: (n, 3, 3), (n, 3) from :func:`joint_frames`.
        qd, qdd: (n,) joint velocities (rad/s) and accelerations (rad/s^2).
        a_base: (3,) acceleration of the root frame, m/s^2 (minus gravity for the gravity load).
        rws: workspace, five (n, 3) arrays: each body's angular velocity and acceleration,
            origin acceleration, and the force and moment its parent exerts on it.
        tau: (n,) out: joint torques, N m.
    """
    w, wd, acc, f, tq = rws
    n = qd.shape[0]
    wx = 0.0
    wy = 0.0
    wz = 0.0
    dwx = 0.0
    dwy = 0.0
    dwz = 0.0
    ax = a_base[0]
    ay = a_base[1]
    az = a_base[2]
    for i in range(n):
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        # parent's acceleration carried to this origin (parent frame): a + dw x p + w x (w x p)
        cx = wy * pz - wz * py
        cy = wz * px - wx * pz
        cz = wx * py - wy * px
        ux = ax + (dwy * pz - dwz * py) + (wy * cz - wz * cy)
        uy = ay + (dwz * px - dwx * pz) + (wz * cx - wx * cz)
        uz = az + (dwx * py - dwy * px) + (wx * cy - wy * cx)
        # into this body's frame: R^T
        ex, ey, ez = axes[i, 0], axes[i, 1], axes[i, 2]
        tx = R[i, 0, 0] * wx + R[i, 1, 0] * wy + R[i, 2, 0] * wz
        ty = R[i, 0, 1] * wx + R[i, 1, 1] * wy + R[i, 2, 1] * wz
        tz = R[i, 0, 2] * wx + R[i, 1, 2] * wy + R[i, 2, 2] * wz
        sx = R[i, 0, 0] * dwx + R[i, 1, 0] * dwy + R[i, 2, 0] * dwz
        sy = R[i, 0, 1] * dwx + R[i, 1, 1] * dwy + R[i, 2, 1] * dwz
        sz = R[i, 0, 2] * dwx + R[i, 1, 2] * dwy + R[i, 2, 2] * dwz
        ax = R[i, 0, 0] * ux + R[i, 1, 0] * uy + R[i, 2, 0] * uz
        ay = R[i, 0, 1] * ux + R[i, 1, 1] * uy + R[i, 2, 1] * uz
        az = R[i, 0, 2] * ux + R[i, 1, 2] * uy + R[i, 2, 2] * uz
        v = qd[i]
        # w_i = R^T w + e qd;  dw_i = R^T dw + (R^T w) x e qd + e qdd
        dwx = sx + (ty * ez - tz * ey) * v + ex * qdd[i]
        dwy = sy + (tz * ex - tx * ez) * v + ey * qdd[i]
        dwz = sz + (tx * ey - ty * ex) * v + ez * qdd[i]
        wx = tx + ex * v
        wy = ty + ey * v
        wz = tz + ez * v
        w[i, 0], w[i, 1], w[i, 2] = wx, wy, wz
        wd[i, 0], wd[i, 1], wd[i, 2] = dwx, dwy, dwz
        acc[i, 0], acc[i, 1], acc[i, 2] = ax, ay, az
    for i in range(n - 1, -1, -1):
        m = mass[i]
        cx, cy, cz = com[i, 0], com[i, 1], com[i, 2]
        wx, wy, wz = w[i, 0], w[i, 1], w[i, 2]
        dwx, dwy, dwz = wd[i, 0], wd[i, 1], wd[i, 2]
        # acceleration of the com: a + dw x c + w x (w x c)
        kx = wy * cz - wz * cy
        ky = wz * cx - wx * cz
        kz = wx * cy - wy * cx
        Fx = m * (acc[i, 0] + (dwy * cz - dwz * cy) + (wy * kz - wz * ky))
        Fy = m * (acc[i, 1] + (dwz * cx - dwx * cz) + (wz * kx - wx * kz))
        Fz = m * (acc[i, 2] + (dwx * cy - dwy * cx) + (wx * ky - wy * kx))
        # N = I dw + w x (I w)
        i00, i01, i02 = inertia[i, 0, 0], inertia[i, 0, 1], inertia[i, 0, 2]
        i10, i11, i12 = inertia[i, 1, 0], inertia[i, 1, 1], inertia[i, 1, 2]
        i20, i21, i22 = inertia[i, 2, 0], inertia[i, 2, 1], inertia[i, 2, 2]
        Iwx = i00 * wx + i01 * wy + i02 * wz
        Iwy = i10 * wx + i11 * wy + i12 * wz
        Iwz = i20 * wx + i21 * wy + i22 * wz
        Nx = i00 * dwx + i01 * dwy + i02 * dwz + (wy * Iwz - wz * Iwy)
        Ny = i10 * dwx + i11 * dwy + i12 * dwz + (wz * Iwx - wx * Iwz)
        Nz = i20 * dwx + i21 * dwy + i22 * dwz + (wx * Iwy - wy * Iwx)
        fx, fy, fz = Fx, Fy, Fz
        nx = Nx + (cy * Fz - cz * Fy)
        ny = Ny + (cz * Fx - cx * Fz)
        nz = Nz + (cx * Fy - cy * Fx)
        if i + 1 < n:
            j = i + 1
            # child's force and moment carried into this frame: R_j f_j, R_j n_j + p_j x R_j f_j
            gx = R[j, 0, 0] * f[j, 0] + R[j, 0, 1] * f[j, 1] + R[j, 0, 2] * f[j, 2]
            gy = R[j, 1, 0] * f[j, 0] + R[j, 1, 1] * f[j, 1] + R[j, 1, 2] * f[j, 2]
            gz = R[j, 2, 0] * f[j, 0] + R[j, 2, 1] * f[j, 1] + R[j, 2, 2] * f[j, 2]
            hx = R[j, 0, 0] * tq[j, 0] + R[j, 0, 1] * tq[j, 1] + R[j, 0, 2] * tq[j, 2]
            hy = R[j, 1, 0] * tq[j, 0] + R[j, 1, 1] * tq[j, 1] + R[j, 1, 2] * tq[j, 2]
            hz = R[j, 2, 0] * tq[j, 0] + R[j, 2, 1] * tq[j, 1] + R[j, 2, 2] * tq[j, 2]
            px, py, pz = p[j, 0], p[j, 1], p[j, 2]
            fx += gx
            fy += gy
            fz += gz
            nx += hx + (py * gz - pz * gy)
            ny += hy + (pz * gx - px * gz)
            nz += hz + (px * gy - py * gx)
        f[i, 0], f[i, 1], f[i, 2] = fx, fy, fz
        tq[i, 0], tq[i, 1], tq[i, 2] = nx, ny, nz
        tau[i] = axes[i, 0] * nx + axes[i, 1] * ny + axes[i, 2] * nz


@kernel()
def crba(axes, R, p, mass, com, inertia, cws, M):
    """Composite-rigid-body mass matrix at the poses ``R, p`` from :func:`joint_frames`.

    Args:
        axes, mass, com, inertia: the chain's (n, 3), (n,), (n, 3), (n, 3, 3) arrays.
        R, p: (n, 3, 3), (n, 3) poses.
        cws: workspace ``(Ic (n, 3, 3), hc (n, 3), mc (n,), A (3, 3))``: each composite body's
            rotational inertia about its origin, first moment of mass (kg m) and mass (kg);
            scratch.
        M: (n, n) out: the mass matrix, kg m^2.
    """
    Ic, hc, mc, A = cws
    n = mass.shape[0]
    for i in range(n):
        m = mass[i]
        cx, cy, cz = com[i, 0], com[i, 1], com[i, 2]
        c2 = cx * cx + cy * cy + cz * cz
        for r in range(3):
            for k in range(3):
                Ic[i, r, k] = inertia[i, r, k] - m * com[i, r] * com[i, k]
            Ic[i, r, r] += m * c2
            hc[i, r] = m * com[i, r]
        mc[i] = m
    for i in range(n - 1, 0, -1):
        # move composite i into its parent's frame and add it there
        m = mc[i]
        h0 = R[i, 0, 0] * hc[i, 0] + R[i, 0, 1] * hc[i, 1] + R[i, 0, 2] * hc[i, 2]
        h1 = R[i, 1, 0] * hc[i, 0] + R[i, 1, 1] * hc[i, 1] + R[i, 1, 2] * hc[i, 2]
        h2 = R[i, 2, 0] * hc[i, 0] + R[i, 2, 1] * hc[i, 1] + R[i, 2, 2] * hc[i, 2]
        p0, p1, p2 = p[i, 0], p[i, 1], p[i, 2]
        hp = h0 * p0 + h1 * p1 + h2 * p2
        pp = p0 * p0 + p1 * p1 + p2 * p2
        hv = (h0, h1, h2)
        pv = (p0, p1, p2)
        for a in range(3):  # A = I R^T
            for k in range(3):
                A[a, k] = (
                    Ic[i, a, 0] * R[i, k, 0] + Ic[i, a, 1] * R[i, k, 1] + Ic[i, a, 2] * R[i, k, 2]
                )
        for r in range(3):
            for k in range(3):
                rir = R[i, r, 0] * A[0, k] + R[i, r, 1] * A[1, k] + R[i, r, 2] * A[2, k]
                # parallel axis with a first moment h:
                #   + 2 (h.p) E - p h^T - h p^T + m (|p|^2 E - p p^T)
                extra = -pv[r] * hv[k] - hv[r] * pv[k] - m * pv[r] * pv[k]
                if r == k:
                    extra += 2.0 * hp + m * pp
                Ic[i - 1, r, k] += rir + extra
        hc[i - 1, 0] += h0 + m * p0
        hc[i - 1, 1] += h1 + m * p1
        hc[i - 1, 2] += h2 + m * p2
        mc[i - 1] += m
    for i in range(n):
        ex, ey, ez = axes[i, 0], axes[i, 1], axes[i, 2]
        # force and moment (about the origin) that a unit acceleration of joint i needs
        fx = ey * hc[i, 2] - ez * hc[i, 1]
        fy = ez * hc[i, 0] - ex * hc[i, 2]
        fz = ex * hc[i, 1] - ey * hc[i, 0]
        nx = Ic[i, 0, 0] * ex + Ic[i, 0, 1] * ey + Ic[i, 0, 2] * ez
        ny = Ic[i, 1, 0] * ex + Ic[i, 1, 1] * ey + Ic[i, 1, 2] * ez
        nz = Ic[i, 2, 0] * ex + Ic[i, 2, 1] * ey + Ic[i, 2, 2] * ez
        M[i, i] = ex * nx + ey * ny + ez * nz
        for j in range(i, 0, -1):
            gx = R[j, 0, 0] * fx + R[j, 0, 1] * fy + R[j, 0, 2] * fz
            gy = R[j, 1, 0] * fx + R[j, 1, 1] * fy + R[j, 1, 2] * fz
            gz = R[j, 2, 0] * fx + R[j, 2, 1] * fy + R[j, 2, 2] * fz
            px, py, pz = p[j, 0], p[j, 1], p[j, 2]
            mx = R[j, 0, 0] * nx + R[j, 0, 1] * ny + R[j, 0, 2] * nz + (py * gz - pz * gy)
            my = R[j, 1, 0] * nx + R[j, 1, 1] * ny + R[j, 1, 2] * nz + (pz * gx - px * gz)
            mz = R[j, 2, 0] * nx + R[j, 2, 1] * ny + R[j, 2, 2] * nz + (px * gy - py * gx)
            fx, fy, fz = gx, gy, gz
            nx, ny, nz = mx, my, mz
            value = axes[j - 1, 0] * nx + axes[j - 1, 1] * ny + axes[j - 1, 2] * nz
            M[j - 1, i] = value
            M[i, j - 1] = value


@kernel(inline="always")
def cholesky_factor(A):
    """Overwrite the lower triangle of a symmetric ``A (n, n)`` by its Cholesky factor ``L``
    (``A = L L^T``). Returns False, leaving ``A`` undefined, if ``A`` is not positive definite."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / d
    return True


@kernel(inline="always")
def cholesky_substitute(L, b, x):
    """Solve ``L L^T x = b`` with the factor ``L`` from :func:`cholesky_factor`."""
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@kernel()
def cholesky_solve(A, b, x):
    """Solve ``A x = b`` for a symmetric positive definite ``A (n, n)`` (overwritten by its
    Cholesky factor). Returns False, leaving ``x`` undefined, if ``A`` is not positive definite."""
    if not cholesky_factor(A):
        return False
    cholesky_substitute(A, b, x)
    return True


@kernel()
def new_workspace(n):
    """Workspace of :func:`forward_dynamics` for an ``n``-joint chain: the tuple
    ``(R, p, rws, cws, M, bias, zero)``, passed on as its seven arguments (unpacked once by the
    caller: unpacking it at every call would cost more than the dynamics' arithmetic)."""
    rws = (np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)))
    cws = (np.empty((n, 3, 3)), np.empty((n, 3)), np.empty(n), np.empty((3, 3)))
    R, p = np.empty((n, 3, 3)), np.empty((n, 3))
    return R, p, rws, cws, np.empty((n, n)), np.empty(n), np.zeros(n)


@kernel(inline="always")
def forward_dynamics(
    axes, T_parent_joint, mass, com, inertia, a_base, armature, q, qd, tau, qdd,
    R, p, rws, cws, M, bias, zero,
):
    """Joint accelerations ``qdd (n,)`` (out) from ``(M + diag(armature)) qdd = tau - b(q, qd)``.

    ``armature (n,)`` is inertia added to each joint (a motor rotor reflected through its gear);
    ``R ... zero`` are the seven items of a :func:`new_workspace`. Returns False if the mass
    matrix is not positive definite.
    """
    joint_frames(axes, T_parent_joint, q, R, p)
    rnea(axes, R, p, mass, com, inertia, qd, zero, a_base, rws, bias)
    crba(axes, R, p, mass, com, inertia, cws, M)
    n = q.shape[0]
    for i in range(n):
        M[i, i] += armature[i]
        bias[i] = tau[i] - bias[i]
    return cholesky_solve(M, bias, qdd)


@kernel()
def gravity_torque(axes, T_parent_joint, mass, com, inertia, a_base, q, out, R, p, rws, zero):
    """Gravity torques ``out (n,)`` at ``q`` (``a_base`` = minus gravity), N m; ``R, p, rws,
    zero`` from a :func:`new_workspace`."""
    joint_frames(axes, T_parent_joint, q, R, p)
    rnea(axes, R, p, mass, com, inertia, zero, zero, a_base, rws, out)


@kernel()
def inverse_dynamics_rows(axes, T_parent_joint, mass, com, inertia, a_base, q, qd, qdd, out):
    """``out[k] = M(q_k) qdd_k + C(q_k, qd_k) qd_k + g(q_k)`` (K, n), N m, by RNEA at each row
    ``k`` of ``q, qd, qdd (K, n)`` (rad, rad/s, rad/s^2; ``a_base`` = minus gravity)."""
    R, p, rws = new_workspace(q.shape[1])[:3]
    for k in range(q.shape[0]):
        joint_frames(axes, T_parent_joint, q[k], R, p)
        rnea(axes, R, p, mass, com, inertia, qd[k], qdd[k], a_base, rws, out[k])


@kernel()
def stop_at_limits(axes, T_parent_joint, mass, com, inertia, armature, lower, upper, q, qd,
                   hold, R, p, cws, M, unit, col, minv):
    """The joint stops: an inelastic (plastic) impact of the joints on or past a position
    limit that move outward. ``q`` is put back on the limits, and the impulses at those joints
    alone stop them together: with ``W = (M(q) + diag(armature))^-1`` and ``A`` the stopped
    joints, ``qd <- qd - W[:, A] W[A, A]^-1 qd[A]``, which sets ``qd[A]`` to 0 and changes the
    other joints' velocities as the coupling of the bodies makes them. That is the projection
    of ``qd`` onto the velocities with ``qd[A] = 0`` in the kinetic energy's metric, so it
    removes the least kinetic energy that stops them and never creates any. A joint on a stop
    that the impulses set moving outward joins ``A`` and the impact is taken again (at most
    ``n`` times). Returns the number of joints stopped (0: no joint on or past a limit moved
    outward; -1: the mass matrix is not positive definite); ``q`` and ``qd`` (n,) are updated
    in place, ``R, p, cws, M`` a :func:`new_workspace`'s, ``unit, col (n,)`` and
    ``minv (n, n)`` scratch."""
    n = q.shape[0]
    moving_out = False
    for i in range(n):
        if q[i] >= upper[i]:
            q[i] = upper[i]
            moving_out |= qd[i] > 0.0 or hold[i]
        elif q[i] <= lower[i]:
            q[i] = lower[i]
            moving_out |= qd[i] < 0.0 or hold[i]
    if not moving_out:
        return 0
    joint_frames(axes, T_parent_joint, q, R, p)
    crba(axes, R, p, mass, com, inertia, cws, M)
    for k in range(n):
        M[k, k] += armature[k]
    if not cholesky_factor(M):
        return -1
    for j in range(n):  # column j of W: solve with the unit vector j
        for k in range(n):
            unit[k] = 1.0 if k == j else 0.0
        cholesky_substitute(M, unit, col)
        for k in range(n):
            minv[k, j] = col[k]
    stopped = np.zeros(n, dtype=np.bool_)
    count = 0
    for _ in range(n):
        grew = False
        for i in range(n):
            if not stopped[i] and ((q[i] >= upper[i] and (qd[i] > 0.0 or hold[i]))
                                   or (q[i] <= lower[i] and (qd[i] < 0.0 or hold[i]))):
                stopped[i] = True
                count += 1
                grew = True
        if not grew:
            break
        # W[A, A] x = qd[A] (the other rows and columns the unit matrix's, x 0 there)
        for i in range(n):
            for j in range(n):
                M[i, j] = minv[i, j] if stopped[i] and stopped[j] else 0.0
            if not stopped[i]:
                M[i, i] = 1.0
            unit[i] = qd[i] if stopped[i] else 0.0
        if not cholesky_solve(M, unit, col):
            return -1
        for k in range(n):
            for j in range(n):
                if stopped[j]:
                    qd[k] -= minv[k, j] * col[j]
        for i in range(n):
            if stopped[i]:
                qd[i] = 0.0  # exactly, not up to round-off
    return count


# --------------------------------------------------------------------------------------------
# the numpy wrapper


def _array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """A writable C-ordered float64 copy (one array type for the numba kernels)."""
    try:
        a = np.array(value, dtype=np.float64, order="C")
    except (TypeError, ValueError):
        raise SomikError(f"{name} must be numbers of shape {shape}, got {value!r}") from None
    if a.shape != shape:
        raise SomikError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SomikError(f"{name} must be finite, got {a.tolist()}")
    return a


class RigidBodyModel:
    """Mass matrix, bias, gravity, inverse and forward dynamics and energy of a chain.

    Args:
        chain: a :class:`somik.robot.Chain` (``axes (n, 3)``, ``T_parent_joint (n, 4, 4)``,
            ``mass (n,)``, ``com (n, 3)``, ``inertia (n, 3, 3)`` of each joint's moving body).
        gravity: (3,) gravitational acceleration in the chain's root frame, m/s^2.

    Every method takes one configuration: ``q, qd, qdd, tau`` of shape ``(n,)`` (rad, rad/s,
    rad/s^2, N m); bad shapes or non-finite values raise :class:`~somik.errors.SomikError`.
    """

    def __init__(self, chain: Any, gravity: Any = (0.0, 0.0, -9.81)) -> None:
        n = int(chain.n_joints)
        self.n_joints = n
        self.joint_names: tuple[str, ...] = tuple(chain.joint_names)
        self.axes = _array("chain.axes", chain.axes, (n, 3))
        self.T_parent_joint = _array("chain.T_parent_joint", chain.T_parent_joint, (n, 4, 4))
        self.mass = _array("chain.mass", chain.mass, (n,))
        self.com = _array("chain.com", chain.com, (n, 3))
        self.inertia = _array("chain.inertia", chain.inertia, (n, 3, 3))
        self.gravity_world = _array("gravity", gravity, (3,))
        if np.any(self.mass < 0):
            raise SomikError(f"body masses must be >= 0 kg, got {self.mass.tolist()}")
        self.a_base = -self.gravity_world
        self._ws = runnable(new_workspace)(n)
        self._zero = np.zeros(n)

    def arrays(self) -> tuple[np.ndarray, ...]:
        """``(axes, T_parent_joint, mass, com, inertia, a_base)`` for the numba kernels."""
        return (self.axes, self.T_parent_joint, self.mass, self.com, self.inertia, self.a_base)

    def _q(self, name: str, value: Any) -> np.ndarray:
        return _array(name, value, (self.n_joints,))

    def mass_matrix(self, q: Any) -> np.ndarray:
        """``M(q) (n, n)``, kg m^2: symmetric, positive definite when every joint moves mass."""
        q = self._q("q", q)
        R, p, cws = self._ws[0], self._ws[1], self._ws[3]
        runnable(joint_frames)(self.axes, self.T_parent_joint, q, R, p)
        out = np.empty((self.n_joints, self.n_joints))
        runnable(crba)(self.axes, R, p, self.mass, self.com, self.inertia, cws, out)
        return out

    def inverse_dynamics(self, q: Any, qd: Any, qdd: Any) -> np.ndarray:
        """``tau = M(q) qdd + C(q, qd) qd + g(q)`` (n,), N m, by RNEA."""
        q, qd, qdd = self._q("q", q), self._q("qd", qd), self._q("qdd", qdd)
        R, p, rws = self._ws[0], self._ws[1], self._ws[2]
        runnable(joint_frames)(self.axes, self.T_parent_joint, q, R, p)
        out = np.empty(self.n_joints)
        runnable(rnea)(
            self.axes, R, p, self.mass, self.com, self.inertia, qd, qdd, self.a_base, rws, out
        )
        return out

    def bias(self, q: Any, qd: Any) -> np.ndarray:
        """``b = C(q, qd) qd + g(q)`` (n,), N m: the torque that holds ``qdd = 0``."""
        return self.inverse_dynamics(q, qd, self._zero)

    def gravity(self, q: Any) -> np.ndarray:
        """``g(q)`` (n,), N m: the torque that holds the arm still against gravity."""
        return self.inverse_dynamics(q, self._zero, self._zero)

    def forward_dynamics(self, q: Any, qd: Any, tau: Any) -> np.ndarray:
        """``qdd = M(q)^-1 (tau - b(q, qd))`` (n,), rad/s^2."""
        q, qd, tau = self._q("q", q), self._q("qd", qd), self._q("tau", tau)
        out = np.empty(self.n_joints)
        ok = runnable(forward_dynamics)(*self.arrays(), self._zero, q, qd, tau, out, *self._ws)
        if not ok:
            raise SomikError(
                "the mass matrix is not positive definite: every joint must move a body with "
                "mass or rotational inertia about its axis"
            )
        return out

    def energy(self, q: Any, qd: Any) -> float:
        """Kinetic plus potential energy, J (potential zero at the root frame's origin)."""
        q, qd = self._q("q", q), self._q("qd", qd)
        kinetic = 0.5 * float(qd @ self.mass_matrix(q) @ qd)
        R, p = self._ws[0], self._ws[1]
        runnable(joint_frames)(self.axes, self.T_parent_joint, q, R, p)
        rot = np.eye(3)
        pos = np.zeros(3)
        potential = 0.0
        for i in range(self.n_joints):
            pos = pos + rot @ p[i]
            rot = rot @ R[i]
            potential -= self.mass[i] * float(self.gravity_world @ (pos + rot @ self.com[i]))
        return kinetic + potential
