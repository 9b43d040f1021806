"""The Pareto front as a PNG (``somik tune --plot FILE.png``): every pair of the objective's
counts, one panel each, with matplotlib (the ``figures`` extra, imported only to draw) in the
style of ``somik figures``."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

from .family import COUNTS
from .report import counted
from .search import Front, Point

COLORS = {"trial": "#b0b0b0", "pruned": "#e0e0e0", "front": "#1f77b4", "table1": "#d62728",
          "picked": "#2ca02c"}
"""Marker colours: trials judged on every seed, pruned ones (their means so far), the front,
Table 1 and the picked point."""


def render_front(front: Front, path: Path, picked: Point | None = None) -> Path:
    """Draw ``front`` (the counts' means over the search's seeds; pruned trials at their means
    so far, faint, those far off outside the axes) to ``path``; Table 1 a red star, the
    winner (confirmed on fresh seeds) a green ring."""
    from somik.figures import matplotlib_figure, save_figure

    matplotlib, Figure = matplotlib_figure()
    counts = front.counts
    pairs = list(itertools.combinations(counts, 2)) or [(counts[0], counts[0])]
    cols = min(3, len(pairs))
    rows = math.ceil(len(pairs) / cols)
    with matplotlib.style.context("default"):
        fig = Figure(figsize=(4.2 * cols, 3.6 * rows), layout="constrained")
        on_front = {p.number for p in front.front}
        groups = {
            "pruned": [p for p in front.points if p.pruned is not None],
            "trial": [p for p in front.completed if p.number not in on_front],
            "front": list(front.front),
        }
        for k, (x, y) in enumerate(pairs):
            ax = fig.add_subplot(rows, cols, k + 1)
            for name, points in groups.items():
                if points:
                    ax.scatter([p.means[x] for p in points], [p.means[y] for p in points],
                               s=14 if name != "front" else 24, color=COLORS[name],
                               label={"pruned": "pruned early", "trial": "judged on every seed",
                                      "front": "Pareto front"}[name], zorder=2)
            ref = front.reference.means
            ax.scatter([ref[x]], [ref[y]], marker="*", s=160, color=COLORS["table1"],
                       label="Table 1", zorder=4)
            if picked is not None:
                ax.scatter([picked.means[x]], [picked.means[y]], s=110, facecolors="none",
                           edgecolors=COLORS["picked"], linewidths=2, label="winner", zorder=5)
            judged = [*groups["trial"], *groups["front"], front.reference]
            for axis, name in ((ax.set_xlim, x), (ax.set_ylim, y)):  # pruned far off: clipped
                lo, hi = (f([p.means[name] for p in judged]) for f in (min, max))
                pad = 0.15 * (hi - lo) or 0.05 * abs(hi) or 0.05
                axis(lo - pad, hi + pad)
            ax.set_xlabel(COUNTS[x].short)
            ax.set_ylabel(COUNTS[y].short)
            ax.grid(True, alpha=0.3)
            if k == 0:
                ax.legend(fontsize="small")
        fig.suptitle(f"somik tune: {counted(len(front.completed), 'trial')} judged on "
                     f"{counted(len(front.reference.per_seed), 'seed')}, "
                     f"{len(groups['pruned'])} pruned; means over the seeds")
        return save_figure(fig, path)
