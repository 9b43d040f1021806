"""The lattice metrics and the path's shares of one history row, JIT-compiled by numba.

The same numbers as :func:`somik._kernels.lattice_metrics_part_numpy` (to the bit) and
:func:`somik.shares.path_shares` (the same pieces, splits and sums in the same order, so to the
bit where both find the same best-matching units, as every test run does), for lattices whose
neurons are all finite (:mod:`somik.som` measures any other in numpy).

Where the time goes. The evaluation samples lie along the path, in its order, so consecutive
samples are near one another: the best-matching units (BMUs) are found for blocks of
consecutive samples at once (:func:`_top_two`). A block's candidates are the neurons that can
be first or second for any of its samples: with ``c`` the block's middle sample, ``R`` the
farthest of its samples from ``c`` and ``e_j`` each neuron's distance to ``c``, a neuron is the
first or second of some sample only if ``e_j <= e_(2) + 2 R`` (``e_(2)`` the second least:
the triangle inequality both ways). A block is cut in :data:`_FAN` smaller ones, each keeping
only its share of its parent's candidates, down to blocks of at most :data:`_LEAF` samples whose
candidates are scanned in index order, exactly as a scan of every neuron would (the first of
equal distances the BMU, the first of the others the second). So each sample compares a few
neurons, whatever the lattice's size, and nothing is sorted or built per row.

The kernels are pure arithmetic on the arrays they are handed; each gives its Python twin's
numbers to the bit (:mod:`somik._twin`).

Compile time (a fresh install, or a first large lattice, compiles them). numba compiles a
helper's callees again into the machine code of each function that calls it, compiles a
function again for each new set of argument types (a literal such as a constant 0 is a type
of its own) and each of ``np.empty``, ``np.zeros``, ``np.ones`` and ``np.full`` for each
array type it makes. So only :func:`_nearest` calls :func:`_top_two` (the largest helper),
no helper is passed a constant where it is elsewhere passed a variable, and every array is
made by ``np.empty`` of four types.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from somik._jit import kernel

_LEAF = 8
"""Most samples in a block whose candidates are scanned for each sample."""

_FAN = 8
"""Blocks a block of samples is cut into."""

_SLACK = 1e-9
"""Relative margin of the candidates' test (rounding of the distances it compares)."""

SUBDIVIDE = 10
"""Pieces a stretch of the path between two samples with different BMUs is cut into before
its crossings are found, where a neuron that wins no sample lies near it (4 samples per
neuron: 40 there); :func:`somik.shares.path_shares` and :func:`path_shares` both."""

ROUNDS = 64
"""Most rounds of splitting a piece (each finds a new neuron in it; a lattice needs a
handful): past them a piece is split at its crossing."""


def _helper(function: Callable[..., Any]) -> Any:
    """``numba.njit`` for a helper only compiled kernels call (no Python wrappers)."""
    return kernel(no_cpython_wrapper=True, no_cfunc_wrapper=True)(function)


@_helper
def squared_distance(a: np.ndarray, i: int, b: np.ndarray, j: int) -> float:
    """Squared distance of row i of ``a`` and row j of ``b``, summed coordinate by coordinate."""
    dist = 0.0
    for k in range(a.shape[1]):
        e = a[i, k] - b[j, k]
        dist += e * e
    return dist


@_helper
def _scan(
    points: np.ndarray, queries: np.ndarray, t: int, pool: np.ndarray, off: int, n: int,
    b1: np.ndarray, b2: np.ndarray, d3: np.ndarray,
) -> None:
    """The first and second of the candidates ``pool[off:off + n]`` (ascending indices) to
    query t, as a scan of them in order finds them (-1 where none is finite), and the third
    least squared distance (inf where there is none)."""
    e1 = np.inf
    e2 = np.inf
    e3 = np.inf
    i1 = -1
    i2 = -1
    for m in range(n):
        j = pool[off + m]
        dist = squared_distance(queries, t, points, j)
        if dist < e1:
            e3 = e2
            e2, i2 = e1, i1
            e1, i1 = dist, j
        elif dist < e2:
            e3 = e2
            e2, i2 = dist, j
        elif dist < e3:
            e3 = dist
    b1[t] = i1
    b2[t] = i2
    d3[t] = e3


