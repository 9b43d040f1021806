"""The PD-tracked arm: DC-motor joints on the chain's rigid-body dynamics (the paper's Fig. 7).

The learned joint trajectory is the reference of an independent PD compensator at each joint;
each joint is driven by a DC motor through a gearbox, and the arm's real motion is compared with
the reference.

Reference. The path is travelled in ``duration_s`` with ``u(t) = sigma(t / duration_s)``: the
paper's constant tip speed (``sigma(u) = u``), or a trapezoidal or quintic start and stop. Each
of the trajectory's ``K`` samples ``q_k`` is reached at a point ``u_k`` of that profile
(:func:`reference_s`, ``tracking.waypoint_timing``): ``sequence`` (default), ``u_k = k / (K - 1)``,
equal steps, as the paper feeds its sorted circle points to the PD loop one after the
other, so dense waypoints make the arm crawl and a sparse part makes it jump; ``s``, ``u_k = s_k``,
the sample's own path parameter (the waypoints readout's are non-uniform), a gap then
becomes a smooth ramp. The lookup and refined readouts' samples are evenly spaced, so both
timings are the same for them. The samples are joined by straight lines in joint space;
``qd_ref`` is the exact derivative of that piecewise-linear ``q_ref(t)``, so a jerky readout
gives a jerky reference, as in the paper. Before the first and after the last sample the
reference holds. Unreachable samples already are the nearest realisable configurations (see
:mod:`somik.readout`). The arm starts at ``q_ref(0)`` at rest; after the path, the reference
holds for ``settle_s``.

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

The arm's own motors and gains (:func:`resolve_drive`). The gear ratios, Kp and Kd may be left to
the arm (:data:`~somik.config.DERIVED`, the default). The bundled arm of the paper then has the
paper's set-up (RE 30 through 100:1, Kp 2000, Kd 20: :data:`~somik.config.PAPER_DRIVE`); any
other arm gets, per joint, the gear ratio at which the motor's no-load speed is the URDF's
velocity limit, and PD gains that give every joint the same natural frequency
``tracking.bandwidth_hz`` and damping ratio ``tracking.damping_ratio`` at its largest effective
inertia along the reference, ``1 / (M^-1)_ii`` with the rotors in ``M``. (The bundled arm's URDF
gives 12 N m, its gearboxes' continuous rating, as the effort limit; the paper's gains ask for
up to 29 N m on the refined readout and 130 N m on the waypoints (seed 0), so its runs now reach the
limit: 3 % and 29 % of the time; the figures keep their contrast, see docs/algorithm.md.)

Joint stops (position limits). A joint that reaches a limit stops there in an inelastic impact:
the integrator step is cut where the joint reaches the limit (linearly interpolated), and an
impulse at that joint alone removes its velocity into the stop, ``qd <- qd - (qd_i / W_ii)
W e_i`` with ``W = (M + diag(G^2 J_m))^-1``: the other joints' velocities change as the bodies'
coupling makes them, and the kinetic energy falls by ``qd_i^2 / (2 W_ii)``
(:func:`somik.dynamics.stop_at_limits`). The joint then rests on the stop, held at
``qdd_i = 0`` by the stop's torque, until that torque would have to pull it onto the stop; then
it is free again. So no joint is ever past its limits (they are the tolerance: a joint ends
each step within or exactly on them), and the stops never add energy: a passive panda falling
onto its stops gains at most 1e-9 J in a control period (RK4's error), and loses most of its
energy in the impacts.

Controller (:class:`~somik.config.TrackingConfig`). Voltage-mode PD at a fixed rate with
zero-order hold: the PD law gives a joint-torque demand

    tau_d = Kp (q_ref - q) - Kd qd        [+ g(q)] [+ Kd qd_ref + D_m qd_ref]

(the brackets: the options ``gravity_compensation`` and ``velocity_feedforward``, off by
default), and the amplifier applies the voltage that would give ``tau_d`` at stall,
``V = R tau_d / (G k_t)``, clipped to ``+-V_s``. ``D_m = G^2 (b_m + k_t k_e / R)`` is the damping
the motor adds on its own. So for one joint of inertia ``J`` (link plus ``G^2 J_m``), without
gravity, saturation and Coulomb friction, the closed loop is the second-order system

    J qdd + (Kd + G^2 (b_m + k_t k_e / R)) qd + Kp q = Kp q_ref,
    omega_n = sqrt(Kp / J),   zeta = (Kd + G^2 (b_m + k_t k_e / R)) / (2 sqrt(Kp J)),

up to the zero-order hold's delay of half a control period. The gains are joint-side: ``Kp`` in
N m/rad, ``Kd`` in N m s/rad.

Integration. Between control ticks the voltage is held and the state ``(q, qd)`` is advanced by
``substeps`` classical Runge-Kutta (RK4) steps, all inside one numba loop. The step is checked
against the fastest motor time constant (``G^2 J_m`` over the motor's damping) before a run.

Metrics (:attr:`TrackingResult.metrics`, over the whole run, reference hold included): RMS and
largest joint error per joint and overall (rad and deg); the distance from the straight PTP line
of the tracked tool tip and, separately, of the reference's tool tip, each as its largest value
(over the whole run; an unreachable start point sets it for both, whatever the gains) and as its
RMS while the reference moves (where the gains show); the tool tip's distance from the
reference's tool tip (largest and RMS); at the final point, about where the arm comes to rest
(its state at the last tick): the overshoot (joint, deg, and tip, m, beyond the rest point along
the direction the arm approached it from when the path ended), the settling time (from the end
of the path until the tip stays within ``settle_tolerance_m`` of the rest point), ``settled``
(1 if it settled within the first half of the hold, so that the hold was long enough to tell) and
the final tip error (rest point to final reference point: gravity droop without gravity
compensation); the fraction of control periods in which a voltage command saturated (any joint,
and per joint); and how the run met the URDF's limits (:func:`limit_metrics`): the peak torque
per joint and against the effort limit, the time at the current limit, the ticks with a joint
beyond its velocity limit (counted, not prevented: a real drive would fault) and the time with a
joint on a stop.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np

from somik.config import (
    PAPER_DRIVE,
    MotorConfig,
    TrackingConfig,
    decode_text,
    is_derived,
    per_joint,
    read_user_file,
    write_output,
)
from somik.dynamics import (
    RigidBodyModel,
    cholesky_solve,
    crba,
    gravity_torque,
    joint_frames,
    new_workspace,
    rnea,
    stop_at_limits,
)
from somik.errors import SomikError, stop_if_asked
from somik.robot import load_chain

MAX_TRAJECTORY_BYTES = 50_000_000
"""Largest traj.csv read (a 100 000-sample, 6-joint trajectory is about 20 MB)."""

MAX_TICKS = 1_000_000
"""Most control ticks simulated in one run (10 s at 100 kHz; the result then takes about 200 MB
for a 4-joint arm)."""

TICKS_PER_SLICE = 1024
"""Control ticks simulated in one compiled call before ``should_stop`` is asked again (about
10 ms for the paper's arm, 40 ms for a 7-joint one); the result does not depend on it."""

RK4_STABLE_STEP = 2.5
"""Largest RK4 step in units of the fastest decay time constant (the method's stability limit
on the negative real axis is 2.785)."""


# --------------------------------------------------------------------------------------------
# Reference


def path_timing(t: np.ndarray, tracking: TrackingConfig) -> tuple[np.ndarray, np.ndarray]:
    """Path parameter ``s (T,)`` and its rate ``ds/dt (T,)`` (1/s) at times ``t (T,)`` (s)."""
    T = tracking.duration_s
    u = np.clip(np.asarray(t, dtype=float) / T, 0.0, 1.0)
    moving = (t >= 0.0) & (t < T)
    if tracking.profile == "constant":
        s, rate = u, np.ones_like(u)
    elif tracking.profile == "quintic":
        s = u**3 * (10.0 + u * (-15.0 + 6.0 * u))
        rate = 30.0 * u**2 * (1.0 - u) ** 2
    else:  # trapezoidal velocity: accelerate over r, cruise, brake over r
        r = tracking.ramp_fraction
        v = 1.0 / (1.0 - r)
        s = np.where(
            u < r, 0.5 * v * u**2 / r,
            np.where(u <= 1.0 - r, v * (u - 0.5 * r), 1.0 - 0.5 * v * (1.0 - u) ** 2 / r),
        )
        rate = np.where(u < r, v * u / r, np.where(u <= 1.0 - r, v, v * (1.0 - u) / r))
    return s, np.where(moving, rate / T, 0.0)


def reference_s(s_samples: np.ndarray, tracking: TrackingConfig) -> np.ndarray:
    """Where on the timing profile the reference reaches each sample, ``(K,)`` in [0, 1]:
    ``tracking.waypoint_timing`` sequence, ``k / (K - 1)`` (equal steps, one per sample); s,
    the samples' own path parameters ``s_samples (K,)``."""
    s_k = np.asarray(s_samples, dtype=float)
    if tracking.waypoint_timing == "sequence" and len(s_k) > 1:
        return np.linspace(0.0, 1.0, len(s_k))
    return s_k


def joint_reference(
    s_samples: np.ndarray, q_samples: np.ndarray, t: np.ndarray, tracking: TrackingConfig
) -> tuple[np.ndarray, np.ndarray]:
    """``q_ref (T, n)`` (rad) and ``qd_ref (T, n)`` (rad/s) at times ``t (T,)``.

    Args:
        s_samples: (K,) non-decreasing path parameters of the trajectory's samples (used as
            they are with ``waypoint_timing = s``; ``sequence`` takes equal steps).
        q_samples: (K, n) their joint angles, rad.
        t: (T,) times, s.
        tracking: the timing (``duration_s``, ``profile``, ``ramp_fraction``,
            ``waypoint_timing``).
    """
    s_k = reference_s(s_samples, tracking)
    q_k = np.asarray(q_samples, dtype=float)
    s, s_rate = path_timing(t, tracking)
    if len(s_k) == 1:
        return np.repeat(q_k, len(s), axis=0), np.zeros((len(s), q_k.shape[1]))
    # segment j with s_k[j] <= s < s_k[j + 1] (so never one of zero length)
    j = np.clip(np.searchsorted(s_k, s, side="right") - 1, 0, len(s_k) - 2)
    inside = (s >= s_k[0]) & (s < s_k[-1])
    ds = s_k[j + 1] - s_k[j]
    safe = np.where(ds > 0.0, ds, 1.0)
    slope = (q_k[j + 1] - q_k[j]) / safe[:, None]
    u = np.clip(s - s_k[j], 0.0, None)[:, None]
    q_ref = np.where(inside[:, None], q_k[j] + u * slope, np.where(
        (s < s_k[0])[:, None], q_k[0], q_k[-1]
    ))
    qd_ref = np.where(inside[:, None], slope * s_rate[:, None], 0.0)
    return q_ref, qd_ref


# --------------------------------------------------------------------------------------------
# The simulation kernel


STOP_EVENTS = 4
"""Most impacts on the joint stops located within one integrator step (more, within one step,
are put back on their stops where the step ends)."""


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def _run(
    axes, T_parent_joint, mass, com, inertia, a_base, armature,
    gear, kt, ke, res, visc, coul, coul_speed, v_max, i_max, kp, kd, ff_damping, gravity_comp,
    vel_ff, lower, upper, q_ref, qd_ref, q0, qd0, locked, dt, substeps, q_out, qd_out, v_out,
    tau_out, sat_out, lim_out,
):
    """Simulate ``N = len(q_ref)`` control ticks; returns the number of ticks completed.

    Args:
        axes, T_parent_joint, mass, com, inertia, a_base: the chain (RigidBodyModel.arrays()).
        armature: (n,) reflected rotor inertia G^2 J_m, kg m^2.
        gear, kt, ke, res, visc, coul, coul_speed: (n,) motor G, k_t, k_e, R, b_m, tau_c,
            omega_c.
        v_max: (n,) supply voltage, V.
        i_max: (n,) the amplifier's current limit, A (the effort limit over G k_t; inf: none).
        kp, kd, ff_damping: (n,) gains (N m/rad, N m s/rad) and the feed-forward damping.
        gravity_comp, vel_ff: the controller options.
        lower, upper: (n,) position limits, rad: the joint stops (inf: none).
        q_ref, qd_ref: (N, n) reference at the ticks.
        q0, qd0: (n,) initial state.
        locked: (n,) bool, in and out: the joints resting on a stop (held there until the
            stop would have to pull); a run continued from its last tick passes it on.
        dt: control period, s; ``substeps`` RK4 steps per period.
        q_out, qd_out, v_out, tau_out: (N, n) out: state at each tick, voltage held from it,
            motor torque at the joint (G k_t i) at it.
        sat_out: (N, n) out, bool: the voltage command was clipped.
        lim_out: (N, n) out, bool: the current was at the amplifier's limit at the tick.
    """
    N, n = q_ref.shape
    R, p, rws, cws, M, bias, zero = new_workspace(n)
    q = q0.copy()
    qd = qd0.copy()
    voltage = np.empty(n)
    grav = np.zeros(n)
    qs, vs, qdd = np.empty(n), np.empty(n), np.empty(n)
    kq, kv = np.empty((4, n)), np.empty((4, n))  # RK4 stage derivatives
    unit, col, minv = np.empty(n), np.empty(n), np.empty((n, n))  # the stops' scratch
    q1, qd1 = np.empty(n), np.empty(n)
    Mr, rhs = np.empty((n, n)), np.empty(n)
    h = dt / substeps
    for k in range(N):
        if gravity_comp:
            gravity_torque(axes, T_parent_joint, mass, com, inertia, a_base, q, grav,
                           R, p, rws, zero)
        for i in range(n):
            demand = kp[i] * (q_ref[k, i] - q[i]) - kd[i] * qd[i] + grav[i]
            if vel_ff:
                demand += (kd[i] + ff_damping[i]) * qd_ref[k, i]
            v = res[i] * demand / (gear[i] * kt[i])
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
            # reaches the limit (linear in q), the impact there, then the rest of the step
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
                    for i in range(n):
                        if q1[i] > upper[i] and q[i] < upper[i]:
                            f = min(f, (upper[i] - q[i]) / (q1[i] - q[i]))
                        elif q1[i] < lower[i] and q[i] > lower[i]:
                            f = min(f, (lower[i] - q[i]) / (q1[i] - q[i]))
                    if f >= 1.0:
                        break
                    step = f * left
                left -= step
                for i in range(n):
                    q[i] = q1[i]
                    qd[i] = qd1[i]
                if stop_at_limits(axes, T_parent_joint, mass, com, inertia, armature, lower,
                                  upper, q, qd, R, p, cws, M, unit, col, minv) < 0:
                    return k + 1
                for i in range(n):  # stopped on a stop: held there until it is pulled off
                    locked[i] |= (q[i] >= upper[i] or q[i] <= lower[i]) and qd[i] == 0.0
                if f >= 1.0 or event == STOP_EVENTS:
                    break
    return N


# --------------------------------------------------------------------------------------------
# Result and metrics


@dataclass(frozen=True, eq=False)
class TrackingResult:
    """A simulated tracking run, one row per control tick.

    Attributes:
        joint_names: (n,) the chain's actuated joints.
        t: (T,) time, s.
        q_ref, qd_ref: (T, n) reference angles (rad) and velocities (rad/s).
        q, qd: (T, n) the arm's angles and velocities.
        voltage: (T, n) motor voltage held from each tick, V.
        torque: (T, n) motor torque at the joint, G k_t i, N m (friction not subtracted):
            never beyond the effort limit.
        saturated: (T, n) bool, the voltage command was clipped to the supply.
        torque_limited: (T, n) bool, the current was at the amplifier's limit (the torque at
            the URDF's effort limit).
        p_tip: (T, 3) tool tip, root frame, m; p_tip_ref: (T, 3) the reference's tool tip.
        drive: the motors and gains used (derived values filled in; None for a result made
            by hand).
        metrics: name -> value (see the module docstring).
    """

    joint_names: tuple[str, ...]
    t: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    voltage: np.ndarray
    torque: np.ndarray
    saturated: np.ndarray
    torque_limited: np.ndarray
    p_tip: np.ndarray
    p_tip_ref: np.ndarray
    drive: Drive | None
    metrics: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("t", "q_ref", "qd_ref", "q", "qd", "voltage", "torque", "saturated",
                     "torque_limited", "p_tip", "p_tip_ref"):
            getattr(self, name).setflags(write=False)

    def csv_text(self) -> str:
        """``t``, then per joint ``<name>_ref, <name>, <name>_qd, <name>_voltage,
        <name>_torque``, then the tool tip ``x, y, z``; SI units, one row per tick."""
        header = ["t"]
        for name in self.joint_names:
            header += [f"{name}_ref", name, f"{name}_qd", f"{name}_voltage", f"{name}_torque"]
        header += ["x", "y", "z"]
        per_joint = np.stack([self.q_ref, self.q, self.qd, self.voltage, self.torque], axis=2)
        table = np.concatenate(
            [self.t[:, None], per_joint.reshape(len(self.t), -1), self.p_tip], axis=1
        )
        lines = [",".join(header)]
        lines += [",".join(map(repr, row)) for row in table.tolist()]
        return "\n".join(lines) + "\n"

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`csv_text` to ``path`` (``track.csv``; see
        :func:`~somik.config.write_output`)."""
        return write_output(path, self.csv_text(), what="tracking run")

    def metrics_json(self) -> str:
        """The metrics as JSON (non-finite values, e.g. an unsettled arm's inf, as null)."""
        clean = {k: (v if math.isfinite(v) else None) for k, v in self.metrics.items()}
        return json.dumps(clean, indent=2, sort_keys=True) + "\n"


def _row_distance(
    p: np.ndarray, q: np.ndarray, should_stop: Callable[[], bool] | None = None
) -> np.ndarray:
    """Distance (T,) of each row of ``p (T, 3)`` from the same row of ``q (T, 3)``, in blocks
    of rows with ``should_stop`` asked before each (10^6 rows took 0.1 s in one expression;
    each row is its own, so the numbers are those of one expression)."""
    d = np.empty(len(p))
    rows = 1 << 17
    for k in range(0, len(p), rows):
        stop_if_asked(should_stop, "measuring the tracking run")
        d[k:k + rows] = np.linalg.norm(p[k:k + rows] - q[k:k + rows], axis=1)
    return d


def _segment_distance(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, should_stop: Callable[[], bool] | None = None
) -> np.ndarray:
    """Distance (T,) of points ``p (T, 3)`` from the segment from ``a`` to ``b`` (``should_stop``
    asked before each block of rows: 10^6 points took 0.1 s in one expression). Each row's
    numbers are its own (the projection is written out per coordinate, not left to a
    matrix-vector product whose rounding may depend on where a row falls in it), so the blocks
    give the numbers of one call."""
    ab = b - a
    denom = float(ab @ ab)
    d = np.empty(len(p))
    rows = 1 << 17
    for k in range(0, len(p), rows):
        stop_if_asked(should_stop, "measuring the tracking run")
        rel = p[k:k + rows] - a
        if denom == 0.0:
            u = np.zeros(len(rel))
        else:
            dot = rel[:, 0] * ab[0] + rel[:, 1] * ab[1] + rel[:, 2] * ab[2]
            u = np.clip(dot / denom, 0.0, 1.0)
        d[k:k + rows] = np.linalg.norm(rel - u[:, None] * ab, axis=1)
    return d


@dataclass(frozen=True)
class MetricLabel:
    """How a person reads a metric: ``label`` and ``unit``; the value times ``scale`` is in
    ``unit`` (metres shown in mm, radians in deg)."""

    label: str
    unit: str = ""
    scale: float = 1.0

    @property
    def text(self) -> str:
        """``label (unit)``, or the label alone for a unitless metric."""
        return f"{self.label} ({self.unit})" if self.unit else self.label

    def format(self, value: float, digits: int = 3) -> str:
        """The value in the label's unit, ``digits`` significant digits (``n/a`` if not finite)."""
        if not math.isfinite(value):
            return "n/a"
        return f"{value * self.scale:.{digits}g}" + (f" {self.unit}" if self.unit else "")


METRIC_LABELS: dict[str, MetricLabel] = {
    "rms_error_deg": MetricLabel("RMS joint error", "deg"),
    "max_error_deg": MetricLabel("Largest joint error", "deg"),
    "rms_error_rad": MetricLabel("RMS joint error", "deg", math.degrees(1.0)),
    "max_error_rad": MetricLabel("Largest joint error", "deg", math.degrees(1.0)),
    "tip_line_deviation_max_m": MetricLabel("Tracked tip's largest distance from the PTP line",
                                            "mm", 1e3),
    "tip_line_deviation_rms_m": MetricLabel("Tracked tip's RMS distance from the PTP line",
                                            "mm", 1e3),
    "ref_line_deviation_max_m": MetricLabel("Reference tip's largest distance from the PTP line",
                                            "mm", 1e3),
    "ref_line_deviation_rms_m": MetricLabel("Reference tip's RMS distance from the PTP line",
                                            "mm", 1e3),
    "tip_ref_deviation_max_m": MetricLabel("Largest tip distance from the reference", "mm", 1e3),
    "tip_ref_deviation_rms_m": MetricLabel("RMS tip distance from the reference", "mm", 1e3),
    "overshoot_deg": MetricLabel("Overshoot at the end", "deg"),
    "overshoot_m": MetricLabel("Tip overshoot at the end", "mm", 1e3),
    "settling_time_s": MetricLabel("Settling time", "s"),
    "settled": MetricLabel("Settled within half the hold (1 = yes)"),
    "final_tip_error_m": MetricLabel("Final tip error", "mm", 1e3),
    "saturation_fraction": MetricLabel("Time at the voltage limit", "%", 100.0),
    "peak_torque_nm": MetricLabel("Peak motor torque", "N m"),
    "peak_torque_ratio": MetricLabel("Peak motor torque against the effort limit", "%", 100.0),
    "torque_limited_fraction": MetricLabel("Time at the effort limit", "%", 100.0),
    "velocity_limit_violations": MetricLabel("Control periods beyond the velocity limit"),
    "peak_velocity_ratio": MetricLabel("Peak joint speed against the velocity limit", "%",
                                       100.0),
    "position_limit_fraction": MetricLabel("Time with a joint on a stop", "%", 100.0),
}
"""Tracking metric key -> how a person reads it (label, unit, scale); per-joint keys
(``rms_error_deg_<joint>`` ...) are named by :func:`metric_label`."""


def metric_label(key: str) -> MetricLabel:
    """The human label of a tracking metric key, per-joint keys included (``rms_error_deg_elbow``
    -> "RMS joint error, elbow (deg)"); an unknown key is its own label."""
    if key in METRIC_LABELS:
        return METRIC_LABELS[key]
    for base in ("rms_error_deg", "max_error_deg", "saturation_fraction", "peak_torque_nm",
                 "velocity_limit_violations"):
        if key.startswith(base + "_"):
            b = METRIC_LABELS[base]
            return MetricLabel(f"{b.label}, {key[len(base) + 1:]}", b.unit, b.scale)
    return MetricLabel(key)


def tracking_metrics(
    result: TrackingResult,
    motion_end_s: float,
    settle_tolerance_m: float,
    p_world_line: np.ndarray | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> dict[str, float]:
    """The metrics of a run whose reference stops moving at ``motion_end_s`` (keys and their
    human labels: :data:`METRIC_LABELS`, :func:`metric_label`).

    ``p_world_line (2, 3)``: the straight PTP line's start and end; default the reference's tool
    tip at the start and at the end. ``should_stop`` is asked between the groups of metrics
    (each a few passes over the run: 10^6 ticks take up to a second under load); True raises
    :class:`~somik.errors.Stopped`.
    """
    m: dict[str, float] = {}
    stop_if_asked(should_stop, "measuring the tracking run")
    err = result.q_ref - result.q  # 10^6 ticks: 30-70 ms each pass over the run, so an ask
    stop_if_asked(should_stop, "measuring the tracking run")  # between every two
    squared = err**2
    stop_if_asked(should_stop, "measuring the tracking run")
    rms = np.sqrt(np.mean(squared, axis=0))
    stop_if_asked(should_stop, "measuring the tracking run")
    magnitude = np.abs(err)
    stop_if_asked(should_stop, "measuring the tracking run")
    peak = np.max(magnitude, axis=0)
    stop_if_asked(should_stop, "measuring the tracking run")
    m["rms_error_rad"] = float(np.sqrt(np.mean(squared)))
    m["max_error_rad"] = float(np.max(peak))
    m["rms_error_deg"] = math.degrees(m["rms_error_rad"])
    m["max_error_deg"] = math.degrees(m["max_error_rad"])
    for i, name in enumerate(result.joint_names):
        m[f"rms_error_deg_{name}"] = math.degrees(float(rms[i]))
        m[f"max_error_deg_{name}"] = math.degrees(float(peak[i]))
    line = (
        np.stack([result.p_tip_ref[0], result.p_tip_ref[-1]])
        if p_world_line is None else np.asarray(p_world_line, dtype=float)
    )
    # the tracked arm's and the reference's distance from the PTP line, each on its own: the
    # largest (often at an unreachable start, the same for both, whatever the gains) and the
    # RMS while the reference moves (where the gains show)
    moving = result.t <= motion_end_s + 1e-12
    for who, p_tip in (("tip", result.p_tip), ("ref", result.p_tip_ref)):
        stop_if_asked(should_stop, "measuring the tracking run")
        d = _segment_distance(p_tip, *line, should_stop)
        stop_if_asked(should_stop, "measuring the tracking run")
        m[f"{who}_line_deviation_max_m"] = float(np.max(d))
        m[f"{who}_line_deviation_rms_m"] = float(np.sqrt(np.mean(d[moving] ** 2)))
    stop_if_asked(should_stop, "measuring the tracking run")
    tip_err = _row_distance(result.p_tip, result.p_tip_ref, should_stop)
    m["tip_ref_deviation_max_m"] = float(np.max(tip_err))
    m["tip_ref_deviation_rms_m"] = float(np.sqrt(np.mean(tip_err**2)))
    # the final point, from the first tick at which the reference has stopped; overshoot and
    # settling are measured about where the arm comes to rest (its state at the last tick),
    # the remaining offset from the final reference point is final_tip_error_m
    stop_if_asked(should_stop, "measuring the tracking run")
    k_end = min(int(np.searchsorted(result.t, motion_end_s - 1e-12)), len(result.t) - 1)
    q_rest, p_rest = result.q[-1], result.p_tip[-1]
    side = np.sign(q_rest - result.q[k_end])
    past = np.max((result.q[k_end:] - q_rest) * side, axis=0)
    stop_if_asked(should_stop, "measuring the tracking run")
    m["overshoot_deg"] = math.degrees(max(0.0, float(np.max(past))))
    approach = p_rest - result.p_tip[k_end]
    norm = float(np.linalg.norm(approach))
    m["overshoot_m"] = (
        0.0 if norm == 0.0
        else max(0.0, float(np.max((result.p_tip[k_end:] - p_rest) @ (approach / norm))))
    )
    stop_if_asked(should_stop, "measuring the tracking run")
    dist = np.linalg.norm(result.p_tip[k_end:] - p_rest, axis=1)
    outside = np.flatnonzero(dist > settle_tolerance_m)
    last = k_end + outside[-1] + 1 if len(outside) else k_end
    m["settling_time_s"] = float(result.t[last] - result.t[k_end])
    hold_s = float(result.t[-1] - result.t[k_end])
    m["settled"] = float(m["settling_time_s"] <= 0.5 * hold_s)
    m["final_tip_error_m"] = float(np.linalg.norm(p_rest - result.p_tip_ref[-1]))
    stop_if_asked(should_stop, "measuring the tracking run")
    m["saturation_fraction"] = float(np.mean(np.any(result.saturated, axis=1)))
    for i, name in enumerate(result.joint_names):
        m[f"saturation_fraction_{name}"] = float(np.mean(result.saturated[:, i]))
    return m


def limit_metrics(
    result: TrackingResult, chain: Any, should_stop: Callable[[], bool] | None = None
) -> dict[str, float]:
    """How the run met the URDF's limits (per joint and overall):

    - ``peak_torque_nm_<joint>`` and ``peak_torque_ratio`` (the largest |torque| over the
      effort limit, joints with one): at most 1, the amplifier limits the current;
    - ``torque_limited_fraction``: the fraction of ticks with some joint's current at the limit;
    - ``velocity_limit_violations`` (and ``_<joint>``): the number of ticks at which the
      joint's |qd| exceeded its velocity limit (the simulation does not stop it: a real drive
      would fault), and ``peak_velocity_ratio``, the largest |qd| over the limit;
    - ``position_limit_fraction``: the fraction of ticks with some joint on a stop.

    ``should_stop`` is asked between the groups (see :func:`tracking_metrics`).
    """
    m: dict[str, float] = {}
    effort = np.asarray(chain.effort_limit, dtype=float)
    velocity = np.asarray(chain.velocity_limit, dtype=float)
    peak = np.max(np.abs(result.torque), axis=0)
    stop_if_asked(should_stop, "measuring the tracking run")
    speed = np.abs(result.qd)
    over = speed > velocity
    for i, name in enumerate(result.joint_names):
        m[f"peak_torque_nm_{name}"] = float(peak[i])
        m[f"velocity_limit_violations_{name}"] = float(np.count_nonzero(over[:, i]))
    rated = np.isfinite(effort)
    m["peak_torque_ratio"] = float(np.max(peak[rated] / effort[rated])) if rated.any() else 0.0
    stop_if_asked(should_stop, "measuring the tracking run")
    m["torque_limited_fraction"] = float(np.mean(np.any(result.torque_limited, axis=1)))
    m["velocity_limit_violations"] = float(np.count_nonzero(np.any(over, axis=1)))
    stop_if_asked(should_stop, "measuring the tracking run")
    rated = np.isfinite(velocity)
    m["peak_velocity_ratio"] = (
        float(np.max(speed[:, rated] / velocity[rated])) if rated.any() else 0.0
    )
    stop_if_asked(should_stop, "measuring the tracking run")
    on_stop = (result.q <= np.asarray(chain.lower)) | (result.q >= np.asarray(chain.upper))
    m["position_limit_fraction"] = float(np.mean(np.any(on_stop, axis=1)))
    return m


# --------------------------------------------------------------------------------------------
# Running


def sampled_loop_radius(
    inertia: np.ndarray, damping: np.ndarray, kp: np.ndarray, kd: np.ndarray, dt: float
) -> np.ndarray:
    """Spectral radius (n,) of each joint's sampled PD loop: the joint alone as
    ``J qdd = u - D qd`` (inertia ``J (n,)`` kg m^2 with the rotor, motor damping ``D (n,)``
    N m s/rad), ``u = Kp (r - q) - Kd qd`` held over each period ``dt`` s (exact zero-order-hold
    discretisation). Above 1 the loop is unstable: the rate is too low for the motors and gains
    (saturation and Coulomb friction aside, the voltage then chatters between the rails)."""
    a = damping / inertia
    e = np.exp(-a * dt)
    radius = np.empty(len(inertia))
    for i in range(len(inertia)):
        phi = np.array([[1.0, (1.0 - e[i]) / a[i]], [0.0, e[i]]])
        gamma = np.array([dt - (1.0 - e[i]) / a[i], 1.0 - e[i]]) / (a[i] * inertia[i])
        closed = phi - np.outer(gamma, [kp[i], kd[i]])
        radius[i] = float(np.max(np.abs(np.linalg.eigvals(closed))))
    return radius


def _check_rate(
    model: RigidBodyModel, q_ref: np.ndarray, armature: np.ndarray, damping: np.ndarray,
    kp: np.ndarray, kd: np.ndarray, tracking: TrackingConfig,
) -> None:
    """Refuse a control rate at which some joint's sampled PD loop, with its gains
    ``tracking.rate_gain_margin`` times higher, is unstable. Each joint is taken at its lightest
    effective inertia along the reference, ``1 / (M^-1)_ii`` with the rotors in ``M`` (the other
    joints free), where the motor's time constant is shortest."""
    inertia = np.min(effective_inertia(model, _reference_rows(q_ref), armature), axis=0)
    margin = tracking.rate_gain_margin
    kp, kd = margin * kp, margin * kd
    radius = sampled_loop_radius(inertia, damping, kp, kd, 1.0 / tracking.rate_hz)
    if np.all(radius <= 1.0 + 1e-9):
        return
    i = int(np.argmax(radius))

    def stable(rate_hz: float) -> bool:
        return sampled_loop_radius(inertia, damping, kp, kd, 1.0 / rate_hz).max() <= 1.0 + 1e-9

    lo, hi = tracking.rate_hz, 100_000.0
    if stable(hi):
        for _ in range(40):  # the lowest stable rate, by bisection on log(rate)
            mid = math.sqrt(lo * hi)
            lo, hi = (lo, mid) if stable(mid) else (mid, hi)
        advice = f"use rate_hz >= {math.ceil(hi):d} Hz or lower gains"
    else:
        advice = "no rate up to 100000 Hz has it: lower the gains"
    raise SomikError(
        f"tracking.rate_hz = {tracking.rate_hz:g} Hz is too low for these motors and gains: "
        f"the sampled PD loop of joint {model.joint_names[i]!r} (kp {kp[i] / margin:g}, "
        f"kd {kd[i] / margin:g}) has no gain margin of {margin:g}; {advice}"
    )


MOTOR_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(MotorConfig))


@dataclass(frozen=True, eq=False)
class Drive:
    """The motors and gains of one run, one value per joint: the configuration's, with every
    value left to the arm (:data:`~somik.config.DERIVED`) filled in by :func:`resolve_drive`.

    Attributes:
        motors: field name of :class:`~somik.config.MotorConfig` -> (n,) values.
        kp, kd: (n,) gains, N m/rad and N m s/rad at the joint.
        effort_limit: (n,) the URDF's effort limits, N m: the amplifier's current limit is
            effort_limit / (G k_t) (inf: none).
        inertia: (n,) each joint's largest effective inertia along the reference, rotor
            included, kg m^2 (what the derived gains are computed from).
        derived: the fields that were left to the arm (``gear_ratio``, ``kp``, ``kd``).
        paper: the arm is the bundled arm of the paper, whose derived values are
            :data:`~somik.config.PAPER_DRIVE`.
    """

    motors: dict[str, np.ndarray]
    kp: np.ndarray
    kd: np.ndarray
    effort_limit: np.ndarray
    inertia: np.ndarray
    derived: tuple[str, ...]
    paper: bool

    @property
    def armature(self) -> np.ndarray:
        """(n,) reflected rotor inertia G^2 J_m, kg m^2."""
        return self.motors["gear_ratio"] ** 2 * self.motors["rotor_inertia"]

    @property
    def motor_damping(self) -> np.ndarray:
        """(n,) damping the motor adds at the joint, G^2 (b_m + k_t k_e / R), N m s/rad."""
        m = self.motors
        return m["gear_ratio"] ** 2 * (
            m["viscous_friction"] + m["torque_constant"] * m["back_emf_constant"] / m["resistance"]
        )


@functools.cache
def _paper_arm_signature() -> tuple[bytes, ...]:
    return _signature(load_chain())


def _signature(chain: Any) -> tuple[bytes, ...]:
    """The joints, bodies and limits of a chain (its tool frame aside), as bytes."""
    return tuple(
        np.ascontiguousarray(getattr(chain, name), dtype=float).tobytes()
        for name in ("axes", "T_parent_joint", "mass", "com", "inertia", "lower", "upper",
                     "velocity_limit", "effort_limit")
    )


def is_paper_arm(chain: Any) -> bool:
    """Whether ``chain`` is the bundled arm of the paper (the same joints, bodies and limits as
    ``urdf/somik_arm.urdf``, whatever its tool frame or file name)."""
    return chain.n_joints == 4 and _signature(chain) == _paper_arm_signature()


def effective_inertia(
    model: RigidBodyModel, q_rows: np.ndarray, armature: np.ndarray
) -> np.ndarray:
    """``1 / (M(q) + diag(armature))^-1_ii`` (K, n) at each row of ``q_rows (K, n)``: the inertia
    joint i moves when the other joints are free, kg m^2."""
    return np.array(
        [1.0 / np.diag(np.linalg.inv(model.mass_matrix(q) + np.diag(armature))) for q in q_rows]
    )


def _reference_rows(q_ref: np.ndarray, count: int = 25) -> np.ndarray:
    """Up to ``count`` rows of ``q_ref (T, n)`` evenly spread over the run."""
    return q_ref[np.unique(np.linspace(0, len(q_ref) - 1, min(len(q_ref), count)).astype(int))]


def derived_gear_ratio(chain: Any, motors: MotorConfig) -> np.ndarray:
    """The rule for a gear ratio left to the arm (not the paper's): the ratio at which the
    motor's no-load speed, ``V_s / (k_e G)``, is the joint's URDF velocity limit (so the motor
    can just drive the joint at its rated speed and the current limit gives its rated effort);
    100 where the URDF gives no velocity limit."""
    n = chain.n_joints
    v_s = np.array(per_joint("motors.supply_voltage", motors.supply_voltage, n))
    k_e = np.array(per_joint("motors.back_emf_constant", motors.back_emf_constant, n))
    limit = np.asarray(chain.velocity_limit, dtype=float)
    safe = np.where(np.isfinite(limit), limit, 1.0)
    return np.where(np.isfinite(limit), v_s / (k_e * safe), 100.0)


def check_drive(chain: Any, tracking: TrackingConfig, motors: MotorConfig) -> None:
    """Check that every per-joint gain and motor value given (not left to the arm) has 1 value
    or one per joint of ``chain``; else a one-line :class:`~somik.config.ConfigError`."""
    n = chain.n_joints
    for section, config, names in (("tracking", tracking, ("kp", "kd")),
                                   ("motors", motors, MOTOR_FIELDS)):
        for name in names:
            value = getattr(config, name)
            if not is_derived(value):
                per_joint(f"{section}.{name}", value, n)


def resolve_drive(
    chain: Any, q_ref: np.ndarray, tracking: TrackingConfig, motors: MotorConfig
) -> Drive:
    """The motors and gains of a run of ``chain`` along ``q_ref (T, n)`` (rad).

    Values given in the configuration are used as they are; values left to the arm
    (:data:`~somik.config.DERIVED`) are, for the bundled arm of the paper,
    :data:`~somik.config.PAPER_DRIVE` (RE 30 motors through 100:1, Kp 2000, Kd 20), and for any
    other arm:

    - gear ratio: :func:`derived_gear_ratio` (no-load speed = the URDF velocity limit);
    - Kp = J w^2 with w = 2 pi ``tracking.bandwidth_hz`` and J the joint's largest effective
      inertia along the reference, ``1 / (M^-1)_ii`` with the rotors' ``G^2 J_m`` in M (the
      other joints free), so that every joint's loop has the same natural frequency and a
      common lag moves the tip along the path rather than off it;
    - Kd = 2 zeta sqrt(Kp J) - D_m (at least 0), zeta = ``tracking.damping_ratio``: with the
      motor's own damping D_m = G^2 (b_m + k_t k_e / R) the loop has that damping ratio.

    A per-joint value whose length does not match the chain is a one-line
    :class:`~somik.config.ConfigError`.
    """
    n = chain.n_joints
    paper = is_paper_arm(chain)
    derived = tuple(
        name for name, value in (("gear_ratio", motors.gear_ratio), ("kp", tracking.kp),
                                 ("kd", tracking.kd))
        if is_derived(value)
    )

    def values(section: str, name: str, value: tuple[float, ...]) -> np.ndarray:
        if is_derived(value) and paper:
            value = PAPER_DRIVE[name]
        return np.array(per_joint(f"{section}.{name}", value, n))

    mot = {
        name: values("motors", name, getattr(motors, name))
        for name in MOTOR_FIELDS if not (name == "gear_ratio" and is_derived(motors.gear_ratio)
                                         and not paper)
    }
    if "gear_ratio" not in mot:
        mot["gear_ratio"] = derived_gear_ratio(chain, motors)
    mot = {name: mot[name] for name in MOTOR_FIELDS}
    model = RigidBodyModel(chain)
    G = mot["gear_ratio"]
    armature = G**2 * mot["rotor_inertia"]
    inertia = np.max(effective_inertia(model, _reference_rows(q_ref), armature), axis=0)
    motor_damping = G**2 * (
        mot["viscous_friction"]
        + mot["torque_constant"] * mot["back_emf_constant"] / mot["resistance"]
    )
    if is_derived(tracking.kp) and not paper:
        kp = inertia * (2.0 * math.pi * tracking.bandwidth_hz) ** 2
    else:
        kp = values("tracking", "kp", tracking.kp)
    if is_derived(tracking.kd) and not paper:
        kd = np.maximum(
            2.0 * tracking.damping_ratio * np.sqrt(kp * inertia) - motor_damping, 0.0
        )
    else:
        kd = values("tracking", "kd", tracking.kd)
    return Drive(
        motors=mot, kp=kp, kd=kd, effort_limit=np.asarray(chain.effort_limit, dtype=float),
        inertia=inertia, derived=derived, paper=paper,
    )


def _copy_in_blocks(a: Any, should_stop: Callable[[], bool] | None) -> np.ndarray:
    """A C-ordered float copy of ``a``, made :data:`TICKS_PER_SLICE` x 16 rows at a time with
    ``should_stop`` asked before each block (the same numbers as one ``np.array`` copy)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 0:
        return np.array(a)
    out = np.empty(a.shape, dtype=float)
    rows = 16 * TICKS_PER_SLICE
    for i in range(0, len(a), rows):
        stop_if_asked(should_stop, "tracking")
        out[i:i + rows] = a[i:i + rows]
    return out


def simulate_reference(
    chain: Any,
    q_ref: np.ndarray,
    qd_ref: np.ndarray,
    tracking: TrackingConfig,
    motors: MotorConfig,
    *,
    q0: np.ndarray | None = None,
    motion_end_s: float = 0.0,
    p_world_line: np.ndarray | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> TrackingResult:
    """Track a reference given at the control ticks ``t_k = k / rate_hz``.

    Args:
        chain: a :class:`somik.robot.Chain`.
        q_ref, qd_ref: (T, n) reference angles (rad) and velocities (rad/s) at the ticks.
        tracking, motors: controller and motor configuration (``duration_s``, ``settle_s`` and
            ``profile`` are not used here: the reference is given).
        q0: (n,) initial angles (at rest), default ``q_ref[0]``; one beyond a joint's limits
            starts on that limit.
        motion_end_s: when the reference stops moving (for overshoot and settling), s.
        p_world_line: (2, 3) the straight line the tip should follow (see
            :func:`tracking_metrics`).
        should_stop: asked every :data:`TICKS_PER_SLICE` ticks and between the measurements
            of the run; when it returns True the run ends by raising
            :class:`~somik.errors.Stopped` (Pause, a closed tab).
    """
    model = RigidBodyModel(chain)
    n = model.n_joints
    # writable copies (one numba signature), in blocks: the first touch of 10^6 ticks' fresh
    # memory took up to 0.1 s of CPU in one copy
    q_ref = _copy_in_blocks(q_ref, should_stop)
    qd_ref = _copy_in_blocks(qd_ref, should_stop)
    if q_ref.ndim != 2 or q_ref.shape[1] != n or q_ref.shape != qd_ref.shape or len(q_ref) < 1:
        raise SomikError(
            f"q_ref and qd_ref must both have shape (T, {n}), T >= 1; got {q_ref.shape} and "
            f"{qd_ref.shape}"
        )
    if len(q_ref) > MAX_TICKS:
        raise SomikError(f"the reference has {len(q_ref)} ticks; at most {MAX_TICKS} are simulated")
    if not (np.all(np.isfinite(q_ref)) and np.all(np.isfinite(qd_ref))):
        raise SomikError("the reference q_ref, qd_ref must be finite")
    stop_if_asked(should_stop, "tracking")
    q_start = q_ref[0].copy() if q0 is None else np.array(q0, dtype=float).reshape(n)
    lower = np.array(chain.lower, dtype=float)
    upper = np.array(chain.upper, dtype=float)
    q_start = np.clip(q_start, lower, upper)  # the arm starts on its stops, not past them
    drive = resolve_drive(chain, q_ref, tracking, motors)
    mot, kp, kd = drive.motors, drive.kp, drive.kd
    G = mot["gear_ratio"]
    armature = drive.armature
    motor_damping = drive.motor_damping
    dt = 1.0 / tracking.rate_hz
    h = dt / tracking.substeps
    stiffest = motor_damping + G**2 * mot["coulomb_friction"] / mot["coulomb_velocity"]
    h_max = RK4_STABLE_STEP * float(np.min(armature)) / float(np.max(stiffest))
    if h > h_max:
        need = math.ceil(dt / h_max)
        raise SomikError(
            f"tracking.substeps = {tracking.substeps} at {tracking.rate_hz:g} Hz gives an "
            f"integrator step of {h * 1e3:.3g} ms, above the {h_max * 1e3:.3g} ms the motors' "
            f"fastest time constant allows; use substeps >= {need}"
        )
    _check_rate(model, q_ref, armature, motor_damping, kp, kd, tracking)
    motor = (G, mot["torque_constant"], mot["back_emf_constant"], mot["resistance"],
             mot["viscous_friction"], mot["coulomb_friction"], mot["coulomb_velocity"])
    T = len(q_ref)
    q, qd, voltage, torque = (np.zeros((T, n)) for _ in range(4))
    saturated = np.zeros((T, n), dtype=np.bool_)
    limited = np.zeros((T, n), dtype=np.bool_)
    i_max = drive.effort_limit / (G * mot["torque_constant"])
    arrays = model.arrays()
    locked = np.zeros(n, dtype=np.bool_)
    q_k, qd_k = q_start, np.zeros(n)
    # slices of TICKS_PER_SLICE ticks, each starting on the last tick of the one before (that
    # tick is recomputed from the same state, then integrated on): the same run as one call
    a, done = 0, 0
    while True:
        b = min(T, a + TICKS_PER_SLICE)
        done = a + _run(
            *arrays, armature, *motor, mot["supply_voltage"], i_max, kp, kd, motor_damping,
            tracking.gravity_compensation, tracking.velocity_feedforward, lower, upper,
            q_ref[a:b], qd_ref[a:b], q_k, qd_k, locked, dt, tracking.substeps, q[a:b],
            qd[a:b], voltage[a:b], torque[a:b], saturated[a:b], limited[a:b],
        )
        if done < b or b == T:
            break
        stop_if_asked(should_stop, "tracking")
        a = b - 1
        q_k, qd_k = q[a].copy(), qd[a].copy()
    if done < T:
        raise SomikError(
            f"the simulation diverged at t = {done * dt:.4g} s (non-finite state or a mass "
            "matrix that is not positive definite); check the URDF's inertials and the motors"
        )
    result = TrackingResult(
        joint_names=model.joint_names, t=np.arange(T) * dt, q_ref=q_ref, qd_ref=qd_ref, q=q,
        qd=qd, voltage=voltage, torque=torque, saturated=saturated, torque_limited=limited,
        p_tip=chain.tool_path(q, should_stop, 16 * TICKS_PER_SLICE, "measuring the tracking run"),
        p_tip_ref=chain.tool_path(q_ref, should_stop, 16 * TICKS_PER_SLICE,
                                  "measuring the tracking run"),
        drive=drive,
    )
    result.metrics.update(tracking_metrics(
        result, motion_end_s, tracking.settle_tolerance_m, p_world_line, should_stop
    ))
    stop_if_asked(should_stop, "measuring the tracking run")
    result.metrics.update(limit_metrics(result, chain, should_stop))
    return result


def _check_trajectory(trajectory: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(trajectory.s, dtype=float)
    q = np.asarray(trajectory.q, dtype=float)
    if s.ndim != 1 or len(s) < 1 or q.shape != (len(s), n):
        raise SomikError(
            f"the trajectory needs s (K,) and q (K, {n}) with K >= 1; got {s.shape}, {q.shape}"
        )
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(q))):
        raise SomikError("the trajectory's s and q must be finite")
    if np.any(s < 0.0) or np.any(s > 1.0) or np.any(np.diff(s) < 0.0):
        raise SomikError("the trajectory's s must be non-decreasing and within [0, 1]")
    return s, q


def simulate(
    chain: Any,
    trajectory: Any,
    tracking: TrackingConfig,
    motors: MotorConfig,
    *,
    p_world_line: np.ndarray | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> TrackingResult:
    """Track a trajectory over ``duration_s``, then hold for ``settle_s``.

    Args:
        chain: a :class:`somik.robot.Chain`.
        trajectory: a :class:`somik.readout.Trajectory` (its ``s (K,)`` and ``q (K, n)``).
        tracking, motors: the controller, timing and motors.
        p_world_line: (2, 3) the PTP line's start and end points (``PathConfig.start``,
            ``.end``) for the line-deviation metrics; default the reference's end points.
        should_stop: see :func:`simulate_reference`.
    """
    s, q = _check_trajectory(trajectory, chain.n_joints)
    ticks = round((tracking.duration_s + tracking.settle_s) * tracking.rate_hz)
    if ticks + 1 > MAX_TICKS:
        raise SomikError(
            f"(tracking.duration_s + settle_s) x rate_hz is {ticks + 1} control ticks; at most "
            f"{MAX_TICKS} are simulated (lower the duration or the rate)"
        )
    t = np.arange(ticks + 1) / tracking.rate_hz
    q_ref, qd_ref = (np.empty((len(t), chain.n_joints)) for _ in range(2))
    block = 64 * TICKS_PER_SLICE  # 10^6 ticks take 0.2-0.5 s in one call
    for a in range(0, len(t), block):  # the same numbers: each tick is its own
        stop_if_asked(should_stop, "the tracking reference")
        q_ref[a:a + block], qd_ref[a:a + block] = joint_reference(s, q, t[a:a + block], tracking)
    stop_if_asked(should_stop, "the tracking reference")
    return simulate_reference(
        chain, q_ref, qd_ref, tracking, motors, motion_end_s=tracking.duration_s,
        p_world_line=p_world_line, should_stop=should_stop,
    )


# --------------------------------------------------------------------------------------------
# traj.csv


@dataclass(frozen=True, eq=False)
class JointPath:
    """A joint trajectory read from ``traj.csv``: ``s (K,)`` and ``q (K, n)`` (rad)."""

    s: np.ndarray
    q: np.ndarray


def read_trajectory_csv(path: str | os.PathLike[str], chain: Any) -> JointPath:
    """Read ``traj.csv`` (as :meth:`somik.readout.Trajectory.to_csv` writes it) for ``chain``.

    The header must start with ``s`` and then name the chain's joints in order; further columns
    (``x, y, z, phi, reachable, residual_m``) are not used. Values must be finite numbers, ``s``
    non-decreasing in [0, 1], angles within the joint limits. Anything else raises a one-line
    :class:`~somik.errors.SomikError`.
    """
    p = Path(path)
    raw = read_user_file(
        p, what="trajectory", kind="a CSV file", limit=MAX_TRAJECTORY_BYTES, error=SomikError
    )
    text = decode_text(raw, f"trajectory {p}", SomikError)
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise SomikError(f"{p} is not valid CSV: {exc}") from None
    names = list(chain.joint_names)
    expected = ["s", *names]
    if not rows or [c.strip() for c in rows[0][: len(expected)]] != expected:
        got = ",".join(rows[0]) if rows else "an empty file"
        raise SomikError(
            f"{p}: the header must start with {','.join(expected)} (s, then the chain's joints "
            f"in order); got {got[:200]}"
        )
    width = len(rows[0])
    body = [r for r in rows[1:] if r]
    if not body:
        raise SomikError(f"{p}: no samples after the header; at least one row is needed")
    values = np.empty((len(body), len(expected)))
    for k, row in enumerate(body):
        if len(row) != width:
            raise SomikError(f"{p} row {k + 2}: {len(row)} values, the header has {width}")
        for c in range(len(expected)):
            try:
                values[k, c] = float(row[c])
            except ValueError:
                raise SomikError(
                    f"{p} row {k + 2}, column {expected[c]}: {row[c][:40]!r} is not a number"
                ) from None
            if not math.isfinite(values[k, c]):
                raise SomikError(
                    f"{p} row {k + 2}, column {expected[c]}: {row[c]!r} is not finite"
                )
    s, q = values[:, 0], values[:, 1:]
    if np.any(s < 0.0) or np.any(s > 1.0) or np.any(np.diff(s) < 0.0):
        raise SomikError(f"{p}: s must be non-decreasing and within [0, 1]")
    lower = np.asarray(chain.lower) - 1e-9
    upper = np.asarray(chain.upper) + 1e-9
    bad = np.argwhere((q < lower) | (q > upper))
    if len(bad):
        k, i = bad[0]
        raise SomikError(
            f"{p} row {k + 2}: {names[i]} = {q[k, i]:.6g} rad is outside its limits "
            f"[{chain.lower[i]:.6g}, {chain.upper[i]:.6g}]"
        )
    return JointPath(s=s, q=q)
