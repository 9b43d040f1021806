"""The bundled arm of the paper (urdf/somik_arm.urdf): geometry, eq. (8), limits, inertials."""

from __future__ import annotations

import math
import runpy
from pathlib import Path

import numpy as np
import pytest
import trimesh

from somik.config import PAPER_DRIVE, MotorConfig, PathConfig
from somik.data import bundled_urdf, data_root
from somik.robot import load_urdf_model, planar_view, resolve_mesh

L0, L1, L2, L3 = 0.35, 0.21, 0.16, 0.25
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model():
    return load_urdf_model(bundled_urdf(), build_scene_graph=False)


def test_joints_in_chain_order(chain) -> None:
    assert chain.joint_names == ("waist", "shoulder", "elbow", "wrist")
    assert chain.tool_frame == "tool_tip"
    np.testing.assert_array_equal(chain.axes, [[0, 0, 1], [0, 1, 0], [0, 1, 0], [0, 1, 0]])
    origins = chain.fk(np.zeros(4))[:, :3, 3]
    np.testing.assert_allclose(origins[1:], [[0, 0, L0], [0, 0, L0 + L1], [0, 0, L0 + L1 + L2],
                                             [0, 0, L0 + L1 + L2 + L3]], atol=1e-15)


def test_tool_tip_is_eq_8_of_the_paper(chain) -> None:
    rng = np.random.default_rng(0)
    theta = rng.uniform(-2.5, 2.5, (200, 3))
    q = np.column_stack([np.zeros(200), theta])
    c = np.cumsum(theta, axis=1)
    x = L1 * np.sin(c[:, 0]) + L2 * np.sin(c[:, 1]) + L3 * np.sin(c[:, 2])
    z = L0 + L1 * np.cos(c[:, 0]) + L2 * np.cos(c[:, 1]) + L3 * np.cos(c[:, 2])
    T = chain.fk(q)[:, -1]
    np.testing.assert_allclose(T[:, :3, 3], np.column_stack([x, np.zeros(200), z]), atol=1e-14)
    # The gripper points along the principal axis phi = shoulder + elbow + wrist.
    phi = theta.sum(axis=1)
    np.testing.assert_allclose(T[:, :3, 2], np.column_stack([np.sin(phi), 0 * phi, np.cos(phi)]),
                               atol=1e-14)
    # The wrist is eq. (8) with a = 1 (the last length left out).
    x_w = x - L3 * np.sin(c[:, 2])
    z_w = z - L3 * np.cos(c[:, 2])
    np.testing.assert_allclose(chain.fk(q)[:, 3, :3, 3][:, [0, 2]], np.column_stack([x_w, z_w]),
                               atol=1e-14)


