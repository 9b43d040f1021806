"""The tracking reference: the joint angles and velocities the controller follows.

Reference. The path is travelled in ``duration_s`` with ``u(t) = sigma(t / duration_s)``: the
paper's constant tip speed (``sigma(u) = u``), or a trapezoidal or quintic start and stop. Each
of the trajectory's ``K`` samples ``q_k`` is reached at a point ``u_k`` of that profile
(:func:`reference_s`, ``tracking.waypoint_timing``): ``sequence`` (default), ``u_k = k / (K - 1)``,
equal steps, as the paper feeds its sorted circle points to the PD loop one after the
other, so dense waypoints make the arm crawl and a sparse part makes it jump; ``s``, ``u_k = s_k``,
the sample's own path parameter (the waypoints readout's are non-uniform), a gap then
becomes a smooth ramp. The lookup and refined readouts' samples are evenly spaced, so both
timings are the same for them.

Shape (``tracking.reference``, :func:`reference_shape`). ``lines``: the samples are joined by
straight lines in joint space; ``qd_ref`` is the exact derivative of that piecewise-linear
``q_ref(t)``, so a jerky readout gives a jerky reference, as in the paper (its acceleration is
unbounded at every sample). ``smooth``: a piecewise cubic in time through the samples (Hermite,
with the Fritsch-Butland slopes of a monotone interpolant, so it never overshoots a sample and
stays within the joint limits; zero speed at the first and last sample), continuous in
``q_ref`` and ``qd_ref`` with a finite ``qdd_ref`` (:func:`smooth_reference`), so the torque it
needs can be computed (:mod:`somik.tracking.effort`). ``auto``: lines for the paper's arm (its
figures are the paper's experiment), smooth for any other. Before the first and after the last
sample the reference holds. Unreachable samples already are the nearest realisable
configurations (see :mod:`somik.readout`). The arm starts at ``q_ref(0)`` at rest; after the
path, the reference holds for ``settle_s``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from somik.config import TrackingConfig
from somik.models.paper import paper_drive

PROFILE_TABLE = 20_001
"""Points of the table that inverts the timing profile (where the reference reaches each
sample in time, for the smooth reference)."""


def reference_shape(chain: object, tracking: TrackingConfig) -> str:
    """``lines`` or ``smooth``: ``tracking.reference``, its ``auto`` read for ``chain`` (lines
    for the paper's arm, smooth for any other)."""
    if tracking.reference != "auto":
        return tracking.reference
    return "lines" if paper_drive(chain) is not None else "smooth"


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
    s_samples: np.ndarray, q_samples: np.ndarray, t: np.ndarray, tracking: TrackingConfig,
    shape: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``q_ref (T, n)`` (rad) and ``qd_ref (T, n)`` (rad/s) at times ``t (T,)``.

    Args:
        s_samples: (K,) non-decreasing path parameters of the trajectory's samples (used as
            they are with ``waypoint_timing = s``; ``sequence`` takes equal steps).
        q_samples: (K, n) their joint angles, rad.
        t: (T,) times, s.
        tracking: the timing (``duration_s``, ``profile``, ``ramp_fraction``,
            ``waypoint_timing``).
        shape: ``lines`` or ``smooth`` (:func:`reference_shape`); None: ``tracking.reference``,
            its ``auto`` read as lines.
    """
    shape = shape or (tracking.reference if tracking.reference != "auto" else "lines")
    if shape == "smooth":
        q_ref, qd_ref, _ = smooth_reference(s_samples, q_samples, t, tracking)
        return q_ref, qd_ref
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


def knot_times(s_samples: np.ndarray, tracking: TrackingConfig) -> np.ndarray:
    """When the reference reaches each sample, ``(K,)`` as a fraction of the duration: the time
    at which the timing profile reaches the sample's :func:`reference_s`."""
    u_k = reference_s(s_samples, tracking)
    if tracking.profile == "constant":
        return u_k
    u = np.linspace(0.0, 1.0, PROFILE_TABLE)
    s, _ = path_timing(u, dataclasses.replace(tracking, duration_s=1.0))
    s[-1] = 1.0
    return np.interp(u_k, s, u)


