"""The controllers: how the joint-torque demand is made from the reference and the arm's state.

Every controller runs at the control rate with zero-order hold and drives the same DC motors
through the same amplifiers (:mod:`somik.tracking.kernel`: the voltage that would give the
demand at stall, clipped to the supply, the current limited to the URDF's effort limit); the
integrator and the joint stops are shared too. A controller differs only in its law, which has
one form in the compiled loop (:func:`torque_demand`),

    tau_d = Kp (q_ref - q) - Kd qd  [+ g(q)]  + tau_ff(t),

PD feedback on the measured state (the gains of :class:`~somik.tracking.drive.Drive`), the
model's gravity torque at the measured angles where the controller asks for it, and a
feed-forward torque ``tau_ff`` that depends on the reference alone, worked out before the run
for every tick. The gains are joint-side: ``Kp`` in N m/rad, ``Kd`` in N m s/rad.

:data:`CONTROLLERS` is the registry, name -> class, in the order the choices are listed
(``tracking.controller`` in the configuration, ``--controller`` on the command line). A new
controller is a subclass of :class:`Controller` here, decorated with ``@controller("name")``,
whose name is added to :data:`~somik.config.ControllerName` with a line of its docstring for
the student; it implements :meth:`Controller.feedforward` and, if it wants the gravity of the
measured angles, :attr:`Controller.measured_gravity`. (A law outside this form, say with an
integral term or the mass matrix at the measured angles, adds its own branch to
:func:`torque_demand` and its inputs to the tuple :meth:`Controller.law` gives the kernel.)
"""

from __future__ import annotations

import abc
import typing
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from somik._jit import kernel
from somik.config import ControllerName, TrackingConfig
from somik.dynamics import RigidBodyModel, gravity_torque, inverse_dynamics_rows
from somik.errors import ConfigError, stop_if_asked
from somik.tracking.drive import Drive

ROWS_PER_ASK = 16_384
"""Ticks of a feed-forward worked out between two asks of ``should_stop`` (the inverse
dynamics of a whole 10^6-tick run takes seconds)."""


@kernel(inline="always")
def torque_demand(law, k, q_ref, q, qd, demand, grav, chain, R, p, rws, zero):
    """The joint-torque demand ``demand (n,)`` (out), N m, at tick ``k``, measured angles ``q``
    and velocities ``qd`` (n,): ``Kp (q_ref[k] - q) - Kd qd [+ g(q)] + feedforward[k]``.

    ``law`` is :meth:`Controller.law`'s ``(kp, kd, feedforward, measured_gravity)``; ``grav
    (n,)`` holds the gravity torque (computed here when ``measured_gravity``, else zeros);
    ``chain`` the chain's arrays and ``R, p, rws, zero`` a
    :func:`~somik.dynamics.new_workspace`'s."""
    kp, kd, feedforward, measured_gravity = law
    if measured_gravity:
        axes, T_parent_joint, mass, com, inertia, a_base = chain
        gravity_torque(axes, T_parent_joint, mass, com, inertia, a_base, q, grav, R, p, rws,
                       zero)
    for i in range(q.shape[0]):
        demand[i] = kp[i] * (q_ref[k, i] - q[i]) - kd[i] * qd[i] + grav[i] + feedforward[k, i]


