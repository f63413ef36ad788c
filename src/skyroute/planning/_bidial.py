"""Bidirectional Dijkstra on Dial's buckets, the search's one-to-one query when A* does not
pay (see `planning.search`). Private: `planning.search` is the API.

One search grows from the start, one from the goal (steps are symmetric), each on its own
bucket ring (width = the smallest cost, as in `_dial`), one whole bucket at a time. The
side with fewer open entries scans next (Pohl's cardinality rule), for `run` buckets so
that its front stays in the cache: a search that starts on a road, where the front spreads
fast, lets the other end catch up, and on random pairs of a risk map the two sides settle
21-30 % fewer cells than when they keep to the same radius. Every move relaxed from
one side into a cell the other side has reached offers a route `d_fwd[a] + step +
d_bwd[b]`; `mu` keeps the cheapest. Every cell not yet scanned lies at least `bucket ·
width` from its side's end, so once the two current buckets sum to `≥ mu / width` no route
cheaper than `mu` remains and the search stops, whichever order the sides took turns in.

Step costs are `(C[a] + C[b]) · (d / 2)`: halving is exact in binary floating point, so
these are bit for bit the `0.5·(C[a]+C[b])·d` of the convention, one multiply fewer.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from skyroute.planning._kernels import _moves, _trace

#: `st` bit of a cell on the map's border, set once per query: only those cells need the
#: row and column (an integer division) to drop the moves that leave the map
BORDER = 128


@njit(cache=True, nogil=True)
def _grow(bk, cnt):
    """`bk` (a ring of buckets, one a row, `cnt` entries each) with rows twice as long."""
    big = np.empty((bk.shape[0], 2 * bk.shape[1]), dtype=np.int32)
    for i in range(bk.shape[0]):
        for j in range(cnt[i]):
            big[i, j] = bk[i, j]
    return big


@njit(cache=True, nogil=True)
def _mark_border(st, h, w):
    """Set the `BORDER` bit of every cell on the edge of an (h, w) map in `st`."""
    for c in range(w):
        st[c] |= BORDER
        st[(h - 1) * w + c] |= BORDER
    for r in range(h):
        st[r * w] |= BORDER
        st[r * w + w - 1] |= BORDER


@njit(cache=True, nogil=True)
def _scan_bucket(cf, h, w, cut, inv, nb, b, bk, cnt, dist, par, st, sh, odist, mu, ma, mb,
                 dr, dc, off):
    """Expand every open cell of bucket `b` of one side. `st` holds both sides' states
    (0 unseen, 1 open, 2 expanded), this side's at bit `sh`, the other's at `2 - sh`, so
    one byte read tells both (and bit 7 the border). (mu, ma, mb) is the cheapest meeting
    so far, `ma` this side's cell. Returns (mu, ma, mb; cells expanded; entries filed
    minus entries taken; full). `full`: a bucket came within 8 entries of the ring's row
    length, so the scan stopped after that cell (one cell files at most 8 entries, so none
    was lost); the caller grows the ring (`_grow`) and calls again for the same bucket.
    The ring is never reassigned in here: in numba that alone makes the loop about 1.8×
    slower (the array's pointer and shape are reloaded on every access)."""
    hd2 = 1.4142135623730951 * 0.5  # exact: d / 2 for a diagonal
    osh = 2 - sh
    slot = b % nb
    cap = bk.shape[1]
    expanded = 0
    delta = 0
    full = False
    while cnt[slot] > 0:
        cnt[slot] -= 1
        delta -= 1
        u = bk[slot, cnt[slot]]
        su = st[u]
        if (su >> sh) & 3 != 1:
            continue  # stale: expanded since this entry was filed
        st[u] = su ^ (3 << sh)  # open (1) -> expanded (2)
        expanded += 1
        du = dist[u]
        cu = cf[u]
        edge = su >= BORDER
        r = c = 0
        if edge:
            r = u // w
            c = u - r * w
        for k in range(8):
            if edge:
                rr = r + dr[k]
                cc = c + dc[k]
                if rr < 0 or rr >= h or cc < 0 or cc >= w:
                    continue
            v = u + off[k]
            cv = cf[v]
            if k >= 4:
                nd = du + (cu + cv) * hd2
                if not cut:
                    blocked = (cf[u + dr[k] * w] == np.inf) | (cf[u + dc[k]] == np.inf)
                    nd = np.inf if blocked else nd
            else:
                nd = du + (cu + cv) * 0.5
            stv = st[v]
            if (stv >> osh) & 3 != 0:
                m = nd + odist[v]
                if m < mu:
                    mu = m
                    ma = u
                    mb = v
            sv = (stv >> sh) & 3
            old = dist[v] if sv != 0 else np.inf
            if nd < old:
                dist[v] = nd
                par[v] = k
                nbk = np.int64(nd * inv)
                if nbk < b:
                    nbk = b  # rounding only: never file a key behind the scan
                if sv == 1 and nbk == np.int64(old * inv):
                    continue  # its live entry is already in that bucket
                st[v] = (stv & ~(3 << sh)) | (1 << sh)
                s2 = slot + (nbk - b)  # nbk % nb without a division: b ≤ nbk < b + nb
                if s2 >= nb:
                    s2 -= nb
                bk[s2, cnt[s2]] = v
                cnt[s2] += 1
                delta += 1
                full |= cnt[s2] > cap - 9
        if full:
            break
    return mu, ma, mb, expanded, delta, full


@njit(cache=True, nogil=True)
def _bidial(cf, h, w, s, g, cut, width, nb, distf, parf, distb, parb, st, run):
    """Cheapest route cost between `s` and `g` (inf if none) and the meeting move: (mu,
    a, b, expanded) with `a` reached from `s` (follow `parf`) and `b` from `g` (`parb`).
    `st` (both sides' states) must come zeroed; `dist*`, `par*` need no initialisation."""
    dr, dc, off = _moves(w)
    inv = 1.0 / width
    bkf = np.empty((nb, 256), dtype=np.int32)
    bkb = np.empty((nb, 256), dtype=np.int32)
    cntf = np.zeros(nb, dtype=np.int64)
    cntb = np.zeros(nb, dtype=np.int64)
    distf[s] = 0.0
    parf[s] = -1
    distb[g] = 0.0
    parb[g] = -1
    if s == g:
        return 0.0, s, g, 0
    _mark_border(st, h, w)
    st[s] |= 1
    st[g] |= 1 << 2
    bkf[0, 0] = s
    cntf[0] = 1
    bkb[0, 0] = g
    cntb[0] = 1
    nf = nbw = 1  # entries filed on each ring (stale ones included)
    mu = np.inf
    ma = -1
    mb = -1
    expanded = 0
    bf = 0
    bb = 0
    # a side that runs dry has settled every cell it can reach, the other end included
    # if reachable, and offered the route through it: mu is then final
    fwd = True
    while nf > 0 and nbw > 0:
        if (bf + bb) * width >= mu:
            break
        if (bf + bb) % run == 0:
            fwd = nf <= nbw
        full = True
        while full:
            if fwd:
                mu, ma, mb, e, d, full = _scan_bucket(cf, h, w, cut, inv, nb, bf, bkf, cntf,
                                                      distf, parf, st, 0, distb, mu, ma, mb,
                                                      dr, dc, off)
                nf += d
                if full:
                    bkf = _grow(bkf, cntf)
            else:
                mu, mb, ma, e, d, full = _scan_bucket(cf, h, w, cut, inv, nb, bb, bkb, cntb,
                                                      distb, parb, st, 2, distf, mu, mb, ma,
                                                      dr, dc, off)
                nbw += d
                if full:
                    bkb = _grow(bkb, cntb)
            expanded += e
        if fwd:
            bf += 1
        else:
            bb += 1
    return mu, ma, mb, expanded


@njit(cache=True, nogil=True)
def _join(parf, parb, w, a, b):
    """Flat cells of the route: `a`'s forward chain back to the start, then `b`'s
    backward chain on to the goal (`a == b` when start is goal)."""
    fwd = _trace(parf, w, a)  # start ... a
    if b == a:
        return fwd
    back = _trace(parb, w, b)  # goal ... b: its chain's root is the goal
    out = np.empty(fwd.size + back.size, dtype=np.int64)
    out[:fwd.size] = fwd
    out[fwd.size:] = back[::-1]
    return out
