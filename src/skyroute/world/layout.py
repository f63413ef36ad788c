"""Procedural city plan → 2.5D world on the ground grid (same resolution as the image).

A `World` holds, per ground cell, what lies on the ground (label, albedo) and up to
two things standing above it: a *low* solid column from the ground up to `low_h` (a
building, a vehicle, a tree trunk) and a *high* slab between `high_bot` and `high_top`
(a tree canopy, which roads and cars can pass under). That is all the renderer needs to
trace rays exactly, and it keeps the ground under every occluder known.

`generate_world` draws a random city from a `numpy.random.Generator`; small
controlled worlds for tests and experiments are built with `World.empty` and
`World.add_box` / `World.add_tree`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from skyroute.classes import id_of
from skyroute.errors import SkyrouteError
from skyroute.world.style import CLASSIC, Range, Style

ROAD = id_of("road")
MARK = id_of("lane_marking")
WALK = id_of("sidewalk")
VEG = id_of("vegetation")
TREE = id_of("tree")
BUILDING = id_of("building")
VEHICLE = id_of("vehicle")
WATER = id_of("water")
BARE = id_of("bare_ground")
NONE = 255

#: Default world options (see docs/world.md). Camera options live in `make_scene`.
WORLD_DEFAULTS: dict = {
    "height_range_m": (5.0, 40.0),  # building heights, metres (most are low, a few tall)
    "density": 0.85,  # probability that a lot in a built block holds a building
    "tree_density": 1.0,  # multiplier on street, park and garden trees
    "vehicle_density": 1.0,  # multiplier on parked and moving vehicles
    "rotation_deg": None,  # street grid orientation; None = random per seed
    "sun_elevation_deg": None,  # None = random in [35, 70]
    "sun_azimuth_deg": None,  # None = random
}

GROUND_COLOURS = {
    ROAD: (92.0, 92.0, 96.0),
    MARK: (228.0, 228.0, 222.0),
    WALK: (178.0, 174.0, 166.0),
    VEG: (88.0, 128.0, 60.0),
    TREE: (80.0, 60.0, 40.0),
    BUILDING: (120.0, 120.0, 120.0),
    VEHICLE: (60.0, 60.0, 60.0),
    WATER: (45.0, 75.0, 85.0),
    BARE: (150.0, 130.0, 100.0),
}


@dataclass
class World:
    """The 2.5D city on the ground grid; all arrays `(N, N)` (colours `(N, N, 3)` float32,
    0–255 albedo before lighting).

    Sun direction: `sun_azimuth_deg` is measured from the image's "up" (row −1) towards the
    right (col +1); `sun_elevation_deg` above the horizon.
    """

    ground_labels: np.ndarray
    ground_rgb: np.ndarray
    low_h: np.ndarray
    low_cls: np.ndarray
    low_rgb: np.ndarray
    wall_rgb: np.ndarray
    normal: np.ndarray  # (N, N, 2) outward horizontal unit normal (d_row, d_col) of low walls
    high_bot: np.ndarray
    high_top: np.ndarray
    high_cls: np.ndarray
    high_rgb: np.ndarray
    sun_elevation_deg: float = 55.0
    sun_azimuth_deg: float = 135.0
    info: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        return int(self.ground_labels.shape[0])

    @property
    def heights(self) -> np.ndarray:
        """Height of the top surface above each ground cell, metres (0 on open ground)."""
        return np.maximum(self.low_h, self.high_top).astype(np.float32)

    @property
    def max_height(self) -> float:
        return float(self.heights.max()) if self.heights.size else 0.0

    @classmethod
    def empty(cls, size: int, ground: int = ROAD, colour: tuple[float, float, float] | None = None,
              **sun: float) -> World:
        """A flat world covered by one ground class: the start of a controlled test world."""
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size <= 0:
            raise SkyrouteError(f"size must be a positive integer, got {size!r}")
        n = int(size)
        col = np.array(colour if colour is not None else GROUND_COLOURS[ground], np.float32)
        z = np.zeros((n, n), np.float32)
        return cls(
            ground_labels=np.full((n, n), ground, np.uint8),
            ground_rgb=np.broadcast_to(col, (n, n, 3)).copy(),
            low_h=z.copy(), low_cls=np.full((n, n), NONE, np.uint8),
            low_rgb=np.zeros((n, n, 3), np.float32), wall_rgb=np.zeros((n, n, 3), np.float32),
            normal=np.zeros((n, n, 2), np.float32),
            high_bot=z.copy(), high_top=z.copy(), high_cls=np.full((n, n), NONE, np.uint8),
            high_rgb=np.zeros((n, n, 3), np.float32), **sun,
        )

    def add_box(self, r0: int, c0: int, r1: int, c1: int, height_m: float,
                cls: int = BUILDING, roof: tuple[float, float, float] = (150.0, 140.0, 130.0),
                wall: tuple[float, float, float] | None = None) -> World:
        """Put a solid axis-aligned box on cells `[r0:r1, c0:c1]` (a building or vehicle);
        its footprint becomes ground label `cls`. Returns `self` for chaining."""
        if not height_m > 0:
            raise SkyrouteError(f"box height must be > 0, got {height_m}")
        sl = (slice(r0, r1), slice(c0, c1))
        self.low_h[sl] = height_m
        self.low_cls[sl] = cls
        self.ground_labels[sl] = cls
        self.low_rgb[sl] = roof
        self.wall_rgb[sl] = wall if wall is not None else tuple(0.8 * x for x in roof)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        dist = np.stack([rr - r0, r1 - 1 - rr, cc - c0, c1 - 1 - cc])
        side = np.argmin(dist, axis=0)
        nrm = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], np.float32)
        self.normal[sl] = nrm[side]
        return self

    def add_tree(self, r: float, c: float, radius_px: float, height_m: float,
                 bottom_m: float | None = None,
                 colour: tuple[float, float, float] = (60.0, 100.0, 45.0)) -> World:
        """Put a tree (dome canopy between `bottom_m` and `height_m` over a thin trunk)
        centred on ground position (r, c) (pixel-centre coordinates)."""
        _paint_tree(self, r, c, radius_px, height_m,
                    0.4 * height_m if bottom_m is None else bottom_m,
                    np.asarray(colour, np.float32), None,
                    _sun_horizontal(self.sun_azimuth_deg), (0.0, 0.0),
                    math.radians(self.sun_elevation_deg))
        return self


# --------------------------------------------------------------------------- noise helpers


def _noise(rng: np.random.Generator, n: int, cell_px: float) -> np.ndarray:
    """Smooth value noise in about [-1, 1] with features `cell_px` pixels across."""
    cell_px = max(float(cell_px), 1.0)
    g = max(2, int(math.ceil(n / cell_px)) + 2)
    small = rng.uniform(-1.0, 1.0, (g, g)).astype(np.float32)
    side = max(n, int(g * cell_px))
    big = cv2.resize(small, (side, side), interpolation=cv2.INTER_CUBIC)
    return np.ascontiguousarray(big[:n, :n])


def _fine(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.standard_normal((n, n), dtype=np.float32)


# --------------------------------------------------------------------------- the city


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


def _rot_vectors(theta: float):
    """Unit vectors of the u and v axes in image (row, col)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([s, c]), np.array([c, -s])


