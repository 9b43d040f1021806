"""Running a tracking simulation: the checks, the compiled kernel in slices, the metrics."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from somik.config import MotorConfig, TrackingConfig
from somik.dynamics import RigidBodyModel
from somik.errors import SomikError, stop_if_asked
from somik.tracking.controllers import controller_for
from somik.tracking.drive import check_rate, resolve_drive
from somik.tracking.kernel import run_ticks
from somik.tracking.metrics import TrackingResult, limit_metrics, tracking_metrics
from somik.tracking.reference import joint_reference, reference_shape

MAX_TICKS = 1_000_000
"""Most control ticks simulated in one run (10 s at 100 kHz; the result then takes about 200 MB
for a 4-joint arm)."""

TICKS_PER_SLICE = 1024
"""Control ticks simulated in one compiled call before ``should_stop`` is asked again (about
10 ms for the paper's arm, 40 ms for a 7-joint one); the result does not depend on it."""

RK4_STABLE_STEP = 2.5
"""Largest RK4 step in units of the fastest decay time constant (the method's stability limit
on the negative real axis is 2.785)."""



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
        tracking, motors: controller (``tracking.controller``, :mod:`somik.tracking.controllers`)
            and motor configuration (``duration_s``, ``settle_s`` and ``profile`` are not used
            here: the reference is given).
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
    controller = controller_for(tracking)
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
            f"fastest time constant allows; use tracking.substeps >= {need}"
        )
    check_rate(model, q_ref, armature, motor_damping, kp, kd, tracking)
    kp, kd, feedforward, measured_gravity = controller.law(
        model, q_ref, qd_ref, dt, drive, should_stop
    )
    i_max = drive.effort_limit / (G * mot["torque_constant"])
    motor = (armature, G, mot["torque_constant"], mot["back_emf_constant"], mot["resistance"],
             mot["viscous_friction"], mot["coulomb_friction"], mot["coulomb_velocity"],
             mot["supply_voltage"], i_max)
    T = len(q_ref)
    q, qd, voltage, torque = (np.zeros((T, n)) for _ in range(4))
    saturated = np.zeros((T, n), dtype=np.bool_)
    limited = np.zeros((T, n), dtype=np.bool_)
    arrays = model.arrays()
    locked = np.zeros(n, dtype=np.bool_)
    q_k, qd_k = q_start, np.zeros(n)
    # slices of TICKS_PER_SLICE ticks, each starting on the last tick of the one before (that
    # tick is recomputed from the same state, then integrated on): the same run as one call
    a, done = 0, 0
    while True:
        b = min(T, a + TICKS_PER_SLICE)
        done = a + run_ticks(
            arrays, motor, (lower, upper), (kp, kd, feedforward[a:b], measured_gravity),
            q_ref[a:b], (q_k, qd_k, locked), dt, tracking.substeps,
            (q[a:b], qd[a:b], voltage[a:b], torque[a:b], saturated[a:b], limited[a:b]),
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
            f"(tracking.duration_s + tracking.settle_s) x tracking.rate_hz is {ticks + 1} "
            f"control ticks; at most {MAX_TICKS} are simulated (lower the duration or the rate)"
        )
    t = np.arange(ticks + 1) / tracking.rate_hz
    q_ref, qd_ref = (np.empty((len(t), chain.n_joints)) for _ in range(2))
    block = 64 * TICKS_PER_SLICE  # 10^6 ticks take 0.2-0.5 s in one call
    shape = reference_shape(chain, tracking)
    for a in range(0, len(t), block):  # the same numbers: each tick is its own
        stop_if_asked(should_stop, "the tracking reference")
        q_ref[a:a + block], qd_ref[a:a + block] = joint_reference(s, q, t[a:a + block], tracking,
                                                                  shape)
    stop_if_asked(should_stop, "the tracking reference")
    return simulate_reference(
        chain, q_ref, qd_ref, tracking, motors, motion_end_s=tracking.duration_s,
        p_world_line=p_world_line, should_stop=should_stop,
    )

