"""The SOM's hot loops: the planar and the general-chain learning runs, JIT-compiled by numba;
the lattice metrics in numpy and the nearest search of a lattice whose neurons are not all
finite (the compiled metrics: :mod:`somik._metrics_kernels`).

Each function here works on plain arrays so that a whole run of many iterations happens inside
one compiled call (the random path samples are drawn beforehand with the seeded generator, in
numpy); the long-running kernels release the GIL, so a GUI thread keeps serving while a worker
thread learns. :func:`train_planar_reference` and :func:`train_general_reference` are the same
learning steps written in plain vectorised numpy; the tests check that each pair agrees to
~1e-12 (docs/algorithm.md explains every line).

Speed: the learning run's helpers that only read and write arrays they are handed are compiled
with numba's ``_nrt=False`` (no reference counting of array arguments: a call to them from the
learning loop cost more atomic reference-count updates than arithmetic). The run keeps the
wrists as a (2, N) array, a row per coordinate, and finds the best-matching unit by two loops
without a branch that the compiler turns into vector instructions (:func:`_best_matching_unit`:
the smallest squared distance's bits, then the first neuron with them), the plain scan's unit
to the bit. The region's moving neurons learn in one call of :func:`_learn_region` (a call with
a dozen array arguments cost as much as the update's arithmetic): their wrists and cached
sin(elbow) are gathered into scratch rows, so that the exact step of the paper's arm does its
arithmetic and trigonometry in loops without a branch or a library call over the whole region
(``atan2`` and ``acos`` as the branch-free :func:`_atan2`: vector instructions, four neurons at
a time with AVX2), then the scalar rest per neuron, whose wrist and cached cos/sin follow from
the IK's own numbers by angle addition (no sin or cos). The branch-free trigonometry changed
results by rounding only (a few units in the last place of an angle), which a long run
amplifies as any rounding change does: the same seed learns a lattice of the same quality, not
the same lattice to the bit (``tests/test_som_quality.py``); the layouts and loops around it
leave every result bit-identical. No fast-math: a kernel's Python twin (:mod:`somik._twin`)
gives its results to the bit. Every loop and array access here costs compile time on a fresh
install (numba's type inference and lowering more than LLVM), so the scalar rest and eq. (10)
stay scalar loops: gathered and vectorised, they saved less of a run than they added to the
compile.

Conventions: ``N = rows * cols`` neurons, flat index ``i * cols + j`` for lattice cell
``(i, j)``; ``grid (N, 2)`` holds ``(i, j)`` as floats. Planar arms have ``m`` planar joints
(shoulder, elbow, ..., wrist): ``theta (N, m)`` rad, ``lengths (m,)`` = L1..Lm (m), ``L0`` the
height of the first planar axis (m). Arm-plane points are ``(r, z)``, m.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from somik._jit import kernel
from somik._metrics_kernels import squared_distance

TWO_PI = 2.0 * math.pi


def _helper(**options: bool | str) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit`` for a helper that only compiled kernels call: without the CPython and C
    wrappers numba otherwise makes for every function (they were a quarter of
    :func:`train_planar`'s compile time on a fresh install). A call from Python would crash:
    Python calls the kernels that use them, and a kernel's twin calls the helpers' twins
    (:mod:`somik._twin`)."""
    return kernel(no_cpython_wrapper=True, no_cfunc_wrapper=True, **options)


def _learning(**options: bool) -> Callable[[Callable[..., Any]], Any]:
    """:func:`_helper` for the learning run's helpers: with numpy's error model (a division by
    zero gives inf or NaN, as in numpy, instead of raising), which spares each division the
    test and the raising code numba otherwise compiles around it. The learning run divides
    only by numbers that are not zero (lengths, 2 pi, a radius or distance that is tested
    first, the determinant of a damped system), so the results are the same."""
    return _helper(error_model="numpy", **options)


@_learning()
def _clip(x: float, lower: float, upper: float) -> float:
    """``min(max(x, lower), upper)``, written as the two selects numba's (and Python's) ``max``
    and ``min`` are: numba compiles its ``min`` and ``max`` anew for every set of compile
    options that calls them, this once."""
    low = lower if lower > x else x
    return upper if upper < low else low


@_learning()
def _wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return angle - TWO_PI * math.floor((angle + math.pi) / TWO_PI)


@_learning()
def _turn_into(angle: float, lower: float, upper: float) -> float:
    """``angle`` moved by one turn if that brings it inside [lower, upper], else unchanged."""
    if angle > upper and angle - TWO_PI >= lower:
        return angle - TWO_PI
    if angle < lower and angle + TWO_PI <= upper:
        return angle + TWO_PI
    return angle


@_learning()
def _wrist_goal(q: float, error: float, lower: float, upper: float) -> float:
    """The wrist angle that makes the principal-axis error 0: ``q + error`` taken modulo 2 pi
    to the representative inside [lower, upper] (the nearest turn), clipped if none is."""
    goal = _turn_into(q + _wrap(error), lower, upper)
    return _clip(goal, lower, upper)


@_learning(_nrt=False)
def _lattice_weight(
    grid: np.ndarray, j: int, b: int, radius: float, alpha: float, euclidean: bool, gaussian: bool
) -> float:
    """Update fraction h_j of neuron j when b is the BMU (0 = does not move)."""
    di = abs(grid[j, 0] - grid[b, 0])
    dj = abs(grid[j, 1] - grid[b, 1])
    d = math.sqrt(di * di + dj * dj) if euclidean else (dj if dj > di else di)  # max
    if d == 0.0:
        return alpha  # the BMU itself, whatever the radius
    if gaussian:
        if d > 3.0 * radius:
            return 0.0
        x = d / radius  # d >= 1 here, so radius >= 1/3: no overflow or division by zero
        return alpha * math.exp(-0.5 * x * x)
    return alpha if d <= radius else 0.0


@_learning()
def _window(
    bmu: int, radius: float, gaussian: bool, rows: int, cols: int
) -> tuple[int, int, int, int]:
    """The lattice rows ``i0 .. i1-1`` and columns ``j0 .. j1-1`` that can lie within the
    neighbourhood of the BMU (flat index ``bmu``): the only ones a learning step visits."""
    reach = math.floor(3.0 * radius if gaussian else radius)
    bi = bmu // cols
    bj = bmu % cols
    i0, i1, j0, j1 = bi - reach, bi + reach + 1, bj - reach, bj + reach + 1
    # max(0, .) and min(rows, .) as selects (see _clip)
    return i0 if i0 > 0 else 0, rows if rows < i1 else i1, j0 if j0 > 0 else 0, (
        cols if cols < j1 else j1)


@_helper()
def _wrist_of(theta: np.ndarray, j: int, lengths: np.ndarray, L0: float, out: np.ndarray) -> None:
    """Wrist (r, z) of neuron j: eq. (8) with a = 1 (links L1..L_{m-1})."""
    m = theta.shape[1]
    c = 0.0
    r = 0.0
    z = L0
    for k in range(m - 1):
        c += theta[j, k]
        r += lengths[k] * math.sin(c)
        z += lengths[k] * math.cos(c)
    out[j, 0] = r
    out[j, 1] = z


@_learning(_nrt=False)
def _refresh(
    theta: np.ndarray,
    j: int,
    lengths: np.ndarray,
    L0: float,
    wrist: np.ndarray,
    cosc: np.ndarray,
    sinc: np.ndarray,
) -> None:
    """Wrist ``(r, z) = wrist[:, j]`` of neuron j (eq. (8), a = 1; ``wrist (2, N)``) and the
    cos/sin of its cumulative angles (``cosc, sinc (m-1, N)``: a row per link, a column per
    neuron)."""
    c = 0.0
    r = 0.0
    z = L0
    for k in range(theta.shape[1] - 1):
        c += theta[j, k]
        cosc[k, j] = math.cos(c)
        sinc[k, j] = math.sin(c)
        r += lengths[k] * sinc[k, j]
        z += lengths[k] * cosc[k, j]
    wrist[0, j] = r
    wrist[1, j] = z


