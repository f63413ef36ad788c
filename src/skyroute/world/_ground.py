"""What is painted on the ground of a random city (steps 4 and 5 of
`layout.generate_world`): lane markings, and the albedo of every ground class."""

from __future__ import annotations

import numpy as np

from skyroute.world._blocks import _Blocks
from skyroute.world._frame import _fine, _Frame, _noise
from skyroute.world._streets import _Streets
from skyroute.world.grid import BARE, MARK, ROAD, VEG, WALK, WATER, World
from skyroute.world.style import Style


def _lane_markings(rng: np.random.Generator, f: _Frame, s: _Streets, b: _Blocks,
                   style: Style) -> tuple[np.ndarray, np.ndarray, bool]:
    """Step 4: painted lines (edge, centre, lane lines, zebra crossings, parking stalls):
    the marking mask, its centre lines, and whether centre lines are yellow."""
    n = f.n
    U, V = f.U, f.V
    line = 0.17  # half width of a painted line, metres
    yellow = rng.random() < 0.4
    cw_u = rng.random((len(s.ru), len(s.rv))) < 0.6  # crosswalks at junctions
    ri = np.nonzero(s.road)
    sdu, sdv, sku, skv = s.du[ri], s.dv[ri], s.ku[ri], s.kv[ri]
    shu, shv = s.half_u[ri], s.half_v[ri]
    junc_v = (np.abs(sdv) < shv + s.rsv[skv] + 4.5) & s.pv[ri]  # near a crossing h-road
    junc_u = (np.abs(sdu) < shu + s.rsu[sku] + 4.5) & s.pu[ri]
    dash_ph = rng.uniform(0, 10, 2)
    key = cw_u[sku, skv]
    marks_r = np.zeros(len(sdu), bool)
    centre_r = np.zeros(len(sdu), bool)
    for (d, along, half, on_road, junc, ph, other_d, other_half, other_walk) in (
        (sdu, V[ri], shu, s.road_u[ri], junc_v, dash_ph[0], sdv, shv, s.rsv[skv]),
        (sdv, U[ri], shv, s.road_v[ri], junc_u, dash_ph[1], sdu, shu, s.rsu[sku]),
    ):
        ad = np.abs(d)
        wide = half >= 6.0
        park_strip = (half >= 4.5) & ~wide
        edge_off = np.where(park_strip, half - 2.4, half - 0.5)
        edge = np.abs(ad - edge_off) < line
        dashed = ((along + ph) % 8.0) < 3.5
        centre = np.where(wide, np.abs(ad - 0.3) < line * 0.9, (ad < line) & dashed)
        lanes = wide & (np.abs(ad - half / 2) < line) & (((along + ph) % 9.0) < 3.0)
        m = on_road & ~junc & (edge | centre | lanes)
        # crosswalk stripes just outside the junction
        other = np.abs(other_d)
        band = (other > other_half + other_walk * 0.2 + 0.6) & \
               (other < other_half + other_walk * 0.2 + 3.6)
        zebra = on_road & junc & band & key & ((d % 1.2) < 0.6) & (ad < half - 0.3)
        marks_r |= m | zebra
        centre_r |= on_road & ~junc & centre
    marks = np.zeros((n, n), bool)
    centre_marks = np.zeros((n, n), bool)
    marks[ri] = marks_r
    centre_marks[ri] = centre_r
    # parking stalls
    pi = np.nonzero(b.interior & (b.bt == 2))
    pbu, pbv = b.bu[pi], b.bv[pi]
    a_loc = U[pi] - (s.ru[pbu] + s.rwu[pbu] / 2 + s.rsu[pbu])
    b_loc = V[pi] - (s.rv[pbv] + s.rwv[pbv] / 2 + s.rsv[pbv])
    bm = b_loc % 13.0
    stall = ((a_loc % 2.6) < 0.15) & (((bm > 0.5) & (bm < 5.5)) | ((bm > 7.5) & (bm < 12.5)))
    marks[pi] |= stall
    if not style.markings:  # unmarked streets: the draws above keep the city the same
        marks[:] = False
        centre_marks[:] = False
    return marks, centre_marks, bool(yellow)


