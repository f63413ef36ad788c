"""Exact optimal 8-neighbour grid search (Dijkstra / A*) under skimage's MCP_Geometric cost.

A step between 8-neighbours a→b costs `0.5·(C[a]+C[b])·d` (d = 1 straight, √2 diagonal);
`inf` cells may not be entered. With `corner_cutting=False` a diagonal step is refused
when either of the two cells it passes is `inf` (the Moving AI octile rule).

Two priority queues, both exact:

* **Dial's bucket ring** (used when the smallest finite cost `w` is > 0 and the cost range
  is moderate). Bucket `b` holds the open cells whose key lies in `[b·w, (b+1)·w)`.
  Every step costs at least `w` (the smallest possible step: both cells cost ≥ `w`,
  d ≥ 1), so a cell expanded from bucket `b` can only push its neighbours into bucket
  `b+1` or later: no cell of a bucket can improve another of the same bucket. When the
  scan reaches a bucket, its cells already hold their final distances and may be expanded
  in any order. Real-valued costs (λ·U noise) are fine: buckets hold ranges, nothing is
  rounded, and distances are the same float64 sums scikit-image forms.
* **An indexed binary heap** (decrease-key), for zero costs or very wide cost ranges, where
  a ring would be mostly empty buckets.

A one-to-one Dijkstra on the ring can also grow from both ends at once (`_bidial`, see
`plan_path`'s `method`). Either queue can be keyed by `g` (Dijkstra) or `g + h` (A*),
with the admissible and consistent heuristic `h = octile distance × smallest finite
cost`. A* pays when the cost map is close to uniform (Moving AI maps); on risk maps
(roads 1, rest 10) it barely prunes and costs its own overhead, so `heuristic=None`
picks it from the cost range.

The cost map is read in place; the workspace (10 bytes per cell for the ring, 26 for the
heap, see `workspace_bytes_per_cell`) is allocated with numpy for each call, so
nothing is kept between calls. The compiled kernels release the GIL (numba's `nogil`):
searches on several threads (the viewer answers each query on its own) use several cores.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.limits import check_memory
from skyroute.planning._bidial import _bidial, _join
from skyroute.planning._dial import _dial, _dial_init
from skyroute.planning._heap import _heap
from skyroute.planning._kernels import (
    _finite_max,
    _route_cost,
    _scan_small,
    _trace_cells,
)
from skyroute.planning.cells import check_cell, check_cells

__all__ = [
    "NoPathError",
    "Path",
    "nearest_free",
    "plan_path",
    "plan_paths",
    "validate_cost",
    "workspace_bytes_per_cell",
]

SQRT2 = math.sqrt(2.0)
#: Largest (max step / min step) ratio for which the bucket ring is used; above it, the heap.
DIAL_MAX_RATIO = 1.0e4
#: A* is used (heuristic=None) when the finite costs span at most this ratio: near-uniform
#: maps, where octile × min cost is a tight bound.
ASTAR_MAX_RATIO = 2.0
#: `plan_path`'s "auto" runs Dijkstra from both ends (`_bidial`) on maps of at least
#: BIDIAL_MIN_CELLS cells (smaller ones keep the one-sided search: a query takes a few
#: milliseconds either way). On 1024² risk maps (roads 1, rest 10) it took 0.3-0.45 of the
#: one-sided search's time on random pairs and 0.5-0.65 corner to corner (2026-12-24).
BIDIAL_MIN_CELLS = 1 << 16
#: Buckets one side of the two-sided search scans before the other takes over.
BIDIAL_RUN = 16


class NoPathError(SkyrouteError):
    """The goal cannot be reached from the start (walled off by `inf` cells)."""


@dataclass(frozen=True)
class Path:
    """An optimal route.

    Attributes
    ----------
    cells : (N, 2) int64 array of `(row, col)`, start to goal inclusive, 8-connected.
    cost : route cost under the MCP_Geometric convention (sum of its steps).
    length : geometric length in pixels (straight 1, diagonal √2).
    expanded : how many cell expansions the search needed (a measure of work).
    """

    cells: np.ndarray
    cost: float
    length: float
    expanded: int = 0

    def __len__(self) -> int:
        return len(self.cells)


# --------------------------------------------------------------------------- validation


def validate_cost(cost: np.ndarray, name: str = "cost") -> np.ndarray:
    """Check a cost map and return it as C-contiguous float64 `(H, W)` (no copy if it is
    one already).

    Costs must be real, ≥ 0 or `+inf`; NaN and negative costs have no meaning under the
    convention and are refused with a `SkyrouteError` instead of a silent wrong route.
    """
    return _prepare(cost, name)[0]


def _prepare(cost: np.ndarray, name: str = "cost"):
    """`validate_cost` plus the finite min and max, from the same single pass."""
    arr = np.asarray(cost)
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.floating)
                                 or np.issubdtype(arr.dtype, np.integer)):
        raise SkyrouteError(f"{name} must be a real-valued array, got dtype {arr.dtype}")
    if arr.ndim != 2:
        raise SkyrouteError(f"{name} must be a 2-D (H, W) array, got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise SkyrouteError(f"{name} is empty, shape {arr.shape}")
    if arr.size >= 2**31:
        raise SkyrouteError(f"{name} has {arr.size} cells; the planner handles < 2**31")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    scan = _scan(arr)
    if not scan[0]:  # NaN fails `>= 0` too
        if np.isnan(arr).any():
            raise SkyrouteError(f"{name} contains NaN")
        raise SkyrouteError(f"{name} contains negative values (use inf for impassable)")
    return arr, scan


# --------------------------------------------------------------------------- kernels
# Flat row-major indices u = r·W + c on the caller's own (H, W) float64 array: no padded
# copy. Workspace that needs no initialisation (dist, parent, heap arrays) comes from
# np.empty and `state` (0 unseen, 1 open, 2 expanded) from np.zeros, so a search that
# touches a small part of a large map pays for little more than the pages it touches.


def _scan(cost: np.ndarray) -> tuple[bool, float, float]:
    """(every value ≥ 0 and not NaN, finite min, finite max). Large maps use numpy's SIMD
    reductions (NaN propagates through `min`, so one `min` checks NaN and negatives at
    once); small ones one compiled pass, cheaper than three numpy calls."""
    if cost.size <= 1 << 15:
        return _scan_small(cost.ravel())
    m = cost.min()
    if not m >= 0.0:
        return False, 0.0, 0.0
    big = cost.max()
    if big == np.inf:
        big = _finite_max(cost.ravel())
    return True, (0.0 if m == np.inf else float(m)), float(big)



def _choose(cmin: float, cmax: float, method: str, heuristic: bool | None,
            single_goal: bool):
    if method not in ("auto", "dial", "heap", "bidial"):
        raise SkyrouteError(f"unknown search method {method!r}; use auto, dial, bidial or "
                            "heap")
    if method == "bidial":
        method = "dial"  # plan_path runs it two-sided where it can (`_plan_bidial`)
    ratio = cmax / cmin if cmin > 0 else np.inf
    if ratio * SQRT2 > DIAL_MAX_RATIO:
        # zero-cost steps (no bucket of width 0) or so wide a range that the ring would be
        # mostly empty buckets (or too long to allocate): the heap, even if "dial" was asked
        method = "heap"
    elif method == "auto":
        method = "dial"
    if heuristic is None:
        heuristic = single_goal and ratio <= ASTAR_MAX_RATIO
    hscale = cmin if (heuristic and single_goal) else 0.0
    return method, hscale


def workspace_bytes_per_cell(method: str = "dial") -> int:
    """Bytes per cell a search allocates in proportion to the grid (the cost map itself is
    read in place). Dial's entry pool comes on top: 8 bytes per open entry, sized to the
    search front (it starts at 1/64 of the grid and doubles when needed)."""
    if method == "dial":
        return 8 + 1 + 1  # dist, parent move, state
    if method == "bidial":
        return 2 * (8 + 1) + 1  # dist and parent move for each side, one state byte
    return 8 + 8 + 4 + 4 + 1 + 1  # dist, heap key, heap cell, position, parent, state


def _search(cost, sources_flat, goals_flat, corner_cutting, method, heuristic, pool=None,
            scan=None):
    """Run one search on a validated float64 (H, W) map; returns (dist, state, par, n)."""
    h, w = cost.shape
    n = h * w
    single = goals_flat.shape[0] == 1
    _, cmin, cmax = _scan(cost) if scan is None else scan
    method, hscale = _choose(cmin, cmax, method, heuristic, single)
    check_memory(n * workspace_bytes_per_cell(method), f"planning on a {h}x{w} cost map",
                 "use a smaller image")
    cf = cost.ravel()
    dist = np.empty(n)
    par = np.empty(n, dtype=np.int8)
    state = np.zeros(n, dtype=np.uint8)
    cut = bool(corner_cutting)
    if method == "dial":
        width = cmin
        maxstep = cmax * SQRT2
        jump = maxstep + (2.0 * hscale * SQRT2 if hscale > 0 else 0.0)
        nb = int(jump / width) + 2
        head = np.empty(nb, dtype=np.int32)
        if pool is None:
            pool = max(4096, n // 64)
        pool = max(pool, len(sources_flat) + 8)
        ecell = np.empty(pool, dtype=np.int32)
        enext = np.empty(pool, dtype=np.int32)
        loc = np.zeros(8, dtype=np.int64)
        _dial_init(sources_flat, goals_flat[0], w, width, nb, hscale, dist, par, state,
                   head, ecell, enext, loc)
        while True:
            _dial(cf, h, w, goals_flat, cut, width, nb, hscale, dist, par, state, head,
                  ecell, enext, loc)
            if loc[7]:
                break
            ecell = np.concatenate([ecell, np.empty_like(ecell)])
            enext = np.concatenate([enext, np.empty_like(enext)])
        expanded = int(loc[5])
    else:
        hkey = np.empty(n, dtype=np.float64)
        hcell = np.empty(n, dtype=np.int32)
        pos = np.empty(n, dtype=np.int32)
        expanded = _heap(cf, h, w, sources_flat, goals_flat, cut, hscale,
                         dist, par, hkey, hcell, pos, state)
    return dist, state, par, expanded


def _to_flat(cells: np.ndarray, w: int) -> np.ndarray:
    return (cells[:, 0] * w + cells[:, 1]).astype(np.int64)


def _make_path(dist, par, w, gflat, expanded) -> Path:
    cells, diag = _trace_cells(par, w, gflat)
    length = (len(cells) - 1 - diag) + SQRT2 * diag
    return Path(cells=cells, cost=float(dist[gflat]), length=float(length), expanded=expanded)


def plan_path(
    cost: np.ndarray,
    start: Sequence[int],
    goal: Sequence[int],
    *,
    corner_cutting: bool = True,
    method: str = "auto",
    heuristic: bool | None = None,
) -> Path:
    """Exactly optimal route from `start` to `goal` on a cost map.

    Parameters
    ----------
    cost : (H, W) array, ≥ 0 or inf (see module doc for the step cost).
    start, goal : `(row, col)`.
    corner_cutting : allow a diagonal past `inf` cells (True, scikit-image's behaviour) or
        refuse it (False, Moving AI's octile rule).
    method : `"auto"`, `"dial"` (bucket ring when costs allow: smallest finite cost
        > 0 and max/min ≤ 10⁴/√2; else the heap), `"bidial"` (the bucket ring from both
        ends, when Dijkstra is used), or `"heap"`. `"auto"` takes the two-sided ring
        when Dijkstra is used on maps of `BIDIAL_MIN_CELLS` cells or more.
    heuristic : A* with octile × min cost (True), plain Dijkstra (False), or chosen from the
        cost range (None). The result is optimal in every case.

    Returns
    -------
    Path
        `cells` (N, 2) from start to goal, `cost` under the step convention,
        `length` in pixels and `expanded` (cells the search expanded).

    Raises
    ------
    SkyrouteError for bad input (shape, dtype, NaN, negative, start/goal outside or on inf);
    NoPathError when the goal cannot be reached.

    Examples
    --------
    A wall with one gap: the route goes through the gap.

    >>> cost = np.ones((3, 5))
    >>> cost[:2, 2] = np.inf
    >>> p = plan_path(cost, (0, 0), (0, 4))
    >>> p.cells.tolist(), round(p.cost, 3)
    ([[0, 0], [1, 1], [2, 2], [1, 3], [0, 4]], 5.657)
    """
    c, scan = _prepare(cost)
    s = check_cell(start, c.shape, "start", "cost map")
    g = check_cell(goal, c.shape, "goal", "cost map")
    for cell, what in ((s, "start"), (g, "goal")):
        if not c[cell] < np.inf:
            raise SkyrouteError(f"{what} {cell} is on an impassable (inf) cell "
                                "(planning.nearest_free finds the nearest passable one)")
    w = c.shape[1]
    sf = np.array([s[0] * w + s[1]], dtype=np.int64)
    gf = np.array([g[0] * w + g[1]], dtype=np.int64)
    chosen, hscale = _choose(scan[1], scan[2], method, heuristic, True)
    if chosen == "dial" and hscale == 0.0 and (method == "bidial" or (
            method == "auto" and c.size >= BIDIAL_MIN_CELLS)):
        return _plan_bidial(c, int(sf[0]), int(gf[0]), corner_cutting, scan, s, g)
    dist, state, par, expanded = _search(c, sf, gf, corner_cutting,
                                         "dial" if method == "bidial" else method,
                                         heuristic, scan=scan)
    if state[gf[0]] == 0:
        raise NoPathError(f"no route from {s} to {g}: the goal is walled off")
    return _make_path(dist, par, w, int(gf[0]), expanded)


def _plan_bidial(c, sf: int, gf: int, corner_cutting, scan, s, g) -> Path:
    """`plan_path` by the two-sided bucket search (`_bidial`): its cost is the forward
    sum of the steps of the route it finds, like the one-sided search's."""
    h, w = c.shape
    n = h * w
    check_memory(n * workspace_bytes_per_cell("bidial"), f"planning on a {h}x{w} cost map",
                 "use a smaller image")
    _, cmin, cmax = scan
    nb = int(cmax * SQRT2 / cmin) + 2
    distf, distb = np.empty(n), np.empty(n)
    parf, parb = np.empty(n, dtype=np.int8), np.empty(n, dtype=np.int8)
    mu, a, b, expanded = _bidial(c.ravel(), h, w, sf, gf, bool(corner_cutting), cmin, nb,
                                 distf, parf, distb, parb, np.zeros(n, dtype=np.uint8),
                                 BIDIAL_RUN)
    if mu == np.inf:
        raise NoPathError(f"no route from {s} to {g}: the goal is walled off")
    return path_from_flat(_join(parf, parb, w, a, b), c, int(expanded))


def path_from_flat(flat: np.ndarray, cost: np.ndarray, expanded: int) -> Path:
    """The `Path` along flat cell indices (start first) of `cost`: its cost is the forward
    sum of its steps, the same arithmetic as the one-sided search's distances."""
    w = cost.shape[1]
    cells = np.empty((len(flat), 2), dtype=np.int64)
    cells[:, 0] = flat // w
    cells[:, 1] = flat - cells[:, 0] * w
    diag = int(np.count_nonzero((np.diff(cells, axis=0) != 0).all(axis=1)))
    length = (len(cells) - 1 - diag) + SQRT2 * diag
    return Path(cells=cells, cost=float(_route_cost(cells, cost)), length=float(length),
                expanded=expanded)


def plan_paths(
    cost: np.ndarray,
    sources: np.ndarray | Sequence[Sequence[int]],
    goals: np.ndarray | Sequence[Sequence[int]],
    *,
    corner_cutting: bool = True,
    method: str = "auto",
    missing: str = "raise",
) -> list[list[Path | None]]:
    """Optimal routes for every (source, goal) pair: one multi-goal search per source.

    Each search is a Dijkstra from one source that stops as soon as every goal is settled,
    so S sources and G goals cost S searches, not S·G.

    Returns `paths[i][j]`, the route from `sources[i]` to `goals[j]`. An unreachable
    goal raises `NoPathError` (`missing="raise"`) or gives `None`
    (`missing="none"`).

    Examples
    --------
    >>> paths = plan_paths(np.ones((4, 4)), [(0, 0)], [(0, 3), (3, 3)])
    >>> [round(p.cost, 3) for p in paths[0]]
    [3.0, 4.243]
    """
    c, scan = _prepare(cost)
    src = check_cells(sources, c.shape, "source", "cost map")
    gls = check_cells(goals, c.shape, "goal", "cost map")
    if missing not in ("raise", "none"):
        raise SkyrouteError(f"missing must be 'raise' or 'none', got {missing!r}")
    for arr, what in ((src, "source"), (gls, "goal")):
        bad = ~np.isfinite(c[arr[:, 0], arr[:, 1]]) if len(arr) else np.zeros(0, bool)
        if bad.any():
            cell = tuple(int(x) for x in arr[np.argmax(bad)])
            raise SkyrouteError(f"{what} {cell} is on an impassable (inf) cell")
    w = c.shape[1]
    gflat = _to_flat(gls, w)
    out: list[list[Path | None]] = []
    if len(gls) == 0:
        return [[] for _ in range(len(src))]
    ugf = np.unique(gflat)
    for s in src:
        sf = _to_flat(s[None], w)
        dist, state, par, expanded = _search(c, sf, ugf, corner_cutting, method, False,
                                             scan=scan)
        row: list[Path | None] = []
        for j, gf in enumerate(gflat):
            if state[gf] == 0:
                if missing == "raise":
                    raise NoPathError(
                        f"no route from {tuple(int(x) for x in s)} to "
                        f"{tuple(int(x) for x in gls[j])}: the goal is walled off")
                row.append(None)
            else:
                row.append(_make_path(dist, par, w, int(gf), expanded))
        out.append(row)
    return out


def nearest_free(cost: np.ndarray, cell: Sequence[int]) -> tuple[int, int]:
    """The enterable (finite-cost) cell nearest to `cell` in Euclidean distance.

    For snapping a start or goal that a user placed on a building or tree. Ties go to the
    first cell in row-major order. `cell` itself is returned when it is enterable.
    """
    c = validate_cost(cost)
    r, col = check_cell(cell, c.shape, "cell", "cost map")
    if np.isfinite(c[r, col]):
        return r, col
    rr, cc = np.nonzero(np.isfinite(c))
    if rr.size == 0:
        raise NoPathError("the cost map has no enterable cell")
    i = int(np.argmin((rr - r) ** 2 + (cc - col) ** 2))
    return int(rr[i]), int(cc[i])


def route_cost_kernel(cells: np.ndarray, cost: np.ndarray) -> float:
    """Route cost with the search's own arithmetic (used by `metrics.route_cost`)."""
    return float(_route_cost(np.ascontiguousarray(cells, dtype=np.int64),
                             np.ascontiguousarray(cost, dtype=np.float64)))
