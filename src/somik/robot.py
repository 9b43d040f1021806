"""Serial chains read from a URDF: batched forward kinematics, Jacobians and the planar view.

:func:`load_urdf_model` loads a URDF safely (size limit, no XML entities, meshes resolved as ROS
resolves them and only inside the package root they resolve against: :func:`resolve_mesh`).
:func:`load_chain` reads the serial chain from the root link to a tool frame into a
:class:`Chain`: the actuated (revolute and continuous) joints with their axes, fixed origins
(fixed joints folded in), limits and the inertia of the rigid body each joint moves.
:class:`Chain` computes forward kinematics and the geometric Jacobian of the tool point for a
whole batch of configurations at once (numba kernels, a few microseconds for one
configuration). :func:`planar_view` recognises the paper's arm type on any arm (a waist about
the vertical, then joints about one horizontal axis, then joints held still; any zero pose) and
gives its arm-plane coordinates, eq. (8) of the paper; :func:`paper_arm` is the one rule for
when the paper's algorithm applies.

Conventions: the world frame is the URDF's root link (z up for the bundled arm); lengths in
metres, angles in radians; transforms ``T_a_b`` map coordinates in frame b to frame a.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import urllib.parse
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np
import trimesh
import yourdfpy
from lxml import etree

from somik._twin import python_twin, runnable
from somik.config import read_user_file
from somik.data import bundled_urdf, data_root
from somik.errors import SomikError, UrdfError, stop_if_asked
from somik.path import facing_azimuth

MAX_URDF_BYTES = 10_000_000
"""Largest URDF file read (real arms are well under a megabyte; this bounds uploads)."""

MAX_MESH_BYTES = 50_000_000
"""Largest mesh file loaded (a detailed arm link is a few megabytes)."""

DEFAULT_TOOL_FRAME = "tool_tip"
"""The tool frame looked for when none is named; if missing, the chain's last link is used."""

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "fixed")
"""Joint types a chain may contain (revolute and continuous are actuated)."""

_PLANAR_TOL = 1e-5
"""Geometric tolerance (m, or unit vector components) of the planar-arm recognition: URDFs
written with rounded angles (rpy 1.5708, 1.57079) are still recognised."""


class MeshWarning(UserWarning):
    """A mesh of the URDF was not found or lies outside the allowed folders; it is left out."""


# --------------------------------------------------------------------------------------------
# Safe loading


def _short(exc: BaseException) -> str:
    """The first line of an exception's message."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _safe_parser(recover: bool) -> etree.XMLParser:
    """An lxml parser that never resolves entities, loads no DTD and uses no network."""
    return etree.XMLParser(
        resolve_entities=False,
        no_network=True,
        load_dtd=False,
        dtd_validation=False,
        huge_tree=False,
        remove_comments=True,
        remove_pis=True,
        remove_blank_text=True,
        recover=recover,
    )


def _declares_entities(root: etree._Element | None) -> bool:
    """Whether a parsed document declares or references XML entities."""
    if root is None:
        return False
    dtd = root.getroottree().docinfo.internalDTD
    if dtd is not None and any(True for _ in dtd.iterentities()):
        return True
    return any(True for _ in root.iter(etree.Entity))


def _read_xml(path: Path) -> etree._Element:
    """Read and parse a URDF file with entities never resolved; return its <robot> element."""
    raw = read_user_file(
        path, what="URDF", kind="a .urdf file", limit=MAX_URDF_BYTES, error=UrdfError
    )
    try:
        root = etree.fromstring(raw, parser=_safe_parser(recover=False))
    except etree.XMLSyntaxError as exc:
        try:  # an entity reference in an attribute is a syntax error: say why it is there
            recovered = etree.fromstring(raw, parser=_safe_parser(recover=True))
        except etree.XMLSyntaxError:
            recovered = None
        if _declares_entities(recovered) or (recovered is None and b"<!ENTITY" in raw):
            raise UrdfError(f"URDF {path} declares XML entities; they are not allowed") from None
        raise UrdfError(f"URDF {path} is not well-formed XML: {_short(exc)}") from None
    if root is None:
        raise UrdfError(f"URDF {path} is empty; expected a <robot> element")
    if _declares_entities(root):
        raise UrdfError(f"URDF {path} declares XML entities; they are not allowed")
    if root.tag != "robot":
        raise UrdfError(f"URDF {path} has root element <{root.tag}>; expected <robot>")
    return root


URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


def _check_structure(root: etree._Element, path: Path) -> None:
    """One-line errors for the structural mistakes yourdfpy would trip over."""
    seen: set[str] = set()
    for kind in ("link", "joint"):
        for i, element in enumerate(root.findall(kind)):
            name = element.get("name")
            if not name:
                raise UrdfError(f"URDF {path}: <{kind}> number {i + 1} has no name attribute")
            if (kind, name) in seen:
                raise UrdfError(f"URDF {path} has two {kind}s named {name!r}; names must be unique")
            seen.add((kind, name))
            if kind == "link":
                continue
            if element.get("type") not in URDF_JOINT_TYPES:
                raise UrdfError(
                    f"joint {name!r} of {path} has type {element.get('type')!r}; URDF joint "
                    f"types: {', '.join(URDF_JOINT_TYPES)}"
                )
            for end in ("parent", "child"):
                tag = element.find(end)
                if tag is None or not tag.get("link"):
                    raise UrdfError(f"joint {name!r} of {path} needs <{end} link=\"...\"/>")


def _inside(path: Path, folder: Path) -> bool:
    """Whether ``path`` (symlinks resolved) lies inside ``folder``."""
    return path.resolve().is_relative_to(folder.resolve())


MAX_PACKAGE_XML_BYTES = 1_000_000
"""Largest package.xml read to learn a package's name (real ones are a few kilobytes)."""


