"""PtpPath: geometry of the straight line, the principal axis, arm-plane coordinates."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from somik.config import PathConfig
from somik.errors import ConfigError
from somik.path import PtpPath


def test_from_config_is_the_paper_scenario_in_radians() -> None:
    path = PtpPath.from_config(PathConfig())
    np.testing.assert_array_equal(path.p_world_start, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(path.p_world_end, [0.485, 0.0, 0.321])
    assert path.phi_start == 0.0
    assert path.phi_end == pytest.approx(math.radians(135.0))
    assert path.length == pytest.approx(math.hypot(0.485, 1.0 - 0.321))


def test_constant_speed_and_linear_phi() -> None:
    path = PtpPath(np.array([0.1, -0.2, 0.3]), np.array([0.4, 0.2, 0.3]), 0.5, -0.5)
    s = path.samples(11)
    np.testing.assert_allclose(s, np.arange(11) / 10)
    p = path.point(s)
    assert p.shape == (11, 3)
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    np.testing.assert_allclose(steps, path.length / 10, rtol=1e-12)
    np.testing.assert_allclose(p[0], path.p_world_start)
    np.testing.assert_allclose(p[-1], path.p_world_end)
    np.testing.assert_allclose(path.phi(s), 0.5 - s, atol=1e-15)
    assert path.point(0.5).shape == (3,)


def test_plane_coordinates_off_axis() -> None:
    path = PtpPath(np.array([0.0, 0.3, 0.5]), np.array([-0.3, 0.0, 0.2]), 0.0, 1.0)
    az, r, z = path.plane(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(az, [math.pi / 2, 3 * math.pi / 4, -math.pi])  # [-pi, pi)
    np.testing.assert_allclose(r, [0.3, math.hypot(0.15, 0.15), 0.3])
    np.testing.assert_allclose(z, [0.5, 0.35, 0.2])


def test_plane_on_the_axis_takes_the_lines_limit() -> None:
    # The paper's start point is on the z axis: its azimuth is the line's, 0 (towards +x).
    paper = PtpPath.from_config(PathConfig())
    az, r, _ = paper.plane(np.array([0.0, 1.0]))
    assert r[0] == 0.0
    np.testing.assert_array_equal(az, [0.0, 0.0])
    # A line ending on the axis takes the azimuth just before the end.
    to_axis = PtpPath(np.array([0.0, 0.4, 0.5]), np.array([0.0, 0.0, 0.5]), 0.0, 0.0)
    az, _, _ = to_axis.plane(np.array([0.5, 1.0]))
    np.testing.assert_allclose(az, [math.pi / 2, math.pi / 2])
    # Crossing the axis: after the crossing point, the line's direction.
    across = PtpPath(np.array([-0.2, 0.0, 0.5]), np.array([0.2, 0.0, 0.5]), 0.0, 0.0)
    az, _, _ = across.plane(np.array([0.25, 0.5, 0.75]))
    np.testing.assert_allclose(az, [-math.pi, 0.0, 0.0])
    # Vertical line on the axis: azimuth 0 everywhere.
    vertical = PtpPath(np.array([0.0, 0.0, 0.2]), np.array([0.0, 0.0, 0.8]), 0.0, 0.0)
    az, r, _ = vertical.plane(vertical.samples(5))
    np.testing.assert_array_equal(az, np.zeros(5))
    np.testing.assert_array_equal(r, np.zeros(5))


@pytest.mark.parametrize(
    ("start", "end", "phi"),
    [
        ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), 0.0),
        ((0.0, 0.0), (0.1, 0.0, 1.0), 0.0),
        ((0.0, 0.0, math.nan), (0.1, 0.0, 1.0), 0.0),
        ((0.0, 0.0, 1.0), (0.1, 0.0, 1.0), math.inf),
    ],
)
def test_bad_paths_are_refused_in_one_line(start, end, phi) -> None:
    with pytest.raises(ConfigError) as info:
        PtpPath(np.array(start), np.array(end), 0.0, phi)
    assert "\n" not in str(info.value)


def test_parameter_outside_the_path_is_refused() -> None:
    path = PtpPath.from_config(PathConfig())
    with pytest.raises(ConfigError):
        path.point(np.array([0.5, 1.5]))
    with pytest.raises(ConfigError):
        path.samples(0)


def test_plane_in_a_shifted_and_turned_waist_frame() -> None:
    path = PtpPath(np.array([1.0, 1.0, 0.5]), np.array([1.0, 2.0, 0.5]), 0.0, 0.0)
    # waist axis at (1, 1), azimuth 0 facing +y, turning about -z
    az, r, _ = path.plane(np.array([0.0, 0.5, 1.0]), (1.0, 1.0), (0.0, 1.0), -1.0)
    np.testing.assert_allclose(r, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(az, [0.0, 0.0, 0.0], atol=1e-15)
    az, _, _ = path.plane(np.array([0.5]), (2.0, 1.5), (0.0, 1.0), -1.0)
    np.testing.assert_allclose(az, [-math.pi / 2])  # the point lies at -x of the axis


@settings(max_examples=60, deadline=None)
@given(
    start=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    end=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    s=st.floats(0.0, 1.0),
)
def test_plane_coordinates_give_the_point_back(start, end, s) -> None:
    assume(math.dist(start, end) > 1e-3)
    path = PtpPath(np.array(start), np.array(end), 0.0, 1.0)
    az, r, z = path.plane(np.array([s]))
    assert -math.pi <= az[0] < math.pi and r[0] >= 0.0
    p = np.array([r[0] * math.cos(az[0]), r[0] * math.sin(az[0]), z[0]])
    np.testing.assert_allclose(p, path.point(s), atol=1e-12)


def test_spread_along_and_across_the_line() -> None:
    path = PtpPath.from_config(PathConfig(start=(0.0, 0.0, 1.0), end=(0.3, 0.0, 0.6)))
    L = path.length
    assert pytest.approx(0.5) == L
    even = path.point(np.linspace(0.0, 1.0, 101))  # on the line, end to end
    along, across = path.spread(even)
    assert along == pytest.approx(0.9 * L) and across == pytest.approx(0.0, abs=1e-12)
    clump = np.repeat(path.point(0.5)[None], 20, axis=0)
    assert path.spread(clump) == pytest.approx((0.0, 0.0), abs=1e-12)
    # 0.1 m off the line, at right angles to it (in the x-z plane and along y): across 0.1 m
    normal = np.array([0.8, 0.0, 0.6])  # perpendicular to (0.3, 0, -0.4) / 0.5
    off = np.concatenate([even + 0.1 * normal, even + np.array([0.0, 0.1, 0.0])])
    along_off, across_off = path.spread(off)
    assert along_off == pytest.approx(along) and across_off == pytest.approx(0.1)
