"""Table 1 and the unsuitable preset, measured: every reading of N(t), ``paper`` against
``unsuitable``, and the two waypoint timings of the tracking reference.

Measured on the paper's scenario (defaults; seeds 0-9, 0-2 with ``quick``):

1. Every reading of Table 1's N(t) (``learning.neighbourhood_n``, and the Gaussian
   neighbourhood with the width and radius readings): how many neurons each row 20, 16, 11, 7,
   3, 0 moves on the 10 x 10 lattice (mean over every best-matching unit) and whether the rows
   all differ; median dead units (% of the neurons; the evaluation takes at least 4 samples per
   neuron, so a dead unit is a neuron the path does not use); the waypoint neurons within 1 cm
   of the path (median, and seeds reaching 90 %); the lookup readout's tip error p95 (median,
   and seeds within 10 mm); and on a 30 x 30 lattice with the ``paper`` preset, the median of
   seeds 0-4 (0-1 with ``quick``) of the neurons within 1 cm.
2. ``paper`` against ``unsuitable`` on each seed (waypoints readout, default tracking): spacing
   CV, largest gap, tracked RMS and largest joint error, and on how many seeds ``unsuitable``'s
   is the larger.
3. The waypoints of both presets tracked with ``waypoint_timing = sequence`` (the paper's: one
   waypoint per equal time step) and ``s`` (timed by each waypoint's s): RMS and largest joint
   error, the tracked tip's RMS distance from the PTP line.

Each table is printed as markdown (docs/algorithm.md quotes them).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from somik import _kernels
from somik.arms import ArmSetup
from somik.config import LearningConfig, ReadoutConfig, SomikConfig, TrackingConfig
from somik.readout import read_out
from somik.schedule import Schedule, apply_preset
from somik.shares import nearest_numpy, path_shares
from somik.som import Snapshot, SomEngine, neighbourhood_radius
from somik.tracking import simulate

READINGS: tuple[tuple[str, str], ...] = (
    ("width", "hard"),
    ("radius", "hard"),
    ("area", "hard"),
    ("scaled", "hard"),
    ("width", "gaussian"),
    ("radius", "gaussian"),
)
"""(neighbourhood_n, neighbourhood) pairs measured: every reading of N(t) with the paper's hard
region, and the Gaussian neighbourhood of the width and the radius readings."""

TABLE_1_N: tuple[float, ...] = (20.0, 16.0, 11.0, 7.0, 3.0, 0.0)
"""Table 1's distinct N(t), row by row."""

WITHIN_TARGET = 0.9
"""The target: at least this fraction of the waypoint neurons within 1 cm of the path."""

LOOKUP_TARGET_M = 0.01
"""The target: lookup tip error p95 at most this, m."""


@dataclass(frozen=True)
class Reading:
    """One reading's figures (per-seed arrays over the seeds measured)."""

    reading: str
    neighbourhood: str
    moved: tuple[float, ...]
    dead_percent: np.ndarray
    within_1cm: np.ndarray
    lookup_p95_m: np.ndarray
    within_1cm_30x30: np.ndarray


def mean_moved(n: float, reading: str, neighbourhood: str, rows: int = 10, cols: int = 10) -> float:
    """Mean number of neurons a row with this N moves, over every best-matching unit."""
    i, j = np.divmod(np.arange(rows * cols), cols)
    grid = np.stack([i, j], axis=1).astype(float)
    radius = float(neighbourhood_radius(n, reading, rows, cols))
    gaussian = neighbourhood == "gaussian"
    return float(np.mean([
        np.count_nonzero(_kernels.neighbourhood_weights(grid, b, radius, 1.0, False, gaussian))
        for b in range(rows * cols)
    ]))


def _learned(setup: ArmSetup, learning: LearningConfig) -> Snapshot:
    """The final lattice of ``learning`` on the set-up's path."""
    return SomEngine(setup.chain, setup.path, learning,
                     model=setup.model(setup.path, learning)).run()


