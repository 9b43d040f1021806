"""The view's own computations (no server): the head-on camera of presentation mode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from somik.app.view import head_on_camera


def project(points: np.ndarray, position: np.ndarray, look_at: np.ndarray, fov: float,
            aspect: float) -> np.ndarray:
    """Points in normalised view coordinates of a pinhole camera (z up): x, y in [-1, 1]
    inside the view."""
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = points - position
    depth = d @ forward
    t = math.tan(fov / 2.0)
    return np.stack([(d @ right) / (depth * t * aspect), (d @ up) / (depth * t)], axis=1)


@pytest.mark.parametrize("azimuth", [0.0, 0.7, -2.0])
def test_the_head_on_camera_frames_the_points_to_the_fill_asked(azimuth: float) -> None:
    u = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    # an arm 1 m tall at the origin and a path out to 0.5 m, in the arm plane of azimuth
    points = np.stack([np.zeros(3), [0.0, 0.0, 1.0], 0.5 * u + [0.0, 0.0, 0.3], 0.2 * u])
    fov, aspect = math.radians(50.0), 16 / 9
    position, look_at = head_on_camera(points, azimuth, fov, aspect, fill=0.7, left_share=0.7)
    xy = project(points, position, look_at, fov, aspect)
    assert np.ptp(xy[:, 1]) / 2.0 == pytest.approx(0.7)  # 70 % of the view's height
    # head-on: the view looks along the plane's normal, forward (u) to the right
    normal = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])
    view = (look_at - position) / np.linalg.norm(look_at - position)
    assert view == pytest.approx(normal)
    assert xy[2, 0] > xy[0, 0]  # the path's end is right of the base
    # centred in the left 70 % of the view (the GUI panel covers the rest)
    assert (xy[:, 0].min() + xy[:, 0].max()) / 2.0 == pytest.approx(-0.3)
    assert xy[:, 0].max() < 0.4


def test_a_wide_set_is_framed_by_the_views_width() -> None:
    points = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, 0, 0.1]])
    fov, aspect = math.radians(50.0), 4 / 3
    position, look_at = head_on_camera(points, 0.0, fov, aspect, fill=0.8)
    xy = project(points, position, look_at, fov, aspect)
    assert np.ptp(xy[:, 0]) / 2.0 == pytest.approx(0.8) and np.ptp(xy[:, 1]) < 0.2