def _check_options(options: dict) -> dict:
    """The world options with defaults filled in; a clear error for a bad one."""
    opts = dict(WORLD_DEFAULTS)
    unknown = set(options) - set(opts)
    if unknown:
        raise SkyrouteError(
            f"unknown world option(s): {', '.join(sorted(unknown))}; "
            f"known: {', '.join(sorted(opts))}")
    opts.update(options)
    hlo, hhi = (float(x) for x in opts["height_range_m"])
    if not (0 < hlo <= hhi):
        raise SkyrouteError(f"height_range_m must be 0 < low <= high, got {opts['height_range_m']}")
    for key in ("density", "tree_density", "vehicle_density"):
        if not (0 <= float(opts[key])):
            raise SkyrouteError(f"{key} must be >= 0, got {opts[key]}")
    return opts


@dataclass
class _Frame:
    """The street grid's frame: metric coordinates (u, v) of every cell, the sun."""

    n: int
    mpp: float
    theta: float
    ou: float
    ov: float
    U: np.ndarray
    V: np.ndarray
    elev: float
    azim: float

    def to_px(self, uu: np.ndarray, vv: np.ndarray):
        """(u, v) in metres → (row, col) pixel-centre coordinates."""
        ct, st = math.cos(self.theta), math.sin(self.theta)
        cen = self.n / 2 - 0.5
        x = (uu - self.ou) * ct - (vv - self.ov) * st
        y = (uu - self.ou) * st + (vv - self.ov) * ct
        return y / self.mpp + cen, x / self.mpp + cen

    def rect(self, u0: float, u1: float, v0: float, v1: float, pad: float = 1.0):
        """The window of cells (a pair of slices) around the (u, v) rectangle, padded by
        `pad` pixels, or `None` when the rectangle misses the image."""
        rr, cc = self.to_px(np.array([u0, u0, u1, u1]), np.array([v0, v1, v0, v1]))
        n = self.n
        r0 = max(0, int(math.floor(rr.min() - pad)))
        r1 = min(n, int(math.ceil(rr.max() + pad)) + 1)
        c0 = max(0, int(math.floor(cc.min() - pad)))
        c1 = min(n, int(math.ceil(cc.max() + pad)) + 1)
        if r0 >= r1 or c0 >= c1:
            return None
        return (slice(r0, r1), slice(c0, c1))

    def normals(self) -> np.ndarray:
        """Outward wall normals in (row, col) of the faces u0, u1, v0, v1 of a box."""
        uvec, vvec = _rot_vectors(self.theta)
        return np.array([-uvec, uvec, -vvec, vvec], np.float32)