def plain_dead_units(setup: ArmSetup, learning: LearningConfig) -> int:
    """Dead units of a plain SOM on the wrist targets: the 2D weights moved directly by eq. (4)
    (no arm, no joint angles), starting where the seed's neurons start (their wrist points),
    with the same schedule, neighbourhood and path samples as ``learning``; a dead unit wins no
    part of the path (:func:`somik.shares.path_shares`)."""
    engine = SomEngine(setup.chain, setup.path, learning, model=setup.model(setup.path, learning))
    w = engine.model.weights(engine.initial_state()).copy()
    x = engine.targets(engine.planned_samples()).match
    grid = engine.grid
    radius, alpha = Schedule(learning.schedule).tables(engine.total)
    radius = np.asarray(engine.lattice_radius(radius), dtype=float)
    euclidean, gaussian = learning.distance == "euclidean", learning.neighbourhood == "gaussian"
    for k in range(len(x)):
        bmu = int(np.argmin(np.sum((w - x[k]) ** 2, axis=1)))
        h = _kernels.neighbourhood_weights(grid, bmu, radius[k], alpha[k], euclidean, gaussian)
        w += h[:, None] * (x[k] - w)
    s = setup.path.samples(engine.eval_samples)
    match = engine.targets(s).match
    share = path_shares(w, lambda u: engine.targets(u).match, s, match, nearest_numpy(w, match))
    return int(np.count_nonzero(share == 0))


def measure_reading(
    setup: ArmSetup, reading: str, neighbourhood: str, seeds: range, big_seeds: range
) -> Reading:
    """Train the ``paper`` preset with one reading on every seed (and 30 x 30 on ``big_seeds``)."""
    base = dataclasses.replace(
        apply_preset(setup.config.learning, "paper"),
        neighbourhood_n=reading, neighbourhood=neighbourhood,
    )
    dead, within, p95 = [], [], []
    for seed in seeds:
        learning = dataclasses.replace(base, seed=seed)
        snap = _learned(setup, learning)
        way = read_out(snap, setup.chain, setup.path, ReadoutConfig(method="waypoints")).metrics
        look = read_out(snap, setup.chain, setup.path, ReadoutConfig(method="lookup")).metrics
        dead.append(100.0 * way["dead_units"] / (learning.rows * learning.cols))
        within.append(way["neurons_within_1cm_fraction"])
        p95.append(look["tip_error_p95_m"])
    big = []
    for seed in big_seeds:
        learning = dataclasses.replace(base, seed=seed, rows=30, cols=30)
        snap = _learned(setup, learning)
        way = read_out(snap, setup.chain, setup.path, ReadoutConfig(method="waypoints")).metrics
        big.append(way["neurons_within_1cm_fraction"])
    moved = tuple(mean_moved(n, reading, neighbourhood) for n in TABLE_1_N)
    return Reading(reading, neighbourhood, moved, np.array(dead), np.array(within),
                   np.array(p95), np.array(big))


