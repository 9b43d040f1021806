"""One branch along the path: which neurons the lookup and waypoint readouts take.

A lattice of a 6- or 7-joint arm holds neurons on several inverse-kinematics branches (a UR5's
elbow up and down) and in several regions of a redundant arm's null space, all close to the path
in the task space. Taking each sample's best-matching unit alone (or every neuron, sorted along
the path) then mixes them: neighbouring samples hundreds of degrees apart in joint space. Here the
choice is made for the whole path at once, by dynamic programming (Viterbi), the generalisation
of the paper's "rearranged monotonously":

- :func:`continuous_units` (lookup): each sample chooses among its :data:`CANDIDATES`
  best-matching units; the chain of choices minimises the sum over the samples of the distance
  of each chosen neuron from its sample (in the model's matching rows, m) plus
  ``weight * step``, ``step`` the largest joint change (rad) from the previous sample's choice
  and ``weight`` ``readout.continuity_m_per_rad``.
- :func:`continuous_waypoints` (waypoints): the neurons sorted along the path; the kept ones
  minimise the distances of the kept neurons from the path, ``weight * step`` between
  consecutive kept neurons and ``weight * DROP_RAD`` per neuron left out: a neuron is dropped
  when keeping it costs more than :data:`DROP_RAD` of joint motion beyond the way without it
  (one left out before the first kept neuron or after the last pays the typical step between
  neighbouring neurons too, the path's own motion that it saves).

The joint steps count linearly: every chain of choices that follows the path travels the same
joint distance, so what the weight penalises is motion beyond it (a jump to another branch and
back, a detour through the null space), not the path's own progress.

Joint steps of continuous joints (no limits) are taken modulo 2 pi (the readouts unwrap them
after). Weight 0 is the paper's readout (every best-matching unit, every neuron).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from somik.errors import stop_if_asked

CANDIDATES = 16
"""The best-matching units each lookup sample chooses among."""

DROP_RAD = math.radians(4.0)
"""The joint step (rad) whose cost equals that of leaving a waypoint out."""

WINDOW = 64
"""The most neurons in a row the waypoint readout may leave out."""

PAIRS = 1 << 19
"""Most sample-neuron distances computed at once (``should_stop`` asked between blocks)."""


def joint_steps(a: np.ndarray, b: np.ndarray, wraps: np.ndarray) -> np.ndarray:
    """Largest joint change between every row of ``a (A, n)`` and every row of ``b (B, n)``,
    rad, ``(A, B)``; joints where ``wraps (n,)`` is True are compared modulo 2 pi."""
    d = np.abs(a[:, None, :] - b[None, :, :])
    d[..., wraps] = np.abs((d[..., wraps] + math.pi) % (2.0 * math.pi) - math.pi)
    return np.max(d, axis=-1)


def nearest_rows(
    rows: np.ndarray, match: np.ndarray, count: int,
    should_stop: Callable[[], bool] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` rows of ``rows (N, d)`` nearest each row of ``match (K, d)``, nearest
    first: ``(index (K, c), squared distance (K, c))``, ``c = min(count, N)``."""
    count = min(count, len(rows))
    norms = np.sum(rows * rows, axis=1)
    index = np.empty((len(match), count), dtype=np.int64)
    dist2 = np.empty((len(match), count))
    block = max(1, PAIRS // max(len(rows), 1))
    for a in range(0, len(match), block):
        stop_if_asked(should_stop, "readout")
        m = match[a:a + block]
        d2 = np.maximum(np.sum(m * m, axis=1)[:, None] + norms[None] - 2.0 * m @ rows.T, 0.0)
        part = (np.argpartition(d2, count - 1, axis=1)[:, :count] if count < len(rows)
                else np.broadcast_to(np.arange(len(rows)), d2.shape))
        d_part = np.take_along_axis(d2, part, axis=1)
        order = np.argsort(d_part, axis=1, kind="stable")
        index[a:a + block] = np.take_along_axis(part, order, axis=1)
        dist2[a:a + block] = np.take_along_axis(d_part, order, axis=1)
    return index, dist2


def continuous_units(
    rows: np.ndarray, q: np.ndarray, match: np.ndarray, wraps: np.ndarray, weight: float,
    should_stop: Callable[[], bool] | None = None,
) -> np.ndarray:
    """The unit each sample takes, ``(K,)`` indices into ``rows``: the chain of choices among
    each sample's :data:`CANDIDATES` nearest rows (``rows (N, d)`` the neurons' matching rows,
    ``q (N, n)`` their joint vectors, ``match (K, d)`` the samples') that minimises the squared
    distances plus ``weight`` times the joint steps (see the module)."""
    index, dist2 = nearest_rows(rows, match, CANDIDATES, should_stop)
    if weight <= 0 or len(match) < 2:
        return index[:, 0]
    K, c = index.shape
    dist = np.sqrt(dist2)
    cost = dist[0].copy()
    back = np.zeros((K, c), dtype=np.int64)
    for k in range(1, K):
        if k % 1024 == 0:
            stop_if_asked(should_stop, "readout")
        step = joint_steps(q[index[k - 1]], q[index[k]], wraps)  # (c previous, c here)
        total = cost[:, None] + weight * step
        back[k] = np.argmin(total, axis=0)
        cost = total[back[k], np.arange(c)] + dist[k]
    choice = np.empty(K, dtype=np.int64)
    choice[-1] = int(np.argmin(cost))
    for k in range(K - 1, 0, -1):
        choice[k - 1] = back[k, choice[k]]
    return index[np.arange(K), choice]


def continuous_waypoints(
    q: np.ndarray, dist: np.ndarray, wraps: np.ndarray, weight: float,
    should_stop: Callable[[], bool] | None = None,
) -> np.ndarray:
    """Which of the neurons sorted along the path (``q (N, n)``, their distances from the path
    ``dist (N,)``, m) stay waypoints, ``(N,) bool``: the kept subsequence of least cost (see the
    module; at most :data:`WINDOW` neurons in a row left out)."""
    N = len(q)
    keep = np.ones(N, dtype=bool)
    if weight <= 0 or N < 3:
        return keep
    drop = weight * DROP_RAD
    # a neuron left out before the first kept one or after the last also saves its share of
    # the path's own motion, which one in the middle does not: there it costs that much more
    # (the typical step between neighbouring neurons, the median, which jumps do not move)
    d = np.abs(np.diff(q, axis=0))
    d[:, wraps] = np.abs((d[:, wraps] + math.pi) % (2.0 * math.pi) - math.pi)
    end_drop = drop + weight * float(np.median(np.max(d, axis=1)))
    # best[i]: least cost of a kept subsequence ending at neuron i (the neurons before the
    # first kept one left out)
    best = np.arange(N) * end_drop + dist
    back = np.full(N, -1, dtype=np.int64)
    for i in range(1, N):
        if i % 1024 == 0:
            stop_if_asked(should_stop, "readout")
        j = np.arange(max(0, i - WINDOW - 1), i)
        step = joint_steps(q[j], q[i][None], wraps)[:, 0]
        total = best[j] + weight * step + (i - j - 1) * drop + dist[i]
        m = int(np.argmin(total))
        if total[m] < best[i]:
            best[i], back[i] = total[m], j[m]
    end = best + (N - 1 - np.arange(N)) * end_drop
    i = int(np.argmin(end))
    keep[:] = False
    while i >= 0:
        keep[i] = True
        i = int(back[i])
    return keep


def through_units(q: np.ndarray, s: np.ndarray, units: np.ndarray) -> np.ndarray:
    """Joint angles ``(K, n)`` that pass through the chosen units in turn instead of holding
    each: ``q (K, n)`` the held angles of each sample's unit ``units (K,)`` (unwrapped along the
    path), ``s (K,)`` the samples' path parameters. Each stretch of samples with one unit is a
    knot at its middle ``s`` with that unit's angles; between knots every joint moves linearly
    in ``s``, before the first and after the last it holds. Within box joint limits when ``q``
    is (a segment between two points of a box stays in it)."""
    if len(units) < 2:
        return q.copy()
    first = np.flatnonzero(np.concatenate([[True], units[1:] != units[:-1]]))
    last = np.concatenate([first[1:], [len(units)]]) - 1
    if len(first) < 2:
        return q.copy()
    s_knot = 0.5 * (s[first] + s[last])
    q_knot = q[first]
    return np.stack([np.interp(s, s_knot, q_knot[:, j]) for j in range(q.shape[1])], axis=1)
