"""From a trained lattice to a joint trajectory: waypoints, lookup and refined readouts.

The readouts are the registry :data:`somik.readout_methods.READOUTS` (:class:`~somik.config.
ReadoutConfig` ``method``), each one function written once against the arm model's protocol
(:mod:`somik.models`); :func:`read_out` runs the configured one and returns ONE continuous
trajectory as a :class:`Trajectory`, with its metrics:

- ``waypoints`` (the paper, section 3.2): every neuron is a waypoint. Its tool tip is projected
  onto the path (``s`` of the nearest path point) and the neurons are sorted by ``s``
  ("rearranged monotonously"). The spacing is whatever the lattice learned: its dense and sparse
  parts show in ``waypoint_spacing_cv`` and ``waypoint_max_gap_s``; nothing is resampled.
- ``lookup``: ``K`` evenly spaced path samples, each takes the angles of its best-matching unit.
- ``refined`` (beyond the paper, the default): lookup, then damped least-squares steps on the
  exact forward kinematics (:meth:`~somik.robot.Chain.jacobian`), started from the SOM's answer,
  joint limits enforced by projection (clipping) after every step.

What follows is what the models do for them (:class:`~somik.models.planar.PlanarModel` and
:class:`~somik.models.point.PointModel`).

Branch continuity. The lattice may mix elbow-up and elbow-down neurons and angles that differ by
2 pi. For the paper's arm type (:class:`~somik.robot.PlanarArm`) the branch is the sign of the
elbow angle (the second planar joint): ``elbow-up`` for >= 0, ``elbow-down`` for <= 0 (as in
:meth:`~somik.robot.PlanarArm.ik`). The readout takes the majority branch of the neurons the
path uses (the best-matching units of the ``K`` evenly spaced samples, for every method) and moves
each wrong-branch configuration onto it by its *mirror image*: the first two links reflected
about the line from the shoulder to the end of the second link, the third link turned back to
its old direction. The mirror has the same wrist, tool tip and principal axis, so no accuracy is
lost and every neuron stays a waypoint. A mirror outside the joint limits is not used: a lookup
sample then takes the nearest neuron of the chosen branch instead, a waypoint is dropped (both
counted in ``branch_replaced``/``waypoints_dropped``). The refinement bounds the elbow to the
chosen branch's side of 0, so its steps cannot cross to the other branch. Last,
every joint is unwrapped along the trajectory: each angle is shifted by the multiple of 2 pi that
brings it nearest the previous sample's, when that stays inside the joint limits. General chains
(not of the paper's type with three planar joints) have no named branch (``n/a``): the lookup and
waypoint readouts choose their neurons along the whole path at once so that neighbouring samples
stay on one branch and one region of the null space (:mod:`somik.continuity`,
``readout.continuity_m_per_rad``; the waypoints first reach each neuron's own pose again from
the previous waypoint's configuration, the lookup passes through its chosen neurons,
``readout.lookup_angles``), and the refined samples are continued from the neighbouring
sample's solution when that converges and lies nearer than the SOM's, see
:meth:`~somik.models.point.PointModel.refine`.

Reachability. For the paper's arm type a sample is reachable when the closed-form solution
(:meth:`~somik.robot.PlanarArm.ik`) on the chosen branch exists and lies within the joint
limits (up to 2 pi shifts) and the waist can face the point; for general chains when the
refined residual is at most ``reach_tolerance_m``, decided once by the exact solver on that
lattice: lookup and waypoints run the refined readout's refinement and continuation from their
own angles for this test only (the lookup's are the refined readout's starts, so lookup and
refined flag the same samples). An unreachable sample keeps the nearest configuration the
readout finds
(refined: the least-squares compromise of tip position and principal axis, the principal axis
weighted by the last link's length so both are metres; the paper's start point, 0.03 m out of
reach, gives the arm stretched straight up), flagged ``reachable = False`` with its residual
distance. Nothing is ever NaN.

The waist follows the azimuth of each path point (3D targets, :meth:`~somik.path.PtpPath.plane`
in the arm's waist frame, as the SOM learns it), unwrapped along the path. On the waist axis the
azimuth is the path's own limit there, so a path through the axis turns the waist by pi in one
step (the largest joint step reports it) and a path near it turns the waist fast.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from somik.config import ReadoutConfig, write_output
from somik.errors import SomikError, stop_if_asked
from somik.models import ArmModel, Neurons
from somik.models.joints import wrap_pi
from somik.path import PtpPath
from somik.readout_methods import READOUTS
from somik.robot import Chain

NEAR_PATH_M = 0.01
"""A neuron whose tool tip lies within this distance of the path (1 cm) counts as on the path
(``neurons_within_1cm_fraction``)."""

BRANCH_NAMES = {1: "elbow-up", -1: "elbow-down", 0: "n/a"}
"""Trajectory.branch per elbow sign (0: a general chain, no named branch)."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A joint trajectory along the path, one row per sample in path order.

    Attributes:
        method: the readout that made it (``waypoints``, ``lookup`` or ``refined``).
        joint_names: (n,) actuated joints of the chain, the columns of ``q``.
        s: (K,) path parameter of each sample, non-decreasing in [0, 1].
        q: (K, n) joint angles, rad, within the joint limits.
        p_tip: (K, 3) tool tip by forward kinematics of ``q``, world frame, m.
        phi: (K,) principal axis of ``q`` (sum of the planar angles), rad, for an arm of the
            paper's type; None for any other (it has no principal axis).
        reachable: (K,) bool, whether the path point at ``s`` can be reached (see the module).
        residual_m: (K,) distance from the tool tip to the path point at ``s``, m.
        branch: ``elbow-up``, ``elbow-down`` or ``n/a``.
        quaternion: (K, 4) the tool's orientation in the world frame by forward kinematics of
            ``q``, unit quaternions ``(x, y, z, w)``, ``w >= 0``.
        orientation_residual_deg: (K,) angle between the tool's orientation and the one the
            path asks at ``s``, degrees (0 where the path asks none).
        metrics: name -> value, see :func:`trajectory_metrics`.
    """

    method: str
    joint_names: tuple[str, ...]
    s: np.ndarray
    q: np.ndarray
    p_tip: np.ndarray
    phi: np.ndarray | None
    reachable: np.ndarray
    residual_m: np.ndarray
    branch: str
    quaternion: np.ndarray
    orientation_residual_deg: np.ndarray
    metrics: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("s", "q", "p_tip", "phi", "reachable", "residual_m", "quaternion",
                     "orientation_residual_deg"):
            if getattr(self, name) is None:
                continue
            array = np.array(getattr(self, name), dtype=bool if name == "reachable" else float)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    def __len__(self) -> int:
        return len(self.s)

    def csv_text(self) -> str:
        """The trajectory as CSV text, one row per sample: ``s``, one column per joint (rad),
        the tool point ``x, y, z`` (m) and orientation ``qx, qy, qz, qw`` (world frame),
        ``orientation_residual_deg``, ``phi`` (rad, only for an arm of the paper's type: the
        achieved principal axis), ``reachable`` (0/1), ``residual_m``."""
        header = ["s", *self.joint_names, "x", "y", "z", "qx", "qy", "qz", "qw",
                  "orientation_residual_deg", *(["phi"] if self.phi is not None else []),
                  "reachable", "residual_m"]
        lines = [",".join(header)]
        for k in range(len(self.s)):
            values = [self.s[k], *self.q[k], *self.p_tip[k], *self.quaternion[k],
                      self.orientation_residual_deg[k]]
            if self.phi is not None:
                values.append(self.phi[k])
            row = [repr(float(v)) for v in values]
            row += ["1" if self.reachable[k] else "0", repr(float(self.residual_m[k]))]
            lines.append(",".join(row))
        return "\n".join(lines) + "\n"

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`csv_text` to ``path`` (``traj.csv``; see
        :func:`~somik.config.write_output`)."""
        write_output(path, self.csv_text(), what="trajectory")


