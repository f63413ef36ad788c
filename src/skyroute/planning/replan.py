"""Incremental exact replanning for a robot that sees the ground as it drives.

`Replanner` keeps one goal and a cost map that changes as the robot observes cells
(`update`), and gives the optimal route from wherever the robot is now (`route`). It is
D* Lite (Koenig & Likhachev 2002): the search runs backwards from the goal, so the robot's
moving start and the changes it sees next to itself touch only the end of the search that
lies around the robot; what the search learnt about the rest of the map is kept. Every
route is optimal on the current map under the step convention of `planning.search`
(`0.5·(C[a]+C[b])·d`, `inf` not entered, `corner_cutting` as in `plan_path`): its cost
equals `plan_path`'s on the same map to float rounding (the search adds the same steps
from the other end).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.limits import check_memory
from skyroute.planning import _dstar
from skyroute.planning.cells import check_cell
from skyroute.planning.search import (
    NoPathError,
    Path,
    _prepare,
    _search,
    path_from_flat,
    plan_path,
)

__all__ = ["Replanner"]

#: Workspace bytes per cell: own cost copy, g, rhs, heap keys (2), heap cells, heap
#: positions, back-pointer move.
BYTES_PER_CELL = 8 + 8 + 8 + 16 + 4 + 4 + 1
#: An update of more than max(RESEED_MIN, cells / RESEED_FRACTION) cells starts a new search
#: instead of repairing the old one: a repair touches each changed cell's 3×3 block, then
#: re-expands through a binary heap. A square block in the middle of a 1024² route took
#: 59 ms to repair against 141 ms for a new search at 4,096 cells, both about 150 ms at
#: 16,384 (1/64 of the map), and 350 against 153 ms at 65,536.
RESEED_MIN = 4096
RESEED_FRACTION = 64


class Replanner:
    """Optimal routes to one goal on a cost map that changes: D* Lite.

    Parameters
    ----------
    cost : (H, W) array, ≥ 0 or inf, as for `plan_path`. It is copied: later changes go
        through `update`, and the caller's array is never modified.
    goal : `(row, col)`.
    corner_cutting : as for `plan_path`.

    Notes
    -----
    The first `route` runs `plan_path`'s one-sided bucket search from the goal and hands
    it to D* Lite in one more pass over the cells it reached (1.2-1.4× a `plan_path` in
    `benchmarks/bench_planning.py`); after an `update` of cells near the robot, the next
    `route` repairs only the part of the search that the change and the robot's move
    affect. A `Path.expanded` counts the cells that route expanded.
    One `Replanner` is not safe to share between threads without a lock.

    Examples
    --------
    A wall with one gap; the robot then sees that the gap is closed.

    >>> cost = np.ones((3, 5))
    >>> cost[:2, 2] = np.inf
    >>> rp = Replanner(cost, (0, 4))
    >>> round(rp.route((0, 0)).cost, 3)
    5.657
    >>> rp.update([[2, 2]], [np.inf])
    >>> rp.route((0, 0))
    Traceback (most recent call last):
    ...
    skyroute.planning.search.NoPathError: no route from (0, 0) to (0, 4): the goal is walled off
    """

    def __init__(self, cost: np.ndarray, goal: Sequence[int], *,
                 corner_cutting: bool = True) -> None:
        arr, scan = _prepare(cost)
        self._shape = arr.shape
        self._goal = check_cell(goal, arr.shape, "goal", "cost map")
        if not arr[self._goal] < np.inf:
            raise SkyrouteError(f"goal {self._goal} is on an impassable (inf) cell "
                                "(planning.nearest_free finds the nearest passable one)")
        h, w = arr.shape
        n = h * w
        check_memory(n * BYTES_PER_CELL, f"replanning on a {h}x{w} cost map",
                     "use a smaller image")
        self._cut = bool(corner_cutting)
        self._cf = np.array(arr, dtype=np.float64).ravel()  # own copy, C order
        self._g = np.empty(n)
        self._rhs = np.empty(n)
        self._bp = np.empty(n, dtype=np.int8)
        self._pos = np.empty(n, dtype=np.int32)
        self._k1 = np.empty(n)
        self._k2 = np.empty(n)
        self._hc = np.empty(n, dtype=np.int32)
        self._sc = np.zeros(4, dtype=np.int64)
        self._fs = np.zeros(2)
        self._hscale = float(scan[1])
        self._fresh = True  # no search yet: the first route seeds one (`_seed`)
        #: how many routes were planned from scratch because the route read off the
        #: incremental search failed its check: only seen where zero-cost cells tie
        #: (back-pointers can then form a loop); the fallback keeps the route optimal
        self.fallbacks = 0
        self._seeded = 0

    @property
    def cost(self) -> np.ndarray:
        """The current cost map (H, W), read-only: the photo's map plus every update."""
        v = self._cf.reshape(self._shape).view()
        v.flags.writeable = False
        return v

    @property
    def goal(self) -> tuple[int, int]:
        return self._goal

    @property
    def corner_cutting(self) -> bool:
        return self._cut

    def update(self, cells: np.ndarray | Sequence[Sequence[int]],
               costs: np.ndarray | Sequence[float]) -> None:
        """Set the cost of `cells` (int `(N, 2)` of `(row, col)`) to `costs` (`(N,)`,
        each ≥ 0 or inf); a cell listed twice gets its last cost.

        Bad input (shapes, a cell outside the map, a NaN or negative cost) raises a
        `SkyrouteError` and changes nothing.
        """
        c, v = self._check_update(cells, costs)
        if len(c) == 0:
            return
        vmin = v[np.isfinite(v)].min(initial=np.inf)
        h, w = self._shape
        if self._fresh or len(c) > max(RESEED_MIN, h * w // RESEED_FRACTION):
            # before the first search, or so large a change that repairing would cost more
            # than searching again: the next route seeds a new search on the new map
            self._cf[c[:, 0] * w + c[:, 1]] = v
            self._fresh = True
            self._hscale = min(self._hscale, float(vmin))
            return
        _dstar._apply(self._cf, h, w, self._cut, self._g, self._rhs, self._bp, self._k1,
                      self._k2, self._hc, self._pos, self._sc, self._fs, c, v)
        if vmin < self._hscale:
            # a cost below the heuristic's scale: it would overestimate, so shrink it
            self._hscale = float(vmin)
            _dstar._rekey(w, self._g, self._rhs, self._k1, self._k2, self._hc, self._pos,
                          self._sc, self._fs, self._hscale)

    def _check_update(self, cells, costs) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(cells)
        v = np.asarray(costs)
        if c.size == 0 and v.size == 0:
            return np.zeros((0, 2), np.int64), np.zeros(0)
        if c.ndim != 2 or c.shape[1] != 2 or c.dtype == bool or not np.issubdtype(
                c.dtype, np.integer):
            raise SkyrouteError(f"cells must be an integer (N, 2) array of (row, col), got "
                                f"shape {c.shape} and dtype {c.dtype}")
        if v.ndim != 1 or v.shape[0] != c.shape[0]:
            raise SkyrouteError(f"costs must have shape ({c.shape[0]},) to match the cells, "
                                f"got {v.shape}")
        if v.dtype == bool or not (np.issubdtype(v.dtype, np.floating)
                                   or np.issubdtype(v.dtype, np.integer)):
            raise SkyrouteError(f"costs must be real numbers, got dtype {v.dtype}")
        h, w = self._shape
        out = (c[:, 0] < 0) | (c[:, 0] >= h) | (c[:, 1] < 0) | (c[:, 1] >= w)
        if out.any():
            bad = tuple(int(x) for x in c[np.argmax(out)])
            raise SkyrouteError(f"cell {bad} is outside the {h}x{w} cost map")
        v = v.astype(np.float64)
        if not (v >= 0).all():  # NaN fails too
            i = int(np.argmax(~(v >= 0)))
            raise SkyrouteError(f"cost {v[i]} for cell {tuple(int(x) for x in c[i])} is not "
                                "a cost (use a value >= 0, or inf for impassable)")
        return np.ascontiguousarray(c, dtype=np.int64), v

    def _seed(self, sf: int, gf: int) -> None:
        """The first search: the fast forward search of `plan_path` run from the goal to
        `sf` (steps are symmetric), handed to D* Lite as its starting state."""
        h, w = self._shape
        dist, state, _, expanded = _search(
            self._cf.reshape(h, w), np.array([gf], np.int64), np.array([sf], np.int64),
            self._cut, "auto", None)
        _dstar._seed(self._cf, h, w, self._cut, dist, state, self._g, self._rhs, self._bp,
                     self._k1, self._k2, self._hc, self._pos, self._sc, self._fs, gf, sf,
                     self._hscale)
        self._fresh = False
        self._seeded = expanded

    def route(self, start: Sequence[int]) -> Path:
        """The optimal route from `start` to the goal on the current map.

        Raises `SkyrouteError` when `start` (or the goal, after an update) is outside the
        map or on an `inf` cell, and `NoPathError` when the goal is walled off, as
        `plan_path` does.
        """
        s = check_cell(start, self._shape, "start", "cost map")
        cmap = self._cf.reshape(self._shape)
        for cell, what in ((s, "start"), (self._goal, "goal")):
            if not cmap[cell] < np.inf:
                raise SkyrouteError(f"{what} {cell} is on an impassable (inf) cell "
                                    "(planning.nearest_free finds the nearest passable one)")
        h, w = self._shape
        sf = s[0] * w + s[1]
        gf = self._goal[0] * w + self._goal[1]
        if self._fresh:
            self._seed(sf, gf)
        expanded, self._seeded = self._seeded, 0
        for ties in (False, True):
            _dstar._compute(self._cf, h, w, self._cut, self._g, self._rhs, self._bp,
                            self._k1, self._k2, self._hc, self._pos, self._sc, self._fs, sf,
                            ties)
            expanded += int(self._sc[3])
            if self._rhs[sf] == np.inf:
                raise NoPathError(f"no route from {s} to {self._goal}: the goal is walled off")
            flat, ok = _dstar._trace(self._g, self._rhs, self._bp, w, sf, gf, h * w)
            if ok:
                break
        if not ok:
            self.fallbacks += 1
            p = plan_path(cmap, s, self._goal, corner_cutting=self._cut)
            return Path(cells=p.cells, cost=p.cost, length=p.length,
                        expanded=expanded + p.expanded)
        return path_from_flat(flat, cmap, expanded)

