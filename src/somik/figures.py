"""The paper's figures, reproduced from a real run (``somik figures``; the ``figures`` extra).

Two layers. The *data* functions (:func:`learning_process`, :func:`calculated_trajectories`,
:func:`pd_tracking`, :func:`tip_errors`) run somik and return plain arrays in small frozen
dataclasses; they need numpy only, and the tests check them. The *render* functions draw one
data object into a PNG with matplotlib's object API (``matplotlib.figure.Figure`` on the Agg
canvas, matplotlib's default style, no pyplot state), imported only when a figure is drawn.
:func:`make_figures` does both for every figure.

Figures (file names in :data:`FIGURE_FILES`):

1. ``fig5_learning_process.png``: the lattice (tool tips, joined along the lattice's rows and
   columns; wrists in grey) over the path at the iterations of :data:`FIG5_ITERATIONS`, in the
   arm plane, as the paper's Fig. 5.
2. ``fig6_calculated_trajectories.png``: the joint angles of the waypoints (every neuron, sorted
   along the path, the paper's circle points) against the path parameter s, for the ``paper``
   and the ``unsuitable`` schedule side by side (a :mod:`somik.compare` comparison of the two),
   as the paper's Fig. 6. A rug under each plot
   marks every waypoint's s, so dense and sparse parts show.
3. ``fig7_pd_tracking.png``: the PD-tracked arm, reference against actual angle per joint over
   time, for the ``waypoints`` and the ``refined`` readouts, as the paper's Fig. 7.
4. ``tip_error.png``: each readout's tip distance from the path point, against s (log scale).

Every figure is deterministic for a configuration (its ``learning.seed``); the PNGs carry no
date or version metadata, so the same seed on the same installation gives the same bytes.
Angles are drawn in degrees (a human reads them); every array here is in radians.
"""

from __future__ import annotations

import dataclasses
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from somik.arms import ArmSetup
from somik.compare import Comparison, Second
from somik.config import READOUT_METHODS, SomikConfig, check_path_name, write_output
from somik.errors import SomikError
from somik.experiment import Experiment
from somik.models import ArmModel
from somik.readout import Trajectory, read_out
from somik.schedule import apply_preset
from somik.som import Snapshot, SomEngine
from somik.tracking import TrackingResult, simulate

FIG5_ITERATIONS: tuple[int, ...] = (0, 100, 500, 1_000, 2_000, 5_000, 10_000, 20_000)
"""The learning iterations the paper's Fig. 5 shows (the ends of Table 1's phases, and 0)."""

FIGURE_FILES: dict[str, str] = {
    "learning_process": "fig5_learning_process.png",
    "calculated_trajectories": "fig6_calculated_trajectories.png",
    "pd_tracking": "fig7_pd_tracking.png",
    "tip_error": "tip_error.png",
}
"""Figure name -> PNG file name written by :func:`make_figures`."""

DPI = 100
"""Resolution of the PNGs, dots per inch (figure sizes are given in inches)."""


# --------------------------------------------------------------------------------------------
# The run the figures are made from


def _model(setup: ArmSetup) -> ArmModel:
    """The arm model the configuration learns its path with."""
    return setup.model(setup.path, setup.config.learning)


def plane_coordinates(setup: ArmSetup, snapshot: Snapshot) -> tuple[np.ndarray, np.ndarray]:
    """Tool tips and wrists of a snapshot in the drawing plane: ``((rows, cols, 2),) * 2``.

    The model's :meth:`~somik.models.base.ArmModel.drawing_plane`: for a model with an arm
    plane (the paper's arm type) the arm plane (r, z) of each neuron, eq. (8); for the paper's
    path, in the x-z plane, r is x. For any other the world (x, z).
    """
    rows, cols, n = snapshot.q.shape
    tip, wrist = _model(setup).drawing_plane().lattice_points(
        snapshot.q.reshape(-1, n), snapshot.p_tip.reshape(-1, 3),
        snapshot.p_wrist.reshape(-1, 3))
    return tip.reshape(rows, cols, 2), wrist.reshape(rows, cols, 2)