def _lattice_q(snapshot: object, chain: Chain) -> np.ndarray:
    q = np.asarray(getattr(snapshot, "q", None), dtype=float)
    if q.ndim != 3 or q.shape[2] != chain.n_joints:
        raise SomikError(
            f"snapshot q must have shape (rows, cols, {chain.n_joints}) for joints "
            f"{', '.join(chain.joint_names)}; got {q.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise SomikError("snapshot q holds non-finite joint angles")
    return q.reshape(-1, chain.n_joints)


def read_out(
    snapshot: object,
    chain: Chain,
    path: PtpPath,
    readout: ReadoutConfig,
    should_stop: Callable[[], bool] | None = None,
    model: ArmModel | None = None,
) -> Trajectory:
    """A trained lattice as one continuous joint trajectory along the path.

    Args:
        snapshot: a :class:`~somik.som.Snapshot` (its ``q (rows, cols, n)`` is read).
        chain: the arm the lattice was trained for.
        path: the PTP path.
        readout: method (a name of :data:`~somik.readout_methods.READOUTS`), number of
            samples and refinement settings.
        should_stop: asked between the readout's parts and during the refinement (at least
            every few tens of milliseconds); when it returns True the readout ends by raising
            :class:`~somik.errors.Stopped`.
        model: the arm model the lattice was learned with; default the snapshot's
            (``snapshot.model``). A lattice made by hand (no model) needs it given.

    Returns:
        The :class:`Trajectory` with its metrics (see :func:`trajectory_metrics`).
    """
    Q = _lattice_q(snapshot, chain)
    if model is None:
        model = getattr(snapshot, "model", None)
    if model is None:
        raise SomikError("read_out needs the arm model the lattice was learned with: the "
                         "snapshot has none, give model=")
    view = model.readout_view()
    neurons = view.neurons(model.from_joint(Q), path, readout, should_stop)
    stop_if_asked(should_stop, "readout")
    result = READOUTS[readout.method](view, neurons, path, readout, should_stop)
    t, q = result.targets, result.q
    stop_if_asked(should_stop, "readout")  # 100,000 samples: each part below 20-100 ms
    p_tip = view.chain.tool_path(q, should_stop, what="readout")
    stop_if_asked(should_stop, "readout")
    quaternion = view.orientation(q)
    stop_if_asked(should_stop, "readout")
    orientation_residual_deg = view.orientation_residual_deg(q, t)
    stop_if_asked(should_stop, "readout")
    traj = Trajectory(
        method=readout.method,
        joint_names=chain.joint_names,
        s=t.s,
        q=q,
        p_tip=p_tip,
        phi=view.phi(q),
        reachable=result.reachable,
        residual_m=np.linalg.norm(p_tip - t.p_world, axis=1),
        branch=BRANCH_NAMES[neurons.branch],
        quaternion=quaternion,
        orientation_residual_deg=orientation_residual_deg,
        metrics={},
    )
    stop_if_asked(should_stop, "readout")
    metrics = trajectory_metrics(traj, view.phi_target(t), t.R_world_tool is not None)
    stop_if_asked(should_stop, "readout")
    metrics.update(_lattice_metrics(snapshot, neurons))
    metrics.update(result.counts)
    metrics["branch_sign"] = float(neurons.branch)
    traj.metrics.update(metrics)
    return dataclasses.replace(traj, q=model.to_joint(traj.q))


# --------------------------------------------------------------------------------------------
# Metrics


def trajectory_metrics(
    traj: Trajectory, phi_target: np.ndarray | None, orientation: bool = False
) -> dict[str, float]:
    """Accuracy and smoothness of a trajectory.

    Keys: ``samples``; ``tip_error_p50_m``, ``tip_error_p95_m``, ``tip_error_max_m``, (planar
    arm, ``phi_target (K,)`` given) ``phi_error_p95_deg``, ``phi_error_max_deg`` and (the path
    asks an ``orientation``) ``orientation_error_p95_deg``, ``orientation_error_max_deg`` over
    the reachable samples (absent if none is); ``tip_error_all_p95_m`` and
    ``tip_error_all_max_m`` over all samples, the unreachable ones included (shown beside the
    reachable ones' figures, so that no sample is dropped silently); ``unreachable_fraction``
    of the samples; ``max_unreachable_residual_m``; ``max_joint_step_rad``, the largest change
    of any joint between consecutive samples.
    """
    out: dict[str, float] = {"samples": float(len(traj))}
    reach = traj.reachable
    if len(traj):
        out["tip_error_all_p95_m"] = float(np.percentile(traj.residual_m, 95))
        out["tip_error_all_max_m"] = float(np.max(traj.residual_m))
    if np.any(reach):
        err = traj.residual_m[reach]
        out["tip_error_p50_m"] = float(np.percentile(err, 50))
        out["tip_error_p95_m"] = float(np.percentile(err, 95))
        out["tip_error_max_m"] = float(np.max(err))
        if phi_target is not None:
            e_phi = np.degrees(np.abs(wrap_pi(traj.phi - phi_target)))[reach]
            out["phi_error_p95_deg"] = float(np.percentile(e_phi, 95))
            out["phi_error_max_deg"] = float(np.max(e_phi))
        if orientation:
            e_rot = traj.orientation_residual_deg[reach]
            out["orientation_error_p95_deg"] = float(np.percentile(e_rot, 95))
            out["orientation_error_max_deg"] = float(np.max(e_rot))
    out["unreachable_fraction"] = float(np.mean(~reach)) if len(traj) else 0.0
    out["max_unreachable_residual_m"] = (
        float(np.max(traj.residual_m[~reach])) if np.any(~reach) else 0.0
    )
    steps = np.abs(np.diff(traj.q, axis=0))
    out["max_joint_step_rad"] = float(np.max(steps)) if steps.size else 0.0
    return out


def _lattice_metrics(snapshot: object, lat: Neurons) -> dict[str, float]:
    """Metrics of the lattice itself (the same for every readout method): the SOM's own
    ``quantisation_error_m``, ``topographic_error`` and ``dead_units`` (neurons that win none of
    the engine's evaluation samples, at least 4 per neuron), every neuron's tip distance from
    the path (p50, p90, max; ``neurons_within_1cm_fraction``, the share within
    :data:`NEAR_PATH_M`), ``coverage``, ``waypoint_max_gap_s`` and ``waypoint_spacing_cv``."""
    out: dict[str, float] = {}
    # the lattice's own figures, measured by the SOM on its evaluation samples
    for name, key in (("quantisation_error", "quantisation_error_m"),
                      ("topographic_error", "topographic_error"), ("dead_units", "dead_units")):
        value = getattr(snapshot, name, None)
        if value is not None:
            out[key] = float(value)
    out["neurons"] = float(len(lat.s))
    out["neuron_path_distance_p50_m"] = float(np.percentile(lat.dist, 50))
    out["neuron_path_distance_p90_m"] = float(np.percentile(lat.dist, 90))
    out["neuron_path_distance_max_m"] = float(np.max(lat.dist))
    out["neurons_within_1cm_fraction"] = float(np.mean(lat.dist <= NEAR_PATH_M))
    s = np.sort(lat.s)
    out["coverage"] = float(s[-1] - s[0])
    gaps = np.diff(np.concatenate([[0.0], s, [1.0]]))
    out["waypoint_max_gap_s"] = float(np.max(gaps))
    inner = np.diff(s)
    mean = float(np.mean(inner)) if inner.size else 0.0
    out["waypoint_spacing_cv"] = float(np.std(inner) / mean) if mean > 0 else 0.0
    return out