def package_name(folder: Path) -> str | None:
    """The ``<name>`` of the ROS package whose ``package.xml`` is in ``folder``, or None."""
    manifest = folder / "package.xml"
    try:
        if not manifest.is_file() or manifest.stat().st_size > MAX_PACKAGE_XML_BYTES:
            return None
        root = etree.fromstring(manifest.read_bytes(), parser=_safe_parser(recover=True))
    except (OSError, ValueError, etree.XMLSyntaxError):
        return None
    name = None if root is None else root.findtext("name")
    return name.strip() if name else None


def _is_package(folder: Path, name: str) -> bool:
    return folder.name == name or package_name(folder) == name


def package_roots(
    name: str, urdf_dir: Path, package_path: tuple[str | os.PathLike[str], ...] = ()
) -> list[Path]:
    """The folders ``package://NAME/`` may stand for, in the order they are tried.

    First the nearest folder above the URDF (its own folder included) that is named ``NAME`` or
    holds a ``package.xml`` whose ``<name>`` is ``NAME``; then, for each folder DIR of
    ``package_path`` and then of the ``ROS_PACKAGE_PATH`` environment variable (separated by
    ``os.pathsep``): DIR itself, ``DIR/NAME``, ``DIR/share/NAME`` (an install prefix) and each
    folder directly inside DIR, whichever is that package (named so, or by its package.xml).
    """
    roots: list[Path] = []
    for folder in (urdf_dir, *urdf_dir.parents):
        if _is_package(folder, name):
            roots.append(folder)
            break
    search = [*package_path, *os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)]
    for entry in search:
        if not str(entry).strip():
            continue
        base = Path(entry).expanduser()
        try:
            children = sorted(c for c in base.iterdir() if c.is_dir()) if base.is_dir() else []
        except OSError:
            children = []
        for folder in (base, base / name, base / "share" / name, *children):
            try:
                if folder.is_dir() and _is_package(folder, name) and folder not in roots:
                    roots.append(folder)
            except OSError:
                continue
    return roots


def _own_package(urdf_dir: Path) -> Path:
    """The package a URDF belongs to: the nearest folder above it with a package.xml (its own
    folder included), else the URDF's folder."""
    for folder in (urdf_dir, *urdf_dir.parents):
        if (folder / "package.xml").is_file():
            return folder
    return urdf_dir


