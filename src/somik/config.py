"""The one somik configuration: frozen dataclasses, read from and written to TOML.

The CLI (through tyro) and the GUI both read and write this configuration. Every section checks
its own values in ``__post_init__``, so an invalid configuration cannot exist: constructing one
raises :class:`~somik.errors.ConfigError` with a one-line message naming the field, the bad value
and what is valid. Per-joint values (gains, motor constants) are tuples holding either one value
for every joint or one value per joint; their length is checked against the chain where they are
used (:func:`per_joint`). The gains and the gear ratios may also be left to the arm
(:data:`DERIVED`, an empty array): the paper's for the bundled arm, derived from the URDF's
inertials and limits for any other (:func:`somik.tracking.resolve_drive`).

TOML layout (every key optional; a missing key takes its default, an unknown key is an error that
names it and lists the valid keys)::

    [robot]      urdf, name, tool_frame, package_path
    [path]       start, end, phi_start_deg, phi_end_deg, rpy_start_deg, rpy_end_deg
    [learning]   rows, cols, iterations, seed, sampling, cycle_samples, distance,
                 neighbourhood, neighbourhood_n, realisation, damping, orient,
                 orientation_weight_m_per_rad
    [[learning.schedule]]  until, radius, alpha   (one table per phase)
    [readout]    method, samples, refine_steps, refine_damping, reach_tolerance_m
    [tracking]   controller, duration_s, rate_hz, substeps, settle_s, settle_tolerance_m, kp, kd,
                 bandwidth_hz, damping_ratio, profile, ramp_fraction, waypoint_timing,
                 gravity_compensation, velocity_feedforward, rate_gain_margin
    [motors]     gear_ratio, torque_constant, back_emf_constant, resistance, rotor_inertia,
                 viscous_friction, coulomb_friction, coulomb_velocity, supply_voltage
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import math
import os
import re
import secrets
import stat
import sys
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from somik.errors import ConfigError, ScheduleError, SomikError

MAX_NEURONS = 10_000
"""Largest lattice (rows x cols) accepted: 10^4 neurons keeps one learning step well under a
millisecond and the streamed scene under a megabyte on a classroom laptop."""

MAX_ITERATIONS = 10_000_000
"""Largest number of learning iterations accepted (about a minute of the fast path)."""

MAX_COORDINATE_M = 1_000.0
"""Largest |x|, |y|, |z| of a path point accepted, m (any arm is far smaller; beyond this the
squared distances of the learning step lose all precision)."""

MAX_CONFIG_BYTES = 1_000_000
"""Largest TOML file read (configs are a few kilobytes; this bounds uploads)."""

MAX_TOML_DEPTH = 64
"""Deepest nesting of arrays and inline tables read from a TOML file (a somik config uses 2)."""

MAX_NAME_BYTES = 255
"""Longest file or folder name accepted, bytes (the limit of Linux and macOS file systems)."""

MAX_PATH_BYTES = 4096
"""Longest path accepted, bytes (Linux's PATH_MAX)."""

MAX_RADIUS = 10_000.0
"""Largest neighbourhood size N(t) accepted in a schedule, lattice units: wider than any
lattice allowed (at most 10^4 neurons in a row), so a larger N would move the same neurons."""


Sampling = Literal["random", "cycle", "sweep"]
"""How each learning iteration picks its path point (``learning.sampling``)."""

NeighbourhoodReading = Literal["width", "radius", "area", "scaled"]
"""What the schedule's N(t) measures on the lattice (``learning.neighbourhood_n``)."""

Orient = Literal["auto", "none"]
"""Whether the tool's orientation is learned (``learning.orient``)."""

InitialAngles = Literal["auto", "uniform", "middle"]
"""``learning.initial_angles``' choices."""

LatticeDistance = Literal["chebyshev", "euclidean"]
"""The lattice distance of the neighbourhood (``learning.distance``)."""

RegionShape = Literal["hard", "gaussian"]
"""The neighbourhood's shape (``learning.neighbourhood``)."""

Realisation = Literal["exact", "dls"]
"""How eq. (4) becomes a joint step (``learning.realisation``)."""

BOOL_CHOICES: dict[object, dict[bool, str]] = {Orient: {True: "auto", False: "none"}}
"""Choices that were once true/false: what an old configuration's boolean means
(``orient = true`` is the default, ``false`` is none)."""

READOUT_METHODS: tuple[str, ...] = ("waypoints", "lookup", "refined")
"""The readout names (``readout.method``'s choices), in the order they are listed: the
registry :data:`somik.readout_methods.READOUTS` holds one function for each (a test checks the
two against each other)."""

ReadoutMethod = Literal[READOUT_METHODS]  # type: ignore[valid-type]
"""The readout names (``readout.method``)."""

WaypointTiming = Literal["sequence", "s"]
"""When the tracking reference reaches each trajectory sample (``tracking.waypoint_timing``)."""

ControllerName = Literal["pd", "computed-torque"]
"""The tracking controllers (``tracking.controller``): the registry
:data:`somik.tracking.controllers.CONTROLLERS` implements each."""


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _int(name: str, value: int, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(f"{name} must be an integer in [{lo}, {hi}], got {value}")
    return value


def _choice(name: str, value: str, valid: tuple[str, ...]) -> str:
    if value not in valid:
        raise ConfigError(f"{name} must be one of {', '.join(valid)}; got {value!r}")
    return value


def _per_joint_tuple(name: str, value: tuple[float, ...], *, positive: bool) -> None:
    if len(value) == 0:
        raise ConfigError(f"{name} needs one value for all joints or one per joint, got none")
    for v in value:
        x = _finite(name, v)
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
"""What :data:`DERIVED` means for the bundled arm of the paper: its RE 30 motors' 100:1
gearboxes and the gains of the paper's Fig. 7 experiment (Kp 2000 N m/rad, Kd 20 N m s/rad)."""


def is_derived(value: tuple[float, ...]) -> bool:
    """Whether a per-joint field is :data:`DERIVED` (left to the arm)."""
    return len(value) == 0


def _derivable_tuple(name: str, value: tuple[float, ...], *, positive: bool) -> None:
    """A per-joint tuple that may also be :data:`DERIVED`."""
    if not is_derived(value):
        _per_joint_tuple(name, value, positive=positive)


def per_joint(name: str, value: tuple[float, ...], n_joints: int) -> tuple[float, ...]:
    """Broadcast a per-joint tuple (one value, or one per joint) to ``n_joints`` values."""
    if len(value) == 1:
        return tuple(float(value[0]) for _ in range(n_joints))
    if len(value) == n_joints:
        return tuple(float(v) for v in value)
    raise ConfigError(
        f"{name} needs 1 value or {n_joints} (one per joint), got {len(value)}: {value}"
    )


@dataclass(frozen=True)
class RobotConfig:
    """Which arm to use."""

    urdf: str = ""
    """URDF file of a serial-chain arm; empty for the bundled arm of the paper (or the arm
    that name gives)."""
    name: str = ""
    """A published arm by name instead of a URDF file: panda, ur5, kinova, xarm7, so100, so101
    or z1 (needs pip install 'somik[robots]'); its tool frame is chosen unless tool_frame is
    given."""
    tool_frame: str = "tool_tip"
    """Link (frame) at the end of the chain whose origin is the tool point; if the URDF has no
    such link and this is the default, the chain's last link is used."""
    package_path: tuple[str, ...] = ()
    """Folders searched for the ROS packages the URDF's package:// mesh names point into
    (after the folders above the URDF, before ROS_PACKAGE_PATH)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "package_path", tuple(str(p) for p in self.package_path))


@dataclass(frozen=True)
class PathConfig:
    """The PTP path: a straight line from start to end at constant speed (world frame, metres)."""

    start: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Start point P_s (x, y, z) in metres. The paper's (x, z) = (0.0, 1.0), 0.03 m out of reach."""
    end: tuple[float, float, float] = (0.485, 0.0, 0.321)
    """Final point P_f (x, y, z) in metres (the paper's (0.485, 0.321))."""
    phi_start_deg: float = 0.0
    """Principal axis (shoulder+elbow+wrist) at the start, degrees from vertical. The paper does
    not give it; 0 (gripper pointing straight up, the arm's zero pose) is somik's choice."""
    phi_end_deg: float = 135.0
    """Principal axis at the end, degrees (the paper's phi_f = 135)."""
    rpy_start_deg: tuple[float, float, float] | None = None
    """Tool orientation at the start as roll, pitch, yaw in degrees: URDF's fixed-axis angles of
    the tool frame in the world frame (turn by roll about x, then pitch about y, then yaw about
    z). Along the path the orientation turns at constant speed about one axis (slerp) to the
    end's. Given, the arm learns its tool's position and orientation (an arm of fewer than 6
    joints reaches what it can; the rest is reported). Not given: the paper's arm follows phi,
    any other arm of 6 or more joints keeps the orientation its tool has when it reaches the
    start from its home pose."""
    rpy_end_deg: tuple[float, float, float] | None = None
    """Tool orientation at the end, roll, pitch, yaw in degrees (as rpy_start_deg); one of the
    two given alone sets both."""

    def __post_init__(self) -> None:
        for name in ("start", "end"):
            value = getattr(self, name)
            if len(value) != 3:
                raise ConfigError(f"path.{name} must be 3 numbers (x, y, z) in m, got {value!r}")
            object.__setattr__(
                self, name, tuple(_finite(f"path.{name}", v) for v in value)
            )
            if max(abs(v) for v in getattr(self, name)) > MAX_COORDINATE_M:
                raise ConfigError(
                    f"path.{name} coordinates must be within +-{MAX_COORDINATE_M:g} m, "
                    f"got {getattr(self, name)}"
                )
        for name in ("phi_start_deg", "phi_end_deg"):
            object.__setattr__(self, name, _finite(f"path.{name}", getattr(self, name)))
            if abs(getattr(self, name)) > 3600.0:
                raise ConfigError(
                    f"path.{name} must be within +-3600 deg (ten turns), got {getattr(self, name)}"
                )
        if math.dist(self.start, self.end) < 1e-6:
            raise ConfigError(
                f"path.start and path.end must differ (by at least 1 um), both are {self.start}"
            )
        for name in ("rpy_start_deg", "rpy_end_deg"):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, str) or not hasattr(value, "__len__") or len(value) != 3:
                raise ConfigError(
                    f"path.{name} must be 3 numbers (roll, pitch, yaw) in degrees, got {value!r}"
                )
            angles = tuple(_finite(f"path.{name}", v) for v in value)
            if max(abs(v) for v in angles) > 3600.0:
                raise ConfigError(
                    f"path.{name} angles must be within +-3600 deg (ten turns), got {angles}"
                )
            object.__setattr__(self, name, angles)
        if self.rpy_start_deg is None:  # one end given alone: the orientation stays
            object.__setattr__(self, "rpy_start_deg", self.rpy_end_deg)
        if self.rpy_end_deg is None:
            object.__setattr__(self, "rpy_end_deg", self.rpy_start_deg)

    @property
    def has_orientation(self) -> bool:
        """Whether the path gives the tool an orientation (rpy_start_deg / rpy_end_deg)."""
        return self.rpy_start_deg is not None


@dataclass(frozen=True)
class Phase:
    """One row of the learning schedule (Table 1 of the paper)."""

    until: int
    """Iteration (exclusive) at which this phase ends; the last phase extends to the end."""
    radius: float
    """Neighbourhood size N(t) in lattice units (0 = the best-matching unit only); by default
    the width of the square region around the best-matching unit (LearningConfig.neighbourhood_n
    says what it measures)."""
    alpha: float
    """Learning rate alpha(t) in (0, 1]."""

    def __post_init__(self) -> None:
        if isinstance(self.until, bool) or not isinstance(self.until, int):
            if isinstance(self.until, float) and self.until.is_integer():
                object.__setattr__(self, "until", int(self.until))
            else:
                raise ScheduleError(f"schedule until must be a whole iteration, got {self.until!r}")
        if not 0 < self.until <= MAX_ITERATIONS:
            raise ScheduleError(
                f"schedule until must be in [1, {MAX_ITERATIONS}] (an iteration), got {self.until}"
            )
        radius = _finite("schedule radius N", self.radius)
        if not 0 <= radius <= MAX_RADIUS:
            raise ScheduleError(
                f"schedule radius N must be in [0, {MAX_RADIUS:g}] (lattice units), got "
                f"{self.radius}"
            )
        alpha = _finite("schedule alpha", self.alpha)
        if not 0.0 < alpha <= 1.0:
            raise ScheduleError(f"schedule alpha must be in (0, 1], got {self.alpha}")
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "alpha", alpha)


