"""The metric vocabulary: one entry per metric somik measures, what every view prints.

Each :class:`Metric` says how a person reads one key of the metrics dicts (the lattice's and the
readout's, :func:`somik.readout.trajectory_metrics`; the tracking run's,
:func:`somik.tracking.tracking_metrics`): its label in words, the unit it is shown in and the
factor from the key's SI unit (metres shown in mm, radians in deg, fractions in %), its
significant digits, and the views that show it (:data:`VIEWS`). The ``somik learn`` and ``somik
track`` summaries, the app's readouts and tracking table, the docs' metrics table and the JSON
files all ask this module, so the same value reads the same everywhere: :func:`text` formats it,
:func:`rows` lists a view's metrics present in a dict. The JSON files hold the keys' own SI
values (:func:`to_json`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace

LEARN = "learn"
"""The ``somik learn`` summary."""
TRACK = "track"
"""The ``somik track`` summary."""
READOUTS = "readouts"
"""The app's learning readouts (how the lattice covers the path)."""
TRACKING = "tracking"
"""The app's tracking table (shown at once; every other metric is in its "All metrics")."""
DOCS_LATTICE = "docs lattice"
"""The lattice table of the docs' metrics table (one row per preset)."""
DOCS_READOUT = "docs readout"
"""The readout table of the docs' metrics table (one row per preset and readout)."""
JSON = "json"
"""The metrics files (``--metrics``): every metric a run measures."""

VIEWS: tuple[str, ...] = (LEARN, TRACK, READOUTS, TRACKING, DOCS_LATTICE, DOCS_READOUT, JSON)
"""Every view of the metrics."""

UNITS: dict[str, str] = {
    "": "no unit (a ratio or a count of its own)",
    "mm": "millimetres",
    "deg": "degrees",
    "s": "seconds",
    "ms": "milliseconds",
    "%": "per cent",
    "% of the path": "per cent of the path's length (of the path parameter s from 0 to 1)",
    "% of the neurons": "per cent of the lattice's neurons",
    "N m": "newton metres",
    "neurons": "neurons of the lattice",
    "samples": "samples of the trajectory",
    "control periods": "periods of the control loop",
    "iterations": "learning iterations",
}
"""Every unit a metric is shown in, and what it is in words."""

LOWER, HIGHER = "lower", "higher"
BETTER: tuple[str, ...] = (LOWER, HIGHER, "")
"""Which value of a metric is the better: the lower, the higher, or neither."""

ALL = "all"
"""For :func:`rows`: every metric of the values given (the app's "All metrics")."""


@dataclass(frozen=True)
class Metric:
    """How a person reads one metric."""

    key: str
    """The key in the metrics dicts and JSON files (its value in SI units: m, rad, s)."""
    label: str
    """What it is, in words."""
    unit: str = ""
    """The unit it is shown in (one of :data:`UNITS`)."""
    scale: float = 1.0
    """Factor from the key's value to the shown one (1000 for m shown in mm)."""
    digits: int = 4
    """Significant digits shown; 0 for a count (a whole number) or yes/no (``kind``)."""
    kind: str = "number"
    """``number``, ``count`` (a whole number) or ``yes/no`` (1 is yes)."""
    views: frozenset[str] = frozenset({JSON})
    """Where it is shown (:data:`VIEWS`)."""
    better: str = LOWER
    """Which value of two is the better (:data:`BETTER`): ``lower`` (an error, a time, a
    count of failures: most metrics), ``higher`` (a share of the path covered), or ``""`` for a
    metric that says how a run is, not how well it did (its size, its elbow branch)."""

    @property
    def text(self) -> str:
        """``label (unit)``: a table's heading, or the label alone for a metric of no unit."""
        return f"{self.label} ({self.unit})" if self.unit else self.label

    def number(self, value: float) -> str:
        """``value`` (in the key's SI unit) as shown, without its unit: :attr:`digits`
        significant digits, a nonzero value that rounds to nothing as ``< 0.001``, a
        non-finite one (a run that never settled) as ``n/a``."""
        if self.kind == "yes/no":
            return "yes" if value >= 0.5 else "no"
        if not math.isfinite(value):
            return "n/a"
        shown = value * self.scale
        if self.kind == "count" or abs(shown) >= 10**self.digits:
            return f"{shown:.0f}"
        if shown != 0.0 and abs(shown) < 1e-3:
            return "< 0.001" if shown > 0 else "> -0.001"
        return f"{shown:.{self.digits}g}"

    def format(self, value: float) -> str:
        """``value`` as shown with its unit (``12.3 mm``)."""
        number = self.number(value)
        return f"{number} {self.unit}" if self.unit and number != "n/a" else number

    def better_of(self, a: float, b: float) -> int | None:
        """Which of two runs' values is the better: 0 (``a``), 1 (``b``), or None where the
        metric has no better direction or the two read the same as shown (:meth:`number`). A
        value that is not finite (a run that never settled) is the worse."""
        if not self.better or self.number(a) == self.number(b):
            return None
        if not math.isfinite(a) or not math.isfinite(b):
            return 0 if math.isfinite(a) else 1 if math.isfinite(b) else None
        lower_wins = (a < b) == (self.better == LOWER)
        return 0 if lower_wins else 1


