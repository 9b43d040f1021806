"""Which arm somik's own drive belongs to: the one place that tells the bundled arm apart.

The paper's Fig. 7 experiment drives each joint by a DC motor under a PD compensator and names no
motor, gear or gain; somik drives the bundled arm with maxon RE 30 motors through 100:1 gearboxes
under Kp 2000 N m/rad and Kd 20 N m s/rad (:data:`~somik.config.PAPER_DRIVE`), its own choice. Those
are the bundled arm's own motors and gains: :func:`paper_drive` gives them for that arm and nothing
for any other, whose drive the tracking derives from its URDF
(:func:`somik.tracking.resolve_drive`).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import numpy as np

from somik.config import PAPER_DRIVE
from somik.robot import load_chain

_BODY_AND_LIMITS = ("axes", "T_parent_joint", "mass", "com", "inertia", "lower", "upper",
                    "velocity_limit", "effort_limit")


def _signature(chain: Any) -> tuple[bytes, ...]:
    """The joints, bodies and limits of a chain (its tool frame aside), as bytes."""
    return tuple(np.ascontiguousarray(getattr(chain, name), dtype=float).tobytes()
                 for name in _BODY_AND_LIMITS)


@functools.cache
def _bundled_signature() -> tuple[bytes, ...]:
    return _signature(load_chain())


def paper_drive(chain: Any) -> Mapping[str, tuple[float, ...]] | None:
    """The drive that belongs to ``chain``: :data:`~somik.config.PAPER_DRIVE` (``gear_ratio``,
    ``kp``, ``kd``, one value for every joint) when it is the bundled arm of the paper (the same
    joints, bodies and limits as ``urdf/somik_arm.urdf``, whatever its tool frame or file name),
    else None."""
    if chain.n_joints == 4 and _signature(chain) == _bundled_signature():
        return PAPER_DRIVE
    return None
