"""The configuration's sections: frozen dataclasses that check their own values.

Every section checks its values in ``__post_init__``, so an invalid configuration cannot exist:
constructing one raises :class:`~somik.errors.ConfigError` (a schedule row
:class:`~somik.errors.ScheduleError`) with a one-line message naming the field, the bad value and
what is valid. The field docstrings are the help a user reads (``--help``, the GUI's hints).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Literal

from somik.config.checks import (
    DERIVED,
    check_derivable,
    check_per_joint,
    finite_number,
    integer_in,
    one_of,
)
from somik.errors import ConfigError, ScheduleError

MAX_NEURONS = 10_000
"""Largest lattice (rows x cols) accepted: 10^4 neurons keeps one learning step well under a
millisecond and the streamed scene under a megabyte on a classroom laptop."""

MAX_ITERATIONS = 10_000_000
"""Largest number of learning iterations accepted (about a minute of the fast path)."""

MAX_COORDINATE_M = 1_000.0
"""Largest |x|, |y|, |z| of a path point accepted, m (any arm is far smaller; beyond this the
squared distances of the learning step lose all precision)."""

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

LookupAngles = Literal["interpolated", "nearest"]
"""What a lookup sample's angles are (``readout.lookup_angles``)."""

ReferenceShape = Literal["auto", "lines", "smooth"]
"""How the tracking reference joins the trajectory's samples (``tracking.reference``)."""

WaypointTiming = Literal["sequence", "s"]
"""When the tracking reference reaches each trajectory sample (``tracking.waypoint_timing``)."""

ControllerName = Literal["pd", "computed-torque"]
"""The tracking controllers (``tracking.controller``): the registry
:data:`somik.tracking.controllers.CONTROLLERS` implements each."""


