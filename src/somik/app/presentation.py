"""Presentation mode's camera: head-on to the arm's plane, the arm and the path filling a set
share of the view's height, framed again whenever the view changes size."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from somik.experiment import Experiment

from .scene import SessionScene
from .view import head_on_camera


def framed_points(exp: Experiment, scene: SessionScene, poses: list[np.ndarray],
                  skeleton: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """What presentation mode frames, ``(P, 3)`` m: the arm at each of ``poses`` (rad), its
    joints (``skeleton(q)``) and meshes, and the path's ends with its axis arrows."""
    arm = scene.arm
    return np.concatenate([
        *(skeleton(q) for q in poses),
        *(arm.world_points(q) for q in poses if arm is not None),
        exp.path.point(np.array([0.0, 1.0])), scene.axis_arrows.points.reshape(-1, 3),
    ])


def facing_azimuth(exp: Experiment) -> float:
    """The direction (rad about the world z axis) of the vertical plane through the z axis and
    the path's middle: the arm plane of an arm whose waist turns about that axis.
    ``exp.azimuth()`` (the waist angle facing the path) is taken for a path whose middle is
    on the axis; it is that plane's direction for the bundled arm alone."""
    middle = exp.path.point(np.array([0.5]))[0]
    if np.hypot(middle[0], middle[1]) > 1e-6:
        return math.atan2(middle[1], middle[0])
    return exp.azimuth()


class Framing:
    """Frames one tab's camera for presentation mode and remembers for which view size.

    Args:
        client: The tab.
        fill: Share of the view's height the arm and the path fill.
        panel_px: The GUI panel's width, px (the part of the view it leaves is framed).
    """

    def __init__(self, client: viser.ClientHandle, fill: float, panel_px: float) -> None:
        self.client = client
        self.fill = fill
        self.panel_px = panel_px
        self.size: tuple[int, int] | None = None
        """The view's size (px) when the camera was framed last (None: never)."""

    def resized(self, camera: Any) -> bool:
        """Whether the camera ``camera`` reports is of a view another size than the one
        framed last."""
        return (camera.image_width, camera.image_height) != self.size

    def frame(self, points: np.ndarray, azimuth: float) -> None:
        """Point the camera head-on at the plane of ``azimuth`` (rad), ``points (P, 3)``
        filling ``fill`` of the view's height in the part the panel leaves, for the view's size
        and field of view as the tab last reported them (before its first report, nothing:
        that report frames it)."""
        camera = self.client.camera
        try:
            width, height, fov = camera.image_width, camera.image_height, camera.fov
        except AssertionError:  # viser 1.1: the tab has not reported its camera yet
            return
        if width <= 0 or height <= 0:
            return
        self.size = (width, height)
        fov = fov if fov > 0 else math.radians(50.0)  # viser's default view
        left = max(0.3, 1.0 - self.panel_px / width)
        position, look_at = head_on_camera(points, azimuth, fov, width / height, self.fill,
                                           left)
        camera.up_direction = (0.0, 0.0, 1.0)
        camera.position = tuple(map(float, position))  # moves look_at along with it
        camera.look_at = tuple(map(float, look_at))
