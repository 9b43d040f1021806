"""Published arms by name, and the set-up a configuration asks for (which URDF, which path).

:data:`PUBLISHED_ARMS` is the one registry of the arms ``--robot NAME`` offers: each name gives a
URDF inside the ``example-robot-data`` package (``pip install 'somik[robots]'``) and the tool
frame chosen for it. :func:`resolve_robot` turns a configuration's ``[robot]`` section into the
URDF file and tool frame to load, and :meth:`ArmSetup.load` the configuration into the one arm
set-up every command, the figures, the search, the benchmarks and the app run on: the chain,
its tool frames, the path (for an arm other than the paper's a default path inside that arm's
own workspace unless one is configured, see :func:`default_path`) and the arm model of each
path, worked out once.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import math
import os
import threading
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from somik.config import LearningConfig, PathConfig, SomikConfig
from somik.data import bundled_urdf
from somik.errors import ConfigError, UrdfError
from somik.models import MODEL_OPTIONS, ArmModel, model_for
from somik.models.plane import ArmPlane, WorldPlane
from somik.path import PtpPath
from somik.robot import (
    DEFAULT_TOOL_FRAME,
    Chain,
    MeshWarning,
    chain_from_model,
    end_links,
    home_pose,
    load_chain,
    load_urdf_model,
    position_ik,
)

ROBOTS_PACKAGE = "example-robot-data"
"""The Python distribution holding the published arms' URDFs and meshes."""


@dataclass(frozen=True)
class PublishedArm:
    """One published arm: its URDF inside ``example-robot-data`` and the tool frame used."""

    urdf: str
    """Path of the URDF inside the package's data folder (``share/example-robot-data``)."""
    tool_frame: str
    """Link whose origin is the tool point (a tool centre point where the URDF names one)."""
    description: str
    """What the arm is, for the help text."""


PUBLISHED_ARMS: dict[str, PublishedArm] = {
    "panda": PublishedArm(
        "robots/panda_description/urdf/panda.urdf", "panda_hand_tcp",
        "Franka Emika Panda, 7 joints, tool point between the fingers"),
    "ur5": PublishedArm(
        "robots/ur_description/urdf/ur5_robot.urdf", "tool0",
        "Universal Robots UR5, 6 joints, tool flange"),
    "kinova": PublishedArm(
        "robots/kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
        "Kinova Jaco 2 (j2s6s200), 6 joints, end effector"),
    "xarm7": PublishedArm(
        "robots/xarm_description/urdf/xarm7.urdf", "link_eef",
        "UFACTORY xArm 7, 7 joints, tool flange"),
    "so100": PublishedArm(
        "robots/so_arm_description/urdf/so100.urdf", "jaw",
        "SO-100 teaching arm: waist, 3 pitch joints, wrist roll, gripper; tool point at the "
        "jaw hinge"),
    "so101": PublishedArm(
        "robots/so_arm_description/urdf/so101.urdf", "gripper_frame_link",
        "SO-101 teaching arm: waist, 3 pitch joints, wrist roll; tool point at the gripper frame"),
    "z1": PublishedArm(
        "robots/z1_description/urdf/z1.urdf", "gripperStator",
        "Unitree Z1, 6 joints, gripper"),
}
"""``--robot`` name -> published arm (the names in the order the help lists them)."""


