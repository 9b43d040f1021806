"""somik.robot on any serial-chain URDF: safe loading, chain reading, FK, Jacobian, planar view."""

from __future__ import annotations

import contextlib
import re
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from somik import robot
from somik.benchmarks import kinematics
from somik.data import data_root
from somik.errors import SomikError, UrdfError
from somik.robot import (
    MeshWarning,
    chain_from_model,
    end_links,
    load_chain,
    load_urdf_model,
    planar_view,
    resolve_mesh,
)
from somik.robot import urdf as robot_urdf

# A 6-joint arm unlike the paper's: offsets, rotated origins, non-axis-aligned axes, a
# continuous joint, fixed joints between actuated ones, a side branch and off-chain links.
SIX_JOINT_URDF = """<?xml version="1.0"?>
<robot name="six">
  <link name="world"/>
  <link name="base"><inertial><origin xyz="0 0 0.05"/><mass value="2"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="l1"><inertial><origin xyz="0.01 0.02 0.1" rpy="0.1 0.2 0.3"/><mass value="1.2"/>
    <inertia ixx="0.004" ixy="0.0001" ixz="0" iyy="0.005" iyz="0.0002" izz="0.003"/></inertial>
  </link>
  <link name="l1_bracket"><inertial><origin xyz="0 0.05 0"/><mass value="0.3"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.15 0 0"/><mass value="0.9"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.006"/></inertial></link>
  <link name="l3"/>
  <link name="l4"><inertial><mass value="0.5"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="l5"/>
  <link name="l6"/>
  <link name="flange"/>
  <link name="tcp"/>
  <link name="camera"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.05" rpy="0 0 0.4"/></joint>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2.5" effort="80"/></joint>
  <joint name="bracket" type="fixed"><parent link="l1"/><child link="l1_bracket"/>
    <origin xyz="0 0.03 0.1" rpy="0.3 0 0"/></joint>
  <joint name="j2" type="revolute"><parent link="l1_bracket"/><child link="l2"/>
    <origin xyz="0.02 0.05 0.03" rpy="1.5707963267948966 0 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2" upper="2.2" velocity="2" effort="60"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.3 0 0.01" rpy="0 0.2 0"/><axis xyz="1 1 1"/>
    <limit lower="-2.5" upper="2.5" velocity="3" effort="30"/></joint>
  <joint name="j4" type="continuous"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.05 0.25 0" rpy="-0.4 0.1 0.7"/><axis xyz="0 0 -1"/></joint>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="l5"/>
    <origin xyz="0 0 0.08"/><axis xyz="0.3 -0.2 0.9"/>
    <limit lower="-2" upper="2" velocity="4" effort="10"/></joint>
  <joint name="j6" type="revolute"><parent link="l5"/><child link="l6"/>
    <origin xyz="0 0.01 0.07" rpy="0 0 1"/><axis xyz="1 0 0"/>
    <limit lower="-6" upper="6" velocity="5" effort="5"/></joint>
  <joint name="flange_joint" type="fixed"><parent link="l6"/><child link="flange"/>
    <origin xyz="0 0 0.04" rpy="0.5 0 0"/></joint>
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/>
    <origin xyz="0.01 0.02 0.11" rpy="0 0 0"/></joint>
  <joint name="camera_joint" type="fixed"><parent link="l4"/><child link="camera"/>
    <origin xyz="0 0.05 0"/></joint>
</robot>
"""


def write(tmp_path: Path, text: str, name: str = "arm.urdf") -> Path:
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def minimal_urdf(body: str = "", joint_type: str = "revolute", extra: str = "") -> str:
    """Two links and a joint, with ``body`` inside link a and ``extra`` inside <robot>."""
    return f"""<robot name="m">
  <link name="a">{body}</link><link name="b"/>
  <joint name="j" type="{joint_type}"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>{extra}
</robot>"""


@pytest.fixture
def six_path(tmp_path: Path) -> Path:
    return write(tmp_path, SIX_JOINT_URDF)