@_helper
def _top_two(points: np.ndarray, queries: np.ndarray, start: int, stop: int, b1: np.ndarray,
             b2: np.ndarray, d3: np.ndarray) -> None:
    """The first and second nearest of ``points (N, d)`` to ``queries[start:stop]`` into
    ``b1, b2`` (of ``(len(queries),)``), equal distances going to the lower index, -1 where
    there is none: a scan of every point's numbers, found block by block (module docstring);
    and the third least squared distance into ``d3`` (inf where there is none; a block keeps
    the candidates within ``e_(3) + 2 R``). Points that are not all finite are scanned whole
    for each query."""
    N = points.shape[0]
    finite = True
    for j in range(N):
        for k in range(points.shape[1]):
            if not math.isfinite(points[j, k]):
                finite = False
    depth = 2
    width = stop - start
    while width > _LEAF:
        width = (width + _FAN - 1) // _FAN
        depth += 1
    pool = np.empty(depth * N, dtype=np.int64)
    for j in range(N):
        pool[j] = j
    whole = not finite or N <= 2 * _LEAF or stop - start <= 1  # each query scans every point
    d2 = np.empty(N)
    # a stack of blocks: samples a..b-1, the parent's candidates pool[off:off + n], and
    # where in the pool the block's own go (just above its parent's)
    stack = np.empty((depth * _FAN + 1, 5), dtype=np.int64)
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3], stack[0, 4] = start, stop, 0, N, 0
    top = 1
    while top > 0:
        top -= 1
        a, b, off, n, free = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], \
            stack[top, 4]  # fmt: skip
        if free > 0:  # the block's own candidates, of its parent's
            c = (a + b - 1) // 2
            reach = 0.0
            for t in range(a, b):
                reach = max(reach, squared_distance(queries, t, queries, c))
            reach = math.sqrt(reach)
            first = np.inf
            second = np.inf
            third = np.inf
            for m in range(n):
                dist = squared_distance(queries, c, points, pool[off + m])
                d2[m] = dist
                if dist < first:
                    first, second, third = dist, first, second
                elif dist < second:
                    second, third = dist, second
                elif dist < third:
                    third = dist
            bound = (math.sqrt(third) + 2.0 * reach) * (1.0 + _SLACK)
            bound = bound * bound
            kept = 0
            if bound < np.inf:
                for m in range(n):  # without a branch: the test is as often true as not
                    pool[free + kept] = pool[off + m]
                    kept += d2[m] <= bound
            else:  # a query that is not finite: every candidate stays
                for m in range(n):
                    pool[free + m] = pool[off + m]
                kept = n
            off, n = free, kept
        if whole or b - a <= _LEAF or n <= _LEAF:
            for t in range(a, b):
                _scan(points, queries, t, pool, off, n, b1, b2, d3)
            continue
        step = (b - a + _FAN - 1) // _FAN
        child = b
        while child > a:
            lo = a + ((child - a - 1) // step) * step
            stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4] = \
                lo, child, off, n, off + n  # fmt: skip
            top += 1
            child = lo


@kernel(nogil=True)
def lattice_metrics_part(
    w_neuron: np.ndarray, tip_neuron: np.ndarray, w_target: np.ndarray, tip_target: np.ndarray,
    grid: np.ndarray, start: int, stop: int, wins: np.ndarray, sums: np.ndarray,
    bmus: np.ndarray, second: np.ndarray, third: np.ndarray,
) -> None:
    """:func:`somik._kernels.lattice_metrics_part_numpy` (the same arguments and numbers to the
    bit), the BMUs found block by block (:func:`_top_two`); also each sample's second BMU into
    ``second`` and its third least squared distance into ``third`` (both ``(K,)``), with
    which :func:`path_shares` settles most of its nearest neurons without a search."""
    _top_two(w_neuron, w_target, start, stop, bmus, second, third)
    for k in range(start, stop):
        b1 = bmus[k]
        b2 = second[k]
        wins[b1] += 1
        sums[0] += math.sqrt(squared_distance(tip_target, k, tip_neuron, b1))
        if b2 >= 0 and max(abs(grid[b1, 0] - grid[b2, 0]), abs(grid[b1, 1] - grid[b2, 1])) > 1.0:
            sums[1] += 1.0


