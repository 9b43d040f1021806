"""Reading a learned joint trajectory from ``traj.csv``."""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from somik.config import decode_text, read_user_file
from somik.errors import SomikError

MAX_TRAJECTORY_BYTES = 50_000_000
"""Largest traj.csv read (a 100 000-sample, 6-joint trajectory is about 20 MB)."""


@dataclass(frozen=True, eq=False)
class JointPath:
    """A joint trajectory read from ``traj.csv``: ``s (K,)`` and ``q (K, n)`` (rad)."""

    s: np.ndarray
    q: np.ndarray


def read_trajectory_csv(path: str | os.PathLike[str], chain: Any) -> JointPath:
    """Read ``traj.csv`` (as :meth:`somik.readout.Trajectory.to_csv` writes it) for ``chain``.

    The header must start with ``s`` and then name the chain's joints in order; further columns
    (``x, y, z, phi, reachable, residual_m``) are not used. Values must be finite numbers, ``s``
    non-decreasing in [0, 1], angles within the joint limits. Anything else raises a one-line
    :class:`~somik.errors.SomikError`.
    """
    p = Path(path)
    raw = read_user_file(
        p, what="trajectory", kind="a CSV file", limit=MAX_TRAJECTORY_BYTES, error=SomikError
    )
    text = decode_text(raw, f"trajectory {p}", SomikError)
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise SomikError(f"{p} is not valid CSV: {exc}") from None
    names = list(chain.joint_names)
    expected = ["s", *names]
    if not rows or [c.strip() for c in rows[0][: len(expected)]] != expected:
        got = ",".join(rows[0]) if rows else "an empty file"
        raise SomikError(
            f"{p}: the header must start with {','.join(expected)} (s, then the chain's joints "
            f"in order); got {got[:200]}"
        )
    width = len(rows[0])
    body = [r for r in rows[1:] if r]
    if not body:
        raise SomikError(f"{p}: no samples after the header; at least one row is needed")
    values = np.empty((len(body), len(expected)))
    for k, row in enumerate(body):
        if len(row) != width:
            raise SomikError(f"{p} row {k + 2}: {len(row)} values, the header has {width}")
        for c in range(len(expected)):
            try:
                values[k, c] = float(row[c])
            except ValueError:
                raise SomikError(
                    f"{p} row {k + 2}, column {expected[c]}: {row[c][:40]!r} is not a number"
                ) from None
            if not math.isfinite(values[k, c]):
                raise SomikError(
                    f"{p} row {k + 2}, column {expected[c]}: {row[c]!r} is not finite"
                )
    s, q = values[:, 0], values[:, 1:]
    if np.any(s < 0.0) or np.any(s > 1.0) or np.any(np.diff(s) < 0.0):
        raise SomikError(f"{p}: s must be non-decreasing and within [0, 1]")
    lower = np.asarray(chain.lower) - 1e-9
    upper = np.asarray(chain.upper) + 1e-9
    bad = np.argwhere((q < lower) | (q > upper))
    if len(bad):
        k, i = bad[0]
        raise SomikError(
            f"{p} row {k + 2}: {names[i]} = {q[k, i]:.6g} rad is outside its limits "
            f"[{chain.lower[i]:.6g}, {chain.upper[i]:.6g}]"
        )
    return JointPath(s=s, q=q)