def resolve_mesh(
    filename: str,
    urdf_dir: Path,
    package_path: tuple[str | os.PathLike[str], ...] = (),
) -> Path | None:
    """Where a mesh file named in a URDF is read from (symlinks resolved), or None.

    As ROS resolves them: ``package://NAME/rest`` is ``rest`` inside the first root of
    :func:`package_roots` that holds it (``package://somik/`` is :func:`somik.data.data_root`);
    a package found nowhere is tried as ``rest`` inside the URDF's folder. Relative paths and
    ``file://`` URIs resolve against the URDF's folder and must lie inside the URDF's package
    (the nearest folder above it with a ``package.xml``; without one, the URDF's folder).
    A resolved file must lie inside the root it was resolved against after following
    symlinks. Other URI schemes, places outside, missing files and files larger than
    :data:`MAX_MESH_BYTES` give None.
    """
    parsed = urllib.parse.urlparse(filename)
    candidates: list[tuple[Path, Path]] = []  # (file, folder it must lie in)
    if parsed.scheme == "package":
        rest = urllib.parse.unquote(parsed.path).lstrip("/")
        if parsed.netloc == "somik":
            roots = [data_root()]
        else:
            roots = package_roots(parsed.netloc, urdf_dir, package_path) or [urdf_dir]
        candidates.extend((root / rest, root) for root in roots)
    elif parsed.scheme == "file":
        local = urllib.parse.unquote(parsed.netloc + parsed.path)
        candidates.append((urdf_dir / local, _own_package(urdf_dir)))
    elif parsed.scheme == "" or (len(parsed.scheme) == 1 and os.name == "nt"):
        candidates.append((urdf_dir / filename, _own_package(urdf_dir)))
    for candidate, folder in candidates:
        try:
            if (_inside(candidate, folder) and candidate.is_file()
                    and candidate.stat().st_size <= MAX_MESH_BYTES):
                return candidate.resolve()
        except (OSError, ValueError):  # a name too long for the file system, and the like
            continue
    return None


def _mesh_problem(file: Path) -> str | None:
    """Why the mesh file ``file`` cannot be drawn (read as yourdfpy reads it), or None."""
    try:
        scene = trimesh.load(str(file), ignore_broken=True, force="scene")
        vertices = sum(len(getattr(g, "vertices", ())) for g in scene.geometry.values())
    except Exception as exc:  # trimesh raises many types on unreadable files
        return f"cannot be read as a mesh ({type(exc).__name__}: {_short(exc)})"
    return None if vertices > 0 else "holds no mesh geometry"


def _drop_unusable_meshes(
    root: etree._Element,
    urdf_dir: Path,
    path: Path,
    read: bool = False,
    package_path: tuple[str | os.PathLike[str], ...] = (),
) -> None:
    """Remove every <visual>/<collision> whose mesh cannot be used, warning once per file
    (``read``: also each mesh that is there but cannot be read as one)."""
    problems: dict[str, str | None] = {}
    for mesh in list(root.iter("mesh")):
        filename = mesh.get("filename", "")
        if filename not in problems:
            resolved = resolve_mesh(filename, urdf_dir, package_path)
            if resolved is None:
                problems[filename] = (
                    f"is missing, larger than {MAX_MESH_BYTES} bytes, or outside its package "
                    f"(the URDF's own, or one found above the URDF, by --package-path or in "
                    f"ROS_PACKAGE_PATH)"
                )
            else:
                problems[filename] = _mesh_problem(resolved) if read else None
            if problems[filename] is not None:
                warnings.warn(
                    f"mesh {filename!r} of URDF {path} {problems[filename]}; it is left out",
                    MeshWarning,
                    stacklevel=3,
                )
        if problems[filename] is None:
            continue
        element = mesh.getparent()
        while element is not None and element.tag not in ("visual", "collision"):
            element = element.getparent()
        if element is not None and element.getparent() is not None:
            element.getparent().remove(element)