@_helper
def _nearest(points: np.ndarray, queries: np.ndarray, out: np.ndarray) -> None:
    """The nearest of ``points`` to each query ``queries[q]`` whose ``out[q]`` is negative, into
    ``out[q]``, as :func:`somik.shares.nearest_numpy` gives it (0 where no distance is finite).
    The only helper of :func:`path_shares` that calls :func:`_top_two` (numba compiles a
    helper's callees again into each function that calls it)."""
    Q, d = queries.shape
    at = np.empty(Q, dtype=np.int64)
    n = 0
    for q in range(Q):
        if out[q] < 0:
            at[n] = q
            n += 1
    rest = np.empty((n, d))
    for m in range(n):
        for k in range(d):
            rest[m, k] = queries[at[m], k]
    b1 = np.empty(n, dtype=np.int64)
    b2 = np.empty(n, dtype=np.int64)
    # numba types n as the literal 0 at first, and 0 as a literal: each would compile
    # _top_two a second time; the shape's numbers are int64
    count = rest.shape[0]
    _top_two(points, rest, count - count, count, b1, b2, np.empty(n))
    for m in range(n):
        out[at[m]] = b1[m] if b1[m] >= 0 else 0


@_helper
def _nearest_between(
    weights: np.ndarray, queries: np.ndarray, near: np.ndarray, match: np.ndarray,
    bmus: np.ndarray, second: np.ndarray, third: np.ndarray,
) -> np.ndarray:
    """:func:`_nearest` of finite ``weights`` to ``queries (Q, d)`` where it is settled
    without a search, -1 where it is not (then :func:`_nearest` finds it). Query q lies
    between the samples ``near[q, 2]`` and ``near[q, 2] + 1``; ``near[q, 0], near[q, 1]`` are
    neurons (-1: none) that may be its nearest. Every neuron but a sample's first two is at
    least the sample's third distance less the query's distance to it away (the triangle
    inequality), so where the nearest of those two samples' first two and the two neurons is
    nearer than that, it is the nearest (the first of equal distances)."""
    Q = queries.shape[0]
    out = np.empty(Q, dtype=np.int64)
    for q in range(Q):
        i = near[q, 2]
        bound = -np.inf
        for e in (i, i + 1):
            r3 = math.sqrt(third[e])
            gap = math.sqrt(squared_distance(queries, q, match, e))
            bound = max(bound, r3 - gap - _SLACK * (r3 + gap))
        best = np.inf
        which = -1
        for m in range(6):
            j = (bmus[i], second[i], bmus[i + 1], second[i + 1], near[q, 0], near[q, 1])[m]
            if j >= 0:
                dist = squared_distance(queries, q, weights, j)
                if dist < best or (dist == best and j < which):
                    best, which = dist, j
        out[q] = which if which >= 0 and math.sqrt(best) < bound else -1
    return out


@_helper
def _norm(a: np.ndarray, i: int, b: np.ndarray, j: int) -> float:
    """``numpy.linalg.norm`` of row i of ``a`` less row j of ``b``."""
    return math.sqrt(squared_distance(a, i, b, j))


@_helper
def _losers_and_middles(weights: np.ndarray, match: np.ndarray, bmus: np.ndarray,
                        seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The neurons that are no end's BMU of the stretches ``seg`` (the samples' indices whose
    next sample has another BMU), ``(L, d)`` in index order, and each stretch's middle,
    ``(S, d)``: :func:`somik.shares._near_a_loser`'s."""
    N, d = weights.shape
    S = seg.shape[0]
    won = np.empty(N, dtype=np.int64)  # of np.empty's types only (each compiles its own)
    won[:] = 0
    for m in range(S):
        won[bmus[seg[m]]] = 1
        won[bmus[seg[m] + 1]] = 1
    losers = 0
    for j in range(N):
        if not won[j]:
            losers += 1
    lw = np.empty((losers, d))
    n = 0
    for j in range(N):
        if not won[j]:
            for k in range(d):
                lw[n, k] = weights[j, k]
            n += 1
    middle = np.empty((S, d))
    for m in range(S):
        i = seg[m]
        for k in range(d):
            middle[m, k] = 0.5 * (match[i, k] + match[i + 1, k])
    return lw, middle