def _frame(rng: np.random.Generator, n: int, mpp: float, opts: dict, style: Style) -> _Frame:
    """Step 1: orientation of the street grid, the sun, the grid's offset."""
    if opts["rotation_deg"] is None:
        theta = 0.0 if rng.random() < 0.35 else float(rng.uniform(0.0, math.pi / 2))
    else:
        theta = math.radians(float(opts["rotation_deg"]))
    elev = float(opts["sun_elevation_deg"]) if opts["sun_elevation_deg"] is not None \
        else float(rng.uniform(*style.sun_elevation_deg))
    azim = float(opts["sun_azimuth_deg"]) if opts["sun_azimuth_deg"] is not None \
        else float(rng.uniform(0.0, 360.0))
    ou, ov = rng.uniform(0.0, 200.0, 2)
    xs = ((np.arange(n, dtype=np.float64) + 0.5) - n / 2) * mpp
    X, Y = np.meshgrid(xs, xs)
    ct, st = math.cos(theta), math.sin(theta)
    U = X * ct + Y * st + ou
    V = -X * st + Y * ct + ov
    return _Frame(n, mpp, theta, float(ou), float(ov), U, V, elev, azim)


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


@dataclass
class _Blocks:
    """The blocks between the streets: which block each cell is in and its type."""

    bu: np.ndarray
    bv: np.ndarray
    btype: np.ndarray  # (nu, nv): 0 built, 1 park, 2 parking, 3 bare lot
    bt: np.ndarray  # per cell
    interior: np.ndarray  # per cell: inside a block (not street, sidewalk or gap)

    def extent(self, s: _Streets, i: int, j: int) -> tuple[float, float, float, float]:
        """(u0, u1, v0, v1) of block (i, j) inside its sidewalks."""
        return (s.ru[i] + s.rwu[i] / 2 + s.rsu[i], s.ru[i + 1] - s.rwu[i + 1] / 2 - s.rsu[i + 1],
                s.rv[j] + s.rwv[j] / 2 + s.rsv[j], s.rv[j + 1] - s.rwv[j + 1] / 2 - s.rsv[j + 1])

    def keys(self) -> list[tuple[int, int]]:
        """The blocks that appear in the image, in a fixed order."""
        keys = np.unique(self.bu * 10007 + self.bv)
        return [(int(k // 10007), int(k % 10007)) for k in keys]


def _blocks(rng: np.random.Generator, f: _Frame, s: _Streets, style: Style,
            gl: np.ndarray) -> _Blocks:
    """Step 3: block types and the ground labels of streets and blocks (courtyards, park
    paths, parking lots, bare lots, ponds)."""
    U, V = f.U, f.V
    nu, nv = len(s.ru), len(s.rv)
    bu = np.clip(np.searchsorted(s.ru, U) - 1, 0, nu - 2)
    bv = np.clip(np.searchsorted(s.rv, V) - 1, 0, nv - 2)
    p = style.block_p
    btype = rng.choice(len(p), size=(nu, nv), p=p)  # 0 built, 1 park, 2 parking, 3 bare
    paved = rng.random((nu, nv)) < style.paved_p  # built blocks: paved courtyards vs lawns
    interior = ~s.road & ~s.walk & ~s.gap & ~s.canal
    bt = btype[bu, bv]
    gl[interior & (bt == 0) & paved[bu, bv]] = WALK
    gl[interior & (bt == 2)] = ROAD
    if style.open_ground != VEG:
        gl[interior & (bt == 1)] = VEG  # parks are lawn even where open ground is not
    gl[interior & (bt == 3)] = BARE
    # park paths
    bcu = (s.ru[bu] + s.ru[bu + 1]) / 2
    bcv = (s.rv[bv] + s.rv[bv + 1]) / 2
    path_w = 1.0 + 0.8 * (btype[bu, bv] == 1)
    gl[interior & (bt == 1) & ((np.abs(U - bcu) < path_w) | (np.abs(V - bcv) < path_w))] = WALK
    if style.pond_p > 0:
        pond = rng.random((nu, nv)) < style.pond_p
        shift = rng.uniform(-0.15, 0.15, (2, nu, nv))
        axes = rng.uniform(0.18, 0.36, (2, nu, nv))
        lu = s.ru[bu + 1] - s.ru[bu]
        lv = s.rv[bv + 1] - s.rv[bv]
        eu = (U - bcu - shift[0][bu, bv] * lu) / (axes[0][bu, bv] * lu)
        ev = (V - bcv - shift[1][bu, bv] * lv) / (axes[1][bu, bv] * lv)
        gl[interior & (bt == 1) & pond[bu, bv] & (eu * eu + ev * ev < 1.0)] = WATER
    gl[s.walk] = WALK
    gl[s.road] = ROAD
    gl[s.gap] = style.open_ground
    gl[s.canal] = WATER
    return _Blocks(bu, bv, btype, bt, interior)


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


def _vehicles(rng: np.random.Generator, w: World, f: _Frame, s: _Streets, b: _Blocks,
              style: Style, opts: dict) -> list[tuple]:
    """Step 8: cars and vans parked along kerbs and in lots, a few moving in lanes."""
    veh_k = float(opts["vehicle_density"]) * style.vehicle_k
    U, V = f.U, f.V
    gl = w.ground_labels
    car_cols = np.array([[235, 235, 235], [30, 30, 32], [170, 172, 175], [110, 112, 115],
                         [160, 30, 30], [40, 60, 130], [25, 35, 70], [200, 200, 195],
                         [90, 70, 50], [60, 100, 70]], np.float32)
    cars: list[tuple] = []  # (cu, cv, along_u, length, width, height)

    def car_at(cu: float, cv: float, along_u: bool) -> None:
        van = rng.random() < 0.12
        length = rng.uniform(5.2, 6.0) if van else rng.uniform(4.1, 4.9)
        width = rng.uniform(1.95, 2.2) if van else rng.uniform(1.75, 1.95)
        height = rng.uniform(2.0, 2.5) if van else rng.uniform(1.4, 1.6)
        cars.append((cu, cv, along_u, length, width, height))

    vmin, vmax, umin, umax = V.min(), V.max(), U.min(), U.max()
    for lines, others, lo, hi, along_u in (
        ((s.ru, s.rwu, s.rsu), (s.rv, s.rwv, s.rsv), vmin, vmax, False),
        ((s.rv, s.rwv, s.rsv), (s.ru, s.rwu, s.rsu), umin, umax, True),
    ):
        cen_l, wid_l, _ = lines
        cen_o, wid_o, sw_o = others
        pres = s.pres_v if along_u else s.pres_u
        for i in range(len(cen_l)):
            half = wid_l[i] / 2
            for side in (-1.0, 1.0):
                if half >= 4.5 and half < 6.0:
                    p_park, off = 0.55, half - 1.2
                else:
                    p_park, off = 0.12, half - 1.0
                for t in np.arange(lo - 5, hi + 5, 6.2):
                    if rng.random() > p_park * veh_k:
                        continue
                    t2 = t + rng.uniform(-0.4, 0.4)
                    seg = int(np.searchsorted(cen_o, t2))
                    if not pres[i, min(seg, pres.shape[1] - 1)]:
                        continue
                    j = int(np.argmin(np.abs(cen_o - t2)))
                    if abs(t2 - cen_o[j]) < wid_o[j] / 2 + sw_o[j] + 6:
                        continue
                    o = cen_l[i] + side * off
                    car_at(t2, o, True) if along_u else car_at(o, t2, False)
            # moving traffic in lanes
            for t in np.arange(lo - 5, hi + 5, 9.0):
                if rng.random() > 0.07 * veh_k:
                    continue
                seg = int(np.searchsorted(cen_o, t))
                if not pres[i, min(seg, pres.shape[1] - 1)]:
                    continue
                o = cen_l[i] + rng.choice([-1, 1]) * (half / 4 if half >= 6 else half / 2 - 0.2)
                j = int(np.argmin(np.abs(cen_o - t)))
                if abs(t - cen_o[j]) < wid_o[j] / 2 + 1.0:
                    continue
                car_at(t, o, True) if along_u else car_at(o, t, False)
    # parking lots
    for i, j in b.keys():
        if b.btype[i, j] != 2:
            continue
        u0, u1, v0, v1 = b.extent(s, i, j)
        for a in np.arange(u0 + 1.3, u1 - 1.3, 2.6):
            for row0 in np.arange(v0, v1 - 5.5, 13.0):
                for vc in (row0 + 3.0, row0 + 10.0):
                    if vc + 2.5 < v1 and rng.random() < 0.5 * veh_k:
                        cars.append((a, vc, False, rng.uniform(4.1, 4.8),
                                     rng.uniform(1.75, 1.9), rng.uniform(1.4, 1.6)))
    nrm_tab = f.normals()
    for (cu, cvv, along_u, length, width, height) in cars:
        hu, hv = (length / 2, width / 2) if along_u else (width / 2, length / 2)
        sub = f.rect(cu - hu, cu + hu, cvv - hv, cvv + hv)
        if sub is None:
            continue
        uu, vv = U[sub], V[sub]
        inside = (np.abs(uu - cu) < hu) & (np.abs(vv - cvv) < hv) & \
            (w.low_h[sub] == 0) & (gl[sub] != WATER)
        if not inside.any():
            continue
        col = car_cols[rng.integers(len(car_cols))] * rng.uniform(0.9, 1.08)
        t = ((uu - cu) / length) if along_u else ((vv - cvv) / length)
        if rng.random() < 0.5:
            t = -t
        glass = ((t > 0.12) & (t < 0.3)) | ((t < -0.28) & (t > -0.4))
        body = np.where(glass[..., None], np.array([35.0, 40.0, 48.0]), col[None, None, :])
        dist = np.stack([uu - (cu - hu), (cu + hu) - uu, vv - (cvv - hv), (cvv + hv) - vv])
        side = np.argmin(dist, axis=0)
        w.low_h[sub][inside] = height
        w.low_cls[sub][inside] = VEHICLE
        gl[sub][inside] = VEHICLE
        w.low_rgb[sub][inside] = body[inside]
        w.wall_rgb[sub][inside] = col * 0.7
        w.normal[sub][inside] = nrm_tab[side[inside]]
    return cars


def _trees(rng: np.random.Generator, w: World, f: _Frame, s: _Streets, b: _Blocks,
           style: Style, opts: dict) -> list[tuple]:
    """Step 9: street trees along some sidewalks (overhanging the road), and trees in
    parks, gaps and gardens on open ground away from buildings."""
    tree_k = float(opts["tree_density"]) * style.tree_k
    n, mpp = f.n, f.mpp
    U, V = f.U, f.V
    gl = w.ground_labels
    leaf = _noise(rng, n, 0.9 / mpp) * 0.6 + 0.4 * _noise(rng, n, 0.45 / mpp)
    sun_h = _sun_horizontal(f.azim)
    trees: list[tuple] = []  # (u, v, radius_m, height, bottom)

    def tree_at(tu: float, tv: float, rad: float) -> None:
        hgt = rng.uniform(6.0, 14.0) * min(1.0, 0.6 + rad / 8)
        trees.append((tu, tv, rad, hgt, hgt * rng.uniform(0.3, 0.5)))

    vmin, vmax, umin, umax = V.min(), V.max(), U.min(), U.max()
    for lines, others, lo, hi, along_u in (
        ((s.ru, s.rwu, s.rsu), (s.rv, s.rwv, s.rsv), vmin, vmax, False),
        ((s.rv, s.rwv, s.rsv), (s.ru, s.rwu, s.rsu), umin, umax, True),
    ):
        cen_l, wid_l, sw_l = lines
        cen_o, wid_o, sw_o = others
        pres = s.pres_v if along_u else s.pres_u
        for i in range(len(cen_l)):
            for side in (-1.0, 1.0):
                if rng.random() > 0.4 * min(tree_k, 2.0):
                    continue
                spacing = rng.uniform(6.5, 12.0) / max(tree_k, 0.3)
                rad0 = rng.uniform(2.3, 4.2)
                for t in np.arange(lo - 5 + rng.uniform(0, spacing), hi + 5, spacing):
                    seg = int(np.searchsorted(cen_o, t))
                    if not pres[i, min(seg, pres.shape[1] - 1)]:
                        continue
                    j = int(np.argmin(np.abs(cen_o - t)))
                    if abs(t - cen_o[j]) < wid_o[j] / 2 + sw_o[j] + 3:
                        continue
                    o = cen_l[i] + side * (wid_l[i] / 2 + sw_l[i] * rng.uniform(0.45, 0.8))
                    rad = rad0 * rng.uniform(0.8, 1.2)
                    tree_at(t, o, rad) if along_u else tree_at(o, t, rad)
    # parks, gaps and gardens: random points on open ground, away from buildings
    n_try = int(n * n * mpp * mpp / 45.0 * tree_k)
    if n_try:
        rr = rng.integers(0, n, n_try)
        cc = rng.integers(0, n, n_try)
        keep = rng.random(n_try)
        for r_, c_, k_ in zip(rr, cc, keep, strict=True):
            lab = gl[r_, c_]
            parkish = b.bt[r_, c_] == 1 or s.gap[r_, c_]
            if (lab != VEG and lab != style.open_ground) or w.low_h[r_, c_] > 0:
                continue
            if k_ > (0.45 if parkish else 0.08):
                continue
            trees.append((U[r_, c_], V[r_, c_], rng.uniform(2.0, 5.5), 0, 0))
    for (tu, tv, rad, hgt, bot) in trees:
        if hgt == 0:
            hgt = rng.uniform(5.0, 15.0)
            bot = hgt * rng.uniform(0.25, 0.5)
        r, c = f.to_px(np.array(tu), np.array(tv))
        col = np.array([rng.uniform(*rg) for rg in style.leaves], np.float32)
        _paint_tree(w, float(r), float(c), rad / mpp, float(hgt), float(bot), col, leaf,
                    sun_h, rng.uniform(0, 2 * math.pi, 2), math.radians(f.elev))
    return trees


def generate_world(rng: np.random.Generator, size: int, metres_per_pixel: float,
                   style: Style | None = None, **options) -> World:
    """Draw a random city of `size`² cells at `metres_per_pixel`.

    Streets form a (possibly rotated) grid with varied spacing and widths, some segments
    missing (T-junctions, plazas); blocks hold buildings on lots, parks or parking lots;
    street trees overhang the roads; vehicles park along kerbs, in lots and drive in lanes.
    `style` (a `skyroute.world.style.Style`; default classic) sets materials,
    regional building patterns and water; the steps below run in a fixed order, each
    drawing from `rng` in turn, so the same generator state gives the same city.
    """
    style = CLASSIC if style is None else style
    opts = _check_options(options)
    f = _frame(rng, int(size), float(metres_per_pixel), opts, style)
    w = World.empty(f.n, ground=style.open_ground, sun_elevation_deg=f.elev,
                    sun_azimuth_deg=f.azim)
    s = _streets(rng, f, style)
    b = _blocks(rng, f, s, style, w.ground_labels)
    marks, centre_marks, yellow = _lane_markings(rng, f, s, b, style)
    w.ground_labels[marks] = MARK
    fine = _paint_ground(rng, w, f, s, b, style, centre_marks, yellow)
    buildings = _buildings(rng, w, f, s, b, style, opts, fine)
    n_pools = _pools(rng, w, f, b, style, buildings)
    cars = _vehicles(rng, w, f, s, b, style, opts)
    trees = _trees(rng, w, f, s, b, style, opts)
    w.info = {"rotation_deg": math.degrees(f.theta), "n_buildings": len(buildings),
              "n_vehicles": len(cars), "n_trees": len(trees), "style": style.name}
    if n_pools:
        w.info["n_pools"] = n_pools
    return w


def _sun_horizontal(azim_deg: float) -> tuple[float, float]:
    """Unit horizontal direction (d_row, d_col) towards the sun."""
    a = math.radians(azim_deg)
    return (-math.cos(a), math.sin(a))


def _paint_tree(w: World, r: float, c: float, radius_px: float, height_m: float, bottom_m: float,
                colour: np.ndarray, leaf: np.ndarray | None, sun_h: tuple[float, float],
                phase: tuple[float, float] | np.ndarray = (0.0, 0.0),
                elev: float = math.radians(55.0)) -> None:
    """Rasterise one dome canopy (slab `[bottom, dome]`) and its trunk into the world."""
    n = w.size
    if radius_px <= 0 or not (0 < bottom_m < height_m):
        raise SkyrouteError("a tree needs radius > 0 and 0 < bottom < height")
    R = radius_px * 1.2
    r0, r1 = max(0, int(r - R) - 1), min(n, int(r + R) + 2)
    c0, c1 = max(0, int(c - R) - 1), min(n, int(c + R) + 2)
    if r0 >= r1 or c0 >= c1:
        return
    rr, cc = np.mgrid[r0:r1, c0:c1].astype(np.float32)
    dr, dc = rr - r, cc - c
    d = np.hypot(dr, dc)
    phi = np.arctan2(dr, dc)
    rm = radius_px * (1.0 + 0.1 * np.sin(3 * phi + phase[0]) + 0.07 * np.sin(5 * phi + phase[1]))
    x = d / rm
    inside = x < 1.0
    z = bottom_m + (height_m - bottom_m) * np.sqrt(np.clip(1 - x * x, 0, 1))
    sub = (slice(r0, r1), slice(c0, c1))
    upd = inside & (z > w.high_top[sub]) & (w.low_h[sub] < bottom_m)
    if not upd.any():
        return
    # dome shading: normal tilts outward with distance from the centre
    with np.errstate(invalid="ignore", divide="ignore"):
        ndr = np.where(d > 0, dr / np.maximum(d, 1e-6), 0) * np.clip(x, 0, 1)
        ndc = np.where(d > 0, dc / np.maximum(d, 1e-6), 0) * np.clip(x, 0, 1)
    nz = np.sqrt(np.clip(1 - ndr ** 2 - ndc ** 2, 0, 1))
    lam = (ndr * sun_h[0] + ndc * sun_h[1]) * math.cos(elev) + nz * math.sin(elev)
    shade = 0.7 + 0.4 * np.clip(lam, -0.3, 1.0)
    if leaf is not None:
        shade = shade * (1.0 + 0.22 * leaf[sub])
    w.high_top[sub][upd] = z[upd]
    w.high_bot[sub][upd] = bottom_m
    w.high_cls[sub][upd] = TREE
    w.high_rgb[sub][upd] = colour[None, :] * shade[upd][:, None]
    # trunk: one cell column up to the canopy
    tr, tc = int(r), int(c)
    if 0 <= tr < n and 0 <= tc < n and w.low_h[tr, tc] == 0:
        w.low_h[tr, tc] = bottom_m
        w.low_cls[tr, tc] = TREE
        w.ground_labels[tr, tc] = TREE
        w.low_rgb[tr, tc] = (80, 60, 40)
        w.wall_rgb[tr, tc] = (80, 60, 40)
