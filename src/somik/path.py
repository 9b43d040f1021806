"""The PTP path: a straight line travelled at constant speed, with the principal axis along it.

The paper (section 3) plans a point-to-point (PTP) trajectory: the tool tip moves on the straight
line from the start point P_s to the final point P_f at constant speed, and the principal axis
phi = theta_1 + theta_2 + theta_3 (the gripper's angle from the vertical, Fig. 3) is interpolated
between its values at the two ends. The path parameter ``s`` is the fraction of the length
travelled, so ``s`` in [0, 1] and equal steps of ``s`` are equal distances.

The tool's orientation may be given at the two ends (``R_world_start``, ``R_world_end``, from
the configuration's roll-pitch-yaw); it is then interpolated by slerp at constant angular speed
in ``s`` (:meth:`PtpPath.R_world_tool`), the principal axis's linear interpolation generalised:
for two orientations that differ by a turn about one fixed axis, slerp is exactly linear in the
angle about it (docs/algorithm.md).

For the planar SOM each path point is also given in the arm plane (:meth:`PtpPath.plane`): the
azimuth (the waist angle that turns the arm plane onto the point), ``r`` (the distance from the z
axis) and ``z``. On the z axis the azimuth is undefined; see :meth:`PtpPath.plane`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from somik.config import PathConfig
from somik.errors import ConfigError
from somik.orientation import rpy_deg_to_matrix, slerp

AXIS_TOLERANCE_M = 1e-9
"""Points closer than this to the z axis have no azimuth of their own (see PtpPath.plane)."""


def _vector3(name: str, value: object) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be 3 numbers (x, y, z) in m, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ConfigError(f"{name} must be 3 finite numbers (x, y, z) in m, got {value!r}")
    return v


def _finite_angle(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise ConfigError(f"{name} must be a number (rad), got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite (rad), got {value!r}")
    return float(value)


def _rotation(name: str, value: object) -> np.ndarray:
    """``value`` as a read-only (3, 3) rotation matrix (orthonormal to 1e-6, determinant +1,
    then re-orthonormalised to round-off), else a one-line ConfigError."""
    try:
        R = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a 3 x 3 rotation matrix, got {value!r}") from None
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ConfigError(f"{name} must be a finite 3 x 3 rotation matrix, got {value!r}")
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0.0:
        raise ConfigError(f"{name} must be a rotation (orthonormal, determinant +1)")
    u, _, vt = np.linalg.svd(R)
    R = u @ vt
    R.setflags(write=False)
    return R


def _parameter(s: np.ndarray | float) -> np.ndarray:
    """``s`` as a float array; values outside [0, 1] are refused (the path has no extension)."""
    s_arr = np.asarray(s, dtype=float)
    if not np.all(np.isfinite(s_arr)) or np.any(s_arr < 0.0) or np.any(s_arr > 1.0):
        raise ConfigError("path parameter s must be finite and in [0, 1]")
    return s_arr


def facing_azimuth(
    d_xy: np.ndarray, forward_xy: tuple[float, float] | np.ndarray, waist_sign: float
) -> np.ndarray:
    """Waist angle that faces the horizontal offsets ``d_xy`` (..., 2) from the waist axis:
    azimuth 0 faces ``forward_xy`` (unit), positive turns about ``waist_sign`` * z; in
    [-pi, pi), rad, shape (...,). Shared by :meth:`PtpPath.plane` and
    :meth:`somik.robot.PlanarArm.to_plane`."""
    f = np.asarray(forward_xy, dtype=float)
    d = np.asarray(d_xy, dtype=float)
    along = d @ f
    across = f[0] * d[..., 1] - f[1] * d[..., 0]
    a = waist_sign * np.arctan2(across, along)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True, eq=False)
class PtpPath:
    """A straight PTP path in the world frame (metres), principal axis linear in ``s`` (rad).

    Attributes:
        p_world_start: (3,) start point P_s, m.
        p_world_end: (3,) final point P_f, m.
        phi_start: principal axis at the start, rad from the vertical.
        phi_end: principal axis at the end, rad.
        R_world_start, R_world_end: (3, 3) tool orientation at the start and the end (tool
            frame in the world frame), or both None: the path gives no orientation. One given
            alone is also the other.
    """

    p_world_start: np.ndarray
    p_world_end: np.ndarray
    phi_start: float
    phi_end: float
    R_world_start: np.ndarray | None = None
    R_world_end: np.ndarray | None = None

    def __post_init__(self) -> None:
        start = _vector3("path start", self.p_world_start)
        end = _vector3("path end", self.p_world_end)
        if np.linalg.norm(end - start) < 1e-6:
            raise ConfigError(
                f"path start and end must differ (by at least 1 um), both are {start.tolist()}"
            )
        start.setflags(write=False)
        end.setflags(write=False)
        object.__setattr__(self, "p_world_start", start)
        object.__setattr__(self, "p_world_end", end)
        object.__setattr__(self, "phi_start", _finite_angle("phi_start", self.phi_start))
        object.__setattr__(self, "phi_end", _finite_angle("phi_end", self.phi_end))
        ends = [self.R_world_start, self.R_world_end]
        for i, name in enumerate(("R_world_start", "R_world_end")):
            if ends[i] is not None:
                ends[i] = _rotation(name, ends[i])
        ends = [ends[0] if ends[0] is not None else ends[1],
                ends[1] if ends[1] is not None else ends[0]]
        object.__setattr__(self, "R_world_start", ends[0])
        object.__setattr__(self, "R_world_end", ends[1])

    @classmethod
    def from_config(cls, config: PathConfig) -> PtpPath:
        """The path of a :class:`~somik.config.PathConfig` (degrees there, radians here)."""
        R_start = R_end = None
        if config.rpy_start_deg is not None and config.rpy_end_deg is not None:
            R_start = rpy_deg_to_matrix(config.rpy_start_deg)
            R_end = rpy_deg_to_matrix(config.rpy_end_deg)
        return cls(
            np.array(config.start, dtype=float),
            np.array(config.end, dtype=float),
            math.radians(config.phi_start_deg),
            math.radians(config.phi_end_deg),
            R_start,
            R_end,
        )

    @property
    def has_orientation(self) -> bool:
        """Whether the path gives the tool an orientation (:meth:`R_world_tool` is not None)."""
        return self.R_world_start is not None

    def R_world_tool(self, s: np.ndarray | float) -> np.ndarray | None:
        """Tool orientation at ``s`` (K,) -> (K, 3, 3) (a scalar ``s`` gives (3, 3)), or None
        when the path gives none: the slerp from the start's to the end's, a turn about one
        fixed axis at constant angular speed in ``s`` (:func:`somik.orientation.slerp`)."""
        s_arr = _parameter(s)
        if self.R_world_start is None or self.R_world_end is None:
            return None
        return slerp(self.R_world_start, self.R_world_end, s_arr)

    @property
    def length(self) -> float:
        """Length of the line, m."""
        return float(np.linalg.norm(self.p_world_end - self.p_world_start))

    def samples(self, K: int) -> np.ndarray:
        """``K`` evenly spaced path parameters, (K,), from 0 to 1 inclusive (K = 1: just 0)."""
        if isinstance(K, bool) or not isinstance(K, int | np.integer) or K < 1:
            raise ConfigError(f"number of path samples must be an integer >= 1, got {K!r}")
        return np.linspace(0.0, 1.0, int(K))

    def point(self, s: np.ndarray | float) -> np.ndarray:
        """World points at ``s`` (K,) -> (K, 3), m; a scalar ``s`` gives (3,)."""
        s_arr = _parameter(s)
        return self.p_world_start + s_arr[..., None] * (self.p_world_end - self.p_world_start)

    def phi(self, s: np.ndarray | float) -> np.ndarray:
        """Principal axis at ``s`` (K,) -> (K,), rad (linear in ``s``)."""
        s_arr = _parameter(s)
        return self.phi_start + s_arr * (self.phi_end - self.phi_start)

    def plane(
        self,
        s: np.ndarray | float,
        waist_xy: tuple[float, float] | np.ndarray = (0.0, 0.0),
        forward_xy: tuple[float, float] | np.ndarray = (1.0, 0.0),
        waist_sign: float = 1.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arm-plane coordinates of the points at ``s`` (K,): ``(azimuth, r, z)``, each (K,).

        The waist axis is vertical through ``waist_xy`` (m); azimuth 0 faces ``forward_xy``
        (unit), positive azimuths turn about ``waist_sign`` * z (the defaults: the world z axis,
        azimuth ``atan2(y, x)``, as for :class:`~somik.robot.PlanarArm` of the bundled arm).
        ``azimuth`` is in [-pi, pi) (rad, the waist angle), ``r >= 0`` the distance from the
        axis (m), ``z`` the height (m).

        Near the axis (``r < AXIS_TOLERANCE_M``) the azimuth is undefined; such a point takes
        the azimuth of the path just after it (the line's own limit: the direction of the line's
        horizontal part), or just before it when it is the end point. If the whole line is on the
        axis (vertical through it) the azimuth is 0. A line whose horizontal projection passes
        through the axis therefore turns the waist by pi there, and nowhere else.
        """
        c = np.asarray(waist_xy, dtype=float)

        def facing(d_xy: np.ndarray) -> np.ndarray:
            return facing_azimuth(d_xy, forward_xy, waist_sign)

        p = self.point(s)
        d = p[..., :2] - c
        r = np.hypot(d[..., 0], d[..., 1])
        azimuth = facing(d)
        on_axis = r < AXIS_TOLERANCE_M
        if np.any(on_axis):
            d_xy = (self.p_world_end - self.p_world_start)[:2]
            if np.linalg.norm(d_xy) < AXIS_TOLERANCE_M:
                limit = 0.0  # vertical line; near the axis everywhere means on it everywhere
            else:
                s0 = -float((self.p_world_start[:2] - c) @ d_xy) / float(d_xy @ d_xy)
                sign = -1.0 if s0 >= 1.0 - 1e-12 else 1.0
                limit = float(facing(sign * d_xy))
            azimuth = np.where(on_axis, limit, azimuth)
        return azimuth, r, p[..., 2].copy()

    def spread(self, p_world: np.ndarray) -> tuple[float, float]:
        """How far points ``p_world (..., 3)`` (a lattice's tool tips) spread along the line and
        across it, m: along, the extent of their projections onto the line between the 5th and
        95th percentiles (the path's length when they cover it evenly end to end, 0 for a
        clump); across, the 95th percentile of their distances from the line (0 on it)."""
        p = np.asarray(p_world, dtype=float).reshape(-1, 3) - self.p_world_start
        u = (self.p_world_end - self.p_world_start) / self.length
        along = p @ u
        across = np.linalg.norm(p - along[:, None] * u, axis=1)
        lo, hi = np.percentile(along, [5.0, 95.0])
        return float(hi - lo), float(np.percentile(across, 95.0))