@_helper
def _cut(
    weights: np.ndarray, match: np.ndarray, bmus: np.ndarray, seg: np.ndarray, lw: np.ndarray,
    middle: np.ndarray, candidate: np.ndarray, known: np.ndarray, pieces: np.ndarray,
    missing: np.ndarray,
) -> int:
    """:data:`SUBDIVIDE` into ``pieces[m]`` for each stretch ``seg[m]`` whose middle has the
    neuron ``lw[candidate[m]]`` that wins no sample near it (:func:`somik.shares.
    _near_a_loser`'s test); the stretches cut whose inside is not ``known`` into ``missing``,
    and how many."""
    lacking = 0
    for m in range(seg.shape[0]):
        i = seg[m]
        reach = 2.0 * (_norm(match, i + 1, match, i) + max(
            _norm(match, i, weights, bmus[i]), _norm(match, i + 1, weights, bmus[i + 1])))
        if _norm(lw, candidate[m], middle, m) <= reach:
            pieces[m] = SUBDIVIDE
            if not known[i]:
                missing[lacking] = i
                lacking += 1
    return lacking


@_helper
def _segments(bmus: np.ndarray) -> np.ndarray:
    """The indices i whose sample i + 1 has another BMU."""
    K = bmus.shape[0]
    seg = np.empty(max(K - 1, 0), dtype=np.int64)
    n = 0
    for i in range(K - 1):
        if bmus[i] != bmus[i + 1]:
            seg[n] = i
            n += 1
    return seg[:n]


