"""The serial chain of a URDF: batched forward kinematics and the tool point's Jacobian.

:func:`load_chain` reads the serial chain from the root link to a tool frame into a
:class:`Chain`: the actuated (revolute and continuous) joints with their axes, fixed origins
(fixed joints folded in), limits and the inertia of the rigid body each joint moves.
:class:`Chain` computes forward kinematics and the geometric Jacobian of the tool point for a
whole batch of configurations at once (numba kernels, a few microseconds for one
configuration). :func:`end_links` lists the leaves of a URDF's tree that end such a chain.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yourdfpy

from somik._jit import kernel
from somik._twin import python_twin, runnable
from somik.data import bundled_urdf
from somik.errors import SomikError, UrdfError, stop_if_asked
from somik.robot.urdf import MeshWarning, load_urdf_model

DEFAULT_TOOL_FRAME = "tool_tip"
"""The tool frame looked for when none is named; if missing, the chain's last link is used."""

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "fixed")
"""Joint types a chain may contain (revolute and continuous are actuated)."""

# --------------------------------------------------------------------------------------------
# The serial chain


def _listing(names: list[str] | tuple[str, ...], limit: int = 30) -> str:
    shown = ", ".join(names[:limit])
    return shown if len(names) <= limit else f"{shown}, ... ({len(names) - limit} more)"


MAX_OFFSET_M = 1e4
"""Largest offset of a joint from its parent link on a chain, m (real arms: metres at most; an
origin of 1e308 m would overflow every forward kinematics)."""


def _origin(T: np.ndarray | None) -> np.ndarray:
    return np.eye(4) if T is None else np.asarray(T, dtype=float)


@kernel()
def _fk_kernel(
    T_parent_joint: np.ndarray, axes: np.ndarray, T_last_tool: np.ndarray, q: np.ndarray,
    frames: np.ndarray,
) -> None:
    """Fill ``frames (N, n+1, 4, 4)`` with the root-frame transforms for ``q (N, n)``.

    Per joint: ``T <- T @ T_parent_joint[i] @ Rot(axes[i], q_i)``, the rotation by Rodrigues'
    formula ``R = c I + s [a]x + (1 - c) a a^T``; then the tool ``T @ T_last_tool``.
    """
    N, n = q.shape
    A = np.empty((4, 4))
    R = np.empty((3, 3))
    for k in range(N):
        for i in range(n):
            P = T_parent_joint[i]
            if i == 0:  # element by element: a slice assignment compiles ~2.5 s of checks
                for r in range(3):
                    for c in range(4):
                        A[r, c] = P[r, c]
            else:
                prev = frames[k, i - 1]
                for r in range(3):
                    for c in range(4):
                        A[r, c] = (prev[r, 0] * P[0, c] + prev[r, 1] * P[1, c]
                                   + prev[r, 2] * P[2, c] + prev[r, 3] * P[3, c])
            x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
            s, c = np.sin(q[k, i]), np.cos(q[k, i])
            t = 1.0 - c
            R[0, 0] = c + t * x * x
            R[0, 1] = t * x * y - s * z
            R[0, 2] = t * x * z + s * y
            R[1, 0] = t * x * y + s * z
            R[1, 1] = c + t * y * y
            R[1, 2] = t * y * z - s * x
            R[2, 0] = t * x * z - s * y
            R[2, 1] = t * y * z + s * x
            R[2, 2] = c + t * z * z
            T = frames[k, i]
            for r in range(3):
                for cc in range(3):
                    T[r, cc] = A[r, 0] * R[0, cc] + A[r, 1] * R[1, cc] + A[r, 2] * R[2, cc]
                T[r, 3] = A[r, 3]
            T[3, 0] = 0.0
            T[3, 1] = 0.0
            T[3, 2] = 0.0
            T[3, 3] = 1.0
        last = frames[k, n - 1]
        tool = frames[k, n]
        for r in range(3):
            for c in range(4):
                tool[r, c] = (last[r, 0] * T_last_tool[0, c] + last[r, 1] * T_last_tool[1, c]
                              + last[r, 2] * T_last_tool[2, c] + last[r, 3] * T_last_tool[3, c])
        tool[3, 0] = 0.0
        tool[3, 1] = 0.0
        tool[3, 2] = 0.0
        tool[3, 3] = 1.0


