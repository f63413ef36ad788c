"""Planning on survey-sized maps: the cost map built band by band into a disk-backed array,
the exact planner on it, and a coarse-to-fine planner for maps too large for one search.

The cost of a band is `pipeline.risk_cost` of that band (every risk measure is per pixel),
so the tiled and in-memory paths share one definition. The exact planner reads the cost
map in place (8 bytes per cell, mapped from the file) and adds its own 10 bytes per cell.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from skyroute import planning
from skyroute.errors import SkyrouteError
from skyroute.pipeline import risk_cost
from skyroute.tiled.store import Scratch, bands

#: Rows per band when the cost map is built.
COST_ROWS = 256
#: Coarse-to-fine defaults: fine windows span this many coarse cells of the coarse route,
#: and reach this many coarse cells to each side of it.
SEGMENT_CELLS = 48
CORRIDOR_CELLS = 3


def cost_to_scratch(scratch: Scratch, *, lam: float, risk: str,
                    class_costs: np.ndarray | None, alpha: float | None,
                    name: str = "cost") -> np.memmap:
    """Write the risk cost map of the tiled perception in `scratch` ("probs" `(H,K,W)`,
    "u", "labels", as `perceive_tiled` leaves them) into `scratch` as float64 `(H,W)`, a
    band at a time, each band mapped and unmapped in turn; returns it mapped read-only."""
    h, w = scratch.shape("labels")
    scratch.create(name, (h, w), np.float64)
    for r0, r1 in bands(h, COST_ROWS):
        probs, u, lab = (scratch.rows(n, r0, r1) for n in ("probs", "u", "labels"))
        band = SimpleNamespace(prediction=SimpleNamespace(
            labels=np.array(lab), uncertainty=np.array(u),
            mean_probs=np.ascontiguousarray(probs.transpose(1, 0, 2))))
        del probs, u, lab
        out = scratch.rows(name, r0, r1, write=True)
        out[:] = risk_cost(band, lam, risk, class_costs, alpha)
        out.flush()
        del out
    return scratch.full(name)


def coarse_cost(cost: np.ndarray, factor: int) -> np.ndarray:
    """Block means of the finite costs over `factor`² blocks; a block more than half
    impassable is impassable (`inf`). Read a band of blocks at a time."""
    h, w = cost.shape
    hc, wc = math.ceil(h / factor), math.ceil(w / factor)
    out = np.empty((hc, wc))
    for i in range(hc):
        blk = np.asarray(cost[i * factor:(i + 1) * factor], dtype=np.float64)
        pad = (-blk.shape[1]) % factor
        if pad:
            blk = np.pad(blk, ((0, 0), (0, pad)), constant_values=np.nan)
        blk = blk.reshape(blk.shape[0], wc, factor).transpose(1, 0, 2).reshape(wc, -1)
        fin = np.isfinite(blk)
        n_fin = fin.sum(axis=1)
        n_all = (~np.isnan(blk)).sum(axis=1)
        total = np.where(fin, blk, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[i] = np.where(2 * n_fin >= n_all, total / np.maximum(n_fin, 1), np.inf)
    return out


def plan_coarse_to_fine(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int], *,
                        factor: int = 8, segment: int = SEGMENT_CELLS,
                        corridor: int = CORRIDOR_CELLS, corner_cutting: bool = True):
    """A route found coarse to fine: the exact route on the block-mean map (`coarse_cost`),
    then exact routes on the full-resolution map between waypoints every `segment` coarse
    cells along it, each searched in a window around its piece of the coarse route
    (`corridor` coarse cells to each side; cells of the window outside the corridor are
    closed). The search needs the memory of one window, not of the map.

    Not optimal: the route must pass the waypoints and stay in the corridor. The gap to
    the exact route is measured in `benchmarks/bench_tiled.py` (docs/pipeline.md).
    Raises `NoPathError` when a piece finds no way inside its corridor.
    """
    if not (isinstance(factor, int) and factor >= 2):
        raise SkyrouteError(f"coarse factor must be an integer >= 2, got {factor!r}")
    h, w = cost.shape
    coarse = coarse_cost(cost, factor)
    s_c, g_c = (start[0] // factor, start[1] // factor), (goal[0] // factor, goal[1] // factor)
    for cell, fine in ((s_c, start), (g_c, goal)):  # the ends are open at the fine level
        if not np.isfinite(coarse[cell]):
            coarse[cell] = float(cost[fine])
    route = planning.plan_path(coarse, s_c, g_c, corner_cutting=corner_cutting).cells
    idx = list(range(0, len(route) - 1, segment)) + [len(route) - 1]
    idx = idx if len(idx) > 1 else [0, 0]  # both ends in one block
    ways = [start] + [_waypoint(cost, route[i], factor) for i in idx[1:-1]] + [goal]
    cells, total, length, expanded = [np.asarray([start])], 0.0, 0.0, 0
    for j, (a, b) in enumerate(zip(ways[:-1], ways[1:], strict=True)):
        piece = route[idx[j]:idx[j + 1] + 1]
        r0 = max(0, (int(piece[:, 0].min()) - corridor) * factor)
        r1 = min(h, (int(piece[:, 0].max()) + corridor + 1) * factor)
        c0 = max(0, (int(piece[:, 1].min()) - corridor) * factor)
        c1 = min(w, (int(piece[:, 1].max()) + corridor + 1) * factor)
        win = np.array(cost[r0:r1, c0:c1], dtype=np.float64)
        win[~_corridor(piece, corridor, factor, (r0, r1, c0, c1))] = np.inf
        for p in (a, b):
            win[p[0] - r0, p[1] - c0] = cost[p]
        path = planning.plan_path(win, (a[0] - r0, a[1] - c0), (b[0] - r0, b[1] - c0),
                                  corner_cutting=corner_cutting)
        cells.append(np.asarray(path.cells[1:]) + [r0, c0])
        total += path.cost
        length += path.length
        expanded += path.expanded
    return planning.Path(cells=np.concatenate(cells).astype(np.int64), cost=float(total),
                         length=float(length), expanded=int(expanded))


def _waypoint(cost: np.ndarray, block: np.ndarray, factor: int) -> tuple[int, int]:
    """The cheapest enterable fine cell of a coarse block (its centre if none is)."""
    r0, c0 = int(block[0]) * factor, int(block[1]) * factor
    blk = np.asarray(cost[r0:r0 + factor, c0:c0 + factor])
    if not np.isfinite(blk).any():
        return r0 + blk.shape[0] // 2, c0 + blk.shape[1] // 2
    i = int(np.argmin(np.where(np.isfinite(blk), blk, np.inf)))
    return r0 + i // blk.shape[1], c0 + i % blk.shape[1]


def _corridor(piece: np.ndarray, corridor: int, factor: int, box) -> np.ndarray:
    """Fine-resolution mask of the window `box`: within `corridor` coarse cells of `piece`."""
    r0, r1, c0, c1 = box
    cr0, cc0 = r0 // factor, c0 // factor
    hc, wc = math.ceil(r1 / factor) - cr0, math.ceil(c1 / factor) - cc0
    m = np.zeros((hc, wc), bool)
    for r, c in piece:
        m[max(0, r - corridor - cr0):r + corridor + 1 - cr0,
          max(0, c - corridor - cc0):c + corridor + 1 - cc0] = True
    fine = np.repeat(np.repeat(m, factor, axis=0), factor, axis=1)
    return fine[r0 - cr0 * factor:r1 - cr0 * factor, c0 - cc0 * factor:c1 - cc0 * factor]