def path_plane(setup: ArmSetup, samples: int = 200) -> np.ndarray:
    """The path in the drawing plane (see :func:`plane_coordinates`): ``(samples, 2)``."""
    return _model(setup).drawing_plane().path_points(setup.path, setup.path.samples(samples))


# --------------------------------------------------------------------------------------------
# Data of each figure


@dataclass(frozen=True, eq=False)
class LearningProcess:
    """Fig. 5: the lattice at chosen iterations.

    Attributes:
        iterations: (F,) the iterations shown.
        tip: (F, rows, cols, 2) tool tips in the drawing plane, m.
        wrist: (F, rows, cols, 2) wrists in the drawing plane, m.
        radius, alpha: (F,) schedule values of the last iteration done.
        quantisation_error: (F,) m, the SOM's own metric at each iteration.
        path: (K, 2) the path in the drawing plane, m.
        labels: axis labels (horizontal, vertical).
    """

    iterations: np.ndarray
    tip: np.ndarray
    wrist: np.ndarray
    radius: np.ndarray
    alpha: np.ndarray
    quantisation_error: np.ndarray
    path: np.ndarray
    labels: tuple[str, str]


def learning_process(
    setup: ArmSetup, iterations: tuple[int, ...] = FIG5_ITERATIONS
) -> LearningProcess:
    """Learn with ``setup.config.learning`` and keep the lattice at each of ``iterations``
    (increasing, at most the run's length)."""
    learning = setup.config.learning
    its = [int(i) for i in iterations]
    if not its or its != sorted(set(its)) or its[0] < 0 or its[-1] > learning.iterations:
        raise SomikError(
            f"figure iterations must increase within [0, {learning.iterations}] (the run's "
            f"length, learning.iterations), got {tuple(iterations)}"
        )
    engine = SomEngine(setup.chain, setup.path, learning, model=_model(setup))
    tips, wrists, radius, alpha, qe = [], [], [], [], []
    for it in its:
        snap = engine.step(it - engine.iteration)
        tip, wrist = plane_coordinates(setup, snap)
        tips.append(tip)
        wrists.append(wrist)
        radius.append(snap.radius)
        alpha.append(snap.alpha)
        qe.append(snap.quantisation_error)
    return LearningProcess(
        iterations=np.array(its),
        tip=np.array(tips),
        wrist=np.array(wrists),
        radius=np.array(radius),
        alpha=np.array(alpha),
        quantisation_error=np.array(qe),
        path=path_plane(setup),
        labels=_model(setup).drawing_plane().labels,
    )


def trained(setup: ArmSetup) -> Snapshot:
    """The final lattice of the configuration's learning."""
    learning = setup.config.learning
    model = setup.model(setup.path, learning)
    return SomEngine(setup.chain, setup.path, learning, model=model).run()


@dataclass(frozen=True, eq=False)
class CalculatedTrajectories:
    """Fig. 6: the waypoints readout of each schedule preset.

    Attributes:
        presets: the schedule presets shown, in order.
        joint_names: (n,) the joints (columns of each ``q``).
        s: per preset, (K_p,) the waypoints' path parameters (sorted).
        q: per preset, (K_p, n) the waypoints' joint angles, rad.
        residual_m: per preset, (K_p,) each waypoint's tip distance from its path point, m
            (large for dead units that never learned and stay where they started).
        spacing_cv: per preset, coefficient of variation of the spacing in s (readout metric
            ``waypoint_spacing_cv``: 0 for evenly spaced waypoints).
        max_gap_s: per preset, the largest gap in s (``waypoint_max_gap_s``).
    """

    presets: tuple[str, ...]
    joint_names: tuple[str, ...]
    s: tuple[np.ndarray, ...]
    q: tuple[np.ndarray, ...]
    residual_m: tuple[np.ndarray, ...]
    spacing_cv: tuple[float, ...]
    max_gap_s: tuple[float, ...]


