"""A tracking run's result and its metrics.

Metrics (:attr:`TrackingResult.metrics`, over the whole run, reference hold included): RMS and
largest joint error per joint and overall (rad and deg); the distance from the straight PTP line
of the tracked tool tip and, separately, of the reference's tool tip, each as its largest value
(over the whole run; an unreachable start point sets it for both, whatever the gains) and as its
RMS while the reference moves (where the gains show); the tool tip's distance from the
reference's tool tip (largest and RMS); at the final point, about where the arm comes to rest
(its state at the last tick): the overshoot (joint, deg, and tip, m, beyond the rest point along
the direction the arm approached it from when the path ended), the settling time (from the end
of the path until the tip stays within ``settle_tolerance_m`` of the rest point), ``settled``
(1 if it settled within the first half of the hold, so that the hold was long enough to tell) and
the final tip error (rest point to final reference point: gravity droop without gravity
compensation); the fraction of control periods in which a voltage command saturated (any joint,
and per joint); and how the run met the URDF's limits (:func:`limit_metrics`): the peak torque
per joint and against the effort limit, the time at the current limit, the ticks with a joint
beyond its velocity limit (counted, not prevented: a real drive would fault) and the time with a
joint on a stop.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from somik.config import write_output
from somik.errors import stop_if_asked
from somik.metrics import to_json

if TYPE_CHECKING:
    from somik.tracking.drive import Drive


@dataclass(frozen=True, eq=False)
class TrackingResult:
    """A simulated tracking run, one row per control tick.

    Attributes:
        joint_names: (n,) the chain's actuated joints.
        t: (T,) time, s.
        q_ref, qd_ref: (T, n) reference angles (rad) and velocities (rad/s).
        q, qd: (T, n) the arm's angles and velocities.
        voltage: (T, n) motor voltage held from each tick, V.
        torque: (T, n) motor torque at the joint, G k_t i, N m (friction not subtracted):
            never beyond the effort limit.
        saturated: (T, n) bool, the voltage command was clipped to the supply.
        torque_limited: (T, n) bool, the current was at the amplifier's limit (the torque at
            the URDF's effort limit).
        p_tip: (T, 3) tool tip, root frame, m; p_tip_ref: (T, 3) the reference's tool tip.
        drive: the motors and gains used (derived values filled in; None for a result made
            by hand).
        metrics: name -> value (see the module docstring).
    """

    joint_names: tuple[str, ...]
    t: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    voltage: np.ndarray
    torque: np.ndarray
    saturated: np.ndarray
    torque_limited: np.ndarray
    p_tip: np.ndarray
    p_tip_ref: np.ndarray
    drive: Drive | None
    metrics: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("t", "q_ref", "qd_ref", "q", "qd", "voltage", "torque", "saturated",
                     "torque_limited", "p_tip", "p_tip_ref"):
            getattr(self, name).setflags(write=False)

    def csv_text(self) -> str:
        """``t``, then per joint ``<name>_ref, <name>, <name>_qd, <name>_voltage,
        <name>_torque``, then the tool tip ``x, y, z``; SI units, one row per tick."""
        header = ["t"]
        for name in self.joint_names:
            header += [f"{name}_ref", name, f"{name}_qd", f"{name}_voltage", f"{name}_torque"]
        header += ["x", "y", "z"]
        per_joint = np.stack([self.q_ref, self.q, self.qd, self.voltage, self.torque], axis=2)
        table = np.concatenate(
            [self.t[:, None], per_joint.reshape(len(self.t), -1), self.p_tip], axis=1
        )
        lines = [",".join(header)]
        lines += [",".join(map(repr, row)) for row in table.tolist()]
        return "\n".join(lines) + "\n"

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`csv_text` to ``path`` (``track.csv``; see
        :func:`~somik.config.write_output`)."""
        return write_output(path, self.csv_text(), what="tracking run")

    def metrics_json(self) -> str:
        """The metrics as JSON (:func:`somik.metrics.to_json`: an unsettled arm's inf as null)."""
        return to_json(dict(self.metrics))


def _row_distance(
    p: np.ndarray, q: np.ndarray, should_stop: Callable[[], bool] | None = None
) -> np.ndarray:
    """Distance (T,) of each row of ``p (T, 3)`` from the same row of ``q (T, 3)``, in blocks
    of rows with ``should_stop`` asked before each (each row is its own, so the numbers are
    those of one expression)."""
    d = np.empty(len(p))
    rows = 1 << 17
    for k in range(0, len(p), rows):
        stop_if_asked(should_stop, "measuring the tracking run")
        d[k:k + rows] = np.linalg.norm(p[k:k + rows] - q[k:k + rows], axis=1)
    return d