TABLE_1: tuple[Phase, ...] = (
    Phase(100, 20, 0.35),
    Phase(500, 16, 0.25),
    Phase(1_000, 11, 0.20),
    Phase(2_000, 7, 0.15),
    Phase(5_000, 3, 0.10),
    Phase(10_000, 0, 0.10),
    Phase(20_000, 0, 0.05),
)
"""Table 1 of the paper, row by row: (until iteration, N_j(t), alpha(t))."""


def check_schedule(phases: tuple[Phase, ...]) -> tuple[Phase, ...]:
    """Validate a schedule: at least one phase, ``until`` strictly increasing."""
    if len(phases) == 0:
        raise ScheduleError("the schedule needs at least one phase (until, N, alpha)")
    for i in range(1, len(phases)):
        if phases[i].until <= phases[i - 1].until:
            raise ScheduleError(
                f"schedule rows must have increasing until: row {i + 1} has until="
                f"{phases[i].until} after {phases[i - 1].until}"
            )
    return phases


@dataclass(frozen=True)
class LearningConfig:
    """The self-organising map and its schedule."""

    rows: int = 10
    """Lattice rows (the paper: 10)."""
    cols: int = 10
    """Lattice columns (the paper: 10)."""
    iterations: int = 20_000
    """Total learning iterations (the paper: 2x10^4)."""
    seed: int = 0
    """Seed of the random initial angles and of the path samples drawn."""
    schedule: tuple[Phase, ...] = TABLE_1
    """Phases (until, N, alpha); default Table 1 of the paper."""
    sampling: Sampling = "random"
    """How each iteration picks its path point. random: s drawn uniformly (the path is
    approached from every direction; the paper's suitable learning). cycle: cycle_samples evenly
    spaced samples presented from the start to the end, again and again (one direction only:
    the unsuitable preset). sweep: one pass from the start to the end over the whole run."""
    cycle_samples: int = 100
    """Number of evenly spaced path samples per pass when sampling = cycle."""
    distance: LatticeDistance = "chebyshev"
    """Lattice distance of the neighbourhood N(t) (paper: a square region, Chebyshev)."""
    neighbourhood: RegionShape = "hard"
    """Hard (every neuron in the region N(t) moves by alpha, the paper) or Gaussian (standard
    deviation the region's half-width, as neighbourhood_n reads N(t))."""
    neighbourhood_n: NeighbourhoodReading = "width"
    """What Table 1's N(t) measures on the lattice. width (default): the side of the square
    region around the best-matching unit, so neurons within lattice distance N/2 move; on the
    paper's 10 x 10 lattice each of Table 1's rows 20, 16, 11, 7, 3, 0 then moves a different
    region, and it is the reading that reproduces the paper's evenly covered trajectory (10 %
    dead units, 91.5 % of the waypoint neurons within 1 cm of the path, medians of seeds 0-9).
    radius: neurons within distance N move (rows 20, 16 and 11 all move the whole 10 x 10
    lattice; 34 % dead units, 73 % within 1 cm). area: the region holds N neurons (a square of
    side sqrt(N)). scaled: a width on the paper's 10 x 10 lattice, scaled to this lattice's
    size. docs/algorithm.md has the measured table of every reading."""
    realisation: Realisation = "exact"
    """How eq. (4) (move the wrist by alpha (X - W)) becomes a joint step. exact (default, the
    paper's arm: two wrist-positioning joints): the wrist goes exactly to W + alpha (X - W) by
    the closed-form two-link IK on the neuron's elbow branch (else the other; else dls), so no
    neuron stalls in a joint-limit corner where the linearised step points outside the limits.
    dls: one damped least-squares step of the wrist Jacobian, clipped (always so for other
    planar chains). See docs/algorithm.md."""
    damping: float = 0.05
    """Damping (m) of the least-squares step that realises eq. (4) in joint space (dls)."""
    orient: Orient = "auto"
    """Whether the tool's orientation is learned. auto (default): any arm whose path gives
    rpy_start_deg/rpy_end_deg learns its tool's position and that orientation; otherwise the
    paper's arm turns its wrist toward the principal axis (eq. (10)) and any other arm of 6 or
    more joints learns the orientation its tool has when it reaches the start from the home
    pose, kept along the path. none: position only (the paper's arm without eq. (10)). Old
    files' true means auto, false none."""
    initial_angles: InitialAngles = "auto"
    """Where the neurons' angles start. uniform: eq. (6), each angle drawn uniformly in
    [-180, 180) deg within its joint's limits (the paper). middle: drawn uniformly in the
    middle quarter of that range. auto (default): uniform, except for an arm that learns its
    tool's orientation, which starts in the middle (from uniform starts a third of panda's
    neurons end against a joint limit, off the path, half of them dead; docs/algorithm.md)."""
    orientation_weight_m_per_rad: float = 0.1
    """How much an orientation error counts against a position error where both are learned,
    m per rad: a neuron's distance to a path sample is sqrt(|position error|^2 + (w angle)^2).
    0.1 m/rad (the default) is a hand's size: turning a gripper 10 cm long by an angle moves its
    fingertips by about 0.1 m times the angle, so 1 deg counts as 1.7 mm."""

    def __post_init__(self) -> None:
        _int("learning.rows", self.rows, 1, MAX_NEURONS)
        _int("learning.cols", self.cols, 1, MAX_NEURONS)
        if self.rows * self.cols > MAX_NEURONS:
            raise ConfigError(
                f"learning lattice {self.rows}x{self.cols} has {self.rows * self.cols} neurons; "
                f"at most {MAX_NEURONS} are allowed"
            )
        _int("learning.iterations", self.iterations, 1, MAX_ITERATIONS)
        _int("learning.seed", self.seed, 0, 2**63 - 1)
        _choice("learning.sampling", self.sampling, typing.get_args(Sampling))
        _int("learning.cycle_samples", self.cycle_samples, 2, 1_000_000)
        _choice("learning.distance", self.distance, typing.get_args(LatticeDistance))
        _choice("learning.neighbourhood", self.neighbourhood, typing.get_args(RegionShape))
        _choice("learning.initial_angles", self.initial_angles, typing.get_args(InitialAngles))
        _choice(
            "learning.neighbourhood_n", self.neighbourhood_n, typing.get_args(NeighbourhoodReading)
        )
        _choice("learning.realisation", self.realisation, typing.get_args(Realisation))
        if isinstance(self.orient, bool):
            object.__setattr__(self, "orient", BOOL_CHOICES[Orient][self.orient])
        _choice("learning.orient", self.orient, typing.get_args(Orient))
        weight = _finite("learning.orientation_weight_m_per_rad", self.orientation_weight_m_per_rad)
        if not 1e-6 <= weight <= 100.0:
            raise ConfigError(
                "learning.orientation_weight_m_per_rad must be in [1e-06, 100] m/rad, got "
                f"{self.orientation_weight_m_per_rad}"
            )
        object.__setattr__(self, "orientation_weight_m_per_rad", weight)
        if _finite("learning.damping", self.damping) < 1e-6:
            raise ConfigError(
                f"learning.damping must be >= 1e-6 m (the least-squares step needs it), "
                f"got {self.damping}"
            )
        object.__setattr__(self, "schedule", check_schedule(tuple(self.schedule)))


