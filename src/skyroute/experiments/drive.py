"""Drive a route as a robot would: follow the plan, see the ground nearby, replan.

A route figure from the blind plan (start to goal on the photo's map) is not what a robot
drives: its own sensors see the ground within some metres, and its planner replans when
what it sees disagrees with the map. `drive` simulates that on a scene whose true ground
is known. The robot starts at the start with the plan of the photo's map; at every step
it observes the true cost of every cell within `radius_px` of where it stands (a disc);
an observed cell gets its true cost (the class cost of its true label, U = 0) in the map
the planner works on (`planning.Replanner.update`); when its remaining route crosses a
cell whose cost changed by more than `REPLAN_TOLERANCE` of what the map said, it replans
from where it stands (`Replanner.route`). Smaller changes are put into the map too but
call for no replan: a map of expected costs gives no cell exactly its true 1 or 10, and a
robot that replanned for every such change would replan at every step.

The loop is event-driven, with the same result as a step-by-step one: while the robot
follows one plan, the cells it has seen are those within the radius of the route cells
it has driven over (one distance transform), and the first step that sees a changed cell
further along the route is where it replans. Everything here is a pure function of
numpy arrays; the scenes, perceptions and tables are in `experiments.drive_eval`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skyroute.errors import SkyrouteError

#: Default sensor radius in metres (a short-range lidar or stereo camera).
SENSOR_RADIUS_M = 10.0
#: A cell counts as changed when its true cost differs from the map's by more than this
#: share of the map's cost.
REPLAN_TOLERANCE = 0.05
#: Columns of the pairwise-distance block (memory: route length × this × 8 bytes).
_BLOCK = 256


@dataclass(frozen=True)
class Drive:
    """What one simulated drive did.

    Attributes
    ----------
    planned : (P, 2) the blind plan from start to goal on the photo's map.
    cells : (N, 2) the cells driven over, start to where it stopped (the goal when
        `reached`), 8-connected.
    replan_cells : (R, 2) where the robot replanned, in order.
    replan_s : seconds of each replan (the map update and the new route together).
    reached : whether it reached the goal (False only when a replan found no route).
    """

    planned: np.ndarray
    cells: np.ndarray
    replan_cells: np.ndarray
    replan_s: tuple[float, ...] = field(default_factory=tuple)
    reached: bool = True

    @property
    def replans(self) -> int:
        """How many times the robot replanned."""
        return len(self.replan_s)


def radius_px(radius_m: float, metres_per_pixel: float) -> float:
    """The sensor radius in pixels; at least 1.5 px (the robot sees its neighbours).

    Examples
    --------
    >>> radius_px(10.0, 0.25)
    40.0
    """
    if not (math.isfinite(radius_m) and radius_m > 0):
        raise SkyrouteError(f"sensor radius must be > 0 metres, got {radius_m!r}")
    if not (math.isfinite(metres_per_pixel) and metres_per_pixel > 0):
        raise SkyrouteError(f"metres per pixel must be > 0, got {metres_per_pixel!r}")
    r = float(radius_m) / float(metres_per_pixel)
    if r < 1.5:
        raise SkyrouteError(f"a sensor radius of {radius_m:g} m is {r:.2f} px: under 1.5 px "
                            "the robot would not see the cell it steps onto")
    return r


def seen_mask(cells: np.ndarray, radius: float, shape: tuple[int, int]) -> np.ndarray:
    """`bool (H, W)`: the cells within `radius` pixels (Euclidean, centre to centre) of any
    of `cells`: what a sensor disc sees over those positions.

    Examples
    --------
    >>> m = seen_mask(np.array([[2, 2]]), 1.5, (5, 5))
    >>> int(m.sum()), bool(m[1, 1]), bool(m[0, 2])
    (9, True, False)
    """
    h, w = shape
    out = np.zeros((h, w), bool)
    (r0, c0), box = _seen_box(cells, radius, shape)
    out[r0:r0 + box.shape[0], c0:c0 + box.shape[1]] = box
    return out


def _seen_box(cells: np.ndarray, radius: float, shape: tuple[int, int]
              ) -> tuple[tuple[int, int], np.ndarray]:
    """`seen_mask` on the bounding box of `cells` grown by the radius: its top-left
    corner and the box's mask (every seen cell lies inside it)."""
    from scipy.ndimage import distance_transform_edt

    h, w = shape
    pts = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if len(pts) == 0:
        return (0, 0), np.zeros((0, 0), bool)
    pad = int(math.ceil(radius))
    r0, c0 = max(int(pts[:, 0].min()) - pad, 0), max(int(pts[:, 1].min()) - pad, 0)
    r1, c1 = min(int(pts[:, 0].max()) + pad + 1, h), min(int(pts[:, 1].max()) + pad + 1, w)
    free = np.ones((r1 - r0, c1 - c0), bool)
    free[pts[:, 0] - r0, pts[:, 1] - c0] = False
    d2 = distance_transform_edt(free, return_distances=True) ** 2
    return (r0, c0), d2 <= radius * radius + 1e-9


