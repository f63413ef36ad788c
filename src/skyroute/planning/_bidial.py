"""Bidirectional Dijkstra on Dial's buckets, the search's one-to-one query when A* does not
pay (see `planning.search`). Private: `planning.search` is the API.

One search grows from the start, one from the goal (steps are symmetric), each on its own
bucket ring (width = the smallest cost, as in `_dial`); the side whose current bucket is
lower scans next, one whole bucket at a time, so both grow at the same pace. Every move
relaxed from one side into a cell the other side has reached offers a route
`d_fwd[a] + step + d_bwd[b]`; `mu` keeps the cheapest. Every cell not yet scanned lies at
least `bucket · width` from its side's end, so once the two current buckets sum to
`≥ mu / width` no route cheaper than `mu` remains and the search stops: with roads on a
grid, about three quarters of the cells the one-sided search settles.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from skyroute.planning._kernels import _moves


@njit(cache=True, nogil=True, inline="always")
def _push(bk, cnt, slot, v):
    """Append `v` to bucket `slot` (a row of `bk`); returns `bk`, doubled when full."""
    if cnt[slot] == bk.shape[1]:
        big = np.empty((bk.shape[0], 2 * bk.shape[1]), dtype=np.int32)
        for i in range(bk.shape[0]):
            for j in range(cnt[i]):
                big[i, j] = bk[i, j]
        bk = big
    bk[slot, cnt[slot]] = v
    cnt[slot] += 1
    return bk


@njit(cache=True, nogil=True)
def _scan_bucket(cf, h, w, cut, inv, nb, b, bk, cnt, dist, par, st, sh, odist, mu, ma, mb,
                 dr, dc, off):
    """Expand every open cell of bucket `b` of one side. `st` holds both sides' states
    (0 unseen, 1 open, 2 expanded), this side's at bit `sh`, the other's at `2 - sh`, so
    one byte read tells both. (mu, ma, mb) is the cheapest meeting so far, `ma` this
    side's cell. Returns (bucket array, possibly grown; mu, ma, mb; cells expanded)."""
    d2 = 1.4142135623730951
    osh = 2 - sh
    slot = b % nb
    expanded = 0
    while cnt[slot] > 0:
        cnt[slot] -= 1
        u = bk[slot, cnt[slot]]
        su = st[u]
        if (su >> sh) & 3 != 1:
            continue  # stale: expanded since this entry was filed
        st[u] = su ^ (3 << sh)  # open (1) -> expanded (2)
        expanded += 1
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
            cv = cf[v]
            if k >= 4:
                nd = du + 0.5 * (cu + cv) * d2
                if not cut:
                    blocked = (cf[u + dr[k] * w] == np.inf) | (cf[u + dc[k]] == np.inf)
                    nd = np.inf if blocked else nd
            else:
                nd = du + 0.5 * (cu + cv) * 1.0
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
                bk = _push(bk, cnt, nbk % nb, v)
    return bk, mu, ma, mb, expanded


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
    st[s] = 1
    st[g] = 1 << 2
    bkf = _push(bkf, cntf, 0, s)
    bkb = _push(bkb, cntb, 0, g)
    mu = np.inf
    ma = -1
    mb = -1
    expanded = 0
    bf = 0
    bb = 0
    # a side that runs dry has settled every cell it can reach, the other end included
    # if reachable, and offered the route through it: mu is then final
    fwd = True
    while cntf.sum() > 0 and cntb.sum() > 0:
        if (bf + bb) * width >= mu:
            break
        if (bf + bb) % run == 0:
            fwd = bf <= bb  # a side keeps the scan for `run` buckets: its front stays cached
        if fwd:
            bkf, mu, ma, mb, e = _scan_bucket(cf, h, w, cut, inv, nb, bf, bkf, cntf, distf,
                                              parf, st, 0, distb, mu, ma, mb, dr, dc, off)
            bf += 1
        else:
            bkb, mu, mb, ma, e = _scan_bucket(cf, h, w, cut, inv, nb, bb, bkb, cntb, distb,
                                              parb, st, 2, distf, mu, mb, ma, dr, dc, off)
            bb += 1
        expanded += e
    return mu, ma, mb, expanded


@njit(cache=True, nogil=True)
def _join(parf, parb, w, a, b):
    """Flat cells of the route: `a`'s forward chain back to the start, then `b`'s
    backward chain on to the goal (`a == b` when start is goal)."""
    _, _, off = _moves(w)
    nf = 1
    v = a
    while parf[v] != -1:
        v -= off[parf[v]]
        nf += 1
    nb_ = 0
    if b != a:
        nb_ = 1
        v = b
        while parb[v] != -1:
            v -= off[parb[v]]
            nb_ += 1
    out = np.empty(nf + nb_, dtype=np.int64)
    v = a
    i = nf - 1
    out[i] = v
    while parf[v] != -1:
        v -= off[parf[v]]
        i -= 1
        out[i] = v
    if b != a:
        v = b
        i = nf
        out[i] = v
        while parb[v] != -1:
            v -= off[parb[v]]
            i += 1
            out[i] = v
    return out
