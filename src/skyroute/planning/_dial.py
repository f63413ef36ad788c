"""Dial's bucket ring, the search's queue for moderate cost ranges (see `planning.search`
for why it is exact). Private: `planning.search` is the API."""

from __future__ import annotations

import numpy as np
from numba import njit

from skyroute.planning._kernels import _moves, _oct_rc, _octile


@njit(cache=True, nogil=True)
def _dial_init(srcs, g0, w, width, nb, hscale, dist, par, state, head, ecell, enext, loc):
    """Queue the sources; `loc` holds the search's scalars so that it can be resumed."""
    inv = 1.0 / width
    for i in range(nb):
        head[i] = -1
    bcur = np.int64(1) << 62
    top = 0
    for s in srcs:
        dist[s] = 0.0
        par[s] = -1
        key = _octile(s, g0, w, hscale) if hscale > 0.0 else 0.0
        b = np.int64(key * inv)
        bcur = min(bcur, b)
        ecell[top] = s
        enext[top] = head[b % nb]
        head[b % nb] = top
        top += 1
        state[s] = 1
    loc[0] = -1  # free list head
    loc[1] = top  # pool high-water mark
    loc[2] = top  # live entries (stale ones included)
    loc[3] = bcur  # current bucket (absolute)
    loc[4] = 0  # goals[:loc[4]] are settled
    loc[5] = 0  # expansions
    loc[6] = 0  # entries on the free list
    loc[7] = 0  # 1 when finished


# long: one compiled loop; its queue state lives in locals, and split into helpers each
# expansion would pass the ring and pool back and forth
@njit(cache=True, nogil=True)
def _dial(cf, h, w, goals, cut, width, nb, hscale, dist, par, state, head, ecell, enext, loc):
    """Dial's bucket-ring search; returns when done (`loc[7] == 1`) or when the entry pool
    may run short (the caller grows `ecell`/`enext` and calls again: it resumes).

    Buckets are singly linked lists of entries from a pool recycled through a free list.
    Decrease-key is lazy: a cell whose key moves to another bucket gets a new entry; the
    first of its entries to be popped expands it, the others are then stale (the cell is
    no longer open). The pool stays small: it holds the open front, not the grid.

    Dijkstra (`hscale` = 0): bucket width ≤ the smallest step, so an expanded cell is
    final (no neighbour can offer it less). A* (`hscale` > 0, single goal): keys are g + h;
    reduced step costs may be 0, so a cell improved after its expansion is re-opened. The
    search stops once the goals' buckets have all been emptied: then every open key exceeds
    every goal's g, which with an admissible heuristic proves optimality.
    """
    dr, dc, off = _moves(w)
    inv = 1.0 / width
    d2 = 1.4142135623730951
    astar = hscale > 0.0
    g0 = goals[0]
    gr = g0 // w
    gc = g0 - gr * w
    ngoal = goals.shape[0]
    cap = ecell.shape[0]
    free, top, count, bcur, jg, expanded, nfree = (loc[0], loc[1], loc[2], loc[3], loc[4],
                                                   loc[5], loc[6])
    done = 1
    while count > 0:
        while jg < ngoal and state[goals[jg]] != 0 and np.int64(dist[goals[jg]] * inv) < bcur:
            jg += 1
        if jg == ngoal:
            break
        slot = bcur % nb
        while head[slot] != -1:
            if nfree + cap - top < 8:
                done = 0
                break
            e = head[slot]
            u = ecell[e]
            head[slot] = enext[e]
            enext[e] = free
            free = e
            nfree += 1
            count -= 1
            if state[u] != 1:
                continue  # stale: expanded since this entry was filed
            # Open, so its distance is current; keys only fall and are filed no earlier
            # than the scan, so its key's bucket is this one or an earlier one (rounding):
            # expanding it now is safe, and any other entry of it is found stale later.
            du = dist[u]
            r = u // w
            c = u - r * w
            state[u] = 2
            expanded += 1
            cu = cf[u]
            inner = r > 0 and r < h - 1 and c > 0 and c < w - 1
            for k in range(8):
                if not inner:
                    rr = r + dr[k]
                    cc = c + dc[k]
                    if rr < 0 or rr >= h or cc < 0 or cc >= w:
                        continue
                v = u + off[k]
                sv = state[v]
                cv = cf[v]
                # Few branches (they mispredict): an inf cell gives nd = inf, which never
                # wins, and an expanded cell never loses its distance in exact arithmetic
                # (Dijkstra) or is rightly re-opened (A*, or a last-bit rounding tie).
                if k >= 4:
                    nd = du + 0.5 * (cu + cv) * d2
                    if not cut:
                        blocked = (cf[u + dr[k] * w] == np.inf) | (cf[u + dc[k]] == np.inf)
                        nd = np.inf if blocked else nd
                else:
                    nd = du + 0.5 * (cu + cv) * 1.0
                old = dist[v] if sv != 0 else np.inf
                if nd < old:
                    dist[v] = nd
                    par[v] = k
                    if astar:
                        hv = _oct_rc(r + dr[k], c + dc[k], gr, gc, hscale)
                        nbk = np.int64((nd + hv) * inv)
                        obk = np.int64((old + hv) * inv) if sv != 0 else -1
                    else:
                        nbk = np.int64(nd * inv)
                        obk = np.int64(old * inv) if sv != 0 else -1
                    if nbk < bcur:
                        nbk = bcur  # rounding only: never file a key behind the scan
                    if sv == 1 and nbk == obk:
                        continue  # its live entry is already in that bucket
                    state[v] = 1
                    if free != -1:
                        e = free
                        free = enext[e]
                        nfree -= 1
                    else:
                        e = top
                        top += 1
                    s2 = nbk % nb
                    ecell[e] = v
                    enext[e] = head[s2]
                    head[s2] = e
                    count += 1
        if done == 0:
            break
        bcur += 1
    loc[0], loc[1], loc[2], loc[3], loc[4], loc[5], loc[6] = (free, top, count, bcur, jg,
                                                              expanded, nfree)
    loc[7] = done