def first_sighting(route: np.ndarray, flagged: np.ndarray, radius: float) -> int | None:
    """The first step k of `route` from which a flagged cell further along (`route[j]`,
    j > k, `flagged[j]`) is within `radius`: where a robot following the route first sees
    that its map is wrong ahead. None when no cell is flagged.

    Examples
    --------
    >>> route = np.array([[0, c] for c in range(10)])
    >>> first_sighting(route, np.arange(10) == 7, 3.0)
    4
    """
    js = np.flatnonzero(np.asarray(flagged, bool)[1:]) + 1
    if js.size == 0:
        return None
    pts = np.asarray(route, dtype=np.float64)
    ks = np.arange(len(pts))[:, None]
    best = int(js.min()) - 1  # the step before a flagged cell always sees it
    r2 = radius * radius + 1e-9
    for lo in range(0, js.size, _BLOCK):
        j = js[lo:lo + _BLOCK]
        d2 = ((pts[:best + 1, None, :] - pts[None, j, :]) ** 2).sum(axis=-1)
        ok = (d2 <= r2) & (ks[:best + 1] < j[None, :])
        hit = ok.any(axis=0)
        if hit.any():
            best = min(best, int(ok.argmax(axis=0)[hit].min()))
    return best


def drive(belief: np.ndarray, truth: np.ndarray, start: Sequence[int], goal: Sequence[int],
          *, radius: float, tolerance: float = REPLAN_TOLERANCE, corner_cutting: bool = True,
          replanner: Callable[..., Any] | None = None) -> Drive:
    """Drive from `start` to `goal` on the `belief` cost map, seeing `truth` within
    `radius` pixels at every step and replanning when the remaining route crosses a cell
    whose cost changed (see the module docstring).

    Parameters
    ----------
    belief : (H, W) the planner's cost map from the photo (≥ 0 or inf).
    truth : (H, W) the true cost of every cell (the class cost of its true ground label).
    start, goal : `(row, col)`.
    radius : sensor radius in pixels (`radius_px`), at least 1.5.
    tolerance : a seen cell calls for a replan when its true cost differs from the map's by
        more than this share of the map's (every seen cell is put into the map).
    replanner : `factory(cost, goal, corner_cutting=...)` of an object with `.route(start)`
        and `.update(cells, costs)`; default `skyroute.planning.Replanner`.

    Returns
    -------
    Drive

    Examples
    --------
    The photo shows a road straight across, but a wall (cost 10) stands on it unseen; the
    robot sees it from 3 px away and goes round its end (row 5), replanning as it sees
    more of it.

    >>> belief = np.ones((7, 12))
    >>> truth = belief.copy()
    >>> truth[:5, 6] = 10.0
    >>> d = drive(belief, truth, (2, 0), (2, 11), radius=3.0)
    >>> d.replans > 0, [int(r) for r, c in d.cells if c == 6], d.cells[-1].tolist()
    (True, [5], [2, 11])
    """
    if replanner is None:
        from skyroute.planning import Replanner as replanner  # lazy: numba
    if radius < 1.5:
        raise SkyrouteError(f"sensor radius must be at least 1.5 px, got {radius}")
    belief = np.asarray(belief, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    if belief.shape != truth.shape or belief.ndim != 2:
        raise SkyrouteError(f"belief {belief.shape} and truth {truth.shape} must be the same "
                            "(H, W) shape")
    start, goal = tuple(int(v) for v in start), tuple(int(v) for v in goal)
    wrong = belief != truth  # cells the robot will see differ from its map
    worse = ~np.isclose(truth, belief, rtol=tolerance, atol=0.0)  # ... by more than tol
    planner = replanner(belief, goal, corner_cutting=corner_cutting)
    route = np.asarray(planner.route(start).cells, dtype=np.int64)
    planned = route
    driven = [route[:1]]
    where: list[np.ndarray] = []
    times: list[float] = []
    from skyroute.planning import NoPathError  # lazy: numba

    for _ in range(int(worse.sum()) + 1):
        k = first_sighting(route, worse[route[:, 0], route[:, 1]], radius)
        if k is None:  # nothing wrong ahead: drive the rest
            driven.append(route[1:])
            return _done(planned, driven, where, times, True)
        driven.append(route[1:k + 1])
        t = time.perf_counter()
        (r0, c0), box = _seen_box(route[:k + 1], radius, belief.shape)
        rr, cc = np.nonzero(box & wrong[r0:r0 + box.shape[0], c0:c0 + box.shape[1]])
        rr, cc = rr + r0, cc + c0
        planner.update(np.stack([rr, cc], axis=1), truth[rr, cc])
        wrong[rr, cc] = worse[rr, cc] = False
        here = (int(route[k, 0]), int(route[k, 1]))
        try:
            route = np.asarray(planner.route(here).cells, dtype=np.int64)
        except NoPathError:
            return _done(planned, driven, where, times, False)
        times.append(time.perf_counter() - t)
        where.append(route[0])
    raise SkyrouteError("drive: more replans than wrong cells (a replanner that does not "
                        "use its updates?)")


def _done(planned, driven, where, times, reached: bool) -> Drive:
    cells = np.concatenate([d for d in driven if len(d)], axis=0)
    rc = np.asarray(where, dtype=np.int64).reshape(-1, 2)
    return Drive(planned=planned, cells=cells, replan_cells=rc, replan_s=tuple(times),
                 reached=reached)


def backtrack_px(cells: np.ndarray) -> float:
    """Length in pixels of the steps that end on a cell already driven over: the distance
    driven back.

    Examples
    --------
    >>> round(backtrack_px(np.array([[0, 0], [0, 1], [0, 2], [0, 1], [1, 1]])), 3)
    1.0
    """
    arr = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if len(arr) < 2:
        return 0.0
    visited: set[tuple[int, int]] = {(int(arr[0, 0]), int(arr[0, 1]))}
    total = 0.0
    for a, b in zip(arr[:-1].tolist(), arr[1:].tolist(), strict=True):
        cell = (b[0], b[1])
        if cell in visited:
            total += math.sqrt(2.0) if a[0] != b[0] and a[1] != b[1] else 1.0
        visited.add(cell)
    return total


def drive_scores(d: Drive, truth: np.ndarray, optimal: float, metres_per_pixel: float
                 ) -> dict[str, Any]:
    """The numbers of one drive: `planned_regret` (the blind plan's true cost over the
    optimum), `executed_regret` (the driven cells' true cost over the optimum; inf when
    it did not arrive), `replans`, `backtrack_m`, `replan_ms` (mean per replan; NaN
    without one), `driven_m`, `executed_cost`, `planned_cost`, `reached`.

    Examples
    --------
    >>> truth = np.ones((3, 4))
    >>> d = Drive(planned=np.array([[1, 0], [1, 1], [1, 2], [1, 3]]),
    ...           cells=np.array([[1, 0], [1, 1], [1, 2], [1, 3]]),
    ...           replan_cells=np.zeros((0, 2), int))
    >>> s = drive_scores(d, truth, 3.0, 0.5)
    >>> s["executed_regret"], s["planned_regret"], s["driven_m"], s["replans"]
    (1.0, 1.0, 1.5, 0)
    """
    from skyroute.planning import route_cost, route_length  # lazy: numba

    executed = route_cost(d.cells, truth) if d.reached else float("inf")
    planned = route_cost(d.planned, truth)

    def ratio(v: float) -> float:
        return v / optimal if optimal > 0 else float("nan")

    return {"planned_regret": ratio(planned), "executed_regret": ratio(executed),
            "replans": d.replans,
            "backtrack_m": backtrack_px(d.cells) * metres_per_pixel,
            "replan_ms": 1e3 * float(np.mean(d.replan_s)) if d.replan_s else float("nan"),
            "driven_m": route_length(d.cells) * metres_per_pixel,
            "executed_cost": executed, "planned_cost": planned, "reached": d.reached}
