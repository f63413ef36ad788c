"""Buildings and pools of a random city (steps 6 and 7 of `layout.generate_world`): lots
with setbacks and stepped towers, or dense informal housing with its lanes; swimming
pools beside some buildings."""

from __future__ import annotations

import numpy as np

from skyroute.world._blocks import _Blocks
from skyroute.world._frame import _Frame, _noise
from skyroute.world._streets import _Streets
from skyroute.world.grid import BARE, BUILDING, ROAD, VEG, WALK, WATER, World
from skyroute.world.style import Range, Style


def _building_height(rng: np.random.Generator, hlo: float, hhi: float) -> float:
    """Most buildings are low (beta-skewed), 14 % tall (65–100 % of the maximum)."""
    if rng.random() < 0.14:
        return float(rng.uniform(0.65, 1.0) * hhi)
    return float(hlo + (min(hhi, max(hlo, 0.6 * hhi)) - hlo) * rng.beta(1.2, 3.0))


def _lots(rng: np.random.Generator, u0: float, u1: float, v0: float, v1: float,
          density: float, hlo: float, hhi: float, style: Style) -> list[tuple]:
    """Buildings of one ordinary block: 1–4 × 1–4 lots (or one block-filling building),
    setbacks, some stepped towers."""
    roofs = np.array(style.roofs, np.float32)
    walls = np.array(style.walls, np.float32)
    out: list[tuple] = []
    if rng.random() < 0.12:  # one big building over the whole block
        cuts_u, cuts_v = [u0, u1], [v0, v1]
    else:
        nlu = int(rng.integers(1, max(2, int((u1 - u0) // 13) + 1)))
        nlv = int(rng.integers(1, max(2, int((v1 - v0) // 13) + 1)))
        nlu, nlv = min(nlu, 4), min(nlv, 4)
        cuts_u = np.sort(np.concatenate([[u0, u1], rng.uniform(u0 + 5, u1 - 5, nlu - 1)]))
        cuts_v = np.sort(np.concatenate([[v0, v1], rng.uniform(v0 + 5, v1 - 5, nlv - 1)]))
    for a in range(len(cuts_u) - 1):
        for b in range(len(cuts_v) - 1):
            if rng.random() > density:
                continue
            sb = rng.uniform(*style.setback_m, 4) * (rng.random(4) < style.setback_p)
            sb = np.where(sb < 1.0, 0.0, sb)  # no sub-metre slivers between lots
            bu0, bu1 = cuts_u[a] + sb[0], cuts_u[a + 1] - sb[1]
            bv0, bv1 = cuts_v[b] + sb[2], cuts_v[b + 1] - sb[3]
            if bu1 - bu0 < 4 or bv1 - bv0 < 4:
                continue
            h = _building_height(rng, hlo, hhi)
            roof = roofs[rng.integers(len(roofs))] * rng.uniform(0.85, 1.12)
            wall = walls[rng.integers(len(walls))] * rng.uniform(0.85, 1.1)
            gravel = style.gravel_p > 0 and rng.random() < style.gravel_p
            out.append((bu0, bu1, bv0, bv1, h, roof, wall, gravel))
            if rng.random() < 0.25 and bu1 - bu0 > 10 and bv1 - bv0 > 10:  # stepped tower
                fu, fv = rng.uniform(0.35, 0.7, 2)
                tu0 = rng.uniform(bu0, bu1 - fu * (bu1 - bu0))
                tv0 = rng.uniform(bv0, bv1 - fv * (bv1 - bv0))
                th = min(hhi, h * rng.uniform(1.2, 1.8))
                out.append((tu0, tu0 + fu * (bu1 - bu0), tv0, tv0 + fv * (bv1 - bv0),
                            th, roof * 0.95, wall, gravel))
    return out


def _cuts(rng: np.random.Generator, lo: float, hi: float, step: Range,
          lane: Range) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """Split [lo, hi] by lanes about every `step` metres: (strips, lanes)."""
    strips, lanes, pos = [], [], lo
    while True:
        end = pos + float(rng.uniform(*step))
        if end > hi - step[0] / 2:
            strips.append((pos, hi))
            return strips, lanes
        width = float(rng.uniform(*lane))
        strips.append((pos, end))
        lanes.append((end, end + width))
        pos = end + width


def _informal(rng: np.random.Generator, u0: float, u1: float, v0: float, v1: float,
              density: float, hhi: float, style: Style) -> tuple[list[tuple], list[tuple]]:
    """One block of dense informal housing: narrow lanes every 10–24 m, and between them
    small houses (3–7 m) packed with gaps of 0–0.6 m. Returns (houses, lanes); a lane is
    `(u0, u1, v0, v1, class)`."""
    roofs = np.array(style.roofs, np.float32)
    walls = np.array(style.walls, np.float32)
    strips_u, lanes_u = _cuts(rng, u0, u1, (10.0, 24.0), (1.2, 2.6))
    strips_v, lanes_v = _cuts(rng, v0, v1, (16.0, 40.0), (1.2, 2.6))
    lane_cls = ROAD if rng.random() < 0.3 else BARE
    lanes = [(a, b, v0, v1, lane_cls) for a, b in lanes_u] + \
        [(u0, u1, a, b, lane_cls) for a, b in lanes_v]
    houses: list[tuple] = []
    fill = min(1.0, 1.1 * density)
    for su0, su1 in strips_u:
        for sv0, sv1 in strips_v:
            pu = su0
            while pu < su1 - 2.0:
                hu = min(float(rng.uniform(3.0, 7.0)), su1 - pu)
                pv = sv0
                while pv < sv1 - 2.0:
                    hv = min(float(rng.uniform(3.0, 7.0)), sv1 - pv)
                    gu, gv = rng.uniform(0.0, 0.6, 2) * (rng.random(2) < 0.5)
                    if rng.random() < fill and hu - gu >= 2.0 and hv - gv >= 2.0:
                        tall = rng.random() < 0.1
                        h = float(rng.uniform(7.0, 12.0) if tall else rng.uniform(2.8, 7.0))
                        roof = roofs[rng.integers(len(roofs))] * rng.uniform(0.8, 1.15)
                        wall = walls[rng.integers(len(walls))] * rng.uniform(0.85, 1.1)
                        houses.append((pu, pu + hu - gu, pv, pv + hv - gv, min(h, hhi),
                                       roof, wall, False))
                    pv += hv
                pu += hu
    return houses, lanes


def _buildings(rng: np.random.Generator, w: World, f: _Frame, s: _Streets, b: _Blocks,
               style: Style, opts: dict, fine: np.ndarray) -> list[tuple]:
    """Step 6: buildings on the built blocks (lots, or informal housing with its lanes),
    with roof texture (flat or gravel), parapets and rooftop units. Returns them."""
    hlo, hhi = (float(x) for x in opts["height_range_m"])
    density = min(1.0, float(opts["density"]))
    gl = w.ground_labels
    roof_tex = _noise(rng, f.n, 1.2 / f.mpp)
    nrm_tab = f.normals()
    buildings: list[tuple] = []
    lanes: list[tuple] = []
    for i, j in b.keys():
        if b.btype[i, j] != 0:
            continue
        u0, u1, v0, v1 = b.extent(s, i, j)
        if u1 - u0 < 6 or v1 - v0 < 6:
            continue
        if style.informal:
            houses, block_lanes = _informal(rng, u0, u1, v0, v1, density, hhi, style)
            buildings += houses
            lanes += block_lanes
        else:
            buildings += _lots(rng, u0, u1, v0, v1, density, hlo, hhi, style)
    for (lu0, lu1, lv0, lv1, cls) in lanes:
        sub = f.rect(lu0, lu1, lv0, lv1)
        if sub is None:
            continue
        uu, vv = f.U[sub], f.V[sub]
        inside = (uu >= lu0) & (uu < lu1) & (vv >= lv0) & (vv < lv1)
        gl[sub][inside] = cls
        base = np.array(style.bare if cls == BARE else style.road_tone) * \
            (0.9 if cls == BARE else float(np.mean(style.road_base)))
        w.ground_rgb[sub][inside] = base[None, :] + 6.0 * fine[sub][inside][:, None]
    for (bu0, bu1, bv0, bv1, h, roof, wall, gravel) in buildings:
        sub = f.rect(bu0, bu1, bv0, bv1)
        if sub is None:
            continue
        uu, vv = f.U[sub], f.V[sub]
        inside = (uu >= bu0) & (uu < bu1) & (vv >= bv0) & (vv < bv1)
        if not inside.any():
            continue
        dist = np.stack([uu - bu0, bu1 - uu, vv - bv0, bv1 - vv])
        side = np.argmin(dist, axis=0)
        edge = dist.min(axis=0)
        parapet = edge < 0.45
        tex = roof_tex[sub]
        shade = 1.0 + 0.06 * tex - 0.12 * parapet + (0.03 + 0.09 * gravel) * fine[sub]
        w.low_h[sub][inside] = h
        w.low_cls[sub][inside] = BUILDING
        gl[sub][inside] = BUILDING
        w.low_rgb[sub][inside] = (roof[None, :] * shade[inside][:, None])
        w.wall_rgb[sub][inside] = wall
        w.normal[sub][inside] = nrm_tab[side[inside]]
        # rooftop units: a few lighter boxes (colour only)
        for _ in range(int(rng.integers(0, 4))):
            au = rng.uniform(bu0 + 1, max(bu0 + 1.01, bu1 - 3))
            av = rng.uniform(bv0 + 1, max(bv0 + 1.01, bv1 - 3))
            sz = rng.uniform(1.0, 2.5, 2)
            unit = inside & (uu >= au) & (uu < au + sz[0]) & (vv >= av) & (vv < av + sz[1])
            w.low_rgb[sub][unit] = np.clip(roof * 1.25 + 20, 0, 255)
    return buildings


def _pools(rng: np.random.Generator, w: World, f: _Frame, b: _Blocks, style: Style,
           buildings: list[tuple]) -> int:
    """Step 7: swimming pools (water with a pale coping) on open ground beside some
    buildings. Returns how many."""
    if style.pool_p <= 0:
        return 0
    gl = w.ground_labels
    free = (gl == VEG) | (gl == BARE) | (gl == WALK)
    count = 0
    for (bu0, bu1, bv0, bv1, *_rest) in buildings:
        if rng.random() >= style.pool_p:
            continue
        length, width, gap = rng.uniform(4.0, 9.0), rng.uniform(2.5, 4.0), rng.uniform(0.8, 1.5)
        side, t = int(rng.integers(4)), float(rng.random())
        if side < 2:  # beyond the u0 or u1 face
            pu0 = bu0 - gap - width if side == 0 else bu1 + gap
            pv0 = bv0 + t * max(0.0, (bv1 - bv0) - length)
            rect = (pu0, pu0 + width, pv0, pv0 + length)
        else:
            pv0 = bv0 - gap - width if side == 2 else bv1 + gap
            pu0 = bu0 + t * max(0.0, (bu1 - bu0) - length)
            rect = (pu0, pu0 + length, pv0, pv0 + width)
        ru0, ru1, rv0, rv1 = rect
        sub = f.rect(ru0 - 0.5, ru1 + 0.5, rv0 - 0.5, rv1 + 0.5)
        if sub is None:
            continue
        uu, vv = f.U[sub], f.V[sub]
        outer = (uu >= ru0 - 0.5) & (uu < ru1 + 0.5) & (vv >= rv0 - 0.5) & (vv < rv1 + 0.5)
        if not outer.any() or not (free[sub][outer] & b.interior[sub][outer]).all():
            continue
        inner = (uu >= ru0) & (uu < ru1) & (vv >= rv0) & (vv < rv1)
        rim = outer & ~inner
        gl[sub][rim] = WALK
        w.ground_rgb[sub][rim] = (215.0, 212.0, 204.0)
        gl[sub][inner] = WATER
        depth = np.minimum.reduce([uu - ru0, ru1 - uu, vv - rv0, rv1 - vv])[inner]
        shade = 0.88 + 0.12 * np.clip(depth / 1.5, 0, 1)
        w.ground_rgb[sub][inner] = np.array(style.pool, np.float32)[None, :] * shade[:, None]
        free[sub][outer] = False
        count += 1
    return count
