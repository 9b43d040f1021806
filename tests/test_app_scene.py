"""The scene's geometry helpers on hand-made inputs."""

from __future__ import annotations

import math

import numpy as np

from somik.app.scene import lattice_colors, lattice_edges, polyline_segments, yaw_wxyz
from somik.models.plane import workspace_outline


def test_lattice_edges_join_grid_neighbours_only() -> None:
    edges = lattice_edges(3, 4)
    assert edges.shape == (3 * 3 + 2 * 4, 2)
    i, j = np.divmod(edges, 4)
    manhattan = np.abs(i[:, 0] - i[:, 1]) + np.abs(j[:, 0] - j[:, 1])
    assert np.all(manhattan == 1)
    assert len({tuple(sorted(e)) for e in edges.tolist()}) == len(edges)  # no duplicates
    assert lattice_edges(1, 1).shape == (0, 2)


def test_lattice_colours_tell_every_neuron_of_a_row_and_column_apart() -> None:
    colors = lattice_colors(10, 10)
    assert colors.shape == (100, 3) and colors.dtype == np.uint8
    assert len({tuple(c) for c in colors.tolist()}) == 100


def test_polyline_segments_chain_consecutive_points() -> None:
    p = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    seg = polyline_segments(p)
    np.testing.assert_array_equal(seg[:, 0], p[:-1])
    np.testing.assert_array_equal(seg[:, 1], p[1:])
    assert polyline_segments(p[:1]).shape == (1, 2, 3)  # never empty


def test_workspace_outline_of_a_two_link_arm_is_the_circle_of_its_reach() -> None:
    lengths = np.array([1.0, 1.0])

    def tip(theta: np.ndarray) -> np.ndarray:
        cum = np.cumsum(theta, axis=-1)
        return np.stack(
            [np.sum(lengths * np.sin(cum), -1), 0.5 + np.sum(lengths * np.cos(cum), -1)], -1
        )

    centres, r_max, r_min = workspace_outline(
        tip, np.array([-math.pi, -math.pi]), np.array([math.pi, math.pi]), 0.5,
        n_grid=49, n_bins=90,
    )
    assert centres.shape == r_max.shape == r_min.shape == (90,)
    assert np.all(r_max <= 2.0 + 1e-12)
    assert np.all(r_max >= 2.0 * math.cos(math.radians(7.5 / 2 + 2)))  # grid and bin width
    assert np.all(r_min < 0.3)  # folded back, the tip comes near the shoulder (grid: 7.5 deg)


def test_workspace_outline_respects_joint_limits() -> None:
    def tip(theta: np.ndarray) -> np.ndarray:  # one link of 1 m from (0, 0)
        return np.stack([np.sin(theta[:, 0]), np.cos(theta[:, 0])], -1)

    centres, r_max, _ = workspace_outline(
        tip, np.array([0.0]), np.array([math.pi / 2]), 0.0, n_grid=91, n_bins=36
    )
    reached = np.isfinite(r_max)
    # theta from 0 (straight up) to 90 deg (along +r): directions 0..90 deg from the +r axis
    assert np.all((centres[reached] > -0.1) & (centres[reached] < math.pi / 2 + 0.1))
    np.testing.assert_allclose(r_max[reached], 1.0)


def test_yaw_quaternion_turns_x_towards_y() -> None:
    w, x, y, z = yaw_wxyz(math.pi / 2)
    assert (x, y) == (0.0, 0.0)
    # rotate (1, 0, 0) by the unit quaternion about z
    angle = 2 * math.atan2(z, w)
    assert math.isclose(angle, math.pi / 2)