@dataclass(frozen=True)
class ReadoutConfig:
    """How a trained lattice becomes a joint trajectory."""

    method: ReadoutMethod = "refined"
    """How the lattice becomes a trajectory: one of the readouts of the registry
    (somik.readout_methods; refined by default). --readout's help and the GUI's Readout hint
    say what each does, in its own docstring's words."""
    samples: int = 100
    """K, the number of evenly spaced path samples of lookup and refined."""
    refine_steps: int = 30
    """Damped least-squares iterations per sample of the refined readout."""
    refine_damping: float = 1e-3
    """Damping of the refined readout's least-squares steps."""
    reach_tolerance_m: float = 1e-4
    """A sample whose refined tip stays farther than this from the path point counts as
    unreachable (general chains; the paper's planar arm decides by its closed form)."""

    def __post_init__(self) -> None:
        _choice("readout.method", self.method, READOUT_METHODS)
        _int("readout.samples", self.samples, 2, 100_000)
        _int("readout.refine_steps", self.refine_steps, 0, 10_000)
        if _finite("readout.refine_damping", self.refine_damping) <= 0:
            raise ConfigError(f"readout.refine_damping must be > 0, got {self.refine_damping}")
        if _finite("readout.reach_tolerance_m", self.reach_tolerance_m) <= 0:
            raise ConfigError(
                f"readout.reach_tolerance_m must be > 0 m, got {self.reach_tolerance_m}"
            )


