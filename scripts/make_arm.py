"""Make the paper's RRRR arm: ``urdf/somik_arm.urdf`` and its meshes in ``assets/meshes/``.

The arm of Fig. 3 of the paper, 1 normalised unit = 1 m: a base fixed to the world, ``waist``
about +z, ``shoulder`` about +y at height L0 = 0.35, ``elbow`` and ``wrist`` about +y L1 = 0.21 and
L2 = 0.16 further along the arm, a two-finger hold-type gripper and the frame ``tool_tip``
L3 = 0.25 beyond the wrist axis. Zero is the arm pointing straight up; positive shoulder, elbow
and wrist angles tilt it toward +x.

Links are hollow rectangular aluminium tubes; each joint carries a DC motor with a 100:1
gearbox in a cylindrical housing on the parent side of the joint. Mass, centre of mass and
inertia of every link are computed from the same solids that make up its meshes (trimesh mass
properties), so that the dynamics of the tracking experiment mean something. Velocity limits are
the motors' no-load speed through the gearbox (somik's default MotorConfig); effort limits the
gearbox's continuous rating.

Usage: ``python scripts/make_arm.py`` (writes into the repository; the outputs are committed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import trimesh
import tyro

from somik.config import PAPER_DRIVE, MotorConfig

L0, L1, L2, L3 = 0.35, 0.21, 0.16, 0.25
"""The paper's link lengths (m): shoulder height, upper arm, forearm, wrist axis to tool tip."""

ALUMINIUM_DENSITY = 2700.0  # kg/m^3
BASE_HEIGHT = 0.04  # m, top of the pedestal, where the waist turns
GEARBOX_CONTINUOUS_TORQUE = 12.0  # N m, continuous output torque of a 100:1 planetary gearbox
SECTIONS = 48  # facets around each cylinder

MATERIALS = {
    "base": (0.25, 0.27, 0.30, 1.0),
    "aluminium": (0.78, 0.80, 0.83, 1.0),
    "motor": (0.93, 0.47, 0.13, 1.0),
    "gripper": (0.20, 0.22, 0.25, 1.0),
}


@dataclass(frozen=True)
class Housing:
    """A motor + gearbox in a cylindrical housing, its axis along y."""

    radius: float
    length: float
    mass: float
    z: float


def box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> trimesh.Trimesh:
    """An axis-aligned box from corner ``lo`` to corner ``hi`` (m)."""
    lo_a, hi_a = np.asarray(lo), np.asarray(hi)
    return trimesh.creation.box(
        extents=hi_a - lo_a, transform=trimesh.transformations.translation_matrix((lo_a + hi_a) / 2)
    )


def tube(width_x: float, width_y: float, wall: float, z0: float, z1: float) -> trimesh.Trimesh:
    """A hollow rectangular tube along z from z0 to z1: four non-overlapping wall plates."""
    hx, hy = width_x / 2, width_y / 2
    plates = [
        box((-hx, -hy, z0), (-hx + wall, hy, z1)),
        box((hx - wall, -hy, z0), (hx, hy, z1)),
        box((-hx + wall, -hy, z0), (hx - wall, -hy + wall, z1)),
        box((-hx + wall, hy - wall, z0), (hx - wall, hy, z1)),
    ]
    return trimesh.util.concatenate(plates)


def cylinder_z(radius: float, z0: float, z1: float) -> trimesh.Trimesh:
    """A solid cylinder about the z axis from z0 to z1."""
    return trimesh.creation.cylinder(
        radius=radius, segment=((0, 0, z0), (0, 0, z1)), sections=SECTIONS
    )


def housing_mesh(h: Housing) -> trimesh.Trimesh:
    """The housing as a solid cylinder about y, centred on the joint axis at height h.z."""
    return trimesh.creation.cylinder(
        radius=h.radius,
        segment=((0, -h.length / 2, h.z), (0, h.length / 2, h.z)),
        sections=SECTIONS,
    )