def check_against_yourdfpy(path: Path, tool_frame: str, rng: np.random.Generator) -> None:
    chain = load_chain(path, tool_frame)
    model = load_urdf_model(path)
    q = rng.uniform(-np.pi, np.pi, (20, chain.n_joints))
    frames = chain.fk(q)
    assert frames.shape == (20, chain.n_joints + 1, 4, 4)
    assert model.actuated_joint_names == list(chain.joint_names)
    for k in range(len(q)):
        model.update_cfg(q[k])
        for i, frame in enumerate(chain.frame_names):
            np.testing.assert_allclose(frames[k, i], model.get_transform(frame), rtol=0, atol=1e-12)


def finite_difference_jacobian(chain: robot.Chain, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    J = np.zeros((6, chain.n_joints))
    for i in range(chain.n_joints):
        dq = np.zeros(chain.n_joints)
        dq[i] = h
        T_plus, T_minus = chain.fk(q + dq)[-1], chain.fk(q - dq)[-1]
        J[:3, i] = (T_plus[:3, 3] - T_minus[:3, 3]) / (2 * h)
        W = (T_plus[:3, :3] - T_minus[:3, :3]) / (2 * h) @ chain.fk(q)[-1, :3, :3].T
        J[3:, i] = (W[2, 1], W[0, 2], W[1, 0])
    return J


# --------------------------------------------------------------------------------------------
# FK and Jacobian


def test_bundled_fk_matches_yourdfpy() -> None:
    check_against_yourdfpy(data_root() / "urdf" / "somik_arm.urdf", "tool_tip",
                           np.random.default_rng(1))


def test_six_joint_fk_matches_yourdfpy(six_path: Path) -> None:
    check_against_yourdfpy(six_path, "tcp", np.random.default_rng(2))


def random_chain_urdf(rng: np.random.Generator, n_actuated: int) -> str:
    """A random serial chain: random origins and axes, fixed joints mixed in."""
    links, joints, parent, k = ['<link name="root"/>'], [], "root", 0
    for i in range(n_actuated):
        for kind in ["fixed"] * int(rng.integers(0, 2)) + [str(rng.choice(["revolute",
                                                                             "continuous"]))]:
            k += 1
            child = f"link{k}"
            xyz = " ".join(f"{v:.17g}" for v in rng.normal(0, 0.2, 3))
            rpy = " ".join(f"{v:.17g}" for v in rng.uniform(-np.pi, np.pi, 3))
            axis = " ".join(f"{v:.17g}" for v in rng.normal(size=3))
            body = "" if kind == "fixed" else f'<axis xyz="{axis}"/>'
            if kind == "revolute":
                body += '<limit lower="-3" upper="3" velocity="1" effort="1"/>'
            links.append(f'<link name="{child}"/>')
            joints.append(f'<joint name="j{k}_{i}" type="{kind}"><parent link="{parent}"/>'
                          f'<child link="{child}"/><origin xyz="{xyz}" rpy="{rpy}"/>{body}</joint>')
            parent = child
    links.append('<link name="tool"/>')
    joints.append(f'<joint name="tool_joint" type="fixed"><parent link="{parent}"/>'
                  '<child link="tool"/><origin xyz="0.1 0.2 0.3" rpy="0.3 0.2 0.1"/></joint>')
    return f'<robot name="random">{"".join(links)}{"".join(joints)}</robot>'


@pytest.mark.parametrize("seed", range(6))
def test_random_chains_match_yourdfpy(tmp_path: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    path = write(tmp_path, random_chain_urdf(rng, n_actuated=seed + 1))
    check_against_yourdfpy(path, "tool", rng)


def test_six_joint_chain_structure(six_path: Path) -> None:
    chain = load_chain(six_path, "tcp")
    assert chain.joint_names == ("j1", "j2", "j3", "j4", "j5", "j6")
    assert chain.frame_names == ("l1", "l2", "l3", "l4", "l5", "l6", "tcp")
    assert chain.root_link == "world"
    np.testing.assert_allclose(np.linalg.norm(chain.axes, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(chain.axes[1], (0, 0.6, 0.8))
    assert chain.lower[3] == -np.inf and chain.upper[3] == np.inf
    assert chain.velocity_limit[3] == np.inf
    np.testing.assert_array_equal(chain.lower[[0, 1, 2, 4, 5]], (-3, -2, -2.5, -2, -6))
    np.testing.assert_array_equal(chain.effort_limit[[0, 1, 2]], (80, 60, 30))
    # mount (fixed) folds into the first origin, bracket into the second.
    T = chain.T_parent_joint
    np.testing.assert_allclose(T[0][:3, 3], (0.1, -0.2, 0.05 + 0.12), atol=1e-15)
    # flange at z 0.04 rolled 0.5 rad about x, then tcp at (0.01, 0.02, 0.11) in the flange.
    c, s = np.cos(0.5), np.sin(0.5)
    np.testing.assert_allclose(
        chain.T_last_tool[:3, 3], (0.01, 0.02 * c - 0.11 * s, 0.04 + 0.02 * s + 0.11 * c),
        atol=1e-15,
    )
    with pytest.raises(ValueError):
        chain.axes[0, 0] = 1.0  # read-only


def test_single_configuration_drops_batch_axis(six_path: Path) -> None:
    chain = load_chain(six_path, "tcp")
    q = np.random.default_rng(3).normal(size=(4, 6))
    np.testing.assert_array_equal(chain.fk(q[2]), chain.fk(q)[2])
    np.testing.assert_array_equal(chain.jacobian(q[2]), chain.jacobian(q)[2])
    np.testing.assert_array_equal(chain.tool_position(q[2]), chain.fk(q)[2, -1, :3, 3])
    assert chain.jacobian(q).shape == (4, 6, 6)


@pytest.mark.parametrize("which", ["bundled", "six"])
def test_jacobian_matches_finite_differences(which: str, six_path: Path) -> None:
    chain = load_chain() if which == "bundled" else load_chain(six_path, "tcp")
    rng = np.random.default_rng(4)
    q = rng.uniform(-2.5, 2.5, (5, chain.n_joints))
    J = chain.jacobian(q)
    for k in range(len(q)):
        np.testing.assert_allclose(J[k], finite_difference_jacobian(chain, q[k]), atol=1e-8)


def test_bad_q_shape_is_refused() -> None:
    chain = load_chain()
    with pytest.raises(SomikError, match=r"shape \(N, 4\) or \(4,\).*got shape \(3,\)"):
        chain.fk(np.zeros(3))
    with pytest.raises(SomikError, match="waist, shoulder, elbow, wrist"):
        chain.jacobian(np.zeros((2, 5)))


def test_body_inertia_folds_fixed_links_with_parallel_axis(tmp_path: Path) -> None:
    inertial = ('<inertial><mass value="1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" '
                'iyz="0" izz="0.003"/></inertial>')
    text = f"""<robot name="r">
  <link name="root"/><link name="a">{inertial}</link><link name="b">{inertial}</link>
  <link name="tip"/>
  <joint name="j" type="continuous"><parent link="root"/><child link="a"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="f" type="fixed"><parent link="a"/><child link="b"/>
    <origin xyz="0.1 0 0" rpy="0 0 1.5707963267948966"/></joint>
  <joint name="t" type="fixed"><parent link="a"/><child link="tip"/></joint>
</robot>"""
    chain = load_chain(write(tmp_path, text), "tip")
    assert chain.mass[0] == pytest.approx(2.0)
    np.testing.assert_allclose(chain.com[0], (0.05, 0, 0), atol=1e-15)
    # a: diag(1, 2, 3)e-3; b rotated 90 deg about z: diag(2, 1, 3)e-3; each 1 kg at 0.05 m.
    expected = np.diag([3e-3, 3e-3 + 2 * 0.0025, 6e-3 + 2 * 0.0025])
    np.testing.assert_allclose(chain.inertia[0], expected, atol=1e-15)


def test_six_joint_bodies_include_side_branches(six_path: Path) -> None:
    chain = load_chain(six_path, "tcp")
    # l1 + l1_bracket move with j1; camera (massless) hangs off l4; base is not moving.
    np.testing.assert_allclose(chain.mass, (1.5, 0.9, 0.0, 0.5, 0.0, 0.0))
    np.testing.assert_allclose(chain.com[1], (0.15, 0, 0))
    np.testing.assert_array_equal(chain.inertia[2], np.zeros((3, 3)))


# --------------------------------------------------------------------------------------------
# Chain reading errors


def test_unknown_tool_frame_lists_links(six_path: Path) -> None:
    with pytest.raises(UrdfError, match=r"tool frame 'gripper' is not a link.*links: world, base"):
        load_chain(six_path, "gripper")


def test_default_tool_frame_missing_uses_last_link(tmp_path: Path) -> None:
    chain = load_chain(write(tmp_path, minimal_urdf()))
    assert chain.frame_names == ("b", "b")
    np.testing.assert_array_equal(chain.T_last_tool, np.eye(4))


def test_default_tool_frame_missing_in_branching_tree_lists_leaves(six_path: Path) -> None:
    with pytest.raises(UrdfError, match=r"no link 'tool_tip'.*branches.*one of: tcp, camera"):
        load_chain(six_path)


@pytest.mark.parametrize("kind", ["prismatic", "floating", "planar"])
def test_unsupported_joint_on_chain_is_named(tmp_path: Path, kind: str) -> None:
    path = write(tmp_path, minimal_urdf(joint_type=kind))
    with pytest.raises(UrdfError, match=rf"joint 'j' on the chain to 'b' is {kind}; supported "
                                        r"joint types: revolute, continuous, fixed"):
        load_chain(path, "b")


def test_prismatic_joint_off_the_chain_is_fine(tmp_path: Path) -> None:
    extra = """<link name="slider"/><joint name="p" type="prismatic"><parent link="a"/>
      <child link="slider"/><limit lower="0" upper="1" velocity="1" effort="1"/></joint>"""
    chain = load_chain(write(tmp_path, minimal_urdf(extra=extra)), "b")
    assert chain.joint_names == ("j",)


def test_mimic_joint_on_chain_is_refused(tmp_path: Path) -> None:
    extra = """<link name="c"/><joint name="m" type="revolute"><parent link="b"/>
      <child link="c"/><mimic joint="j"/><limit lower="-1" upper="1" velocity="1" effort="1"/>
      </joint>"""
    with pytest.raises(UrdfError, match="joint 'm' on the chain to 'c' mimics 'j'"):
        load_chain(write(tmp_path, minimal_urdf(extra=extra)), "c")


def test_chain_without_actuated_joint_is_refused(tmp_path: Path) -> None:
    with pytest.raises(UrdfError, match="has no revolute or continuous joint"):
        load_chain(write(tmp_path, minimal_urdf(joint_type="fixed")), "b")


def test_two_roots_are_refused(tmp_path: Path) -> None:
    path = write(tmp_path, minimal_urdf(extra='<link name="stray"/>'))
    with pytest.raises(UrdfError, match="one root link; it has 2 roots: a, stray"):
        load_chain(path, "b")


def test_joint_naming_missing_link_is_refused(tmp_path: Path) -> None:
    extra = '<joint name="k" type="fixed"><parent link="b"/><child link="ghost"/></joint>'
    with pytest.raises(UrdfError, match=r"joint 'k'.*names link 'ghost', which does not exist"):
        load_chain(write(tmp_path, minimal_urdf(extra=extra)), "b")


@pytest.mark.parametrize(
    ("limit", "message"),
    [
        ('lower="1" upper="-1" velocity="1" effort="1"', "need lower <= upper"),
        ('lower="-1" upper="1" velocity="-2" effort="1"', "both must be > 0"),
        ('lower="nan" upper="1" velocity="1" effort="1"', "need lower <= upper"),
    ],
)
def test_bad_limits_are_refused(tmp_path: Path, limit: str, message: str) -> None:
    text = minimal_urdf().replace('lower="-1" upper="1" velocity="1" effort="1"', limit)
    with pytest.raises(UrdfError, match=rf"joint 'j' has .*; {message}"):
        load_chain(write(tmp_path, text), "b")


def test_missing_velocity_and_effort_mean_unlimited(tmp_path: Path) -> None:
    text = minimal_urdf().replace(' velocity="1" effort="1"', "")
    chain = load_chain(write(tmp_path, text), "b")
    assert (chain.lower[0], chain.upper[0]) == (-1.0, 1.0)
    assert chain.velocity_limit[0] == np.inf and chain.effort_limit[0] == np.inf


def test_negative_mass_is_refused(tmp_path: Path) -> None:
    extra = '<link name="c"><inertial><mass value="-1"/></inertial></link>'
    extra += '<joint name="f" type="fixed"><parent link="b"/><child link="c"/></joint>'
    with pytest.raises(UrdfError, match=r"link 'c' has mass -1\.0"):
        load_chain(write(tmp_path, minimal_urdf(extra=extra)), "c")


def test_tool_frame_in_a_detached_cycle_is_refused(tmp_path: Path) -> None:
    extra = """<link name="c"/><link name="d"/>
      <joint name="cd" type="fixed"><parent link="c"/><child link="d"/></joint>
      <joint name="dc" type="fixed"><parent link="d"/><child link="c"/></joint>"""
    with pytest.raises(UrdfError, match=r"tool frame 'd' .* has no path to root 'a'"):
        load_chain(write(tmp_path, minimal_urdf(extra=extra)), "d")


# --------------------------------------------------------------------------------------------
# Safe loading


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(UrdfError, match="does not exist"):
        load_chain(tmp_path / "nope.urdf")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("just some text", "not well-formed XML"),
        ('<robot name="r"><link name="a"></link><link', "not well-formed XML"),
        ("", "not well-formed XML"),
        ('<sdf version="1.6"/>', "root element <sdf>; expected <robot>"),
    ],
)
def test_not_a_urdf(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(UrdfError, match=message) as info:
        load_chain(write(tmp_path, text))
    assert "\n" not in str(info.value)


def test_oversized_file_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path, minimal_urdf())
    monkeypatch.setattr(robot_urdf, "MAX_URDF_BYTES", 100)
    with pytest.raises(UrdfError, match=r"bytes; at most 100 are read"):
        load_urdf_model(path)


@pytest.mark.parametrize(
    ("where", "replacement"),
    [('name="m"', 'name="&leak;"'), ('<link name="b"/>', '<link name="b">&leak;</link>')],
)
def test_external_entity_is_never_resolved(tmp_path: Path, where: str, replacement: str) -> None:
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET-4711", encoding="utf-8")
    text = (f'<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY leak SYSTEM "{secret.as_uri()}">]>'
            + minimal_urdf().replace(where, replacement))
    path = write(tmp_path, text)
    for load in (load_chain, load_urdf_model):
        with pytest.raises(UrdfError, match="declares XML entities; they are not allowed") as info:
            load(path)
        assert "TOP-SECRET" not in str(info.value)
        assert "TOP-SECRET" not in repr(info.value.__cause__)


def test_internal_entity_expansion_is_refused(tmp_path: Path) -> None:
    text = ('<!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;">]>'
            + minimal_urdf().replace('name="m"', 'name="&b;"'))
    with pytest.raises(UrdfError, match="declares XML entities"):
        load_urdf_model(write(tmp_path, text))


def test_doctype_without_entities_is_fine(tmp_path: Path) -> None:
    chain = load_chain(write(tmp_path, "<!DOCTYPE robot>" + minimal_urdf()), "b")
    assert chain.joint_names == ("j",)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('<link name="b"/>', "<link/>", "<link> number 2 has no name"),
        ('<link name="b"/>', '<link name="a"/>', "two links named 'a'"),
        ('type="revolute"', 'type="ball"', "type 'ball'; URDF joint types: revolute, continuous"),
        ('<parent link="a"/>', "", 'needs <parent link="..."/>'),
        ('<child link="b"/>', "<child/>", 'needs <child link="..."/>'),
    ],
)
def test_structural_mistakes_are_named(tmp_path: Path, old: str, new: str, message: str) -> None:
    text = minimal_urdf().replace(old, new, 1)
    with pytest.raises(UrdfError, match=re.escape(message)):
        load_urdf_model(write(tmp_path, text))