@dataclass(frozen=True)
class TrackingConfig:
    """The tracking experiment: the arm's motors follow the learned trajectory under a
    controller (the paper's Fig. 7 uses PD)."""

    controller: ControllerName = "pd"
    """How each joint's motor is commanded. pd (the paper's): every joint on its own, the
    torque is Kp times the angle error less Kd times the joint's speed, so the arm lags behind a
    moving reference and gravity pulls it off a still one (unless gravity_compensation).
    computed-torque: the arm's model works out the torque the reference needs at every instant
    (its inertia, the coupling of the joints, gravity, the motors' friction) and sends that, with
    the same PD on the error on top to correct what is off; on an exact model the arm stays on a
    smooth reference, and only the motors' limits and a jerky reference leave an error. Both
    drive the same motors with the same current limits."""
    duration_s: float = 2.0
    """Time to travel the path from start to end, seconds."""
    rate_hz: float = 1000.0
    """Control rate, Hz (the controller runs once per period)."""
    substeps: int = 1
    """Integrator (RK4) substeps per control period. One is enough for the default motors: on
    the default scenario 16 substeps change q by under 2e-5 rad (0.001 deg)."""
    settle_s: float = 0.5
    """Time simulated after the reference stops, to measure overshoot and settling."""
    settle_tolerance_m: float = 1e-3
    """Settling band: the tool tip stays within this distance of where it comes to rest, m."""
    kp: tuple[float, ...] = DERIVED
    """Proportional gain per joint, N m/rad at the joint (one value for all, or one per joint;
    none: from the arm). From the arm: the paper's 2000 for the bundled arm (with kd and its
    motors, natural frequencies of 14-37 Hz and damping ratios of 0.67-1.8 along the path:
    good, not perfect, tracking of the refined readout, about 1 deg RMS, and a visible lag and
    blur on a jerky one); for any other arm J w^2, with J the joint's largest effective inertia
    along the reference (rotor included) and w = 2 pi bandwidth_hz."""
    kd: tuple[float, ...] = DERIVED
    """Derivative gain per joint, N m s/rad at the joint (one value for all, or one per joint;
    none: from the arm); the motor's back-EMF adds its own damping (see somik.tracking). From
    the arm: the paper's 20 for the bundled arm; for any other arm the damping that, with the
    motor's, gives damping_ratio: 2 damping_ratio sqrt(Kp J) less the motor's (at least 0)."""
    bandwidth_hz: float = 15.0
    """Natural frequency of each joint's PD loop, Hz, when kp is from the arm (not the bundled
    arm, whose gains are the paper's)."""
    damping_ratio: float = 1.0
    """Damping ratio of each joint's PD loop (motor damping included) when kd is from the arm
    (not the bundled arm)."""
    profile: Literal["constant", "trapezoidal", "quintic"] = "constant"
    """Timing along the path: constant tip speed (the paper's PTP) or a smooth start and stop."""
    ramp_fraction: float = 0.25
    """Trapezoidal profile: fraction of the duration spent accelerating (and again braking)."""
    gravity_compensation: bool = False
    """Add the model's gravity torque at the measured angles to the PD command (pd only:
    computed-torque has the gravity of the reference in its law)."""
    waypoint_timing: WaypointTiming = "sequence"
    """When the reference reaches each trajectory sample. sequence: sample k of K at the k-th of
    K - 1 equal steps of the timing profile (equal time per waypoint with the constant profile),
    as the paper feeds its sorted circle points to the PD loop, so a dense part of the waypoints
    makes the arm crawl and a sparse part makes it jump. s: at the sample's own path parameter
    s, straight lines in joint space between (a gap becomes a smooth ramp). The same for the
    lookup and refined readouts, whose samples are evenly spaced in s."""
    velocity_feedforward: bool = False
    """Feed the reference velocity forward: D on the velocity error, plus the torque that the
    back-EMF and viscous friction take at the reference velocity (no lag on a ramp). pd only:
    computed-torque feeds these forward always."""
    rate_gain_margin: float = 1.5
    """A control rate is accepted when each joint's sampled PD loop stays stable with its gains
    this many times higher (the margin the voltage saturation and the coupling of the joints use
    up: with the defaults the simulated arm chatters below about 1.25). 1 = bare stability."""

    def __post_init__(self) -> None:
        if not 1.0 <= _finite("tracking.rate_gain_margin", self.rate_gain_margin) <= 100.0:
            raise ConfigError(
                f"tracking.rate_gain_margin must be in [1, 100], got {self.rate_gain_margin}"
            )
        if _finite("tracking.duration_s", self.duration_s) <= 0:
            raise ConfigError(f"tracking.duration_s must be > 0 s, got {self.duration_s}")
        if _finite("tracking.duration_s", self.duration_s) > 600:
            raise ConfigError(f"tracking.duration_s must be <= 600 s, got {self.duration_s}")
        rate = _finite("tracking.rate_hz", self.rate_hz)
        if not 50.0 <= rate <= 100_000.0:
            raise ConfigError(f"tracking.rate_hz must be in [50, 100000] Hz, got {self.rate_hz}")
        _int("tracking.substeps", self.substeps, 1, 1000)
        if not 0 <= _finite("tracking.settle_s", self.settle_s) <= 60:
            raise ConfigError(f"tracking.settle_s must be in [0, 60] s, got {self.settle_s}")
        if _finite("tracking.settle_tolerance_m", self.settle_tolerance_m) <= 0:
            raise ConfigError(
                f"tracking.settle_tolerance_m must be > 0 m, got {self.settle_tolerance_m}"
            )
        if not 0 < _finite("tracking.ramp_fraction", self.ramp_fraction) <= 0.5:
            raise ConfigError(
                f"tracking.ramp_fraction must be in (0, 0.5], got {self.ramp_fraction}"
            )
        _derivable_tuple("tracking.kp", self.kp, positive=False)
        _derivable_tuple("tracking.kd", self.kd, positive=False)
        if not 0.01 <= _finite("tracking.bandwidth_hz", self.bandwidth_hz) <= 1000.0:
            raise ConfigError(
                f"tracking.bandwidth_hz must be in [0.01, 1000] Hz, got {self.bandwidth_hz}"
            )
        if not 0.05 <= _finite("tracking.damping_ratio", self.damping_ratio) <= 10.0:
            raise ConfigError(
                f"tracking.damping_ratio must be in [0.05, 10], got {self.damping_ratio}"
            )
        _choice("tracking.controller", self.controller, typing.get_args(ControllerName))
        _choice("tracking.profile", self.profile, ("constant", "trapezoidal", "quintic"))
        _choice("tracking.waypoint_timing", self.waypoint_timing, typing.get_args(WaypointTiming))


