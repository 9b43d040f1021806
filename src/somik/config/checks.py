"""The checks every configuration section makes of its own values, and per-joint values.

Each check raises :class:`~somik.errors.ConfigError` with a one-line message naming the field,
the bad value and what is valid. A per-joint value is a tuple holding one value for every joint
or one per joint (:func:`per_joint` broadcasts it to a chain); the gains and gear ratios may also
be :data:`DERIVED`, left to the arm.
"""

from __future__ import annotations

import math

from somik.errors import ConfigError


def finite_number(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def integer_in(name: str, value: int, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(f"{name} must be an integer in [{lo}, {hi}], got {value}")
    return value


def one_of(name: str, value: str, valid: tuple[str, ...]) -> str:
    if value not in valid:
        raise ConfigError(f"{name} must be one of {', '.join(valid)}; got {value!r}")
    return value


def check_per_joint(name: str, value: tuple[float, ...], *, positive: bool) -> None:
    if len(value) == 0:
        raise ConfigError(f"{name} needs one value for all joints or one per joint, got none")
    for v in value:
        x = finite_number(name, v)
        if positive and x <= 0:
            raise ConfigError(f"{name} values must be > 0, got {v}")
        if not positive and x < 0:
            raise ConfigError(f"{name} values must be >= 0, got {v}")


DERIVED: tuple[float, ...] = ()
"""The value of a per-joint field that the arm decides (``[]`` in TOML, ``--kp`` with no
number on the command line, "from the arm" in the GUI): the gear ratios, Kp and Kd that
:func:`somik.tracking.resolve_drive` derives from the arm's own URDF."""

PAPER_DRIVE: dict[str, tuple[float, ...]] = {
    "gear_ratio": (100.0,),
    "kp": (2000.0,),
    "kd": (20.0,),
}
"""What :data:`DERIVED` means for the bundled arm of the paper: somik's own drive for it (the
paper says only that a DC motor under a PD compensator drives each joint and names no motor,
gear or gain): maxon RE 30 motors behind 100:1 gearboxes, Kp 2000 N m/rad, Kd 20 N m s/rad."""


def is_derived(value: tuple[float, ...]) -> bool:
    """Whether a per-joint field is :data:`DERIVED` (left to the arm)."""
    return len(value) == 0


def check_derivable(name: str, value: tuple[float, ...], *, positive: bool) -> None:
    """A per-joint tuple that may also be :data:`DERIVED`."""
    if not is_derived(value):
        check_per_joint(name, value, positive=positive)


def per_joint(name: str, value: tuple[float, ...], n_joints: int) -> tuple[float, ...]:
    """Broadcast a per-joint tuple (one value, or one per joint) to ``n_joints`` values."""
    if len(value) == 1:
        return tuple(float(value[0]) for _ in range(n_joints))
    if len(value) == n_joints:
        return tuple(float(v) for v in value)
    raise ConfigError(
        f"{name} needs 1 value or {n_joints} (one per joint), got {len(value)}: {value}"
    )
