"""What the viewer knows and computes, without HTTP: perceptions made once, cost maps,
routes and layer pictures cached, routes planned on demand with
`skyroute.pipeline.route_on`.

Every answer is a plain value (dict, bytes) so that the web app only translates; files
come from the same `skyroute.io.outputs.route_files` that `skyroute plan` writes with.
Safe to call from many threads at once: the caches are locked, a value asked for by
several threads at once is built once (the others wait for it), the cached arrays are
only read (they stay writeable because numba compiles read-only arrays anew), and the
searches release the GIL, so threads plan on several cores. Every cache is keyed by the
observations' generation: `observe` and `reset` leave nothing stale behind.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from skyroute.classes import CLASSES, NUM_CLASSES, colorize, palette
from skyroute.errors import SkyrouteError
from skyroute.io.frames import MapFrame
from skyroute.io.images import encode_png
from skyroute.io.outputs import FILES, route_files
from skyroute.observe import observation_map, observed_perception
from skyroute.pipeline import DEFAULT_LAMBDA, DEFAULT_RISK, get_mode, risk_cost, route_on
from skyroute.planning import RISKS, check_cell, check_class_costs
from skyroute.viz.pictures import colour_scalar
from skyroute.viz.route import route_pictures

#: A route cell counts as on uncertain ground when its U is at least this. At the default
#: λ = 1000 (`pipeline.DEFAULT_LAMBDA`) that is where the risk term λ·U reaches 1, the cost
#: of a navigable class; with the shipped segmenter about the top 3-5 % of a city's pixels
#: are above it.
UNCERTAIN_U = 1e-3
#: The uncertainty layer is drawn on a log scale from this U (lower values share its colour).
U_FLOOR = 1e-6
#: Largest λ a query may ask for (the page's slider stops at 10⁵).
LAMBDA_MAX = 1e8
#: Cost maps kept (per perception, risk and λ): 8 MB each at 1024².
COST_CACHE = 8
#: Cost-layer pictures kept.
PICTURE_CACHE = 4
#: Routes kept per cached cost map (by start, goal, λ, snap): a repeated query (the page
#: asks the route, then its downloads; several users at the same ends) is answered without
#: a search. They go with their cost map when it leaves the cost cache, so a route never
#: holds on to a cost map the cache dropped; the cells of a 1024² route are ~20 kB.
ROUTE_CACHE = 64

LAYERS = {
    "photo": "the photo",
    "inpainted": "the image the segmenter saw (inpainted, or the photo)",
    "segmentation": "segmentation (arg-max of the MC mean)",
    "uncertainty": f"uncertainty U (log scale from {U_FLOOR:g})",
    "hidden": "hidden ground: the inpainted mask, or the amodal hidden-ground estimate",
    "cost": "cost map (log scale; black: may not be entered)",
    "observed": "cells observed or painted (POST /api/observe), in their class colours",
}
BASE_LAYERS = ("photo", "inpainted")


class _Build:
    """A value one thread is building for an `LRU`; others asking for it wait."""

    def __init__(self) -> None:
        self.done = threading.Event()
        self.value: Any = None
        self.ok = False


class LRU:
    """A small thread-safe least-recently-used cache. A missing key asked for by several
    threads at once is built once, by the first; the others wait for its value (and build
    it themselves if that build failed, so each gets its own error).

    Examples
    --------
    >>> cache, calls = LRU(2), []
    >>> [cache.get(k, lambda: calls.append(k) or k * 10) for k in (1, 1, 2, 3, 1)]
    [10, 10, 20, 30, 10]
    >>> calls, len(cache)
    ([1, 2, 3, 1], 2)
    """

    def __init__(self, size: int):
        self.size = int(size)
        self._items: OrderedDict[Hashable, Any] = OrderedDict()
        self._building: dict[Hashable, _Build] = {}
        self._lock = threading.Lock()

    def get(self, key: Hashable, make: Callable[[], Any]) -> Any:
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
            build = self._building.get(key)
            mine = build is None
            if mine:
                build = self._building[key] = _Build()
        if not mine:
            build.done.wait()
            return build.value if build.ok else make()
        try:
            value = make()
            build.value, build.ok = value, True
        finally:
            with self._lock:
                del self._building[key]
                if build.ok:
                    self._items[key] = value
                    self._items.move_to_end(key)
                    while len(self._items) > self.size:
                        self._items.popitem(last=False)
            build.done.set()
        return value

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


@dataclass(frozen=True)
class RouteQuery:
    """One checked route question (see `skyroute.web.query`)."""

    perception: str
    start: tuple[int, int]
    goal: tuple[int, int]
    lam: float
    risk: str = DEFAULT_RISK
    snap: bool = False


def describe(perception: Any) -> str:
    """One line saying what a perception is, for the page's perception list: its mode's
    own line (`register_perception(..., describe=)`), its samples and why it is the
    default."""
    mode = get_mode(perception.perception)
    what = mode.name if mode.describe is None else mode.describe(perception)
    why = "" if getattr(perception, "chosen_by", None) is None else \
        f" (the default, {perception.chosen_by})"
    return f"{what}; {perception.samples} MC samples{why}"


class Viewer:
    """The perceptions of one photo and everything asked of them.

    Every risk measure of `skyroute.planning.RISKS` is offered (`risks`), the default
    (`pipeline.DEFAULT_RISK`, the expected class cost) first; CVaR needs only the mean
    probabilities, so no MC sample is kept for it.

    Parameters
    ----------
    perceptions : name → `skyroute.pipeline.PerceptionResult`, all of the same photo; the first
        is the default.
    frame : where the pixels are (a GeoTIFF's frame, or the local metric frame).
    metres_per_pixel, metres_per_pixel_source : the ground sampling distance and where it
        came from (as `skyroute plan` records it).
    class_costs, alpha : the cost options (`--costs`, `--alpha`), as for `plan`.
    image_name : shown on the page (a name, never a path the browser can use).
    inputs : extra entries for summary.json's "inputs" (image checksum, options).
    """

    def __init__(self, perceptions: Mapping[str, Any], *, frame: MapFrame,
                 metres_per_pixel: float, metres_per_pixel_source: str = "given",
                 class_costs: np.ndarray | None = None, alpha: float | None = None,
                 image_name: str = "image", inputs: dict | None = None,
                 cost_cache: int = COST_CACHE, route_cache: int = ROUTE_CACHE):
        if not perceptions:
            raise SkyrouteError("the viewer needs at least one perception")
        shapes = {p.image.shape for p in perceptions.values()}
        if len(shapes) != 1:
            raise SkyrouteError(f"perceptions of different images: shapes {sorted(shapes)}")
        self.perceptions = dict(perceptions)
        self.default_perception = next(iter(self.perceptions))
        self.shape = tuple(int(v) for v in next(iter(shapes))[:2])
        self.frame = frame
        self.metres_per_pixel = float(metres_per_pixel)
        self.metres_per_pixel_source = metres_per_pixel_source
        self.class_costs = check_class_costs(class_costs, NUM_CLASSES)
        self.alpha = alpha
        self.image_name = image_name
        self.inputs = dict(inputs or {})
        # the default first: the page and the API start from what `plan` would use
        self.risks = (DEFAULT_RISK, *(r for r in RISKS if r != DEFAULT_RISK))
        self._costs = LRU(cost_cache)
        self._route_cache = int(route_cache)
        self._pictures = LRU(PICTURE_CACHE)
        self._static = LRU(len(LAYERS) * len(self.perceptions))
        # observations (`observe`): the photo's perceptions, the observed classes and a
        # generation that keys every cache, swapped together under the lock
        self._photo = dict(self.perceptions)
        self._observed = np.full(self.shape, -1, np.int16)
        self.generation = 0
        self._lock = threading.Lock()

    # ------------------------------------------------------------------- questions

    def info(self) -> dict:
        """What the page needs to set itself up (GET /api/info)."""
        return {
            "image": {"name": self.image_name, "height": self.shape[0], "width": self.shape[1]},
            "metres_per_pixel": self.metres_per_pixel,
            "metres_per_pixel_source": self.metres_per_pixel_source,
            "frame": {**self.frame.to_dict(), "georeferenced": self.frame.georeferenced},
            "perceptions": [{"name": k, "label": describe(p)}
                            for k, p in self.perceptions.items()],
            "default_perception": self.default_perception,
            "risks": list(self.risks),
            "alpha": self.alpha,
            "default_lam": DEFAULT_LAMBDA,
            "lam_max": LAMBDA_MAX,
            "uncertain_threshold": UNCERTAIN_U,
            "layers": [{"name": k, "title": v, "base": k in BASE_LAYERS}
                       for k, v in LAYERS.items()],
            "files": list(FILES),
            "observed_cells": self.observed_count,
            "generation": self.generation,
            "classes": [{"name": c.name, "colour": list(c.colour), "cost": float(cost),
                         "navigable": c.navigable}
                        for c, cost in zip(CLASSES, self.class_costs, strict=True)],
        }

    def cost(self, perception: str, risk: str, lam: float) -> np.ndarray:
        """The cost map, built once per (perception, risk, λ) while it stays in the cache
        (CVaR does not depend on λ)."""
        return self._cost_entry(perception, risk, lam)[0]

    def cost_range(self, perception: str, risk: str, lam: float) -> list[float] | None:
        """`[min, max]` of the cost map's finite costs (`None` if none is finite)."""
        return self._cost_entry(perception, risk, lam)[1]

    def _cost_entry(self, perception: str, risk: str, lam: float,
                    state: tuple[int, dict[str, Any]] | None = None):
        generation, perceptions = self._state() if state is None else state
        p = self._perception(perception, perceptions)

        def make():
            cost = risk_cost(p, lam, risk, self.class_costs, self.alpha)
            finite = cost[np.isfinite(cost)]
            return (cost, [float(finite.min()), float(finite.max())] if finite.size else None,
                    LRU(self._route_cache))  # the routes planned on this cost map

        key = (generation, perception, risk, float(lam) if risk != "cvar" else None)
        return self._costs.get(key, make)

    def route(self, q: RouteQuery) -> Any:
        """The `RouteResult` of a query (`NoPathError` when the goal cannot be reached),
        planned once per query and observations while it stays in the cache (its timings
        are those of the search that found it). Treat it as read-only: it is shared."""
        return self._route(q, self._state())

    def _route(self, q: RouteQuery, state: tuple[int, dict[str, Any]]) -> Any:
        self._check_risk(q.risk)
        # the cost map and the perception of the same observations
        perception = self._perception(q.perception, state[1])
        t = time.perf_counter()
        cost, _, routes = self._cost_entry(q.perception, q.risk, q.lam, state)
        t_cost = time.perf_counter() - t
        return routes.get((q.start, q.goal, q.lam, q.snap),
                          lambda: self._plan(q, perception, cost, t_cost))

    def _plan(self, q: RouteQuery, perception: Any, cost: np.ndarray, t_cost: float) -> Any:
        result = route_on(perception, q.start, q.goal, lam=q.lam,
                          risk=q.risk, class_costs=self.class_costs, alpha=self.alpha,
                          snap=q.snap, cost=cost)
        return dataclasses.replace(result, timings={**result.timings, "cost": t_cost})

    def route_info(self, q: RouteQuery) -> dict:
        """The route of a query as JSON-ready values (GET /api/route)."""
        state = self._state()
        result = self._route(q, state)
        path = result.path
        cells = np.asarray(path.cells)
        on_route_u = np.asarray(result.prediction.uncertainty)[cells[:, 0], cells[:, 1]]
        return {
            "perception": q.perception, "lam": result.lam, "risk": result.risk,
            "start": list(result.start), "goal": list(result.goal),
            "requested_start": list(result.requested_start),
            "requested_goal": list(result.requested_goal),
            "cells": cells.tolist(),
            "cost": float(path.cost),
            "length_px": float(path.length),
            "length_m": float(path.length * self.metres_per_pixel),
            "waypoints": int(len(cells)),
            "uncertain_share": float((on_route_u >= UNCERTAIN_U).mean()),
            "uncertain_threshold": UNCERTAIN_U,
            "hidden_share": float(result.perception.mask[cells[:, 0], cells[:, 1]].mean()),
            "mean_uncertainty": float(on_route_u.mean()),
            "cost_range": self._cost_entry(q.perception, q.risk, q.lam, state)[1],
            "notes": list(result.notes),
            "observed_cells": self.observed_count,
            "start_where": self.where(result.start),
            "goal_where": self.where(result.goal),
            "timings_s": {k: round(float(result.timings[k]), 5) for k in ("cost", "plan")},
        }

    def where(self, cell: tuple[int, int]) -> dict:
        """A cell's centre in map coordinates (and lon/lat for a georeferenced photo)."""
        r, c = check_cell(cell, self.shape, "cell")
        xy = self.frame.cells_to_xy(np.array([[r, c]]))
        out = {"cell": [r, c], "x": float(xy[0, 0]), "y": float(xy[0, 1]),
               "units": self.frame.units, "crs": self.frame.crs, "lon": None, "lat": None}
        if self.frame.georeferenced:
            lon, lat = self.frame.to_wgs84(xy)[0]
            out["lon"], out["lat"] = float(lon), float(lat)
        return out

    def layer_png(self, name: str, perception: str | None = None, risk: str = DEFAULT_RISK,
                  lam: float = 0.0) -> bytes:
        """PNG of one layer (GET /api/layers/NAME.png); `risk` and `lam` only for "cost"."""
        if name not in LAYERS:
            raise SkyrouteError(f"unknown layer {name!r}; known: {', '.join(LAYERS)}")
        perception = self.default_perception if perception is None else perception
        generation, perceptions = self._state()
        p = self._perception(perception, perceptions)
        if name == "cost":
            self._check_risk(risk)
            key = (generation, perception, risk, float(lam) if risk != "cvar" else None)
            state = (generation, perceptions)  # the cost map of the observations keyed
            return self._pictures.get(key, lambda: encode_png(
                cost_picture(self._cost_entry(perception, risk, lam, state)[0])))
        if name == "observed":
            with self._lock:  # the picture and its key of the same observations
                generation, observed = self.generation, self._observed
            return self._static.get((generation, name), lambda: encode_png(
                observed_picture(observed)))
        key = (None if name == "photo" else generation, perception, name)
        return self._static.get(key, lambda: encode_png(layer_picture(name, p)))

    def file(self, name: str, q: RouteQuery) -> bytes:
        """One of `skyroute plan`'s output files for the route of a query, built by the same
        `route_files` (GET /api/files/NAME)."""
        if name not in FILES:
            raise SkyrouteError(f"unknown file {name!r}; known: {', '.join(FILES)}")
        result = self.route(q)
        inputs = {**self.inputs, "coords": "pixel", "start_given": list(q.start),
                  "goal_given": list(q.goal), "snap": q.snap, "perception": q.perception,
                  "metres_per_pixel_source": self.metres_per_pixel_source}
        return route_files(result, pictures=route_pictures(result, [name]), frame=self.frame,
                           metres_per_pixel=self.metres_per_pixel, inputs=inputs,
                           names=[name])[name]

    # ------------------------------------------------------------------- observations

    @property
    def observed_count(self) -> int:
        """How many cells are observed now."""
        return int(np.count_nonzero(self._observed >= 0))

    def observe(self, cells: np.ndarray, ids: np.ndarray) -> dict:
        """Make the observed cells `(N, 2)` certain of their class ids `(N,)` in every
        perception (`skyroute.observe`): every later route, layer and file is planned on
        them. Checked first; a bad observation changes nothing (POST /api/observe)."""
        with self._lock:
            observed = observation_map(self.shape, cells, ids, self._observed)
            changed = int(np.count_nonzero(observed != self._observed))
            if changed:
                self._swap(observed, {k: observed_perception(p, observed)
                                      for k, p in self._photo.items()})
            return {"observed_cells": self.observed_count, "changed_cells": changed,
                    "generation": self.generation}

    def reset(self) -> dict:
        """Forget every observation: back to the photo's map (POST /api/reset)."""
        with self._lock:
            if self.observed_count:
                self._swap(np.full(self.shape, -1, np.int16), dict(self._photo))
            return {"observed_cells": 0, "generation": self.generation}

    def _swap(self, observed: np.ndarray, perceptions: dict[str, Any]) -> None:
        """With the lock held: the new observations, their perceptions, a new generation."""
        self._observed = observed
        self.perceptions = perceptions
        self.generation += 1

    def _state(self) -> tuple[int, dict[str, Any]]:
        with self._lock:
            return self.generation, self.perceptions

    # ------------------------------------------------------------------- checks

    def _perception(self, name: str, perceptions: Mapping[str, Any] | None = None) -> Any:
        try:
            return (self.perceptions if perceptions is None else perceptions)[name]
        except KeyError:
            raise SkyrouteError(f"unknown perception {name!r}; known: "
                                f"{', '.join(self.perceptions)}") from None

    def _check_risk(self, risk: str) -> None:
        if risk not in self.risks:
            raise SkyrouteError(f"unknown risk measure {risk!r}; known here: "
                                f"{', '.join(self.risks)}")


def cost_picture(cost: np.ndarray) -> np.ndarray:
    """RGB picture of a cost map as panels.png draws it: viridis on a log scale when every
    finite cost is positive; cells that may not be entered are black."""
    finite = np.isfinite(cost)
    return colour_scalar(cost, log=bool(finite.any() and cost[finite].min() > 0))


def observed_picture(observed: np.ndarray) -> np.ndarray:
    """`uint8` RGBA picture of the observed cells in their class colours (transparent
    elsewhere)."""
    out = np.zeros(observed.shape + (4,), np.uint8)
    seen = observed >= 0
    out[seen, :3] = palette()[observed[seen]]
    out[seen, 3] = 255
    return out


def layer_picture(name: str, perception: Any) -> np.ndarray:
    """`uint8` RGB (or RGBA for "hidden") picture of a layer that depends only on the
    perception."""
    pred = perception.prediction
    if name == "photo":
        return perception.image
    if name == "inpainted":
        return perception.inpainted
    if name == "segmentation":
        return colorize(pred.labels)
    if name == "uncertainty":
        u = np.maximum(np.asarray(pred.uncertainty, dtype=np.float64), U_FLOOR)
        return colour_scalar(u, U_FLOOR, max(float(u.max()), 10 * U_FLOOR), log=True)
    if name == "hidden":
        out = np.zeros(perception.mask.shape + (4,), np.uint8)
        out[perception.mask] = (255, 140, 0, 255)
        return out
    raise SkyrouteError(f"layer {name!r} is not a perception layer")
