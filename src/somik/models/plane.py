"""The arm plane of the paper's arm type: the one place the scene and the figures ask about it.

The arm plane is the vertical plane the pitch joints move in, turned by the waist
(:class:`~somik.robot.PlanarArm`: arm-plane coordinates ``(r, z)``, eq. (8)). :class:`ArmPlane`
holds what is drawn in it: the plane a path lies in (the waist facing the path's end), points
projected into it, the direction of a principal axis, and the outline of the tool tip's
reachable set. A model with an arm plane returns one from
:meth:`~somik.models.base.ArmModel.plane`; any other returns None.

The figures draw a lattice and its path in a *drawing plane*
(:meth:`~somik.models.base.ArmModel.drawing_plane`): the arm plane where the model has one,
else :class:`WorldPlane`, the world's x-z plane. Both answer :meth:`~ArmPlane.lattice_points`,
:meth:`~ArmPlane.path_points` and :attr:`~ArmPlane.labels`, so a caller never asks which.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from somik.path import PtpPath
from somik.robot import PlanarArm


def workspace_outline(
    tip_fn: object, lower: np.ndarray, upper: np.ndarray, shoulder_z: float, n_grid: int = 25,
    n_bins: int = 180,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Outer and inner outline of the tool tip's reachable set in the arm plane.

    The planar joints are sampled on an ``n_grid``-per-joint grid within their limits
    (continuous joints over one turn); the tips ``tip_fn(theta (N, m)) -> (N, 2)`` are binned
    by their direction from the shoulder axis at ``(0, shoulder_z)``. Per direction the farthest
    and nearest tips give the outer and inner outline.

    Returns:
        ``(bin_angles (n_bins,), r_max (n_bins,), r_min (n_bins,))``: direction of each bin (rad,
        from the +r axis towards +z) and the outline radii from the shoulder (m; NaN where no
        sample fell).
    """
    lo = np.where(np.isfinite(lower), lower, -math.pi)
    hi = np.where(np.isfinite(upper), upper, math.pi)
    axes = [np.linspace(a, b, n_grid) for a, b in zip(lo, hi, strict=True)]
    theta = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))
    rz = np.asarray(tip_fn(theta), dtype=float)
    d = rz - np.array([0.0, shoulder_z])
    ang = np.arctan2(d[:, 1], d[:, 0])
    dist = np.hypot(d[:, 0], d[:, 1])
    b = np.clip(((ang + math.pi) / (2 * math.pi) * n_bins).astype(int), 0, n_bins - 1)
    r_max = np.full(n_bins, -np.inf)
    r_min = np.full(n_bins, np.inf)
    np.maximum.at(r_max, b, dist)
    np.minimum.at(r_min, b, dist)
    r_max[~np.isfinite(r_max)] = np.nan
    r_min[~np.isfinite(r_min)] = np.nan
    centres = -math.pi + (np.arange(n_bins) + 0.5) * (2 * math.pi / n_bins)
    return centres, r_max, r_min