@_learning(_nrt=False)
def _cumulative_trig(theta: np.ndarray, j: int, cosc: np.ndarray, sinc: np.ndarray) -> None:
    """The cos/sin of neuron j's cumulative angles, as :func:`_refresh` computes them."""
    c = 0.0
    for k in range(theta.shape[1] - 1):
        c += theta[j, k]
        cosc[k, j] = math.cos(c)
        sinc[k, j] = math.sin(c)


@kernel()
def wrist_positions(theta: np.ndarray, lengths: np.ndarray, L0: float) -> np.ndarray:
    """Wrist (r, z) of every neuron, (N, 2), eq. (8) with a = 1."""
    out = np.empty((theta.shape[0], 2))
    for j in range(theta.shape[0]):
        _wrist_of(theta, j, lengths, L0, out)
    return out


@kernel()
def tip_positions(theta: np.ndarray, lengths: np.ndarray, L0: float) -> np.ndarray:
    """Tool tip (r, z) of every neuron, (N, 2), eq. (8) with a = 0 (links L1..Lm)."""
    out = np.empty((theta.shape[0], 2))
    for j in range(theta.shape[0]):
        c = 0.0
        r = 0.0
        z = L0
        for k in range(theta.shape[1]):
            c += theta[j, k]
            r += lengths[k] * math.sin(c)
            z += lengths[k] * math.cos(c)
        out[j, 0] = r
        out[j, 1] = z
    return out


@_learning()
def _representative(q: float, current: float, lower: float, upper: float) -> float:
    """The angle ``q`` modulo 2 pi nearest ``current``, moved by one turn if that brings it
    inside [lower, upper] (the caller checks the limits)."""
    return _turn_into(current + _wrap(q - current), lower, upper)


@_learning()
def _contains_turn(lower: float, upper: float, angle: float) -> bool:
    """Whether [lower, upper] holds ``angle`` modulo 2 pi."""
    if upper - lower >= TWO_PI:
        return True
    k = math.ceil((lower - angle) / TWO_PI)
    return angle + k * TWO_PI <= upper


@kernel(error_model="numpy")
def elbow_cosine_range(lower: float, upper: float) -> tuple[float, float]:
    """Smallest and largest cos(elbow) over elbow angles in [lower, upper] (rad): the range of
    ``c2`` in the two-link law ``|W - shoulder|^2 = L1^2 + L2^2 + 2 L1 L2 c2``, so the wrist
    annulus the elbow's limits reach (folded as far as the limits allow .. stretched)."""
    c_lower = math.cos(lower) if math.isfinite(lower) else -1.0
    c_upper = math.cos(upper) if math.isfinite(upper) else -1.0
    smaller = c_upper if c_upper < c_lower else c_lower  # min and max as selects (_clip)
    larger = c_upper if c_upper > c_lower else c_lower
    c_min = -1.0 if _contains_turn(lower, upper, math.pi) else smaller
    c_max = 1.0 if _contains_turn(lower, upper, 0.0) else larger
    return c_min, c_max


_ATAN_P = (-8.750608600031904122785e-1, -1.615753718733365076637e1,
           -7.500855792314704667340e1, -1.228866684490136173410e2, -6.485021904942025371773e1)
_ATAN_Q = (2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
           4.853903996359136964868e2, 1.945506571482613964425e2)
_PI_LOW = 6.123233995736765886130e-17
"""The coefficients of Cephes' ``atan`` (a rational function of degree 4 / 5 in x^2 on
|x| <= 0.66, relative error about 1e-16) and pi/2's remainder below double precision
(``pi/2 = fl(pi/2) + _PI_LOW``), for :func:`_atan2`."""


@_learning()
def _atan2(y: float, x: float) -> float:
    """``atan2(y, x)`` (rad, in [-pi, pi]) without a branch: the C library's to within a few
    units in the last place, written with selects only, so that a loop calling it over
    neurons is turned into vector instructions (the C library's ``atan2`` and ``acos`` are
    calls the compiler cannot vectorise). The ratio of the smaller to the larger of |x|,
    |y| is reduced to |u| <= 0.66 (``(t - 1) / (t + 1)`` and pi/4 above 0.66) and Cephes'
    rational function taken there; the octant is then restored. ``atan2(0, 0) = 0`` (also
    for x = -0: the caller treats a zero vector itself)."""
    ax = abs(x)
    ay = abs(y)
    hi = ay if ay > ax else ax  # max and min as selects (see _clip)
    lo = ay if ay < ax else ax
    t = lo / (hi if hi > 0.0 else 1.0)
    shifted = (t - 1.0) / (t + 1.0)
    big = t > 0.66
    u = shifted if big else t
    z = u * u
    P = _ATAN_P
    Q = _ATAN_Q
    p = (((P[0] * z + P[1]) * z + P[2]) * z + P[3]) * z + P[4]
    q = ((((z + Q[0]) * z + Q[1]) * z + Q[2]) * z + Q[3]) * z + Q[4]
    r = u * (z * p / q) + u
    quarter = 0.25 * math.pi + (r + 0.5 * _PI_LOW)
    r = quarter if big else r
    steep = 0.5 * math.pi - r + _PI_LOW
    r = steep if ay > ax else r
    behind = math.pi - r + 2.0 * _PI_LOW
    r = behind if x < 0.0 else r
    return -r if y < 0.0 else r