def load_urdf_model(
    path: str | os.PathLike[str],
    *,
    build_scene_graph: bool = True,
    load_meshes: bool = False,
    package_path: tuple[str | os.PathLike[str], ...] = (),
) -> yourdfpy.URDF:
    """Load a URDF safely as a :class:`yourdfpy.URDF`.

    The file is at most :data:`MAX_URDF_BYTES`; its XML is parsed by lxml with entities never
    resolved, no DTD and no network, and a DOCTYPE declaring entities is refused. Meshes are
    read only from the places :func:`resolve_mesh` allows (Collada ``.dae`` through pycollada);
    a mesh missing or elsewhere (with
    ``load_meshes``, also one that cannot be read as a mesh: text, a format trimesh does not
    know, no geometry) is warned about once (:class:`MeshWarning`) and its visual or collision
    element left out.

    Args:
        path: The URDF file.
        build_scene_graph: Build yourdfpy's scene graph (needed for ``get_transform``).
        load_meshes: Load the mesh files into the scene (the app needs them; kinematics not).
        package_path: Folders searched for the packages ``package://`` names (see
            :func:`package_roots`).

    Raises:
        UrdfError: missing file, too large, not XML, entities, or not a URDF.
    """
    p = Path(path)
    root = _read_xml(p)
    _check_structure(root, p)
    urdf_dir = p.resolve().parent
    _drop_unusable_meshes(root, urdf_dir, p, read=load_meshes, package_path=package_path)

    def filename_handler(fname: str) -> str:
        resolved = resolve_mesh(fname, urdf_dir, package_path)
        return "" if resolved is None else str(resolved)

    try:
        return yourdfpy.URDF.load(
            io.BytesIO(etree.tostring(root)),
            build_scene_graph=build_scene_graph,
            build_collision_scene_graph=False,
            load_meshes=load_meshes,
            load_collision_meshes=False,
            filename_handler=filename_handler,
        )
    except Exception as exc:  # yourdfpy raises many types on malformed URDF elements
        reason = f"{type(exc).__name__}: {_short(exc)}"
        raise UrdfError(f"URDF {p} is not a valid URDF: {reason}") from None


# --------------------------------------------------------------------------------------------
# The serial chain


def _listing(names: list[str] | tuple[str, ...], limit: int = 30) -> str:
    shown = ", ".join(names[:limit])
    return shown if len(names) <= limit else f"{shown}, ... ({len(names) - limit} more)"


def _origin(T: np.ndarray | None) -> np.ndarray:
    return np.eye(4) if T is None else np.asarray(T, dtype=float)


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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
        ``block`` with ``should_stop`` asked before each (10^5 took 200 ms in one call: the
        frames of every link are made first); the same numbers, each configuration is its own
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


def _chain_from_model(model: yourdfpy.URDF, tool_frame: str, source: Path) -> Chain:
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
    root = roots[0]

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
        T_acc = T_acc @ _origin(joint.origin)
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
    parents = {joint.parent for joint in model.robot.joints}
    out: dict[str, tuple[str, ...]] = {}
    for link in model.robot.links:
        if link.name in parents:
            continue
        try:
            out[link.name] = _chain_from_model(model, link.name, source).joint_names
        except UrdfError:
            continue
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
    return _chain_from_model(model, tool_frame, source)


