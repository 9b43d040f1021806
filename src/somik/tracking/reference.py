"""The tracking reference: the joint angles and velocities the controller follows.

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
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from somik.config import TrackingConfig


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
    velocity_limit: np.ndarray,
) -> float:
    """The shortest duration (s, rounded up to 10 ms) at which the reference of the trajectory
    ``s_samples (K,)``, ``q_samples (K, n)`` with ``tracking``'s timing needs at most the
    joints' velocity limits (``velocity_limit (n,)``, rad/s): the reference's speed scales as
    one over the duration, so it is the factor of a one-second reference (sampled at 20
    points per trajectory sample, at least 10,000)."""
    one = dataclasses.replace(tracking, duration_s=1.0)
    t = np.linspace(0.0, 1.0, max(10_000, 20 * len(s_samples)), endpoint=False)
    _, qd_ref = joint_reference(s_samples, q_samples, t, one)
    factor, _ = speed_factor(qd_ref, velocity_limit)
    return max(math.ceil(factor * 100.0 - 1e-9) / 100.0, 0.01)
