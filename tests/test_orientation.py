"""Orientations (somik.orientation), the path's orientation and the configuration that gives it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from somik import orientation as ori
from somik.cli import main
from somik.cli.flags import effective_config
from somik.config import LearningConfig, PathConfig, SomikConfig, dumps_config, loads_config
from somik.errors import ConfigError
from somik.path import PtpPath


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def random_rotations(n: int, seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).standard_normal((n, 4))
    return ori.quaternion_to_matrix(q)


def test_rpy_is_fixed_axis_roll_then_pitch_then_yaw() -> None:
    r, p, y = 0.3, -0.7, 2.1
    np.testing.assert_allclose(ori.rpy_to_matrix([r, p, y]), rz(y) @ ry(p) @ rx(r), atol=1e-15)
    # hand values: a quarter turn in yaw maps x to y; in pitch, z to x
    np.testing.assert_allclose(ori.rpy_to_matrix([0, 0, math.pi / 2]) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-15)
    np.testing.assert_allclose(ori.rpy_to_matrix([0, math.pi / 2, 0]) @ [0, 0, 1], [1, 0, 0],
                               atol=1e-15)
    np.testing.assert_allclose(ori.rpy_deg_to_matrix((90.0, 0.0, 0.0)), rx(math.pi / 2),
                               atol=1e-15)


def test_rpy_round_trip_and_gimbal_lock() -> None:
    rng = np.random.default_rng(0)
    rpy = rng.uniform([-math.pi, -math.pi / 2, -math.pi], [math.pi, math.pi / 2, math.pi],
                      (200, 3))
    np.testing.assert_allclose(ori.matrix_to_rpy(ori.rpy_to_matrix(rpy)), rpy, atol=1e-12)
    for pitch in (math.pi / 2, -math.pi / 2):  # only roll -+ yaw defined: same matrix back
        R = ori.rpy_to_matrix([0.4, pitch, -0.3])
        back = ori.matrix_to_rpy(R)
        assert back[2] == 0.0
        np.testing.assert_allclose(ori.rpy_to_matrix(back), R, atol=1e-12)
    assert ori.matrix_to_rpy_deg(ori.rpy_deg_to_matrix((10.0, 20.0, 30.0))) == (10.0, 20.0, 30.0)


def test_quaternions_hand_values_and_round_trip() -> None:
    h = math.sqrt(0.5)
    # a quarter turn about z: (0, 0, sin 45, cos 45); a half turn about x: (1, 0, 0, 0)
    np.testing.assert_allclose(ori.matrix_to_quaternion(rz(math.pi / 2)), [0, 0, h, h],
                               atol=1e-15)
    np.testing.assert_allclose(ori.matrix_to_quaternion(rx(math.pi)), [1, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(ori.quaternion_to_matrix([0, 0, h, h]), rz(math.pi / 2),
                               atol=1e-15)
    R = random_rotations(500, 1)
    q = ori.matrix_to_quaternion(R)
    assert np.all(q[:, 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(ori.quaternion_to_matrix(q), R, atol=1e-14)
    with pytest.raises(ValueError, match="not zero"):
        ori.quaternion_to_matrix([0.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-3, 1.0, 3.0, math.pi - 1e-7, math.pi])
def test_log_and_exp_are_inverse_at_every_angle(angle: float) -> None:
    axis = np.array([0.36, -0.48, 0.8])
    R = ori.exp_map(angle * axis)
    # hand value: Rodrigues about a unit axis
    K = ori.skew(axis)
    np.testing.assert_allclose(
        R, np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K, atol=1e-15)
    assert ori.rotation_angle(R) == pytest.approx(angle, abs=1e-15)
    v = ori.log_map(R)
    if angle < math.pi:
        np.testing.assert_allclose(v, angle * axis, atol=1e-12)
    else:  # a half turn: either sign of the axis is the same rotation
        np.testing.assert_allclose(np.abs(v), angle * np.abs(axis), atol=1e-12)
    np.testing.assert_allclose(ori.exp_map(v), R, atol=1e-14)


def test_log_map_is_the_derivative_of_a_turn() -> None:
    """Finite difference: log(exp(eps w) R R^T) / eps = w, and the error of a slightly turned
    frame is the turn."""
    R = random_rotations(1, 2)[0]
    w = np.array([0.2, -0.5, 0.9])
    eps = 1e-6
    np.testing.assert_allclose(ori.rotation_error(ori.exp_map(eps * w) @ R, R) / eps, w,
                               rtol=1e-9)
    assert ori.rotation_error_angle(ori.exp_map(eps * w) @ R, R) == pytest.approx(
        eps * np.linalg.norm(w), rel=1e-9)


def test_slerp_turns_at_constant_speed_about_one_axis() -> None:
    R0, R1 = random_rotations(2, 3)
    s = np.linspace(0.0, 1.0, 11)
    Rs = ori.slerp(R0, R1, s)
    np.testing.assert_allclose(Rs[0], R0, atol=1e-14)
    np.testing.assert_allclose(Rs[-1], R1, atol=1e-14)
    total = ori.rotation_error_angle(R1, R0)
    np.testing.assert_allclose(ori.rotation_error_angle(Rs, R0), s * total, atol=1e-12)
    # equal steps of s are equal turns about one world axis
    steps = ori.rotation_error(Rs[1:], Rs[:-1])
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-12)
    # the paper's principal axis: a turn about one fixed axis is linear in the angle
    phi0, phi1 = 0.0, math.radians(135.0)
    Rp = ori.slerp(ry(phi0), ry(phi1), s)
    np.testing.assert_allclose(Rp, [ry(phi0 + x * (phi1 - phi0)) for x in s], atol=1e-14)


def test_path_orientation_from_the_config() -> None:
    cfg = PathConfig(start=(0.4, 0.0, 0.5), end=(0.4, 0.2, 0.3), rpy_start_deg=(180.0, 0.0, 0.0),
                     rpy_end_deg=(180.0, 0.0, 90.0))
    path = PtpPath.from_config(cfg)
    assert path.has_orientation
    R = path.R_world_tool(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(R[0], rx(math.pi), atol=1e-15)
    np.testing.assert_allclose(R[2], rz(math.pi / 2) @ rx(math.pi), atol=1e-14)
    np.testing.assert_allclose(R[1], rz(math.pi / 4) @ rx(math.pi), atol=1e-14)
    assert path.R_world_tool(0.5).shape == (3, 3)
    plain = PtpPath.from_config(PathConfig())
    assert not plain.has_orientation and plain.R_world_tool(np.array([0.5])) is None
    with pytest.raises(ConfigError, match="must be a rotation"):
        PtpPath(np.zeros(3), np.ones(3), 0.0, 0.0, 2.0 * np.eye(3))


def test_one_end_alone_sets_both() -> None:
    for given in ({"rpy_start_deg": (1.0, 2.0, 3.0)}, {"rpy_end_deg": (1.0, 2.0, 3.0)}):
        cfg = PathConfig(**given)
        assert cfg.rpy_start_deg == cfg.rpy_end_deg == (1.0, 2.0, 3.0)
    cfg = effective_config(SomikConfig(), rpy_end=(0.0, 90.0, 0.0))
    assert cfg.path.rpy_start_deg == cfg.path.rpy_end_deg == (0.0, 90.0, 0.0)
    assert PathConfig().rpy_start_deg is None and not PathConfig().has_orientation


@pytest.mark.parametrize(
    ("value", "message"),
    [((0.0, float("nan"), 0.0), "finite"), ((0.0, 0.0), "3 numbers"),
     ((0.0, 4000.0, 0.0), "ten turns"), ("abc", "3 numbers")],
)
def test_bad_orientation_is_one_line(value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as exc:
        PathConfig(rpy_start_deg=value)  # type: ignore[arg-type]
    assert "\n" not in str(exc.value) and "path.rpy_start_deg" in str(exc.value)


def test_toml_round_trip_of_orientation_and_orient_choice() -> None:
    cfg = SomikConfig(
        path=PathConfig(rpy_start_deg=(10.0, -20.0, 30.5), rpy_end_deg=(0.0, 90.0, 0.0)),
        learning=LearningConfig(orient="none", orientation_weight_m_per_rad=0.25),
    )
    text = dumps_config(cfg)
    assert "rpy_start_deg = [10.0, -20.0, 30.5]" in text
    assert loads_config(text) == cfg
    # no orientation: the keys are left out (TOML has no null) and read back as None
    plain = dumps_config(SomikConfig())
    assert "rpy_start_deg" not in plain and loads_config(plain) == SomikConfig()


def test_old_boolean_orient_is_still_read() -> None:
    assert loads_config("[learning]\norient = true\n").learning.orient == "auto"
    assert loads_config("[learning]\norient = false\n").learning.orient == "none"
    assert LearningConfig(orient=False).orient == "none"  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"learning\.orient must be 'auto' or 'none'"):
        loads_config('[learning]\norient = "wrist"\n')
    with pytest.raises(ConfigError, match="orientation_weight_m_per_rad"):
        LearningConfig(orientation_weight_m_per_rad=0.0)


def test_cli_orientation_options_and_save_config(tmp_path: Path) -> None:
    saved = tmp_path / "c.toml"
    main(["learn", "--schedule", "fast", "--iterations", "50", "--quiet", "--samples", "4",
          "--orient", "none", "--rpy-start", "0", "90", "0", "--save-config", str(saved)])
    cfg = loads_config(saved.read_text())
    assert cfg.learning.orient == "none"
    assert cfg.path.rpy_start_deg == cfg.path.rpy_end_deg == (0.0, 90.0, 0.0)