@kernel()
def _jacobian_kernel(frames: np.ndarray, axes: np.ndarray, J: np.ndarray) -> None:
    """Fill ``J (N, 6, n)`` from ``frames (N, n+1, 4, 4)``.

    Column i is ``[z_i x (p_tool - p_i); z_i]``, with the root-frame joint axis z_i and origin p_i.
    """
    N = frames.shape[0]
    n = axes.shape[0]
    for k in range(N):
        tool = frames[k, n]
        for i in range(n):
            T = frames[k, i]
            zx = T[0, 0] * axes[i, 0] + T[0, 1] * axes[i, 1] + T[0, 2] * axes[i, 2]
            zy = T[1, 0] * axes[i, 0] + T[1, 1] * axes[i, 1] + T[1, 2] * axes[i, 2]
            zz = T[2, 0] * axes[i, 0] + T[2, 1] * axes[i, 1] + T[2, 2] * axes[i, 2]
            dx = tool[0, 3] - T[0, 3]
            dy = tool[1, 3] - T[1, 3]
            dz = tool[2, 3] - T[2, 3]
            J[k, 0, i] = zy * dz - zz * dy
            J[k, 1, i] = zz * dx - zx * dz
            J[k, 2, i] = zx * dy - zy * dx
            J[k, 3, i] = zx
            J[k, 4, i] = zy
            J[k, 5, i] = zz


