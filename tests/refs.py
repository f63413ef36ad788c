"""Independent reference solvers for the planning tests (no code shared with the planner).

Imported by the test_planning*.py files; test_planning_refs.py checks the references
against each other, so that a wrong reference cannot make a wrong planner pass.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

MOVES = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]


def edges(cost: np.ndarray, corner_cutting: bool):
    """All allowed directed steps (a, b, step cost) of the convention, as flat indices."""
    h, w = cost.shape
    rows, cols, vals = [], [], []
    for r in range(h):
        for c in range(w):
            if not np.isfinite(cost[r, c]):
                continue
            for dr, dc in MOVES:
                r2, c2 = r + dr, c + dc
                if not (0 <= r2 < h and 0 <= c2 < w) or not np.isfinite(cost[r2, c2]):
                    continue
                diag = dr != 0 and dc != 0
                if diag and not corner_cutting and (
                        not np.isfinite(cost[r + dr, c]) or not np.isfinite(cost[r, c + dc])):
                    continue
                rows.append(r * w + c)
                cols.append(r2 * w + c2)
                vals.append(0.5 * (cost[r, c] + cost[r2, c2]) * (math.sqrt(2) if diag else 1))
    return rows, cols, vals


def scipy_costs(cost: np.ndarray, start, corner_cutting: bool) -> np.ndarray:
    """Optimal cost from ``start`` to every cell, by scipy's Dijkstra on an explicit graph
    (positive step costs only: a sparse matrix cannot hold a zero-cost edge)."""
    h, w = cost.shape
    rows, cols, vals = edges(cost, corner_cutting)
    assert all(v > 0 for v in vals), "use bellman_ford for zero costs"
    g = coo_matrix((vals, (rows, cols)), shape=(h * w, h * w)).tocsr()
    d = dijkstra(g, indices=start[0] * w + start[1])
    return d.reshape(h, w)


def bellman_ford(cost: np.ndarray, start, corner_cutting: bool) -> np.ndarray:
    """Optimal costs by relaxing every edge until nothing changes (zero costs allowed)."""
    h, w = cost.shape
    rows, cols, vals = (np.asarray(x) for x in edges(cost, corner_cutting))
    d = np.full(h * w, np.inf)
    d[start[0] * w + start[1]] = 0.0
    if rows.size:
        for _ in range(h * w + 1):
            cand = d[rows] + vals
            new = d.copy()
            np.minimum.at(new, cols, cand)
            if np.array_equal(new, d):
                break
            d = new
    return d.reshape(h, w)


def exhaustive_best(cost: np.ndarray, start, goal, corner_cutting: bool) -> float:
    """Cheapest simple path by enumerating all of them (tiny grids only)."""
    h, w = cost.shape
    rows, cols, vals = edges(cost, corner_cutting)
    adj: dict[int, list[tuple[int, float]]] = {}
    for a, b, v in zip(rows, cols, vals, strict=True):
        adj.setdefault(a, []).append((b, v))
    s, g = start[0] * w + start[1], goal[0] * w + goal[1]
    best = math.inf
    seen = {s}

    def dfs(u: int, acc: float) -> None:
        nonlocal best
        if u == g:
            best = min(best, acc)
            return
        for v, c in adj.get(u, []):
            if v not in seen:
                seen.add(v)
                dfs(v, acc + c)
                seen.remove(v)

    if np.isfinite(cost[start]) and np.isfinite(cost[goal]):
        dfs(s, 0.0)
    return best


def random_map(rng: np.random.Generator, h: int, w: int, inf_frac: float = 0.25,
               lo: float = 0.5, hi: float = 5.0) -> np.ndarray:
    c = rng.uniform(lo, hi, (h, w))
    c[rng.random((h, w)) < inf_frac] = np.inf
    return c


def road_map(rng: np.random.Generator, n: int, lam: float = 4.0) -> np.ndarray:
    """Roads at 1 on a background of 10, plus λ·U noise (U in [0, 0.25])."""
    c = np.full((n, n), 10.0)
    for _ in range(max(2, n // 64)):
        r, k = rng.integers(0, n, 2)
        c[max(0, r - 2):r + 3, :] = 1.0
        c[:, max(0, k - 2):k + 3] = 1.0
    return c + lam * rng.random((n, n)) * 0.25