@kernel(nogil=True)
def path_shares(
    weights: np.ndarray, s: np.ndarray, match: np.ndarray, bmus: np.ndarray,
    second: np.ndarray, third: np.ndarray, inside: np.ndarray, known: np.ndarray,
    missing: np.ndarray,
) -> tuple[np.ndarray, int]:
    """:func:`somik.shares.path_shares` of ``weights (N, d)``: the share of the path parameter
    each neuron wins, ``(N,)``, and 0; or, where the path's coordinates inside a stretch it
    cuts are not known yet, zeros and how many such stretches it wrote into ``missing``; or
    zeros and -1 where a neuron is not finite (measured in numpy instead).

    Args:
        weights, s, match, bmus: as for :func:`somik.shares.path_shares`.
        second, third: each sample's second BMU and third least squared distance
            (:func:`lattice_metrics_part`).
        inside: (K - 1, SUBDIVIDE - 1, d) the path's matching coordinates at
            ``s[i] + (m / SUBDIVIDE) (s[i + 1] - s[i])``, m = 1 .. SUBDIVIDE - 1, of each
            stretch i where ``known[i]``.
        missing: (K - 1,) where the stretches cut whose ``inside`` is not known are written.
    """
    N, d = weights.shape
    K = s.shape[0]
    share = np.empty(N)  # the arrays are of np.empty's four types only (each compiles its own)
    share[:] = 0.0
    for j in range(N):
        for k in range(d):
            if not math.isfinite(weights[j, k]):
                return share, -1
    if K < 2:
        return share, 0
    seg = _segments(bmus)
    S = seg.shape[0]
    pieces = np.empty(S, dtype=np.int64)
    pieces[:] = 1
    lw, middle = _losers_and_middles(weights, match, bmus, seg)
    if lw.shape[0]:
        candidate = np.empty(S, dtype=np.int64)
        candidate[:] = -1
        _nearest(lw, middle, candidate)
        lacking = _cut(weights, match, bmus, seg, lw, middle, candidate, known, pieces, missing)
        if lacking:
            return share, lacking
    for i in range(K - 1):
        if bmus[i] == bmus[i + 1]:
            share[bmus[i]] += s[i + 1] - s[i]
    P = 0
    for m in range(S):
        P += pieces[m]
    # the pieces: ps their s at both ends, px their coordinates at the start, pn their BMUs at
    # both ends and their stretch; the inner ones' starts (inside a stretch) are searched
    ps = np.empty((P, 2))
    px = np.empty((P, d))
    pn = np.empty((P, 3), dtype=np.int64)
    xs = np.empty((P - S, d))
    xn = np.empty((P - S, 3), dtype=np.int64)
    xn[:] = -1
    p = 0
    for m in range(S):
        i = seg[m]
        ds = s[i + 1] - s[i]
        n = pieces[m]
        for q in range(n):
            f = q / n
            ps[p, 0] = s[i] + f * ds
            ps[p, 1] = ps[p, 0] + ds / n if f + 1.0 / n < 1.0 - 1e-12 else s[i + 1]
            pn[p, 2] = i
            if q == 0:
                for k in range(d):
                    px[p, k] = match[i, k]
                pn[p, 0] = bmus[i]
            else:
                for k in range(d):
                    px[p, k] = inside[i, q - 1, k]
                    xs[p - m - 1, k] = px[p, k]
                xn[p - m - 1, 2] = i
            p += 1
    found = _nearest_between(weights, xs, xn, match, bmus, second, third)
    _nearest(weights, xs, found)
    p = 0
    L = 0
    for m in range(S):
        for q in range(pieces[m]):
            if q:
                pn[p, 0] = found[p - m - 1]
            if q:
                pn[p - 1, 1] = pn[p, 0]
            if q + 1 == pieces[m]:
                pn[p, 1] = bmus[seg[m] + 1]
            p += 1
    for p in range(P):
        if pn[p, 0] == pn[p, 1]:
            share[pn[p, 0]] += ps[p, 1] - ps[p, 0]
        else:
            L += 1
    # the pieces still to split, in order: their s at both ends and where split (ls), their
    # coordinates at both ends (lx0, lx1), their BMUs at both ends and their stretch (ln)
    ls = np.empty((L, 3))
    lx0 = np.empty((L, d))
    lx1 = np.empty((L, d))
    ln = np.empty((L, 3), dtype=np.int64)
    n = 0
    p = 0
    for m in range(S):
        for q in range(pieces[m]):
            if pn[p, 0] != pn[p, 1]:
                for c in range(3):
                    ln[n, c] = pn[p, c]
                ls[n, 0], ls[n, 1] = ps[p, 0], ps[p, 1]
                last = q + 1 == pieces[m]
                for k in range(d):
                    lx0[n, k] = px[p, k]
                    lx1[n, k] = match[seg[m] + 1, k] if last else px[p + 1, k]
                n += 1
            p += 1
    for rounds in range(ROUNDS + 1):
        L = ln.shape[0]
        if L == 0:
            break
        x = np.empty((L, d))
        for n in range(L):
            a, b = ln[n, 0], ln[n, 1]
            f0a = 0.0
            f0b = 0.0
            f1 = 0.0
            for k in range(d):
                ea = lx0[n, k] - weights[a, k]
                eb = lx0[n, k] - weights[b, k]
                f0a += ea * ea
                f0b += eb * eb
                f1 += (lx1[n, k] - lx0[n, k]) * (weights[b, k] - weights[a, k])
            f0 = f0a - f0b
            f1 = 2.0 * f1
            t = -f0 / f1 if f1 != 0.0 else 0.5
            if t != t:
                t = 0.5
            t = min(max(t, 0.0), 1.0)
            for k in range(d):
                x[n, k] = lx0[n, k] + t * (lx1[n, k] - lx0[n, k])
            ls[n, 2] = ls[n, 0] + t * (ls[n, 1] - ls[n, 0])
        cc = _nearest_between(weights, x, ln, match, bmus, second, third)
        _nearest(weights, x, cc)
        kept = 0
        for n in range(L):  # cc[n] -1 where the piece is not split
            da = squared_distance(x, n, weights, ln[n, 0])
            dc = squared_distance(x, n, weights, cc[n])
            if (cc[n] != ln[n, 0] and cc[n] != ln[n, 1] and dc < da * (1.0 - 1e-12)
                    and rounds < ROUNDS):  # fmt: skip
                kept += 1
            else:
                cc[n] = -1
        for n in range(L):
            if cc[n] < 0:
                share[ln[n, 0]] += ls[n, 2] - ls[n, 0]
        for n in range(L):
            if cc[n] < 0:
                share[ln[n, 1]] += ls[n, 1] - ls[n, 2]
        ns = np.empty((2 * kept, 3))
        nx0 = np.empty((2 * kept, d))
        nx1 = np.empty((2 * kept, d))
        nn = np.empty((2 * kept, 3), dtype=np.int64)
        h = 0
        for n in range(L):
            if cc[n] >= 0:  # the first half, A to C; the second, C to B, after all first halves
                ns[h, 0], ns[h, 1] = ls[n, 0], ls[n, 2]
                ns[kept + h, 0], ns[kept + h, 1] = ls[n, 2], ls[n, 1]
                nn[h, 0], nn[h, 1], nn[h, 2] = ln[n, 0], cc[n], ln[n, 2]
                nn[kept + h, 0], nn[kept + h, 1], nn[kept + h, 2] = cc[n], ln[n, 1], ln[n, 2]
                for k in range(d):
                    nx0[h, k] = lx0[n, k]
                    nx1[h, k] = x[n, k]
                    nx0[kept + h, k] = x[n, k]
                    nx1[kept + h, k] = lx1[n, k]
                h += 1
        ls, lx0, lx1, ln = ns, nx0, nx1, nn
    return share, 0