@_learning(_nrt=False)
def _learn_region(
    theta: np.ndarray,
    wrist: np.ndarray,
    cosc: np.ndarray,
    sinc: np.ndarray,
    moving: np.ndarray,
    n: int,
    h: np.ndarray,
    row: np.ndarray,
    done: np.ndarray,
    J: np.ndarray,
    lengths: np.ndarray,
    L0: float,
    lower: np.ndarray,
    upper: np.ndarray,
    xr: float,
    xz: float,
    phi_target: float,
    c_min: float,
    c_max: float,
    lam2: float,
    orient: bool,
    exact: bool,
) -> None:
    """The region learns: its neurons ``j = moving[k]``, ``k < n``, each with its fraction
    ``h[k] > 0``, take eq. (4) toward the wrist target (xr, xz) (``wrist (2, N)``), exactly
    where ``exact`` (two wrist-positioning joints), else and where both exact branches leave
    the joint limits by one damped least-squares step of the wrist Jacobian, clipped to the
    limits (``J (2, m-1)`` scratch; ``done (>= n)`` scratch: 1.0 where the exact step moved), and
    with ``orient`` eq. (10) toward ``phi_target``. One call for the whole region, not one per
    row or per neuron: a call with a dozen array arguments costs as much as an update's
    arithmetic, and the vectorised loops below run over all the region's neurons at once.

    The exact step is done in two passes over the region. The first has no branch and no
    library call (the compiler vectorises its loops; ``row (8, >= n)`` scratch, into which each
    neuron's wrist and cached sin(elbow) are gathered first): neuron j's wrist goes to
    ``W' = W + h (X - W)``, ``(dr, dz)`` from the shoulder; the elbow's cosine ``c`` from the
    two-link law, clipped to ``[c_min, c_max]`` (the annulus the elbow's limits reach,
    :func:`elbow_cosine_range`), its sine ``se`` and angle (``acos(c)`` as :func:`_atan2`)
    signed as the neuron's own sin(elbow) (read from its cached ``cosc, sinc``); the shoulder
    angle as one atan2 of ``(y, x)``, the cross and dot products of ``(dr, dz)`` with the elbow
    triangle's side ``(L1 + L2 c, L2 se)``. The second, per neuron: shoulder and elbow go to
    its own elbow branch, else to the other one, each angle the turn nearest the neuron's own
    (inside the limits if a turn brings it there; at most 1e-12 rad of rounding past a limit is
    clipped), and its wrist and the cos/sin of its cumulative angles (what :func:`_refresh`
    computes) are set without calling sin or cos: ``(y, x) = rho (sin, cos)`` of the shoulder
    angle, the elbow's cosine is ``c`` and its sine ``se``, and the sum of the two follows by
    the angle-addition identities. They equal sin and cos of the stored angles to a few units
    in the last place (a turn changes neither); where an angle was clipped to a limit, or the
    wrist is on the shoulder (rho = 0), :func:`_refresh` computes them from the angles."""
    L1 = lengths[0]
    L2 = lengths[1]
    for k in range(n):
        done[k] = 0.0
    if exact:
        # what the neurons' own arrays give the vectorised loops, gathered into ``row``: a loop
        # that reads a neuron's arrays through ``moving`` is not vectorised
        for k in range(n):
            j = moving[k]
            row[0, k] = wrist[0, j]
            row[1, k] = wrist[1, j]
            row[4, k] = sinc[1, j] * cosc[0, j] - cosc[1, j] * sinc[0, j]  # sin(elbow)
        for k in range(n):
            wr = row[0, k]
            wz = row[1, k]
            dr = wr + h[k] * (xr - wr)
            dz = wz + h[k] * (xz - wz) - L0
            c = _clip((dr * dr + dz * dz - L1 * L1 - L2 * L2) / (2.0 * L1 * L2), c_min, c_max)
            se = math.sqrt(1.0 - c * c)
            down = row[4, k] < 0.0
            sign = -1.0 if down else 1.0
            side_r = L1 + L2 * c
            side_z = L2 * sign * se
            row[0, k] = dr
            row[1, k] = dz
            row[2, k] = c
            row[3, k] = sign * se
            row[4, k] = sign
            row[5, k] = dz * side_r + dr * side_z
            row[6, k] = dr * side_r - dz * side_z
        # the angles in a loop of their own: one that reads and writes only ``row`` is vectorised
        for k in range(n):
            row[4, k] = row[4, k] * _atan2(abs(row[3, k]), row[2, k])  # the signed acos(c)
            row[7, k] = _atan2(row[6, k], row[5, k])
        for k in range(n):
            j = moving[k]
            c = row[2, k]
            se = row[3, k]
            elbow = row[4, k]
            x = row[5, k]
            y = row[6, k]
            shoulder = row[7, k]
            for branch in range(2):
                if branch == 1:  # the other branch: the elbow and its sine negated
                    se = -se
                    elbow = -elbow
                    side_r = L1 + L2 * c
                    side_z = L2 * se
                    y = row[0, k] * side_r - row[1, k] * side_z
                    x = row[1, k] * side_r + row[0, k] * side_z
                    shoulder = _atan2(y, x)
                t1 = _representative(shoulder, theta[j, 0], lower[0], upper[0])
                t2 = _representative(elbow, theta[j, 1], lower[1], upper[1])
                if not (lower[0] - 1e-12 <= t1 <= upper[0] + 1e-12
                        and lower[1] - 1e-12 <= t2 <= upper[1] + 1e-12):  # fmt: skip
                    continue
                q1 = _clip(t1, lower[0], upper[0])
                q2 = _clip(t2, lower[1], upper[1])
                theta[j, 0] = q1
                theta[j, 1] = q2
                done[k] = 1.0
                rho = math.sqrt(x * x + y * y)
                if q1 != t1 or q2 != t2 or not rho > 0.0:
                    _refresh(theta, j, lengths, L0, wrist, cosc, sinc)
                    break
                c1 = x / rho
                s1 = y / rho
                c2 = c1 * c - s1 * se
                s2 = s1 * c + c1 * se
                cosc[0, j] = c1
                sinc[0, j] = s1
                cosc[1, j] = c2
                sinc[1, j] = s2
                wrist[0, j] = 0.0 + L1 * s1 + L2 * s2  # summed as _refresh sums them
                wrist[1, j] = L0 + L1 * c1 + L2 * c2
                break
    for k in range(n):
        j = moving[k]
        if done[k] == 0.0:
            _dls_wrist_step(theta, wrist, cosc, sinc, J, j, h[k], lengths, lower, upper, xr,
                            xz, lam2)  # fmt: skip
            _refresh(theta, j, lengths, L0, wrist, cosc, sinc)
    if orient:
        nw = theta.shape[1] - 1
        for k in range(n):
            j = moving[k]
            phi = 0.0
            for link in range(nw + 1):
                phi += theta[j, link]
            goal = _wrist_goal(theta[j, nw], phi_target - phi, lower[nw], upper[nw])
            # (clipped: with h = 1 the sum can round a goal on a limit past it)
            moved = theta[j, nw] + h[k] * (goal - theta[j, nw])
            theta[j, nw] = _clip(moved, lower[nw], upper[nw])


_INF_BITS = 0x7FF0000000000000
"""The bits of ``inf`` as an int64: a non-negative double's bits, read as an int64, order as
the double does, and every finite one's are below these."""


@_learning(_nrt=False)
def _best_matching_unit(wrist: np.ndarray, xr: float, xz: float, bits: np.ndarray) -> int:
    """Eq. (9): the neuron whose wrist ``(r, z) = wrist[:, j]`` (``wrist (2, N)``) is nearest
    (xr, xz), the first one of equal distances (as a plain scan finds it; 0 if no distance is
    smaller than inf).

    Two loops without a branch, both of which the compiler turns into vector instructions
    (four neurons at a time with AVX2; a scan that keeps a running minimum and its index
    is not vectorised): the first puts each squared distance's bits, read as an int64, into
    ``bits (N,)`` (scratch) and takes their smallest; the second the first neuron whose bits
    are that smallest. A non-negative double's bits order as the double does, so this is the
    plain scan's neuron; the sign bit is cleared, so that a NaN distance (whatever its sign) is
    above every finite one and, as inf, never chosen."""
    N = wrist.shape[1]
    smallest = np.int64(_INF_BITS)
    for j in range(N):
        dr = xr - wrist[0, j]
        dz = xz - wrist[1, j]
        d = np.float64(dr * dr + dz * dz).view(np.int64) & np.int64(0x7FFFFFFFFFFFFFFF)
        bits[j] = d
        smallest = d if d < smallest else smallest
    first = N
    for j in range(N):
        candidate = j if bits[j] == smallest else N
        first = candidate if candidate < first else first
    return first if first < N else 0