def monotone_slopes(tau: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Slopes ``(K, n)`` of the monotone cubic through the knots ``tau (K,)`` (increasing) and
    ``q (K, n)``: Fritsch-Butland's weighted harmonic mean of the neighbouring chords, zero where
    the chord changes sign (a sample that is a turning point) and at both ends (at rest)."""
    m = np.zeros(q.shape)
    if len(tau) < 3:
        return m
    h = np.diff(tau)[:, None]
    delta = np.diff(q, axis=0) / h
    w1 = 2.0 * h[1:] + h[:-1]
    w2 = h[1:] + 2.0 * h[:-1]
    same = delta[:-1] * delta[1:] > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = (w1 + w2) / (w1 / delta[:-1] + w2 / delta[1:])
    m[1:-1] = np.where(same, mean, 0.0)
    return m


def smooth_reference(
    s_samples: np.ndarray, q_samples: np.ndarray, t: np.ndarray, tracking: TrackingConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The smooth reference (see the module): ``q_ref, qd_ref, qdd_ref (T, n)`` (rad, rad/s,
    rad/s^2) at times ``t (T,)``, the exact derivatives of the piecewise cubic (the acceleration
    jumps at the samples but is finite everywhere). Samples reached at the same time: the last
    one is kept."""
    T = tracking.duration_s
    q_k = np.asarray(q_samples, dtype=float)
    tau_k = knot_times(s_samples, tracking)
    keep = np.append(np.diff(tau_k) > 0.0, True)
    tau_k, q_k = tau_k[keep], q_k[keep]
    tau = np.asarray(t, dtype=float) / T
    zero = np.zeros((len(tau), q_k.shape[1]))
    if len(tau_k) == 1:
        return np.repeat(q_k, len(tau), axis=0), zero, zero.copy()
    m = monotone_slopes(tau_k, q_k)
    j = np.clip(np.searchsorted(tau_k, tau, side="right") - 1, 0, len(tau_k) - 2)
    h = (tau_k[j + 1] - tau_k[j])[:, None]
    x = np.clip((tau - tau_k[j])[:, None] / h, 0.0, 1.0)
    q0, q1, m0, m1 = q_k[j], q_k[j + 1], m[j], m[j + 1]
    q = ((2 * x**3 - 3 * x**2 + 1) * q0 + (x**3 - 2 * x**2 + x) * h * m0
         + (3 * x**2 - 2 * x**3) * q1 + (x**3 - x**2) * h * m1)
    dq = ((6 * x**2 - 6 * x) / h * (q0 - q1) + (3 * x**2 - 4 * x + 1) * m0
          + (3 * x**2 - 2 * x) * m1)
    ddq = ((12 * x - 6) / h**2 * (q0 - q1) + (6 * x - 4) / h * m0 + (6 * x - 2) / h * m1)
    inside = ((tau >= tau_k[0]) & (tau < tau_k[-1]))[:, None]
    return q, np.where(inside, dq / T, 0.0), np.where(inside, ddq / T**2, 0.0)



def speed_factor(qd_ref: np.ndarray, velocity_limit: np.ndarray) -> tuple[float, int]:
    """How many times its velocity limit the reference ``qd_ref (T, n)`` (rad/s) needs at its
    fastest, and of which joint: ``(max_j max_t |qd_ref_j| / limit_j, j)`` (0 and -1 for a
    reference that never moves or joints without a limit)."""
    limit = np.asarray(velocity_limit, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.isfinite(limit) & (limit > 0), np.abs(qd_ref).max(axis=0, initial=0.0)
                         / limit, 0.0)
    j = int(np.argmax(ratio)) if ratio.size else -1
    return (float(ratio[j]), j) if j >= 0 and ratio[j] > 0 else (0.0, -1)


def duration_within_limits(
    s_samples: np.ndarray, q_samples: np.ndarray, tracking: TrackingConfig,
    velocity_limit: np.ndarray, shape: str | None = None,
) -> float:
    """The shortest duration (s, rounded up to 10 ms) at which the reference of the trajectory
    ``s_samples (K,)``, ``q_samples (K, n)`` with ``tracking``'s timing (and ``shape``, see
    :func:`joint_reference`) needs at most the joints' velocity limits (``velocity_limit
    (n,)``, rad/s): the reference's speed scales as one over the duration, so it is the factor
    of a one-second reference (sampled at 20 points per trajectory sample, at least 10,000)."""
    one = dataclasses.replace(tracking, duration_s=1.0)
    t = np.linspace(0.0, 1.0, max(10_000, 20 * len(s_samples)), endpoint=False)
    _, qd_ref = joint_reference(s_samples, q_samples, t, one, shape)
    factor, _ = speed_factor(qd_ref, velocity_limit)
    return max(math.ceil(factor * 100.0 - 1e-9) / 100.0, 0.01)
