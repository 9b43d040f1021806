"""The tracked arm: DC-motor joints on the chain's rigid-body dynamics (the paper's Fig. 7).

The learned joint trajectory is the reference of a controller (the paper's: an independent PD
compensator at each joint); each joint is driven by a DC motor through a gearbox, and the arm's
real motion is compared with the reference.

The package, one step per module (data flows down the list):

- :mod:`~somik.tracking.reference`: the reference ``q_ref(t), qd_ref(t)`` from a trajectory
  and the timing profile;
- :mod:`~somik.tracking.effort`: the torque a smooth reference needs and the shortest
  duration within the effort limits;
- :mod:`~somik.tracking.limits`: whether a reference keeps within the URDF's velocity (and
  effort) limits, and the shortest duration that does;
- :mod:`~somik.tracking.drive`: the motors and gains of a run (:func:`resolve_drive`) and the
  control rate they need;
- :mod:`~somik.tracking.controllers`: the control laws and their registry;
- :mod:`~somik.tracking.kernel`: the compiled simulation (DC motors and amplifiers with their
  current limits, RK4, the joint stops);
- :mod:`~somik.tracking.metrics`: :class:`TrackingResult` and its metrics;
- :mod:`~somik.tracking.simulation`: :func:`simulate` and :func:`simulate_reference`;
- :mod:`~somik.tracking.trajectory_csv`: reading ``traj.csv``.

Controller (``tracking.controller``, :mod:`~somik.tracking.controllers`). At a fixed rate
with zero-order hold a controller makes a joint-torque demand from the reference and the
measured state: ``pd``, the paper's independent PD at each joint, or ``computed-torque``, the
model's inverse dynamics at the reference plus the same PD on the error. Both drive the same
motors through the same amplifiers, integrator and stops.
"""

from __future__ import annotations

from somik.tracking.controllers import (
    CONTROLLERS,
    PD,
    ComputedTorque,
    Controller,
    controller,
    controller_for,
)
from somik.tracking.drive import (
    MOTOR_FIELDS,
    Drive,
    check_drive,
    derived_gear_ratio,
    effective_inertia,
    resolve_drive,
    sampled_loop_radius,
)
from somik.tracking.effort import (
    TorqueTerms,
    duration_within_effort,
    effort_factor,
    torque_at,
    torque_terms,
)
from somik.tracking.limits import LimitCheck, check_limits, shortest_duration
from somik.tracking.metrics import (
    TrackingResult,
    limit_metrics,
    tracking_metrics,
)
from somik.tracking.reference import (
    duration_within_limits,
    joint_reference,
    knot_times,
    monotone_slopes,
    path_timing,
    reference_s,
    reference_shape,
    smooth_reference,
    speed_factor,
)
from somik.tracking.simulation import (
    MAX_TICKS,
    RK4_STABLE_STEP,
    TICKS_PER_SLICE,
    simulate,
    simulate_reference,
)
from somik.tracking.trajectory_csv import (
    MAX_TRAJECTORY_BYTES,
    JointPath,
    read_trajectory_csv,
)

__all__ = [
    "CONTROLLERS",
    "MAX_TICKS",
    "MAX_TRAJECTORY_BYTES",
    "MOTOR_FIELDS",
    "PD",
    "RK4_STABLE_STEP",
    "TICKS_PER_SLICE",
    "ComputedTorque",
    "Controller",
    "Drive",
    "JointPath",
    "LimitCheck",
    "TorqueTerms",
    "TrackingResult",
    "check_drive",
    "check_limits",
    "controller",
    "controller_for",
    "derived_gear_ratio",
    "duration_within_effort",
    "duration_within_limits",
    "effective_inertia",
    "effort_factor",
    "joint_reference",
    "knot_times",
    "limit_metrics",
    "monotone_slopes",
    "path_timing",
    "read_trajectory_csv",
    "reference_s",
    "reference_shape",
    "resolve_drive",
    "sampled_loop_radius",
    "shortest_duration",
    "simulate",
    "simulate_reference",
    "smooth_reference",
    "speed_factor",
    "torque_at",
    "torque_terms",
    "tracking_metrics",
]