@kernel(nogil=True, error_model="numpy")
def train_planar(
    theta: np.ndarray,
    wrist: np.ndarray,
    grid: np.ndarray,
    lengths: np.ndarray,
    L0: float,
    lower: np.ndarray,
    upper: np.ndarray,
    target_wrist: np.ndarray,
    target_phi: np.ndarray,
    radius: np.ndarray,
    alpha: np.ndarray,
    euclidean: bool,
    gaussian: bool,
    damping: float,
    orient: bool,
    exact: bool,
) -> int:
    """Run ``T`` learning iterations of the planar SOM in place; return the last BMU (flat).

    Args:
        theta: (N, m) planar joint angles of every neuron, rad; updated in place.
        wrist: (N, 2) wrist (r, z) of every neuron, m: eq. (8) a = 1 of theta
            (:func:`wrist_positions`), kept so (the run works on a (2, N) copy, whose rows
            the best-matching unit's scan reads as contiguous arrays).
        grid: (N, 2) lattice coordinates (i, j) of every neuron.
        lengths: (m,) L1..Lm, m.  L0: height of the first planar axis, m.
        lower, upper: (m,) joint limits, rad (may be infinite).
        target_wrist: (T, 2) wrist targets (r, z), m (the path point minus Lm along phi).
        target_phi: (T,) principal-axis targets, rad.
        radius, alpha: (T,) schedule N(t) (lattice units) and alpha(t) of each iteration.
        euclidean, gaussian: neighbourhood distance and shape (paper: Chebyshev, hard).
        damping: lambda of the damped least-squares step, m.
        orient: apply eq. (10) to the wrist joint.
        exact: realise eq. (4) exactly (two-link IK of the displaced wrist) when there are two
            wrist-positioning joints (m = 3); the damped least-squares step otherwise and
            where both elbow branches of the exact step leave the joint limits.
    """
    N, m = theta.shape
    exact = exact and m == 3
    c_min, c_max = elbow_cosine_range(lower[1], upper[1])
    nw = m - 1
    rows = int(grid[N - 1, 0]) + 1
    cols = int(grid[N - 1, 1]) + 1
    J = np.empty((2, nw))
    lam2 = damping * damping
    # every array of the run in two allocations, as rows of N (numba compiles each dtype and
    # number of dimensions of np.zeros and np.empty it is asked for on its own), none of them
    # zeroed but ``fresh``: a call of a few iterations on a big lattice, as the engine's slices
    # are, touches a few neurons, and work of order N in each call would be most of it
    floats = np.empty((2 * nw + 13, N))
    ints = np.empty((3, N), dtype=np.int64)
    # cos and sin of each neuron's cumulative link angles (its Jacobian), worked out when the
    # neuron first moves in this call (``fresh`` 1.0, its index added to ``touched``) and kept
    # with the wrist from then on (the caller's wrist is eq. (8) of theta already); only the
    # touched neurons' wrists change, and only theirs are written back
    cosc = floats[:nw]
    sinc = floats[nw : 2 * nw]
    fresh = floats[2 * nw + 12]
    touched = ints[2]
    n_touched = np.int64(0)
    match = floats[2 * nw : 2 * nw + 2]  # the wrists, a row per coordinate
    for j in range(N):
        fresh[j] = 0.0
        match[0, j] = wrist[j, 0]
        match[1, j] = wrist[j, 1]
    bits = ints[0]  # the best-matching unit's scratch
    moving = ints[1]  # the region's neurons that move
    h = floats[2 * nw + 10]  # and their fractions
    row = floats[2 * nw + 2 : 2 * nw + 10]  # the exact step's arithmetic (_learn_region)
    done = floats[2 * nw + 11]  # which of them the exact step moved (1.0)
    # the paper's region (Chebyshev, hard) is the window itself: every neuron in it is within
    # floor(radius) <= radius of the BMU and moves by alpha
    square = not euclidean and not gaussian
    bmu = -1
    for t in range(target_wrist.shape[0]):
        xr = target_wrist[t, 0]
        xz = target_wrist[t, 1]
        bmu = _best_matching_unit(match, xr, xz, bits)
        i0, i1, j0, j1 = _window(bmu, radius[t], gaussian, rows, cols)
        n = np.int64(0)  # (not the literal 0: numba would compile _learn_region for it too)
        for i in range(i0, i1):  # the region's neurons that move, each once
            for j in range(i * cols + j0, i * cols + j1):
                hj = alpha[t] if square else _lattice_weight(grid, j, bmu, radius[t], alpha[t],
                                                             euclidean, gaussian)  # fmt: skip
                if hj > 0.0:
                    if fresh[j] == 0.0:
                        _cumulative_trig(theta, j, cosc, sinc)
                        fresh[j] = 1.0
                        touched[n_touched] = j
                        n_touched += 1
                    moving[n] = j
                    h[n] = hj
                    n += 1
        _learn_region(theta, match, cosc, sinc, moving, n, h, row, done, J, lengths, L0, lower,
                      upper, xr, xz, target_phi[t], c_min, c_max, lam2, orient, exact)  # fmt: skip
    for k in range(n_touched):
        j = touched[k]
        wrist[j, 0] = match[0, j]
        wrist[j, 1] = match[1, j]
    return bmu


@kernel()
def exact_update_floor(
    theta: np.ndarray,
    wrist: np.ndarray,
    lengths: np.ndarray,
    L0: float,
    lower: np.ndarray,
    upper: np.ndarray,
    target_wrist: np.ndarray,
    target_phi: np.ndarray,
    alpha: float,
) -> None:
    """The arithmetic of :func:`train_planar`'s exact updates alone, for a benchmark's floor:
    for each of the ``T`` targets every neuron of ``theta (N, 3)`` (its wrist ``wrist (N, 2)``,
    eq. (8) of it) takes the exact step of eq. (4) and eq. (10) by ``alpha``, the ``N`` neurons
    as one region (:func:`_learn_region`), with no best-matching unit, no lattice
    window and no first-move trigonometry: what an update costs when nothing else is done."""
    N = theta.shape[0]
    c_min, c_max = elbow_cosine_range(lower[1], upper[1])
    cosc = np.empty((2, N))
    sinc = np.empty((2, N))
    for j in range(N):
        _cumulative_trig(theta, j, cosc, sinc)
    h = np.full(N, alpha)
    moving = np.arange(N)
    match = np.empty((2, N))
    for j in range(N):
        match[0, j] = wrist[j, 0]
        match[1, j] = wrist[j, 1]
    row = np.empty((8, N))
    done = np.zeros(N)
    J = np.empty((2, 2))
    on = N > 0  # orient and exact: a bool, not the literal True, for which numba would compile
    # a _learn_region of its own, its tests of them folded away (not the learning run's code)
    for t in range(target_wrist.shape[0]):
        _learn_region(theta, match, cosc, sinc, moving, N, h, row, done, J, lengths, L0, lower,
                      upper, target_wrist[t, 0], target_wrist[t, 1], target_phi[t], c_min, c_max,
                      0.0, on, on)  # fmt: skip


@_learning(_nrt=False)
def _dls_wrist_step(
    theta: np.ndarray,
    wrist: np.ndarray,
    cosc: np.ndarray,
    sinc: np.ndarray,
    J: np.ndarray,
    j: int,
    h: float,
    lengths: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    xr: float,
    xz: float,
    lam2: float,
) -> None:
    """Eq. (4) by one damped least-squares step of neuron j's wrist Jacobian, clipped to the
    limits (``J (2, m-1)`` is scratch space)."""
    nw = theta.shape[1] - 1
    er = h * (xr - wrist[0, j])
    ez = h * (xz - wrist[1, j])
    for k in range(nw):
        J[0, k] = lengths[k] * cosc[k, j]
        J[1, k] = -lengths[k] * sinc[k, j]
    for k in range(nw - 2, -1, -1):  # column k sums the links after joint k
        J[0, k] += J[0, k + 1]
        J[1, k] += J[1, k + 1]
    a00 = lam2
    a01 = 0.0
    a11 = lam2
    for k in range(nw):
        a00 += J[0, k] * J[0, k]
        a01 += J[0, k] * J[1, k]
        a11 += J[1, k] * J[1, k]
    det = a00 * a11 - a01 * a01
    y0 = (a11 * er - a01 * ez) / det
    y1 = (a00 * ez - a01 * er) / det
    for k in range(nw):
        q = theta[j, k] + J[0, k] * y0 + J[1, k] * y1
        theta[j, k] = _clip(q, lower[k], upper[k])


