"""The 3D scene of one session: every node is created once and owns its handle.

Like viser's ``extras/_urdf.py``, each class here creates its scene nodes in ``__init__`` and
updates them in place afterwards, by reassigning ``.points`` / ``.colors`` / ``.position``; the
session wraps each update in :meth:`SessionScene.frame` (``client.atomic()``), so a browser never
draws half a frame. Nothing here computes learning or dynamics: the scene draws the arrays the
computation layers return (world frame, metres).

Scene tree::

    /grid                 ground grid
    /arm, /ghost          the URDF arm (viser's URDF helper) and a translucent reference ghost
    /ghost_skeleton       line skeleton of the reference pose (visible even without meshes)
    /path/line            the PTP line; /path/unreachable its points out of reach
    /path/start, /path/end  transform controls (translation only)
    /path/axis            principal-axis arrows at both ends
    /workspace            reachable outline of the tool tip in the arm plane
    /som/tips, /som/edges         the lattice: one point cloud, one line-segments node
    /som/edge_mesh        a large lattice's edges in its compact frame (see show_lattice)
    /som/wrist, /som/wrist_edges  the wrist lattice (optional)
    /som/neighbourhood, /som/bmu  the best-matching unit and the lattice edges of its neighbourhood
    /som/target           the path point drawn in the last step (what the units compete for)
    /trajectory/line, /trajectory/waypoints   the learned path (the waypoints: small
                          octahedra, solid, so they stand over the lattice's flat dots)
    /track/reference, /track/trail            tracking: reference tip path and actual tip trail

The **Show** checkboxes hide groups of these nodes (:data:`SHOW_GROUPS`): a node is visible
when it has something to show and its group is shown, so hiding never loses what is drawn and
learning and tracking keep updating hidden nodes.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import numpy as np
import viser

from somik.orientation import matrix_to_quaternion

from .arm_drawing import ArmDrawing, ArmView
from .recording import Recorder
from .viser_bridge import connection

# Colours (RGB 0-255) of the scene elements.
PATH_COLOR = (40, 40, 40)
UNREACHABLE_COLOR = (150, 0, 0)
AXIS_COLOR = (250, 140, 0)
WORKSPACE_COLOR = (60, 150, 60)
BMU_COLOR = (255, 0, 0)
TARGET_COLOR = (0, 0, 0)
NEIGHBOURHOOD_COLOR = (255, 200, 0)
MOVE_COLOR = (170, 90, 0)
TRAJECTORY_COLOR = (20, 90, 220)
WAYPOINT_COLOR = (0, 0, 0)
"""Black: no neuron has it (every lattice colour is saturated and at least half bright)."""
PAPER_PATH_M = 0.834
"""The paper's path's length, m (the markers' sizes in :data:`MARKERS` are drawn for it)."""
MARKERS: dict[str, dict[str, float]] = {
    "ghost_skeleton": {"thickness": 0.006}, "arm_skeleton": {"thickness": 0.01},
    "path_line": {"thickness": 0.004}, "unreachable": {"point_size": 0.012},
    "start_handle": {"scale": 0.08}, "end_handle": {"scale": 0.08},
    "axis_arrows": {"shaft_radius": 0.004, "head_radius": 0.012, "head_length": 0.03},
    "workspace": {"thickness": 0.003}, "tips": {"point_size": 0.012},
    "edges": {"thickness": 0.002}, "wrist": {"point_size": 0.008},
    "wrist_edges": {"thickness": 0.0015}, "neighbourhood": {"thickness": 0.004},
    "moves": {"thickness": 0.003}, "target": {"point_size": 0.024},
    "bmu": {"point_size": 0.02}, "trajectory_line": {"thickness": 0.003},
    "reference": {"thickness": 0.004}, "trail": {"thickness": 0.012},
}
"""Each marker's sizes (their viser properties) for the bundled arm on the paper's path, m;
drawn times :attr:`SessionScene.size` (see :func:`marker_size`)."""
AXIS_ARROW_M = 0.15
"""The principal-axis arrows' length for the bundled arm on the paper's path, m."""
WAYPOINT_RADIUS_M = 0.0085
"""A waypoint octahedron's corner radius for the bundled arm on the paper's path, m: a little
larger than a neuron's dot (6 mm), and solid, so it stands over the dot of the neuron it is;
small enough that the refined readout's 100 waypoints on the paper's path (8 mm apart) do not
hide the lattice under one black rope."""


def marker_size(reach_scale: float, path_length_m: float) -> float:
    """The markers' size relative to the bundled arm's on the paper's path: the geometric mean
    of the arm's reach scale (its reach over the paper arm's) and the path's length over the
    paper's (taken between an eighth of the reach scale and the reach scale), so a short path
    on a small arm is not lost inside its own markers; rounded to a quarter of a factor 2, so
    dragging a handle resizes them in steps, not at every move."""
    path_scale = min(max(path_length_m / PAPER_PATH_M, reach_scale / 8.0), reach_scale)
    raw = math.sqrt(reach_scale * path_scale)
    return float(2.0 ** (round(4.0 * math.log2(raw)) / 4.0))


def octahedron(radius: float) -> tuple[np.ndarray, np.ndarray]:
    """A regular octahedron of corner radius ``radius`` (m) about the origin: vertices (6, 3)
    float32 and faces (8, 3) uint32, outward."""
    vertices = radius * np.array(
        [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    faces = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                      [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], np.uint32)
    return vertices, faces
EDGE_MESH_COLOR = (110, 110, 110)
REFERENCE_COLOR = (120, 120, 120)
TRAIL_COLOR = (255, 0, 170)
GHOST_RGBA = (0.35, 0.6, 1.0, 0.3)
GHOST_COLOR_RGB = (90, 150, 255)

SHOW_GROUPS: dict[str, tuple[str, ...]] = {
    "Lattice": ("tips", "bmu", "neighbourhood", "target", "wrist", "moves"),
    "Lattice edges": ("edges", "edge_mesh", "wrist_edges"),
    "Waypoints": ("waypoints", "trajectory_line"),
    "Path": ("path_line", "axis_arrows", "unreachable"),
    "Trail": ("trail", "reference"),
    "Arm": ("arm", "arm_skeleton"),
    "Ghost": ("ghost", "ghost_skeleton"),
    "Workspace": ("workspace",),
    "Handles": ("start_handle", "end_handle"),
}
"""The Show checkboxes (their labels) and the :class:`SessionScene` nodes each one hides."""


def lattice_colors(rows: int, cols: int) -> np.ndarray:
    """Colour of each neuron by its lattice index: hue along the columns, brightness along the
    rows. Returns (rows*cols, 3) uint8, row-major (neuron (i, j) at index i*cols + j)."""
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    hue = (j / max(cols - 1, 1)) * 0.8  # red .. violet, not wrapping back to red
    value = 0.55 + 0.45 * (i / max(rows - 1, 1))
    h6 = hue * 6.0
    k = np.stack([(5 + h6) % 6, (3 + h6) % 6, (1 + h6) % 6], axis=-1)
    rgb = value[..., None] * (1 - 0.85 * np.clip(np.minimum(k, 4 - k), 0, 1))
    return (rgb.reshape(-1, 3) * 255).astype(np.uint8)


def lattice_edges(rows: int, cols: int) -> np.ndarray:
    """Index pairs of the lattice's grid edges, (E, 2) with E = rows*(cols-1) + (rows-1)*cols,
    row-major neuron indices."""
    idx = np.arange(rows * cols).reshape(rows, cols)
    horizontal = np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], axis=1)
    vertical = np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], axis=1)
    return np.concatenate([horizontal, vertical]).astype(np.int64)


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """Segments (K-1, 2, 3) joining consecutive points (K, 3); a single point gives a zero-length
    segment so that the node never becomes empty."""
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(points) < 2:
        p = points[:1] if len(points) else np.zeros((1, 3), np.float32)
        return np.stack([p, p], axis=1)
    return np.stack([points[:-1], points[1:]], axis=1)