def _body_inertia(
    links: list[tuple[yourdfpy.Link, np.ndarray]],
) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, com (3,) and inertia (3, 3) about the com of links given with ``T_body_link``."""
    masses, coms, inertias = [], [], []
    for link, T_body_link in links:
        inertial = link.inertial
        if inertial is None or not inertial.mass:
            continue
        if not (np.isfinite(inertial.mass) and inertial.mass > 0):
            raise UrdfError(f"link {link.name!r} has mass {inertial.mass}; need a mass >= 0")
        T = T_body_link @ _origin(inertial.origin)
        I_link = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia)
        if not (np.isfinite(T).all() and np.isfinite(I_link).all()):
            raise UrdfError(f"link {link.name!r} has a non-finite inertial origin or inertia")
        if np.linalg.eigvalsh(I_link).min() < -1e-9 * max(1.0, float(np.abs(I_link).max())):
            raise UrdfError(
                f"link {link.name!r} has inertia {I_link.tolist()}; it must be positive "
                f"semi-definite (no negative principal moment)"
            )
        masses.append(float(inertial.mass))
        coms.append(T[:3, 3])
        inertias.append(T[:3, :3] @ I_link @ T[:3, :3].T)
    total = float(sum(masses))
    if total <= 0.0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is refused just below
        com = sum(m * c for m, c in zip(masses, coms, strict=True)) / total
        inertia = np.zeros((3, 3))
        for m, c, I in zip(masses, coms, inertias, strict=True):
            d = c - com
            inertia += I + m * (d @ d * np.eye(3) - np.outer(d, d))
    if not (math.isfinite(total) and np.isfinite(com).all() and np.isfinite(inertia).all()):
        names = ", ".join(repr(link.name) for link, _ in links)
        raise UrdfError(
            f"the inertials of link(s) {names} overflow when combined (masses {masses}); "
            f"give masses in kg and inertias in kg m^2 of physical size"
        )
    return total, com, inertia


@dataclass(frozen=True, eq=False)
class Chain:
    """A serial chain of revolute joints read from a URDF (arrays are read-only).

    ``n = n_joints`` actuated joints in chain order; ``frame_names`` are the child link of each
    actuated joint, then the tool frame. All transforms are ``(4, 4)`` homogeneous matrices.
    """

    joint_names: tuple[str, ...]
    frame_names: tuple[str, ...]
    root_link: str
    """The URDF's root link: the frame FK results are expressed in (the world)."""
    axes: np.ndarray
    """(n, 3) unit joint axes in each joint's frame."""
    T_parent_joint: np.ndarray
    """(n, 4, 4) fixed transform from the previous joint's moving frame (the root link for the
    first) to joint i's frame at q_i = 0, fixed joints folded in."""
    T_last_tool: np.ndarray
    """(4, 4) fixed transform from the last joint's moving frame to the tool frame."""
    lower: np.ndarray
    """(n,) lower position limits, rad (-inf for continuous joints)."""
    upper: np.ndarray
    """(n,) upper position limits, rad (inf for continuous joints)."""
    velocity_limit: np.ndarray
    """(n,) rad/s (inf where the URDF gives none)."""
    effort_limit: np.ndarray
    """(n,) N m (inf where the URDF gives none)."""
    mass: np.ndarray
    """(n,) kg of the rigid body moving with each joint (up to the next actuated joint)."""
    com: np.ndarray
    """(n, 3) centre of mass of each body in its joint's moving frame, m."""
    inertia: np.ndarray
    """(n, 3, 3) inertia tensor of each body about its com, in its joint's moving frame."""

    def __post_init__(self) -> None:
        for name in ("axes", "T_parent_joint", "T_last_tool", "lower", "upper",
                     "velocity_limit", "effort_limit", "mass", "com", "inertia"):
            array = np.array(getattr(self, name), dtype=float)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def tool_frame(self) -> str:
        return self.frame_names[-1]

    def _batch(self, q: np.ndarray) -> tuple[np.ndarray, bool]:
        """``q`` as ``(N, n)`` and whether it was one configuration. The kernels always see
        one array type (C-contiguous, writable float64; a read-only or strided ``q`` is copied),
        so numba compiles each of them once per process, whoever calls."""
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        q2 = q[None, :] if single else q
        if q2.ndim != 2 or q2.shape[1] != self.n_joints:
            raise SomikError(
                f"q must have shape (N, {self.n_joints}) or ({self.n_joints},) for joints "
                f"{', '.join(self.joint_names)}; got shape {q.shape}"
            )
        return np.require(q2, np.float64, ("C", "A", "W")), single

    def fk(self, q: np.ndarray, *, compiled: bool = True) -> np.ndarray:
        """Root-frame transforms of ``frame_names``: ``q (N, n) -> (N, n+1, 4, 4)``.

        A single ``q (n,)`` gives ``(n+1, 4, 4)``. ``compiled=False`` runs the kernel's
        Python twin (the same numbers, :mod:`somik._twin`): for a few configurations at
        start-up, which then wait for no compile.
        """
        q2, single = self._batch(q)
        frames = np.empty((q2.shape[0], self.n_joints + 1, 4, 4))
        kernel = runnable(_fk_kernel) if compiled else python_twin(_fk_kernel)
        kernel(self.T_parent_joint, self.axes, self.T_last_tool, q2, frames)
        return frames[0] if single else frames

    def tool_position(self, q: np.ndarray) -> np.ndarray:
        """Root-frame position of the tool point: ``q (N, n) -> (N, 3)`` (or ``(n,) -> (3,)``)."""
        return self.fk(q)[..., -1, :3, 3]

    def tool_path(
        self, q: np.ndarray, should_stop: Callable[[], bool] | None = None,
        block: int = 16384, what: str = "the tool path",
    ) -> np.ndarray:
        """:meth:`tool_position` of many configurations ``q (T, n) -> (T, 3)``, in blocks of
        ``block`` with ``should_stop`` asked before each (the frames of every link are made
        first, so a large batch is long work); the same numbers, each configuration is its own
        forward kinematics. Stopped, it raises ``Stopped("<what> stopped")``."""
        p = np.empty((len(q), 3))
        for a in range(0, len(q), block):
            stop_if_asked(should_stop, what)
            p[a:a + block] = self.tool_position(q[a:a + block])
        return p

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Geometric Jacobian of the tool point: ``q (N, n) -> (N, 6, n)``, rows ``[v; w]``.

        Linear rows v = z_i x (p_tool - p_i) and angular rows w = z_i, with the joint axes
        z_i and origins p_i in the root frame. A single ``q (n,)`` gives ``(6, n)``.
        """
        q2, single = self._batch(q)
        J = np.empty((q2.shape[0], 6, self.n_joints))
        runnable(_jacobian_kernel)(self.fk(q2), self.axes, J)
        return J[0] if single else J


def _limits(joint: yourdfpy.Joint) -> tuple[float, float, float, float]:
    """(lower, upper, velocity, effort) of an actuated joint; inf where none is given.

    Continuous joints have no position limits; a velocity or effort of 0 (or none) means none.
    """
    limit = joint.limit
    if limit is None:
        return -np.inf, np.inf, np.inf, np.inf
    lower, upper = -np.inf, np.inf
    if joint.type == "revolute":
        lower = -np.inf if limit.lower is None else float(limit.lower)
        upper = np.inf if limit.upper is None else float(limit.upper)
    velocity = float(limit.velocity) if limit.velocity else np.inf
    effort = float(limit.effort) if limit.effort else np.inf
    if np.isnan(lower) or np.isnan(upper) or not lower <= upper:
        raise UrdfError(
            f"joint {joint.name!r} has limits lower={lower}, upper={upper}; need lower <= upper"
        )
    if not (velocity > 0 and effort > 0):
        raise UrdfError(
            f"joint {joint.name!r} has velocity={velocity}, effort={effort}; both must be > 0"
        )
    return lower, upper, velocity, effort


@dataclass(frozen=True)
class _Tree:
    """A URDF's links and joints as a tree (checked to be one)."""

    link_names: list[str]
    link_map: dict[str, yourdfpy.Link]
    parent_joint: dict[str, yourdfpy.Joint]
    children: dict[str, list[yourdfpy.Joint]]
    root: str