@dataclass(frozen=True)
class MotorConfig:
    """A DC motor with gearbox at each joint (one value for all joints, or one per joint).

    Defaults: maxon RE 30, 60 W, graphite brushes, 24 V winding (order no. 310007; maxon catalogue
    data: terminal resistance 0.611 ohm, torque constant 25.9 mN m/A, speed constant 369 rpm/V,
    rotor inertia 33.3 g cm^2, no-load 8810 rpm at 88 mA, mechanical time constant 3.05 ms),
    behind an ideal (lossless, backlash-free) planetary gearbox whose ratio is the arm's: for the
    bundled arm 100:1, 5.2 N m continuous and 9.3 rad/s no-load at the joint, the size of drive
    for the paper's 1 m, 2 kg arm; for another arm the ratio that makes the no-load speed its
    URDF's velocity limit. The current is limited so that the torque stays within the URDF's
    effort limit.
    """

    gear_ratio: tuple[float, ...] = DERIVED
    """Gear ratio G (motor turns per joint turn; none: from the arm). From the arm: 100 for the
    bundled arm; for any other arm the ratio whose no-load speed at the joint, supply voltage
    over (k_e G), is the joint's URDF velocity limit (100 where the URDF gives none)."""
    torque_constant: tuple[float, ...] = (0.0259,)
    """Motor torque constant k_t, N m/A."""
    back_emf_constant: tuple[float, ...] = (0.0259,)
    """Back-EMF constant k_e, V s/rad (equal to k_t in SI units; 1/k_e = 369 rpm/V)."""
    resistance: tuple[float, ...] = (0.611,)
    """Winding (terminal) resistance R, ohm."""
    rotor_inertia: tuple[float, ...] = (3.33e-6,)
    """Rotor inertia J_m, kg m^2 (reflected to the joint as G^2 J_m)."""
    viscous_friction: tuple[float, ...] = (2.5e-6,)
    """Viscous friction at the motor shaft, N m s/rad (reflected as G^2 b_m). Default: the
    no-load friction (88 mA x k_t = 2.3 mN m at 922 rad/s) taken as viscous."""
    coulomb_friction: tuple[float, ...] = (0.0,)
    """Coulomb friction at the motor shaft, N m (0 = off; reflected as G tau_c)."""
    coulomb_velocity: tuple[float, ...] = (1.0,)
    """Motor-shaft speed, rad/s, over which the Coulomb friction builds up (it is smoothed as
    tau_c tanh(omega / coulomb_velocity), so that the integrator stays well behaved)."""
    supply_voltage: tuple[float, ...] = (24.0,)
    """Supply voltage limit, V (the command saturates at +-this)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            positive = f.name not in ("viscous_friction", "coulomb_friction")
            check = _derivable_tuple if f.name == "gear_ratio" else _per_joint_tuple
            check(f"motors.{f.name}", getattr(self, f.name), positive=positive)


@dataclass(frozen=True)
class SomikConfig:
    """The whole set-up: arm, path, lattice and schedule, readout, tracking and motors."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    path: PathConfig = field(default_factory=PathConfig)
    learning: LearningConfig = field(default_factory=LearningConfig)
    readout: ReadoutConfig = field(default_factory=ReadoutConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    motors: MotorConfig = field(default_factory=MotorConfig)



def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system tells it, else every
    core of the machine)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class ServeConfig:
    """Where ``somik serve`` listens and how many processes run its tabs (the command line's
    options; not part of the TOML configuration).

    A server of several worker processes listens on ``host``:``port`` itself and hands each
    connection to the worker with the fewest open connections; each worker is a whole somik
    server of its own on 127.0.0.1, so a tab stays on its worker for its life.
    """

    host: str = "127.0.0.1"
    """Address to listen on (127.0.0.1: this machine only)."""
    port: int = 8080
    """TCP port (0: any free one, printed)."""
    workers: int | None = None
    """Worker processes running the tabs' sessions (None: one per core this process may use;
    1: the sessions run in the listening process itself, no other process). More than the
    cores is allowed, up to four per core (they share the cores, so no faster)."""

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"--port must be in [0, 65535], got {self.port}")
        if self.workers is not None:
            most = 4 * usable_cores()
            if isinstance(self.workers, bool) or not 1 <= self.workers <= most:
                raise ConfigError(
                    f"--workers must be in [1, {most}] (four per core this process may use), "
                    f"got {self.workers}"
                )

    @property
    def worker_count(self) -> int:
        """The worker processes started (``workers``, or one per usable core)."""
        return self.workers if self.workers is not None else usable_cores()

