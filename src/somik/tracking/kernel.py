"""The compiled simulation: DC-motor joints on the chain's rigid-body dynamics, RK4, stops.

Motor (per joint; :class:`~somik.config.MotorConfig`). Gear ratio ``G``, torque constant
``k_t``, back-EMF constant ``k_e``, resistance ``R``, rotor inertia ``J_m``, shaft friction
``b_m`` (viscous) and ``tau_c`` (Coulomb), supply ``V_s``. The winding inductance is neglected
(``L/R`` is 0.2 ms for the default motor, against a 1 ms control period), so the current is
``i = (V - k_e G qd) / R``. The joint torque is

    tau = G k_t i - G^2 b_m qd - G tau_c tanh(G qd / omega_c),

the Coulomb term smoothed over the shaft speed ``omega_c`` (``coulomb_velocity``) to keep the
integrator well behaved; the rotor adds ``G^2 J_m`` to the diagonal of the mass matrix (its
gyroscopic coupling is neglected) and the gearbox is ideal. The amplifier limits the current to
``effort / (G k_t)``, the URDF's effort limit, so the motor torque at the joint, ``G k_t i``,
never exceeds it (driving or braking); the voltage is still clipped to the supply.

Amplifier. At each control tick the controller's law gives a joint-torque demand ``tau_d``
(:func:`somik.tracking.controllers.torque_demand`), and the amplifier applies the voltage that
would give ``tau_d`` at stall, ``V = R tau_d / (G k_t)``, clipped to ``+-V_s``, held until the
next tick.

Joint stops (position limits). A joint that reaches a limit stops there in an inelastic impact:
the integrator step is cut where the joint reaches the limit (the first root of the cubic
Hermite interpolant of its angle over the step), and impulses at the joints on their stops alone
remove their velocities into the stops together, ``qd <- qd - W[:, A] W[A, A]^-1 qd[A]`` with
``W = (M + diag(G^2 J_m))^-1`` (:func:`somik.dynamics.stop_at_limits`): the other joints'
velocities change as the bodies' coupling makes them, and kinetic energy is only removed (the
impact is a projection in the kinetic energy's metric). The joint then rests on the stop, held
at ``qd_i = qdd_i = 0`` by the stop's torque, which does no work. It is released as soon as
that torque would have to pull it onto the stop, or an impact at another joint gives it a
velocity away from the stop; a joint that would leave its stop and come back to it within one
integrator step stays on it (stopped there, which removes energy too). So no joint is ever past
its limits (they are the tolerance: a joint ends each step within or exactly on them), and the
stops never add energy: passive falls of every published arm (motors off, 3 s) gain at most
RK4's own error (``tests/test_limits.py``).

Integration. Between control ticks the voltage is held and the state ``(q, qd)`` is advanced by
``substeps`` classical Runge-Kutta (RK4) steps, all inside one numba loop. The step is checked
against the fastest motor time constant (``G^2 J_m`` over the motor's damping) before a run.
"""

from __future__ import annotations

import math

import numpy as np

from somik._jit import kernel
from somik.dynamics import (
    cholesky_solve,
    crba,
    joint_frames,
    new_workspace,
    rnea,
    stop_at_limits,
)
from somik.tracking.controllers import torque_demand

STOP_EVENTS = 4
"""Most impacts on the joint stops located within one integrator step (more, within one step,
are put back on their stops where the step ends)."""


@kernel()
def _solve_held(M, bias, locked, Mr, rhs, qdd, q, upper, release):
    """Joint accelerations ``qdd (n,)`` (out) of ``M qdd = bias + stop torques`` with the
    ``locked`` joints resting on their stops held there (``qdd_i = 0``: the free joints'
    system, a locked joint's row and column made the unit matrix's). With ``release``, a joint
    whose stop would have to pull it (a stop torque ``(M qdd - bias)_i`` toward the limit at
    ``q``, upper if ``q_i >= upper_i``) leaves the stop (``locked`` updated) and the rest are
    solved again. ``Mr (n, n)``, ``rhs (n,)`` are scratch. False if the mass matrix is not
    positive definite."""
    n = bias.shape[0]
    for _ in range(n + 1):
        for i in range(n):
            for j in range(n):
                Mr[i, j] = 0.0 if locked[i] or locked[j] else M[i, j]
            if locked[i]:
                Mr[i, i] = 1.0
            rhs[i] = 0.0 if locked[i] else bias[i]
        if not cholesky_solve(Mr, rhs, qdd):
            return False
        if not release:
            return True
        released = False
        for i in range(n):
            if locked[i]:
                push = -bias[i]
                for j in range(n):
                    push += M[i, j] * qdd[j]
                if push > 0.0 if q[i] >= upper[i] else push < 0.0:
                    locked[i] = False
                    released = True
        if not released:
            return True
    return True


