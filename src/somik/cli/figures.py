"""``somik figures``: the paper's figures as PNGs, and the measured-metrics table in markdown.

``somik figures --out DIR`` writes Fig. 5 (learning process), Fig. 6 (calculated trajectories),
Fig. 7 (PD tracking) and the readouts' tip error (see :mod:`somik.figures`), and ``metrics.md``,
the metrics table of every preset and readout (see :mod:`somik.metrics_table`).
``somik figures --table docs/algorithm.md`` regenerates the table inside a document, between its
marker lines. The figures need matplotlib (``pip install 'somik[figures]'``); the table does not.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import tyro

from somik.cli.options import option
from somik.config import SomikConfig, check_outputs, load_config
from somik.errors import ConfigError


def figures(
    out: Annotated[Path | None, option("DIR")] = None,
    seed: Annotated[int | None, option("S")] = None,
    table: Annotated[Path | None, option("FILE.md")] = None,
    seeds: Annotated[int, tyro.conf.arg(metavar="N")] = 5,
    config: Annotated[Path | None, option("FILE.toml")] = None,
) -> int:
    """Reproduce the paper's figures from a real run, and the table of measured metrics.

    Args:
        out: Folder for the PNG figures and metrics.md (created if missing).
        seed: Seed of the run (default: the configuration's, 0). The table uses seeds seed to
            seed + seeds - 1.
        table: Markdown file whose generated metrics table (between its marker lines) is
            rewritten; a new file is created with the markers.
        seeds: Number of seeds the table takes medians over.
        config: somik TOML configuration (arm, path, lattice, readout, tracking, motors).
    """
    from somik import metrics_table

    if out is None and table is None:
        raise ConfigError("somik figures needs --out DIR (figures) or --table FILE (or both)")
    if not 1 <= seeds <= 100:
        raise ConfigError(f"--seeds must be in [1, 100], got {seeds}")
    cfg = load_config(config) if config is not None else SomikConfig()
    if seed is not None:
        cfg = dataclasses.replace(cfg, learning=dataclasses.replace(cfg.learning, seed=seed))
    check_outputs({"--table": table}, {"--config": config})
    if out is not None:
        from somik.figures import make_figures

        for name, path in make_figures(cfg, out).items():
            print(f"{name}: {path}", flush=True)
    first = cfg.learning.seed
    measured = metrics_table.measure(cfg, seeds=tuple(range(first, first + seeds)))
    text = metrics_table.markdown(measured)
    if out is not None:
        print(f"metrics: {metrics_table.update_file(Path(out) / 'metrics.md', text)}")
    if table is not None:
        print(f"metrics table: {metrics_table.update_file(table, text)}")
    return 0