FLOAT16_RELATIVE_ERROR = 2.0**-11
"""Most rounding error of a coordinate sent as float16, relative to its size (half a unit in
the last of float16's 10 mantissa bits)."""


def compact_error_m(points: np.ndarray) -> float:
    """The most a coordinate of ``points`` moves when sent as float16 (the compact lattice
    frame), m: ``max |x| * 2**-11`` (and 2**-25 m near 0, float16's subnormal spacing). Within
    1 m of the arm's base that is 0.49 mm; from the default camera (1.4 m away, a 50 degree
    view 1080 pixels high) one pixel is 1.2 mm there, so the error stays under half a pixel."""
    extent = float(np.max(np.abs(points))) if np.size(points) else 0.0
    return max(extent * FLOAT16_RELATIVE_ERROR, 2.0**-25)


def edge_faces(edge_index: np.ndarray) -> np.ndarray:
    """The lattice edges ``(E, 2)`` as the faces of a wireframe mesh, (E, 3) uint32: each edge
    ``(a, b)`` a degenerate triangle ``(a, b, b)``, whose wireframe is the segment a-b alone
    (its third side has no length), so the mesh's vertices are the neurons themselves."""
    edge_index = np.asarray(edge_index, dtype=np.uint32).reshape(-1, 2)
    return np.ascontiguousarray(edge_index[:, [0, 1, 1]])