CROSSING_SAMPLES = 16
"""Points of a step at which :func:`_crossing` looks for the first one past the limit."""


@kernel()
def _crossing(q0, qd0, q1, qd1, step, limit):
    """Fraction of a step, in [0, 1], at which a joint going from ``q0`` (at most ``limit``)
    to ``q1`` (past it), with velocities ``qd0``, ``qd1``, first reaches ``limit``: the
    first root of the cubic Hermite interpolant of its angle, so a joint that starts on the
    limit moving away and comes back within the step is caught where it comes back (a linear
    guess would put that at the step's start and let the joint end the step past its stop)."""
    a, b = 0.0, 1.0
    for k in range(1, CROSSING_SAMPLES + 1):
        t = k / CROSSING_SAMPLES
        if _hermite(q0, qd0, q1, qd1, step, t) > limit:
            a, b = (k - 1) / CROSSING_SAMPLES, t
            break
    for _ in range(40):  # bisection: the root within 1e-12 of the step
        mid = 0.5 * (a + b)
        if _hermite(q0, qd0, q1, qd1, step, mid) > limit:
            b = mid
        else:
            a = mid
    return a


@kernel()
def _hermite(q0, qd0, q1, qd1, step, t):
    """The cubic Hermite interpolant of an angle over a step at the fraction ``t``."""
    t2 = t * t
    t3 = t2 * t
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * q0 + (t3 - 2.0 * t2 + t) * step * qd0
            + (-2.0 * t3 + 3.0 * t2) * q1 + (t3 - t2) * step * qd1)


