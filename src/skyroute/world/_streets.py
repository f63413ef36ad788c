"""The street grid of a random city (step 2 of `layout.generate_world`): two families of
parallel roads with sidewalks, missing segments, perhaps a canal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyroute.world._frame import _Frame
from skyroute.world.style import Style


def _road_lines(rng: np.random.Generator, lo: float, hi: float, style: Style):
    """Centre positions, widths and sidewalk widths of parallel roads covering [lo, hi]."""
    widths = np.array(style.road_widths)
    pw = np.array(style.road_width_p)
    pos, out = lo - rng.uniform(10.0, 60.0), []
    while True:
        w = float(rng.choice(widths, p=pw))
        sw = float(rng.uniform(*style.sidewalk_m))
        out.append((pos, w, sw))
        if pos > hi + 10.0 and len(out) >= 2:
            break
        pos += float(rng.uniform(*style.block_m)) + w
    a = np.array(out, dtype=np.float64)
    return a[:, 0], a[:, 1], a[:, 2]


def _nearest_line(coord: np.ndarray, centres: np.ndarray, widths: np.ndarray):
    """Index of the nearest road (by edge distance) and the signed offset from its centre."""
    k = np.clip(np.searchsorted(centres, coord), 1, len(centres) - 1)
    a, b = k - 1, k
    ea = np.abs(coord - centres[a]) - widths[a] / 2
    eb = np.abs(coord - centres[b]) - widths[b] / 2
    idx = np.where(ea <= eb, a, b)
    return idx, coord - centres[idx]


@dataclass
class _Streets:
    """Roads of the two families (u: constant u, v: constant v) and what they cover."""

    ru: np.ndarray  # centres, widths, sidewalk widths of the u-family roads
    rwu: np.ndarray
    rsu: np.ndarray
    rv: np.ndarray
    rwv: np.ndarray
    rsv: np.ndarray
    pres_u: np.ndarray  # which segments exist
    pres_v: np.ndarray
    ku: np.ndarray  # per cell: nearest road of each family and the offset from its centre
    du: np.ndarray
    kv: np.ndarray
    dv: np.ndarray
    pu: np.ndarray  # per cell: that road's segment exists
    pv: np.ndarray
    half_u: np.ndarray
    half_v: np.ndarray
    road_u: np.ndarray  # masks
    road_v: np.ndarray
    road: np.ndarray
    walk: np.ndarray
    gap: np.ndarray
    canal: np.ndarray


def _streets(rng: np.random.Generator, f: _Frame, style: Style) -> _Streets:
    """Step 2: the street grid, with missing segments (T-junctions, plazas) and perhaps a
    canal in place of one street (the crossing streets bridge it at grade)."""
    U, V = f.U, f.V
    ru, rwu, rsu = _road_lines(rng, U.min(), U.max(), style)
    rv, rwv, rsv = _road_lines(rng, V.min(), V.max(), style)
    nu, nv = len(ru), len(rv)
    pres_u = rng.random((nu, nv + 1)) > 0.12  # segment of vertical road i between h-roads
    pres_v = rng.random((nv, nu + 1)) > 0.12

    ku, du = _nearest_line(U, ru, rwu)
    kv, dv = _nearest_line(V, rv, rwv)
    segv = np.searchsorted(rv, V)  # which segment of a vertical road a pixel lies on
    segu = np.searchsorted(ru, U)
    pu = pres_u[ku, segv]
    pv = pres_v[kv, segu]
    half_u, half_v = rwu[ku] / 2, rwv[kv] / 2
    walk_u, walk_v = half_u + rsu[ku], half_v + rsv[kv]
    road_u = (np.abs(du) < half_u) & pu
    road_v = (np.abs(dv) < half_v) & pv
    road = road_u | road_v
    walk = ((np.abs(du) < walk_u) & pu | (np.abs(dv) < walk_v) & pv) & ~road
    gap = (((np.abs(du) < walk_u) & ~pu) | ((np.abs(dv) < walk_v) & ~pv)) & ~road & ~walk
    canal = np.zeros_like(road)
    if style.canal_p > 0 and rng.random() < style.canal_p:
        inside = np.nonzero((ru > U.min() + 10) & (ru < U.max() - 10))[0]
        if len(inside):
            i = int(rng.choice(inside))
            canal = road_u & (ku == i) & ~road_v
            road_u = road_u & ~canal
            road = road_u | road_v
    return _Streets(ru, rwu, rsu, rv, rwv, rsv, pres_u, pres_v, ku, du, kv, dv, pu, pv,
                    half_u, half_v, road_u, road_v, road, walk, gap, canal)
