"""The PD-tracked arm: DC-motor joints on the chain's rigid-body dynamics (the paper's Fig. 7).

The learned joint trajectory is the reference of an independent PD compensator at each joint;
each joint is driven by a DC motor through a gearbox, and the arm's real motion is compared with
the reference.

The package, one step per module (data flows down the list):

- :mod:`~somik.tracking.reference`: the reference ``q_ref(t), qd_ref(t)`` from a trajectory
  and the timing profile;
- :mod:`~somik.tracking.drive`: the motors and gains of a run (:func:`resolve_drive`) and the
  control rate they need;
- :mod:`~somik.tracking.kernel`: the compiled simulation (DC motors and amplifiers with their
  current limits, RK4, the joint stops);
- :mod:`~somik.tracking.metrics`: :class:`TrackingResult` and its metrics;
- :mod:`~somik.tracking.simulation`: :func:`simulate` and :func:`simulate_reference`;
- :mod:`~somik.tracking.trajectory_csv`: reading ``traj.csv``.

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
"""

from __future__ import annotations

from somik.tracking.drive import (
    MOTOR_FIELDS,
    Drive,
    check_drive,
    derived_gear_ratio,
    effective_inertia,
    resolve_drive,
    sampled_loop_radius,
)
from somik.tracking.metrics import (
    METRIC_LABELS,
    MetricLabel,
    TrackingResult,
    limit_metrics,
    metric_label,
    tracking_metrics,
)
from somik.tracking.reference import (
    joint_reference,
    path_timing,
    reference_s,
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
    "MAX_TICKS",
    "MAX_TRAJECTORY_BYTES",
    "METRIC_LABELS",
    "MOTOR_FIELDS",
    "RK4_STABLE_STEP",
    "TICKS_PER_SLICE",
    "Drive",
    "JointPath",
    "MetricLabel",
    "TrackingResult",
    "check_drive",
    "derived_gear_ratio",
    "effective_inertia",
    "joint_reference",
    "limit_metrics",
    "metric_label",
    "path_timing",
    "read_trajectory_csv",
    "reference_s",
    "resolve_drive",
    "sampled_loop_radius",
    "simulate",
    "simulate_reference",
    "tracking_metrics",
]