# --------------------------------------------------------------------------------------------
# The planar view of the paper's arm type


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True, eq=False)
class PlanarArm:
    """The arm-plane view of a chain of the paper's Fig. 3 type (arrays are read-only).

    A waist joint about the vertical, then ``m`` pitch joints about one horizontal axis, then
    any joints held at a set value (a wrist roll, a gripper). The SOM works in *planar angles*
    ``theta (N, m)``: ``theta = sign * q + offset`` per pitch joint, chosen so that at
    ``theta = 0`` every link points straight up and positive angles tilt the arm toward +r.
    With them the tool tip in the arm plane is eq. (8) of the paper:
    ``r = sum_l L_l sin(theta_1 + .. + theta_l)``, ``z = L0 + sum_l L_l cos(...)``, where r is
    measured from the first pitch axis (``shoulder_r`` in front of the waist axis) and the arm
    plane lies ``lateral`` m to the side of the waist axis (a real arm's offsets; the paper's arm
    has neither).
    """

    waist_index: int
    planar_indices: np.ndarray
    """(m,) indices in q of the planar (pitch) joints, in chain order."""
    L0: float
    """Height (root-frame z, m) of the first planar axis."""
    lengths: np.ndarray
    """(m,) L1..Lm, m: from each planar axis to the next, the last to the tool tip (in the arm
    plane)."""
    lower: np.ndarray
    """(m,) lower limits of the planar angles, rad."""
    upper: np.ndarray
    """(m,) upper limits of the planar angles, rad."""
    waist_lower: float
    waist_upper: float
    n_joints: int
    waist_xy: np.ndarray
    """(2,) root-frame (x, y) of the waist axis."""
    forward_xy: np.ndarray
    """(2,) unit root-frame direction of +r at waist = 0."""
    waist_sign: float
    """+1 if the waist turns about +z, -1 about -z."""
    signs: np.ndarray = field(default_factory=lambda: np.ones(0))
    """(m,) +1 where a pitch joint turns about the common axis, -1 where about its reverse
    (empty: all +1)."""
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(m,) planar angle at q = 0 of each pitch joint, rad (empty: all 0, the links straight up
    at q = 0)."""
    shoulder_r: float = 0.0
    """Distance (m) of the first planar axis in front of the waist axis, along +r."""
    lateral: float = 0.0
    """Distance (m) of the arm plane from the waist axis, along the pitch axis."""
    held_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    """(h,) indices in q of the joints after the pitch joints, held at ``held_values``."""
    held_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(h,) the angles they are held at, rad."""

    def __post_init__(self) -> None:
        m = len(self.lengths)
        defaults = {"signs": np.ones(m), "offsets": np.zeros(m)}
        for name in ("planar_indices", "lengths", "lower", "upper", "waist_xy", "forward_xy",
                     "signs", "offsets", "held_indices", "held_values"):
            value = getattr(self, name)
            if name in defaults and len(value) == 0:
                value = defaults[name]
            kind = int if name in ("planar_indices", "held_indices") else float
            array = np.array(value, dtype=kind)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def m(self) -> int:
        return len(self.lengths)

    @property
    def plain(self) -> bool:
        """Whether the planar angles are the joint angles themselves (no sign, no offset)."""
        return bool(np.all(self.signs == 1.0) and np.all(np.abs(self.offsets) < 1e-12))

    def theta_of(self, q: np.ndarray) -> np.ndarray:
        """Planar angles of joint vectors: ``q (N, n) -> theta (N, m)``."""
        q = np.asarray(q, dtype=float)
        return self.signs * q[..., self.planar_indices] + self.offsets

    def _points(self, theta: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        if theta.shape[-1] != self.m:
            raise SomikError(f"theta must have {self.m} planar angles per row, got {theta.shape}")
        cum = np.cumsum(theta, axis=-1)[..., : len(lengths)]
        r = np.sum(lengths * np.sin(cum), axis=-1)
        z = self.L0 + np.sum(lengths * np.cos(cum), axis=-1)
        return np.stack([r, z], axis=-1)

    def tip(self, theta: np.ndarray) -> np.ndarray:
        """Arm-plane (r, z) of the tool tip, eq. (8) with a = 0: ``(N, m) -> (N, 2)``."""
        return self._points(theta, self.lengths)

    def wrist(self, theta: np.ndarray) -> np.ndarray:
        """Arm-plane (r, z) of the last planar axis (a = 1): ``(N, m) -> (N, 2)``."""
        return self._points(theta, self.lengths[:-1])

    def phi(self, theta: np.ndarray) -> np.ndarray:
        """Principal axis, the sum of the planar angles (rad from vertical): ``(N, m) -> (N,)``."""
        return np.sum(np.asarray(theta, dtype=float), axis=-1)

    def to_q(self, waist: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Full joint vectors: ``waist (N,)``, ``theta (N, m) -> q (N, n)`` (held joints at
        their held values)."""
        theta = np.asarray(theta, dtype=float)
        waist = np.asarray(waist, dtype=float)
        q = np.zeros((*theta.shape[:-1], self.n_joints))
        q[..., self.waist_index] = waist
        q[..., self.planar_indices] = self.signs * (theta - self.offsets)
        q[..., self.held_indices] = self.held_values
        return q

    def plane_r(self, rho: np.ndarray) -> np.ndarray:
        """Arm-plane r of points ``rho`` (m) from the waist axis, faced by the waist (m)."""
        rho = np.asarray(rho, dtype=float)
        return np.sqrt(np.maximum(rho * rho - self.lateral**2, 0.0)) - self.shoulder_r

    def arm_plane(
        self, facing: np.ndarray, rho: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Waist angle and arm-plane r of points at azimuth ``facing`` (the waist angle that
        points +r straight at them, :func:`somik.path.facing_azimuth`) and distance ``rho``
        (m) from the waist axis: the waist turns back by the angle the lateral offset needs."""
        rho = np.asarray(rho, dtype=float)
        across = np.sqrt(np.maximum(rho * rho - self.lateral**2, 0.0))
        azimuth = _wrap(np.asarray(facing, dtype=float)
                        - self.waist_sign * np.arctan2(self.lateral, across))
        return azimuth, across - self.shoulder_r

    def plane_rz(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arm-plane coordinates of points, the waist facing each: ``p_world (N, 3) ->
        (r (N,), z (N,))`` (:meth:`to_plane` without the waist angle)."""
        p = np.asarray(p_world, dtype=float)
        d = p[..., :2] - self.waist_xy
        return self.plane_r(np.hypot(d[..., 0], d[..., 1])), p[..., 2].copy()

    def to_plane(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Waist angle that faces a point, and its arm-plane coordinates.

        ``p_world (N, 3) -> (azimuth (N,), r (N,), z (N,))``; azimuth in [-pi, pi) is the waist
        angle that puts the point in the arm plane in front of the waist axis (0 on the axis).
        """
        p = np.asarray(p_world, dtype=float)
        d = p[..., :2] - self.waist_xy
        facing = facing_azimuth(d, self.forward_xy, self.waist_sign)
        azimuth, r = self.arm_plane(facing, np.hypot(d[..., 0], d[..., 1]))
        return azimuth, r, p[..., 2].copy()

    def from_plane(self, azimuth: np.ndarray, r: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Root-frame points from a waist angle and arm-plane (r, z): ``(N,) x3 -> (N, 3)``."""
        a = self.waist_sign * np.asarray(azimuth, dtype=float)
        c, s = np.cos(a), np.sin(a)
        f = self.forward_xy
        fx, fy = c * f[0] - s * f[1], s * f[0] + c * f[1]  # +r at this waist angle
        along = np.asarray(r, dtype=float) + self.shoulder_r
        x = self.waist_xy[0] + along * fx - self.lateral * fy
        y = self.waist_xy[1] + along * fy + self.lateral * fx
        return np.stack([x, y, np.broadcast_to(z, x.shape)], axis=-1)

    def within_limits(self, theta: np.ndarray) -> np.ndarray:
        """Whether planar angles lie within the joint limits: ``(N, m) -> (N,) bool``."""
        theta = np.asarray(theta, dtype=float)
        return np.all((theta >= self.lower) & (theta <= self.upper), axis=-1)

    def plain_chain(self, chain: Chain) -> Chain:
        """``chain`` with each pitch joint turned into its planar angle (the same arm, its
        joints counted from the straight-up pose toward +r): FK of ``plain_q(q)`` on it is FK
        of ``q`` on ``chain``; its view has no signs and no offsets."""
        T = np.array(chain.T_parent_joint)
        axes = np.array(chain.axes)
        lower, upper = np.array(chain.lower), np.array(chain.upper)
        for k, i in enumerate(self.planar_indices):
            sign, offset = self.signs[k], self.offsets[k]
            axes[i] = sign * axes[i]
            T[i] = T[i] @ _rotation(axes[i], -offset)
            lower[i], upper[i] = self.lower[k], self.upper[k]
        return dataclasses.replace(chain, axes=axes, T_parent_joint=T, lower=lower, upper=upper)

    def plain_arm(self) -> PlanarArm:
        """This view for :meth:`plain_chain`: the planar angles are its joint angles."""
        m = self.m
        return dataclasses.replace(self, signs=np.ones(m), offsets=np.zeros(m))

    def plain_q(self, q: np.ndarray) -> np.ndarray:
        """Joint vectors of ``chain`` as joint vectors of :meth:`plain_chain`: ``(..., n)``."""
        out = np.array(q, dtype=float)
        out[..., self.planar_indices] = self.theta_of(q)
        return out

    def real_q(self, q_plain: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`plain_q`: ``(..., n) -> (..., n)``."""
        out = np.array(q_plain, dtype=float)
        out[..., self.planar_indices] = self.signs * (
            out[..., self.planar_indices] - self.offsets
        )
        return out

    def mirror(self, theta: np.ndarray) -> np.ndarray:
        """The other elbow branch of 3-link configurations with the same wrist, tip and
        principal axis: the first two links reflected about the line from the shoulder to the
        end of the second link, the third turned back to its old direction.
        ``theta (N, 3) -> (N, 3)``, not yet within the joint limits."""
        L1, L2 = self.lengths[0], self.lengths[1]
        t1, t2 = theta[:, 0], theta[:, 1]
        # end of the second link relative to the shoulder, in the convention r = L sin, z = L cos
        dr = L1 * np.sin(t1) + L2 * np.sin(t1 + t2)
        dz = L1 * np.cos(t1) + L2 * np.cos(t1 + t2)
        beta = np.arctan2(dr, dz)
        out = np.array(theta, dtype=float)
        out[:, 0] = 2.0 * beta - t1
        out[:, 1] = -t2
        out[:, 2] = theta[:, 2] + 2.0 * (t1 + t2) - 2.0 * beta
        return out

    def ik(
        self, r: np.ndarray, z: np.ndarray, phi: np.ndarray, elbow: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form IK of a 3-link planar arm: tip (r, z) with principal axis phi.

        The wrist point is the tip minus L3 along phi; the shoulder and elbow solve the two-link
        triangle to it. ``elbow = +1`` takes the elbow angle >= 0 (elbow above the
        shoulder-wrist line when reaching toward +r), ``-1`` the angle <= 0.

        Args:
            r, z, phi: ``(K,)`` target tip in the arm plane (m) and principal axis (rad).
            elbow: +1 or -1, the branch.

        Returns:
            theta ``(K, 3)`` (wrapped to [-pi, pi)) and reachable ``(K,) bool``. Where the wrist
            point is out of reach, theta is the stretched (or folded) pose toward it.
            Joint limits are not applied (see :meth:`within_limits`).
        """
        if self.m != 3:
            raise SomikError(f"ik needs a 3-link planar arm; this one has {self.m} planar joints")
        if elbow not in (1, -1):
            raise SomikError(f"elbow must be +1 or -1, got {elbow!r}")
        L1, L2, L3 = self.lengths
        phi = np.asarray(phi, dtype=float)
        dx = np.asarray(r, dtype=float) - L3 * np.sin(phi)
        dz = np.asarray(z, dtype=float) - L3 * np.cos(phi) - self.L0
        c2 = (dx * dx + dz * dz - L1 * L1 - L2 * L2) / (2.0 * L1 * L2)
        reachable = np.abs(c2) <= 1.0 + 1e-12
        theta2 = elbow * np.arccos(np.clip(c2, -1.0, 1.0))
        theta1 = np.arctan2(dx, dz) - np.arctan2(L2 * np.sin(theta2), L1 + L2 * np.cos(theta2))
        theta3 = phi - theta1 - theta2
        theta = np.stack([_wrap(theta1), theta2, _wrap(theta3)], axis=-1)
        return theta, reachable


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(4, 4) rotation by ``angle`` (rad) about the unit ``axis`` (Rodrigues' formula)."""
    x, y, z = (float(v) for v in axis)
    c, s = math.cos(angle), math.sin(angle)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    T = np.eye(4)
    T[:3, :3] = c * np.eye(3) + s * K + (1.0 - c) * np.outer((x, y, z), (x, y, z))
    return T


def home_pose(chain: Chain) -> np.ndarray:
    """The arm's home pose, rad: each joint at the middle of its limits, or at 0 when it turns
    a full turn or more (continuous joints, limits of +-2 pi); ``(n,)``."""
    span = chain.upper - chain.lower
    middle = 0.5 * (np.where(np.isfinite(chain.lower), chain.lower, 0.0)
                    + np.where(np.isfinite(chain.upper), chain.upper, 0.0))
    return np.where(span >= 2.0 * math.pi - 1e-9, np.clip(0.0, chain.lower, chain.upper), middle)


def planar_view(chain: Chain) -> PlanarArm | None:
    """The :class:`PlanarArm` view of a chain of the paper's arm type, else None.

    What qualifies: the first joint (the waist) turns about the root's vertical (+z or -z);
    the joints right after it, at least two, turn about one common horizontal axis (each about
    it or about its reverse: the pitch joints); every later joint (a wrist roll, a gripper) is
    held at its :func:`home_pose` value. Anything else (a shoulder that
    rolls, a second axis) is a general chain. The zero pose may be any: the planar angles count
    from the links straight up (``offsets``), the first pitch axis may sit in front of the waist
    axis (``shoulder_r``) and the arm plane to its side (``lateral``), all read from the FK at
    the reference pose (waist and pitch joints at 0, the held joints at their value). Axes are
    compared to 1e-5 (URDFs write pi/2 as 1.57079).
    """
    n = chain.n_joints
    if n < 3:
        return None
    q_ref = home_pose(chain)
    # parallelism does not depend on the waist and pitch angles (the FK of this function's
    # two poses is interpreted, so that loading an arm compiles nothing)
    frames = chain.fk(q_ref, compiled=False)
    axes_world = np.einsum("nij,nj->ni", frames[:-1, :3, :3], chain.axes)
    waist_axis = axes_world[0]
    if abs(abs(waist_axis[2]) - 1.0) > _PLANAR_TOL:
        return None
    pitch = axes_world[1]
    if abs(pitch[2]) > _PLANAR_TOL:
        return None
    k = 1
    while k < n and abs(abs(float(axes_world[k] @ pitch)) - 1.0) <= _PLANAR_TOL:
        k += 1
    planar = np.arange(1, k)
    if len(planar) < 2:
        return None
    signs = np.sign(axes_world[planar] @ pitch)
    side = pitch[:2] / np.linalg.norm(pitch[:2])  # along the pitch axis
    forward = np.array([side[1], -side[0]])  # pitch x z: a positive angle tilts toward it
    q_ref[:k] = 0.0  # the reference pose: waist and pitch joints at 0, the rest held
    points = chain.fk(q_ref, compiled=False)[:, :3, 3]
    waist_xy = points[0, :2]
    chain_points = np.vstack([points[planar], points[-1]])  # pitch axes, then the tool
    rel = chain_points - np.array([*waist_xy, 0.0])
    r = rel[:, :2] @ forward
    z = chain_points[:, 2]
    dr, dz = np.diff(r), np.diff(z)
    lengths = np.hypot(dr, dz)
    if np.any(lengths <= _PLANAR_TOL):
        return None
    beta = np.arctan2(dr, dz)  # each link's direction at q = 0, from vertical toward +r
    offsets = _wrap(np.diff(np.concatenate([[0.0], beta])))
    lower = np.where(signs > 0, chain.lower[planar], -chain.upper[planar]) + offsets
    upper = np.where(signs > 0, chain.upper[planar], -chain.lower[planar]) + offsets
    held = np.arange(k, n)
    return PlanarArm(
        waist_index=0,
        planar_indices=planar,
        L0=float(z[0]),
        lengths=lengths,
        lower=lower,
        upper=upper,
        waist_lower=float(chain.lower[0]),
        waist_upper=float(chain.upper[0]),
        n_joints=n,
        waist_xy=waist_xy,
        forward_xy=forward,
        waist_sign=float(np.sign(waist_axis[2])),
        signs=signs,
        offsets=offsets,
        shoulder_r=float(r[0]),
        lateral=float(rel[-1, :2] @ side),
        held_indices=held,
        held_values=q_ref[held],
    )


def paper_arm(chain: Chain) -> PlanarArm | None:
    """The planar view when the paper's algorithm applies to ``chain``, else None.

    The one rule the SOM, the readout and the app ask: an arm of the paper's type
    (:func:`planar_view`) with exactly three pitch joints, the shoulder and the elbow placing
    the wrist and the wrist setting the principal axis (eqs. (7)-(10)); every other chain is
    learned and read out as a general chain, on its tool point.
    """
    arm = planar_view(chain)
    return arm if arm is not None and arm.m == 3 else None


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