MM, DEG = 1e3, math.degrees(1.0)
_L, _T, _R, _TT = (frozenset(v) for v in (
    (LEARN, JSON), (TRACK, JSON), (LEARN, READOUTS, JSON), (TRACK, TRACKING, JSON)))


def _entries(*metrics: Metric) -> dict[str, Metric]:
    return {m.key: m for m in metrics}


METRICS: dict[str, Metric] = _entries(
    # the lattice (the same for every readout)
    Metric("quantisation_error_m", "Quantisation error", "mm", MM,
           views=frozenset({LEARN, READOUTS, DOCS_LATTICE, JSON})),
    Metric("topographic_error", "Topographic error", digits=3,
           views=frozenset({LEARN, READOUTS, DOCS_LATTICE, JSON})),
    Metric("dead_units", "Dead units, winning no part of the path", "neurons",
           kind="count", views=_R),
    Metric("dead_units_percent", "Dead units", "% of the neurons",
           views=frozenset({DOCS_LATTICE})),
    Metric("neurons", "Neurons", "neurons", kind="count", views=_L, better=""),
    Metric("neurons_within_1cm_fraction", "Waypoint neurons within 1 cm of the path", "%", 100.0,
           digits=3, views=frozenset({LEARN, READOUTS, DOCS_LATTICE, JSON}), better=HIGHER),
    Metric("neuron_path_distance_p50_m", "Neuron tip distance from the path, median", "mm", MM),
    Metric("neuron_path_distance_p90_m", "Neuron tip distance from the path, 90th percentile",
           "mm", MM),
    Metric("neuron_path_distance_max_m", "Largest neuron tip distance from the path", "mm", MM,
           views=_L),
    Metric("coverage", "Path covered from the first waypoint to the last", "% of the path", 100.0,
           digits=3, views=_L, better=HIGHER),
    Metric("waypoint_spacing_cv", "Waypoint spacing variation (CV)", digits=3,
           views=frozenset({LEARN, READOUTS, DOCS_LATTICE, JSON})),
    Metric("waypoint_max_gap_s", "Largest waypoint gap", "% of the path", 100.0, digits=3,
           views=frozenset({LEARN, READOUTS, DOCS_LATTICE, JSON})),
    Metric("learn_s", "Learning time", "s", digits=3, views=frozenset({DOCS_LATTICE})),
    Metric("learn_time_s", "Learning time", "ms", 1e3, kind="count", views=_L),
    Metric("iterations", "Learning iterations", "iterations", kind="count", better=""),
    # the readout
    Metric("samples", "Trajectory samples", "samples", kind="count", better=""),
    Metric("tip_error_p50_m", "Tip error of the reachable samples, median", "mm", MM, views=_L),
    Metric("tip_error_p95_m", "Tip error of the reachable samples, 95th percentile", "mm", MM,
           views=frozenset({LEARN, DOCS_READOUT, JSON})),
    Metric("tip_error_max_m", "Largest tip error of the reachable samples", "mm", MM, views=_L),
    Metric("tip_error_all_p95_m", "Tip error of all samples, 95th percentile", "mm", MM,
           views=_L),
    Metric("tip_error_all_max_m", "Largest tip error of all samples", "mm", MM, views=_L),
    Metric("phi_error_p95_deg", "Principal-axis error of the reachable samples, 95th percentile",
           "deg", views=frozenset({LEARN, DOCS_READOUT, JSON})),
    Metric("phi_error_max_deg", "Largest principal-axis error of the reachable samples", "deg",
           views=_L),
    Metric("max_joint_step_deg", "Largest joint step between samples", "deg",
           views=frozenset({DOCS_READOUT})),
    Metric("orientation_error_p95_deg",
           "Tool orientation error of the reachable samples, 95th percentile", "deg", views=_L),
    Metric("orientation_error_max_deg", "Largest tool orientation error of the reachable samples",
           "deg", views=_L),
    Metric("unreachable_fraction", "Unreachable samples", "%", 100.0, digits=3,
           views=frozenset({LEARN, DOCS_READOUT, JSON})),
    Metric("max_unreachable_residual_m", "Largest residual of an unreachable sample", "mm", MM,
           views=_L),
    Metric("max_joint_step_rad", "Largest joint step between samples", "deg", DEG, views=_L),
    Metric("branch_replaced", "Neurons read out on their other elbow branch", "neurons",
           kind="count", views=_L),
    Metric("branch_sign", "Elbow branch of the lattice (1 up, -1 down, 0 none)", kind="count",
           better=""),
    Metric("waypoints_dropped", "Waypoints dropped (out of reach)", "neurons", kind="count",
           views=_L),
    Metric("refine_continued", "Samples refined from the previous sample's answer", "samples",
           kind="count", views=_L, better=""),
    # the tracking run
    Metric("rms_error_deg", "RMS joint error", "deg", views=_TT),
    Metric("max_error_deg", "Largest joint error", "deg", views=_TT),
    Metric("rms_error_rad", "RMS joint error", "deg", DEG),
    Metric("max_error_rad", "Largest joint error", "deg", DEG),
    Metric("tip_ref_deviation_max_m", "Largest tip distance from the reference", "mm", MM,
           views=_TT),
    Metric("tip_ref_deviation_rms_m", "RMS tip distance from the reference", "mm", MM),
    Metric("tip_line_deviation_rms_m", "Tracked tip's RMS distance from the PTP line", "mm", MM,
           views=_TT),
    Metric("ref_line_deviation_rms_m", "Reference tip's RMS distance from the PTP line", "mm",
           MM, views=_TT),
    Metric("tip_line_deviation_max_m", "Tracked tip's largest distance from the PTP line", "mm",
           MM, views=_TT),
    Metric("ref_line_deviation_max_m", "Reference tip's largest distance from the PTP line",
           "mm", MM, views=_TT),
    Metric("overshoot_deg", "Overshoot at the end", "deg", views=_TT),
    Metric("overshoot_m", "Tip overshoot at the end", "mm", MM, views=_T),
    Metric("settling_time_s", "Settling time", "s", views=_TT),
    Metric("settled", "Settled within half the hold", kind="yes/no", views=_T,
           better=HIGHER),
    Metric("final_tip_error_m", "Final tip error", "mm", MM, views=_TT),
    Metric("saturation_fraction", "Time at the voltage limit", "%", 100.0, views=_TT),
    Metric("peak_torque_nm", "Peak motor torque", "N m"),
    Metric("peak_torque_ratio", "Peak motor torque against the effort limit", "%", 100.0,
           views=_T),
    Metric("torque_limited_fraction", "Time at the effort limit", "%", 100.0, views=_T),
    Metric("velocity_limit_violations", "Control periods beyond the velocity limit",
           "control periods", kind="count", views=_T),
    Metric("peak_velocity_ratio", "Peak joint speed against the velocity limit", "%", 100.0,
           views=_T),
    Metric("position_limit_fraction", "Time with a joint on a stop", "%", 100.0, views=_T),
    # the docs table's tracking columns (a run's own keys, prefixed)
    Metric("track_rms_error_deg", "PD: RMS joint error", "deg", views=frozenset({DOCS_READOUT})),
    Metric("track_max_error_deg", "PD: largest joint error", "deg",
           views=frozenset({DOCS_READOUT})),
    Metric("track_tip_ref_deviation_max_m", "PD: largest tip distance from the reference", "mm",
           MM, views=frozenset({DOCS_READOUT})),
    Metric("track_tip_line_deviation_rms_m", "PD: tracked tip's RMS distance from the PTP line",
           "mm", MM, views=frozenset({DOCS_READOUT})),
)
"""Every metric, by key, in the order the views list them."""