# --------------------------------------------------------------------------------------------
# TOML reading and writing


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " or ".join(repr(a) for a in typing.get_args(tp))
    if origin is tuple:
        return "an array"
    return getattr(tp, "__name__", str(tp))


def _coerce(where: str, tp: Any, value: Any) -> Any:
    """Turn a TOML value into the field type ``tp`` (shape only; values are checked later)."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a table, got {value!r}")
        return _from_dict(tp, value, where)
    if origin is Literal:
        if isinstance(value, bool) and tp in BOOL_CHOICES:
            value = BOOL_CHOICES[tp][value]  # an old file's true/false
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where} must be {_type_name(tp)}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            if len(args) == 2 and args[1] is Ellipsis and isinstance(value, int | float):
                value = [value]  # a single number for every joint
            else:
                raise ConfigError(f"{where} must be an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{where}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where} must have {len(args)} values, got {len(value)}")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_coerce(f"{where}[{i}]", a, v) for i, (a, v) in pairs)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    if isinstance(tp, types.UnionType):
        kinds = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(kinds) == 1:  # X | None: TOML has no null, a missing key is the None
            return _coerce(where, kinds[0], value)
        raise ConfigError(f"{where}: unsupported field type {tp}")  # not used by any section
    return value


def _from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} in "
            f"[{where or 'top level'}]; valid keys: {', '.join(names)}"
        )
    kwargs = {
        k: _coerce(f"{where}.{k}" if where else k, hints[k], v) for k, v in data.items()
    }
    required = [f.name for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    missing = [name for name in required if name not in data]
    if missing:  # Phase rows have no defaults
        raise ConfigError(
            f"missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)} in [{where}]; "
            f"each needs {', '.join(required)}"
        )
    return cls(**kwargs)


def config_from_dict(data: dict[str, Any]) -> SomikConfig:
    """Build a :class:`SomikConfig` from nested dicts (missing keys take their defaults)."""
    return _from_dict(SomikConfig, data, "")


def toml_depth(text: str) -> int:
    """How deep ``text`` nests arrays and inline tables (brackets outside strings and comments),
    found by one pass without recursion. Python's TOML reader recurses once per level, so a text
    nested some 500 deep exhausts its stack: :func:`parse_toml` asks this first."""
    depth = deepest = 0
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "#":
            newline = text.find("\n", i)
            i = n if newline < 0 else newline
            continue
        if c in "\"'":
            quote = c * 3 if text.startswith(c * 3, i) else c
            i += len(quote)
            while i < n and not text.startswith(quote, i):
                if len(quote) == 1 and text[i] == "\n":
                    break  # an unterminated string: the reader names it
                i += 2 if c == '"' and text[i] == "\\" else 1
            i += len(quote)
            continue
        if c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return deepest


def parse_toml(text: str, what: str, error: type[SomikError] = ConfigError) -> dict[str, Any]:
    """Parse TOML ``text`` (the contents of ``what``, for the messages) into nested dicts; a text
    nested deeper than :data:`MAX_TOML_DEPTH` or not valid TOML is a one-line ``error``."""
    depth = toml_depth(text)
    if depth > MAX_TOML_DEPTH:
        raise error(
            f"{what} nests arrays or tables {depth} levels deep; at most {MAX_TOML_DEPTH} are read"
        )
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise error(f"{what} is not valid TOML: {reason}") from None
    except RecursionError:  # only if the depth check above was fooled
        raise error(f"{what} nests arrays or tables too deep to be read") from None


def loads_config(text: str) -> SomikConfig:
    """Parse TOML text into a :class:`SomikConfig`; raise :class:`ConfigError` if invalid."""
    return config_from_dict(parse_toml(text, "the config"))


def check_path_name(
    path: str | os.PathLike[str], what: str, error: type[SomikError] = ConfigError
) -> Path:
    """``path`` as a :class:`Path` once it is a name the system can open: no NUL character, no
    part longer than :data:`MAX_NAME_BYTES` bytes, at most :data:`MAX_PATH_BYTES` bytes in all
    (each failure a one-line ``error`` naming ``what`` it was)."""
    text = os.fspath(path)
    if "\0" in text:
        raise error(f"{what} path {text!r} contains a NUL character; give a file name")
    try:
        raw = os.fsencode(text)
        longest = max((len(os.fsencode(part)) for part in Path(text).parts), default=0)
    except UnicodeEncodeError:
        raise error(f"{what} path {text!r} cannot be encoded as a file name") from None
    if len(raw) > MAX_PATH_BYTES:
        raise error(f"{what} path is {len(raw)} bytes long; at most {MAX_PATH_BYTES}: {text}")
    if longest > MAX_NAME_BYTES:
        raise error(
            f"{what} path {text} has a name of {longest} bytes; a file or folder name can have "
            f"at most {MAX_NAME_BYTES}"
        )
    return Path(text)


def read_user_file(
    path: str | os.PathLike[str],
    *,
    what: str,
    kind: str,
    limit: int,
    error: type[SomikError] = ConfigError,
) -> bytes:
    """Read a file a user named (config, URDF, trajectory) with the checks every such read needs:
    no NUL in the name, a regular file (a device or FIFO such as /dev/zero would be read without
    end), at most ``limit`` bytes. Each failure is a one-line ``error`` naming ``what`` it was.

    Args:
        what: what the file is, for the messages ("config", "URDF", "trajectory").
        kind: what a valid one is, for a directory given instead ("a TOML file").
    """
    p = check_path_name(path, what, error)
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise error(f"{what} file {p} does not exist") from None
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror}") from None
    if p.is_dir():
        raise error(f"{what} {p} is a directory, not {kind}")
    if not p.is_file():
        raise error(f"{what} {p} is not a regular file")
    if size > limit:
        raise error(f"{what} {p} is {size} bytes; at most {limit} are read")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror}") from None


def decode_text(raw: bytes, what: str, error: type[SomikError] = ConfigError) -> str:
    """``raw`` decoded as UTF-8 text; a leading byte-order mark (as some Windows editors and
    spreadsheets write) is dropped. Bytes that are not UTF-8 are a one-line ``error``."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{what} is not UTF-8 text (byte {exc.start} is not)") from None