def _tree(model: yourdfpy.URDF, source: Path) -> _Tree:
    robot = model.robot
    link_names = [link.name for link in robot.links]
    link_map = {link.name: link for link in robot.links}
    parent_joint: dict[str, yourdfpy.Joint] = {}
    children: dict[str, list[yourdfpy.Joint]] = {name: [] for name in link_names}
    for joint in robot.joints:
        for end in (joint.parent, joint.child):
            if end not in link_map:
                raise UrdfError(
                    f"joint {joint.name!r} of {source} names link {end!r}, which does not "
                    f"exist; links: {_listing(link_names)}"
                )
        if joint.child in parent_joint:
            raise UrdfError(
                f"link {joint.child!r} of {source} is the child of two joints "
                f"({parent_joint[joint.child].name!r}, {joint.name!r}); a URDF is a tree"
            )
        parent_joint[joint.child] = joint
        children[joint.parent].append(joint)
    roots = [name for name in link_names if name not in parent_joint]
    if len(roots) != 1:
        raise UrdfError(
            f"URDF {source} must be one tree with one root link; it has "
            f"{len(roots)} roots: {_listing(roots) or 'none (a cycle)'}"
        )
    return _Tree(link_names, link_map, parent_joint, children, roots[0])


def chain_from_model(model: yourdfpy.URDF, tool_frame: str, source: Path) -> Chain:
    return _chain_from_tree(_tree(model, source), tool_frame, source)