PER_JOINT: tuple[str, ...] = (
    "rms_error_deg", "max_error_deg", "saturation_fraction", "peak_torque_nm",
    "velocity_limit_violations",
)
"""Metrics also measured per joint, as ``<key>_<joint name>`` (``rms_error_deg_elbow``)."""


def metric(key: str) -> Metric:
    """The entry of ``key``; a per-joint key is its metric's, labelled with the joint
    (``rms_error_deg_elbow``: "RMS joint error, elbow"). An unknown key is its own label."""
    if key in METRICS:
        return METRICS[key]
    for base in PER_JOINT:
        if key.startswith(base + "_"):
            m = METRICS[base]
            return replace(m, key=key, label=f"{m.label}, {key[len(base) + 1:]}",
                           views=frozenset({JSON}))
    return Metric(key, key)


def text(key: str, value: float) -> str:
    """``value`` of the metric ``key`` as every view shows it, with its unit (``160.6 mm``)."""
    return metric(key).format(value)


def view(name: str) -> tuple[Metric, ...]:
    """The metrics the view ``name`` shows, in order."""
    if name not in VIEWS:
        raise ValueError(f"no metrics view {name!r}; the views: {', '.join(VIEWS)}")
    return tuple(m for m in METRICS.values() if name in m.views)