def yaw_wxyz(azimuth: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``azimuth`` (rad) about the world z axis."""
    return (math.cos(azimuth / 2), 0.0, 0.0, math.sin(azimuth / 2))


class SessionScene:
    """Every node of one session's 3D scene.

    Args:
        client: The browser tab.
        drawing: The arm's joint tree and meshes, or None to draw no meshes.
        joint_names: Actuated joints, chain order.
        shown: Show group label -> shown (see :data:`SHOW_GROUPS`); the session's dict, kept
            across scene rebuilds. Default: every group shown.
        max_frame_bytes: Most bytes of a lattice frame drawn in full; a lattice whose full
            frame is larger is sent compact (see :meth:`show_lattice`).
        reach_scale: The arm's reach over the paper arm's (:attr:`somik.arms.ArmSetup.scale`):
            the grid's size, and with the path's length the markers' (see :meth:`fit_path`).
        path_length_m: The path's length the markers are first sized for, m.
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        drawing: ArmDrawing | None,
        joint_names: tuple[str, ...],
        shown: dict[str, bool] | None = None,
        max_frame_bytes: float = math.inf,
        reach_scale: float = 1.0,
        path_length_m: float = PAPER_PATH_M,
    ) -> None:
        self.client = client
        self.reach_scale = float(reach_scale)
        self.size = size = marker_size(self.reach_scale, path_length_m)
        """The markers' size (points, lines, arrows, handles) relative to those drawn for the
        bundled arm on the paper's path (:func:`marker_size`)."""
        self.max_frame_bytes = float(max_frame_bytes)
        self.compact = False
        """Whether the lattice on screen is sent compact (see :meth:`show_lattice`)."""
        self._buffer = connection(client).get_message_buffer()
        self._queued = -1
        self.shown = shown if shown is not None else dict.fromkeys(SHOW_GROUPS, True)
        self.recorder: Recorder | None = None
        """The recording this scene's frames go into (its clock advances with each frame)."""
        scene = client.scene
        reach = self.reach_scale
        self.grid = scene.add_grid("/grid", width=3.0 * reach, height=3.0 * reach,
                                   cell_size=0.1 * reach, section_size=0.5 * reach)

        def sized(attr: str) -> dict[str, float]:
            return {name: value * size for name, value in MARKERS[attr].items()}

        self.arm: ArmView | None = None
        self.ghost: ArmView | None = None
        if drawing is not None:
            self.arm = ArmView(client, drawing, joint_names, "/arm")
            self.ghost = ArmView(client, drawing, joint_names, "/ghost", GHOST_RGBA)
            self.ghost.visible = False
        zero = np.zeros((1, 2, 3), np.float32)
        self.ghost_skeleton = scene.add_line_segments(
            "/ghost_skeleton", zero, GHOST_COLOR_RGB, **sized("ghost_skeleton"), visible=False
        )
        self.arm_skeleton = scene.add_line_segments(
            "/arm_skeleton", zero, (90, 90, 90), **sized("arm_skeleton"),
            visible=drawing is None,
        )
        self.path_line = scene.add_line_segments(
            "/path/line", zero, PATH_COLOR, **sized("path_line"))
        self.unreachable = scene.add_point_cloud(
            "/path/unreachable", np.zeros((1, 3), np.float32), UNREACHABLE_COLOR,
            **sized("unreachable"), point_shape="square", precision="float32", visible=False,
        )
        # small handles: the principal-axis arrows (0.15 m) and the unreachable marks reach
        # out of them
        self.start_handle = scene.add_transform_controls(
            "/path/start", **sized("start_handle"), disable_rotations=True, depth_test=False
        )
        self.end_handle = scene.add_transform_controls(
            "/path/end", **sized("end_handle"), disable_rotations=True, depth_test=False
        )
        self.axis_arrows = scene.add_arrows(
            "/path/axis", np.zeros((2, 2, 3), np.float32), AXIS_COLOR,
            **sized("axis_arrows"),
        )
        self.workspace = scene.add_line_segments(
            "/workspace", zero, WORKSPACE_COLOR, **sized("workspace"), visible=False
        )
        points = np.zeros((1, 3), np.float32)
        self.tips = scene.add_point_cloud(
            "/som/tips", points, (0, 0, 0), **sized("tips"), point_shape="circle",
            precision="float32",
        )
        self.edges = scene.add_line_segments("/som/edges", zero, (0, 0, 0), **sized("edges"))
        self.edge_mesh = scene.add_mesh_simple(
            "/som/edge_mesh", np.zeros((2, 3), np.float32), np.array([[0, 1, 1]], np.uint32),
            color=EDGE_MESH_COLOR, wireframe=True, visible=False,
        )
        self.wrist = scene.add_point_cloud(
            "/som/wrist", points, (0, 0, 0), **sized("wrist"), point_shape="circle",
            precision="float32", visible=False,
        )
        self.wrist_edges = scene.add_line_segments(
            "/som/wrist_edges", zero, (0, 0, 0), **sized("wrist_edges"), visible=False
        )
        # the neighbourhood is drawn as the lattice edges among the neurons that moved (a
        # yellow mesh), so the neurons keep their own colours inside it
        self.neighbourhood = scene.add_line_segments(
            "/som/neighbourhood", zero, NEIGHBOURHOOD_COLOR, **sized("neighbourhood"), visible=False
        )
        self.moves = scene.add_line_segments(
            "/som/moves", zero, MOVE_COLOR, **sized("moves"), visible=False
        )
        self.target = scene.add_point_cloud(
            "/som/target", points, TARGET_COLOR, **sized("target"), point_shape="sparkle",
            precision="float32", visible=False,
        )
        self.bmu = scene.add_point_cloud(
            "/som/bmu", points, BMU_COLOR, **sized("bmu"), point_shape="circle",
            precision="float32",
        )
        self.trajectory_line = scene.add_line_segments(
            "/trajectory/line", zero, TRAJECTORY_COLOR, **sized("trajectory_line"),
            visible=False,
        )
        # solid octahedra, not flat dots: a waypoint at a neuron stands over its dot from any
        # side (a dot is drawn at its centre's depth, the octahedron's front faces before it)
        vertices, faces = octahedron(WAYPOINT_RADIUS_M * size)
        self.waypoints = scene.add_batched_meshes_simple(
            "/trajectory/waypoints", vertices, faces, np.array([[1.0, 0, 0, 0]], np.float32),
            np.zeros((1, 3), np.float32), batched_colors=WAYPOINT_COLOR, lod="off",
            flat_shading=True, cast_shadow=False, receive_shadow=False, visible=False,
        )
        self.reference = scene.add_line_segments(
            "/track/reference", zero, REFERENCE_COLOR, **sized("reference"), visible=False
        )
        self.trail = scene.add_line_segments(
            "/track/trail", zero, TRAIL_COLOR, **sized("trail"), visible=False
        )
        self._group_of = {attr: g for g, attrs in SHOW_GROUPS.items() for attr in attrs}
        self._content: dict[str, bool] = {}
        for attr in self._group_of:
            node = getattr(self, attr)
            if node is not None:
                self._show(attr, node.visible)
        self._lattice_shape: tuple[int, int] | None = None
        self._edge_index = np.zeros((0, 2), np.int64)
        self._edge_colors = np.zeros((0, 2, 3), np.uint8)
        self.frames = 0
        """Lattice frames drawn (one per :meth:`show_lattice`)."""

    def remove(self) -> None:
        """Remove every node of this scene (the client's scene is empty afterwards)."""
        self.client.scene.reset()

    def _show(self, attr: str, has_content: bool) -> None:
        """Node ``attr`` has something to show (or not); visible if its group is shown too."""
        self._content[attr] = bool(has_content)
        node = getattr(self, attr)
        if node is not None:
            node.visible = bool(has_content) and self.shown[self._group_of[attr]]

    def has_content(self, attr: str) -> bool:
        """Whether node ``attr`` has something to show (shown or hidden by its group)."""
        return self._content.get(attr, False)

    def set_shown(self, group: str, on: bool) -> None:
        """Show or hide the nodes of the Show group ``group`` (a key of :data:`SHOW_GROUPS`)."""
        self.shown[group] = bool(on)
        for attr in SHOW_GROUPS[group]:
            if getattr(self, attr) is not None:
                self._show(attr, self._content.get(attr, False))

    def fit_path(self, length_m: float) -> None:
        """Size the markers for a path ``length_m`` long (:func:`marker_size`); the nodes are
        sent their new sizes only when the size changes."""
        size = marker_size(self.reach_scale, length_m)
        if size == self.size:
            return
        self.size = size
        for attr, sizes in MARKERS.items():
            node = getattr(self, attr)
            for name, value in sizes.items():
                setattr(node, name, value * size)
        self.waypoints.vertices = octahedron(WAYPOINT_RADIUS_M * size)[0]

    @contextlib.contextmanager
    def frame(self) -> Iterator[None]:
        """One atomic scene update: the browser applies everything inside at once, sent at
        once. While recording, also advances the replay clock."""
        if self.recorder is not None:
            self.recorder.tick()
        with self.client.atomic():
            yield
        self._queued = self._buffer.message_counter - 1
        self.client.flush()  # sent now, not at viser's next window (up to 1/60 s later)

    def sent(self) -> bool:
        """Whether everything the last :meth:`frame` queued has left for the tab (viser's send
        loop for this tab has taken it from the tab's buffer). A tab whose send loop lags
        behind (the server's event loop is busy with other tabs, or its network is slow) is
        drawn again only once it has caught up: a frame drawn before would only replace the
        previous one in the buffer, unseen."""
        return self._buffer.generator_cursors.get(self.client.client_id, -1) >= self._queued

    # -- path -------------------------------------------------------------------------------

    def show_path(
        self,
        p_world_start: np.ndarray,
        p_world_end: np.ndarray,
        axis_start: np.ndarray,
        axis_end: np.ndarray,
        unreachable: np.ndarray,
    ) -> None:
        """The PTP line, its handles and principal-axis arrows, and its unreachable points.

        Args:
            p_world_start, p_world_end: (3,) end points, m.
            axis_start, axis_end: (3,) unit principal-axis directions at the two ends.
            unreachable: (U, 3) path points out of reach (U may be 0).
        """
        p0 = np.asarray(p_world_start, np.float32)
        p1 = np.asarray(p_world_end, np.float32)
        self.path_line.points = np.stack([p0, p1])[None]
        self.start_handle.position = tuple(map(float, p0))
        self.end_handle.position = tuple(map(float, p1))
        length = AXIS_ARROW_M * self.size
        self.axis_arrows.points = np.array(
            [[p0, p0 + length * np.asarray(axis_start)], [p1, p1 + length * np.asarray(axis_end)]],
            np.float32,
        )
        if len(unreachable):
            self.unreachable.points = np.asarray(unreachable, np.float32)
        self._show("unreachable", bool(len(unreachable)))

    def set_handle_mode(self, planar: bool, azimuth: float) -> None:
        """Handles move in the arm plane at ``azimuth`` (rad) only, or freely in 3D."""
        wxyz = yaw_wxyz(azimuth) if planar else (1.0, 0.0, 0.0, 0.0)
        axes = (True, False, True) if planar else (True, True, True)
        for handle in (self.start_handle, self.end_handle):
            handle.wxyz = wxyz
            handle.active_axes = axes

    def set_handle_rotation(self, R_world: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Handles that also turn, showing the tool's orientation at the start and the end
        (``R_world``: two (3, 3) rotations, world frame), or that only move (None)."""
        handles = (self.start_handle, self.end_handle)
        for handle in handles:
            handle.disable_rotations = R_world is None
        if R_world is not None:
            for handle, R in zip(handles, R_world, strict=True):
                x, y, z, w = (float(v) for v in matrix_to_quaternion(R))
                handle.wxyz = (w, x, y, z)

    def show_workspace(self, outline_world: np.ndarray | None) -> None:
        """The reachable outline as segments (S, 2, 3) in the world, or None to hide it."""
        if outline_world is None or len(outline_world) == 0:
            self._show("workspace", False)
            return
        self.workspace.points = np.asarray(outline_world, np.float32)
        self._show("workspace", True)

    # -- lattice ----------------------------------------------------------------------------

    def show_lattice(
        self,
        p_tip: np.ndarray,
        p_wrist: np.ndarray,
        bmu: tuple[int, int] | None,
        neighbourhood: np.ndarray | None,
        show_wrist: bool,
        p_world_target: np.ndarray | None = None,
    ) -> None:
        """Draw the lattice.

        Args:
            p_tip: (rows, cols, 3) neuron tool tips, world, m.
            p_wrist: (rows, cols, 3) neuron wrist points, world, m.
            bmu: (row, col) of the last best-matching unit, or None before the first step.
            neighbourhood: (rows, cols) bool, the neurons that moved in the last step, or None
                (drawn as the lattice edges between two of them).
            show_wrist: Also draw the wrist lattice.
            p_world_target: (3,) the path point of the last step (the input the BMU won), m.
        """
        rows, cols, _ = p_tip.shape
        tips = np.ascontiguousarray(p_tip.reshape(-1, 3), dtype=np.float32)
        if self._lattice_shape != (rows, cols):
            colors = lattice_colors(rows, cols)
            self._edge_index = lattice_edges(rows, cols)
            self._edge_colors = colors[self._edge_index] if len(self._edge_index) else colors[:1]
            self._lattice_shape = (rows, cols)
            full_bytes = tips.nbytes + len(self._edge_index) * 2 * tips[:1].nbytes
            self.compact = full_bytes > self.max_frame_bytes
            self.tips.precision = "float16" if self.compact else "float32"
            self.tips.points = tips
            self.tips.colors = colors
            self.wrist.points = np.ascontiguousarray(p_wrist.reshape(-1, 3), np.float32)
            self.wrist.colors = colors
            if len(self._edge_index) and self.compact:
                self.edge_mesh.vertices = tips
                self.edge_mesh.faces = edge_faces(self._edge_index)
            elif len(self._edge_index):
                self.edges.points = tips[self._edge_index]
                self.edges.colors = self._edge_colors
            if len(self._edge_index):
                self.wrist_edges.points = self.wrist.points[self._edge_index]
                self.wrist_edges.colors = self._edge_colors
            has_edges = bool(len(self._edge_index))
            self._show("edges", has_edges and not self.compact)
            self._show("edge_mesh", has_edges and self.compact)
        else:
            self.tips.points = tips
            if len(self._edge_index) and self.compact:
                self.edge_mesh.vertices = tips
            elif len(self._edge_index):
                self.edges.points = tips[self._edge_index]
        self._show("wrist", show_wrist)
        self._show("wrist_edges", show_wrist and bool(len(self._edge_index)))
        if show_wrist:
            wrists = np.ascontiguousarray(p_wrist.reshape(-1, 3), dtype=np.float32)
            self.wrist.points = wrists
            if len(self._edge_index):
                self.wrist_edges.points = wrists[self._edge_index]
        if p_world_target is not None:
            self.target.points = np.asarray(p_world_target, np.float32).reshape(1, 3)
        self._show("target", p_world_target is not None)
        if bmu is None:
            self._show("bmu", False)
            self._show("neighbourhood", False)
        else:
            self.bmu.points = tips[bmu[0] * cols + bmu[1]][None]
            self._show("bmu", True)
            moved = (
                neighbourhood.reshape(-1)[self._edge_index].all(axis=1)
                if neighbourhood is not None and len(self._edge_index)
                else np.zeros(0, dtype=bool)
            )
            if moved.any():
                self.neighbourhood.points = tips[self._edge_index[moved]]
                self._show("neighbourhood", True)
            else:
                self._show("neighbourhood", False)
        self.frames += 1
        if self.recorder is not None:
            self.recorder.nbytes += self.lattice_bytes()

    def lattice_bytes(self) -> int:
        """Bytes of array data one :meth:`show_lattice` sends (points and edges drawn)."""
        nbytes = self.tips.points.nbytes
        nbytes += self.edges.points.nbytes if self.has_content("edges") else 0
        nbytes += self.edge_mesh.vertices.nbytes if self.has_content("edge_mesh") else 0
        if self.has_content("wrist"):
            nbytes += self.wrist.points.nbytes + self.wrist_edges.points.nbytes
        return nbytes

    # -- learned trajectory and tracking -------------------------------------------------------

    def show_trajectory(self, p_tip: np.ndarray | None) -> None:
        """The learned path: the readout's waypoints ``p_tip (K, 3)`` (its trajectory's tool
        tips, in its order) and the line joining them in that order, the one the tracking
        reference follows; None hides both."""
        if p_tip is None:
            self._show("trajectory_line", False)
            self._show("waypoints", False)
            return
        self.trajectory_line.points = polyline_segments(p_tip)
        positions = np.asarray(p_tip, np.float32).reshape(-1, 3)
        self.waypoints.batched_wxyzs = np.tile(np.array([1.0, 0, 0, 0], np.float32),
                                               (len(positions), 1))
        self.waypoints.batched_positions = positions
        self._show("trajectory_line", True)
        self._show("waypoints", True)

    def show_moves(self, p_from: np.ndarray | None, p_to: np.ndarray | None) -> None:
        """Each neuron's move, a segment from ``p_from`` to ``p_to`` (N, 3) m (the neurons that
        moved); None hides them."""
        if p_from is None or p_to is None or not len(p_from):
            self._show("moves", False)
            return
        self.moves.points = np.stack([p_from, p_to], axis=1).astype(np.float32)
        self._show("moves", True)

    def show_arm(self, q: np.ndarray | None, skeleton: np.ndarray | None) -> None:
        """Pose the arm: ``q (n,)`` rad; ``skeleton (n+2, 3)`` its joint origins (drawn when the
        URDF has no meshes); None hides it."""
        if q is not None and self.arm is not None:
            self.arm.show(q)
        elif skeleton is not None:
            self.arm_skeleton.points = polyline_segments(skeleton)
        self._show("arm" if self.arm is not None else "arm_skeleton", q is not None)

    def show_ghost(self, q: np.ndarray | None, skeleton: np.ndarray | None) -> None:
        """The reference pose ``q (n,)`` as a translucent arm and a line skeleton ``(n+2, 3)``;
        None hides it."""
        visible = q is not None
        if self.ghost is not None:
            if q is not None:
                self.ghost.show(q)
            self._show("ghost", visible)
        if skeleton is not None:
            self.ghost_skeleton.points = polyline_segments(skeleton)
        self._show("ghost_skeleton", visible)

    def show_tracking(self, p_reference: np.ndarray | None, p_trail: np.ndarray | None) -> None:
        """Reference tip path (K, 3) and the actual tip trail so far (k, 3); None hides each."""
        if p_reference is not None:
            self.reference.points = polyline_segments(p_reference)
        self._show("reference", p_reference is not None)
        if p_trail is not None:
            self.trail.points = polyline_segments(p_trail)
        self._show("trail", p_trail is not None)

