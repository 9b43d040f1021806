"""The torque a smooth reference needs, and the shortest duration within the effort limits.

For the smooth reference (:func:`~somik.tracking.reference.smooth_reference`) the acceleration
is finite, so the torque each joint's motor must give at the joint to keep the arm on it is

    tau = M(q) qdd + C(q, qd) qd + g(q)           (RNEA, the arm)
          + G^2 J_m qdd + G^2 b_m qd + G tau_c tanh(G qd / omega_c)   (rotor and friction),

what the computed-torque law feeds forward (less its PD part, zero on the reference) and what
the PD law must make the arm give by its error. The amplifier limits the current so that this
torque never exceeds the URDF's effort limit. Travelled in ``T`` seconds, with ``qd_1, qdd_1``
the one-second reference's rates at the same point of the path, ``qd = qd_1 / T`` and ``qdd =
qdd_1 / T^2``, so ``tau`` is ``g(q) + (RNEA(q, qd_1, qdd_1) - g(q) + G^2 J_m qdd_1) / T^2 + G^2
b_m qd_1 / T`` plus the Coulomb term: one reference evaluation gives the torque at every
duration (:func:`torque_at`). The back-EMF needs voltage, not current; the velocity limits
keep it within the supply (the derived gear ratio makes the no-load speed the limit).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from somik.config import MotorConfig, TrackingConfig
from somik.dynamics import RigidBodyModel, inverse_dynamics_rows
from somik.tracking.drive import Drive, resolve_drive
from somik.tracking.reference import smooth_reference

BISECTIONS = 60
"""Halvings of the search for the shortest duration (far below the 10 ms it is rounded to)."""


@dataclasses.dataclass(frozen=True, eq=False)
class TorqueTerms:
    """The torque of a smooth reference at every duration, in parts (see the module).

    Attributes:
        gravity: (T, n) ``g(q)``, N m (the same at every duration).
        inertial: (T, n) the part that scales as ``1 / T^2``, N m s^2.
        viscous: (T, n) the part that scales as ``1 / T``, N m s.
        qd_1: (T, n) the one-second reference's joint rates, rad/s (for the Coulomb term).
        drive: the motors and gains the torque is computed with.
    """

    gravity: np.ndarray
    inertial: np.ndarray
    viscous: np.ndarray
    qd_1: np.ndarray
    drive: Drive


def torque_terms(
    chain: Any, s_samples: np.ndarray, q_samples: np.ndarray, tracking: TrackingConfig,
    motors: MotorConfig, points: int | None = None,
) -> TorqueTerms:
    """The parts of the torque the smooth reference of ``s_samples (K,)``, ``q_samples (K, n)``
    needs (``tracking``'s timing; sampled at ``points`` instants, default 20 a sample and at
    least 4000), with the drive :func:`~somik.tracking.resolve_drive` derives for it."""
    one = dataclasses.replace(tracking, duration_s=1.0)
    count = points or max(4000, 20 * len(s_samples))
    t = np.linspace(0.0, 1.0, count)
    q, qd_1, qdd_1 = smooth_reference(s_samples, q_samples, t, one)
    drive = resolve_drive(chain, q, tracking, motors)
    model = RigidBodyModel(chain)
    zero = np.zeros_like(q)
    full, gravity = np.empty_like(q), np.empty_like(q)
    inverse_dynamics_rows(*model.arrays(), q, qd_1, qdd_1, full)
    inverse_dynamics_rows(*model.arrays(), q, zero, zero, gravity)
    m = drive.motors
    G = m["gear_ratio"]
    return TorqueTerms(
        gravity=gravity, inertial=full - gravity + drive.armature * qdd_1,
        viscous=G**2 * m["viscous_friction"] * qd_1, qd_1=qd_1, drive=drive,
    )


def torque_at(terms: TorqueTerms, duration_s: float) -> np.ndarray:
    """``(T, n)`` the torque (N m) the reference needs when travelled in ``duration_s``."""
    x = 1.0 / duration_s
    m = terms.drive.motors
    G = m["gear_ratio"]
    coulomb = G * m["coulomb_friction"] * np.tanh(G * terms.qd_1 * x / m["coulomb_velocity"])
    return terms.gravity + terms.inertial * x * x + terms.viscous * x + coulomb


def effort_factor(terms: TorqueTerms, duration_s: float) -> tuple[float, int]:
    """How many times its effort limit the reference needs at its hardest in ``duration_s``,
    and of which joint: ``(max_j max_t |tau_j| / limit_j, j)`` (0 and -1 when no joint has a
    limit or none needs torque)."""
    limit = terms.drive.effort_limit
    has = np.isfinite(limit) & (limit > 0)
    if not np.any(has):
        return 0.0, -1
    ratio = np.where(has, np.abs(torque_at(terms, duration_s)).max(axis=0, initial=0.0)
                     / np.where(has, limit, 1.0), 0.0)
    j = int(np.argmax(ratio))
    return (float(ratio[j]), j) if ratio[j] > 0 else (0.0, -1)


def duration_within_effort(terms: TorqueTerms, shortest_s: float = 0.01) -> float:
    """The shortest duration (s, at least ``shortest_s``, rounded up to 10 ms) at which the
    reference needs at most the effort limits; ``inf`` when holding the arm against gravity
    alone needs more (no duration helps). Found by halving the interval of ``1 / T`` between a
    duration within the limits and one beyond them."""
    if effort_factor(terms, math.inf)[0] > 1.0:
        return math.inf
    if effort_factor(terms, shortest_s)[0] <= 1.0:
        return max(math.ceil(shortest_s * 100.0 - 1e-9) / 100.0, 0.01)
    within, beyond = 0.0, 1.0 / shortest_s  # in 1 / T
    for _ in range(BISECTIONS):
        middle = 0.5 * (within + beyond)
        if effort_factor(terms, 1.0 / middle)[0] <= 1.0:
            within = middle
        else:
            beyond = middle
    return max(math.ceil(100.0 / within - 1e-9) / 100.0, 0.01)
