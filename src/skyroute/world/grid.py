"""The 2.5D world on the ground grid: `World`, the class ids it is painted with, and its
two primitives, a box and a tree.

A `World` holds, per ground cell, what lies on the ground (label, albedo) and up to
two things standing above it: a *low* solid column from the ground up to `low_h` (a
building, a vehicle, a tree trunk) and a *high* slab between `high_bot` and `high_top`
(a tree canopy, which roads and cars can pass under). That is all the renderer needs to
trace rays exactly, and it keeps the ground under every occluder known.

Small controlled worlds for tests and experiments are built with `World.empty` and
`World.add_box` / `World.add_tree`; `skyroute.world.layout.generate_world` draws a random
city.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from skyroute.classes import id_of
from skyroute.errors import SkyrouteError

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

    Examples
    --------
    >>> w = World.empty(8).add_box(2, 2, 4, 5, height_m=10.0)
    >>> int((w.ground_labels == BUILDING).sum()), w.max_height
    (6, 10.0)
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
