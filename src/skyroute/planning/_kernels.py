"""The search's small compiled kernels: scans of the cost map, the 8 moves, the octile
heuristic, tracing a route back and its cost. Private: `planning.search` is the API."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _scan_small(a):
    ok = True
    cmin = np.inf
    cmax = 0.0
    for i in range(a.shape[0]):
        x = a[i]
        if not x >= 0.0:
            ok = False
        elif x < np.inf:
            cmin = min(cmin, x)
            cmax = max(cmax, x)
    return ok, (0.0 if cmin == np.inf else cmin), cmax


@njit(cache=True, nogil=True)
def _finite_max(a):
    """Largest finite value (0 if none) of a flat array of values ≥ 0: four independent
    accumulators, about 5× faster than numpy's masked `max(where=...)`."""
    m0 = m1 = m2 = m3 = 0.0
    n4 = a.shape[0] // 4 * 4
    for i in range(0, n4, 4):
        x0 = a[i] if a[i] < np.inf else 0.0
        x1 = a[i + 1] if a[i + 1] < np.inf else 0.0
        x2 = a[i + 2] if a[i + 2] < np.inf else 0.0
        x3 = a[i + 3] if a[i + 3] < np.inf else 0.0
        m0 = x0 if x0 > m0 else m0
        m1 = x1 if x1 > m1 else m1
        m2 = x2 if x2 > m2 else m2
        m3 = x3 if x3 > m3 else m3
    m = max(max(m0, m1), max(m2, m3))
    for i in range(n4, a.shape[0]):
        if a[i] < np.inf and a[i] > m:
            m = a[i]
    return m


@njit(cache=True, nogil=True)
def _moves(w):
    """Row step, column step and flat offset of the 8 moves; the 4 diagonals last."""
    dr = np.array([-1, 1, 0, 0, -1, -1, 1, 1], dtype=np.int64)
    dc = np.array([0, 0, -1, 1, -1, 1, -1, 1], dtype=np.int64)
    return dr, dc, dr * w + dc


@njit(cache=True, nogil=True)
def _octile(a, b, w, hscale):
    ar = a // w
    br = b // w
    dy = abs(ar - br)
    dx = abs((a - ar * w) - (b - br * w))
    if dx < dy:
        dx, dy = dy, dx
    return hscale * ((dx - dy) + 1.4142135623730951 * dy)


@njit(cache=True, nogil=True)
def _oct_rc(r, c, gr, gc, hscale):
    """`_octile` from rows and columns already known (no integer division)."""
    dy = abs(r - gr)
    dx = abs(c - gc)
    if dx < dy:
        dx, dy = dy, dx
    return hscale * ((dx - dy) + 1.4142135623730951 * dy)


@njit(cache=True, nogil=True)
def _trace(par, w, goal):
    """Follow parent moves back from `goal`; returns flat indices, start first."""
    _, _, off = _moves(w)
    n = 1
    v = goal
    while par[v] != -1:
        v -= off[par[v]]
        n += 1
    out = np.empty(n, dtype=np.int64)
    v = goal
    i = n - 1
    out[i] = v
    while par[v] != -1:
        v -= off[par[v]]
        i -= 1
        out[i] = v
    return out


@njit(cache=True, nogil=True)
def _trace_cells(par, w, goal):
    """The route ending at `goal` as (N, 2) (row, col), start first, and its diagonals."""
    flat = _trace(par, w, goal)
    n = flat.shape[0]
    cells = np.empty((n, 2), dtype=np.int64)
    diag = 0
    for i in range(n):
        r = flat[i] // w
        cells[i, 0] = r
        cells[i, 1] = flat[i] - r * w
        if i > 0 and cells[i, 0] != cells[i - 1, 0] and cells[i, 1] != cells[i - 1, 1]:
            diag += 1
    return cells, diag


@njit(cache=True, nogil=True)
def _route_cost(cells, cost):
    """Sum of steps along `cells` in order (the same arithmetic as the search)."""
    total = 0.0
    for i in range(1, cells.shape[0]):
        r0, c0 = cells[i - 1, 0], cells[i - 1, 1]
        r1, c1 = cells[i, 0], cells[i, 1]
        if r0 != r1 and c0 != c1:
            total += 0.5 * (cost[r0, c0] + cost[r1, c1]) * 1.4142135623730951
        else:
            total += 0.5 * (cost[r0, c0] + cost[r1, c1]) * 1.0
    return total


# --------------------------------------------------------------------------- driver
