"""An indexed binary heap with decrease-key, the search's queue for zero costs or very
wide cost ranges. Private: `planning.search` is the API."""

from __future__ import annotations

import numpy as np
from numba import njit

from skyroute.planning._kernels import _moves, _octile


@njit(cache=True, nogil=True)
def _heap_sift_up(hkey, hcell, pos, i, v, key):
    while i > 0:
        p = (i - 1) >> 1
        if hkey[p] <= key:
            break
        hkey[i] = hkey[p]
        hcell[i] = hcell[p]
        pos[hcell[i]] = i
        i = p
    hkey[i] = key
    hcell[i] = v
    pos[v] = i


@njit(cache=True, nogil=True)
def _heap_pop(hkey, hcell, pos, size):
    top = hcell[0]
    size -= 1
    if size == 0:
        return top, size
    key = hkey[size]
    cell = hcell[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hkey[c + 1] < hkey[c]:
            c += 1
        if hkey[c] >= key:
            break
        hkey[i] = hkey[c]
        hcell[i] = hcell[c]
        pos[hcell[i]] = i
        i = c
    hkey[i] = key
    hcell[i] = cell
    pos[cell] = i
    return top, size


@njit(cache=True, nogil=True)
def _heap(cf, h, w, srcs, goals, cut, hscale, dist, par, hkey, hcell, pos, state):
    """Binary-heap Dijkstra / A* with decrease-key (`pos` is valid while a cell is open).
    Stops when every goal has been popped; returns the number of expansions."""
    dr, dc, off = _moves(w)
    d2 = 1.4142135623730951
    astar = hscale > 0.0
    g0 = goals[0]
    size = 0
    for s in srcs:
        dist[s] = 0.0
        par[s] = -1
        key = _octile(s, g0, w, hscale) if astar else 0.0
        _heap_sift_up(hkey, hcell, pos, size, s, key)
        size += 1
        state[s] = 1
    ngoal = goals.shape[0]
    expanded = 0
    jg = 0
    while size > 0:
        u, size = _heap_pop(hkey, hcell, pos, size)
        state[u] = 2
        expanded += 1
        while jg < ngoal and state[goals[jg]] == 2:
            jg += 1
        if jg == ngoal:
            break
        du = dist[u]
        cu = cf[u]
        r = u // w
        c = u - r * w
        inner = r > 0 and r < h - 1 and c > 0 and c < w - 1
        for k in range(8):
            if not inner:
                rr = r + dr[k]
                cc = c + dc[k]
                if rr < 0 or rr >= h or cc < 0 or cc >= w:
                    continue
            v = u + off[k]
            sv = state[v]
            if sv == 2:
                continue  # popped with a consistent key: final
            cv = cf[v]
            if cv == np.inf:
                continue
            if k >= 4:
                if not cut and (cf[u + dr[k] * w] == np.inf or cf[u + dc[k]] == np.inf):
                    continue
                nd = du + 0.5 * (cu + cv) * d2
            else:
                nd = du + 0.5 * (cu + cv) * 1.0
            if sv == 0 or nd < dist[v]:
                dist[v] = nd
                par[v] = k
                key = nd + _octile(v, g0, w, hscale) if astar else nd
                if sv == 0:
                    state[v] = 1
                    _heap_sift_up(hkey, hcell, pos, size, v, key)
                    size += 1
                else:
                    _heap_sift_up(hkey, hcell, pos, pos[v], v, key)
    return expanded