def _paint_ground(rng: np.random.Generator, w: World, f: _Frame, s: _Streets, b: _Blocks,
                  style: Style, centre_marks: np.ndarray, yellow: bool) -> np.ndarray:
    """Step 5: albedo of the ground, each class computed on its own pixels (worn patches
    of lawn become bare ground where the style says so). Returns the fine noise."""
    n, mpp = f.n, f.mpp
    U, V = f.U, f.V
    gl, rgb = w.ground_labels, w.ground_rgb
    nu, nv = len(s.ru), len(s.rv)
    low = _noise(rng, n, 20.0 / mpp)
    mid = _noise(rng, n, 3.0 / mpp)
    fine = _fine(rng, n)
    road_base = rng.uniform(*style.road_base)
    road_var = rng.uniform(-9.0, 9.0, nu + nv)
    tint = rng.uniform(-4, 4, 3)
    is_road = (gl == ROAD) | (gl == MARK)
    ii = np.nonzero(is_road)
    rid = np.where(s.road_u[ii], s.ku[ii], nu + s.kv[ii])
    g_r = road_base + road_var[rid] + 7.0 * low[ii] + 3.0 * mid[ii] + 4.5 * fine[ii]
    patch = (_noise(rng, n, 6.0 / mpp) > 0.55) & (rng.random() < 0.7)
    g_r = g_r - 14.0 * patch[ii]
    g = np.zeros((n, n), g_r.dtype)
    g[ii] = g_r
    for ch in range(3):
        rgb[..., ch][ii] = g_r * style.road_tone[ch] + tint[ch] + (ch == 2) * style.road_blue
    # sidewalks: slabs with joints, kerb line
    sw_base = rng.uniform(*style.walk_base)
    wi = np.nonzero(gl == WALK)
    uw, vw, adu, adv = U[wi], V[wi], np.abs(s.du[wi]), np.abs(s.dv[wi])
    hu_w, hv_w = s.half_u[wi], s.half_v[wi]
    joint = ((uw % 1.5) < 0.12) | ((vw % 1.5) < 0.12)
    sw = sw_base + 6.0 * low[wi] + 4.0 * fine[wi] - 18.0 * joint
    kerb = s.walk[wi] & (((adu - hu_w) < 0.3) & s.pu[wi] & (adu > hu_w) |
                         ((adv - hv_w) < 0.3) & s.pv[wi] & (adv > hv_w))
    sw = sw + 25.0 * kerb
    swt = np.array(style.walk_tone)
    for ch in range(3):
        rgb[..., ch][wi] = sw * swt[ch]
    # vegetation: per-block grass colour, dirt patches
    grass = np.array([rng.uniform(*r) for r in style.grass])
    gvar_tab = rng.uniform(-12, 12, (nu, nv))
    dirt = np.clip(_noise(rng, n, 5.0 / mpp) - 0.45, 0, 1) * 2.0
    if style.bare_patches:
        gl[(gl == VEG) & (dirt > 0.6)] = BARE
    vi = np.nonzero(gl == VEG)
    gvar, dirt_v = gvar_tab[b.bu[vi], b.bv[vi]], dirt[vi]
    low_v, mid_v, fine_v = low[vi], mid[vi], fine[vi]
    dirt_col = np.array(style.dirt)
    for ch in range(3):
        val = grass[ch] + gvar * (1.0 if ch == 1 else 0.6) + 12.0 * low_v + 8.0 * mid_v \
            + 7.0 * fine_v
        val = val * (1 - dirt_v) + dirt_col[ch] * dirt_v
        rgb[..., ch][vi] = val
    # bare ground (sand, dirt) and open water: the same noise, no draws of their own
    bi = np.nonzero(gl == BARE)
    bvar = gvar_tab[b.bu[bi], b.bv[bi]] * 0.5
    for ch in range(3):
        rgb[..., ch][bi] = style.bare[ch] + bvar + 10.0 * low[bi] + 7.0 * mid[bi] \
            + 6.0 * fine[bi]
    qi = np.nonzero(gl == WATER)
    for ch in range(3):
        rgb[..., ch][qi] = style.water[ch] + 5.0 * low[qi] + 2.5 * mid[qi] + 1.5 * fine[qi]
    # markings: white (or yellow centre lines), worn
    mi = np.nonzero(gl == MARK)
    wear = 0.82 + 0.1 * mid[mi] + 0.05 * fine[mi]
    white = np.array([228.0, 228.0, 220.0])
    yel = np.array([222.0, 182.0, 60.0])
    cm = centre_marks[mi] & yellow
    for ch in range(3):
        col = np.where(cm, yel[ch], white[ch])
        rgb[..., ch][mi] = col * wear + g[mi] * (1 - wear)
    return fine