def load_config(path: str | os.PathLike[str]) -> SomikConfig:
    """Read a TOML config file (at most :data:`MAX_CONFIG_BYTES`)."""
    raw = read_user_file(path, what="config", kind="a TOML file", limit=MAX_CONFIG_BYTES)
    what = f"config {Path(path)}"
    return config_from_dict(parse_toml(decode_text(raw, what), what))


def _toml_string(value: str, where: str) -> str:
    """``value`` as a TOML basic string: quote, backslash and every control character escaped
    (TOML allows none of them raw), so that :func:`loads_config` reads back the same text."""
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise ConfigError(
            f"{where} {value!r} holds bytes that are not UTF-8 (a file name in another "
            "encoding?) and cannot be written to a TOML config; rename the file"
        ) from None
    out = []
    for ch in value:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_value(value: Any, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value, where)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


def dumps_config(config: SomikConfig) -> str:
    """The configuration as TOML text (every key written; :func:`loads_config` reads it back).

    Raises:
        ConfigError: a text value (the URDF's file name) is not UTF-8 and has no TOML form.
    """
    lines: list[str] = ["# somik configuration", ""]
    for section in dataclasses.fields(config):
        value = getattr(config, section.name)
        tables: list[tuple[str, Any]] = []
        lines.append(f"[{section.name}]")
        for f in dataclasses.fields(value):
            item = getattr(value, f.name)
            if isinstance(item, tuple) and item and dataclasses.is_dataclass(item[0]):
                tables.append((f.name, item))
                continue
            if item is None:  # TOML has no null: a missing key reads back as None
                continue
            lines.append(f"{f.name} = {_toml_value(item, f'{section.name}.{f.name}')}")
        lines.append("")
        for name, rows in tables:
            for row in rows:
                lines.append(f"[[{section.name}.{name}]]")
                for f in dataclasses.fields(row):
                    where = f"{section.name}.{name}.{f.name}"
                    lines.append(f"{f.name} = {_toml_value(getattr(row, f.name), where)}")
                lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Writing the files a user names (--out, --metrics, --save-config, --table, figures)

_DESCRIPTOR_LINK = re.compile(r"/(?:proc/(self|\d+)/fd|dev/fd)/(\d+)$")


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "directory"), (stat.S_ISFIFO, "FIFO"),
                       (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
                       (stat.S_ISSOCK, "socket")):
        if test(mode):
            return name
    return "regular file" if stat.S_ISREG(mode) else "special file"


def _descriptor_link(path: Path) -> tuple[bool, int | None]:
    """Whether ``path`` reaches its file through an open descriptor's link (``/dev/stdout``,
    ``/dev/fd/N``, ``/proc/self/fd/N``, a shell's ``>(...)``), and that descriptor's number if
    it is one of this process's."""
    p = os.path.abspath(path)
    for _ in range(40):
        match = _DESCRIPTOR_LINK.match(p)
        if match:
            mine = match.group(1) in (None, "self", str(os.getpid()))
            return True, int(match.group(2)) if mine else None
        if not os.path.islink(p):
            return False, None
        p = os.path.normpath(os.path.join(os.path.dirname(p), os.readlink(p)))
    return False, None