def calculated_trajectories(
    setup: ArmSetup, presets: tuple[str, str] = ("paper", "unsuitable")
) -> CalculatedTrajectories:
    """Train the two presets from the configuration's seed, a comparison
    (:class:`somik.compare.Comparison`), and read each lattice out as waypoints (the paper's
    sorted neurons)."""
    config = setup.config
    first = Experiment(setup)
    first.use_config(dataclasses.replace(
        config, learning=apply_preset(config.learning, presets[0]),
        readout=dataclasses.replace(config.readout, method="waypoints")))
    comparison = Comparison(first, Second(presets[1], presets[1]))
    comparison.run()
    trajs = [exp.trajectory for exp in comparison.experiments]
    return CalculatedTrajectories(
        presets=tuple(presets),
        joint_names=setup.chain.joint_names,
        s=tuple(t.s for t in trajs),
        q=tuple(t.q for t in trajs),
        residual_m=tuple(t.residual_m for t in trajs),
        spacing_cv=tuple(t.metrics["waypoint_spacing_cv"] for t in trajs),
        max_gap_s=tuple(t.metrics["waypoint_max_gap_s"] for t in trajs),
    )


def readouts(
    setup: ArmSetup, snapshot: Snapshot, methods: tuple[str, ...] = READOUT_METHODS
) -> dict[str, Trajectory]:
    """Read one lattice out by each of ``methods`` (other readout settings from the config)."""
    return {
        m: read_out(snapshot, setup.chain, setup.path,
                    dataclasses.replace(setup.config.readout, method=m))
        for m in methods
    }


@dataclass(frozen=True, eq=False)
class PdTracking:
    """Fig. 7: the PD-tracked arm for each readout.

    Attributes:
        methods: the readouts shown, in order.
        joint_names: (n,) the joints.
        t: per method, (T,) time, s.
        q_ref, q: per method, (T, n) reference and actual angles, rad.
        metrics: per method, the tracking metrics (:mod:`somik.tracking`).
        waypoint_timing: how the reference reached each sample (``tracking.waypoint_timing``).
    """

    methods: tuple[str, ...]
    joint_names: tuple[str, ...]
    t: tuple[np.ndarray, ...]
    q_ref: tuple[np.ndarray, ...]
    q: tuple[np.ndarray, ...]
    metrics: tuple[dict[str, float], ...]
    waypoint_timing: str = "sequence"


def pd_tracking(
    setup: ArmSetup, trajectories: dict[str, Trajectory],
    methods: tuple[str, ...] = ("waypoints", "refined"),
) -> PdTracking:
    """Simulate the PD-tracked arm on each of ``methods``' trajectories."""
    cfg = setup.config
    line = np.array([cfg.path.start, cfg.path.end], dtype=float)
    results: list[TrackingResult] = [
        simulate(setup.chain, trajectories[m], cfg.tracking, cfg.motors, p_world_line=line)
        for m in methods
    ]
    return PdTracking(
        methods=tuple(methods),
        joint_names=setup.chain.joint_names,
        t=tuple(r.t for r in results),
        q_ref=tuple(r.q_ref for r in results),
        q=tuple(r.q for r in results),
        metrics=tuple(dict(r.metrics) for r in results),
        waypoint_timing=cfg.tracking.waypoint_timing,
    )


@dataclass(frozen=True, eq=False)
class TipErrors:
    """The readouts' tip error along the path.

    Attributes:
        methods: the readouts shown, in order.
        s: per method, (K,) path parameter of each sample.
        residual_m: per method, (K,) tip distance from the path point, m.
        reachable: per method, (K,) bool.
    """

    methods: tuple[str, ...]
    s: tuple[np.ndarray, ...]
    residual_m: tuple[np.ndarray, ...]
    reachable: tuple[np.ndarray, ...]