def test_malformed_urdf_element_is_one_line(tmp_path: Path) -> None:
    text = minimal_urdf().replace('<axis xyz="0 0 1"/>', '<axis xyz="zero"/>')
    with pytest.raises(UrdfError, match="not a valid URDF") as info:
        load_chain(write(tmp_path, text))
    assert "\n" not in str(info.value)


def mesh_visual(filename: str) -> str:
    return f'<visual><geometry><mesh filename="{filename}"/></geometry></visual>'


def test_meshes_resolve_only_inside_allowed_folders(tmp_path: Path) -> None:
    urdf_dir = tmp_path / "pkg"
    (urdf_dir / "meshes").mkdir(parents=True)
    inside = urdf_dir / "meshes" / "a.stl"
    inside.write_bytes(b"solid a\nendsolid a\n")
    outside = tmp_path / "outside.stl"
    outside.write_bytes(b"solid o\nendsolid o\n")
    (urdf_dir / "escape.stl").symlink_to(outside)
    bundled = data_root() / "assets" / "meshes" / "base.stl"
    assert resolve_mesh("meshes/a.stl", urdf_dir) == inside
    assert resolve_mesh(inside.as_uri(), urdf_dir) == inside
    assert resolve_mesh("package://pkg/meshes/a.stl", urdf_dir) == inside
    assert resolve_mesh("package://other/meshes/a.stl", urdf_dir) == inside
    assert resolve_mesh("package://somik/assets/meshes/base.stl", urdf_dir) == bundled.resolve()
    for refused in ("../outside.stl", str(outside), outside.as_uri(), "escape.stl", "x" * 5000,
                    "package://somik/../../outside.stl", "package://pkg/../outside.stl",
                    "http://example.com/a.stl", "meshes/missing.stl"):
        assert resolve_mesh(refused, urdf_dir) is None, refused