@dataclass(frozen=True)
class RobotConfig:
    """Which arm to use."""

    urdf: str = ""
    """URDF file of a serial-chain arm (empty: the bundled arm of the paper, or the published
    arm named)."""
    name: str = ""
    """A published arm by name instead of a URDF file, with its tool frame unless one is given
    (needs pip install 'somik[robots]'). Without a start and end of its own, an arm other than
    the paper's gets a path inside its workspace (docs/robots.md)."""
    tool_frame: str = "tool_tip"
    """Link (frame) whose origin is the tool point, needed where the URDF branches; if the URDF
    has no such link and this is the default, the chain's last link is used."""
    package_path: tuple[str, ...] = ()
    """Folders searched for the ROS packages the URDF's package:// mesh names point into
    (after the folders above the URDF, before ROS_PACKAGE_PATH); learning needs no mesh, the
    app draws them. On the command line one folder per option, before the configuration's."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "package_path", tuple(str(p) for p in self.package_path))


@dataclass(frozen=True)
class PathConfig:
    """The PTP path: a straight line from start to end at constant speed (world frame, metres)."""

    start: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Start point of the path (x, y, z), metres in the world frame; the paper's (x, z) =
    (0.0, 1.0), 0.03 m out of the bundled arm's reach."""
    end: tuple[float, float, float] = (0.485, 0.0, 0.321)
    """End point of the path (x, y, z), metres (the paper's (x, z) = (0.485, 0.321))."""
    phi_start_deg: float = 0.0
    """Principal axis (shoulder+elbow+wrist) at the start, degrees from vertical. The paper does
    not give it; 0 (gripper pointing straight up, the arm's zero pose) is somik's choice."""
    phi_end_deg: float = 135.0
    """Principal axis at the end, degrees from vertical (the paper's 135)."""
    rpy_start_deg: tuple[float, float, float] | None = None
    """Tool orientation at the start as roll, pitch, yaw in degrees: URDF's fixed-axis angles of
    the tool frame in the world frame (turn by roll about x, then pitch about y, then yaw about
    z). Along the path the orientation turns at constant speed about one axis (slerp) to the
    end's. Given, the arm learns its tool's position and orientation (an arm of fewer than 6
    joints reaches what it can; the rest is reported). Not given: the paper's arm follows its
    principal axis, any other arm of 6 or more joints keeps the orientation its tool has when
    it reaches the start from its home pose."""
    rpy_end_deg: tuple[float, float, float] | None = None
    """Tool orientation at the end, roll, pitch, yaw in degrees, as at the start; one end given
    alone sets both (the orientation stays)."""

    def __post_init__(self) -> None:
        for name in ("start", "end"):
            value = getattr(self, name)
            if len(value) != 3:
                raise ConfigError(f"path.{name} must be 3 numbers (x, y, z) in m, got {value!r}")
            object.__setattr__(
                self, name, tuple(finite_number(f"path.{name}", v) for v in value)
            )
            if max(abs(v) for v in getattr(self, name)) > MAX_COORDINATE_M:
                raise ConfigError(
                    f"path.{name} coordinates must be within +-{MAX_COORDINATE_M:g} m, "
                    f"got {getattr(self, name)}"
                )
        for name in ("phi_start_deg", "phi_end_deg"):
            object.__setattr__(self, name, finite_number(f"path.{name}", getattr(self, name)))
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
            angles = tuple(finite_number(f"path.{name}", v) for v in value)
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
        radius = finite_number("schedule radius N", self.radius)
        if not 0 <= radius <= MAX_RADIUS:
            raise ScheduleError(
                f"schedule radius N must be in [0, {MAX_RADIUS:g}] (lattice units), got "
                f"{self.radius}"
            )
        alpha = finite_number("schedule alpha", self.alpha)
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
        raise ScheduleError("learning.schedule needs at least one phase (until, N, alpha)")
    for i in range(1, len(phases)):
        if phases[i].until <= phases[i - 1].until:
            raise ScheduleError(
                f"learning.schedule rows must have increasing until: row {i + 1} has until="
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
    """The learning schedule: phases of (until iteration, neighbourhood size N, learning rate
    alpha), Table 1 of the paper unless changed."""
    sampling: Sampling = "random"
    """How each iteration picks its path point. random: anywhere on the path, uniformly (the
    path is approached from every direction; the paper's suitable learning). cycle: the cycle
    samples' evenly spaced points from the start to the end, again and again (one direction
    only: the unsuitable preset). sweep: one pass from the start to the end over the whole
    run."""
    cycle_samples: int = 100
    """Evenly spaced path points of one pass when the sampling is cycle."""
    distance: LatticeDistance = "chebyshev"
    """Lattice distance of the neighbourhood region N(t). chebyshev: a square (the paper);
    euclidean: a disc."""
    neighbourhood: RegionShape = "hard"
    """Shape of the neighbourhood. hard: every neuron in the region N(t) moves by alpha (the
    paper); gaussian: by alpha times a Gaussian of its lattice distance, its standard deviation
    the region's half-width."""
    neighbourhood_n: NeighbourhoodReading = "width"
    """What Table 1's N(t) measures on the lattice. width: the side of the square
    region around the best-matching unit, so neurons within lattice distance N/2 move; on the
    paper's 10 x 10 lattice each of Table 1's rows 20, 16, 11, 7, 3, 0 then moves a different
    region, and it is the reading that reproduces the paper's evenly covered trajectory (10 %
    dead units, 91.5 % of the waypoint neurons within 1 cm of the path, medians of seeds 0-9).
    radius: neurons within distance N move (rows 20, 16 and 11 all move the whole 10 x 10
    lattice; 34 % dead units, 73 % within 1 cm). area: the region holds N neurons (a square of
    side sqrt(N)). scaled: a width on the paper's 10 x 10 lattice, scaled to this lattice's
    size. docs/algorithm.md has the measured table of every reading."""
    realisation: Realisation = "exact"
    """How a neuron's move toward the sample (eq. (4): the wrist by alpha (X - W)) becomes a
    joint step. exact: on the paper's arm (two wrist-positioning joints) the wrist goes exactly
    to W + alpha (X - W) by the closed-form two-link IK on the neuron's elbow branch (else the
    other; else dls), so no neuron stalls in a joint-limit corner where the linearised step
    points outside the limits. dls: one damped least-squares step of the wrist Jacobian,
    clipped (always so on other arms). See docs/algorithm.md."""
    damping: float = 0.05
    """Damping of the least-squares steps that move the neurons (the dls realisation), m."""
    orient: Orient = "auto"
    """Whether the tool's orientation is learned. auto: any arm whose path gives a tool
    orientation (roll, pitch, yaw) learns its tool's position and that orientation; otherwise the
    paper's arm turns its wrist toward the principal axis (eq. (10)) and any other arm of 6 or
    more joints learns the orientation its tool has when it reaches the start from the home
    pose, kept along the path. none: position only (the paper's arm without eq. (10)). Old
    files' true means auto, false none."""
    initial_angles: InitialAngles = "auto"
    """Where the neurons' angles start. uniform: eq. (6), each angle drawn uniformly in
    [-180, 180) deg within its joint's limits (the paper). middle: drawn uniformly in the
    middle quarter of that range. auto: uniform, except for an arm that learns its
    tool's orientation, which starts in the middle (from uniform starts a third of panda's
    neurons end against a joint limit, off the path, half of them dead; docs/algorithm.md)."""
    orientation_weight_m_per_rad: float = 0.1
    """How much an orientation error counts against a position error where both are learned,
    m per rad: a neuron's distance to a path sample is sqrt(|position error|^2 + (w angle)^2).
    0.1 m/rad is a hand's size: turning a gripper 10 cm long by an angle moves its
    fingertips by about 0.1 m times the angle, so 1 deg counts as 1.7 mm."""

    def __post_init__(self) -> None:
        integer_in("learning.rows", self.rows, 1, MAX_NEURONS)
        integer_in("learning.cols", self.cols, 1, MAX_NEURONS)
        if self.rows * self.cols > MAX_NEURONS:
            raise ConfigError(
                f"learning lattice {self.rows}x{self.cols} has {self.rows * self.cols} neurons; "
                f"at most {MAX_NEURONS} are allowed"
            )
        integer_in("learning.iterations", self.iterations, 1, MAX_ITERATIONS)
        integer_in("learning.seed", self.seed, 0, 2**63 - 1)
        one_of("learning.sampling", self.sampling, typing.get_args(Sampling))
        integer_in("learning.cycle_samples", self.cycle_samples, 2, 1_000_000)
        one_of("learning.distance", self.distance, typing.get_args(LatticeDistance))
        one_of("learning.neighbourhood", self.neighbourhood, typing.get_args(RegionShape))
        one_of("learning.initial_angles", self.initial_angles, typing.get_args(InitialAngles))
        one_of(
            "learning.neighbourhood_n", self.neighbourhood_n, typing.get_args(NeighbourhoodReading)
        )
        one_of("learning.realisation", self.realisation, typing.get_args(Realisation))
        if isinstance(self.orient, bool):
            object.__setattr__(self, "orient", BOOL_CHOICES[Orient][self.orient])
        one_of("learning.orient", self.orient, typing.get_args(Orient))
        weight = finite_number(
            "learning.orientation_weight_m_per_rad", self.orientation_weight_m_per_rad
        )
        if not 1e-6 <= weight <= 100.0:
            raise ConfigError(
                "learning.orientation_weight_m_per_rad must be in [1e-06, 100] m/rad, got "
                f"{self.orientation_weight_m_per_rad}"
            )
        object.__setattr__(self, "orientation_weight_m_per_rad", weight)
        if finite_number("learning.damping", self.damping) < 1e-6:
            raise ConfigError(
                f"learning.damping must be >= 1e-6 m (the least-squares step needs it), "
                f"got {self.damping}"
            )
        object.__setattr__(self, "schedule", check_schedule(tuple(self.schedule)))


@dataclass(frozen=True)
class ReadoutConfig:
    """How a trained lattice becomes a joint trajectory."""

    method: ReadoutMethod = "refined"
    """How the lattice becomes a joint trajectory (each readout is described in its own
    words below and in the app's Readout hint)."""
    samples: int = 100
    """Evenly spaced path samples of the lookup and refined readouts."""
    refine_steps: int = 30
    """Damped least-squares iterations per sample of the refined readout."""
    refine_damping: float = 1e-3
    """Damping of the refined readout's least-squares steps."""
    reach_tolerance_m: float = 1e-4
    """A sample whose refined tool tip stays farther than this from the path point counts as
    unreachable, m (general chains; the paper's planar arm decides by its closed form)."""
    continuity_m_per_rad: float = 1.0
    """How much the joint motion from one sample to the next weighs when the lookup and
    waypoint readouts choose their neurons, m of a neuron's distance from its sample per rad of
    the largest joint's step: they are chosen along the whole path at once, so that the arm
    stays on one inverse-kinematics branch (arms without an elbow branch of their own, such as
    6- and 7-joint arms learning the tool's pose; the paper's arm keeps its branch by the mirror
    image; the waypoints first reach each neuron's own pose again from the previous waypoint's
    configuration). 0 takes each sample's best-matching unit and every neuron with its own
    angles, as the paper does."""
    lookup_angles: LookupAngles = "interpolated"
    """The lookup readout's angles at each sample, on arms without an elbow branch of their own
    (the paper's arm always takes the nearest neuron's). interpolated: the neurons chosen along
    the path are passed through in turn, the angles moving linearly from one to the next between
    the middles of the stretches they win, so the arm moves smoothly and not from neuron to
    neuron in jumps of the lattice's spacing. nearest: each sample holds its chosen neuron's
    angles (the paper's lookup)."""

    def __post_init__(self) -> None:
        one_of("readout.method", self.method, READOUT_METHODS)
        integer_in("readout.samples", self.samples, 2, 100_000)
        integer_in("readout.refine_steps", self.refine_steps, 0, 10_000)
        if finite_number("readout.refine_damping", self.refine_damping) <= 0:
            raise ConfigError(f"readout.refine_damping must be > 0, got {self.refine_damping}")
        if finite_number("readout.reach_tolerance_m", self.reach_tolerance_m) <= 0:
            raise ConfigError(
                f"readout.reach_tolerance_m must be > 0 m, got {self.reach_tolerance_m}"
            )
        one_of("readout.lookup_angles", self.lookup_angles, typing.get_args(LookupAngles))
        if finite_number("readout.continuity_m_per_rad", self.continuity_m_per_rad) < 0:
            raise ConfigError("readout.continuity_m_per_rad must be >= 0 m/rad, got "
                              f"{self.continuity_m_per_rad}")


@dataclass(frozen=True)
class TrackingConfig:
    """The tracking experiment: the arm's motors follow the learned trajectory under a
    controller (the paper's Fig. 7 uses PD)."""

    controller: ControllerName = "pd"
    """How each joint's motor is commanded. pd (the paper's): every joint on its own, the
    torque is Kp times the angle error less Kd times the joint's speed, so the arm lags behind a
    moving reference and gravity pulls it off a still one (unless gravity compensation is on).
    computed-torque: the arm's model works out the torque the reference needs at every instant
    (its inertia, the coupling of the joints, gravity, the motors' friction) and sends that, with
    the same PD on the error on top to correct what is off; on an exact model the arm stays on a
    smooth reference, and only the motors' limits and a jerky reference leave an error. Both
    drive the same motors with the same current limits."""
    duration_s: float = 2.0
    """Time to travel the path from start to end, seconds (somik track --duration auto: the
    shortest at which no joint needs more than its URDF velocity limit, nor, with the smooth
    reference, its effort limit; a foreign arm's default path takes at least that)."""
    rate_hz: float = 1000.0
    """Control rate, Hz (the controller runs once per period)."""
    substeps: int = 1
    """Integrator (RK4) substeps per control period. One is enough for the default motors: on
    the default scenario 16 substeps change q by under 2e-5 rad (0.001 deg)."""
    settle_s: float = 0.5
    """Time simulated after the reference stops, to measure overshoot and settling, s."""
    settle_tolerance_m: float = 1e-3
    """Settling band: the tool tip stays within this distance of where it comes to rest, m."""
    kp: tuple[float, ...] = DERIVED
    """Proportional gain per joint, N m/rad at the joint (one value for all, or one per joint;
    none, or the option alone: from the arm). From the arm: somik's 2000 for the bundled arm (the
    paper names no gain)
    (with Kd and its motors, natural frequencies of 14-37 Hz and damping ratios of 0.67-1.8
    along the path: good, not perfect, tracking of the refined readout, about 1 deg RMS, and a
    visible lag and blur on a jerky one); for any other arm J w^2, with J the joint's largest
    effective inertia along the reference (rotor included) and w = 2 pi times the bandwidth."""
    kd: tuple[float, ...] = DERIVED
    """Derivative gain per joint, N m s/rad at the joint (one value for all, or one per joint; none,
    or the option alone: from the arm); the motor's back-EMF adds its own damping. From the arm:
    somik's 20 for the bundled arm (the paper names no gain); for any other arm the damping that,
    with the motor's, gives the damping ratio: 2 ratio sqrt(Kp J) less the motor's (at least 0)."""
    bandwidth_hz: float = 15.0
    """Natural frequency of each joint's PD loop, Hz, when Kp is from the arm (not the bundled
    arm, whose gains are somik's 2000 and 20)."""
    damping_ratio: float = 1.0
    """Damping ratio of each joint's PD loop (motor damping included) when Kd is from the arm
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
    reference: ReferenceShape = "auto"
    """How the reference joins the trajectory's samples. lines: straight lines in joint space,
    as the paper feeds its waypoints to the PD loop one after the other (the speed jumps at
    every sample, so the acceleration there has no bound). smooth: a cubic through the samples
    that never overshoots them, its speed continuous and zero at the start and the end, so its
    acceleration is finite and the torque it needs can be computed (--duration auto then keeps
    it within the effort limits too). auto: lines for the paper's arm (its figures are the
    paper's experiment), smooth for every other arm."""
    velocity_feedforward: bool = False
    """Feed the reference velocity forward: D on the velocity error, plus the torque that the
    back-EMF and viscous friction take at the reference velocity (no lag on a ramp). pd only:
    computed-torque feeds these forward always."""
    rate_gain_margin: float = 1.5
    """A control rate is accepted when each joint's sampled PD loop stays stable with its gains
    this many times higher (the margin the voltage saturation and the coupling of the joints use
    up: with the defaults the simulated arm chatters below about 1.25). 1 = bare stability."""

    def __post_init__(self) -> None:
        if not 1.0 <= finite_number("tracking.rate_gain_margin", self.rate_gain_margin) <= 100.0:
            raise ConfigError(
                f"tracking.rate_gain_margin must be in [1, 100], got {self.rate_gain_margin}"
            )
        if finite_number("tracking.duration_s", self.duration_s) <= 0:
            raise ConfigError(f"tracking.duration_s must be > 0 s, got {self.duration_s}")
        if finite_number("tracking.duration_s", self.duration_s) > 600:
            raise ConfigError(f"tracking.duration_s must be <= 600 s, got {self.duration_s}")
        rate = finite_number("tracking.rate_hz", self.rate_hz)
        if not 50.0 <= rate <= 100_000.0:
            raise ConfigError(f"tracking.rate_hz must be in [50, 100000] Hz, got {self.rate_hz}")
        integer_in("tracking.substeps", self.substeps, 1, 1000)
        if not 0 <= finite_number("tracking.settle_s", self.settle_s) <= 60:
            raise ConfigError(f"tracking.settle_s must be in [0, 60] s, got {self.settle_s}")
        if finite_number("tracking.settle_tolerance_m", self.settle_tolerance_m) <= 0:
            raise ConfigError(
                f"tracking.settle_tolerance_m must be > 0 m, got {self.settle_tolerance_m}"
            )
        if not 0 < finite_number("tracking.ramp_fraction", self.ramp_fraction) <= 0.5:
            raise ConfigError(
                f"tracking.ramp_fraction must be in (0, 0.5], got {self.ramp_fraction}"
            )
        check_derivable("tracking.kp", self.kp, positive=False)
        check_derivable("tracking.kd", self.kd, positive=False)
        if not 0.01 <= finite_number("tracking.bandwidth_hz", self.bandwidth_hz) <= 1000.0:
            raise ConfigError(
                f"tracking.bandwidth_hz must be in [0.01, 1000] Hz, got {self.bandwidth_hz}"
            )
        if not 0.05 <= finite_number("tracking.damping_ratio", self.damping_ratio) <= 10.0:
            raise ConfigError(
                f"tracking.damping_ratio must be in [0.05, 10], got {self.damping_ratio}"
            )
        one_of("tracking.controller", self.controller, typing.get_args(ControllerName))
        one_of("tracking.profile", self.profile, ("constant", "trapezoidal", "quintic"))
        one_of("tracking.waypoint_timing", self.waypoint_timing, typing.get_args(WaypointTiming))
        one_of("tracking.reference", self.reference, typing.get_args(ReferenceShape))


@dataclass(frozen=True)
class MotorConfig:
    """A DC motor with gearbox at each joint (one value for all joints, or one per joint).

    Defaults (somik's choice: the paper says only that a DC motor drives each joint and names no
    motor or gear): maxon RE 30, 60 W, graphite brushes, 24 V winding (order no. 310007; maxon
    catalogue data: terminal resistance 0.611 ohm, torque constant 25.9 mN m/A, speed constant 369
    rpm/V, rotor inertia 33.3 g cm^2, no-load 8810 rpm at 88 mA, mechanical time constant 3.05 ms),
    behind an ideal (lossless, backlash-free) planetary gearbox whose ratio is the arm's: for the
    bundled arm 100:1, 5.2 N m continuous and 9.3 rad/s no-load at the joint, the size of drive for
    the bundled 0.97 m arm; for another arm the ratio that makes the no-load speed its URDF's
    velocity limit. The current is limited so that the torque stays within the URDF's effort limit.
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
    tau_c tanh(omega / this speed), so that the integrator stays well behaved)."""
    supply_voltage: tuple[float, ...] = (24.0,)
    """Supply voltage limit, V (the command saturates at +-this)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            positive = f.name not in ("viscous_friction", "coulomb_friction")
            check = check_derivable if f.name == "gear_ratio" else check_per_joint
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
