"""Exact-to-a-certificate Earth Mover's Distance between equal-size point sets.

EMD(X, Y) = min over permutations s of (1/N) sum_i |x_i - y_s(i)| (Euclidean,
not squared): a linear assignment problem. :func:`emd_assignment` solves it by
Bertsekas' auction algorithm with epsilon scaling (compiled with numba) on a
sparse candidate graph (each point's k nearest neighbours in the other set,
plus the edges the certificate below asks for), and proves the result with a
dual bound that takes every pair into account (its minima are exact, found
through a grid without visiting all N^2 pairs; see ``_certify``):

- the auction ends with prices p_j and an assignment in which every point's
  match is within epsilon of its best value ``c_ij + p_j``;
- u_i = min_j (c_ij + p_j) over *all* j and v_j = -p_j are feasible duals of the
  assignment LP (u_i + v_j <= c_ij), so ``lower = (sum u + sum v) / N`` is a
  lower bound of the optimum;
- if the gap to the assignment's value is larger than the auction's own
  guarantee, some point has a better match outside the graph: those edges are
  added and the auction resumes from its prices.

When the sets are far apart (a structured cloud moved by decimetres: what weak
entries are scored on) the optimal edges are far down every kNN list and the
sparse auction price-wars through many certificate rounds. ``emd_assignment``
then takes a dense path (``_dense_assignment``): the same auction on the whole
N x N distance matrix, started from the prices of the problem solved exactly at a
coarse scale (``_coarse_prices``, POT's network simplex on grid cells), certified
after every phase by the exact row minima. It is chosen up front when the
centroids are far apart, and otherwise once the sparse auction has spent its bid
budget.

The value returned is that of a real permutation (an upper bound) and
``lower`` certifies it: ``value - lower`` is at most ``rel_tol * value``
(default 1e-4) unless the certificate says otherwise, and it is always reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

try:
    import numba as _nb
except ImportError:  # pragma: no cover - numba is a core dependency
    _nb = None

__all__ = ["EMD_PATHS", "EMDResult", "emd_assignment", "emd_solver"]

#: epsilon-scaling factor between auction phases
_THETA = 10.0
#: the paths :func:`emd_assignment` may take (``EMDResult.method``)
EMD_PATHS = ("sparse", "dense", "rows")


@dataclass
class EMDResult:
    """An assignment and its certificate.

    Attributes:
        value: mean matched distance of ``perm`` [units of the input].
        lower: a proven lower bound of the optimal mean distance.
        perm: ``perm[i]`` is the point of Y matched to point i of X, shape (N,).
        edges: candidate edges the auction used.
        rounds: certificate rounds of the sparse path (1 when the first candidate
            graph sufficed), epsilon phases of the dense path.
        method: ``"sparse"``, ``"dense"`` or ``"rows"`` (dense without the cost
            matrix), the path that produced the result.
        bids: auction bids made by that path.
    """

    value: float
    lower: float
    perm: np.ndarray
    edges: int
    rounds: int
    method: str = "sparse"
    bids: int = 0

    @property
    def gap(self) -> float:
        """Certified relative gap ``(value - lower) / value`` (0 when value is 0)."""
        return 0.0 if self.value <= 0 else max(0.0, (self.value - self.lower) / self.value)


def _jit(**kw):
    if _nb is None:  # pragma: no cover
        raise ImportError("benchmarks.emd needs numba: pip install numba")
    return _nb.njit(cache=True, **kw)


@_jit()
def _bidders(assign):
    """A stack of the unassigned persons (the lowest index on top) and its height."""
    n = assign.shape[0]
    stack = np.empty(n, dtype=np.int64)
    top = 0
    for i in range(n - 1, -1, -1):
        if assign[i] < 0:
            stack[top] = i
            top += 1
    return stack, top


@_jit()
def _take(i, bj, raise_by, prices, assign, owner, stack, top):
    """Person i takes object bj, whose price rises by ``raise_by``; its previous
    owner, if any, is pushed on the stack. Returns the new stack height."""
    prices[bj] += raise_by
    old = owner[bj]
    owner[bj] = i
    assign[i] = bj
    if old >= 0:
        assign[old] = -1
        stack[top] = old
        top += 1
    return top


@_jit()
def _auction(ptr, idx, cost, prices, eps, max_bids, assign, owner, reset):
    """Gauss-Seidel forward auction, min-cost form, on a CSR candidate graph.

    Persons (rows) are the points of X, objects the points of Y. Person i bids for
    the object j minimizing c_ij + p_j, raising p_j by the margin to its second
    best plus eps. With ``reset`` false, only the unassigned persons start bidding
    (the others keep their objects). Returns the number of bids, or -1 when max_bids was exceeded
    (the graph has no perfect matching, or prices are far from converged)."""
    n = assign.shape[0]
    if reset:
        for i in range(n):
            assign[i] = -1
        for j in range(n):
            owner[j] = -1
    stack, top = _bidders(assign)
    bids = 0
    while top > 0:
        top -= 1
        i = stack[top]
        best = np.inf
        second = np.inf
        bj = -1
        for e in range(ptr[i], ptr[i + 1]):
            j = idx[e]
            v = cost[e] + prices[j]
            if v < best:
                second = best
                best = v
                bj = j
            elif v < second:
                second = v
        if bj < 0:
            return -1
        if second == np.inf:
            second = best + 1e3 * eps + 1.0
        top = _take(i, bj, second - best + eps, prices, assign, owner, stack, top)
        bids += 1
        if bids > max_bids:
            return -1
    return bids


@_jit(parallel=True, fastmath={"nnan", "ninf", "nsz", "reassoc", "contract"})
def _certify(x, y, prices, current, eps, best_v, extra, rows, pmin, h, lo, dims, start, order):
    """Pass over the pairs of the given rows: best_v[i] = min_j (|x_i - y_j| + p_j),
    and in extra[i] up to extra.shape[1] objects j with |x_i - y_j| + p_j <
    current[i] - eps (-1 where fewer): the edges that the candidate graph misses.

    Exact without visiting all N^2 pairs: prices are at least ``pmin``, so an object
    farther than ``R_i = current[i] - pmin`` from x_i has a value of at least
    ``current[i]``, which person i's own object attains. Only the grid cells
    (``_grid_build``'s, over y) that meet the box of half-width R_i (a hair wider,
    for rounding) are visited. The minimum is a reduction that the compiler may
    reorder (exact: a minimum does not round); square roots stay exact."""
    m = extra.shape[1]
    for r in _nb.prange(rows.shape[0]):
        i = rows[r]
        xi0, xi1, xi2 = x[i, 0], x[i, 1], x[i, 2]
        bv = current[i]
        rad = (current[i] - pmin) * (1.0 + 1e-9) + 1e-300
        a0 = min(max(int(math.floor((xi0 - rad - lo[0]) / h)), 0), dims[0] - 1)
        a1 = min(max(int(math.floor((xi0 + rad - lo[0]) / h)), 0), dims[0] - 1)
        b0 = min(max(int(math.floor((xi1 - rad - lo[1]) / h)), 0), dims[1] - 1)
        b1 = min(max(int(math.floor((xi1 + rad - lo[1]) / h)), 0), dims[1] - 1)
        c0 = min(max(int(math.floor((xi2 - rad - lo[2]) / h)), 0), dims[2] - 1)
        c1 = min(max(int(math.floor((xi2 + rad - lo[2]) / h)), 0), dims[2] - 1)
        for t in range(m):
            extra[i, t] = -1
        limit = current[i] - eps
        found = 0
        for ax in range(a0, a1 + 1):
            for ay in range(b0, b1 + 1):
                base = (ax * dims[1] + ay) * dims[2]
                for t in range(start[base + c0], start[base + c1 + 1]):
                    j = order[t]
                    d0 = xi0 - y[j, 0]
                    d1 = xi1 - y[j, 1]
                    d2 = xi2 - y[j, 2]
                    v = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + prices[j]
                    bv = min(bv, v)
                    if v < limit and found < m:  # a better match outside the graph (rare)
                        extra[i, found] = j
                        found += 1
        best_v[i] = bv


@_jit()
def _greedy(order, rows, cols, n, assign, owner):
    """Greedy matching along edges sorted by cost; returns the number matched."""
    for i in range(n):
        assign[i] = -1
        owner[i] = -1
    matched = 0
    for e in order:
        i = rows[e]
        j = cols[e]
        if assign[i] < 0 and owner[j] < 0:
            assign[i] = j
            owner[j] = i
            matched += 1
    return matched


@_jit()
def _grid_build(y, h, lo, dims):
    n = y.shape[0]
    nc = dims[0] * dims[1] * dims[2]
    cell = np.empty(n, np.int64)
    for j in range(n):
        cx = min(int((y[j, 0] - lo[0]) / h), dims[0] - 1)
        cy = min(int((y[j, 1] - lo[1]) / h), dims[1] - 1)
        cz = min(int((y[j, 2] - lo[2]) / h), dims[2] - 1)
        cell[j] = (cx * dims[1] + cy) * dims[2] + cz
    start = np.zeros(nc + 1, np.int64)
    for j in range(n):
        start[cell[j] + 1] += 1
    for c in range(nc):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for j in range(n):
        order[fill[cell[j]]] = j
        fill[cell[j]] += 1
    return start, order

@_jit(parallel=True)
def _grid_knn(x, y, k, h, lo, dims, start, order, out_j, out_d):
    n = x.shape[0]
    for i in _nb.prange(n):
        bd = np.full(k, np.inf)
        bj = np.full(k, -1, np.int64)
        cx = min(max(int((x[i, 0] - lo[0]) / h), 0), dims[0] - 1)
        cy = min(max(int((x[i, 1] - lo[1]) / h), 0), dims[1] - 1)
        cz = min(max(int((x[i, 2] - lo[2]) / h), 0), dims[2] - 1)
        r = 0
        maxr = max(dims[0], max(dims[1], dims[2]))
        while r <= maxr:
            # the cells on the shell at Chebyshev radius r around the query's cell
            for ax in range(cx - r, cx + r + 1):
                if ax < 0 or ax >= dims[0]:
                    continue
                for ay in range(cy - r, cy + r + 1):
                    if ay < 0 or ay >= dims[1]:
                        continue
                    for az in range(cz - r, cz + r + 1):
                        if az < 0 or az >= dims[2]:
                            continue
                        if max(abs(ax - cx), max(abs(ay - cy), abs(az - cz))) != r:
                            continue
                        c = (ax * dims[1] + ay) * dims[2] + az
                        for t in range(start[c], start[c + 1]):
                            j = order[t]
                            d0 = x[i, 0] - y[j, 0]
                            d1 = x[i, 1] - y[j, 1]
                            d2 = x[i, 2] - y[j, 2]
                            d = d0 * d0 + d1 * d1 + d2 * d2
                            if d < bd[k - 1]:
                                p = k - 1
                                while p > 0 and bd[p - 1] > d:
                                    bd[p] = bd[p - 1]
                                    bj[p] = bj[p - 1]
                                    p -= 1
                                bd[p] = d
                                bj[p] = j
            # every point not yet seen lies beyond this shell, at least r * h away
            if bj[k - 1] >= 0 and bd[k - 1] <= (r * h) ** 2:
                break
            r += 1
        for t in range(k):
            out_j[i, t] = bj[t]
            out_d[i, t] = math.sqrt(bd[t])

def _knn(x: np.ndarray, y: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, tuple]:
    """The k nearest points of y to each point of x (ids, distances), exact, through a
    uniform grid of about k points per cell, searched in shells of cells (numba); and
    the grid (cell size, origin, dims, cell starts, point order) for ``_certify``."""
    n = len(y)
    k = min(k, n)
    lo = np.minimum(x.min(0), y.min(0))
    hi = np.maximum(x.max(0), y.max(0))
    ext = np.maximum(hi - lo, 1e-9 * max(float((hi - lo).max()), 1e-300))
    h = float((np.prod(ext) * k / n) ** (1 / 3))
    if not h > 0:  # every point at one spot: the volume underflows; one cell holds all
        h = float(ext.max())
    dims = np.maximum(1, np.ceil(ext / h).astype(np.int64))
    start, order = _grid_build(y, h, lo, dims)
    out_j = np.empty((len(x), k), np.int64)
    out_d = np.empty((len(x), k))
    _grid_knn(x, y, k, h, lo, dims, start, order, out_j, out_d)
    return out_j, out_d, (h, lo, dims, start, order)


@_jit()
def _csr(x, y, rows, cols):
    """CSR arrays (ptr, idx, cost) of the unique edges (rows[e], cols[e])."""
    n = x.shape[0]
    ptr = np.zeros(n + 1, dtype=np.int64)
    for e in range(rows.shape[0]):
        ptr[rows[e] + 1] += 1
    for i in range(n):
        ptr[i + 1] += ptr[i]
    fill = ptr[:-1].copy()
    idx = np.empty(rows.shape[0], dtype=np.int64)
    for e in range(rows.shape[0]):
        idx[fill[rows[e]]] = cols[e]
        fill[rows[e]] += 1
    # drop repeated edges within each row
    mark = np.full(n, -1, dtype=np.int64)
    out_ptr = np.zeros(n + 1, dtype=np.int64)
    out_idx = np.empty(rows.shape[0], dtype=np.int64)
    cost = np.empty(rows.shape[0], dtype=np.float64)
    m = 0
    for i in range(n):
        for e in range(ptr[i], ptr[i + 1]):
            j = idx[e]
            if mark[j] != i:
                mark[j] = i
                out_idx[m] = j
                d0 = x[i, 0] - y[j, 0]
                d1 = x[i, 1] - y[j, 1]
                d2 = x[i, 2] - y[j, 2]
                cost[m] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                m += 1
        out_ptr[i + 1] = m
    return out_ptr, out_idx[:m], cost[:m]


@_jit(parallel=True)
def _dense_costs(x, y, out):
    """out[i, j] = |x_i - y_j| (float64), all N^2 pairs."""
    for i in _nb.prange(x.shape[0]):
        for j in range(y.shape[0]):
            d0 = x[i, 0] - y[j, 0]
            d1 = x[i, 1] - y[j, 1]
            d2 = x[i, 2] - y[j, 2]
            out[i, j] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@_jit(inline="always")
def _best_two(row, prices):
    """The best object j of ``row + prices`` and its margin to the second best."""
    best = np.inf
    second = np.inf
    bj = -1
    for j in range(row.shape[0]):
        v = row[j] + prices[j]
        if v < second:  # rare once the first few are seen: a cheap, predictable branch
            if v < best:
                second = best
                best = v
                bj = j
            else:
                second = v
    return bj, second - best


@_jit()
def _auction_dense(c, prices, eps, max_bids, assign, owner):
    """The Gauss-Seidel auction of ``_auction`` on the dense cost matrix ``c`` (N, N):
    every bid scans its person's whole row, so no edge is ever missing. Only the
    unassigned persons bid. Returns the number of bids, or -1 past max_bids."""
    stack, top = _bidders(assign)
    bids = 0
    while top > 0:
        top -= 1
        i = stack[top]
        bj, raise_by = _best_two(c[i], prices)
        top = _take(i, bj, raise_by + eps, prices, assign, owner, stack, top)
        bids += 1
        if bids > max_bids:
            return -1
    return bids


@_jit(parallel=True)
def _dense_row_min(c, prices, best):
    """best[i] = min_j (c_ij + p_j) over all N^2 pairs."""
    for i in _nb.prange(c.shape[0]):
        row = c[i]
        b = np.inf
        for j in range(c.shape[1]):
            b = min(b, row[j] + prices[j])
        best[i] = b


@_jit(inline="always")
def _dist(a0, a1, a2, b0, b1, b2):
    """|a - b| of two points given by their coordinates."""
    d0 = a0 - b0
    d1 = a1 - b1
    d2 = a2 - b2
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@_jit()
def _auction_rows(x, yt, prices, eps, max_bids, assign, owner, row):
    """The auction of ``_auction_dense`` without the cost matrix: each bid computes its
    person's row |x_i - y_j| into ``row`` (N,) from the coordinates (``yt``:
    y transposed, (3, N), so the pass vectorizes), then picks its best two. Memory
    O(N) instead of 8 N^2 bytes; the same bids, values and prices as on the matrix."""
    n = assign.shape[0]
    stack, top = _bidders(assign)
    bids = 0
    y0, y1, y2 = yt[0], yt[1], yt[2]
    while top > 0:
        top -= 1
        i = stack[top]
        a0, a1, a2 = x[i, 0], x[i, 1], x[i, 2]
        for j in range(n):
            row[j] = _dist(a0, a1, a2, y0[j], y1[j], y2[j])
        bj, raise_by = _best_two(row, prices)
        top = _take(i, bj, raise_by + eps, prices, assign, owner, stack, top)
        bids += 1
        if bids > max_bids:
            return -1
    return bids


@_jit(parallel=True)
def _rows_min(x, yt, prices, best):
    """best[i] = min_j (|x_i - y_j| + p_j) over all N^2 pairs, from the coordinates."""
    y0, y1, y2 = yt[0], yt[1], yt[2]
    for i in _nb.prange(x.shape[0]):
        a0, a1, a2 = x[i, 0], x[i, 1], x[i, 2]
        b = np.inf
        for j in range(y0.shape[0]):
            b = min(b, _dist(a0, a1, a2, y0[j], y1[j], y2[j]) + prices[j])
        best[i] = b


def _grid_clusters(x: np.ndarray, y: np.ndarray, target: int):
    """Both sets cut by one uniform grid whose cell size gives about ``target``
    occupied cells of x: (cell size, and per set the cell of each point, the cells'
    point counts and centroids)."""
    lo = np.minimum(x.min(0), y.min(0))
    ext = float((np.maximum(x.max(0), y.max(0)) - lo).max())
    h_lo, h_hi = ext * 1e-6 + 1e-300, ext + 1e-300

    def cells(z, h):
        c = np.floor((z - lo) / h).astype(np.int64)
        return (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]

    for _ in range(14):  # bisection in log(h): the count of occupied cells falls with h
        h = math.sqrt(h_lo * h_hi)
        if len(np.unique(cells(x, h))) > target:
            h_lo = h
        else:
            h_hi = h
    h = h_hi
    out = [h]
    for z in (x, y):
        _, inv = np.unique(cells(z, h), return_inverse=True)
        inv = inv.ravel()
        count = np.bincount(inv).astype(np.float64)
        centre = np.stack([np.bincount(inv, z[:, d]) for d in range(3)], axis=1) / count[:, None]
        out.append((inv, count, centre))
    return out


def _coarse_prices(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Starting prices for the auction from the same problem at a coarse scale.

    Each set is cut into about N / 16 grid cells; the transport between the cells'
    centroids, weighted by their point counts, is solved exactly by POT's network
    simplex (``ot.emd``, a few ms for ~128 cells), whose duals v_B are the coarse
    prices -v_B. Inside a cell of Y the price is extended to first order: a
    Kantorovich potential of a distance cost has slope 1 along the direction in which
    mass arrives, so p_j = -v_B - (y_j - centroid_B) . d_B, d_B the unit vector from
    the mass-weighted centroid of B's sources to B. Returns (prices, cell size), or
    None without POT."""
    try:
        import ot
    except ImportError:  # pragma: no cover - POT is in the same extra as numba
        return None
    n = len(x)
    target = int(min(256, max(8, n // 16)))
    h, (ix, ax, cx), (iy, ay, cy) = _grid_clusters(x, y, target)
    cost = np.sqrt(((cx[:, None] - cy[None]) ** 2).sum(-1))
    plan, log = ot.emd(ax / n, ay / n, cost, log=True, numItermax=10_000_000)
    if log.get("result_code", 1) != 1:  # pragma: no cover - not optimal: start from zero
        return None
    mass = plan.sum(0)
    src = (plan.T @ cx) / np.maximum(mass, 1e-300)[:, None]
    d = cy - src
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(norm > 1e-12 * h, d / np.maximum(norm, 1e-300), 0.0)
    prices = -(log["v"][iy] + ((y - cy[iy]) * d[iy]).sum(1))
    return prices - prices.min(), h


def _dense_assignment(x: np.ndarray, y: np.ndarray, rel_tol: float, theta: float = 4.0,
                      max_phases: int = 60, matrix: bool | None = None) -> EMDResult:
    """The auction on all N^2 pairs, from coarse-scale prices, with epsilon scaling
    and a certificate after every phase (exact: the row minima are over all pairs).

    ``matrix``: keep the N x N cost matrix (8 N^2 bytes) or compute each row when it
    is needed (``method="rows"``: O(N) memory, the same result); None: the matrix
    while it has at most :data:`_DENSE_MAX_ENTRIES` entries."""
    n = len(x)
    if matrix is None:
        matrix = n * n <= _DENSE_MAX_ENTRIES
    if matrix:
        c = np.empty((n, n))
        _dense_costs(x, y, c)

        def bid(prices, eps, assign, owner):
            return _auction_dense(c, prices, eps, 1 << 40, assign, owner)

        def row_min(prices, best):
            _dense_row_min(c, prices, best)
    else:
        yt = np.ascontiguousarray(y.T)
        row = np.empty(n)

        def bid(prices, eps, assign, owner):
            return _auction_rows(x, yt, prices, eps, 1 << 40, assign, owner, row)

        def row_min(prices, best):
            _rows_min(x, yt, prices, best)
    start = _coarse_prices(x, y)
    best = np.empty(n)
    if start is None:  # pragma: no cover
        prices = np.zeros(n)
        row_min(prices, best)
        eps = float(best.mean())
    else:
        prices, h = start
        eps = h / 16
    assign = np.full(n, -1, dtype=np.int64)
    owner = np.full(n, -1, dtype=np.int64)
    rows = np.arange(n)
    lower, value, perm, bids, phases = -np.inf, np.inf, None, 0, 0
    while phases < max_phases:
        bids += bid(prices, eps, assign, owner)
        phases += 1
        row_min(prices, best)
        matched = c[rows, assign] if matrix else np.sqrt(((x - y[assign]) ** 2).sum(axis=1))
        v = float(matched.mean())
        if v < value:
            value, perm = v, assign.copy()
        # (an EMD is never negative: rounding below 0 is clamped)
        lower = max(lower, min(max(float((best.sum() - prices.sum()) / n), 0.0), v))
        if value - lower <= rel_tol * value:
            break
        # the next epsilon: theta times smaller, no smaller than what certifies (the
        # gap is at most epsilon); persons over its slack bid again
        eps = max(eps / theta, 0.5 * rel_tol * max(lower, 0.0))
        drop = np.nonzero(matched + prices[assign] - best > eps)[0]
        owner[assign[drop]] = -1
        assign[drop] = -1
    return EMDResult(value, lower, perm, n * n, phases, method="dense" if matrix else "rows",
                     bids=bids)


def _sparse_assignment(x: np.ndarray, y: np.ndarray, rel_tol: float, k: int,
                       max_rounds: int, max_bids: int | None, knn=None) -> EMDResult | None:
    """The auction on the kNN candidate graph with certificate rounds (module doc);
    None once more than ``max_bids`` bids were made (a price war: the graph lacks the
    optimal edges, which happens when the sets are far apart)."""
    n = len(x)
    knn_j, knn_d, grid = knn if knn is not None else _knn(x, y, max(2, k))
    assign = np.empty(n, dtype=np.int64)
    owner = np.empty(n, dtype=np.int64)
    # a perfect matching inside the candidate graph: greedy on the kNN edges, the
    # leftovers matched optimally among themselves (scipy) when few, else in order
    # along their main axis; their edges added. Short edges here keep the auction's
    # price war short.
    rows = np.repeat(np.arange(n), knn_j.shape[1])
    cols = knn_j.ravel()
    _greedy(np.argsort(knn_d.ravel(), kind="stable"), rows, cols, n, assign, owner)
    free_i = np.nonzero(assign < 0)[0]
    if len(free_i):
        free_j = np.nonzero(owner < 0)[0]
        if len(free_i) <= 256:
            from scipy.optimize import linear_sum_assignment

            sub = np.sqrt(((x[free_i][:, None] - y[free_j][None]) ** 2).sum(axis=-1))
            r, c = linear_sum_assignment(sub)
            assign[free_i[r]] = free_j[c]
        else:  # many (the sets are far apart): pair them in order along their main axis
            both = np.concatenate([x[free_i], y[free_j]])
            axis = np.linalg.svd(both - both.mean(axis=0), full_matrices=False)[2][0]
            assign[free_i[np.argsort(x[free_i] @ axis)]] = free_j[np.argsort(y[free_j] @ axis)]
    rows = np.concatenate([rows, np.arange(n)])
    cols = np.concatenate([cols, assign])
    scale = max(float(knn_d[:, 0].mean()), 1e-300)
    eps_final = 0.5 * rel_tol * scale
    prices = np.zeros(n)
    best_v = np.empty(n)
    extra = np.empty((n, 32), dtype=np.int64)
    eps0 = max(float(np.median(knn_d[:, -1])), eps_final)
    check = np.arange(n)
    left = 50_000 * n if max_bids is None else max_bids
    bids = 0
    for rnd in range(1, max_rounds + 2):
        dense = rnd > max_rounds
        if dense and n * n > _DENSE_MAX_ENTRIES:  # no N^2 edge lists: the rows path
            return None
        if dense:
            rows = np.repeat(np.arange(n), n)
            cols = np.tile(np.arange(n), n)
        ptr, idx, cost = _csr(x, y, rows, cols)
        eps = eps0 if rnd == 1 else eps_final
        before_assign, before_prices = assign.copy(), prices.copy()
        while True:
            b = _auction(ptr, idx, cost, prices, eps, left - bids, assign, owner, rnd == 1)
            if b < 0:
                if max_bids is not None:
                    return None
                raise RuntimeError("auction did not converge")  # pragma: no cover
            bids += b
            if eps <= eps_final:
                break
            eps = max(eps / _THETA, eps_final)
        matched = np.sqrt(((x - y[assign]) ** 2).sum(axis=1))
        value = float(matched.mean())
        current = matched + prices[assign]
        if rnd > 1:
            # prices only rise, so a person whose object and its price did not change
            # has no new violation, and its old bound u_i stays dual feasible
            changed = (assign != before_assign) | (prices[assign] != before_prices[assign])
            check = np.nonzero(changed)[0]
        _certify(x, y, prices, current, eps_final, best_v, extra, check,
                 float(prices.min()), *grid)
        lower = min(float((best_v.sum() - prices.sum()) / n), value)
        if value - lower <= rel_tol * value or dense:
            return EMDResult(value, lower, assign.copy(), int(ptr[-1]), rnd, bids=bids)
        sel = extra[check]
        add_r, add_t = np.nonzero(sel >= 0)
        if len(add_r) == 0:
            return EMDResult(value, lower, assign.copy(), int(ptr[-1]), rnd, bids=bids)
        add_i = check[add_r]
        rows = np.concatenate([rows, add_i])
        cols = np.concatenate([cols, sel[add_r, add_t]])
        # only the persons with new, better edges bid again; the others keep their
        # epsilon-complementary slackness
        free = np.unique(add_i)
        owner[assign[free]] = -1
        assign[free] = -1
    raise AssertionError("unreachable")


#: sparse bids per point before the candidate graph is declared a price war
_SPARSE_BIDS_PER_POINT = 256
#: centroids farther apart than this many median k-th neighbour distances: dense at once
_FAR_SHIFT = 0.5
#: the dense path keeps its cost matrix up to this many entries (float64: 8 bytes each,
#: 512 MiB: N = 8192); above, it computes each row when a bid needs it (``"rows"``)
_DENSE_MAX_ENTRIES = 1 << 26


def emd_assignment(x: np.ndarray, y: np.ndarray, *, rel_tol: float = 1e-4, k: int = 16,
                   max_rounds: int = 30, method: str = "auto") -> EMDResult:
    """Optimal (to ``rel_tol``, certified) assignment between point sets x and y.

    Args:
        x, y: point sets, shape (N, 3), any float dtype (computed in float64).
        rel_tol: target certified relative gap.
        k: nearest neighbours per point in the sparse path's first candidate graph.
        max_rounds: sparse certificate rounds before every pair becomes a candidate.
        method: ``"sparse"`` (kNN candidate graph; all pairs if its certificate
            rounds run out), ``"dense"`` (all pairs, coarse starting prices; the cost
            matrix while it has at most ``_DENSE_MAX_ENTRIES`` entries, else each row
            computed when a bid needs it), ``"rows"`` (the dense path without the
            matrix, whatever N) or ``"auto"``: sparse, and dense as soon as the
            sparse auction has spent ``_SPARSE_BIDS_PER_POINT`` bids per point (a
            price war). The result's ``method`` names the path that produced it
            (``"rows"``: the dense path without a matrix).
    """
    if method not in ("auto", "sparse", "dense", "rows"):
        raise ValueError(f"method must be 'auto', 'sparse', 'dense' or 'rows', got {method!r}")
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    n = len(x)
    if n == 1:
        v = float(np.linalg.norm(x[0] - y[0]))
        return EMDResult(v, v, np.zeros(1, dtype=np.int64), 1, 0)
    if method in ("dense", "rows"):
        return _dense_assignment(x, y, rel_tol, matrix=None if method == "dense" else False)
    knn = _knn(x, y, max(2, k))
    if method == "auto":
        # far apart: EMD >= |mean(x) - mean(y)| (Jensen), and a shift of more than a
        # few neighbour distances leaves the optimal edges outside the kNN graph
        shift = float(np.linalg.norm(x.mean(0) - y.mean(0)))
        if shift > _FAR_SHIFT * float(np.median(knn[1][:, -1])):
            return _dense_assignment(x, y, rel_tol)
    budget = _SPARSE_BIDS_PER_POINT * n if method == "auto" else None
    res = _sparse_assignment(x, y, rel_tol, k, max_rounds, budget, knn)
    return res if res is not None else _dense_assignment(x, y, rel_tol)


def emd_solver(largest_points: int, *, rel_tol: float = 1e-4) -> dict:
    """What a results file records of the EMDs of scenes of up to ``largest_points``
    points (``results["emd"]``): this solver, exact to the certified ``rel_tol``
    (no approximation at any N), and the paths it may have taken: ``sparse`` and
    ``dense`` (the cost matrix), and ``rows`` (the dense path computing each row,
    no matrix) once N^2 passes :data:`_DENSE_MAX_ENTRIES` (N > 8192)."""
    paths = ["sparse", "dense"] if largest_points ** 2 <= _DENSE_MAX_ENTRIES \
        else ["sparse", "rows"]
    return {"solver": "benchmarks.emd", "exact": True, "rel_tol": float(rel_tol),
            "largest_points": int(largest_points), "paths": paths,
            "dense_matrix_max_points": int(math.isqrt(_DENSE_MAX_ENTRIES))}