def tip_errors(trajectories: dict[str, Trajectory]) -> TipErrors:
    """The tip error of each trajectory, in the dict's order."""
    methods = tuple(trajectories)
    return TipErrors(
        methods=methods,
        s=tuple(trajectories[m].s for m in methods),
        residual_m=tuple(trajectories[m].residual_m for m in methods),
        reachable=tuple(trajectories[m].reachable for m in methods),
    )


# --------------------------------------------------------------------------------------------
# Rendering


def _matplotlib() -> tuple[Any, Any]:
    """``(matplotlib, Figure)``, or a one-line SomikError if matplotlib is not installed."""
    try:
        import matplotlib
        import matplotlib.style
        from matplotlib.figure import Figure
    except ImportError:
        raise SomikError(
            "figures need matplotlib, which is not installed: pip install 'somik[figures]'"
        ) from None
    return matplotlib, Figure


def _save(fig: Any, path: Path) -> Path:
    png = io.BytesIO()
    # no Software/date metadata: the same data gives the same bytes
    fig.savefig(png, format="png", dpi=DPI, metadata={"Software": None})
    return write_output(path, png.getvalue(), what="figure")


def matplotlib_figure() -> tuple[Any, Any]:
    """``(matplotlib, Figure)`` for a renderer outside this module (one-line SomikError if
    matplotlib is missing); :func:`save_figure` writes what it draws as these figures are."""
    return _matplotlib()


def save_figure(fig: Any, path: Path) -> Path:
    """Write ``fig`` to ``path`` as a PNG the way every figure here is written."""
    return _save(fig, path)


def _limits(points: np.ndarray, margin: float = 0.05) -> tuple[tuple[float, float], ...]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = margin * float(np.max(hi - lo))
    return tuple((float(a - pad), float(b + pad)) for a, b in zip(lo, hi, strict=True))


def _lattice_segments(grid: np.ndarray) -> np.ndarray:
    """Line segments joining lattice neighbours along rows and columns:
    ``(rows, cols, 2) -> (E, 2, 2)``."""
    along_cols = np.stack([grid[:, :-1], grid[:, 1:]], axis=2).reshape(-1, 2, 2)
    along_rows = np.stack([grid[:-1, :], grid[1:, :]], axis=2).reshape(-1, 2, 2)
    return np.concatenate([along_cols, along_rows])