def readings_markdown(rows: list[Reading]) -> str:
    """The readings table."""
    out = [
        "| N(t) read as | neurons moved by N = 20, 16, 11, 7, 3, 0 | rows all differ | "
        "dead units (%) | within 1 cm: median, seeds >= 90 % | lookup p95: median, seeds "
        "<= 10 mm | 30 x 30 within 1 cm |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = r.reading + (", Gaussian" if r.neighbourhood == "gaussian" else "")
        moved = ", ".join(f"{m:.3g}" for m in r.moved)
        differ = "yes" if len(set(r.moved)) == len(r.moved) else "no"
        n = len(r.within_1cm)
        out.append(
            f"| {name} | {moved} | {differ} | {np.median(r.dead_percent):.1f} | "
            f"{100 * np.median(r.within_1cm):.1f} %, {np.sum(r.within_1cm >= WITHIN_TARGET)}/{n} | "
            f"{1e3 * np.median(r.lookup_p95_m):.1f} mm, "
            f"{np.sum(r.lookup_p95_m <= LOOKUP_TARGET_M)}/{n} | "
            f"{100 * np.median(r.within_1cm_30x30):.1f} % |"
        )
    return "\n".join(out) + "\n"


TIMINGS: tuple[str, ...] = ("sequence", "s")


def measure_presets(setup: ArmSetup, seeds: range) -> dict[str, dict[str, np.ndarray]]:
    """Per preset (``paper``, ``unsuitable``), per-seed arrays: ``cv``, ``gap`` and, for each
    timing, ``rms_<timing>``, ``max_<timing>`` (deg), ``line_<timing>`` (tracked tip's RMS
    distance from the PTP line, m)."""
    config = setup.config
    line = np.array([config.path.start, config.path.end], dtype=float)
    out: dict[str, dict[str, np.ndarray]] = {}
    for name in ("paper", "unsuitable"):
        values: dict[str, list[float]] = {}
        for seed in seeds:
            learning = apply_preset(dataclasses.replace(config.learning, seed=seed), name)
            snap = _learned(setup, learning)
            readout = dataclasses.replace(config.readout, method="waypoints")
            traj = read_out(snap, setup.chain, setup.path, readout)
            values.setdefault("cv", []).append(traj.metrics["waypoint_spacing_cv"])
            values.setdefault("gap", []).append(traj.metrics["waypoint_max_gap_s"])
            for timing in TIMINGS:
                tracking: TrackingConfig = dataclasses.replace(
                    config.tracking, waypoint_timing=timing
                )
                m = simulate(setup.chain, traj, tracking, config.motors, p_world_line=line).metrics
                values.setdefault(f"rms_{timing}", []).append(m["rms_error_deg"])
                values.setdefault(f"max_{timing}", []).append(m["max_error_deg"])
                values.setdefault(f"line_{timing}", []).append(m["tip_line_deviation_rms_m"])
        out[name] = {k: np.array(v) for k, v in values.items()}
    return out


def presets_markdown(m: dict[str, dict[str, np.ndarray]], timing: str) -> str:
    """``paper`` against ``unsuitable`` with ``timing``: medians, and the seeds on which
    ``unsuitable``'s value is the larger."""
    p, u = m["paper"], m["unsuitable"]
    n = len(p["cv"])
    out = [
        "| waypoints readout | `paper` | `unsuitable` | seeds where `unsuitable`'s is larger |",
        "|---|---|---|---|",
    ]
    for key, label, scale, unit in (
        ("cv", "waypoint spacing CV", 1.0, ""),
        ("gap", "largest waypoint gap (of the path)", 1.0, ""),
        (f"rms_{timing}", "tracked RMS joint error", 1.0, " deg"),
        (f"max_{timing}", "tracked largest joint error", 1.0, " deg"),
        (f"line_{timing}", "tracked tip's RMS distance from the PTP line", 1e3, " mm"),
    ):
        out.append(
            f"| {label} | {scale * np.median(p[key]):.3g}{unit} | "
            f"{scale * np.median(u[key]):.3g}{unit} | {np.sum(u[key] > p[key])}/{n} |"
        )
    return "\n".join(out) + "\n"


def timing_markdown(m: dict[str, dict[str, np.ndarray]]) -> str:
    """Both presets' waypoints tracked with each timing (medians; range over the seeds)."""
    out = [
        "| preset | waypoint timing | RMS joint error (deg) | largest joint error (deg) | "
        "tracked tip's RMS distance from the line (mm) |",
        "|---|---|---|---|---|",
    ]
    for name in ("paper", "unsuitable"):
        for timing in TIMINGS:
            cells = []
            for key, scale in ((f"rms_{timing}", 1.0), (f"max_{timing}", 1.0),
                               (f"line_{timing}", 1e3)):
                v = scale * m[name][key]
                cells.append(f"{np.median(v):.3g} ({v.min():.3g}-{v.max():.3g})")
            out.append(f"| `{name}` | `{timing}` | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def run(quick: bool = False) -> dict[str, float]:
    """Measure and print the three tables; returns the headline figures."""
    setup = ArmSetup.load(SomikConfig())
    seeds = range(3 if quick else 10)
    big_seeds = range(2 if quick else 5)
    rows = [measure_reading(setup, r, nb, seeds, big_seeds) for r, nb in READINGS]
    print(f"Readings of N(t), paper preset, seeds 0-{seeds[-1]} (30 x 30: 0-{big_seeds[-1]}):")
    print(readings_markdown(rows), flush=True)
    presets = measure_presets(setup, seeds)
    print("paper against unsuitable, waypoints readout, default tracking (sequence timing):")
    print(presets_markdown(presets, "sequence"), flush=True)
    print("The waypoints tracked with each timing:")
    print(timing_markdown(presets), flush=True)
    plain = {}
    for reading in ("width", "radius"):
        base = dataclasses.replace(apply_preset(setup.config.learning, "paper"),
                                   neighbourhood_n=reading)
        plain[reading] = [plain_dead_units(setup, dataclasses.replace(base, seed=seed))
                          for seed in seeds]
        print(f"plain SOM on the wrist targets (no arm), {reading} reading: dead units "
              f"median {np.median(plain[reading]):g} (seeds: {plain[reading]})", flush=True)
    default = rows[0]
    return {
        "dead_units_percent": float(np.median(default.dead_percent)),
        "within_1cm_seeds": float(np.sum(default.within_1cm >= WITHIN_TARGET)),
        "lookup_p95_seeds": float(np.sum(default.lookup_p95_m <= LOOKUP_TARGET_M)),
        "within_1cm_30x30": float(np.median(default.within_1cm_30x30)),
        "plain_dead_units_width": float(np.median(plain["width"])),
        "plain_dead_units_radius": float(np.median(plain["radius"])),
        "unsuitable_rms_larger_seeds": float(
            np.sum(presets["unsuitable"]["rms_sequence"] > presets["paper"]["rms_sequence"])
        ),
    }