def _segment_distance(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, should_stop: Callable[[], bool] | None = None
) -> np.ndarray:
    """Distance (T,) of points ``p (T, 3)`` from the segment from ``a`` to ``b`` (``should_stop``
    asked before each block of rows). Each row's
    numbers are its own (the projection is written out per coordinate, not left to a
    matrix-vector product whose rounding may depend on where a row falls in it), so the blocks
    give the numbers of one call."""
    ab = b - a
    denom = float(ab @ ab)
    d = np.empty(len(p))
    rows = 1 << 17
    for k in range(0, len(p), rows):
        stop_if_asked(should_stop, "measuring the tracking run")
        rel = p[k:k + rows] - a
        if denom == 0.0:
            u = np.zeros(len(rel))
        else:
            dot = rel[:, 0] * ab[0] + rel[:, 1] * ab[1] + rel[:, 2] * ab[2]
            u = np.clip(dot / denom, 0.0, 1.0)
        d[k:k + rows] = np.linalg.norm(rel - u[:, None] * ab, axis=1)
    return d


def tracking_metrics(
    result: TrackingResult,
    motion_end_s: float,
    settle_tolerance_m: float,
    p_world_line: np.ndarray | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> dict[str, float]:
    """The metrics of a run whose reference stops moving at ``motion_end_s`` (keys and their
    labels and units: :mod:`somik.metrics`).

    ``p_world_line (2, 3)``: the straight PTP line's start and end; default the reference's tool
    tip at the start and at the end. ``should_stop`` is asked between the groups of metrics
    (each a few passes over the run: 10^6 ticks take up to a second under load); True raises
    :class:`~somik.errors.Stopped`.
    """
    m: dict[str, float] = {}
    stop_if_asked(should_stop, "measuring the tracking run")
    err = result.q_ref - result.q  # 10^6 ticks: 30-70 ms each pass over the run, so an ask
    stop_if_asked(should_stop, "measuring the tracking run")  # between every two
    squared = err**2
    stop_if_asked(should_stop, "measuring the tracking run")
    rms = np.sqrt(np.mean(squared, axis=0))
    stop_if_asked(should_stop, "measuring the tracking run")
    magnitude = np.abs(err)
    stop_if_asked(should_stop, "measuring the tracking run")
    peak = np.max(magnitude, axis=0)
    stop_if_asked(should_stop, "measuring the tracking run")
    m["rms_error_rad"] = float(np.sqrt(np.mean(squared)))
    m["max_error_rad"] = float(np.max(peak))
    m["rms_error_deg"] = math.degrees(m["rms_error_rad"])
    m["max_error_deg"] = math.degrees(m["max_error_rad"])
    for i, name in enumerate(result.joint_names):
        m[f"rms_error_deg_{name}"] = math.degrees(float(rms[i]))
        m[f"max_error_deg_{name}"] = math.degrees(float(peak[i]))
    line = (
        np.stack([result.p_tip_ref[0], result.p_tip_ref[-1]])
        if p_world_line is None else np.asarray(p_world_line, dtype=float)
    )
    # the tracked arm's and the reference's distance from the PTP line, each on its own: the
    # largest (often at an unreachable start, the same for both, whatever the gains) and the
    # RMS while the reference moves (where the gains show)
    moving = result.t <= motion_end_s + 1e-12
    for who, p_tip in (("tip", result.p_tip), ("ref", result.p_tip_ref)):
        stop_if_asked(should_stop, "measuring the tracking run")
        d = _segment_distance(p_tip, *line, should_stop)
        stop_if_asked(should_stop, "measuring the tracking run")
        m[f"{who}_line_deviation_max_m"] = float(np.max(d))
        m[f"{who}_line_deviation_rms_m"] = float(np.sqrt(np.mean(d[moving] ** 2)))
    stop_if_asked(should_stop, "measuring the tracking run")
    tip_err = _row_distance(result.p_tip, result.p_tip_ref, should_stop)
    m["tip_ref_deviation_max_m"] = float(np.max(tip_err))
    m["tip_ref_deviation_rms_m"] = float(np.sqrt(np.mean(tip_err**2)))
    # the final point, from the first tick at which the reference has stopped; overshoot and
    # settling are measured about where the arm comes to rest (its state at the last tick),
    # the remaining offset from the final reference point is final_tip_error_m
    stop_if_asked(should_stop, "measuring the tracking run")
    k_end = min(int(np.searchsorted(result.t, motion_end_s - 1e-12)), len(result.t) - 1)
    q_rest, p_rest = result.q[-1], result.p_tip[-1]
    side = np.sign(q_rest - result.q[k_end])
    past = np.max((result.q[k_end:] - q_rest) * side, axis=0)
    stop_if_asked(should_stop, "measuring the tracking run")
    m["overshoot_deg"] = math.degrees(max(0.0, float(np.max(past))))
    approach = p_rest - result.p_tip[k_end]
    norm = float(np.linalg.norm(approach))
    m["overshoot_m"] = (
        0.0 if norm == 0.0
        else max(0.0, float(np.max((result.p_tip[k_end:] - p_rest) @ (approach / norm))))
    )
    stop_if_asked(should_stop, "measuring the tracking run")
    dist = np.linalg.norm(result.p_tip[k_end:] - p_rest, axis=1)
    outside = np.flatnonzero(dist > settle_tolerance_m)
    last = k_end + outside[-1] + 1 if len(outside) else k_end
    m["settling_time_s"] = float(result.t[last] - result.t[k_end])
    hold_s = float(result.t[-1] - result.t[k_end])
    m["settled"] = float(m["settling_time_s"] <= 0.5 * hold_s)
    m["final_tip_error_m"] = float(np.linalg.norm(p_rest - result.p_tip_ref[-1]))
    stop_if_asked(should_stop, "measuring the tracking run")
    m["saturation_fraction"] = float(np.mean(np.any(result.saturated, axis=1)))
    for i, name in enumerate(result.joint_names):
        m[f"saturation_fraction_{name}"] = float(np.mean(result.saturated[:, i]))
    return m


def limit_metrics(
    result: TrackingResult, chain: Any, should_stop: Callable[[], bool] | None = None
) -> dict[str, float]:
    """How the run met the URDF's limits (per joint and overall):

    - ``peak_torque_nm_<joint>`` and ``peak_torque_ratio`` (the largest |torque| over the
      effort limit, joints with one): at most 1, the amplifier limits the current;
    - ``torque_limited_fraction``: the fraction of ticks with some joint's current at the limit;
    - ``velocity_limit_violations`` (and ``_<joint>``): the number of ticks at which the
      joint's |qd| exceeded its velocity limit (the simulation does not stop it: a real drive
      would fault), and ``peak_velocity_ratio``, the largest |qd| over the limit;
    - ``position_limit_fraction``: the fraction of ticks with some joint on a stop.

    ``should_stop`` is asked between the groups (see :func:`tracking_metrics`).
    """
    m: dict[str, float] = {}
    effort = np.asarray(chain.effort_limit, dtype=float)
    velocity = np.asarray(chain.velocity_limit, dtype=float)
    peak = np.max(np.abs(result.torque), axis=0)
    stop_if_asked(should_stop, "measuring the tracking run")
    speed = np.abs(result.qd)
    over = speed > velocity
    for i, name in enumerate(result.joint_names):
        m[f"peak_torque_nm_{name}"] = float(peak[i])
        m[f"velocity_limit_violations_{name}"] = float(np.count_nonzero(over[:, i]))
    rated = np.isfinite(effort)
    m["peak_torque_ratio"] = float(np.max(peak[rated] / effort[rated])) if rated.any() else 0.0
    stop_if_asked(should_stop, "measuring the tracking run")
    m["torque_limited_fraction"] = float(np.mean(np.any(result.torque_limited, axis=1)))
    m["velocity_limit_violations"] = float(np.count_nonzero(np.any(over, axis=1)))
    stop_if_asked(should_stop, "measuring the tracking run")
    rated = np.isfinite(velocity)
    m["peak_velocity_ratio"] = (
        float(np.max(speed[:, rated] / velocity[rated])) if rated.any() else 0.0
    )
    stop_if_asked(should_stop, "measuring the tracking run")
    on_stop = (result.q <= np.asarray(chain.lower)) | (result.q >= np.asarray(chain.upper))
    m["position_limit_fraction"] = float(np.mean(np.any(on_stop, axis=1)))
    return m

