"""Whether a tracking reference keeps within the arm's URDF limits, and in how long it would.

The reference's speed scales as one over its duration (:func:`~somik.tracking.reference.
duration_within_limits`); for the smooth reference, whose acceleration is finite, the torque it
needs is known at every duration too (:mod:`somik.tracking.effort`). :func:`check_limits` says
what a reference travelled in the configured duration needs beyond those limits, in words, and
the shortest duration within them; the CLI (``somik track``) and the app's Track both ask it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from somik.config import MotorConfig, TrackingConfig
from somik.tracking.effort import (
    TorqueTerms,
    duration_within_effort,
    effort_factor,
    torque_terms,
)
from somik.tracking.reference import duration_within_limits, reference_shape, speed_factor


@dataclasses.dataclass(frozen=True)
class LimitCheck:
    """What a reference needs beyond the arm's limits when travelled in ``duration_s``."""

    duration_s: float
    """The duration checked, s."""
    beyond: tuple[str, ...]
    """Each limit exceeded, in words (the factor, the joint, the limit with its unit)."""
    within_s: float
    """The shortest duration within every limit checked, s (inf: none, holding the arm
    against gravity alone needs more than an effort limit)."""
    limits: str
    """Which limits were checked, in words: ``velocity limit`` or ``velocity or effort limit``."""

    def words(self, how: str) -> str:
        """One line: what is exceeded in the checked duration and the duration that keeps
        within the limits, ``how`` naming the way to set it; empty when nothing is exceeded."""
        if not self.beyond:
            return ""
        fix = (f"{self.within_s:g} s keeps every joint within its limit ({how})"
               if math.isfinite(self.within_s) else "no duration does: holding the arm "
               "against gravity needs more than an effort limit")
        return (f"the reference needs up to {' and '.join(self.beyond)} in "
                f"{self.duration_s:g} s; {fix}")


def shortest_duration(chain: Any, s: np.ndarray, q: np.ndarray, tracking: TrackingConfig,
                      motors: MotorConfig) -> tuple[float, str]:
    """The shortest duration (s) at which the reference of the trajectory ``s (K,)``, ``q (K,
    n)`` needs at most the URDF's velocity limits (and its effort limits, for the smooth
    reference; inf when gravity alone needs more), and which limits those are, in words."""
    s, q = np.asarray(s, dtype=float), np.asarray(q, dtype=float)
    return _shortest(chain, s, q, tracking, _torque_terms(chain, s, q, tracking, motors))


def _torque_terms(chain: Any, s: np.ndarray, q: np.ndarray, tracking: TrackingConfig,
                  motors: MotorConfig) -> TorqueTerms | None:
    """The smooth reference's torque terms (:func:`~somik.tracking.effort.torque_terms`); None
    for the lines reference, whose torque has no bound."""
    if reference_shape(chain, tracking) != "smooth":
        return None
    return torque_terms(chain, s, q, tracking, motors)


def _shortest(chain: Any, s: np.ndarray, q: np.ndarray, tracking: TrackingConfig,
              terms: TorqueTerms | None) -> tuple[float, str]:
    """:func:`shortest_duration` from the reference's torque terms (None: lines)."""
    shape = "smooth" if terms is not None else "lines"
    velocity = duration_within_limits(s, q, tracking, chain.velocity_limit, shape)
    if terms is None:
        return velocity, "velocity limit"
    return max(velocity, duration_within_effort(terms, velocity)), "velocity or effort limit"


def check_limits(chain: Any, s: np.ndarray, q: np.ndarray, qd_ref: np.ndarray,
                 tracking: TrackingConfig, motors: MotorConfig) -> LimitCheck:
    """What the reference ``qd_ref (T, n)`` (rad/s) of the trajectory ``s (K,)``, ``q (K, n)``
    travelled in ``tracking.duration_s`` needs beyond the URDF's velocity limits (and, for the
    smooth reference, its effort limits), and the shortest duration within them."""
    s, q = np.asarray(s, dtype=float), np.asarray(q, dtype=float)
    terms = _torque_terms(chain, s, q, tracking, motors)
    beyond = []
    factor, j = speed_factor(qd_ref, chain.velocity_limit)
    if factor > 1.0 + 1e-9:
        beyond.append(f"{factor:.3g} times joint {chain.joint_names[j]}'s velocity limit "
                      f"({chain.velocity_limit[j]:.3g} rad/s)")
    if terms is not None:
        factor, j = effort_factor(terms, tracking.duration_s)
        if factor > 1.0 + 1e-9:
            beyond.append(f"{factor:.3g} times joint {chain.joint_names[j]}'s effort limit "
                          f"({terms.drive.effort_limit[j]:.3g} N m)")
    if not beyond:
        return LimitCheck(tracking.duration_s, (), tracking.duration_s, "")
    within, limits = _shortest(chain, s, q, tracking, terms)
    return LimitCheck(tracking.duration_s, tuple(beyond), within, limits)