@_helper(_nrt=False)
def _tool_point(
    q: np.ndarray,
    j: int,
    T_parent_joint: np.ndarray,
    axes: np.ndarray,
    T_last_tool: np.ndarray,
    tool: np.ndarray,
    Z: np.ndarray,
    O: np.ndarray,
    A: np.ndarray,
) -> None:
    """Root-frame tool point ``tool[j] (3,)`` (out) of neuron j's joint vector ``q[j]``,
    composed as :meth:`somik.robot.Chain.fk` does (per joint ``T <- T @ T_parent_joint[i] @
    Rot(axes[i], q_i)``, the rotation by Rodrigues' formula), and each joint's root-frame axis
    ``Z[j] (n, 3)`` and origin ``O[j] (n, 3)`` (out: the positional Jacobian's column i is
    ``Z[j, i] x (tool[j] - O[j, i])``). ``A (3, 4)`` is scratch."""
    n = axes.shape[0]
    # the frame walked so far (rotation t.. and origin t.3), root frame
    t00, t01, t02, t03 = 1.0, 0.0, 0.0, 0.0
    t10, t11, t12, t13 = 0.0, 1.0, 0.0, 0.0
    t20, t21, t22, t23 = 0.0, 0.0, 1.0, 0.0
    for i in range(n):
        P = T_parent_joint[i]
        for c in range(4):
            A[0, c] = t00 * P[0, c] + t01 * P[1, c] + t02 * P[2, c]
            A[1, c] = t10 * P[0, c] + t11 * P[1, c] + t12 * P[2, c]
            A[2, c] = t20 * P[0, c] + t21 * P[1, c] + t22 * P[2, c]
        A[0, 3] += t03
        A[1, 3] += t13
        A[2, 3] += t23
        x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
        # the joint's axis and origin (the rotation about the axis leaves both)
        Z[j, i, 0] = A[0, 0] * x + A[0, 1] * y + A[0, 2] * z
        Z[j, i, 1] = A[1, 0] * x + A[1, 1] * y + A[1, 2] * z
        Z[j, i, 2] = A[2, 0] * x + A[2, 1] * y + A[2, 2] * z
        O[j, i, 0], O[j, i, 1], O[j, i, 2] = A[0, 3], A[1, 3], A[2, 3]
        sn, cs = math.sin(q[j, i]), math.cos(q[j, i])
        v = 1.0 - cs
        r00, r01, r02 = cs + v * x * x, v * x * y - sn * z, v * x * z + sn * y
        r10, r11, r12 = v * x * y + sn * z, cs + v * y * y, v * y * z - sn * x
        r20, r21, r22 = v * x * z - sn * y, v * y * z + sn * x, cs + v * z * z
        t00 = A[0, 0] * r00 + A[0, 1] * r10 + A[0, 2] * r20
        t01 = A[0, 0] * r01 + A[0, 1] * r11 + A[0, 2] * r21
        t02 = A[0, 0] * r02 + A[0, 1] * r12 + A[0, 2] * r22
        t10 = A[1, 0] * r00 + A[1, 1] * r10 + A[1, 2] * r20
        t11 = A[1, 0] * r01 + A[1, 1] * r11 + A[1, 2] * r21
        t12 = A[1, 0] * r02 + A[1, 1] * r12 + A[1, 2] * r22
        t20 = A[2, 0] * r00 + A[2, 1] * r10 + A[2, 2] * r20
        t21 = A[2, 0] * r01 + A[2, 1] * r11 + A[2, 2] * r21
        t22 = A[2, 0] * r02 + A[2, 1] * r12 + A[2, 2] * r22
        t03, t13, t23 = A[0, 3], A[1, 3], A[2, 3]
    L = T_last_tool
    tool[j, 0] = t00 * L[0, 3] + t01 * L[1, 3] + t02 * L[2, 3] + t03
    tool[j, 1] = t10 * L[0, 3] + t11 * L[1, 3] + t12 * L[2, 3] + t13
    tool[j, 2] = t20 * L[0, 3] + t21 * L[1, 3] + t22 * L[2, 3] + t23


@kernel()
def tool_points(
    q: np.ndarray, T_parent_joint: np.ndarray, axes: np.ndarray, T_last_tool: np.ndarray
) -> np.ndarray:
    """Root-frame tool point of every row of ``q (N, n)``: (N, 3), m."""
    n = axes.shape[0]
    out = np.empty((q.shape[0], 3))
    N = q.shape[0]
    Z, O, A = np.empty((N, n, 3)), np.empty((N, n, 3)), np.empty((3, 4))
    for j in range(N):
        _tool_point(q, j, T_parent_joint, axes, T_last_tool, out, Z, O, A)
    return out


@kernel(nogil=True)
def train_general(
    q: np.ndarray,
    tool: np.ndarray,
    grid: np.ndarray,
    T_parent_joint: np.ndarray,
    axes: np.ndarray,
    T_last_tool: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    target: np.ndarray,
    radius: np.ndarray,
    alpha: np.ndarray,
    euclidean: bool,
    gaussian: bool,
    damping: float,
) -> int:
    """Run ``T`` learning iterations of the SOM of a general serial chain in place; return the
    last BMU (flat index).

    Each iteration: eq. (9) on the root-frame tool point (the BMU is the neuron whose tool is
    nearest the target); then every neuron of the BMU's lattice neighbourhood, weight h, takes
    one damped least-squares step of its positional Jacobian toward ``h (X - p)`` (eq. (4) in
    joint space), ``dq = J^T (J J^T + damping^2 I)^-1 h (X - p)``, clipped to the limits.

    Args:
        q: (N, n) joint vectors, rad; updated in place.
        tool: (N, 3) their tool points, m; set to the forward kinematics of q.
        grid: (N, 2) lattice coordinates (i, j).
        T_parent_joint, axes, T_last_tool: the chain (:class:`somik.robot.Chain`).
        lower, upper: (n,) joint limits, rad (may be infinite).
        target: (T, 3) tool targets, m.
        radius, alpha: (T,) schedule N(t) (lattice units) and alpha(t).
        euclidean, gaussian: neighbourhood distance and shape.
        damping: lambda of the least-squares step, m.
    """
    N, n = q.shape
    rows = int(grid[N - 1, 0]) + 1
    cols = int(grid[N - 1, 1]) + 1
    # each neuron's joint axes and origins (its Jacobian), kept with its tool point
    Z, O, A = np.empty((N, n, 3)), np.empty((N, n, 3)), np.empty((3, 4))
    for j in range(N):
        _tool_point(q, j, T_parent_joint, axes, T_last_tool, tool, Z, O, A)
    J = np.empty((3, n))
    lam2 = damping * damping
    bmu = -1
    for t in range(target.shape[0]):
        x0, x1, x2 = target[t, 0], target[t, 1], target[t, 2]
        best = np.inf
        bmu = 0
        for j in range(N):
            d0 = x0 - tool[j, 0]
            d1 = x1 - tool[j, 1]
            d2 = x2 - tool[j, 2]
            d = d0 * d0 + d1 * d1 + d2 * d2
            if d < best:
                best = d
                bmu = j
        i0, i1, j0, j1 = _window(bmu, radius[t], gaussian, rows, cols)
        for i in range(i0, i1):
            for jj in range(j0, j1):
                j = i * cols + jj
                h = _lattice_weight(grid, j, bmu, radius[t], alpha[t], euclidean, gaussian)
                if h <= 0.0:
                    continue
                e0 = h * (x0 - tool[j, 0])
                e1 = h * (x1 - tool[j, 1])
                e2 = h * (x2 - tool[j, 2])
                # J = [z_k x (p - o_k)], and the 3 x 3 system (J J^T + lam^2 I) y = e
                a00 = lam2
                a01 = 0.0
                a02 = 0.0
                a11 = lam2
                a12 = 0.0
                a22 = lam2
                for k in range(n):
                    dx = tool[j, 0] - O[j, k, 0]
                    dy = tool[j, 1] - O[j, k, 1]
                    dz = tool[j, 2] - O[j, k, 2]
                    c0 = Z[j, k, 1] * dz - Z[j, k, 2] * dy
                    c1 = Z[j, k, 2] * dx - Z[j, k, 0] * dz
                    c2 = Z[j, k, 0] * dy - Z[j, k, 1] * dx
                    J[0, k], J[1, k], J[2, k] = c0, c1, c2
                    a00 += c0 * c0
                    a01 += c0 * c1
                    a02 += c0 * c2
                    a11 += c1 * c1
                    a12 += c1 * c2
                    a22 += c2 * c2
                # Cholesky of the symmetric positive definite 3 x 3
                l00 = math.sqrt(a00)
                l10 = a01 / l00
                l20 = a02 / l00
                l11 = math.sqrt(a11 - l10 * l10)
                l21 = (a12 - l20 * l10) / l11
                l22 = math.sqrt(a22 - l20 * l20 - l21 * l21)
                w0 = e0 / l00
                w1 = (e1 - l10 * w0) / l11
                w2 = (e2 - l20 * w0 - l21 * w1) / l22
                y2 = w2 / l22
                y1 = (w1 - l21 * y2) / l11
                y0 = (w0 - l10 * y1 - l20 * y2) / l00
                for k in range(n):
                    v = q[j, k] + J[0, k] * y0 + J[1, k] * y1 + J[2, k] * y2
                    q[j, k] = min(max(v, lower[k]), upper[k])
                _tool_point(q, j, T_parent_joint, axes, T_last_tool, tool, Z, O, A)
    return bmu