STL = b"solid a\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n" \
      b"endloop\nendfacet\nendsolid a\n"


def ros_package(folder: Path, name: str | None) -> Path:
    """A ROS package in ``folder``: package.xml (named ``name``; none if None), urdf/, meshes/."""
    (folder / "urdf").mkdir(parents=True)
    (folder / "meshes").mkdir()
    (folder / "meshes" / "a.stl").write_bytes(STL)
    if name is not None:
        (folder / "package.xml").write_text(
            f'<?xml version="1.0"?><package format="3"><name>{name}</name></package>'
        )
    return folder


def test_ros_layout_resolves_as_ros_does(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    # ws/src/arm_folder holds the package named arm_description (folder and name differ)
    pkg = ros_package(tmp_path / "ws" / "src" / "arm_folder", "arm_description")
    urdf_dir = pkg / "urdf"
    mesh = (pkg / "meshes" / "a.stl").resolve()
    assert resolve_mesh("package://arm_description/meshes/a.stl", urdf_dir) == mesh
    # its folder's name makes no package (ROS knows a package by its package.xml)
    assert resolve_mesh("package://arm_folder/meshes/a.stl", urdf_dir) is None
    assert resolve_mesh("../meshes/a.stl", urdf_dir) == mesh  # inside the URDF's package
    assert resolve_mesh((pkg / "meshes" / "a.stl").as_uri(), urdf_dir) == mesh
    # another package, found through --package-path or ROS_PACKAGE_PATH (its parent folder,
    # or the package itself), never by walking up from this URDF
    other = ros_package(tmp_path / "elsewhere" / "other_pkg", "other")
    other_mesh = (other / "meshes" / "a.stl").resolve()
    name = "package://other/meshes/a.stl"
    assert resolve_mesh(name, urdf_dir) is None
    assert resolve_mesh(name, urdf_dir, (str(tmp_path / "elsewhere"),)) == other_mesh
    assert resolve_mesh(name, urdf_dir, (other,)) == other_mesh
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'nowhere'}:{tmp_path / 'elsewhere'}")
    assert resolve_mesh(name, urdf_dir) == other_mesh
    # escapes: out of the package by .., by a symlink, or to a package root's outside
    secret = tmp_path / "secret.stl"
    secret.write_bytes(STL)
    (pkg / "meshes" / "link.stl").symlink_to(secret)
    (other / "meshes" / "dir_link").symlink_to(tmp_path, target_is_directory=True)
    for refused in ("../../../../secret.stl", "../meshes/link.stl",
                    "package://arm_description/meshes/link.stl",
                    "package://arm_description/../../../secret.stl",
                    "package://other/meshes/dir_link/secret.stl",
                    "package://other/../../secret.stl", "/etc/passwd", "file:///etc/passwd"):
        assert resolve_mesh(refused, urdf_dir) is None, refused
    # a URDF in no package: relative paths stay inside its own folder
    loose = tmp_path / "loose"
    (loose / "meshes").mkdir(parents=True)
    (loose / "meshes" / "a.stl").write_bytes(STL)
    assert resolve_mesh("meshes/a.stl", loose) == (loose / "meshes" / "a.stl").resolve()
    assert resolve_mesh("../secret.stl", loose) is None


