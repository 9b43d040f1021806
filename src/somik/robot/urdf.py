"""Loading a URDF safely, and where its meshes are.

:func:`load_urdf_model` loads a URDF as a :class:`yourdfpy.URDF` (size limit, no XML entities,
meshes resolved as ROS resolves them and only inside the package root they resolve against:
:func:`resolve_mesh`, :func:`package_roots`).
"""

from __future__ import annotations

import io
import os
import re
import urllib.parse
import warnings
import zipfile
from pathlib import Path

import trimesh
import yourdfpy
from lxml import etree

from somik.config import read_user_file
from somik.data import data_root
from somik.errors import UrdfError

MAX_URDF_BYTES = 10_000_000
"""Largest URDF file read (real arms are well under a megabyte; this bounds uploads)."""

MAX_MESH_BYTES = 50_000_000
"""Largest mesh file loaded (a detailed arm link is a few megabytes)."""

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


PACKAGE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
"""What a package name may be (ROS's letters, digits, ``_`` and ``-``, and dots inside)."""


def package_name_problem(name: str) -> str | None:
    """Why ``name`` (the NAME of ``package://NAME/``) cannot name a package, or None."""
    if not name:
        return "names no package (package:/// is not a package)"
    if not PACKAGE_NAME.fullmatch(name) or name.strip(".") == "":
        return f"names the package {name!r}, which is not a package name"
    return None


def package_roots(
    name: str, urdf_dir: Path, package_path: tuple[str | os.PathLike[str], ...] = ()
) -> list[Path]:
    """The folders ``package://NAME/`` may stand for, in the order they are tried.

    First the nearest folder above the URDF (its own folder included) holding a
    ``package.xml`` whose ``<name>`` is ``NAME``, or installed as ``PREFIX/share/NAME`` (where
    ROS 2 installs a package; a folder's own name elsewhere does not make it a package); then,
    for each folder DIR of ``package_path`` and then of the ``ROS_PACKAGE_PATH`` environment
    variable (separated by ``os.pathsep``): DIR itself,
    ``DIR/NAME``, ``DIR/share/NAME`` (an install prefix) and each folder directly inside DIR,
    whichever is that package (named so, or by its package.xml). A name that is no package
    name (:func:`package_name_problem`: empty, ``..``) has no roots.
    """
    if package_name_problem(name) is not None:
        return []
    roots: list[Path] = []
    for folder in (urdf_dir, *urdf_dir.parents):
        installed = folder.name == name and folder.parent.name == "share"
        if installed or package_name(folder) == name:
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
                if (folder.is_dir() and folder not in roots
                        and (folder.name == name or package_name(folder) == name)):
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
    a package found nowhere is tried as ``rest`` inside the URDF's folder; a NAME that is no
    package name (``package:///``) resolves to nothing. Relative paths and
    ``file://`` URIs resolve against the URDF's folder and must lie inside the URDF's package
    (the nearest folder above it with a ``package.xml``; without one, the URDF's folder).
    A resolved file must lie inside the root it was resolved against after following
    symlinks. Other URI schemes, places outside, missing files, files larger than
    :data:`MAX_MESH_BYTES` and archives expanding to more (:func:`archive_problem`) give None.
    """
    found = _find_mesh(filename, urdf_dir, package_path)
    return found if isinstance(found, Path) else None


MAX_ARCHIVE_MEMBERS = 10_000
"""Most files a zip-based mesh (``.zae``, ``.3mf``, a zipped ``.dae``) may hold."""


def archive_problem(file: Path) -> str | None:
    """Why the mesh file ``file`` would expand past :data:`MAX_MESH_BYTES` when read, or None.

    A zip archive (whatever its name: pycollada and trimesh open ``.dae``, ``.zae``, ``.3mf``,
    ``.3dxml`` and ``.zip`` files that are one) is measured by the sizes its directory declares
    for its members, read before anything is expanded (Python's zip reader never expands a
    member past its declared size). Meshes compressed by bzip2 or tar+gzip, whose expanded size
    is known only by expanding them, are refused.
    """
    if file.name.lower().endswith((".bz2", ".tar.gz")):
        return "is compressed by bzip2 or gzip, whose expanded size is not known before expanding"
    try:
        if not zipfile.is_zipfile(file):
            return None
        with zipfile.ZipFile(file) as archive:
            members = archive.infolist()
    except (OSError, ValueError, zipfile.BadZipFile, NotImplementedError) as exc:
        return f"is a broken zip archive ({_short(exc)})"
    if len(members) > MAX_ARCHIVE_MEMBERS:
        return f"is an archive of {len(members)} files (at most {MAX_ARCHIVE_MEMBERS})"
    expanded = sum(member.file_size for member in members)
    if expanded > MAX_MESH_BYTES:
        return f"is an archive expanding to {expanded} bytes (at most {MAX_MESH_BYTES})"
    return None


def _find_mesh(
    filename: str, urdf_dir: Path, package_path: tuple[str | os.PathLike[str], ...]
) -> Path | str:
    """:func:`resolve_mesh`'s file, or why there is none (a phrase after "mesh NAME")."""
    parsed = urllib.parse.urlparse(filename)
    candidates: list[tuple[Path, Path]] = []  # (file, folder it must lie in)
    if parsed.scheme == "package":
        bad_name = package_name_problem(parsed.netloc)
        if bad_name is not None:
            return bad_name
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
            if not (_inside(candidate, folder) and candidate.is_file()):
                continue
            if candidate.stat().st_size > MAX_MESH_BYTES:
                return f"is larger than {MAX_MESH_BYTES} bytes"
            problem = archive_problem(candidate)
        except (OSError, ValueError):  # a name too long for the file system, and the like
            continue
        return candidate.resolve() if problem is None else problem
    return (
        "is missing or outside its package (the URDF's own, or one found above the URDF, by "
        "--package-path or in ROS_PACKAGE_PATH)"
    )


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
            found = _find_mesh(filename, urdf_dir, package_path)
            if isinstance(found, str):
                problems[filename] = found
            else:
                problems[filename] = _mesh_problem(found) if read else None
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