def rows(name: str, values: dict[str, float]) -> list[tuple[str, str]]:
    """``(label (unit), number)`` of each metric of the view ``name`` in ``values``, in order;
    :data:`ALL`: every metric in ``values`` (those of the registry first) but the radian
    twins of the degree metrics there."""
    if name == ALL:
        keys = [*(k for k in METRICS if k in values), *(k for k in values if k not in METRICS)]
        shown = [metric(k) for k in keys if not _has_twin(k, values)]
    else:
        shown = [m for m in view(name) if m.key in values]
    return [(m.text, m.number(float(values[m.key]))) for m in shown]


def _has_twin(key: str, values: dict[str, float]) -> bool:
    """Whether ``key`` (in rad) has a twin in deg in ``values``."""
    return key.endswith("_rad") and key[:-4] + "_deg" in values


def markdown(name: str, values: dict[str, float], heading: str = "Metric") -> str:
    """The metrics of the view ``name`` in ``values`` as a two-column markdown table."""
    body = "\n".join(f"| {label} | {number} |" for label, number in rows(name, values))
    return f"| {heading} | value |\n|---|---|\n{body}"


def to_json(values: dict[str, object]) -> str:
    """``values`` as the text of a metrics file: keys sorted, each metric in its key's SI unit,
    a non-finite number (a run that never settled) as null."""
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in values.items()}
    return json.dumps(clean, indent=2, sort_keys=True, allow_nan=False) + "\n"