def train_general_reference(
    q: np.ndarray,
    grid: np.ndarray,
    chain: object,
    lower: np.ndarray,
    upper: np.ndarray,
    target: np.ndarray,
    radius: np.ndarray,
    alpha: np.ndarray,
    euclidean: bool,
    gaussian: bool,
    damping: float,
) -> np.ndarray:
    """Plain-numpy reference of :func:`train_general` (vectorised over the moving neurons, the
    chain's own batched ``jacobian`` and ``tool_position``); returns the new ``q (N, n)`` (the
    input is not changed)."""
    q = q.copy()
    lam2 = damping * damping
    p = chain.tool_position(q)
    for t in range(len(target)):
        e = target[t] - p  # (N, 3)
        b = int(np.argmin(np.sum(e * e, axis=1)))
        h = neighbourhood_weights(grid, b, radius[t], alpha[t], euclidean, gaussian)
        moving = np.flatnonzero(h > 0.0)
        J = chain.jacobian(q[moving])[:, :3, :]  # (k, 3, n)
        A = J @ J.transpose(0, 2, 1) + lam2 * np.eye(3)
        y = np.linalg.solve(A, (h[moving, None] * e[moving])[:, :, None])  # (k, 3, 1)
        dq = (J.transpose(0, 2, 1) @ y)[:, :, 0]
        q[moving] = np.clip(q[moving] + dq, lower, upper)
        p[moving] = chain.tool_position(q[moving])
    return q


def neighbourhood_weights(
    grid: np.ndarray, bmu: int, radius: float, alpha: float, euclidean: bool, gaussian: bool
) -> np.ndarray:
    """Update fraction h_j of every neuron when ``bmu`` wins, (N,) (numpy twin of
    ``_lattice_weight``): hard ``alpha`` within lattice distance ``radius``, Gaussian
    ``alpha exp(-d^2 / 2 radius^2)`` within ``3 radius``; ``radius = 0``: the BMU only."""
    dij = np.abs(grid - grid[bmu])
    d = np.sqrt(np.sum(dij * dij, axis=1)) if euclidean else dij.max(axis=1)
    h = np.where(d <= radius, alpha, 0.0)
    if gaussian:
        near = d <= 3.0 * radius
        h = np.zeros_like(d)
        h[near] = alpha * np.exp(-0.5 * (d[near] / radius) ** 2) if radius > 0.0 else alpha
    h[d == 0.0] = alpha
    return h


def _representative_np(
    q: np.ndarray, current: np.ndarray, lower: float, upper: float
) -> np.ndarray:
    """Numpy twin of ``_representative`` (element-wise)."""
    d = q - current
    q = current + (d - 2.0 * np.pi * np.floor((d + np.pi) / (2.0 * np.pi)))
    down = (q > upper) & (q - 2.0 * np.pi >= lower)
    up = ~down & (q < lower) & (q + 2.0 * np.pi <= upper)
    return q - 2.0 * np.pi * down + 2.0 * np.pi * up


def _exact_wrist_step_np(
    th: np.ndarray,
    wrist: np.ndarray,
    h: np.ndarray,
    lengths: np.ndarray,
    L0: float,
    lower: np.ndarray,
    upper: np.ndarray,
    x: np.ndarray,
) -> np.ndarray:
    """Numpy twin of ``_exact_wrist_step`` for the ``k`` moving neurons: ``th (k, 3)`` updated
    in place where a branch is inside the limits; returns those ``(k,) bool``."""
    L1, L2 = float(lengths[0]), float(lengths[1])
    dr = wrist[:, 0] + h * (x[0] - wrist[:, 0])
    dz = wrist[:, 1] + h * (x[1] - wrist[:, 1]) - L0
    c = (dr * dr + dz * dz - L1 * L1 - L2 * L2) / (2.0 * L1 * L2)
    c = np.clip(c, *elbow_cosine_range(float(lower[1]), float(upper[1])))
    cum = np.cumsum(th[:, :2], axis=1)
    down = np.sin(cum[:, 1]) * np.cos(cum[:, 0]) - np.cos(cum[:, 1]) * np.sin(cum[:, 0]) < 0.0
    sign = np.where(down, -1.0, 1.0)  # the neuron's own branch first
    elbow, sin_elbow = sign * np.arccos(c), sign * np.sqrt(1.0 - c * c)
    done = np.zeros(len(th), dtype=bool)
    for _ in range(2):
        a, b = L1 + L2 * c, L2 * sin_elbow
        t1 = np.arctan2(dr * a - dz * b, dz * a + dr * b)
        t1 = _representative_np(t1, th[:, 0], lower[0], upper[0])
        t2 = _representative_np(elbow, th[:, 1], lower[1], upper[1])
        ok = ~done & (np.abs(t1 - np.clip(t1, lower[0], upper[0])) <= 1e-12)
        ok &= np.abs(t2 - np.clip(t2, lower[1], upper[1])) <= 1e-12
        th[ok, 0] = np.clip(t1[ok], lower[0], upper[0])
        th[ok, 1] = np.clip(t2[ok], lower[1], upper[1])
        done |= ok
        elbow, sin_elbow = -elbow, -sin_elbow  # the other branch
    return done


