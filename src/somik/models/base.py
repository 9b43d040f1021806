"""What an arm model is: the protocol the SOM, the readouts, the figures and the app call.

An :class:`ArmModel` says, for one chain, what a neuron holds (its *state*: the angles it
learns), what competes for a path sample (its *weights*, eq. (9)), how a neuron learns (eq. (4)
and, where the model has one, an orientation step such as eq. (10)), and how a trained lattice
becomes joint angles along the path (the readout side). ``somik.models.model_for`` picks the model
of a chain; nothing else asks what kind of arm it is.

To add an arm type, subclass :class:`ArmModel` in one file of this package, implement every
abstract method (each says its shapes, frames and units), give it a :attr:`~ArmModel.kind` for
the labels, and add its rule to ``model_for``. The parametrised protocol suite in
tests/test_models.py then runs on it with one more entry.

Frames and units: world frame (the chain's root frame), metres, radians. ``N`` neurons, ``K``
path samples, ``n`` joints of the chain, ``m`` angles a neuron holds, ``d`` weight coordinates,
``e`` tip coordinates.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from somik.errors import stop_if_asked
from somik.models.plane import WorldPlane
from somik.orientation import matrix_to_quaternion

if TYPE_CHECKING:
    from somik.config import LearningConfig, ReadoutConfig
    from somik.models.plane import ArmPlane
    from somik.path import PtpPath
    from somik.robot import Chain

ShouldStop = Callable[[], bool] | None
"""Asked during long work; when it returns True the work ends by raising
:class:`~somik.errors.Stopped`."""

BMU_PAIRS = 1 << 19
"""Most sample-neuron pairs :meth:`ArmModel.units` compares in one :meth:`ArmModel.bmu` call
(``should_stop`` asked between): 52 samples of a 100 x 100 lattice, 12 MB, where 100,000
samples at once would need 24 GB. Each sample's
unit is its own, so the blocks give the units of one call."""


@dataclass(frozen=True, eq=False)
class Targets:
    """Path samples as a model sees them (arrays indexed by sample).

    Attributes:
        s: (K,) path parameter in [0, 1].
        p_world: (K, 3) tool-tip targets, world frame, m.
        match: (K, d) what competes with the neurons' weights in eq. (9) (the planar model:
            the arm-plane wrist target, eq. (7) with a = 1; the point model: ``p_world``).
        tip: (K, e) the tool-tip target in the coordinates of :meth:`ArmModel.tips` (the
            planar model: arm-plane (r, z); the point model: ``p_world``), m.
        R_world_tool: (K, 3, 3) orientation targets of the tool in the world, or None when the
            model learns no orientation.

    A model with more per-sample values (the planar model's azimuth, r, z, phi) subclasses this;
    :meth:`take` keeps them.
    """

    s: np.ndarray
    p_world: np.ndarray
    match: np.ndarray
    tip: np.ndarray
    R_world_tool: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.s)

    def take(self, rows: np.ndarray) -> Targets:
        """The samples ``rows`` only (an index or bool array), of the same class."""
        values = {
            f.name: None if getattr(self, f.name) is None else getattr(self, f.name)[rows]
            for f in dataclasses.fields(self)
        }
        return type(self)(**values)


@dataclass(frozen=True, eq=False)
class Neurons:
    """A trained lattice as the readouts see it (arrays indexed by neuron, flat order).

    Attributes:
        q: (N, n) the joint vectors the neurons hold, rad.
        state: (N, m) each neuron's angles moved onto the trajectory's branch (the planar
            model's mirror image, see :mod:`somik.readout`; the point model: ``q``).
        usable: (N,) bool, whether ``state`` is a configuration of that branch within the
            joint limits (False: the neuron cannot serve on it).
        flipped: (N,) bool, whether the neuron was moved to the branch (it learned the other).
        s, dist: (N,) the nearest path point of each neuron's tool tip and its distance, m.
        branch: +1 or -1 for the planar model's elbow-up / elbow-down, 0 for no named branch.
        extra: the model's own per-neuron arrays (what its :meth:`ArmModel.bmu` compares).
    """

    q: np.ndarray
    state: np.ndarray
    usable: np.ndarray
    flipped: np.ndarray
    s: np.ndarray
    dist: np.ndarray
    branch: int
    extra: dict[str, np.ndarray] = field(default_factory=dict)


class ArmModel(ABC):
    """The arm model of one chain (see the module docstring for the conventions).

    Attributes a subclass sets in its constructor:
        chain: the :class:`~somik.robot.Chain`.
        lower, upper: (m,) limits of the angles a neuron holds, rad (may be infinite).
        kind: a short name for labels and documents (``planar``, ``point``, ...); never used
            to decide anything.
        step_cost: the cost of one neuron's learning step relative to the planar kernel's
            (the SOM learns ``1 / step_cost`` as many neuron-iterations per slice).
        orientation_inputs: the fields of :class:`~somik.config.PathConfig` that give the
            orientation this model learns (the app shows a widget for each): the planar model
            the principal axis ``phi_start_deg, phi_end_deg``, the pose model the tool's
            ``rpy_start_deg, rpy_end_deg``; none for a model that learns the tool point only.
        initial_angles: where this model's neurons start when ``learning.initial_angles`` is
            ``auto``: ``uniform`` (eq. (6), within the limits) or ``middle`` (the middle
            quarter of that range).
    """

    chain: Chain
    lower: np.ndarray
    upper: np.ndarray
    kind: str = ""
    step_cost: int = 1
    orientation_inputs: tuple[str, ...] = ()
    initial_angles: str = "uniform"

    # ----------------------------------------------------------------------------------------
    # learning (somik.som)

    @abstractmethod
    def targets(self, path: PtpPath, s: np.ndarray) -> Targets:
        """The path samples at ``s (K,)`` as this model sees them."""

    def learning_targets(self, path: PtpPath, s: np.ndarray) -> Targets:
        """The path samples at ``s (K,)`` as :meth:`learn` reads them: :meth:`targets` (a
        model may leave out what its learning does not read, and work out only the rest, to
        the bit as :meth:`targets` does)."""
        return self.targets(path, s)

    @abstractmethod
    def weights(self, state: np.ndarray) -> np.ndarray:
        """Matching weight of every neuron, ``state (N, m) -> (N, d)``: what competes with
        :attr:`Targets.match` in eq. (9)."""

    @abstractmethod
    def tips(self, state: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Tool tip of every neuron in the coordinates of :attr:`Targets.tip`, ``(N, e)``, m.
        ``weights`` are this state's weights (a model whose weights are its tips returns
        them)."""

    @abstractmethod
    def learn(
        self,
        state: np.ndarray,
        weights: np.ndarray,
        grid: np.ndarray,
        targets: Targets,
        radius: np.ndarray,
        alpha: np.ndarray,
        learning: LearningConfig,
    ) -> int:
        """Learn ``T = len(targets)`` iterations in place (one compiled call): for each sample
        the best-matching unit of eq. (9) and its neighbourhood's update.

        Args:
            state: (N, m) the neurons' angles, rad; updated in place.
            weights: (N, d) their weights; kept equal to :meth:`weights` of ``state``.
            grid: (N, 2) lattice coordinates (row, column) of every neuron.
            targets: the T samples, in the order they are learned.
            radius, alpha: (T,) neighbourhood radius (lattice units) and learning rate.
            learning: the distance, neighbourhood, damping and orientation options.

        Returns:
            The flat index of the last iteration's best-matching unit.
        """

    @abstractmethod
    def joint_q(self, state: np.ndarray, tips: np.ndarray, eval_targets: Targets) -> np.ndarray:
        """Full joint vectors of the neurons for a snapshot: ``(N, m) -> (N, n)``, rad.
        ``tips`` are :meth:`tips` of ``state``; ``eval_targets`` the evaluation samples (the
        planar model turns each neuron's waist toward the sample nearest its tip)."""

    @abstractmethod
    def lattice_positions(
        self, q: np.ndarray, state: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World wrist (the last joint's axis) and tool tip of joint vectors:
        ``q (N, n) -> (p_wrist (N, 3), p_tip (N, 3))``, m. ``state (N, m)``: the neurons'
        own angles when the caller has them (:meth:`joint_q` made ``q`` of them)."""

    # ----------------------------------------------------------------------------------------
    # readout (somik.readout)

    def readout_view(self) -> ArmModel:
        """The model the readouts run on: this one, or (the planar model of an arm whose
        pitch joints have signs or zero-pose offsets) the same arm with its planar angles as
        joints; :meth:`to_joint` and :meth:`from_joint` convert between the two."""
        return self

    def from_joint(self, q: np.ndarray) -> np.ndarray:
        """Joint vectors of this chain as joint vectors of :meth:`readout_view`, ``(K, n)``."""
        return q

    def to_joint(self, q: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`from_joint`, ``(K, n) -> (K, n)``, within the joint limits."""
        return q

    @abstractmethod
    def neurons(
        self, q: np.ndarray, path: PtpPath, readout: ReadoutConfig, should_stop: ShouldStop = None
    ) -> Neurons:
        """The neurons ``q (N, n)`` in the readouts' terms: projected on the path, the branch
        chosen (from the best-matching units of ``readout.samples`` evenly spaced samples)."""

    @abstractmethod
    def bmu(
        self, neurons: Neurons, targets: Targets, among: np.ndarray | None = None
    ) -> np.ndarray:
        """Best-matching unit of each sample, ``(K,)`` flat neuron indices, among all neurons or
        those where ``among (N,) bool`` is True (at least one)."""

    def units(
        self, neurons: Neurons, targets: Targets, among: np.ndarray | None = None,
        should_stop: ShouldStop = None,
    ) -> np.ndarray:
        """:meth:`bmu` of many samples: in blocks of at most :data:`BMU_PAIRS` sample-neuron
        pairs, ``should_stop`` asked before each."""
        n = len(neurons.q) if among is None else int(np.count_nonzero(among))
        block = max(1, BMU_PAIRS // max(n, 1))
        found = np.empty(len(targets), dtype=np.int64)
        for a in range(0, len(targets), block):
            stop_if_asked(should_stop, "readout")
            found[a:a + block] = self.bmu(neurons, targets.take(slice(a, a + block)), among)
        return found

    def matching_rows(self, neurons: Neurons) -> np.ndarray | None:
        """Each neuron's matching weights as rows whose Euclidean distance from a sample's
        :attr:`Targets.match` ranks the neurons for it, ``(N, d)``: what the lookup and
        waypoint readouts choose neurons along the path by (:mod:`somik.continuity`). None
        (this default) for a model whose readout keeps one branch by itself (the planar
        model's named elbow branch)."""
        return None

    def own_targets(self, neurons: Neurons, rows: np.ndarray) -> Targets | None:
        """The poses the neurons ``rows`` reach themselves, as targets (their tool point, and
        their orientation where the model learns one), at their ``s``: what the waypoint
        readout continues them to along the path, so that each keeps its pose and the
        configurations of consecutive waypoints agree (a redundant arm's null space, an IK
        branch). None (this default) for a model that keeps its branch by itself."""
        return None

    def wrapping_joints(self) -> np.ndarray:
        """``(n,) bool``: the continuous joints (no limits), whose steps along a path count
        modulo 2 pi (the readouts unwrap them); a joint with limits may not turn past them,
        whatever its range."""
        return ~(np.isfinite(self.chain.lower) & np.isfinite(self.chain.upper))

    @abstractmethod
    def joint_path(self, state: np.ndarray, targets: Targets) -> np.ndarray:
        """Joint vectors along the samples from neuron states, ``(K, m) -> (K, n)``: inside the
        joint limits and continuous along the samples (no 2 pi jumps)."""

    @abstractmethod
    def refine(
        self,
        q0: np.ndarray,
        targets: Targets,
        neurons: Neurons,
        readout: ReadoutConfig,
        should_stop: ShouldStop = None,
        counts: dict[str, float] | None = None,
    ) -> np.ndarray:
        """Exact joint vectors from the starts ``q0 (K, n)``: damped least squares on the
        chain's forward kinematics, joint limits kept, ``(K, n)``; counts of what it did go
        into ``counts``. Raises :class:`~somik.errors.Stopped` when ``should_stop()`` is
        true (asked at least every few tens of milliseconds)."""

    @abstractmethod
    def reachable(
        self,
        q: np.ndarray,
        targets: Targets,
        neurons: Neurons,
        readout: ReadoutConfig,
        q_exact: np.ndarray | None = None,
        should_stop: ShouldStop = None,
    ) -> np.ndarray:
        """Whether each sample's target can be reached, ``(K,) bool``. ``q (K, n)`` is the
        trajectory; ``q_exact`` its refinement when the caller has one (else the model
        refines when its test needs it, asking ``should_stop`` as :meth:`refine` does)."""

    def orientation(self, q: np.ndarray) -> np.ndarray:
        """The tool's orientation in the world by forward kinematics of ``q (K, n)``: unit
        quaternions ``(x, y, z, w)``, ``w >= 0``, ``(K, 4)``."""
        R = np.zeros((len(q), 3, 3))
        for a in range(0, len(q), 16384):  # in blocks: the frames of every link, a block at
            R[a:a + 16384] = self.chain.fk(q[a:a + 16384])[:, -1, :3, :3]  # a time
        return matrix_to_quaternion(R)

    def orientation_residual_deg(self, q: np.ndarray, targets: Targets) -> np.ndarray:
        """Angle between the tool's orientation at ``q (K, n)`` and the one the samples ask,
        degrees, ``(K,)``; 0 where no orientation is asked (this default: a model that learns
        none)."""
        return np.zeros(len(q))

    def phi(self, q: np.ndarray) -> np.ndarray | None:
        """The achieved principal axis of ``q (K, n)``, rad, ``(K,)``; None for a model without
        one (only the planar model has it)."""
        return None

    def phi_target(self, targets: Targets) -> np.ndarray | None:
        """The requested principal axis of the samples, rad, ``(K,)``; None without one."""
        return None

    @abstractmethod
    def project(self, p_tip: np.ndarray, path: PtpPath) -> tuple[np.ndarray, np.ndarray]:
        """Nearest path point of tool tips ``p_tip (N, e)`` (the coordinates of :meth:`tips`):
        ``(s (N,), dist (N,))``, dist in m."""

    # ----------------------------------------------------------------------------------------
    # the scene and the figures

    def plane(self) -> ArmPlane | None:
        """The arm plane the scene and the figures draw in
        (:class:`~somik.models.plane.ArmPlane`), or None for a model without one."""
        return None

    def drawing_plane(self) -> ArmPlane | WorldPlane:
        """The plane the figures draw the lattice and the path in: :meth:`plane` where the
        model has one, else the world's x-z plane (:class:`~somik.models.plane.WorldPlane`)."""
        plane = self.plane()
        return WorldPlane() if plane is None else plane

    # ----------------------------------------------------------------------------------------
    # a default path inside the arm's workspace (somik.arms.default_path)

    def path_joints(self) -> np.ndarray:
        """Indices of the joints a default path moves (this default: every joint)."""
        return np.arange(self.chain.n_joints)

    def path_axis(
        self, q_start: np.ndarray, q_end: np.ndarray, p_world: np.ndarray, s: np.ndarray
    ) -> tuple[float, float] | None:
        """The principal axis ``(phi_start, phi_end)`` (rad) of a default path whose tool
        points ``p_world (K, 3)`` at ``s (K,)`` the arm reaches from ``q_start (n,)`` to
        ``q_end (n,)``, or None when this model cannot learn that path (this default: 0 at
        both ends, a model without a principal axis)."""
        return (0.0, 0.0)