def _chain_from_tree(tree: _Tree, tool_frame: str, source: Path) -> Chain:
    link_names, link_map, root = tree.link_names, tree.link_map, tree.root
    parent_joint, children = tree.parent_joint, tree.children
    if tool_frame not in link_map:
        if tool_frame != DEFAULT_TOOL_FRAME:
            raise UrdfError(
                f"tool frame {tool_frame!r} is not a link of {source}; links: "
                f"{_listing(link_names)}"
            )
        leaves = [name for name in link_names if not children[name]]
        if len(leaves) != 1:
            raise UrdfError(
                f"URDF {source} has no link {DEFAULT_TOOL_FRAME!r} and its tree branches, so "
                f"there is no last link; name the tool frame, one of: {_listing(leaves)}"
            )
        tool_frame = leaves[0]

    path: list[yourdfpy.Joint] = []
    link = tool_frame
    while link != root:
        if link not in parent_joint or len(path) > len(link_names):
            raise UrdfError(f"tool frame {tool_frame!r} of {source} has no path to root {root!r}")
        path.append(parent_joint[link])
        link = parent_joint[link].parent
    path.reverse()

    joints, axes, origins, lows, highs, vels, efforts = [], [], [], [], [], [], []
    T_acc = np.eye(4)
    for joint in path:
        if joint.type not in SUPPORTED_JOINT_TYPES:
            raise UrdfError(
                f"joint {joint.name!r} on the chain to {tool_frame!r} is {joint.type}; "
                f"supported joint types: {', '.join(SUPPORTED_JOINT_TYPES)}"
            )
        if joint.mimic is not None:
            raise UrdfError(
                f"joint {joint.name!r} on the chain to {tool_frame!r} mimics "
                f"{joint.mimic.joint!r}; mimic joints are not supported on the chain"
            )
        origin = _origin(joint.origin)
        if not np.all(np.isfinite(origin)):
            raise UrdfError(f"joint {joint.name!r} of {source} has a non-finite origin")
        if not np.all(np.abs(origin[:3, 3]) <= MAX_OFFSET_M):
            raise UrdfError(
                f"joint {joint.name!r} of {source} has origin xyz {origin[:3, 3].tolist()} m; "
                f"each coordinate must be a number within {MAX_OFFSET_M:g} m"
            )
        T_acc = T_acc @ origin
        if joint.type == "fixed":
            continue
        if not np.all(np.isfinite(T_acc)):
            raise UrdfError(f"joint {joint.name!r} of {source} has a non-finite origin")
        axis = np.asarray(joint.axis, dtype=float)
        norm = float(np.linalg.norm(axis))
        if axis.shape != (3,) or not np.isfinite(norm) or norm < 1e-12:
            raise UrdfError(
                f"joint {joint.name!r} has axis {axis.tolist()}; the axis must be a nonzero "
                f"vector of 3 numbers"
            )
        lower, upper, velocity, effort = _limits(joint)
        joints.append(joint)
        axes.append(axis / norm)
        origins.append(T_acc)
        lows.append(lower)
        highs.append(upper)
        vels.append(velocity)
        efforts.append(effort)
        T_acc = np.eye(4)
    if not joints:
        raise UrdfError(
            f"the chain from {root!r} to {tool_frame!r} in {source} has no revolute or "
            f"continuous joint"
        )

    # Bodies: every link below joint i's child reached without crossing the next chain joint;
    # joints off the chain are taken at their zero position (their origin only).
    chain_joint_names = {j.name for j in joints}
    masses, coms, inertias = [], [], []
    for joint in joints:
        body: list[tuple[yourdfpy.Link, np.ndarray]] = []
        stack = [(joint.child, np.eye(4))]
        while stack:
            name, T_body_link = stack.pop()
            body.append((link_map[name], T_body_link))
            for child in children[name]:
                if child.name not in chain_joint_names:
                    stack.append((child.child, T_body_link @ _origin(child.origin)))
        m, c, inertia = _body_inertia(body)
        masses.append(m)
        coms.append(c)
        inertias.append(inertia)

    return Chain(
        joint_names=tuple(j.name for j in joints),
        frame_names=(*(j.child for j in joints), tool_frame),
        root_link=root,
        axes=np.array(axes),
        T_parent_joint=np.array(origins),
        T_last_tool=T_acc,
        lower=np.array(lows),
        upper=np.array(highs),
        velocity_limit=np.array(vels),
        effort_limit=np.array(efforts),
        mass=np.array(masses),
        com=np.array(coms),
        inertia=np.array(inertias),
    )


