"""Procedural city plan → 2.5D world on the ground grid (`skyroute.world.grid.World`).

`generate_world` draws a random city from a `numpy.random.Generator` in nine steps, each
in a module of its own and each drawing from the generator in turn: the frame and the sun
(`_frame`), the streets (`_streets`), the blocks (`_blocks`), the markings and the ground's
albedo (`_ground`), buildings and pools (`_buildings`), vehicles (`_vehicles`) and trees
(`_trees`).
"""

from __future__ import annotations

import math

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.world._blocks import _blocks
from skyroute.world._buildings import _buildings, _pools
from skyroute.world._frame import _frame
from skyroute.world._ground import _lane_markings, _paint_ground
from skyroute.world._streets import _streets
from skyroute.world._trees import _trees
from skyroute.world._vehicles import _vehicles
from skyroute.world.grid import MARK, World
from skyroute.world.style import CLASSIC, Style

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