def test_ros_layout_urdf_loads_its_meshes_and_warns_about_escapes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    pkg = ros_package(tmp_path / "ws" / "pkg", "pkg")
    (tmp_path / "secret.stl").write_bytes(STL)
    (pkg / "meshes" / "out.stl").symlink_to(tmp_path / "secret.stl")
    text = SIX_JOINT_URDF.replace(
        '<link name="l2">',
        '<link name="l2">' + mesh_visual("package://pkg/meshes/a.stl")
        + mesh_visual("../meshes/a.stl") + mesh_visual("package://pkg/meshes/out.stl"),
    )
    urdf = write(pkg / "urdf", text)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = load_urdf_model(urdf, load_meshes=True)
    messages = [str(w.message) for w in caught if issubclass(w.category, MeshWarning)]
    assert len(messages) == 1 and "out.stl" in messages[0]
    assert len(model.link_map["l2"].visuals) == 2


def test_oversized_mesh_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "big.stl").write_bytes(b"x" * 101)
    assert resolve_mesh("big.stl", tmp_path) == (tmp_path / "big.stl").resolve()
    monkeypatch.setattr(robot_urdf, "MAX_MESH_BYTES", 100)
    assert resolve_mesh("big.stl", tmp_path) is None


def test_unusable_mesh_warns_once_and_is_left_out(tmp_path: Path) -> None:
    (tmp_path / "outside.stl").write_bytes(b"solid o\nendsolid o\n")
    body = mesh_visual("../outside.stl") * 2 + mesh_visual("gone.stl")
    path = write(tmp_path, minimal_urdf(body=body), "sub/arm.urdf")
    with pytest.warns(MeshWarning) as record:
        model = load_urdf_model(path, load_meshes=True)
    messages = [str(w.message) for w in record if issubclass(w.category, MeshWarning)]
    assert len(messages) == 2
    assert "'../outside.stl'" in messages[0] and "'gone.stl'" in messages[1]
    assert model.link_map["a"].visuals == []
    chain = load_chain(path, "b")  # kinematics loads without meshes and without warnings
    assert chain.n_joints == 1