def render_learning_process(data: LearningProcess, path: Path) -> Path:
    """Draw Fig. 5 (one panel per iteration, shared axes) into ``path``."""
    matplotlib, Figure = _matplotlib()
    from matplotlib.collections import LineCollection

    F = len(data.iterations)
    cols = min(4, F)
    rows = -(-F // cols)
    with matplotlib.style.context("default"):
        fig = Figure(figsize=(3.2 * cols, 3.3 * rows + 0.6), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False)
        # common limits for the learning panels; the random initial lattice (iteration 0)
        # spreads over the whole workspace and gets its own
        later = slice(1, None) if F > 1 and data.iterations[0] == 0 else slice(None)
        common = _limits(np.concatenate(
            [data.tip[later].reshape(-1, 2), data.wrist[later].reshape(-1, 2), data.path]))
        for k, ax in enumerate(axes.flat):
            if k >= F:
                ax.set_visible(False)
                continue
            ax.add_collection(LineCollection(
                _lattice_segments(data.wrist[k]), colors="0.75", linewidths=0.5))
            ax.add_collection(LineCollection(
                _lattice_segments(data.tip[k]), colors="tab:blue", linewidths=0.7))
            ax.plot(data.tip[k, ..., 0].ravel(), data.tip[k, ..., 1].ravel(), ".",
                    color="tab:blue", markersize=2.5)
            ax.plot(data.path[:, 0], data.path[:, 1], color="k", linewidth=1.5)
            ax.plot(*data.path[0], "o", color="tab:green", markersize=4)
            ax.plot(*data.path[-1], "s", color="tab:red", markersize=4)
            ax.set_title(
                f"t = {data.iterations[k]:,}   N = {data.radius[k]:g}, "
                f"\u03b1 = {data.alpha[k]:g}\nquantisation error "
                f"{1000 * data.quantisation_error[k]:.1f} mm",
                fontsize=8,
            )
            xlim, ylim = common
            if k == 0 and later.start == 1:
                xlim, ylim = _limits(np.concatenate(
                    [data.tip[0].reshape(-1, 2), data.wrist[0].reshape(-1, 2), data.path]))
            ax.set_xlim(*xlim)
            ax.set_ylim(*ylim)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            ax.set_xlabel(data.labels[0], fontsize=7)
            ax.set_ylabel(data.labels[1], fontsize=7)
        fig.suptitle(
            "Learning process (paper Fig. 5): lattice of tool tips (blue) and wrists (grey) "
            "over the PTP path (black, start o, end \u25a1)", fontsize=10,
        )
        return _save(fig, path)


def _rug(ax: Any, s: np.ndarray) -> None:
    ax.plot(s, np.zeros_like(s), "|", color="k", markersize=8,
            transform=ax.get_xaxis_transform(), clip_on=False)


def render_calculated_trajectories(
    data: CalculatedTrajectories, path: Path, far_m: float = 0.01
) -> Path:
    """Draw Fig. 6 (one panel per preset, shared axes) into ``path``; waypoints whose tip is
    more than ``far_m`` from the path are drawn filled (they are not on the path at all)."""
    matplotlib, Figure = _matplotlib()
    P = len(data.presets)
    with matplotlib.style.context("default"):
        fig = Figure(figsize=(5.5 * P, 4.2), layout="constrained")
        axes = fig.subplots(1, P, sharey=True, squeeze=False)[0]
        for k, ax in enumerate(axes):
            far = data.residual_m[k] > far_m
            for j, name in enumerate(data.joint_names):
                (line,) = ax.plot(data.s[k], np.degrees(data.q[k][:, j]), "o-", markersize=3.5,
                                  markerfacecolor="none", linewidth=0.8, label=name)
                ax.plot(data.s[k][far], np.degrees(data.q[k][far, j]), "o", markersize=3.5,
                        color=line.get_color())
            _rug(ax, data.s[k])
            ax.set_title(
                f"schedule '{data.presets[k]}': {len(data.s[k])} waypoints, "
                f"{int(np.count_nonzero(far))} filled = tip > {1000 * far_m:g} mm off the "
                "path\n"
                f"spacing CV {data.spacing_cv[k]:.2f}, largest gap in s "
                f"{data.max_gap_s[k]:.3f}", fontsize=9,
            )
            ax.set_xlabel("path parameter s (fraction of the path length, 1)")
            ax.set_xlim(-0.02, 1.02)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("joint angle (deg)")
        axes[0].legend(fontsize=8, loc="best")
        fig.suptitle(
            "Calculated trajectories (paper Fig. 6): waypoints (every neuron, sorted along "
            "the path); ticks on the axis mark each waypoint's s", fontsize=10,
        )
        return _save(fig, path)


def render_pd_tracking(data: PdTracking, path: Path, min_span_deg: float = 10.0) -> Path:
    """Draw Fig. 7 (rows: joints; columns: readouts) into ``path``; each panel spans at least
    ``min_span_deg`` (a joint that stays still, the waist on the paper's path, reads flat)."""
    matplotlib, Figure = _matplotlib()
    n, M = len(data.joint_names), len(data.methods)
    with matplotlib.style.context("default"):
        fig = Figure(figsize=(5.5 * M, 1.9 * n + 0.8), layout="constrained")
        axes = fig.subplots(n, M, sharex=True, squeeze=False)
        for k in range(M):
            rms = data.metrics[k].get("rms_error_deg", float("nan"))
            axes[0, k].set_title(
                f"readout '{data.methods[k]}': RMS joint error {rms:.2f} deg", fontsize=9
            )
            for j, name in enumerate(data.joint_names):
                ax = axes[j, k]
                ax.plot(data.t[k], np.degrees(data.q_ref[k][:, j]), "--", color="0.4",
                        linewidth=1.0, label="reference")
                ax.plot(data.t[k], np.degrees(data.q[k][:, j]), color="tab:red",
                        linewidth=1.0, label="actual")
                lo, hi = ax.get_ylim()
                if hi - lo < min_span_deg:
                    mid = 0.5 * (lo + hi)
                    ax.set_ylim(mid - 0.5 * min_span_deg, mid + 0.5 * min_span_deg)
                ax.ticklabel_format(axis="y", useOffset=False, style="plain")
                ax.set_ylabel(f"{name} (deg)", fontsize=8)
                ax.tick_params(labelsize=7)
                ax.grid(alpha=0.3)
            axes[-1, k].set_xlabel("time (s)")
        axes[0, 0].legend(fontsize=7, loc="best")
        played = ("one waypoint per equal time step, as the paper"
                  if data.waypoint_timing == "sequence" else "each waypoint at its s")
        fig.suptitle("PD tracking (paper Fig. 7): reference (dashed) and actual (solid) joint "
                     f"angles; waypoints played {played}", fontsize=10)
        return _save(fig, path)


def render_tip_error(data: TipErrors, path: Path, floor_m: float = 1e-9) -> Path:
    """Draw each readout's tip error against s (log scale) into ``path``; errors below
    ``floor_m`` (the refined readout's, at round-off) are drawn at it."""
    matplotlib, Figure = _matplotlib()
    with matplotlib.style.context("default"):
        fig = Figure(figsize=(7.5, 4.2), layout="constrained")
        ax = fig.subplots()
        for k, method in enumerate(data.methods):
            err = np.maximum(data.residual_m[k], floor_m)
            (line,) = ax.plot(data.s[k], err, ".-", markersize=3, linewidth=0.8, label=method)
            out = ~data.reachable[k]
            if np.any(out):
                ax.plot(data.s[k][out], err[out], "x", color=line.get_color(), markersize=6)
        ax.set_yscale("log")
        ax.set_xlabel("path parameter s (fraction of the path length, 1)")
        ax.set_ylabel(f"tip distance from the path point (m), floor {floor_m:g}")
        ax.set_title("Tip error of each readout along the path (x: point out of reach)",
                     fontsize=10)
        ax.set_xlim(-0.02, 1.02)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="center right")
        return _save(fig, path)