def test_planar_view_is_the_paper_arm(chain) -> None:
    arm = planar_view(chain)
    assert arm is not None
    assert arm.waist_index == 0
    np.testing.assert_array_equal(arm.planar_indices, (1, 2, 3))
    assert pytest.approx(L0, abs=1e-15) == arm.L0
    np.testing.assert_allclose(arm.lengths, (L1, L2, L3), atol=1e-15)
    theta = np.radians([[30.0, 45.0, -20.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(arm.phi(theta), np.radians([55.0, 0.0]))
    np.testing.assert_allclose(arm.tip(theta)[1], (0.0, 0.97), atol=1e-15)
    np.testing.assert_allclose(arm.wrist(theta)[1], (0.0, 0.72), atol=1e-15)
    # A target at azimuth 90 deg (+y) is reached with the waist at 90 deg.
    az, r, z = arm.to_plane(np.array([[0.0, 0.4, 0.5], [0.3, 0.0, 0.2]]))
    np.testing.assert_array_equal(z, (0.5, 0.2))
    np.testing.assert_allclose(az, (np.pi / 2, 0.0))
    np.testing.assert_allclose(r, (0.4, 0.3))
    q = arm.to_q(np.array([0.3]), np.array([[0.1, 0.2, 0.3]]))
    np.testing.assert_array_equal(q, [[0.3, 0.1, 0.2, 0.3]])


@pytest.mark.parametrize("elbow", [1, -1])
def test_ik_inverts_eq_8(chain, elbow: int) -> None:
    arm = planar_view(chain)
    rng = np.random.default_rng(7)
    theta = rng.uniform(-2.0, 2.0, (500, 3))
    tip = arm.tip(theta)
    phi = arm.phi(theta)
    solved, reachable = arm.ik(tip[:, 0], tip[:, 1], phi, elbow)
    assert reachable.all()
    np.testing.assert_allclose(arm.tip(solved), tip, atol=1e-12)
    np.testing.assert_allclose(np.cos(arm.phi(solved) - phi), 1.0, atol=1e-12)
    assert np.all(elbow * solved[:, 1] >= 0)
    # The branch the configuration came from is found exactly (up to wrapping).
    own = np.sign(theta[:, 1]) == elbow
    np.testing.assert_allclose(np.cos(solved[own] - theta[own]), 1.0, atol=1e-9)


def test_ik_flags_unreachable_targets(chain) -> None:
    arm = planar_view(chain)
    theta, reachable = arm.ik(np.array([0.0, 0.0]), np.array([1.0, 0.9]), np.zeros(2), 1)
    np.testing.assert_array_equal(reachable, (False, True))
    np.testing.assert_allclose(theta[0], 0.0, atol=1e-7)  # stretched straight up toward it
    with pytest.raises(ValueError, match=r"elbow must be \+1 or -1"):
        arm.ik(np.zeros(1), np.ones(1), np.zeros(1), 0)


def test_limits_keep_both_elbow_branches_on_the_paper_path(chain) -> None:
    arm = planar_view(chain)
    path = PathConfig()
    s = np.linspace(0.0, 1.0, 501)
    start, end = np.array(path.start), np.array(path.end)
    p = start + s[:, None] * (end - start)
    phi = np.radians(path.phi_start_deg + s * (path.phi_end_deg - path.phi_start_deg))
    for elbow in (1, -1):
        theta, reachable = arm.ik(p[:, 0], p[:, 2], phi, elbow)
        assert not reachable[0]  # the paper's start is 0.03 m beyond the reach
        assert reachable[s > 0.05].all()
        assert arm.within_limits(theta[reachable]).all(), elbow
    assert abs(chain.lower[0]) > np.pi / 2 and chain.upper[0] > np.pi / 2


def test_velocity_and_effort_limits_match_the_motors(chain) -> None:
    motors = MotorConfig()
    G, k_t, R, V = (PAPER_DRIVE["gear_ratio"][0], motors.torque_constant[0], motors.resistance[0],
                    motors.supply_voltage[0])
    no_load = V / motors.back_emf_constant[0] / G
    np.testing.assert_allclose(chain.velocity_limit, no_load, rtol=1e-3)
    stall = G * k_t * V / R
    assert np.all(chain.effort_limit < stall / 4)
    assert np.all(chain.effort_limit >= 5.0)


def test_inertials_are_physical(chain, model) -> None:
    for link in model.robot.links:
        if link.name == "tool_tip":
            continue
        inertia = link.inertial.inertia
        assert link.inertial.mass > 0
        np.testing.assert_array_equal(inertia, inertia.T)
        eig = np.linalg.eigvalsh(inertia)
        assert np.all(eig > 0)
        assert eig[2] <= eig[0] + eig[1] + 1e-12  # triangle inequality of principal moments
    assert 1.0 < chain.mass.sum() < 5.0
    # hand body = hand + both fingers (fixed); the tool frame is massless.
    masses = {link.name: link.inertial.mass for link in model.robot.links if link.inertial}
    assert chain.mass[3] == pytest.approx(
        masses["hand_link"] + masses["finger_left_link"] + masses["finger_right_link"]
    )
    # The com of each moving body lies along its link, between the joint and the next.
    np.testing.assert_allclose(chain.com[:, :2], 0.0, atol=1e-9)
    assert np.all((chain.com[1:, 2] > 0) & (chain.com[1:, 2] < (L1, L2, L3)))


def test_upper_arm_inertial_is_computed_from_its_solids(model) -> None:
    link = model.link_map["upper_arm_link"]
    tube = 2700.0 * (0.04 * 0.05 - 0.034 * 0.044) * L1  # 3 mm aluminium walls
    motor = 0.35
    assert link.inertial.mass == pytest.approx(tube + motor, rel=1e-6)
    com_z = (tube * L1 / 2 + motor * L1) / (tube + motor)
    assert link.inertial.origin[2, 3] == pytest.approx(com_z, rel=1e-6)
    # About x at the com: the tube as a thin rod plus the motor as a point (plus its own size).
    rod = tube * L1**2 / 12 + tube * (com_z - L1 / 2) ** 2
    point = motor * (L1 - com_z) ** 2
    assert rod + point < link.inertial.inertia[0, 0] < 1.2 * (rod + point)


def test_visuals_collisions_and_materials(model) -> None:
    colours = {m.name: m.color.rgba for m in model.robot.materials}
    assert set(colours) == {"base", "aluminium", "motor", "gripper"}
    for link in model.robot.links:
        if link.name == "tool_tip":
            continue
        assert link.visuals and link.collisions, link.name
        for visual in link.visuals:
            assert visual.material.name in colours
            filename = visual.geometry.mesh.filename
            assert filename.startswith("package://somik/assets/meshes/")
            path = resolve_mesh(filename, bundled_urdf().parent)
            assert path is not None and path.is_relative_to(data_root().resolve())
            mesh = trimesh.load(path, force="mesh")
            assert len(mesh.faces) >= 12 and np.all(mesh.extents < 0.4), visual.name
        for collision in link.collisions:
            geometry = collision.geometry
            assert geometry.box is not None or geometry.cylinder is not None
    housings = {v.name for link in model.robot.links for v in link.visuals
                if v.material.name == "motor"}
    assert housings == {"shoulder_housing", "elbow_housing", "wrist_housing"}
    fingers = [link for link in model.robot.links if link.name.startswith("finger_")]
    assert len(fingers) == 2


def _stl_triangles(path: Path) -> tuple[bytes, np.ndarray]:
    """A binary STL's header (80 bytes and the triangle count) and its triangles, ``(n, 12)``
    float32: each one's normal and three vertices."""
    data = path.read_bytes()
    count = int.from_bytes(data[80:84], "little")
    record = np.dtype([("floats", "<f4", (12,)), ("attribute", "<u2")])
    assert len(data) == 84 + count * record.itemsize, path.name
    return data[:84], np.frombuffer(data, record, count=count, offset=84)["floats"]


def test_committed_arm_is_what_the_script_makes(tmp_path: Path) -> None:
    """The URDF to the character; the meshes triangle by triangle to within 1e-6 (m, and unit
    normals): the script turns its solids with the C library's sin and cos, whose last bit
    depends on the CPU, and a float32 coordinate of under a metre resolves 6e-8 m."""
    runpy.run_path(str(REPO / "scripts" / "make_arm.py"))["main"](root=tmp_path)
    made = tmp_path / "urdf" / "somik_arm.urdf"
    assert made.read_text(encoding="utf-8") == (REPO / "urdf" / "somik_arm.urdf").read_text(
        encoding="utf-8")
    committed = sorted(p.name for p in (REPO / "assets" / "meshes").glob("*.stl"))
    assert sorted(p.name for p in (tmp_path / "assets" / "meshes").iterdir()) == committed
    for name in committed:
        header, triangles = _stl_triangles(tmp_path / "assets" / "meshes" / name)
        want_header, want = _stl_triangles(REPO / "assets" / "meshes" / name)
        assert header == want_header, name
        np.testing.assert_allclose(triangles, want, rtol=0, atol=1e-6, err_msg=name)


def test_joint_limits_in_degrees(chain) -> None:
    np.testing.assert_allclose(np.degrees(chain.upper), (170, 120, 150, 150))
    np.testing.assert_allclose(chain.lower, -chain.upper)
    assert math.isfinite(chain.upper.sum())
