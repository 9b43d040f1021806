"""Each neuron's share of the path: the part of the path parameter s on which it is the BMU.

The path between two neighbouring evaluation samples (what competes in eq. (9), at evenly
spaced s) is split where its BMU changes: a stretch whose two samples have different BMUs is
cut in :data:`SUBDIVIDE` straight pieces first (so 40 points per neuron there), then each
piece whose ends differ is split at its crossings. On a straight piece the BMU changes only
where it crosses the boundary of a neuron's Voronoi cell, and a cell is convex, so a neuron
wins one interval of it or none. A piece whose two ends have the same BMU is that neuron's
whole; on one whose ends have BMUs A and B, the point of the piece where A and B are equally
near (their squared distances' difference is linear along it) is asked for its BMU: if it is A
or B (or no nearer), A wins up to there and B after it; else that third neuron C wins there,
and the two halves are split the same way, (A, C) and (C, B). Each split finds a neuron the
piece had not shown, so the splitting ends, and the shares of the pieces are exact to rounding
however thin a neuron's sliver is: the path's own where it is straight in the matching
coordinates (the point model's tool point on a PTP line), within the pieces' sag where it
bends (the planar model's wrist point as the principal axis turns).

A *dead unit* is a neuron with no share: the count no longer depends on how many samples
measure it (counted by the samples' own BMUs, a clump of neurons each winning a sliver between
two samples counted as dead).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from somik._metrics_kernels import ROUNDS, SUBDIVIDE


def nearest_numpy(points: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """The nearest of ``points (N, d)`` to each of ``queries (P, d)``, the first of equal
    distances (a scan's): ``(P,)`` indices."""
    d = np.zeros((len(queries), len(points)))
    for k in range(points.shape[1]):
        e = queries[:, k, None] - points[None, :, k]
        d += e * e
    d[~(d < np.inf)] = np.inf
    return d.argmin(axis=1)


def _near_a_loser(
    weights: np.ndarray, ends: np.ndarray, a: np.ndarray, b: np.ndarray,
    nearest: Callable[[np.ndarray, np.ndarray], np.ndarray],
) -> np.ndarray:
    """Which stretches from ``ends[0]`` to ``ends[1]`` (BMUs a, b) have a neuron that wins no
    sample within ``2 (L + max(d_a, d_b))`` of their middle (L the chord's length, d the ends'
    distances to their BMUs): a neuron winning any point of the chord is within
    ``L + max(d_a, d_b)`` of it, twice that leaves room for the path's bend."""
    won = np.zeros(len(weights), dtype=bool)
    won[a], won[b] = True, True
    losers = np.flatnonzero(~won)
    if not len(losers):
        return np.zeros(len(a), dtype=bool)
    middle = 0.5 * (ends[0] + ends[1])
    reach = 2.0 * (np.linalg.norm(ends[1] - ends[0], axis=1) + np.maximum(
        np.linalg.norm(ends[0] - weights[a], axis=1),
        np.linalg.norm(ends[1] - weights[b], axis=1)))  # fmt: skip
    candidate = losers[nearest(weights[losers], middle)]
    return np.linalg.norm(weights[candidate] - middle, axis=1) <= reach


def path_shares(
    weights: np.ndarray,
    curve: Callable[[np.ndarray], np.ndarray],
    s: np.ndarray,
    match: np.ndarray,
    bmus: np.ndarray,
    nearest: Callable[[np.ndarray, np.ndarray], np.ndarray] = nearest_numpy,
) -> np.ndarray:
    """The share of the path parameter each neuron wins, ``(N,)`` summing to ``s[-1] - s[0]``.

    Args:
        weights: (N, d) the neurons' matching coordinates.
        curve: ``s (P,) -> (P, d)`` the path's matching coordinates (what competes in eq. (9)).
        s: (K,) the evaluation samples' path parameters, increasing.
        match: (K, d) their matching coordinates (``curve(s)``).
        bmus: (K,) each sample's BMU (the first of equal distances).
        nearest: ``(points, queries) -> (P,)`` BMUs of more points (a scan's ties).
    """
    N, d = weights.shape
    share = np.zeros(N)
    if len(s) < 2:
        return share
    ds = np.diff(s)
    same = bmus[:-1] == bmus[1:]
    np.add.at(share, bmus[:-1][same], ds[same])
    seg = np.flatnonzero(~same)
    if not len(seg):
        return share
    ends = np.stack([match[seg], match[seg + 1]])
    # a stretch whose ends differ is cut in SUBDIVIDE pieces first where a neuron that wins
    # no sample lies near it (where the path bends, such a neuron can win a sliver beside the
    # crossing of the two ends' neurons, not at it): within twice the reach of a winner
    # anywhere on the chord, its length plus the farther end's distance to its BMU
    pieces = np.where(_near_a_loser(weights, ends, bmus[seg], bmus[seg + 1], nearest),
                      SUBDIVIDE, 1)  # fmt: skip
    first = np.concatenate([[0], np.cumsum(pieces)])
    owner = np.repeat(np.arange(len(seg)), pieces)
    f = (np.arange(first[-1]) - first[owner]) / pieces[owner]
    s0 = s[seg][owner] + f * ds[seg][owner]
    s1 = np.where(f + 1.0 / pieces[owner] < 1.0 - 1e-12, s0 + ds[seg][owner] / pieces[owner],
                  s[seg + 1][owner])  # fmt: skip
    starts = first[:-1]
    inner = np.ones(first[-1], dtype=bool)
    inner[starts] = False
    x0 = np.empty((first[-1], d))
    x0[starts] = ends[0]
    a = np.empty(first[-1], dtype=np.int64)
    a[starts] = bmus[seg]
    if inner.any():
        x0[inner] = curve(s0[inner])
        a[inner] = nearest(weights, x0[inner])
    x1 = np.empty_like(x0)
    b = np.empty_like(a)
    x1[:-1], b[:-1] = x0[1:], a[1:]
    last = first[1:] - 1
    x1[last], b[last] = ends[1], bmus[seg + 1]
    one = a == b
    np.add.at(share, a[one], s1[one] - s0[one])
    # pieces still to split (straight from x0 at s0 to x1 at s1): A the BMU at s0, B at s1
    s0, s1, x0, x1, a, b = s0[~one], s1[~one], x0[~one], x1[~one], a[~one], b[~one]
    for rounds in range(ROUNDS + 1):
        if not len(a):
            break
        wa, wb = weights[a], weights[b]
        # |x0 + t v - wa|^2 - |x0 + t v - wb|^2 = f0 + t f1 goes from <= 0 to >= 0
        v = x1 - x0
        f0 = np.sum((x0 - wa) ** 2, axis=1) - np.sum((x0 - wb) ** 2, axis=1)
        f1 = 2.0 * np.sum(v * (wb - wa), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.clip(np.nan_to_num(np.where(f1 != 0.0, -f0 / f1, 0.5), nan=0.5), 0.0, 1.0)
        x = x0 + t[:, None] * v
        sc = s0 + t * (s1 - s0)
        c = nearest(weights, x)
        da = np.sum((x - wa) ** 2, axis=1)
        dc = np.sum((x - weights[c]) ** 2, axis=1)
        new = (c != a) & (c != b) & (dc < da * (1.0 - 1e-12)) & (rounds < ROUNDS)
        done = ~new
        np.add.at(share, a[done], sc[done] - s0[done])
        np.add.at(share, b[done], s1[done] - sc[done])
        s0, s1 = np.concatenate([s0[new], sc[new]]), np.concatenate([sc[new], s1[new]])
        x0, x1 = np.concatenate([x0[new], x[new]]), np.concatenate([x[new], x1[new]])
        a, b = np.concatenate([a[new], c[new]]), np.concatenate([c[new], b[new]])
    return share