# --------------------------------------------------------------------------------------------
# All of them


def make_figures(config: SomikConfig, out_dir: str | Path) -> dict[str, Path]:
    """Run somik with ``config`` and write every figure of :data:`FIGURE_FILES` to ``out_dir``.

    The learning process uses ``config.learning`` (Table 1 and 2x10^4 iterations by default) and
    shows the iterations of :data:`FIG5_ITERATIONS` up to its length; Fig. 6 trains the
    ``paper`` and ``unsuitable`` presets; Fig. 7 and the tip errors read out the lattice of
    ``config.learning``. Returns figure name -> file written.
    """
    _matplotlib()  # fail before any computation if matplotlib is missing
    out = check_path_name(out_dir, "--out", SomikError)
    if out.exists() and not out.is_dir():
        raise SomikError(f"--out must be a directory, {out} is a file")
    setup = ArmSetup.load(config)
    total = config.learning.iterations
    shown = (*(i for i in FIG5_ITERATIONS if i < total), total)
    written = {
        "learning_process": render_learning_process(
            learning_process(setup, shown), out / FIGURE_FILES["learning_process"]),
        "calculated_trajectories": render_calculated_trajectories(
            calculated_trajectories(setup), out / FIGURE_FILES["calculated_trajectories"]),
    }
    trajectories = readouts(setup, trained(setup))
    written["pd_tracking"] = render_pd_tracking(
        pd_tracking(setup, trajectories), out / FIGURE_FILES["pd_tracking"])
    written["tip_error"] = render_tip_error(
        tip_errors(trajectories), out / FIGURE_FILES["tip_error"])
    return written
