"""D* Lite's compiled kernels (Koenig & Likhachev 2002, the optimised version), for
`planning.replan.Replanner`. Private: `Replanner` is the API.

The search runs backwards from the goal: `g[s]` is the cost from `s` to the goal found so
far and `rhs[s] = min over neighbours s'` of `step(s, s') + g[s']` (the one-step
look-ahead); a cell is consistent when both agree. Open cells (inconsistent ones) sit in
an indexed binary heap keyed lexicographically by `(min(g, rhs) + h(start, s) + km,
min(g, rhs))`, with `h` the octile distance to the robot × the smallest cost (admissible
and consistent for the step convention of `planning.search`). `km` grows by
`h(previous start, new start)` when the robot moves, so that the keys already queued stay
lower bounds and need not be recomputed. `bp[s]` is the move from `s` to the neighbour
that gives `rhs[s]`: the route is read off by following it from the start.

State is a handful of flat arrays (row-major `u = r·W + c`) and `sc`, an int64 array of
scalars: `sc[0]` heap size, `sc[1]` last start, `sc[2]` goal, `sc[3]` expansions of the last
search. Floats `fs[0]` km, `fs[1]` the heuristic's scale.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from skyroute.planning._kernels import _moves, _oct_rc

SQRT2 = 1.4142135623730951


@njit(cache=True, inline="always")
def _less(a1, a2, b1, b2):
    return a1 < b1 or (a1 == b1 and a2 < b2)


@njit(cache=True)
def _sift_up(k1, k2, hc, pos, i, v, x1, x2):
    while i > 0:
        p = (i - 1) >> 1
        if not _less(x1, x2, k1[p], k2[p]):
            break
        k1[i] = k1[p]
        k2[i] = k2[p]
        hc[i] = hc[p]
        pos[hc[i]] = i
        i = p
    k1[i] = x1
    k2[i] = x2
    hc[i] = v
    pos[v] = i


@njit(cache=True)
def _sift_down(k1, k2, hc, pos, i, size, v, x1, x2):
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _less(k1[c + 1], k2[c + 1], k1[c], k2[c]):
            c += 1
        if not _less(k1[c], k2[c], x1, x2):
            break
        k1[i] = k1[c]
        k2[i] = k2[c]
        hc[i] = hc[c]
        pos[hc[i]] = i
        i = c
    k1[i] = x1
    k2[i] = x2
    hc[i] = v
    pos[v] = i


@njit(cache=True)
def _place(k1, k2, hc, pos, i, size, v, x1, x2):
    """Put `v` with key (x1, x2) at slot `i` and restore the heap order around it."""
    if i > 0 and _less(x1, x2, k1[(i - 1) >> 1], k2[(i - 1) >> 1]):
        _sift_up(k1, k2, hc, pos, i, v, x1, x2)
    else:
        _sift_down(k1, k2, hc, pos, i, size, v, x1, x2)


@njit(cache=True)
def _remove(k1, k2, hc, pos, v, size):
    """Take `v` out of the heap; returns the new size."""
    i = pos[v]
    pos[v] = -1
    size -= 1
    if i != size:
        _place(k1, k2, hc, pos, i, size, hc[size], k1[size], k2[size])
    return size


@njit(cache=True)
def _step(cf, u, k, dr, dc, off, w, cut):
    """Cost of the move `k` from `u` (inf if either end is inf, or, without corner
    cutting, a diagonal past an inf cell). Same arithmetic as the forward search."""
    v = u + off[k]
    cu = cf[u]
    cv = cf[v]
    if cu == np.inf or cv == np.inf:
        return np.inf
    if k >= 4:
        if not cut and (cf[u + dr[k] * w] == np.inf or cf[u + dc[k]] == np.inf):
            return np.inf
        return 0.5 * (cu + cv) * SQRT2
    return 0.5 * (cu + cv) * 1.0


@njit(cache=True, inline="always")
def _inside(r, c, k, dr, dc, h, w):
    rr = r + dr[k]
    cc = c + dc[k]
    return rr >= 0 and rr < h and cc >= 0 and cc < w


@njit(cache=True)
def _best(cf, g, u, h, w, cut, dr, dc, off):
    """(min over neighbours of step + g, the move that gives it, -1 if none is finite)."""
    r = u // w
    c = u - r * w
    return _best_rc(cf, g, u, r, c, h, w, cut, dr, dc, off)


@njit(cache=True, inline="always")
def _best_rc(cf, g, u, r, c, h, w, cut, dr, dc, off):
    """`_best` with the row and column known. An inf cell or g makes the sum inf, which
    never wins: few branches."""
    best = np.inf
    bk = -1
    cu = cf[u]
    if cu == np.inf:
        return best, bk
    inner = r > 0 and r < h - 1 and c > 0 and c < w - 1
    for k in range(8):
        if not inner and not _inside(r, c, k, dr, dc, h, w):
            continue
        v = u + off[k]
        if k >= 4:
            x = g[v] + 0.5 * (cu + cf[v]) * SQRT2
            if not cut and (cf[u + dr[k] * w] == np.inf or cf[u + dc[k]] == np.inf):
                x = np.inf
        else:
            x = g[v] + 0.5 * (cu + cf[v]) * 1.0
        if x < best:
            best = x
            bk = k
    return best, bk


@njit(cache=True)
def _update_vertex(u, g, rhs, k1, k2, hc, pos, size, w, sr, scol, hscale, km):
    """Queue, re-key or drop `u` after its g or rhs changed; returns the heap size."""
    if g[u] != rhs[u]:
        m = min(g[u], rhs[u])
        r = u // w
        x1 = m + _oct_rc(r, u - r * w, sr, scol, hscale) + km
        if pos[u] >= 0:
            _place(k1, k2, hc, pos, pos[u], size, u, x1, m)
        else:
            _sift_up(k1, k2, hc, pos, size, u, x1, m)
            size += 1
    elif pos[u] >= 0:
        size = _remove(k1, k2, hc, pos, u, size)
    return size


@njit(cache=True)
def _compute(cf, h, w, cut, g, rhs, bp, k1, k2, hc, pos, sc, fs, start, ties):
    """Move the search's start to `start` (km grows by the heuristic between the starts)
    and expand until `start` is consistent and no open key is below its key (D* Lite's
    ComputeShortestPath). Stops at once when the queue runs dry (goal unreachable).

    With `ties`, it goes on while an open key's first part is within 1e-9 (relative) of
    the start's: on near-uniform maps keys tie, rounding can put a cell of the route just
    above the start's key, and the route then crosses a cell not yet repaired (`_trace`
    finds it, and the caller calls again with `ties`)."""
    dr, dc, off = _moves(w)
    size = sc[0]
    goal = sc[2]
    hscale = fs[1]
    last = sc[1]
    lr = last // w
    sr = start // w
    scol = start - sr * w
    km = fs[0] + _oct_rc(lr, last - lr * w, sr, scol, hscale)
    expanded = 0
    while size > 0:
        ms = min(g[start], rhs[start])
        s1 = ms + km  # h(start, start) = 0
        t1 = k1[0]
        t2 = k2[0]
        if ties:
            if not (t1 <= s1 + 1e-9 * max(1.0, abs(s1)) or rhs[start] != g[start]):
                break
        elif not (_less(t1, t2, s1, ms) or rhs[start] != g[start]):
            break
        u = hc[0]
        r = u // w
        c = u - r * w
        m = min(g[u], rhs[u])
        n1 = m + _oct_rc(r, c, sr, scol, hscale) + km
        if _less(t1, t2, n1, m):
            _sift_down(k1, k2, hc, pos, 0, size, u, n1, m)  # stale key: re-file it
            continue
        expanded += 1
        if g[u] > rhs[u]:  # over-consistent: its cost to the goal is now final
            g[u] = rhs[u]
            size = _remove(k1, k2, hc, pos, u, size)
            gu = g[u]
            for k in range(8):
                if not _inside(r, c, k, dr, dc, h, w):
                    continue
                s = u + off[k]
                if s == goal:
                    continue
                kb = (k ^ 1) if k < 4 else 11 - k  # the move from s back to u
                x = _step(cf, s, kb, dr, dc, off, w, cut) + gu
                if x < rhs[s]:
                    rhs[s] = x
                    bp[s] = kb
                    size = _update_vertex(s, g, rhs, k1, k2, hc, pos, size, w, sr, scol,
                                          hscale, km)
        else:  # under-consistent: its cost went up; it and those that relied on it redo
            gold = g[u]
            g[u] = np.inf
            for k in range(9):
                if k < 8:
                    if not _inside(r, c, k, dr, dc, h, w):
                        continue
                    s = u + off[k]
                    kb = (k ^ 1) if k < 4 else 11 - k
                    if s == goal or rhs[s] != _step(cf, s, kb, dr, dc, off, w, cut) + gold:
                        continue
                else:
                    s = u
                    if s == goal:
                        size = _update_vertex(s, g, rhs, k1, k2, hc, pos, size, w, sr,
                                              scol, hscale, km)
                        continue
                best, bk = _best(cf, g, s, h, w, cut, dr, dc, off)
                rhs[s] = best
                bp[s] = bk
                size = _update_vertex(s, g, rhs, k1, k2, hc, pos, size, w, sr, scol,
                                      hscale, km)
    sc[0] = size
    sc[1] = start
    sc[3] = expanded
    fs[0] = km


@njit(cache=True)
def _apply(cf, h, w, cut, g, rhs, bp, k1, k2, hc, pos, sc, fs, cells, costs):
    """Set the new costs, then recompute rhs of every cell in the 3×3 block around a
    changed one (every move whose cost can change, diagonals past it included, has both
    ends in that block) and re-queue the inconsistent ones. Returns how many changed."""
    dr, dc, off = _moves(w)
    size = sc[0]
    goal = sc[2]
    last = sc[1]
    sr = last // w
    scol = last - sr * w
    km = fs[0]
    hscale = fs[1]
    changed = np.empty(cells.shape[0], dtype=np.int64)
    nc = 0
    for i in range(cells.shape[0]):
        u = cells[i, 0] * w + cells[i, 1]
        if cf[u] != costs[i]:
            cf[u] = costs[i]
            changed[nc] = u
            nc += 1
    for i in range(nc):
        u = changed[i]
        r = u // w
        c = u - r * w
        for k in range(9):
            if k < 8:
                if not _inside(r, c, k, dr, dc, h, w):
                    continue
                s = u + off[k]
            else:
                s = u
            if s == goal:
                continue
            best, bk = _best(cf, g, s, h, w, cut, dr, dc, off)
            if best != rhs[s] or bk != bp[s]:
                rhs[s] = best
                bp[s] = bk
                size = _update_vertex(s, g, rhs, k1, k2, hc, pos, size, w, sr, scol,
                                      hscale, km)
    sc[0] = size
    return nc


@njit(cache=True)
def _rekey(w, g, rhs, k1, k2, hc, pos, sc, fs, hscale):
    """New heuristic scale (a cost below the old one appeared): every queued key is
    recomputed from the last start with km = 0, and the heap rebuilt."""
    size = sc[0]
    last = sc[1]
    sr = last // w
    scol = last - sr * w
    fs[0] = 0.0
    fs[1] = hscale
    for i in range(size):
        u = hc[i]
        m = min(g[u], rhs[u])
        r = u // w
        k1[i] = m + _oct_rc(r, u - r * w, sr, scol, hscale)
        k2[i] = m
    for i in range(size // 2 - 1, -1, -1):
        _sift_down(k1, k2, hc, pos, i, size, hc[i], k1[i], k2[i])
    for i in range(size):
        pos[hc[i]] = i


@njit(cache=True)
def _trace(g, rhs, bp, w, start, goal, n):
    """Follow `bp` from `start` to the goal: (flat cells start first, ok). Not ok when a
    cell on the way is inconsistent or the chain does not reach the goal within n steps
    (cannot happen after `_compute` with positive costs; the caller then re-plans)."""
    _, _, off = _moves(w)
    out = np.empty(16, dtype=np.int64)
    m = 0
    v = start
    while True:
        if m == out.shape[0]:
            out = np.concatenate((out, np.empty_like(out)))
        out[m] = v
        m += 1
        if v == goal:
            return out[:m], True
        if m > n or bp[v] < 0 or g[v] != rhs[v] or g[v] == np.inf:
            return out[:m], False
        v = v + off[bp[v]]


@njit(cache=True)
def _seed(cf, h, w, cut, dist, state, g, rhs, bp, k1, k2, hc, pos, sc, fs, goal, start,
          hscale):
    """Start D* Lite from a finished forward search run from the goal (`dist`, `state` of
    `planning.search._search`): g = its distance on expanded cells, inf elsewhere; rhs and
    bp recomputed from g (one pass over the cells it reached), so the invariants hold
    exactly whatever the search left; the inconsistent cells are queued.

    A cell the search did not reach has no expanded neighbour, hence rhs = inf = g: an
    expanded cell relaxed all its moves, except the heap's last (the search's target,
    `start`), whose 3×3 block is therefore recomputed too.
    """
    dr, dc, off = _moves(w)
    n = h * w
    for u in range(n):
        g[u] = dist[u] if state[u] == 2 else np.inf
    rhs[:] = np.inf
    bp[:] = -1
    pos[:] = -1
    for r in range(h):
        for c in range(w):
            u = r * w + c
            if state[u] != 0:
                rhs[u], bp[u] = _best_rc(cf, g, u, r, c, h, w, cut, dr, dc, off)
    sr = start // w
    scol = start - sr * w
    for k in range(9):
        if k == 8 or _inside(sr, scol, k, dr, dc, h, w):
            u = start + off[k] if k < 8 else start
            rhs[u], bp[u] = _best(cf, g, u, h, w, cut, dr, dc, off)
    rhs[goal] = 0.0
    bp[goal] = -1
    size = 0
    for r in range(h):
        for c in range(w):
            u = r * w + c
            if g[u] != rhs[u]:
                m = min(g[u], rhs[u])
                k1[size] = m + _oct_rc(r, c, sr, scol, hscale)
                k2[size] = m
                hc[size] = u
                size += 1
    for i in range(size // 2 - 1, -1, -1):
        _sift_down(k1, k2, hc, pos, i, size, hc[i], k1[i], k2[i])
    for i in range(size):
        pos[hc[i]] = i
    sc[0] = size
    sc[1] = start
    sc[2] = goal
    sc[3] = 0
    fs[0] = 0.0
    fs[1] = hscale
