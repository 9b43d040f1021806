"""The paper's model: a waist facing the path and three pitch joints in the arm plane.

For an arm of the paper's type (:func:`~somik.robot.paper_arm`) a neuron holds the planar
angles ``theta (N, 3)`` (shoulder, elbow, wrist, :class:`~somik.robot.PlanarArm`); the waist is
not learned, it faces each path point. What competes (eq. (9)) is the wrist point in the arm
plane, eq. (8) with a = 1; the target is the path point minus the last link along the principal
axis phi (eq. (7)). A learning step moves the wrist by alpha (X - W) (eq. (4), exactly by the
two-link IK or by a damped least-squares step, ``learning.realisation``) and turns the wrist
joint toward phi (eq. (10)); both in :func:`somik._kernels.train_planar`.

The readout side: the branch (elbow-up, elbow-down) is the majority of the neurons the path
uses, a neuron of the other branch is moved onto it by its mirror image (same wrist, tip and
principal axis), and a sample is reachable when the closed-form IK on that branch lies within
the joint limits and the waist can face the point (see :mod:`somik.readout`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from somik import _kernels
from somik._twin import runnable
from somik.errors import stop_if_asked
from somik.models.base import ArmModel, Neurons, ShouldStop, Targets
from somik.models.joints import dls, into_limits, unwrap, wrap_pi
from somik.models.plane import ArmPlane
from somik.robot import Chain, PlanarArm

if TYPE_CHECKING:
    from somik.config import LearningConfig, ReadoutConfig
    from somik.path import PtpPath


@dataclass(frozen=True, eq=False)
class PlanarTargets(Targets):
    """:class:`~somik.models.base.Targets` in the arm plane: ``azimuth (K,)`` the waist angle
    facing each point (in [-pi, pi), rad, as :meth:`~somik.path.PtpPath.plane` gives it),
    ``r, z (K,)`` its arm-plane coordinates (m), ``phi (K,)`` the principal axis asked (rad).
    ``match`` is the wrist target (r - L3 sin phi, z - L3 cos phi), ``tip`` is (r, z)."""

    azimuth: np.ndarray | None = None
    r: np.ndarray | None = None
    z: np.ndarray | None = None
    phi: np.ndarray | None = None


def elbow_sign(theta: np.ndarray) -> np.ndarray:
    """Branch of each planar configuration: sign of the elbow angle, ``(N, m) -> (N,)`` in
    {-1, 0, 1} (0: straight elbow, on both branches)."""
    return np.sign(np.sin(theta[:, 1])).astype(int)


def majority(signs: np.ndarray) -> int:
    """+1 or -1: the branch most of ``signs (N,)`` are on (ties and all-straight: +1)."""
    return -1 if np.count_nonzero(signs < 0) > np.count_nonzero(signs > 0) else 1


class PlanarModel(ArmModel):
    """The planar-wrist model of a chain of the paper's type (see the module docstring).

    Args:
        chain: the arm.
        arm: its planar view, :func:`somik.robot.paper_arm` of ``chain`` (three pitch joints).
    """

    kind = "planar"
    step_cost = 1
    orientation_inputs = ("phi_start_deg", "phi_end_deg")

    def __init__(self, chain: Chain, arm: PlanarArm) -> None:
        self.chain = chain
        self.arm = arm
        self.lower = np.asarray(arm.lower, dtype=float)
        self.upper = np.asarray(arm.upper, dtype=float)
        self._plain: PlanarModel | None = None
        self._plane: ArmPlane | None = None

    # ----------------------------------------------------------------------------------------
    # learning

    def targets(self, path: PtpPath, s: np.ndarray) -> PlanarTargets:
        """Eq. (7): the wrist target is the tip target minus L3 along phi (a = 1)."""
        arm = self.arm
        facing, rho, z = path.plane(s, arm.waist_xy, arm.forward_xy, arm.waist_sign)
        azimuth, r = arm.arm_plane(facing, rho)
        return self._planar_targets(path.point(s), s, r, z, path.phi(s), azimuth)

    def learning_targets(self, path: PtpPath, s: np.ndarray) -> PlanarTargets:
        """:meth:`targets` without the waist's azimuth (None), which learning does not read:
        the arm plane's r and z straight from the points (no angle worked out), the same
        numbers to the bit."""
        p = path.point(s)
        r, z = self.arm.plane_rz(p)
        return self._planar_targets(p, s, r, z, path.phi(s), None)

    def _planar_targets(self, p: np.ndarray, s: np.ndarray, r: np.ndarray, z: np.ndarray,
                        phi: np.ndarray, azimuth: np.ndarray | None) -> PlanarTargets:
        Lm = float(self.arm.lengths[-1])
        wrist = np.stack([r - Lm * np.sin(phi), z - Lm * np.cos(phi)], axis=1)
        return PlanarTargets(
            s=np.asarray(s, dtype=float), p_world=p, match=wrist,
            tip=np.stack([r, z], axis=1), azimuth=azimuth, r=r, z=z, phi=phi,
        )

    def weights(self, state: np.ndarray) -> np.ndarray:
        """Arm-plane wrist (r, z) of every neuron, eq. (8) with a = 1: ``(N, 3) -> (N, 2)``."""
        return runnable(_kernels.wrist_positions)(state, self.arm.lengths, self.arm.L0)

    def tips(self, state: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Arm-plane tool tip (r, z), eq. (8) with a = 0: ``(N, 3) -> (N, 2)``."""
        return runnable(_kernels.tip_positions)(state, self.arm.lengths, self.arm.L0)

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
        """Eqs. (9), (4) and (10) in :func:`somik._kernels.train_planar`."""
        return runnable(_kernels.train_planar)(
            state,
            weights,
            grid,
            np.asarray(self.arm.lengths, dtype=float),
            float(self.arm.L0),
            self.lower,
            self.upper,
            targets.match,
            targets.phi,
            radius,
            alpha,
            learning.distance == "euclidean",
            learning.neighbourhood == "gaussian",
            float(learning.damping),
            learning.orient != "none",
            learning.realisation == "exact",
        )

    def joint_q(self, state: np.ndarray, tips: np.ndarray, eval_targets: Targets) -> np.ndarray:
        """The planar angles with the waist facing the evaluation sample nearest each tip
        (arm plane), clipped to the waist's limits."""
        arm = self.arm
        azimuth = eval_targets.azimuth
        if np.all(azimuth == azimuth[0]):
            waist = np.full(len(tips), azimuth[0])
        else:
            waist = azimuth[runnable(_kernels.nearest)(tips, eval_targets.tip)]
        waist = np.clip(waist, arm.waist_lower, arm.waist_upper)
        return arm.to_q(waist, state)

    def lattice_positions(
        self, q: np.ndarray, state: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Wrist and tip from the arm plane turned by each waist angle (eq. (8))."""
        arm = self.arm
        theta = np.ascontiguousarray(arm.theta_of(q) if state is None else state)
        waist = q[:, arm.waist_index]
        wrist = runnable(_kernels.wrist_positions)(theta, arm.lengths, arm.L0)
        tip = runnable(_kernels.tip_positions)(theta, arm.lengths, arm.L0)
        return (arm.from_plane(waist, wrist[:, 0], wrist[:, 1]),
                arm.from_plane(waist, tip[:, 0], tip[:, 1]))

    # ----------------------------------------------------------------------------------------
    # readout

    def readout_view(self) -> PlanarModel:
        """Pitch joints with signs or zero-pose offsets: the same arm with its planar angles as
        joints (:meth:`~somik.robot.PlanarArm.plain_chain`)."""
        if self.arm.plain:
            return self
        if self._plain is None:
            self._plain = PlanarModel(self.arm.plain_chain(self.chain), self.arm.plain_arm())
        return self._plain

    def from_joint(self, q: np.ndarray) -> np.ndarray:
        return q if self.arm.plain else self.arm.plain_q(q)

    def to_joint(self, q: np.ndarray) -> np.ndarray:
        if self.arm.plain:
            return q
        return np.clip(self.arm.real_q(q), self.chain.lower, self.chain.upper)

    def neurons(
        self, q: np.ndarray, path: PtpPath, readout: ReadoutConfig, should_stop: ShouldStop = None
    ) -> Neurons:
        """The branch: the majority of the best-matching units of ``readout.samples`` evenly
        spaced samples (for every readout); each neuron moved onto it by its mirror."""
        arm = self.arm
        theta = q[:, arm.planar_indices]
        tip = arm.tip(theta)
        s, dist = np.empty(len(tip)), np.empty(len(tip))
        for a in range(0, len(tip), 2048):  # stoppable between blocks; each neuron is its
            stop_if_asked(should_stop, "readout")  # own projection: the numbers of one call
            s[a:a + 2048], dist[a:a + 2048] = self.project(tip[a:a + 2048], path)
        stop_if_asked(should_stop, "readout")
        signs = elbow_sign(theta)
        extra = {"tip": tip, "wrist": arm.wrist(theta)}
        ones = np.ones(len(q), dtype=bool)
        plain = Neurons(q, theta, ones, ~ones, s, dist, 0, extra)
        samples = self.targets(path, path.samples(readout.samples))
        stop_if_asked(should_stop, "readout")
        sign = majority(signs[self.units(plain, samples, should_stop=should_stop)])
        state, ok = self._on_branch(theta, sign)
        return Neurons(q, state, ok, signs == -sign, s, dist, sign, extra)

    def bmu(
        self, neurons: Neurons, targets: Targets, among: np.ndarray | None = None
    ) -> np.ndarray:
        """The sum of the squared tip and wrist distances in the arm plane (eq. (9) with a = 0
        and a = 1 together: position and principal axis, both in metres)."""
        rows = np.arange(len(neurons.q)) if among is None else np.flatnonzero(among)
        tip, wrist = neurons.extra["tip"][rows], neurons.extra["wrist"][rows]
        d2 = np.sum((targets.tip[:, None] - tip[None]) ** 2, axis=-1)
        d2 += np.sum((targets.match[:, None] - wrist[None]) ** 2, axis=-1)
        return rows[np.argmin(d2, axis=1)]

    def joint_path(self, state: np.ndarray, targets: Targets) -> np.ndarray:
        """The waist on each sample's azimuth (unwrapped along the samples), the planar angles
        of ``state``, then every joint into its limits and unwrapped."""
        arm, chain = self.arm, self.chain
        waist = into_limits(
            np.unwrap(targets.azimuth)[:, None], np.array([arm.waist_lower]),
            np.array([arm.waist_upper]),
        )[:, 0]
        q = into_limits(arm.to_q(waist, state), chain.lower, chain.upper)
        return unwrap(q, chain.lower, chain.upper)

    def refine(
        self,
        q0: np.ndarray,
        targets: Targets,
        neurons: Neurons,
        readout: ReadoutConfig,
        should_stop: ShouldStop = None,
        counts: dict[str, float] | None = None,
    ) -> np.ndarray:
        """Refine the planar joints on tip position and principal axis (the waist stays on the
        path's azimuth); the elbow is bounded to the branch's side of 0, so the steps never
        leave the branch."""
        arm, chain, sign = self.arm, self.chain, neurons.branch
        cols = arm.planar_indices
        lower, upper = np.array(arm.lower), np.array(arm.upper)
        if sign > 0:
            lower[1] = max(lower[1], 0.0)
        else:
            upper[1] = min(upper[1], 0.0)
        seed = q0.copy()
        seed[:, cols] = np.clip(seed[:, cols], lower, upper)
        # a seed with the elbow exactly straight sits on the singularity, where the Jacobian has
        # no radial direction and the bounded steps cannot bend the elbow: start 1 mrad inside
        # the branch (the bound itself stays at 0, so out-of-reach samples still stretch fully)
        elbow = cols[1]
        seed[:, elbow] = np.where(np.abs(seed[:, elbow]) < 1e-3, 1e-3 * sign, seed[:, elbow])
        seed[:, cols] = np.clip(seed[:, cols], lower, upper)
        q = dls(chain, seed, targets.p_world, cols, (lower, upper), readout.refine_steps,
                readout.refine_damping, targets.phi, float(arm.lengths[-1]), should_stop)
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
        """The closed form on the branch exists within the joint limits (up to 2 pi turns),
        and the waist of ``q`` faces the point."""
        arm = self.arm
        theta, reachable = arm.ik(targets.r, targets.z, targets.phi, neurons.branch)
        shifted = into_limits(theta, arm.lower, arm.upper)  # clips what no turn brings inside
        turned = np.abs(wrap_pi(shifted - theta)) <= 1e-12
        closed_form = reachable & np.all(turned, axis=1) & arm.within_limits(shifted)
        facing = np.abs(wrap_pi(q[:, arm.waist_index] - np.unwrap(targets.azimuth))) <= 1e-9
        return closed_form & facing

    def phi(self, q: np.ndarray) -> np.ndarray:
        """The sum of the planar angles of ``q`` (in the readout view, they are joints)."""
        return q[:, self.arm.planar_indices].sum(axis=1)

    def phi_target(self, targets: Targets) -> np.ndarray:
        return targets.phi

    def project(self, p_tip: np.ndarray, path: PtpPath) -> tuple[np.ndarray, np.ndarray]:
        """Nearest path point of arm-plane points ``p_tip (N, 2)``.

        The path in the arm plane is ``(r(s), z(s))`` (:meth:`~somik.robot.PlanarArm.plane_rz`),
        a straight line for a path in a vertical plane through the waist axis and a
        hyperbola-like curve otherwise: a grid of 257 points brackets the nearest one, then
        golden-section search narrows the bracket to 1e-10 in s.
        """
        arm = self.arm

        def dist2(s: np.ndarray) -> np.ndarray:
            r, z = arm.plane_rz(path.point(s))
            return (p_tip[:, 0] - r) ** 2 + (p_tip[:, 1] - z) ** 2

        grid = np.linspace(0.0, 1.0, 257)
        r, z = arm.plane_rz(path.point(grid))
        d2 = (p_tip[:, None, 0] - r[None]) ** 2 + (p_tip[:, None, 1] - z[None]) ** 2
        i = np.argmin(d2, axis=1)
        a = grid[np.maximum(i - 1, 0)]
        b = grid[np.minimum(i + 1, len(grid) - 1)]
        g = (math.sqrt(5.0) - 1.0) / 2.0
        c, d = b - g * (b - a), a + g * (b - a)
        fc, fd = dist2(c), dist2(d)
        for _ in range(40):  # bracket 2/256 * 0.618^40 < 1e-10 in s
            left = fc < fd
            b = np.where(left, d, b)
            a = np.where(left, a, c)
            c, d = b - g * (b - a), a + g * (b - a)
            fc, fd = dist2(c), dist2(d)
        s = 0.5 * (a + b)
        return s, np.sqrt(dist2(s))

    def _on_branch(self, theta: np.ndarray, sign: int) -> tuple[np.ndarray, np.ndarray]:
        """Each configuration on branch ``sign``, by its mirror where needed:
        ``(N, 3) -> (theta (N, 3), ok (N,) bool)``; ``ok`` False where the mirror would leave
        the joint limits (that row is returned unchanged, still on the other branch)."""
        arm = self.arm
        wrong = elbow_sign(theta) == -sign
        out = np.array(theta, dtype=float)
        ok = np.ones(len(theta), dtype=bool)
        if np.any(wrong):
            mirrored = into_limits(arm.mirror(theta[wrong]), arm.lower, arm.upper)
            # into_limits clips what no 2 pi shift brings inside: such a row's tip has moved
            fits = np.all(np.isclose(arm.tip(mirrored), arm.tip(theta[wrong]), atol=1e-9), axis=1)
            rows = np.flatnonzero(wrong)
            out[rows[fits]] = mirrored[fits]
            ok[rows[~fits]] = False
        return out, ok

    # ----------------------------------------------------------------------------------------
    # the scene

    def plane(self) -> ArmPlane:
        """The arm plane (:class:`~somik.models.plane.ArmPlane`) of this arm."""
        if self._plane is None:
            self._plane = ArmPlane(self.arm)
        return self._plane

    # ----------------------------------------------------------------------------------------
    # a default path inside the arm's workspace

    def path_joints(self) -> np.ndarray:
        """The waist and the planar joints (the held joints stay at the home pose)."""
        return np.array([self.arm.waist_index, *self.arm.planar_indices])

    def path_axis(
        self, q_start: np.ndarray, q_end: np.ndarray, p_world: np.ndarray, s: np.ndarray
    ) -> tuple[float, float] | None:
        """From the principal axis of ``q_start`` to that of ``q_end``, when every point is
        also reached with its principal axis by the closed form on ``q_start``'s elbow branch
        within the joint limits (the readout's test of reachability); else None."""
        arm = self.arm
        theta_start = arm.theta_of(q_start)
        phi = (float(arm.phi(theta_start)), float(arm.phi(arm.theta_of(q_end))))
        elbow = -1 if np.sin(theta_start[1]) < 0 else 1
        azimuth, r, z = arm.to_plane(p_world)
        theta, reachable = arm.ik(r, z, phi[0] + s * (phi[1] - phi[0]), elbow)
        inside = np.all(_turns_into(theta, arm.lower, arm.upper), axis=-1)
        waist = _turns_into(azimuth, arm.waist_lower, arm.waist_upper)
        return phi if bool(np.all(reachable & inside & waist)) else None


def _turns_into(angle: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Whether each angle, or one of its shifts by a whole turn, lies within its limits."""
    return np.any([(angle + k * 2.0 * math.pi >= lower) & (angle + k * 2.0 * math.pi <= upper)
                   for k in (-1, 0, 1)], axis=0)