def train_planar_reference(
    theta: np.ndarray,
    grid: np.ndarray,
    lengths: np.ndarray,
    L0: float,
    lower: np.ndarray,
    upper: np.ndarray,
    target_wrist: np.ndarray,
    target_phi: np.ndarray,
    radius: np.ndarray,
    alpha: np.ndarray,
    euclidean: bool,
    gaussian: bool,
    damping: float,
    orient: bool,
    exact: bool,
) -> np.ndarray:
    """Plain-numpy reference of :func:`train_planar` (vectorised over neurons); returns the new
    ``theta (N, m)`` (the input is not changed). Same arguments, no wrist cache."""
    theta = theta.copy()
    nw = theta.shape[1] - 1
    exact = exact and nw == 2
    lam2 = damping * damping
    for t in range(target_wrist.shape[0]):
        cum = np.cumsum(theta[:, :nw], axis=1)  # (N, m-1)
        wrist = np.zeros((len(theta), 2))
        wrist[:, 1] = L0
        for k in range(nw):  # summed link by link, as the kernel does
            wrist[:, 0] += lengths[k] * np.sin(cum[:, k])
            wrist[:, 1] += lengths[k] * np.cos(cum[:, k])
        e = target_wrist[t] - wrist  # (N, 2)
        b = int(np.argmin(np.sum(e * e, axis=1)))
        h = neighbourhood_weights(grid, b, radius[t], alpha[t], euclidean, gaussian)
        moving = h > 0.0
        th = theta[moving]
        done = np.zeros(len(th), dtype=bool)
        if exact:
            done = _exact_wrist_step_np(
                th, wrist[moving], h[moving], lengths, L0, lower, upper, target_wrist[t]
            )
        c = np.cumsum(th[:, :nw], axis=1)
        Jr = np.cumsum((lengths[:nw] * np.cos(c))[:, ::-1], axis=1)[:, ::-1]
        Jz = -np.cumsum((lengths[:nw] * np.sin(c))[:, ::-1], axis=1)[:, ::-1]
        J = np.stack([Jr, Jz], axis=1)  # (k, 2, m-1)
        A = J @ J.transpose(0, 2, 1) + lam2 * np.eye(2)
        y = np.linalg.solve(A, (h[moving, None] * e[moving])[:, :, None])[:, :, 0]
        dls = np.clip(th[:, :nw] + np.einsum("kij,ki->kj", J, y), lower[:nw], upper[:nw])
        th[~done, :nw] = dls[~done]
        if orient:
            err = target_phi[t] - th.sum(axis=1)
            goal = th[:, nw] + err - 2.0 * np.pi * np.floor((err + np.pi) / (2.0 * np.pi))
            down = (goal > upper[nw]) & (goal - 2.0 * np.pi >= lower[nw])
            up = ~down & (goal < lower[nw]) & (goal + 2.0 * np.pi <= upper[nw])
            goal = np.clip(goal - 2.0 * np.pi * down + 2.0 * np.pi * up, lower[nw], upper[nw])
            moved = th[:, nw] + h[moving] * (goal - th[:, nw])
            th[:, nw] = np.minimum(np.maximum(moved, lower[nw]), upper[nw])
        theta[moving] = th
    return theta


@kernel()
def _argsort(values: np.ndarray) -> np.ndarray:
    """Indices that sort ``values (N,)`` ascending, equal values in index order and NaN last
    (a bottom-up merge sort: ``np.argsort(kind="mergesort")``)."""
    n = values.shape[0]
    order = np.arange(n)
    scratch = np.empty(n, dtype=np.int64)
    width = 1
    while width < n:
        for start in range(0, n, 2 * width):
            mid = min(start + width, n)
            end = min(start + 2 * width, n)
            i, j = start, mid
            for k in range(start, end):
                take_left = i < mid
                if take_left and j < end:
                    vl = values[order[i]]
                    vr = values[order[j]]
                    take_left = not (vr < vl or (vl != vl and vr == vr))  # NaN is largest
                if take_left:
                    scratch[k] = order[i]
                    i += 1
                else:
                    scratch[k] = order[j]
                    j += 1
        order, scratch = scratch, order
        width *= 2
    return order


@_helper()
def _offer(dist: float, j: int, best: np.ndarray, index: np.ndarray) -> None:
    """Point j at squared distance ``dist`` into the two best so far (``best (2,)``, ``index
    (2,)``), equal distances going to the lower index (a point offered again changes
    nothing)."""
    if j == index[0] or j == index[1]:
        return
    if dist < best[0] or (dist == best[0] and j < index[0]):
        best[1], index[1] = best[0], index[0]
        best[0], index[0] = dist, j
    elif dist < best[1] or (dist == best[1] and j < index[1]):
        best[1], index[1] = dist, j


@_helper()
def _search_left(key: np.ndarray, x: float, left: int, right: int) -> int:
    """The first place in ``key[left:right]`` (sorted) whose key is >= x (np.searchsorted's
    side "left"; ``right`` if none)."""
    while left < right:
        mid = (left + right) // 2
        if key[mid] < x:
            left = mid + 1
        else:
            right = mid
    return left


@_helper()
def _strip_scan(
    strip: int, first: np.ndarray, ykey: np.ndarray, yorder: np.ndarray, x1: float,
    xgap2: float, queries: np.ndarray, s: int, points: np.ndarray, best: np.ndarray,
    index: np.ndarray,
) -> None:
    """Offer query s the points of one strip (``ykey, yorder[first[strip]:first[strip + 1]]``,
    sorted by the second coordinate), outward from x1 on both sides, each side stopping once
    ``xgap2`` (the squared gap to the strip) plus the squared gap along the strip exceeds the
    second-best distance."""
    a = first[strip]
    b = first[strip + 1]
    left = _search_left(ykey, x1, a, b)
    for m in range(left - 1, a - 1, -1):
        gap = x1 - ykey[m]
        if xgap2 + gap * gap > best[1]:
            break
        j = yorder[m]
        _offer(squared_distance(queries, s, points, j), j, best, index)
    for m in range(left, b):
        gap = ykey[m] - x1
        if xgap2 + gap * gap > best[1]:
            break
        j = yorder[m]
        _offer(squared_distance(queries, s, points, j), j, best, index)


