"""The planar view of the paper's arm type on any arm.

:func:`planar_view` recognises the paper's arm type (a waist about the vertical, then joints
about one horizontal axis, then joints held still; any zero pose) and gives its arm-plane
coordinates, eq. (8) of the paper (:class:`PlanarArm`); :func:`paper_arm` is the one rule for
when the paper's algorithm applies.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from somik.errors import SomikError
from somik.path import facing_azimuth
from somik.robot.chain import Chain, home_pose

_PLANAR_TOL = 1e-5
"""Geometric tolerance (m, or unit vector components) of the planar-arm recognition: URDFs
written with rounded angles (rpy 1.5708, 1.57079) are still recognised."""

def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True, eq=False)
class PlanarArm:
    """The arm-plane view of a chain of the paper's Fig. 3 type (arrays are read-only).

    A waist joint about the vertical, then ``m`` pitch joints about one horizontal axis, then
    any joints held at a set value (a wrist roll, a gripper). The SOM works in *planar angles*
    ``theta (N, m)``: ``theta = sign * q + offset`` per pitch joint, chosen so that at
    ``theta = 0`` every link points straight up and positive angles tilt the arm toward +r.
    With them the tool tip in the arm plane is eq. (8) of the paper:
    ``r = sum_l L_l sin(theta_1 + .. + theta_l)``, ``z = L0 + sum_l L_l cos(...)``, where r is
    measured from the first pitch axis (``shoulder_r`` in front of the waist axis) and the arm
    plane lies ``lateral`` m to the side of the waist axis (a real arm's offsets; the paper's arm
    has neither).
    """

    waist_index: int
    planar_indices: np.ndarray
    """(m,) indices in q of the planar (pitch) joints, in chain order."""
    L0: float
    """Height (root-frame z, m) of the first planar axis."""
    lengths: np.ndarray
    """(m,) L1..Lm, m: from each planar axis to the next, the last to the tool tip (in the arm
    plane)."""
    lower: np.ndarray
    """(m,) lower limits of the planar angles, rad."""
    upper: np.ndarray
    """(m,) upper limits of the planar angles, rad."""
    waist_lower: float
    waist_upper: float
    n_joints: int
    waist_xy: np.ndarray
    """(2,) root-frame (x, y) of the waist axis."""
    forward_xy: np.ndarray
    """(2,) unit root-frame direction of +r at waist = 0."""
    waist_sign: float
    """+1 if the waist turns about +z, -1 about -z."""
    signs: np.ndarray = field(default_factory=lambda: np.ones(0))
    """(m,) +1 where a pitch joint turns about the common axis, -1 where about its reverse
    (empty: all +1)."""
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(m,) planar angle at q = 0 of each pitch joint, rad (empty: all 0, the links straight up
    at q = 0)."""
    shoulder_r: float = 0.0
    """Distance (m) of the first planar axis in front of the waist axis, along +r."""
    lateral: float = 0.0
    """Distance (m) of the arm plane from the waist axis, along the pitch axis."""
    held_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    """(h,) indices in q of the joints after the pitch joints, held at ``held_values``."""
    held_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(h,) the angles they are held at, rad."""

    def __post_init__(self) -> None:
        m = len(self.lengths)
        defaults = {"signs": np.ones(m), "offsets": np.zeros(m)}
        for name in ("planar_indices", "lengths", "lower", "upper", "waist_xy", "forward_xy",
                     "signs", "offsets", "held_indices", "held_values"):
            value = getattr(self, name)
            if name in defaults and len(value) == 0:
                value = defaults[name]
            kind = int if name in ("planar_indices", "held_indices") else float
            array = np.array(value, dtype=kind)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def m(self) -> int:
        return len(self.lengths)

    @property
    def plain(self) -> bool:
        """Whether the planar angles are the joint angles themselves (no sign, no offset)."""
        return bool(np.all(self.signs == 1.0) and np.all(np.abs(self.offsets) < 1e-12))

    def theta_of(self, q: np.ndarray) -> np.ndarray:
        """Planar angles of joint vectors: ``q (N, n) -> theta (N, m)``."""
        q = np.asarray(q, dtype=float)
        return self.signs * q[..., self.planar_indices] + self.offsets

    def _points(self, theta: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        if theta.shape[-1] != self.m:
            raise SomikError(f"theta must have {self.m} planar angles per row, got {theta.shape}")
        cum = np.cumsum(theta, axis=-1)[..., : len(lengths)]
        r = np.sum(lengths * np.sin(cum), axis=-1)
        z = self.L0 + np.sum(lengths * np.cos(cum), axis=-1)
        return np.stack([r, z], axis=-1)

    def tip(self, theta: np.ndarray) -> np.ndarray:
        """Arm-plane (r, z) of the tool tip, eq. (8) with a = 0: ``(N, m) -> (N, 2)``."""
        return self._points(theta, self.lengths)

    def wrist(self, theta: np.ndarray) -> np.ndarray:
        """Arm-plane (r, z) of the last planar axis (a = 1): ``(N, m) -> (N, 2)``."""
        return self._points(theta, self.lengths[:-1])

    def phi(self, theta: np.ndarray) -> np.ndarray:
        """Principal axis, the sum of the planar angles (rad from vertical): ``(N, m) -> (N,)``."""
        return np.sum(np.asarray(theta, dtype=float), axis=-1)

    def to_q(self, waist: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Full joint vectors: ``waist (N,)``, ``theta (N, m) -> q (N, n)`` (held joints at
        their held values)."""
        theta = np.asarray(theta, dtype=float)
        waist = np.asarray(waist, dtype=float)
        q = np.zeros((*theta.shape[:-1], self.n_joints))
        q[..., self.waist_index] = waist
        q[..., self.planar_indices] = self.signs * (theta - self.offsets)
        q[..., self.held_indices] = self.held_values
        return q

    def plane_r(self, rho: np.ndarray) -> np.ndarray:
        """Arm-plane r of points ``rho`` (m) from the waist axis, faced by the waist (m)."""
        rho = np.asarray(rho, dtype=float)
        return np.sqrt(np.maximum(rho * rho - self.lateral**2, 0.0)) - self.shoulder_r

    def arm_plane(
        self, facing: np.ndarray, rho: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Waist angle and arm-plane r of points at azimuth ``facing`` (the waist angle that
        points +r straight at them, :func:`somik.path.facing_azimuth`) and distance ``rho``
        (m) from the waist axis: the waist turns back by the angle the lateral offset needs."""
        rho = np.asarray(rho, dtype=float)
        across = np.sqrt(np.maximum(rho * rho - self.lateral**2, 0.0))
        azimuth = _wrap(np.asarray(facing, dtype=float)
                        - self.waist_sign * np.arctan2(self.lateral, across))
        return azimuth, across - self.shoulder_r

    def plane_rz(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arm-plane coordinates of points, the waist facing each: ``p_world (N, 3) ->
        (r (N,), z (N,))`` (:meth:`to_plane` without the waist angle)."""
        p = np.asarray(p_world, dtype=float)
        d = p[..., :2] - self.waist_xy
        return self.plane_r(np.hypot(d[..., 0], d[..., 1])), p[..., 2].copy()

    def to_plane(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Waist angle that faces a point, and its arm-plane coordinates.

        ``p_world (N, 3) -> (azimuth (N,), r (N,), z (N,))``; azimuth in [-pi, pi) is the waist
        angle that puts the point in the arm plane in front of the waist axis (0 on the axis).
        """
        p = np.asarray(p_world, dtype=float)
        d = p[..., :2] - self.waist_xy
        facing = facing_azimuth(d, self.forward_xy, self.waist_sign)
        azimuth, r = self.arm_plane(facing, np.hypot(d[..., 0], d[..., 1]))
        return azimuth, r, p[..., 2].copy()

    def from_plane(self, azimuth: np.ndarray, r: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Root-frame points from a waist angle and arm-plane (r, z): ``(N,) x3 -> (N, 3)``."""
        a = self.waist_sign * np.asarray(azimuth, dtype=float)
        c, s = np.cos(a), np.sin(a)
        f = self.forward_xy
        fx, fy = c * f[0] - s * f[1], s * f[0] + c * f[1]  # +r at this waist angle
        along = np.asarray(r, dtype=float) + self.shoulder_r
        x = self.waist_xy[0] + along * fx - self.lateral * fy
        y = self.waist_xy[1] + along * fy + self.lateral * fx
        return np.stack([x, y, np.broadcast_to(z, x.shape)], axis=-1)

    def within_limits(self, theta: np.ndarray) -> np.ndarray:
        """Whether planar angles lie within the joint limits: ``(N, m) -> (N,) bool``."""
        theta = np.asarray(theta, dtype=float)
        return np.all((theta >= self.lower) & (theta <= self.upper), axis=-1)

    def plain_chain(self, chain: Chain) -> Chain:
        """``chain`` with each pitch joint turned into its planar angle (the same arm, its
        joints counted from the straight-up pose toward +r): FK of ``plain_q(q)`` on it is FK
        of ``q`` on ``chain``; its view has no signs and no offsets."""
        T = np.array(chain.T_parent_joint)
        axes = np.array(chain.axes)
        lower, upper = np.array(chain.lower), np.array(chain.upper)
        for k, i in enumerate(self.planar_indices):
            sign, offset = self.signs[k], self.offsets[k]
            axes[i] = sign * axes[i]
            T[i] = T[i] @ _rotation(axes[i], -offset)
            lower[i], upper[i] = self.lower[k], self.upper[k]
        return dataclasses.replace(chain, axes=axes, T_parent_joint=T, lower=lower, upper=upper)

    def plain_arm(self) -> PlanarArm:
        """This view for :meth:`plain_chain`: the planar angles are its joint angles."""
        m = self.m
        return dataclasses.replace(self, signs=np.ones(m), offsets=np.zeros(m))

    def plain_q(self, q: np.ndarray) -> np.ndarray:
        """Joint vectors of ``chain`` as joint vectors of :meth:`plain_chain`: ``(..., n)``."""
        out = np.array(q, dtype=float)
        out[..., self.planar_indices] = self.theta_of(q)
        return out

    def real_q(self, q_plain: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`plain_q`: ``(..., n) -> (..., n)``."""
        out = np.array(q_plain, dtype=float)
        out[..., self.planar_indices] = self.signs * (
            out[..., self.planar_indices] - self.offsets
        )
        return out

    def mirror(self, theta: np.ndarray) -> np.ndarray:
        """The other elbow branch of 3-link configurations with the same wrist, tip and
        principal axis: the first two links reflected about the line from the shoulder to the
        end of the second link, the third turned back to its old direction.
        ``theta (N, 3) -> (N, 3)``, not yet within the joint limits."""
        L1, L2 = self.lengths[0], self.lengths[1]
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

    def ik(
        self, r: np.ndarray, z: np.ndarray, phi: np.ndarray, elbow: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form IK of a 3-link planar arm: tip (r, z) with principal axis phi.

        The wrist point is the tip minus L3 along phi; the shoulder and elbow solve the two-link
        triangle to it. ``elbow = +1`` takes the elbow angle >= 0 (elbow above the
        shoulder-wrist line when reaching toward +r), ``-1`` the angle <= 0.

        Args:
            r, z, phi: ``(K,)`` target tip in the arm plane (m) and principal axis (rad).
            elbow: +1 or -1, the branch.

        Returns:
            theta ``(K, 3)`` (wrapped to [-pi, pi)) and reachable ``(K,) bool``. Where the wrist
            point is out of reach, theta is the stretched (or folded) pose toward it.
            Joint limits are not applied (see :meth:`within_limits`).
        """
        if self.m != 3:
            raise SomikError(f"ik needs a 3-link planar arm; this one has {self.m} planar joints")
        if elbow not in (1, -1):
            raise SomikError(f"elbow must be +1 or -1, got {elbow!r}")
        L1, L2, L3 = self.lengths
        phi = np.asarray(phi, dtype=float)
        dx = np.asarray(r, dtype=float) - L3 * np.sin(phi)
        dz = np.asarray(z, dtype=float) - L3 * np.cos(phi) - self.L0
        c2 = (dx * dx + dz * dz - L1 * L1 - L2 * L2) / (2.0 * L1 * L2)
        reachable = np.abs(c2) <= 1.0 + 1e-12
        theta2 = elbow * np.arccos(np.clip(c2, -1.0, 1.0))
        theta1 = np.arctan2(dx, dz) - np.arctan2(L2 * np.sin(theta2), L1 + L2 * np.cos(theta2))
        theta3 = phi - theta1 - theta2
        theta = np.stack([_wrap(theta1), theta2, _wrap(theta3)], axis=-1)
        return theta, reachable


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(4, 4) rotation by ``angle`` (rad) about the unit ``axis`` (Rodrigues' formula)."""
    x, y, z = (float(v) for v in axis)
    c, s = math.cos(angle), math.sin(angle)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    T = np.eye(4)
    T[:3, :3] = c * np.eye(3) + s * K + (1.0 - c) * np.outer((x, y, z), (x, y, z))
    return T


def planar_view(chain: Chain) -> PlanarArm | None:
    """The :class:`PlanarArm` view of a chain of the paper's arm type, else None.

    What qualifies: the first joint (the waist) turns about the root's vertical (+z or -z);
    the joints right after it, at least two, turn about one common horizontal axis (each about
    it or about its reverse: the pitch joints); every later joint (a wrist roll, a gripper) is
    held at its :func:`home_pose` value. Anything else (a shoulder that
    rolls, a second axis) is a general chain. The zero pose may be any: the planar angles count
    from the links straight up (``offsets``), the first pitch axis may sit in front of the waist
    axis (``shoulder_r``) and the arm plane to its side (``lateral``), all read from the FK at
    the reference pose (waist and pitch joints at 0, the held joints at their value). Axes are
    compared to 1e-5 (URDFs write pi/2 as 1.57079).
    """
    n = chain.n_joints
    if n < 3:
        return None
    q_ref = home_pose(chain)
    # parallelism does not depend on the waist and pitch angles (the FK of this function's
    # two poses is interpreted, so that loading an arm compiles nothing)
    frames = chain.fk(q_ref, compiled=False)
    axes_world = np.einsum("nij,nj->ni", frames[:-1, :3, :3], chain.axes)
    waist_axis = axes_world[0]
    if abs(abs(waist_axis[2]) - 1.0) > _PLANAR_TOL:
        return None
    pitch = axes_world[1]
    if abs(pitch[2]) > _PLANAR_TOL:
        return None
    k = 1
    while k < n and abs(abs(float(axes_world[k] @ pitch)) - 1.0) <= _PLANAR_TOL:
        k += 1
    planar = np.arange(1, k)
    if len(planar) < 2:
        return None
    signs = np.sign(axes_world[planar] @ pitch)
    side = pitch[:2] / np.linalg.norm(pitch[:2])  # along the pitch axis
    forward = np.array([side[1], -side[0]])  # pitch x z: a positive angle tilts toward it
    q_ref[:k] = 0.0  # the reference pose: waist and pitch joints at 0, the rest held
    points = chain.fk(q_ref, compiled=False)[:, :3, 3]
    waist_xy = points[0, :2]
    chain_points = np.vstack([points[planar], points[-1]])  # pitch axes, then the tool
    rel = chain_points - np.array([*waist_xy, 0.0])
    r = rel[:, :2] @ forward
    z = chain_points[:, 2]
    dr, dz = np.diff(r), np.diff(z)
    lengths = np.hypot(dr, dz)
    if np.any(lengths <= _PLANAR_TOL):
        return None
    beta = np.arctan2(dr, dz)  # each link's direction at q = 0, from vertical toward +r
    offsets = _wrap(np.diff(np.concatenate([[0.0], beta])))
    lower = np.where(signs > 0, chain.lower[planar], -chain.upper[planar]) + offsets
    upper = np.where(signs > 0, chain.upper[planar], -chain.lower[planar]) + offsets
    held = np.arange(k, n)
    return PlanarArm(
        waist_index=0,
        planar_indices=planar,
        L0=float(z[0]),
        lengths=lengths,
        lower=lower,
        upper=upper,
        waist_lower=float(chain.lower[0]),
        waist_upper=float(chain.upper[0]),
        n_joints=n,
        waist_xy=waist_xy,
        forward_xy=forward,
        waist_sign=float(np.sign(waist_axis[2])),
        signs=signs,
        offsets=offsets,
        shoulder_r=float(r[0]),
        lateral=float(rel[-1, :2] @ side),
        held_indices=held,
        held_values=q_ref[held],
    )


def paper_arm(chain: Chain) -> PlanarArm | None:
    """The planar view when the paper's algorithm applies to ``chain``, else None.

    The one rule the SOM, the readout and the app ask: an arm of the paper's type
    (:func:`planar_view`) with exactly three pitch joints, the shoulder and the elbow placing
    the wrist and the wrist setting the principal axis (eqs. (7)-(10)); every other chain is
    learned and read out as a general chain, on its tool point.
    """
    arm = planar_view(chain)
    return arm if arm is not None and arm.m == 3 else None
