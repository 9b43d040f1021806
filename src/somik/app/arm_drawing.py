"""The URDF arm as scene nodes, prepared once per server and posed by each tab on its own.

viser's URDF helper poses the yourdfpy model it draws and reads its transforms back, so every
tab of a server posing one shared model had to take turns under one lock (with 20 tabs the wait
reached 80 ms a pose). :class:`ArmDrawing` reads from the model, once, what a drawing needs: the
joint tree (each joint's fixed origin, axis, type and mimic rule) and each link's meshes (already
placed in its link frame, exported once). A tab's view then poses its own copy of the frames
from joint angles with somik's own kinematics: one joint frame per URDF joint, named by its chain
of links as viser's helper names them, with the rotation (or translation) of the joint's value
composed onto its origin. Nothing is shared while posing, so no lock is needed.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.transforms as tf


@dataclass(frozen=True, eq=False)
class ArmDrawing:
    """What drawing the arm needs, read once from a yourdfpy model (arrays read-only).

    ``J`` is the number of URDF joints (fixed ones included), in the model's order.
    """

    frame_names: tuple[str, ...]
    """(J,) scene path of each joint's child link below the arm's root (``link1/link2``)."""
    joint_names: tuple[str, ...]
    """(J,) the URDF joint of each frame."""
    wxyz_origin: np.ndarray
    """(J, 4) rotation of each joint's origin (its frame at value 0 in its parent's)."""
    p_origin: np.ndarray
    """(J, 3) translation of each joint's origin, m."""
    axes: np.ndarray
    """(J, 3) unit joint axes in the joint frame (zero for fixed joints)."""
    kind: np.ndarray
    """(J,) 0 fixed, 1 rotation about the axis (revolute, continuous), 2 translation along it
    (prismatic)."""
    driver: tuple[str | None, ...]
    """(J,) the joint whose value moves this one (itself, or the joint it mimics), or None."""
    multiplier: np.ndarray
    """(J,) value = multiplier * driver's value + offset (1 and 0 unless it mimics)."""
    offset: np.ndarray
    glb: tuple[tuple[str, bytes], ...]
    """Each mesh: (scene path below the arm's root, GLB with its own colours, in place)."""
    simple: tuple[tuple[str, np.ndarray, np.ndarray], ...]
    """Each mesh: (scene path, vertices (V, 3) float32, faces (F, 3)) for a one-colour copy."""

    @classmethod
    def from_model(cls, model: Any) -> ArmDrawing:
        """Read a yourdfpy model with its visual scene (``load_meshes=True``)."""
        scene = model.scene
        parents = scene.graph.transforms.parents
        base = scene.graph.base_frame

        def path(node: str) -> str:
            names = []
            while node != base and node in parents:
                names.append(node)
                node = parents[node]
            if node != base:  # a root link the scene graph does not join to its base frame
                names.append(node)
            return "/".join(reversed(names))

        frames, names, wxyz, pos, axes, kinds, drivers, mult, off = ([] for _ in range(9))
        for joint in model.joint_map.values():
            T = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
            frames.append(path(joint.child))
            names.append(joint.name)
            wxyz.append(tf.SO3.from_matrix(T[:3, :3]).wxyz)
            pos.append(T[:3, 3])
            moving = {"revolute": 1, "continuous": 1, "prismatic": 2}.get(joint.type, 0)
            axis = np.zeros(3) if joint.axis is None else np.asarray(joint.axis, dtype=float)
            norm = float(np.linalg.norm(axis))
            axes.append(axis / norm if moving and norm > 0 else np.zeros(3))
            kinds.append(moving if norm > 0 else 0)
            mimic = joint.mimic
            drivers.append(None if not moving else mimic.joint if mimic else joint.name)
            mult.append(float(mimic.multiplier or 1.0) if mimic else 1.0)
            off.append(float(mimic.offset or 0.0) if mimic else 0.0)
        glb, simple = [], []
        for node in scene.graph.nodes_geometry:  # by node: a mesh's own name may differ
            _, geometry = scene.graph.get(node)
            placed = scene.geometry[geometry].copy()
            placed.apply_transform(model.get_transform(node, parents[node]))
            with io.BytesIO() as buffer:
                placed.export(buffer, file_type="glb")
                glb.append((path(node), buffer.getvalue()))
            simple.append((path(node), np.asarray(placed.vertices, np.float32),
                           np.asarray(placed.faces)))  # fmt: skip
        drawing = cls(
            tuple(frames), tuple(names), np.array(wxyz, float).reshape(-1, 4),
            np.array(pos, float).reshape(-1, 3), np.array(axes, float).reshape(-1, 3),
            np.array(kinds, int), tuple(drivers), np.array(mult, float), np.array(off, float),
            tuple(glb), tuple(simple),
        )  # fmt: skip
        for array in (drawing.wxyz_origin, drawing.p_origin, drawing.axes, drawing.kind,
                      drawing.multiplier, drawing.offset):  # fmt: skip
            array.setflags(write=False)
        return drawing

    def local_poses(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each joint frame in its parent's, ``(wxyz (J, 4), position (J, 3))``, for the joint
        values ``values (J,)`` (rad or m; ignored for fixed joints)."""
        half = 0.5 * np.where(self.kind == 1, values, 0.0)
        motion = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * self.axes], 1)
        w0, v0 = self.wxyz_origin[:, :1], self.wxyz_origin[:, 1:]
        w1, v1 = motion[:, :1], motion[:, 1:]
        wxyz = np.concatenate([w0 * w1 - np.sum(v0 * v1, 1, keepdims=True),
                               w0 * v1 + w1 * v0 + np.cross(v0, v1)], 1)  # fmt: skip
        shift = np.where(self.kind == 2, values, 0.0)[:, None] * self.axes
        R0 = tf.SO3(self.wxyz_origin).as_matrix()
        return wxyz, self.p_origin + np.einsum("jab,jb->ja", R0, shift)

    def world_points(self, values: np.ndarray, per_mesh: int = 200) -> np.ndarray:
        """Points of every mesh in the arm's root frame for the joint values ``values (J,)``,
        ``(P, 3)`` m: up to ``per_mesh`` of each mesh's vertices (what the arm covers, to frame
        it; none for an arm without meshes)."""
        wxyz, position = self.local_poses(values)
        rotation = tf.SO3(wxyz).as_matrix()
        local = {name: (rotation[k], position[k]) for k, name in enumerate(self.frame_names)}
        world: dict[str, tuple[np.ndarray, np.ndarray]] = {"": (np.eye(3), np.zeros(3))}

        def pose(path: str) -> tuple[np.ndarray, np.ndarray]:
            if path not in world:  # the parent's pose, then this frame's in it
                R_parent, p_parent = pose(path.rpartition("/")[0])
                R, p = local.get(path, (np.eye(3), np.zeros(3)))
                world[path] = (R_parent @ R, R_parent @ p + p_parent)
            return world[path]

        points = [np.zeros((0, 3))]
        for name, vertices, _ in self.simple:
            R, p = pose(name)
            step = max(1, len(vertices) // per_mesh)
            points.append(vertices[::step].astype(float) @ R.T + p)
        return np.concatenate(points)


class ArmView:
    """One drawing of the arm under ``root``, posed by joint angles (its own frames: tabs and
    views never wait for each other).

    Args:
        client: The browser tab (its ``scene``).
        drawing: The arm's joint tree and meshes (:class:`ArmDrawing`).
        joint_names: Actuated joints of the chain (the order of ``q``); the other moving URDF
            joints stay at 0 (or follow the chain joint they mimic).
        root: Scene node under which the arm is drawn.
        rgba: One colour with opacity for every mesh (the ghost), or None for the URDF's own.
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        drawing: ArmDrawing,
        joint_names: tuple[str, ...],
        root: str,
        rgba: tuple[float, float, float, float] | None = None,
    ) -> None:
        self._drawing = drawing
        index = {name: k for k, name in enumerate(joint_names)}
        self._source = np.array([index.get(d, -1) if d else -1 for d in drawing.driver])
        moving = self._source >= 0
        self._turning = np.flatnonzero(moving & (drawing.kind == 1))  # only wxyz changes
        self._sliding = np.flatnonzero(moving & (drawing.kind == 2))  # only position changes
        scene = client.scene
        self.root = scene.add_frame(root, show_axes=False)
        visual = f"{root}/visual"
        scene.add_frame(visual, show_axes=False)
        wxyz, position = drawing.local_poses(self._values(np.zeros(len(joint_names))))
        self.frames = [  # one frame per URDF joint, in ArmDrawing's order
            scene.add_frame(f"{visual}/{name}", show_axes=False, wxyz=w, position=p)
            for name, w, p in zip(drawing.frame_names, wxyz, position, strict=True)
        ]
        if rgba is None:
            for name, glb in drawing.glb:
                scene.add_glb(f"{visual}/{name}", glb)
        else:
            for name, vertices, faces in drawing.simple:
                scene.add_mesh_simple(f"{visual}/{name}", vertices, faces, color=rgba[:3],
                                      opacity=rgba[3])  # fmt: skip

    def _values(self, q: np.ndarray) -> np.ndarray:
        """Every URDF joint's value for the chain's ``q (n,)``."""
        d = self._drawing
        driven = np.where(self._source >= 0, np.asarray(q, float)[np.maximum(self._source, 0)], 0)
        return np.where(self._source >= 0, d.multiplier * driven + d.offset, 0.0)

    def show(self, q: np.ndarray) -> None:
        """Pose the arm: ``q (n,)`` joint angles, rad, in chain order (only what joints move is
        sent: a revolute joint's frame turns about its fixed origin, a prismatic one's slides
        without turning)."""
        wxyz, position = self._drawing.local_poses(self._values(q))
        for k in self._turning:
            self.frames[k].wxyz = wxyz[k]
        for k in self._sliding:
            self.frames[k].position = position[k]

    def world_points(self, q: np.ndarray) -> np.ndarray:
        """Points of the arm's meshes at ``q (n,)`` (rad, chain order) in the world, ``(P, 3)``
        m (see :meth:`ArmDrawing.world_points`)."""
        return self._drawing.world_points(self._values(q))

    @property
    def visible(self) -> bool:
        """Whether the arm is drawn."""
        return self.root.visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self.root.visible = value