@kernel(nogil=True)
def two_nearest(points: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The nearest and second-nearest of ``points (N, d)`` to each of ``queries (K, d)``:
    ``(b1 (K,), b2 (K,))`` flat indices (b2 = -1 when N = 1), equal distances going to the
    lower index, exactly as a scan of every point in index order gives them.

    The points are cut into about sqrt(N) strips of equal count along the coordinate in which
    they spread most, each strip sorted along the next widest; a query visits the strips
    outward from its own, nearest first, and in each the points outward from its place,
    stopping wherever the gaps alone exceed its second-best distance: a few dozen distances per
    query instead of N, however unevenly the lattice lies (the evaluation samples grow with the
    lattice, 4 per neuron). Points of one coordinate, or with a coordinate that is not finite,
    are searched along one sorted axis instead (:func:`_two_nearest_sorted`)."""
    N, d = points.shape
    if d < 2 or N < 4:
        return _two_nearest_sorted(points, queries)
    a0, a1 = 0, 1
    w0, w1 = -1.0, -1.0
    for k in range(d):
        low = np.inf
        high = -np.inf
        for i in range(N):
            low = min(low, points[i, k])
            high = max(high, points[i, k])
        span = high - low
        if not (span < np.inf):  # inf or NaN
            return _two_nearest_sorted(points, queries)
        if span > w0:
            a1, w1 = a0, w0
            a0, w0 = k, span
        elif span > w1:
            a1, w1 = k, span
    n = max(1, int(math.sqrt(N)))
    key = np.empty(N)
    for i in range(N):
        key[i] = points[i, a0]
    xorder = _argsort(key)
    first = np.empty(n + 1, dtype=np.int64)
    xmin = np.empty(n)
    xmax = np.empty(n)
    ykey = np.empty(N)
    yorder = np.empty(N, dtype=np.int64)
    for strip in range(n):
        a = strip * N // n
        b = (strip + 1) * N // n
        first[strip] = a
        xmin[strip] = points[xorder[a], a0]
        xmax[strip] = points[xorder[b - 1], a0]
        sub = np.empty(b - a)
        for m in range(a, b):
            sub[m - a] = points[xorder[m], a1]
        order = _argsort(sub)
        for m in range(b - a):
            yorder[a + m] = xorder[a + order[m]]
            ykey[a + m] = sub[order[m]]
    first[n] = N
    K = queries.shape[0]
    b1 = np.empty(K, dtype=np.int64)
    b2 = np.empty(K, dtype=np.int64)
    best = np.empty(2)
    index = np.empty(2, dtype=np.int64)
    for s in range(K):
        x0 = queries[s, a0]
        x1 = queries[s, a1]
        best[0], best[1] = np.inf, np.inf
        index[0], index[1] = -1, -1
        if s > 0:  # the last query's two first: queries in order along a path are near
            for j in (b1[s - 1], b2[s - 1]):
                if j >= 0:
                    _offer(squared_distance(queries, s, points, j), j, best, index)
        left = 0  # the first strip whose smallest key is > x0, less one: x0's strip
        right = n
        while left < right:
            mid = (left + right) // 2
            if xmin[mid] <= x0:
                left = mid + 1
            else:
                right = mid
        lo = left - 1
        hi = left
        while lo >= 0 or hi < n:
            gap_lo = max(x0 - xmax[lo], 0.0) if lo >= 0 else np.inf
            gap_hi = max(xmin[hi] - x0, 0.0) if hi < n else np.inf
            if lo >= 0 and (hi >= n or not gap_hi < gap_lo):
                gap, strip = gap_lo, lo
                lo -= 1
            else:
                gap, strip = gap_hi, hi
                hi += 1
            if gap * gap > best[1]:
                break  # every strip left on either side is farther than the second best
            _strip_scan(strip, first, ykey, yorder, x1, gap * gap, queries, s, points, best,
                        index)  # fmt: skip
        b1[s], b2[s] = index[0], index[1]
    return b1, b2


@_helper()
def _two_nearest_sorted(
    points: np.ndarray, queries: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`two_nearest` along one axis: the points are sorted along the coordinate in
    which the queries spread most; each query scans outward from its place in that order and
    stops on each side once the coordinate gap alone exceeds its second-best distance."""
    N = points.shape[0]
    K = queries.shape[0]
    axis = 0
    widest = -1.0
    for k in range(queries.shape[1]):
        low = np.inf
        high = -np.inf
        for s in range(K):
            low = min(low, queries[s, k])
            high = max(high, queries[s, k])
        span = high - low if K else 0.0
        if span > widest:
            widest = span
            axis = k
    # plain loops instead of np.argsort, fancy indexing and np.searchsorted: the same result,
    # and numba compiles them in a fraction of the time of its generic sort and take
    key = np.empty(N)
    for i in range(N):
        key[i] = points[i, axis]
    order = _argsort(key)
    for i in range(N):
        key[i] = points[order[i], axis]
    b1 = np.empty(K, dtype=np.int64)
    b2 = np.empty(K, dtype=np.int64)
    for s in range(K):
        x = queries[s, axis]
        d1 = np.inf
        d2 = np.inf
        i1 = -1
        i2 = -1
        left = _search_left(key, x, 0, N)
        lo = left - 1  # the next point to the left
        hi = lo + 1  # and to the right
        while lo >= 0 or hi < N:
            gap_lo = x - key[lo] if lo >= 0 else np.inf
            gap_hi = key[hi] - x if hi < N else np.inf
            # the nearer side, the left one on a tie or where a gap is NaN (an infinite point
            # at an infinite query): never past either end
            if lo >= 0 and (hi >= N or not gap_hi < gap_lo):
                gap, j = gap_lo, order[lo]
                lo -= 1
            else:
                gap, j = gap_hi, order[hi]
                hi += 1
            if gap * gap > d2:
                break  # every point left on either side is farther than the second best
            dist = squared_distance(queries, s, points, j)
            if dist < d1 or (dist == d1 and j < i1):
                d2, i2 = d1, i1
                d1, i1 = dist, j
            elif dist < d2 or (dist == d2 and j < i2):
                d2, i2 = dist, j
        b1[s] = i1
        b2[s] = i2
    return b1, b2


def lattice_metrics_part_numpy(
    w_neuron: np.ndarray,
    tip_neuron: np.ndarray,
    w_target: np.ndarray,
    tip_target: np.ndarray,
    grid: np.ndarray,
    start: int,
    stop: int,
    wins: np.ndarray,
    sums: np.ndarray,
    bmus: np.ndarray,
) -> None:
    """Samples ``start .. stop-1`` of a lattice's metrics: adds to ``wins (N,)`` the samples
    each neuron wins and to ``sums (2,)`` their tip distances to their BMUs (m) and their
    topographic faults (first and second BMU not 8-neighbours on the lattice ``grid (N, 2)``),
    and sets ``bmus[start:stop]`` (of ``(K,)``) to their BMUs, in sample order, so that the
    parts taken in order give one call's numbers to the bit. The numbers of
    :func:`somik._metrics_kernels.lattice_metrics_part` to the bit, for small lattices (it
    makes the ``(stop - start, N)`` matrix of squared distances): each squared distance
    summed coordinate by coordinate in order, the BMU the first of equal distances and the
    second BMU the first of the others (a scan's ties), a NaN or infinite distance never a BMU
    (-1 when none is finite, which, as in the kernel, counts the win for the last neuron), and
    the tip distances added one by one in sample order."""
    queries = w_target[start:stop]
    K = queries.shape[0]
    d = np.zeros((K, w_neuron.shape[0]))
    for k in range(queries.shape[1]):
        e = queries[:, k, None] - w_neuron[None, :, k]
        d += e * e
    d[~(d < np.inf)] = np.inf  # NaN: never smaller than the best so far
    rows = np.arange(K)
    first = d.argmin(axis=1)
    found = d[rows, first] < np.inf
    d[rows, first] = np.inf
    second = d.argmin(axis=1)
    second = np.where(found & (d[rows, second] < np.inf), second, -1)
    first = np.where(found, first, -1)
    bmus[start:stop] = first
    np.add.at(wins, first, 1)
    tips = tip_target[start:stop]
    dist = np.zeros(K)
    for k in range(tips.shape[1]):
        e = tips[:, k] - tip_neuron[first, k]
        dist += e * e
    total = float(sums[0])
    for value in np.sqrt(dist).tolist():  # in order, as the kernel adds them
        total += value
    sums[0] = total
    b1, b2 = grid[first], grid[second]
    apart = np.maximum(np.abs(b1[:, 0] - b2[:, 0]), np.abs(b1[:, 1] - b2[:, 1])) > 1.0
    sums[1] += float(np.count_nonzero(apart & (second >= 0)))


@kernel()
def nearest(points: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Index of the nearest of ``samples (K, d)`` to each of ``points (N, d)``: (N,) int."""
    out = np.empty(points.shape[0], dtype=np.int64)
    for j in range(points.shape[0]):
        best = np.inf
        for s in range(samples.shape[0]):
            dist = 0.0
            for k in range(points.shape[1]):
                e = points[j, k] - samples[s, k]
                dist += e * e
            if dist < best:
                best = dist
                out[j] = s
    return out