class Controller(abc.ABC):
    """A control law of the tracking run (see the module docstring), made from the
    ``[tracking]`` configuration.

    Attributes:
        name: the controller's name in the configuration and on the command line.
        tracking: the configuration it was made from.
    """

    name: ClassVar[str] = ""

    def __init__(self, tracking: TrackingConfig) -> None:
        self.tracking = tracking

    @property
    def measured_gravity(self) -> bool:
        """Whether the law adds the model's gravity torque at the measured angles, ``g(q)``."""
        return False

    @abc.abstractmethod
    def feedforward(
        self, model: RigidBodyModel, q_ref: np.ndarray, qd_ref: np.ndarray, dt: float,
        drive: Drive, should_stop: Callable[[], bool] | None = None,
    ) -> np.ndarray:
        """The torque ``tau_ff (T, n)``, N m, the law adds at each tick, from the reference
        ``q_ref, qd_ref (T, n)`` (rad, rad/s) at the ticks ``dt`` s apart, the run's motors and
        gains and the arm's ``model``; ``should_stop`` asked between blocks of ticks."""

    def law(
        self, model: RigidBodyModel, q_ref: np.ndarray, qd_ref: np.ndarray, dt: float,
        drive: Drive, should_stop: Callable[[], bool] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """What the compiled loop runs (:func:`torque_demand`): ``(kp, kd, feedforward,
        measured_gravity)``, the feed-forward C-ordered (T, n)."""
        ff = np.ascontiguousarray(
            self.feedforward(model, q_ref, qd_ref, dt, drive, should_stop), dtype=float
        )
        if ff.shape != q_ref.shape:
            raise ValueError(f"{self.name}: feed-forward of shape {ff.shape}, not {q_ref.shape}")
        return drive.kp, drive.kd, ff, self.measured_gravity


CONTROLLERS: dict[str, type[Controller]] = {}
"""The controllers by name (:func:`controller` registers one)."""


def controller(name: str) -> Callable[[type[Controller]], type[Controller]]:
    """Register a :class:`Controller` subclass under ``name``, one of
    :data:`~somik.config.ControllerName` (the configuration lists the choices)."""

    def register(cls: type[Controller]) -> type[Controller]:
        if name not in typing.get_args(ControllerName) or name in CONTROLLERS:
            raise ValueError(f"controller {name!r}: not in config.ControllerName, or a second one")
        cls.name = name
        CONTROLLERS[name] = cls
        return cls

    return register


def controller_for(tracking: TrackingConfig) -> Controller:
    """The controller ``tracking.controller`` names; an unknown name is a one-line
    :class:`~somik.errors.ConfigError` listing the valid ones."""
    cls = CONTROLLERS.get(tracking.controller)
    if cls is None:
        raise ConfigError(
            f"tracking.controller must be one of {', '.join(CONTROLLERS)}; "
            f"got {tracking.controller!r}"
        )
    return cls(tracking)


@controller("pd")
class PD(Controller):
    """Independent PD at each joint, voltage mode (the paper's Fig. 7):

        tau_d = Kp (q_ref - q) - Kd qd        [+ g(q)] [+ Kd qd_ref + D_m qd_ref]

    (the brackets: the options ``gravity_compensation`` and ``velocity_feedforward``, off by
    default), ``D_m = G^2 (b_m + k_t k_e / R)`` the damping the motor adds on its own. So for
    one joint of inertia ``J`` (link plus ``G^2 J_m``), without gravity, saturation and Coulomb
    friction, the closed loop is the second-order system

        J qdd + (Kd + G^2 (b_m + k_t k_e / R)) qd + Kp q = Kp q_ref,
        omega_n = sqrt(Kp / J),   zeta = (Kd + G^2 (b_m + k_t k_e / R)) / (2 sqrt(Kp J)),

    up to the zero-order hold's delay of half a control period.
    """

    @property
    def measured_gravity(self) -> bool:
        return self.tracking.gravity_compensation

    def feedforward(
        self, model: RigidBodyModel, q_ref: np.ndarray, qd_ref: np.ndarray, dt: float,
        drive: Drive, should_stop: Callable[[], bool] | None = None,
    ) -> np.ndarray:
        if not self.tracking.velocity_feedforward:
            return np.zeros(q_ref.shape)
        return (drive.kd + drive.motor_damping) * qd_ref


@controller("computed-torque")
class ComputedTorque(Controller):
    """Computed torque: the torque the model says the reference needs, plus PD on the error,

        tau_d = M(q_ref) qdd_ref + C(q_ref, qd_ref) qd_ref + g(q_ref)      (RNEA)
                + G^2 J_m qdd_ref + D_m qd_ref + G tau_c tanh(G qd_ref / omega_c)
                + Kp (q_ref - q) + Kd (qd_ref - qd),

    the arm's rigid-body inverse dynamics at the reference and what its motors' rotors and
    friction take (an exact model of the simulated arm), so that an arm on the reference stays
    on it and the PD part only corrects what is off it. ``qdd_ref`` at a tick is the change of
    ``qd_ref`` to the next tick over the control period (the acceleration the held torque must
    give over it); a corner of the reference is a one-period burst of torque, within the
    current limit like any other. The PD options ``gravity_compensation`` and
    ``velocity_feedforward`` are part of this law already and are not used.
    """

    def feedforward(
        self, model: RigidBodyModel, q_ref: np.ndarray, qd_ref: np.ndarray, dt: float,
        drive: Drive, should_stop: Callable[[], bool] | None = None,
    ) -> np.ndarray:
        qdd_ref = np.zeros(q_ref.shape)
        qdd_ref[:-1] = (qd_ref[1:] - qd_ref[:-1]) / dt
        tau = np.empty(q_ref.shape)
        for a in range(0, len(q_ref), ROWS_PER_ASK):
            stop_if_asked(should_stop, "tracking")
            b = a + ROWS_PER_ASK
            inverse_dynamics_rows(*model.arrays(), q_ref[a:b], qd_ref[a:b], qdd_ref[a:b],
                                  tau[a:b])
        m = drive.motors
        G = m["gear_ratio"]
        friction = G * m["coulomb_friction"] * np.tanh(G * qd_ref / m["coulomb_velocity"])
        return (tau + drive.armature * qdd_ref + (drive.motor_damping + drive.kd) * qd_ref
                + friction)

