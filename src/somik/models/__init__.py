"""Arm models: what a neuron of the SOM holds and learns for one chain, and how it is read out.

:func:`model_for` is the one place that classifies an arm; the SOM (:mod:`somik.som`), the
readouts (:mod:`somik.readout`), the figures and the app take the model it returns and ask it,
never the arm's type. The protocol is :class:`~somik.models.base.ArmModel`
(docs/architecture.md lists each method with its shapes, frames and units):

- :class:`~somik.models.planar.PlanarModel`: the paper's arm type, eqs. (7)-(10);
- :class:`~somik.models.point.PointModel`: any serial chain, the tool point only;
- :class:`~somik.models.pose.PoseModel`: any serial chain, the tool's point and orientation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from somik.models.base import ArmModel, Neurons, Targets
from somik.models.paper import paper_drive
from somik.models.planar import PlanarModel, PlanarTargets
from somik.models.point import PointModel
from somik.models.pose import PoseModel, PoseTargets
from somik.robot import Chain, paper_arm

if TYPE_CHECKING:
    from somik.config import LearningConfig
    from somik.path import PtpPath

__all__ = [
    "MODEL_OPTIONS", "ArmModel", "Neurons", "PlanarModel", "PlanarTargets", "PointModel",
    "PoseModel", "PoseTargets", "Targets", "model_for", "paper_drive",
]


MODEL_OPTIONS: tuple[str, ...] = ("orient", "orientation_weight_m_per_rad")
"""The fields of :class:`~somik.config.LearningConfig` that :func:`model_for` reads (the rest,
the lattice, the schedule, the seed, do not change which model learns): what a memo of models
tells learning options apart by (:meth:`somik.arms.ArmSetup.model`)."""


def model_for(chain: Chain, path: PtpPath | None, learning: LearningConfig) -> ArmModel:
    """The model of ``chain`` learning ``path`` with ``learning``'s options; ``path`` None is
    a path not chosen yet, which gives no orientation (:func:`somik.arms.default_path` builds a
    foreign arm's default path for the model this gives).

    The rules, in order:

    1. the path gives the tool's orientation and ``learning`` learns it: the pose model (any
       chain; one that cannot reach an orientation gets the nearest, its residual reported);
    2. an arm of the paper's type (:func:`somik.robot.paper_arm`): :class:`PlanarModel`;
    3. a chain of 6 or more joints that learns orientation: the pose model, the tool keeping
       the orientation it has at the arm's home pose along the path;
    4. any other chain: :class:`PointModel` (the tool point only).

    Rules 1 and 3 are :func:`_pose_model` (:class:`PoseModel`).
    """
    arm = paper_arm(chain)
    pose = _pose_model(chain, path, learning, planar=arm is not None)
    if pose is not None:
        return pose
    if arm is not None:
        return PlanarModel(chain, arm)
    return PointModel(chain)


def _pose_model(
    chain: Chain, path: PtpPath | None, learning: LearningConfig, planar: bool
) -> ArmModel | None:
    """Rules 1 and 3 of :func:`model_for`: the pose model when they apply, else None."""
    if learning.orient == "none":
        return None
    oriented = path is not None and path.has_orientation
    if oriented or (not planar and chain.n_joints >= 6):
        return PoseModel(chain, learning.orientation_weight_m_per_rad)
    return None
