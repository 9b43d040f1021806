"""The second run of a comparison in the 3D view: its lattice, learned path, arm, trail and the
path, under one frame node that places it beside the first run (along the arm plane's normal)
or over it, and a label over each run naming its schedule in the run's colour.

Scene tree (every node under ``/compare``, so one position moves them all)::

    /compare                          the second run's placement
    /compare/path/line                the PTP line (a copy: the first's is at the origin)
    /compare/som/tips, /compare/som/edges   the lattice, in the second run's colour
    /compare/trajectory/line          its learned path
    /compare/arm                      its arm (the URDF's meshes) or /compare/arm_skeleton
    /compare/track/reference, /compare/track/trail   its tracking run
    /compare/label, /compare_first_label   the two runs' names

Like :mod:`somik.app.scene`, nodes are made once and updated in place; the session's
:meth:`~somik.app.scene.SessionScene.frame` wraps the updates.
"""

from __future__ import annotations

import math

import numpy as np
import viser

from .arm_drawing import ArmDrawing, ArmView
from .scene import lattice_edges, polyline_segments

FIRST_COLOR = (31, 119, 180)
"""The first run's colour (its label, its plot lines): blue."""
SECOND_COLOR = (230, 110, 0)
"""The second run's colour (its lattice, label and plot lines): orange."""
SECOND_ARM_RGBA = (1.0, 0.55, 0.1, 0.85)
SECOND_TRAIL_COLOR = (200, 60, 0)
PATH_COLOR = (40, 40, 40)
REFERENCE_COLOR = (120, 120, 120)


def hex_color(rgb: tuple[int, int, int]) -> str:
    """``#rrggbb`` of an RGB colour (a plot's stroke)."""
    return "#" + "".join(f"{c:02x}" for c in rgb)


def beside(azimuth: float, distance: float) -> np.ndarray:
    """Where the second run is drawn, (3,) m: ``distance`` along the normal of the arm plane
    at ``azimuth`` (rad), so the two arms stand side by side and a camera facing the plane
    sees both (on the paper's path, the arm plane is x-z and the second run stands at +y)."""
    return np.array([-math.sin(azimuth), math.cos(azimuth), 0.0]) * distance


class CompareScene:
    """The nodes of the second run (see the module's docstring).

    Args:
        client: The browser tab.
        drawing: The arm's joint tree and meshes, or None (a line skeleton is drawn).
        joint_names: Actuated joints, chain order.
        size: The markers' size relative to the bundled arm's.
    """

    def __init__(self, client: viser.ClientHandle, drawing: ArmDrawing | None,
                 joint_names: tuple[str, ...], size: float = 1.0) -> None:
        scene = client.scene
        self.size = size
        zero = np.zeros((1, 2, 3), np.float32)
        self.root = scene.add_frame("/compare", show_axes=False)
        self.path_line = scene.add_line_segments(
            "/compare/path/line", zero, PATH_COLOR, thickness=0.004 * size)
        self.tips = scene.add_point_cloud(
            "/compare/som/tips", np.zeros((1, 3), np.float32), SECOND_COLOR,
            point_size=0.012 * size, point_shape="circle", precision="float32")
        self.edges = scene.add_line_segments(
            "/compare/som/edges", zero, SECOND_COLOR, thickness=0.002 * size)
        self.trajectory = scene.add_line_segments(
            "/compare/trajectory/line", zero, SECOND_TRAIL_COLOR, thickness=0.003 * size,
            visible=False)
        self.arm = (ArmView(client, drawing, joint_names, "/compare/arm", SECOND_ARM_RGBA)
                    if drawing is not None else None)
        self.skeleton = scene.add_line_segments(
            "/compare/arm_skeleton", zero, SECOND_COLOR, thickness=0.01 * size,
            visible=drawing is None)
        self.reference = scene.add_line_segments(
            "/compare/track/reference", zero, REFERENCE_COLOR, thickness=0.004 * size,
            visible=False)
        self.trail = scene.add_line_segments(
            "/compare/track/trail", zero, SECOND_TRAIL_COLOR, thickness=0.012 * size,
            visible=False)
        self.label = scene.add_label("/compare/label", "", font_screen_scale=1.3,
                                     anchor="bottom-center")
        self.first_label = scene.add_label("/compare_first_label", "", font_screen_scale=1.3,
                                           anchor="bottom-center")
        self._edges = np.zeros((0, 2), np.int64)
        self._shape: tuple[int, int] | None = None

    def remove(self) -> None:
        """Remove every node of the second run."""
        for node in (self.root, self.first_label):
            node.remove()

    def place(self, offset: np.ndarray) -> None:
        """Draw the second run at ``offset (3,)`` m from the first (zeros: overlaid)."""
        self.root.position = tuple(float(v) for v in offset)

    def name(self, first: str, second: str, p_first: np.ndarray, p_second: np.ndarray) -> None:
        """Label the runs ``first`` and ``second`` at ``p_first``, ``p_second (3,)`` (each in
        its run's own frame: over its arm)."""
        self.first_label.text = f"① {first} (blue)"
        self.first_label.position = tuple(float(v) for v in p_first)
        self.label.text = f"② {second} (orange)"
        self.label.position = tuple(float(v) for v in p_second)

    def show_path(self, p_start: np.ndarray, p_end: np.ndarray) -> None:
        """The PTP line from ``p_start`` to ``p_end (3,)`` m."""
        self.path_line.points = np.array([[p_start, p_end]], np.float32)

    def show_lattice(self, p_tip: np.ndarray) -> None:
        """The lattice's tool tips ``(rows, cols, 3)`` m, joined along its rows and columns."""
        rows, cols, _ = p_tip.shape
        if self._shape != (rows, cols):
            self._shape = (rows, cols)
            self._edges = lattice_edges(rows, cols)
        tips = np.ascontiguousarray(p_tip.reshape(-1, 3), np.float32)
        self.tips.points = tips
        if len(self._edges):
            self.edges.points = tips[self._edges]
        self.edges.visible = bool(len(self._edges))

    def show_trajectory(self, p_tip: np.ndarray | None) -> None:
        """The learned path through ``p_tip (K, 3)``; None hides it."""
        if p_tip is not None:
            self.trajectory.points = polyline_segments(p_tip)
        self.trajectory.visible = p_tip is not None

    def show_arm(self, q: np.ndarray, skeleton: np.ndarray) -> None:
        """Pose the arm at ``q (n,)`` rad (``skeleton (n+2, 3)``: its joint origins, drawn for
        an arm without meshes)."""
        if self.arm is not None:
            self.arm.show(q)
        else:
            self.skeleton.points = polyline_segments(skeleton)

    def show_tracking(self, p_reference: np.ndarray | None, p_trail: np.ndarray | None) -> None:
        """Reference tip path (K, 3) and the tracked tip's trail so far (k, 3); None hides."""
        if p_reference is not None:
            self.reference.points = polyline_segments(p_reference)
        if p_trail is not None:
            self.trail.points = polyline_segments(p_trail)
        self.reference.visible = p_reference is not None
        self.trail.visible = p_trail is not None