def mass_properties(
    parts: list[tuple[trimesh.Trimesh, float]],
) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), com (3,) and inertia (3, 3) about the com of solids given with their mass."""
    masses, coms, inertias = [], [], []
    for mesh, mass in parts:
        assert mesh.is_volume, "every part must be a closed solid"
        m = mesh.copy()
        m.density = mass / m.volume
        masses.append(m.mass)
        coms.append(m.center_mass)
        inertias.append(m.moment_inertia)
    total = float(sum(masses))
    com = sum(mi * ci for mi, ci in zip(masses, coms, strict=True)) / total
    inertia = np.zeros((3, 3))
    for mi, ci, Ii in zip(masses, coms, inertias, strict=True):
        d = ci - com
        inertia += Ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
    return total, com, inertia


def aluminium(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, float]:
    return mesh, ALUMINIUM_DENSITY * mesh.volume


def num(value: float) -> str:
    """A number for the URDF, round-off residue (below 1e-12) written as 0."""
    return "0" if abs(value) < 1e-12 else f"{float(value):.9g}"


def fmt(values: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(num(v) for v in values)


@dataclass
class LinkSpec:
    name: str
    visuals: list[tuple[str, trimesh.Trimesh, str]]
    """(mesh name, mesh in the link frame, material)."""
    solids: list[tuple[trimesh.Trimesh, float]]
    """(solid, mass in kg) for the inertial."""
    collisions: list[ET.Element]


def collision_box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> ET.Element:
    c = ET.Element("collision")
    centre = (np.asarray(lo) + np.asarray(hi)) / 2
    ET.SubElement(c, "origin", xyz=fmt(centre), rpy="0 0 0")
    g = ET.SubElement(c, "geometry")
    ET.SubElement(g, "box", size=fmt(np.asarray(hi) - np.asarray(lo)))
    return c


def collision_cylinder(radius: float, length: float, xyz: tuple[float, float, float],
                       about_y: bool) -> ET.Element:
    c = ET.Element("collision")
    ET.SubElement(c, "origin", xyz=fmt(xyz), rpy=f"{math.pi / 2:.9g} 0 0" if about_y else "0 0 0")
    g = ET.SubElement(c, "geometry")
    ET.SubElement(g, "cylinder", radius=f"{radius:.9g}", length=f"{length:.9g}")
    return c


def housing_collision(h: Housing) -> ET.Element:
    return collision_cylinder(h.radius, h.length, (0.0, 0.0, h.z), about_y=True)


def arm_links() -> list[LinkSpec]:
    """The links of the arm with their meshes, solids and collision shapes."""
    shoulder = Housing(radius=0.040, length=0.090, mass=0.40, z=L0 - BASE_HEIGHT)
    elbow = Housing(radius=0.034, length=0.080, mass=0.35, z=L1)
    wrist = Housing(radius=0.030, length=0.070, mass=0.30, z=L2)
    pedestal = cylinder_z(0.09, 0.0, BASE_HEIGHT)
    waist_motor = cylinder_z(0.035, 0.0, BASE_HEIGHT)  # inside the pedestal, 0.4 kg
    base = LinkSpec(
        "base_link",
        [("base", pedestal, "base")],
        [aluminium(pedestal), (waist_motor, 0.40)],
        [collision_cylinder(0.09, BASE_HEIGHT, (0, 0, BASE_HEIGHT / 2), about_y=False)],
    )

    column_top = shoulder.z - shoulder.radius
    turntable = cylinder_z(0.07, 0.0, 0.015)
    column = tube(0.06, 0.06, 0.003, 0.015, column_top)
    turret = LinkSpec(
        "turret_link",
        [
            ("turret", trimesh.util.concatenate([turntable, column]), "aluminium"),
            ("shoulder_housing", housing_mesh(shoulder), "motor"),
        ],
        [aluminium(turntable), aluminium(column), (housing_mesh(shoulder), shoulder.mass)],
        [
            collision_cylinder(0.07, 0.015, (0, 0, 0.0075), about_y=False),
            collision_box((-0.03, -0.03, 0.015), (0.03, 0.03, column_top)),
            housing_collision(shoulder),
        ],
    )

    upper = tube(0.04, 0.05, 0.003, 0.0, L1)
    upper_arm = LinkSpec(
        "upper_arm_link",
        [("upper_arm", upper, "aluminium"), ("elbow_housing", housing_mesh(elbow), "motor")],
        [aluminium(upper), (housing_mesh(elbow), elbow.mass)],
        [collision_box((-0.02, -0.025, 0.0), (0.02, 0.025, L1)), housing_collision(elbow)],
    )

    fore = tube(0.035, 0.045, 0.003, 0.0, L2)
    forearm = LinkSpec(
        "forearm_link",
        [("forearm", fore, "aluminium"), ("wrist_housing", housing_mesh(wrist), "motor")],
        [aluminium(fore), (housing_mesh(wrist), wrist.mass)],
        [collision_box((-0.0175, -0.0225, 0.0), (0.0175, 0.0225, L2)), housing_collision(wrist)],
    )

    palm_z0, palm_z1 = 0.13, 0.15
    hand_tube = tube(0.03, 0.04, 0.003, 0.0, palm_z0)
    palm = box((-0.05, -0.02, palm_z0), (0.05, 0.02, palm_z1))
    hand = LinkSpec(
        "hand_link",
        [("hand", trimesh.util.concatenate([hand_tube, palm]), "aluminium")],
        [aluminium(hand_tube), aluminium(palm)],
        [
            collision_box((-0.015, -0.02, 0.0), (0.015, 0.02, palm_z0)),
            collision_box((-0.05, -0.02, palm_z0), (0.05, 0.02, palm_z1)),
        ],
    )

    # A finger in its own frame: a plate up to the tool tip height, a pad pointing inward (-x).
    finger_length = L3 - palm_z1
    plate = box((-0.006, -0.015, 0.0), (0.006, 0.015, finger_length))
    pad = box((-0.016, -0.015, finger_length - 0.02), (-0.006, 0.015, finger_length))
    fingers = [
        LinkSpec(
            name,
            [("finger", trimesh.util.concatenate([plate, pad]), "gripper")],
            [aluminium(plate), aluminium(pad)],
            [collision_box((-0.016, -0.015, 0.0), (0.006, 0.015, finger_length))],
        )
        for name in ("finger_left_link", "finger_right_link")
    ]
    return [base, turret, upper_arm, forearm, hand, *fingers]


def joint(
    name: str,
    kind: str,
    parent: str,
    child: str,
    xyz: tuple[float, float, float],
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
    axis: tuple[float, float, float] | None = None,
    limit_deg: float | None = None,
    velocity: float = 0.0,
) -> ET.Element:
    j = ET.Element("joint", name=name, type=kind)
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    ET.SubElement(j, "origin", xyz=fmt(xyz), rpy=fmt(rpy))
    if axis is not None:
        ET.SubElement(j, "axis", xyz=fmt(axis))
    if limit_deg is not None:
        ET.SubElement(
            j,
            "limit",
            lower=f"{-math.radians(limit_deg):.12g}",
            upper=f"{math.radians(limit_deg):.12g}",
            velocity=f"{velocity:.4g}",
            effort=f"{GEARBOX_CONTINUOUS_TORQUE:.4g}",
        )
    return j


def build(mesh_dir: Path) -> ET.Element:
    """Write the meshes into ``mesh_dir`` and return the URDF's <robot> element."""
    motors = MotorConfig()
    no_load_speed = motors.supply_voltage[0] / motors.back_emf_constant[0]  # rad/s at the motor
    velocity = no_load_speed / PAPER_DRIVE["gear_ratio"][0]  # rad/s at the joint

    robot = ET.Element("robot", name="somik_arm")
    for name, rgba in MATERIALS.items():
        ET.SubElement(ET.SubElement(robot, "material", name=name), "color", rgba=fmt(rgba))

    written: set[str] = set()
    for spec in arm_links():
        link = ET.SubElement(robot, "link", name=spec.name)
        mass, com, inertia = mass_properties(spec.solids)
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz=fmt(com), rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=f"{mass:.9g}")
        ET.SubElement(
            inertial,
            "inertia",
            ixx=num(inertia[0, 0]), ixy=num(inertia[0, 1]), ixz=num(inertia[0, 2]),
            iyy=num(inertia[1, 1]), iyz=num(inertia[1, 2]), izz=num(inertia[2, 2]),
        )
        for mesh_name, mesh, material in spec.visuals:
            if mesh_name not in written:
                mesh.export(mesh_dir / f"{mesh_name}.stl")
                written.add(mesh_name)
            visual = ET.SubElement(link, "visual", name=mesh_name)
            ET.SubElement(visual, "origin", xyz="0 0 0", rpy="0 0 0")
            geometry = ET.SubElement(visual, "geometry")
            uri = f"package://somik/assets/meshes/{mesh_name}.stl"
            ET.SubElement(geometry, "mesh", filename=uri)
            ET.SubElement(visual, "material", name=material)
        link.extend(spec.collisions)
    ET.SubElement(robot, "link", name="tool_tip")

    finger_x = 0.035
    robot.extend([
        joint("waist", "revolute", "base_link", "turret_link", (0, 0, BASE_HEIGHT),
              axis=(0, 0, 1), limit_deg=170, velocity=velocity),
        joint("shoulder", "revolute", "turret_link", "upper_arm_link", (0, 0, L0 - BASE_HEIGHT),
              axis=(0, 1, 0), limit_deg=120, velocity=velocity),
        joint("elbow", "revolute", "upper_arm_link", "forearm_link", (0, 0, L1),
              axis=(0, 1, 0), limit_deg=150, velocity=velocity),
        joint("wrist", "revolute", "forearm_link", "hand_link", (0, 0, L2),
              axis=(0, 1, 0), limit_deg=150, velocity=velocity),
        joint("finger_left_joint", "fixed", "hand_link", "finger_left_link",
              (finger_x, 0, 0.15)),
        joint("finger_right_joint", "fixed", "hand_link", "finger_right_link",
              (-finger_x, 0, 0.15), rpy=(0, 0, math.pi)),
        joint("tool_tip_joint", "fixed", "hand_link", "tool_tip", (0, 0, L3)),
    ])
    return robot


def main(root: Path | None = None) -> None:
    """Write ``urdf/somik_arm.urdf`` and ``assets/meshes/*.stl`` under ``root``.

    Args:
        root: The repository (the folder holding urdf/ and assets/); default: this script's.
    """
    root = Path(__file__).resolve().parents[1] if root is None else root
    mesh_dir = root / "assets" / "meshes"
    urdf_dir = root / "urdf"
    mesh_dir.mkdir(parents=True, exist_ok=True)
    urdf_dir.mkdir(parents=True, exist_ok=True)
    robot = build(mesh_dir)
    ET.indent(robot)
    text = (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by scripts/make_arm.py; edit that script, not this file. -->\n"
        + ET.tostring(robot, encoding="unicode")
        + "\n"
    )
    (urdf_dir / "somik_arm.urdf").write_text(text, encoding="utf-8")
    print(f"wrote {urdf_dir / 'somik_arm.urdf'} and {len(list(mesh_dir.glob('*.stl')))} meshes")


if __name__ == "__main__":
    tyro.cli(main)