def check_output(path: str | os.PathLike[str], what: str = "output") -> Path:
    """``path`` once it is somewhere :func:`write_output` can write (checked before a run, so
    that a long run is not lost to a bad name): a valid name, not a directory, not a block
    device or socket. Each failure is a one-line :class:`SomikError` naming ``what``."""
    p = check_path_name(path, what, SomikError)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        return p
    except OSError as exc:
        raise SomikError(f"cannot write {what} {p}: {exc.strerror}") from None
    if stat.S_ISDIR(mode):
        raise SomikError(f"{what} {p} is a directory; give a file name")
    if not (stat.S_ISREG(mode) or stat.S_ISFIFO(mode) or stat.S_ISCHR(mode)):
        raise SomikError(
            f"{what} {p} is a {_kind(mode)}; somik writes regular files, FIFOs and character "
            "devices only"
        )
    return p


def _identity(path: str | os.PathLike[str]) -> tuple[object, ...] | None:
    """What names the same file: (device, inode) of an existing regular file, else the resolved
    path of one that does not exist yet; None for a special file (two outputs may share
    /dev/null)."""
    try:
        st = os.stat(path)
    except OSError:
        return ("path", os.path.realpath(path))
    return (st.st_dev, st.st_ino) if stat.S_ISREG(st.st_mode) else None


def check_outputs(
    outputs: dict[str, str | os.PathLike[str] | None],
    inputs: dict[str, str | os.PathLike[str] | None] | None = None,
) -> None:
    """Check every output as :func:`check_output` does, and refuse an output that is the same
    file as an input or as another output (``track --trajectory in.csv --out in.csv`` would
    replace its own input). Keys are the option names used in the messages; None is skipped."""
    seen: list[tuple[str, tuple[object, ...]]] = []
    for name, path in (inputs or {}).items():
        if path is not None and os.fspath(path) != "":
            key = _identity(check_path_name(path, name, SomikError))
            if key is not None:
                seen.append((name, key))
    for name, path in outputs.items():
        if path is None:
            continue
        key = _identity(check_output(path, name))
        for other, other_key in seen:
            if key is not None and key == other_key:
                raise SomikError(
                    f"{name} {path} is the same file as {other}; give another name (it would "
                    f"be overwritten)"
                )
        if key is not None:
            seen.append((name, key))


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _replace(target: Path, data: bytes, old: os.stat_result | None) -> None:
    """Atomic replace of a regular file: a new file in the same folder, then a rename. It gets
    the old file's mode (and owner, where permitted); a new file gets 0666 less the umask."""
    target.parent.mkdir(parents=True, exist_ok=True)
    if old is not None and not os.access(target, os.W_OK):
        raise PermissionError(errno.EACCES, "Permission denied (the file is read-only)")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    while True:
        tmp = target.parent / f".somik-{secrets.token_hex(8)}.tmp"
        try:
            fd = os.open(tmp, flags, 0o600 if old is not None else 0o666)
            break
        except FileExistsError:
            continue
        except PermissionError as exc:
            raise PermissionError(
                exc.errno, f"{exc.strerror} (its folder {target.parent} is not writable)"
            ) from None
    try:
        try:
            if old is not None:
                with contextlib.suppress(PermissionError):
                    os.fchown(fd, old.st_uid, old.st_gid)
                os.fchmod(fd, stat.S_IMODE(old.st_mode))
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_through(path: Path, data: bytes, mode: int, descriptor: int | None) -> None:
    """Write into an existing FIFO, character device or descriptor link without replacing it.
    A FIFO must have a reader. One of this process's descriptors (``/dev/stdout``) is written
    to directly, after what ``print`` has buffered, so that the output keeps its order; any
    other regular file behind a descriptor link is appended to."""
    if descriptor is not None:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        _write_all(descriptor, data)
        return
    fifo = stat.S_ISFIFO(mode)
    flags = os.O_WRONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0)
    flags |= os.O_NONBLOCK if fifo else 0
    flags |= os.O_APPEND if stat.S_ISREG(mode) else 0
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if fifo and exc.errno == errno.ENXIO:
            raise SomikError(
                f"{path} is a FIFO that no process is reading; start its reader first"
            ) from None
        raise
    try:
        if fifo:
            os.set_blocking(fd, True)
        _write_all(fd, data)
    finally:
        os.close(fd)


def write_output(path: str | os.PathLike[str], data: str | bytes, what: str = "output") -> Path:
    """Write ``data`` (text is written as UTF-8) to a file the user named; the one way somik
    writes its outputs.

    - A regular file (new or existing) is replaced atomically, so a crash never leaves half a
      file; an existing one keeps its mode (and owner where permitted), a new one follows the
      umask, and a missing folder is created. A symlink is followed: its target is written.
    - A FIFO, a character device (``/dev/null``) or a descriptor link (``/dev/stdout``,
      ``/dev/fd/N``) is written through and never replaced; a FIFO needs a reader.
    - A directory, block device or socket is refused (:func:`check_output`).

    Every failure (read-only file or folder, a full disk, ...) is a one-line
    :class:`SomikError` that names ``what`` and ``path``.
    """
    p = check_output(path, what)
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    try:
        try:
            old: os.stat_result | None = os.stat(p)
        except FileNotFoundError:
            old = None
        linked, descriptor = _descriptor_link(p)
        if old is not None and (linked or not stat.S_ISREG(old.st_mode)):
            _write_through(p, payload, old.st_mode, descriptor)
        else:
            _replace(Path(os.path.realpath(p)), payload, old)
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise SomikError(f"cannot write {what} {p}: {reason}") from None
    return p


def save_config(config: SomikConfig, path: str | os.PathLike[str]) -> Path:
    """Write the configuration as TOML (see :func:`write_output`)."""
    return write_output(path, dumps_config(config), what="config")