def test_bundled_meshes_load_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        model = load_urdf_model(data_root() / "urdf" / "somik_arm.urdf", load_meshes=True)
    n_visuals = sum(len(link.visuals) for link in model.robot.links)
    assert n_visuals == 10
    assert len(model.scene.geometry) == n_visuals


# --------------------------------------------------------------------------------------------
# Planar view


def test_planar_view_rejects_general_arms(six_path: Path) -> None:
    assert planar_view(load_chain(six_path, "tcp")) is None


def test_planar_view_of_a_mirrored_arm(tmp_path: Path) -> None:
    """Waist about -z off the origin, planar axis -x: the view still reproduces FK."""
    text = """<robot name="p"><link name="w"/><link name="t"/><link name="u"/><link name="f"/>
  <link name="tip"/>
  <joint name="waist" type="continuous"><parent link="w"/><child link="t"/>
    <origin xyz="0.3 -0.1 0.02" rpy="0 0 0.7"/><axis xyz="0 0 -1"/></joint>
  <joint name="shoulder" type="continuous"><parent link="t"/><child link="u"/>
    <origin xyz="0 0 0.5" rpy="0 0 -0.7"/><axis xyz="-1 0 0"/></joint>
  <joint name="elbow" type="continuous"><parent link="u"/><child link="f"/>
    <origin xyz="0 0 0.4"/><axis xyz="-1 0 0"/></joint>
  <joint name="tipj" type="fixed"><parent link="f"/><child link="tip"/>
    <origin xyz="0 0 0.3"/></joint>
</robot>"""
    chain = load_chain(write(tmp_path, text), "tip")
    arm = planar_view(chain)
    assert arm is not None
    assert pytest.approx(0.52) == arm.L0
    np.testing.assert_allclose(arm.lengths, (0.4, 0.3))
    assert arm.waist_sign == -1.0
    np.testing.assert_allclose(arm.forward_xy, (0, 1), atol=1e-12)
    rng = np.random.default_rng(5)
    q = rng.uniform(-3, 3, (50, 3))
    p_tool = chain.tool_position(q)
    tip = arm.tip(q[:, 1:])
    np.testing.assert_allclose(arm.from_plane(q[:, 0], tip[:, 0], tip[:, 1]), p_tool, atol=1e-12)
    az, r, z = arm.to_plane(p_tool)
    np.testing.assert_allclose(arm.from_plane(az, r, z), p_tool, atol=1e-12)


