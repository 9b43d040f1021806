"""The motors and gains of a tracking run, and the control rate they need.

The arm's own motors and gains (:func:`resolve_drive`). The gear ratios, Kp and Kd may be left to
the arm (:data:`~somik.config.DERIVED`, the default). The bundled arm of the paper then has
somik's set-up for it (RE 30 through 100:1, Kp 2000, Kd 20: :data:`~somik.config.PAPER_DRIVE`;
the paper names no motor, gear or gain); any
other arm gets, per joint, the gear ratio at which the motor's no-load speed is the URDF's
velocity limit, and PD gains that give every joint the same natural frequency
``tracking.bandwidth_hz`` and damping ratio ``tracking.damping_ratio`` at its largest effective
inertia along the reference, ``1 / (M^-1)_ii`` with the rotors in ``M``. (The bundled arm's URDF
gives 12 N m, its gearboxes' continuous rating, as the effort limit; those gains ask for
up to 29 N m on the refined readout and 130 N m on the waypoints (seed 0), so its runs now reach the
limit: 3 % and 29 % of the time; the figures keep their contrast, see docs/algorithm.md.)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from somik.config import MotorConfig, TrackingConfig, is_derived, per_joint
from somik.dynamics import RigidBodyModel
from somik.errors import SomikError
from somik.models.paper import paper_drive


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


def check_rate(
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
        advice = (f"use tracking.rate_hz >= {math.ceil(hi):d} Hz or lower gains (tracking.kp, "
                  "tracking.kd)")
    else:
        advice = "no rate up to 100000 Hz has it: lower the gains (tracking.kp, tracking.kd)"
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
        paper: the arm has its own drive for the values left to it, the paper's
            (:func:`somik.models.paper.paper_drive`: the bundled arm).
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
    (:data:`~somik.config.DERIVED`) are the arm's own where it has them
    (:func:`somik.models.paper.paper_drive`: somik's RE 30 motors through 100:1, Kp 2000,
    Kd 20 for the bundled arm), else derived from its URDF:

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
    own = paper_drive(chain) or {}
    derived = tuple(
        name for name, value in (("gear_ratio", motors.gear_ratio), ("kp", tracking.kp),
                                 ("kd", tracking.kd))
        if is_derived(value)
    )

    def values(section: str, name: str, value: tuple[float, ...]) -> np.ndarray:
        if is_derived(value) and name in own:
            value = own[name]
        return np.array(per_joint(f"{section}.{name}", value, n))

    mot = {
        name: values("motors", name, getattr(motors, name))
        for name in MOTOR_FIELDS if not (name == "gear_ratio" and is_derived(motors.gear_ratio)
                                         and name not in own)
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
    if is_derived(tracking.kp) and "kp" not in own:
        kp = inertia * (2.0 * math.pi * tracking.bandwidth_hz) ** 2
    else:
        kp = values("tracking", "kp", tracking.kp)
    if is_derived(tracking.kd) and "kd" not in own:
        kd = np.maximum(
            2.0 * tracking.damping_ratio * np.sqrt(kp * inertia) - motor_damping, 0.0
        )
    else:
        kd = values("tracking", "kd", tracking.kd)
    return Drive(
        motors=mot, kp=kp, kd=kd, effort_limit=np.asarray(chain.effort_limit, dtype=float),
        inertia=inertia, derived=derived, paper=bool(own),
    )