def end_links(model: yourdfpy.URDF, source: Path) -> dict[str, tuple[str, ...]]:
    """The end links (leaves) of a URDF's tree that end a serial chain somik can use, each
    with the actuated joints of its chain, in the URDF's order (a leaf behind a prismatic or
    mimic joint is left out)."""
    tree = _tree(model, source)
    # leaves behind the same joint, by plain fixed joints only, end chains of the same joints
    # that are usable or not together: one chain is built for each such joint (linear time in
    # the links where many leaves hang off one link)
    behind: dict[str, str | None] = {tree.root: None}  # link -> last joint not plain fixed
    stack = [tree.root]
    while stack:
        name = stack.pop()
        for joint in tree.children[name]:
            plain = joint.type == "fixed" and joint.mimic is None
            behind[joint.child] = behind[name] if plain else joint.name
            stack.append(joint.child)
    joints_of: dict[str | None, tuple[str, ...] | None] = {}
    out: dict[str, tuple[str, ...]] = {}
    for name in tree.link_names:
        if tree.children[name] or name not in behind:
            continue
        key = behind[name]
        if key not in joints_of:
            try:
                joints_of[key] = _chain_from_tree(tree, name, source).joint_names
            except UrdfError:
                joints_of[key] = None
        if joints_of[key] is not None:
            out[name] = joints_of[key]
    return out


def load_chain(
    path: str | os.PathLike[str] | None = None, tool_frame: str = DEFAULT_TOOL_FRAME
) -> Chain:
    """Read the serial chain from the URDF's root link to ``tool_frame``.

    Args:
        path: URDF file; None for the bundled arm of the paper.
        tool_frame: Link whose origin is the tool point. If it is the default and the URDF has
            no such link, the last link of an unbranched URDF is used.

    Raises:
        UrdfError: file or XML problems, an unknown tool frame, a branching URDF without a tool
            frame, or a prismatic, floating, planar or mimic joint on the chain.
    """
    source = bundled_urdf() if path is None else Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)  # kinematics needs no meshes
        model = load_urdf_model(source, build_scene_graph=False, load_meshes=False)
    return chain_from_model(model, tool_frame, source)


def home_pose(chain: Chain) -> np.ndarray:
    """The arm's home pose, rad: each joint at the middle of its limits, or at 0 when it turns
    a full turn or more (continuous joints, limits of +-2 pi); ``(n,)``."""
    span = chain.upper - chain.lower
    middle = 0.5 * (np.where(np.isfinite(chain.lower), chain.lower, 0.0)
                    + np.where(np.isfinite(chain.upper), chain.upper, 0.0))
    return np.where(span >= 2.0 * math.pi - 1e-9, np.clip(0.0, chain.lower, chain.upper), middle)

def position_ik(
    chain: Chain,
    q0: np.ndarray,
    p_world_target: np.ndarray,
    cols: np.ndarray | None = None,
    steps: int = 200,
    damping: float = 1e-3,
) -> np.ndarray:
    """Joint angles placing the tool point at ``p_world_target (3,)``, from ``q0 (n,)``.

    Damped least squares on the positional Jacobian over the joints ``cols`` (default all),
    clipped to the joint limits after every step; a step that does not lower the distance is
    refused and the damping raised. Returns the best ``q (n,)`` found (check its distance).
    """
    q = np.clip(np.array(q0, dtype=float), chain.lower, chain.upper)
    cols = np.arange(chain.n_joints) if cols is None else np.asarray(cols)
    target = np.asarray(p_world_target, dtype=float)
    e = target - chain.tool_position(q)
    cost = float(e @ e)
    lam = damping
    for _ in range(steps):
        if cost < 1e-26 or lam > 1e6:
            break
        J = chain.jacobian(q)[:3][:, cols]
        dq = J.T @ np.linalg.solve(J @ J.T + lam * lam * np.eye(3), e)
        candidate = q.copy()
        candidate[cols] = np.clip(q[cols] + dq, chain.lower[cols], chain.upper[cols])
        e_new = target - chain.tool_position(candidate)
        cost_new = float(e_new @ e_new)
        if cost_new < cost:
            q, e, cost, lam = candidate, e_new, cost_new, max(lam * 0.3, damping)
        else:
            lam *= 10.0
    return q