@dataclass(frozen=True, eq=False)
class ArmPlane:
    """What is drawn in the arm plane of ``arm`` (world frame, m, rad).

    Attributes:
        arm: the planar view of the chain (:func:`somik.robot.paper_arm`).
    """

    arm: PlanarArm
    holds_handles: ClassVar[bool] = True
    """The path's handles move in the arm plane (unless the user asks for 3D)."""

    labels: ClassVar[tuple[str, str]] = ("r, arm plane (m)  [= x on the paper's path]", "z (m)")
    """Axis labels of the drawing plane (horizontal, vertical)."""

    @functools.cached_property
    def outline(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(bin_angles, r_max, r_min)`` of the tool tip's reachable set in the arm plane
        (:func:`workspace_outline`; computed once, some 10 ms)."""
        arm = self.arm
        return workspace_outline(arm.tip, arm.lower, arm.upper, arm.L0)

    def path_azimuth(self, path: PtpPath) -> float:
        """The arm plane of a path: the waist angle facing its end (its start if the end is on
        the waist axis), rad."""
        az, r, _ = self.arm.to_plane(np.stack([path.p_world_end, path.p_world_start]))
        return float(az[0] if r[0] > 1e-9 else az[1])

    def into_plane(self, p_world: np.ndarray, azimuth: float) -> np.ndarray:
        """``p_world (3,)`` projected orthogonally onto the arm plane at ``azimuth``: (3,)."""
        arm = self.arm
        a = np.array([azimuth] * 2)
        origin, radial = arm.from_plane(a, np.array([0.0, 1.0]), np.zeros(2))
        r = float(np.dot(p_world[:2] - origin[:2], radial[:2] - origin[:2]))
        return arm.from_plane(a[:1], np.array([r]), np.array([p_world[2]]))[0]

    def axis_direction(self, phi: float, azimuth: float) -> np.ndarray:
        """World unit vector (3,) of the principal axis ``phi`` (rad from vertical) in the arm
        plane at ``azimuth``."""
        a = np.array([azimuth, azimuth])
        p = self.arm.from_plane(a, np.array([0.0, math.sin(phi)]),
                                np.array([0.0, math.cos(phi)]))
        return p[1] - p[0]

    def outside_workspace(self, p_world: np.ndarray) -> np.ndarray:
        """Whether each point ``p_world (K, 3)`` lies outside the reachable outline (its arm
        plane's), ``(K,) bool`` (a margin of 0.1 % and 0.1 mm counts as inside)."""
        _, r, z = self.arm.to_plane(p_world)
        centres, r_max, r_min = self.outline
        n_bins = len(centres)
        d = np.stack([r, z - self.arm.L0], axis=-1)
        ang = np.arctan2(d[:, 1], d[:, 0])
        dist = np.hypot(d[:, 0], d[:, 1])
        b = np.clip(((ang + math.pi) / (2 * math.pi) * n_bins).astype(int), 0, n_bins - 1)
        return ~(dist <= r_max[b] * (1 + 1e-3) + 1e-4) | (dist < r_min[b] * (1 - 1e-3) - 1e-4)

    def outline_world(self, azimuth: float) -> np.ndarray | None:
        """Segments (S, 2, 3) of the reachable outline in the arm plane at ``azimuth``, world
        frame; None when there is nothing to draw."""
        arm = self.arm
        centres, r_max, r_min = self.outline
        segments = []
        for radius in (r_max, r_min):
            if np.nanmax(radius) < 0.02:  # no hole worth drawing
                continue
            r = radius * np.cos(centres)
            z = arm.L0 + radius * np.sin(centres)
            pts = arm.from_plane(np.full_like(r, azimuth), r, z)
            nxt = np.roll(np.arange(len(r)), -1)
            ok = np.isfinite(radius) & np.isfinite(radius[nxt])
            segments.append(np.stack([pts[ok], pts[nxt][ok]], axis=1))
        return np.concatenate(segments) if segments else None

    def neurons(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arm-plane tool tips and wrists (eq. (8)) of joint vectors ``q (N, n)``:
        ``((N, 2), (N, 2))``, m; r signed (a neuron reaching behind the waist has r < 0)."""
        theta = self.arm.theta_of(q)
        return self.arm.tip(theta), self.arm.wrist(theta)

    def lattice_points(
        self, q: np.ndarray, p_tip: np.ndarray, p_wrist: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Tool tips and wrists of neurons ``q (N, n)`` in the drawing plane: their arm-plane
        (r, z), eq. (8) (:meth:`neurons`; the world points ``p_tip, p_wrist (N, 3)`` are not
        needed): ``((N, 2), (N, 2))``, m."""
        return self.neurons(q)

    def path_points(self, path: PtpPath, s: np.ndarray) -> np.ndarray:
        """Arm-plane (r, z) of the path at ``s (K,)``, as the SOM sees it: ``(K, 2)``, m."""
        arm = self.arm
        _, r, z = path.plane(s, arm.waist_xy, arm.forward_xy, arm.waist_sign)
        return np.stack([r, z], axis=1)


@dataclass(frozen=True)
class WorldPlane:
    """The drawing plane of a model without an arm plane: the world's x-z plane (a point
    ``(x, y, z)`` is drawn at ``(x, z)``), m."""

    labels: ClassVar[tuple[str, str]] = ("x (m)", "z (m)")
    """Axis labels of the drawing plane (horizontal, vertical)."""
    holds_handles: ClassVar[bool] = False
    """The path's handles move freely in 3D (the model has no arm plane to keep them in)."""

    def path_azimuth(self, path: PtpPath) -> float:
        """0: the x-z plane does not turn with the path."""
        return 0.0

    def into_plane(self, p_world: np.ndarray, azimuth: float) -> np.ndarray:
        """``p_world (3,)`` itself: nothing keeps a free handle in a plane."""
        return p_world

    def axis_direction(self, phi: float, azimuth: float) -> np.ndarray:
        """World unit vector (3,) of the principal axis ``phi`` (rad from vertical) in the
        world x-z plane."""
        return np.array([math.sin(phi), 0.0, math.cos(phi)])

    def outside_workspace(self, p_world: np.ndarray) -> np.ndarray:
        """No outline to judge by: every point of ``p_world (K, 3)`` counts as inside."""
        return np.zeros(len(p_world), dtype=bool)

    def outline_world(self, azimuth: float) -> np.ndarray | None:
        """None: no workspace outline is drawn."""
        return None

    def lattice_points(
        self, q: np.ndarray, p_tip: np.ndarray, p_wrist: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Tool tips and wrists ``p_tip, p_wrist (N, 3)`` in the x-z plane (``q`` not needed):
        ``((N, 2), (N, 2))``, m."""
        return p_tip[..., [0, 2]], p_wrist[..., [0, 2]]

    def path_points(self, path: PtpPath, s: np.ndarray) -> np.ndarray:
        """The path at ``s (K,)`` in the x-z plane: ``(K, 2)``, m."""
        return path.point(s)[:, [0, 2]]