@kernel()
def run_ticks(chain, motor, stops, law, q_ref, state, dt, substeps, out):
    """Simulate ``N = len(q_ref)`` control ticks; returns the number of ticks completed.

    Args:
        chain: ``(axes, T_parent_joint, mass, com, inertia, a_base)``, the chain
            (:meth:`somik.dynamics.RigidBodyModel.arrays`).
        motor: ``(armature, gear, kt, ke, res, visc, coul, coul_speed, v_max, i_max)``, each
            (n,): reflected rotor inertia G^2 J_m (kg m^2); the motor's G, k_t, k_e, R, b_m,
            tau_c, omega_c; supply voltage (V); the amplifier's current limit (A, the effort
            limit over G k_t; inf: none).
        stops: ``(lower, upper)``, (n,) position limits, rad: the joint stops (inf: none).
        law: the controller's law, ``(kp, kd, feedforward, measured_gravity)``
            (:func:`somik.tracking.controllers.torque_demand`); its ``feedforward`` has a row
            per tick, like ``q_ref``.
        q_ref: (N, n) reference angles at the ticks, rad.
        state: ``(q0, qd0, locked)``: (n,) initial state, and the joints resting on a stop
            (bool, in and out: held there until the stop would have to pull); a run continued
            from its last tick passes it on.
        dt: control period, s; ``substeps`` RK4 steps per period.
        out: ``(q_out, qd_out, v_out, tau_out, sat_out, lim_out)``, (N, n) out: the state at
            each tick, the voltage held from it, the motor torque at the joint (G k_t i) at it;
            bool: the voltage command was clipped, the current was at the amplifier's limit.
    """
    axes, T_parent_joint, mass, com, inertia, a_base = chain
    armature, gear, kt, ke, res, visc, coul, coul_speed, v_max, i_max = motor
    lower, upper = stops
    q0, qd0, locked = state
    q_out, qd_out, v_out, tau_out, sat_out, lim_out = out
    N, n = q_ref.shape
    R, p, rws, cws, M, bias, zero = new_workspace(n)
    q = q0.copy()
    qd = qd0.copy()
    voltage = np.empty(n)
    demand, grav = np.empty(n), np.zeros(n)
    qs, vs, qdd = np.empty(n), np.empty(n), np.empty(n)
    kq, kv = np.empty((4, n)), np.empty((4, n))  # RK4 stage derivatives
    unit, col, minv = np.empty(n), np.empty(n), np.empty((n, n))  # the stops' scratch
    q1, qd1 = np.empty(n), np.empty(n)
    hold = np.zeros(n, dtype=np.bool_)  # joints that come back to their stop within a step
    Mr, rhs = np.empty((n, n)), np.empty(n)
    h = dt / substeps
    for k in range(N):
        torque_demand(law, k, q_ref, q, qd, demand, grav, chain, R, p, rws, zero)
        for i in range(n):  # the amplifier: the voltage that gives the demand at stall
            v = res[i] * demand[i] / (gear[i] * kt[i])
            sat_out[k, i] = abs(v) > v_max[i]
            v = min(max(v, -v_max[i]), v_max[i])
            voltage[i] = v
            q_out[k, i] = q[i]
            qd_out[k, i] = qd[i]
            v_out[k, i] = v
            current = (v - ke[i] * gear[i] * qd[i]) / res[i]
            lim_out[k, i] = abs(current) >= i_max[i]
            tau_out[k, i] = gear[i] * kt[i] * min(max(current, -i_max[i]), i_max[i])
        if k == N - 1:
            return N
        for _ in range(substeps):
            # one RK4 step; if it carries a joint across a limit, first the step to where it
            # reaches the limit, the impact there, then the rest of the step
            left = h
            for event in range(STOP_EVENTS + 1):
                step = left
                f = 1.0
                for attempt in range(2):
                    ok = True
                    for stage in range(4):
                        c = 0.0 if stage == 0 else (step if stage == 3 else 0.5 * step)
                        for i in range(n):
                            qs[i] = q[i] + c * kq[stage - 1, i] if stage else q[i]
                            vs[i] = qd[i] + c * kv[stage - 1, i] if stage else qd[i]
                        for i in range(n):
                            current = (voltage[i] - ke[i] * gear[i] * vs[i]) / res[i]
                            current = min(max(current, -i_max[i]), i_max[i])
                            bias[i] = (
                                gear[i] * kt[i] * current
                                - gear[i] * gear[i] * visc[i] * vs[i]
                                - gear[i] * coul[i] * math.tanh(gear[i] * vs[i] / coul_speed[i])
                            )
                        # forward dynamics written out (as dynamics.forward_dynamics): a call
                        # with this many arrays costs about half the arithmetic
                        joint_frames(axes, T_parent_joint, qs, R, p)
                        rnea(axes, R, p, mass, com, inertia, vs, zero, a_base, rws, qdd)
                        crba(axes, R, p, mass, com, inertia, cws, M)
                        held = False
                        for i in range(n):
                            M[i, i] += armature[i]
                            bias[i] -= qdd[i]
                            held |= locked[i]
                        if not held:
                            ok &= cholesky_solve(M, bias, qdd)
                        else:  # a joint resting on a stop
                            ok &= _solve_held(M, bias, locked, Mr, rhs, qdd, q, upper,
                                              stage == 0 and attempt == 0 and event == 0)
                        for i in range(n):
                            kq[stage, i] = vs[i]
                            kv[stage, i] = qdd[i]
                    finite = True
                    for i in range(n):
                        q1[i] = q[i] + step / 6.0 * (
                            kq[0, i] + 2.0 * kq[1, i] + 2.0 * kq[2, i] + kq[3, i])
                        qd1[i] = qd[i] + step / 6.0 * (
                            kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])
                        finite &= math.isfinite(q1[i]) and math.isfinite(qd1[i])
                    if not (ok and finite):
                        return k + 1
                    if attempt == 1 or event == STOP_EVENTS:
                        break
                    back = False
                    for i in range(n):
                        hold[i] = False
                        if q1[i] > upper[i] and q[i] <= upper[i]:
                            hold[i] = q[i] == upper[i]
                            f = min(f, _crossing(q[i], qd[i], q1[i], qd1[i], step, upper[i]))
                        elif q1[i] < lower[i] and q[i] >= lower[i]:
                            hold[i] = q[i] == lower[i]
                            f = min(f, _crossing(-q[i], -qd[i], -q1[i], -qd1[i], step,
                                                 -lower[i]))
                        back |= hold[i]
                    if back:  # a joint on its stop would leave it and come back within the
                        f = 0.0  # step: it stays (stopped now, held), as the stop holds it
                        step = 0.0
                        for i in range(n):
                            q1[i] = q[i]
                            qd1[i] = qd[i]
                        break
                    if f >= 1.0:
                        break
                    step = f * left
                left -= step
                for i in range(n):
                    q[i] = q1[i]
                    qd[i] = qd1[i]
                if stop_at_limits(axes, T_parent_joint, mass, com, inertia, armature, lower,
                                  upper, q, qd, hold, R, p, cws, M, unit, col, minv) < 0:
                    return k + 1
                for i in range(n):
                    hold[i] = False
                for i in range(n):  # stopped on a stop: held there until it is pulled off
                    # or moved off (an impact at another joint gave it a velocity inward)
                    on_stop = q[i] >= upper[i] or q[i] <= lower[i]
                    locked[i] = on_stop and qd[i] == 0.0
                if f >= 1.0 or event == STOP_EVENTS:
                    break
    return N


