"""Published arms by name, and the set-up a configuration asks for (which URDF, which path).

:data:`PUBLISHED_ARMS` is the one registry of the arms ``--robot NAME`` offers: each name gives a
URDF inside the ``example-robot-data`` package (``pip install 'somik[robots]'``) and the tool
frame chosen for it. :func:`resolve_robot` turns a configuration's ``[robot]`` section into the
URDF file and tool frame to load, and :func:`arm_setup` the configuration into what every
command runs on: the chain, and the path, which for an arm other than the paper's is a default
path inside that arm's own workspace unless one is configured (see :func:`default_path`).
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from somik.config import LearningConfig, PathConfig, SomikConfig
from somik.data import bundled_urdf
from somik.errors import ConfigError, UrdfError
from somik.models import model_for
from somik.robot import DEFAULT_TOOL_FRAME, Chain, PlanarArm, home_pose, load_chain, position_ik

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


def _turns_into(angle: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Whether each angle, or one of its shifts by a whole turn, lies within its limits."""
    return np.any([(angle + k * 2.0 * math.pi >= lower) & (angle + k * 2.0 * math.pi <= upper)
                   for k in (-1, 0, 1)], axis=0)


def _closed_form_ok(arm: PlanarArm, p_world: np.ndarray, phi: np.ndarray, elbow: int) -> bool:
    """Whether every point is reached with its principal axis on the ``elbow`` branch by the
    closed form, within the joint limits (the readout's test of reachability)."""
    azimuth, r, z = arm.to_plane(p_world)
    theta, reachable = arm.ik(r, z, phi, elbow)
    inside = np.all(_turns_into(theta, arm.lower, arm.upper), axis=-1)
    waist = _turns_into(azimuth, arm.waist_lower, arm.waist_upper)
    return bool(np.all(reachable & inside & waist))


def default_path(
    chain: Chain,
    fraction: float = 0.25,
    samples: int = 11,
    tolerance_m: float = 1e-6,
    singular_m_per_rad: float = 1e-3,
    learning: LearningConfig | None = None,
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
    tried from the previous solution nudged by 0.1 rad per joint). The path is built for the
    model that will learn it (:func:`somik.models.model_for` of the chain, a path that gives
    no orientation and ``learning``, default :class:`~somik.config.LearningConfig`: the one
    place an arm is classified): where that model has an arm plane (the paper's type, the
    planar model) only the waist and the planar joints move, the principal axis runs from the
    home pose's to that of the solution at the end, and every sample must also be reached
    with its principal axis by the closed form on the home pose's elbow branch; otherwise
    every joint moves and the principal axis is 0.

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
    plane = model_for(chain, None, LearningConfig() if learning is None else learning).plane()
    arm = None if plane is None else plane.arm
    cols = (np.arange(chain.n_joints) if arm is None
            else np.array([arm.waist_index, *arm.planar_indices]))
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
        phi = (0.0, 0.0)
        if arm is not None:
            theta_home = arm.theta_of(q_home)
            phi = (float(arm.phi(theta_home)), float(arm.phi(arm.theta_of(q))))
            elbow = -1 if np.sin(theta_home[1]) < 0 else 1
            if not _closed_form_ok(arm, points, phi[0] + s * (phi[1] - phi[0]), elbow):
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


def is_foreign(config: SomikConfig) -> bool:
    """Whether the configured arm is another than the bundled arm of the paper."""
    if not config.robot.urdf:
        return False
    try:
        return Path(config.robot.urdf).resolve() != bundled_urdf().resolve()
    except (OSError, ValueError):
        return True


def arm_setup(
    config: SomikConfig, warn: Callable[[str], None] | None = None
) -> tuple[SomikConfig, Chain]:
    """The configuration every command runs on, and its chain.

    ``robot.name`` becomes its URDF and tool frame (:func:`resolve_robot`); for an arm other
    than the bundled one whose path is still the paper's default (``[path]`` not configured,
    no --start/--end), the path becomes :func:`default_path`, so the returned configuration
    (saved with --save-config) states the path used. When no such path is found the paper's
    path stays, with a :class:`PathWarning` saying so (or ``warn(message)`` when given: the
    command line prints one line).
    """
    config = resolve_robot(config)
    chain = load_chain(config.robot.urdf or None, config.robot.tool_frame)
    if is_foreign(config) and config.path == PathConfig():
        try:
            config = dataclasses.replace(
                config, path=default_path(chain, learning=config.learning))
        except UrdfError as exc:  # keep the paper's path; say why
            message = f"{exc}; the paper's path is used"
            if warn is None:
                warnings.warn(message, PathWarning, stacklevel=2)
            else:
                warn(message)
    return config, chain