def robots_data_root() -> Path | None:
    """The data folder of the installed ``example-robot-data`` (the folder named like the
    package, with its package.xml), or None when the package is not installed."""
    try:
        dist = importlib.metadata.distribution(ROBOTS_PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        return None
    root = Path(str(dist.locate_file(f"cmeel.prefix/share/{ROBOTS_PACKAGE}")))
    return root if root.is_dir() else None


def published_urdf(name: str) -> tuple[Path, str]:
    """URDF file and tool frame of the published arm ``name``.

    Raises:
        ConfigError: an unknown name (the message lists the known ones), or the package is not
            installed (the message says how to get it).
    """
    if name not in PUBLISHED_ARMS:
        raise ConfigError(
            f"robot {name!r} is not a published arm somik knows; choose one of "
            f"{', '.join(PUBLISHED_ARMS)} (or give its URDF with --urdf)"
        )
    root = robots_data_root()
    if root is None:
        raise ConfigError(
            f"robot {name!r} comes from the {ROBOTS_PACKAGE} package, which is not installed; "
            f"get it with: pip install 'somik[robots]'"
        )
    arm = PUBLISHED_ARMS[name]
    urdf = root / arm.urdf
    if not urdf.is_file():
        raise ConfigError(
            f"robot {name!r}: {urdf} is missing from the installed {ROBOTS_PACKAGE}; "
            f"reinstall it with: pip install --force-reinstall 'somik[robots]'"
        )
    return urdf, arm.tool_frame


RobotName = Literal[tuple(PUBLISHED_ARMS)]  # type: ignore[valid-type]
"""The names ``--robot`` accepts (tyro lists them in the help)."""


def with_robot(
    config: SomikConfig,
    *,
    urdf: str | os.PathLike[str] | None = None,
    name: str | None = None,
    tool_frame: str | None = None,
    package_path: tuple[str | os.PathLike[str], ...] = (),
) -> SomikConfig:
    """``config`` with the command line's arm options: ``--urdf`` or ``--robot`` (either one
    replaces the arm the config names), ``--tool-frame``, and ``--package-path`` folders added
    before the config's."""
    if urdf is not None and name is not None:
        raise ConfigError("--urdf and --robot both name the arm; give one of them")
    robot = config.robot
    if urdf is not None:
        robot = dataclasses.replace(robot, urdf=str(urdf), name="")
    if name is not None:
        robot = dataclasses.replace(robot, name=name, urdf="")
    if tool_frame is not None:
        robot = dataclasses.replace(robot, tool_frame=tool_frame)
    if package_path:
        paths = (*(str(p) for p in package_path), *robot.package_path)
        robot = dataclasses.replace(robot, package_path=paths)
    return dataclasses.replace(config, robot=robot)


def resolve_robot(config: SomikConfig) -> SomikConfig:
    """``config`` with ``robot.name`` turned into its URDF and tool frame (a tool frame given
    explicitly wins); unchanged when no name is given."""
    robot = config.robot
    if not robot.name:
        return config
    if robot.urdf:
        raise ConfigError(
            f"robot {robot.name!r} and urdf {robot.urdf!r} both name the arm; give one of them"
        )
    urdf, tool_frame = published_urdf(robot.name)
    if robot.tool_frame != DEFAULT_TOOL_FRAME:
        tool_frame = robot.tool_frame
    return dataclasses.replace(
        config, robot=dataclasses.replace(robot, name="", urdf=str(urdf), tool_frame=tool_frame)
    )


# --------------------------------------------------------------------------------------------
# A default path inside a foreign arm's workspace

def reach(chain: Chain) -> float:
    """The arm's reach, m: the summed distances from the first joint's origin through every
    later joint origin to the tool point, at the home pose (no point can be farther)."""
    points = chain.fk(home_pose(chain))[:, :3, 3]
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def arm_scale(chain: Chain) -> float:
    """The arm's size relative to the paper's arm: its :func:`reach` over the paper's arm's."""
    return reach(chain) / reach(load_chain())


_DIRECTIONS = ((0.0, 0.0, -1.0), (-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0),
               (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
"""Directions tried, in order, for the default path: down, then each horizontal, then up."""


def default_path(
    chain: Chain,
    model: ArmModel,
    fraction: float = 0.25,
    samples: int = 11,
    tolerance_m: float = 1e-6,
    singular_m_per_rad: float = 1e-3,
) -> PathConfig:
    """A straight path inside the arm's own workspace (for an arm other than the paper's).

    The rule: the start is the tool point at the arm's home pose
    (:func:`somik.robot.home_pose`: each joint in the middle of its limits; where that pose is
    singular, the tool point unable to move in some direction (a stretched arm: the smallest
    singular value of the positional Jacobian below ``singular_m_per_rad``), nudged off it
    by 0.1 rad per joint, alternately up and down); the end lies
    ``fraction`` of the arm's :func:`reach` away along the first of down, back
    (-x), forward (+x), -y, +y, up that ends above the floor the base stands on (root-frame
    z >= 0) and for which ``samples`` evenly spaced points of the line
    (both ends included) are each reached within ``tolerance_m`` by joint angles within the
    limits (damped least squares from the home pose, continued along the line, each step also
    tried from the previous solution nudged by 0.1 rad per joint). The path is built for
    ``model``, the model that will learn it (:meth:`ArmSetup.model` of a path not chosen yet):
    the joints it moves are the model's :meth:`~somik.models.base.ArmModel.path_joints`, and
    its principal axis :meth:`~somik.models.base.ArmModel.path_axis`, which may also refuse
    the line (the planar model: the waist and the planar joints move, the principal axis runs
    from the home pose's to that of the solution at the end, and every sample must also be
    reached with its principal axis by the closed form on the home pose's elbow branch; any
    other: every joint moves and the principal axis is 0).

    Raises:
        UrdfError: no direction gives a reachable line (the message says so).
    """
    q_home = home_pose(chain)
    length = fraction * reach(chain)
    if length < 1e-4:
        raise UrdfError(
            f"the arm reaches {reach(chain):.3g} m, too little for a default path; give the "
            f"path with --start and --end"
        )
    cols = model.path_joints()
    s = np.linspace(0.0, 1.0, samples)
    nudge = np.zeros(chain.n_joints)
    nudge[cols] = 0.1 * (-1.0) ** np.arange(len(cols))  # rad, alternating
    J = chain.jacobian(q_home)[:3][:, cols]
    if np.linalg.svd(J, compute_uv=False).min() < singular_m_per_rad:
        q_home = np.clip(q_home + nudge, chain.lower, chain.upper)  # off a stretched pose
    p_start = chain.tool_position(q_home)
    for direction in _DIRECTIONS:
        p_end = p_start + length * np.asarray(direction)
        if p_end[2] < 0.0:  # into the floor the base stands on
            continue
        points = p_start + s[:, None] * (p_end - p_start)
        q, ok = q_home, True
        for p in points[1:]:
            # from the previous solution, else nudged off it (a stretched home pose is singular)
            for seed in (q, q + nudge):
                q_new = position_ik(chain, seed, p, cols)
                if np.linalg.norm(chain.tool_position(q_new) - p) <= tolerance_m:
                    break
            else:
                ok = False
                break
            q = q_new
        if not ok:
            continue
        phi = model.path_axis(q_home, q, points, s)
        if phi is None:
            continue
        return PathConfig(
            start=tuple(float(v) for v in p_start),
            end=tuple(float(v) for v in p_end),
            phi_start_deg=math.degrees(phi[0]),
            phi_end_deg=math.degrees(phi[1]),
        )
    raise UrdfError(
        f"found no straight path of {length:.3g} m from the home pose's tool point that the arm "
        f"reaches within its joint limits; give the path with --start and --end"
    )


class PathWarning(UserWarning):
    """No default path was found inside a foreign arm's workspace; the paper's is used."""


@dataclass(frozen=True, eq=False)
class ArmSetup:
    """The arm a configuration runs on, loaded once: what the commands, the figures, the
    search, the benchmarks and the app all take (:meth:`load`).

    Attributes:
        config: The configuration resolved: ``robot.name`` turned into its URDF and tool frame
            (:func:`resolve_robot`), the tool frame chosen where :meth:`load` chose it, and a
            foreign arm's path still at the paper's default replaced by :attr:`default_path`
            (so a configuration saved from it states the path used).
        chain: The serial chain to ``config.robot.tool_frame``.
        tool_frames: The end links offered as the tool frame: the chain's first, then the other
            leaves of the URDF's tree ending a chain of the same joints (one only where the
            tree does not branch).
        foreign: Whether the arm is another than the bundled arm of the paper.
        urdf_model: The :class:`yourdfpy.URDF` with its visual meshes, what the app draws
            (loaded with ``meshes=True``); None without meshes or when there is nothing to draw.
        warnings: The messages of loading: meshes left out, the tool frame chosen, no default
            path found (each also given to ``warn`` or warned about as it happened).
    """

    config: SomikConfig
    chain: Chain
    tool_frames: tuple[str, ...]
    foreign: bool = False
    urdf_model: Any = None
    warnings: tuple[str, ...] = ()
    _memo: dict[tuple[Any, ...], Any] = field(default_factory=dict, init=False, repr=False)
    """What was worked out for this chain: models, default paths (shared by the set-ups
    :meth:`_replaced` makes of the same chain)."""
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    @classmethod
    def load(
        cls,
        config: SomikConfig,
        *,
        meshes: bool = False,
        warn: Callable[[str], None] | None = None,
        first_end_link: bool = False,
    ) -> ArmSetup:
        """Load the arm of ``config.robot`` (the bundled arm when ``urdf`` and ``name`` are
        empty), its URDF read once.

        Args:
            config: The configuration (``robot`` and ``path`` sections are resolved).
            meshes: Load the visual meshes too (:attr:`urdf_model`; the app draws them).
            warn: Given each message of :attr:`warnings` (the command line prints one line);
                default: :func:`warnings.warn` (a :class:`PathWarning` for the path,
                :class:`~somik.robot.MeshWarning` for a mesh).
            first_end_link: Where the URDF's tree branches and the default tool frame is not
                one of its links, take its first end link (with a warning) instead of refusing
                it (the app, whose tool-frame menu offers the others).

        Raises:
            ConfigError: an unknown published arm, or one not installed.
            UrdfError: the URDF cannot be read as a serial chain to the tool frame.
        """
        config = resolve_robot(config)
        robot = config.robot
        urdf = Path(robot.urdf) if robot.urdf else bundled_urdf()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if not meshes:
                warnings.simplefilter("ignore", MeshWarning)  # kinematics needs no meshes
            model = load_urdf_model(urdf, build_scene_graph=meshes, load_meshes=meshes,
                                    package_path=robot.package_path)
            links = end_links(model, urdf)
            if first_end_link and robot.tool_frame == DEFAULT_TOOL_FRAME and len(links) > 1 and (
                    DEFAULT_TOOL_FRAME not in links):  # a branched tree: its first end link
                first = next(iter(links))
                config = dataclasses.replace(
                    config, robot=dataclasses.replace(robot, tool_frame=first))
                warnings.warn(
                    f"URDF {urdf} branches and names no tool frame; the tool point is the end "
                    f"link {first!r} (choose another under Path > Tool frame)", stacklevel=1,
                )
            chain = chain_from_model(model, config.robot.tool_frame, urdf)
        frames = (chain.tool_frame, *(name for name, joints in links.items()
                                      if joints == chain.joint_names and name != chain.tool_frame))
        drawn = meshes and model.scene is not None and len(model.scene.geometry) > 0
        setup = cls(config, chain, frames, _is_foreign(urdf), model if drawn else None)
        messages = [(str(w.message), w.category) for w in caught]
        if setup.foreign and config.path == PathConfig():
            path, reason = setup.found_default_path
            if reason is None:
                setup = setup._replaced(config=dataclasses.replace(config, path=path))
            else:
                messages.append((reason, PathWarning))
        for message, category in messages:
            if warn is None:
                warnings.warn(message, category, stacklevel=2)
            else:
                warn(message)
        return setup._replaced(warnings=tuple(m for m, _ in messages))

    @classmethod
    def for_chain(cls, chain: Chain, config: SomikConfig | None = None) -> ArmSetup:
        """The set-up of a chain loaded already (a script's or a test's), with ``config``
        (default :class:`~somik.config.SomikConfig`) as it is: no URDF is read, the chain's
        tool frame is the only one offered, and the arm counts as the paper's."""
        return cls(SomikConfig() if config is None else config, chain, (chain.tool_frame,))

    @functools.cached_property
    def path(self) -> PtpPath:
        """The configured path (``config.path``)."""
        return PtpPath.from_config(self.config.path)

    def model(self, path: PtpPath | None, learning: LearningConfig) -> ArmModel:
        """The arm model learning ``path`` (None: a path not chosen yet) with ``learning``'s
        options, worked out once per path and per the options that choose it
        (:data:`somik.models.MODEL_OPTIONS`): the same object for the same path and options."""
        key = ("model", _path_key(path), _options(learning))
        with self._lock:
            if key not in self._memo:
                self._memo[key] = model_for(self.chain, path, learning)
            return self._memo[key]

    @functools.cached_property
    def drawing_plane(self) -> ArmPlane | WorldPlane:
        """The plane the configured path's model draws in
        (:meth:`~somik.models.base.ArmModel.drawing_plane`: its arm plane, or the world's x-z
        plane): where the app keeps the path's handles and draws the workspace."""
        return self.model(self.path, self.config.learning).drawing_plane()

    @property
    def found_default_path(self) -> tuple[PathConfig, str | None]:
        """The arm's default path and None, or the paper's path and why no default path was
        found (worked out once). The bundled arm's default is the paper's path; another arm's
        is :func:`default_path`, built for the model that learns a path not chosen yet."""
        if not self.foreign:
            return PathConfig(), None
        learning = self.config.learning
        key = ("default path", _options(learning))
        if key not in self._memo:  # outside the lock: the search asks model()
            try:
                found = default_path(self.chain, self.model(None, learning)), None
            except UrdfError as exc:  # keep the paper's path; say why
                found = PathConfig(), f"{exc}; the paper's path is used"
            self._memo.setdefault(key, found)
        return self._memo[key]

    @property
    def default_path(self) -> PathConfig:
        """The path a configuration that names none runs on (see :attr:`found_default_path`)."""
        return self.found_default_path[0]

    @functools.cached_property
    def scale(self) -> float:
        """The arm's size relative to the paper's arm (:func:`arm_scale`; 1 for the bundled
        arm): the app's camera is placed by it."""
        return arm_scale(self.chain) if self.foreign else 1.0

    def with_tool_frame(
        self, tool_frame: str, warn: Callable[[str], None] | None = None
    ) -> ArmSetup:
        """The same arm with another of its :attr:`tool_frames` as the tool point: its own
        default path where the arm is not the paper's (the configured path kept where none is
        found, said by ``warn`` or a :class:`PathWarning`); the bundled arm keeps its path.

        Raises:
            ConfigError: ``tool_frame`` is not one of :attr:`tool_frames` (the message lists
                them).
        """
        if tool_frame not in self.tool_frames:
            raise ConfigError(
                f"tool frame {tool_frame!r} is not an end link of this arm; choose one of "
                f"{', '.join(self.tool_frames)}"
            )
        robot = dataclasses.replace(self.config.robot, tool_frame=tool_frame)
        config = dataclasses.replace(self.config, robot=robot)
        chain = load_chain(robot.urdf or None, tool_frame)
        setup = dataclasses.replace(self, config=config, chain=chain)  # its own models
        path, reason = setup.found_default_path
        if reason is not None:
            if warn is None:
                warnings.warn(reason, PathWarning, stacklevel=2)
            else:
                warn(reason)
        elif setup.foreign:
            setup = setup._replaced(config=dataclasses.replace(config, path=path))
        return setup

    def _replaced(self, **changes: Any) -> ArmSetup:
        """``dataclasses.replace(self, **changes)`` sharing what was worked out for the chain
        (the chain itself not among the changes)."""
        setup = dataclasses.replace(self, **changes)
        object.__setattr__(setup, "_memo", self._memo)
        object.__setattr__(setup, "_lock", self._lock)
        return setup


def _is_foreign(urdf: Path) -> bool:
    """Whether ``urdf`` is another file than the bundled arm's."""
    try:
        return urdf.resolve() != bundled_urdf().resolve()
    except (OSError, ValueError):
        return True


def _options(learning: LearningConfig) -> tuple[Any, ...]:
    """The learning options that choose the model (:data:`somik.models.MODEL_OPTIONS`)."""
    return tuple(getattr(learning, name) for name in MODEL_OPTIONS)


def _path_key(path: PtpPath | None) -> tuple[float, ...] | None:
    """What :meth:`ArmSetup.model` tells paths apart by: every number of the path."""
    if path is None:
        return None
    ends = (path.R_world_start, path.R_world_end) if path.has_orientation else ()
    return tuple(float(v) for v in np.concatenate(
        [path.p_world_start, path.p_world_end, [path.phi_start, path.phi_end],
         *(R.ravel() for R in ends)]))