def test_kinematics_benchmark_reports_its_figures(capsys: pytest.CaptureFixture[str]) -> None:
    figures = kinematics.run(quick=True)
    assert set(figures) == {"fk_100_batched_s", "fk_100_yourdfpy_s", "fk_speedup",
                            "jacobian_100_batched_s", "fk_1_s", "jacobian_1_s"}
    assert all(np.isfinite(v) and v > 0 for v in figures.values())
    assert "speed-up" in capsys.readouterr().out


# --------------------------------------------------------------------------------------------
# End links


def tree_joint(name: str, kind: str, parent: str, child: str, extra: str = "") -> str:
    limit = '<limit lower="-1" upper="1" velocity="1" effort="1"/>' if kind != "fixed" else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>{limit}{extra}</joint>')


def leafy_urdf(fixed_leaves: int) -> str:
    """Two revolute joints base -> l1 -> l2, ``fixed_leaves`` end links fixed to l2, and leaves
    behind a revolute, a prismatic and a mimic joint and a fixed leaf on the base."""
    parts = ['<robot name="leafy"><link name="base"/><link name="l1"/><link name="l2"/>',
             tree_joint("j1", "revolute", "base", "l1"), tree_joint("j2", "revolute", "l1", "l2")]
    for i in range(fixed_leaves):
        parts.append(f'<link name="e{i}"/>' + tree_joint(f"f{i}", "fixed", "l2", f"e{i}"))
    parts += ['<link name="r"/>', tree_joint("jr", "revolute", "l2", "r"),
              '<link name="p"/>', tree_joint("jp", "prismatic", "l1", "p"),
              '<link name="m"/>', tree_joint("jm", "revolute", "l1", "m", '<mimic joint="j1"/>'),
              '<link name="b"/>', tree_joint("fb", "fixed", "base", "b"), "</robot>"]
    return "".join(parts)


def test_end_links_are_the_leaves_whose_chains_load(tmp_path: Path) -> None:
    path = write(tmp_path, leafy_urdf(3))
    model = load_urdf_model(path, build_scene_graph=False)
    expected = {}
    for link in model.robot.links:
        if link.name in {j.parent for j in model.robot.joints}:
            continue
        with contextlib.suppress(UrdfError):
            expected[link.name] = chain_from_model(model, link.name, path).joint_names
    assert end_links(model, path) == expected
    assert list(expected) == ["e0", "e1", "e2", "r"]
    assert expected["r"] == ("j1", "j2", "jr") and expected["e0"] == ("j1", "j2")


def test_many_end_links_are_listed_in_linear_time(tmp_path: Path) -> None:
    """5000 end links fixed to one link: listed in well under a second (each chain built
    anew took minutes)."""
    path = write(tmp_path, leafy_urdf(5000))
    model = load_urdf_model(path, build_scene_graph=False)
    started = time.perf_counter()
    links = end_links(model, path)
    assert time.perf_counter() - started < 3.0
    assert len(links) == 5001 and links["e4999"] == ("j1", "j2")
