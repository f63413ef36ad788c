"""Route metrics: cost, the paper's surprise, regret and the off-road fraction."""

from __future__ import annotations

import math

import numpy as np

from skyroute.classes import navigable
from skyroute.errors import SkyrouteError
from skyroute.planning.costmap import check_labels
from skyroute.planning.search import (
    plan_path,
    route_cost_kernel,
    validate_cost,
)

__all__ = ["check_route", "offroad_fraction", "regret", "route_cost", "route_length", "surprise"]


def check_route(cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """`(N, 2)` int64 route, checked: N ≥ 1, inside `shape`, each step to an 8-neighbour."""
    arr = np.asarray(cells)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
        raise SkyrouteError(f"a route must be a non-empty (N, 2) array, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        if not np.all(np.mod(arr, 1) == 0):
            raise SkyrouteError("route cells must be integer (row, col)")
    arr = arr.astype(np.int64)
    h, w = shape
    if (arr[:, 0] < 0).any() or (arr[:, 0] >= h).any() or (arr[:, 1] < 0).any() \
            or (arr[:, 1] >= w).any():
        raise SkyrouteError(f"route leaves the {h}x{w} map")
    steps = np.abs(np.diff(arr, axis=0))
    if len(steps) and (steps.max(axis=1) != 1).any():
        i = int(np.argmax(steps.max(axis=1) != 1))
        raise SkyrouteError(
            f"route is not 8-connected: step {i} goes {tuple(arr[i])} -> {tuple(arr[i + 1])}")
    return arr


def route_length(cells: np.ndarray) -> float:
    """Geometric length in pixels: 1 per straight step, √2 per diagonal."""
    arr = np.asarray(cells, dtype=np.int64)
    if len(arr) < 2:
        return 0.0
    diag = int(np.count_nonzero(np.abs(np.diff(arr, axis=0)).sum(axis=1) == 2))
    return (len(arr) - 1 - diag) + math.sqrt(2.0) * diag


def route_cost(cells: np.ndarray, cost: np.ndarray) -> float:
    """Cost of a route under the convention: Σ 0.5·(C[a]+C[b])·d over its steps (inf if it
    enters an inf cell). Same arithmetic, in the same order, as the planner's `.cost`.

    Examples
    --------
    One straight step between costs 1 and 3, one diagonal between 3 and 5:
    `0.5·(1+3)·1 + 0.5·(3+5)·√2`.

    >>> cost = np.array([[1.0, 3.0, 1.0], [1.0, 1.0, 5.0]])
    >>> round(route_cost(np.array([[0, 0], [0, 1], [1, 2]]), cost), 3)
    7.657
    """
    c = validate_cost(cost)
    arr = check_route(cells, c.shape)
    return route_cost_kernel(arr, c)


def surprise(cells: np.ndarray, true_cost: np.ndarray, pred_cost: np.ndarray) -> float:
    """The paper's surprise: `Σ_{x∈path} (C_true(x) − C_pred(x)) / length(path)`.

    The sum runs over the route's cells, start and goal included; `length` is the
    geometric length in pixels (as `Path.length`). Positive means the route was costlier
    than the planner believed. A zero-length route (start = goal) has surprise 0.

    Examples
    --------
    The planner thought the middle cell cost 1; it really cost 10.

    >>> route = np.array([[0, 0], [0, 1], [0, 2]])
    >>> surprise(route, np.array([[1.0, 10.0, 1.0]]), np.ones((1, 3)))
    4.5
    """
    t = validate_cost(true_cost, "true_cost")
    p = validate_cost(pred_cost, "pred_cost")
    if t.shape != p.shape:
        raise SkyrouteError(f"true_cost {t.shape} and pred_cost {p.shape} differ in shape")
    arr = check_route(cells, t.shape)
    length = route_length(arr)
    if length == 0:
        return 0.0
    diff = t[arr[:, 0], arr[:, 1]] - p[arr[:, 0], arr[:, 1]]
    return float(diff.sum() / length)


def regret(cells: np.ndarray, true_cost: np.ndarray, *, corner_cutting: bool = True) -> float:
    """The route's cost under the true cost map over the optimal true route's cost between
    the same end points: 1.0 is perfect, larger is worse (inf if it enters a true-inf cell).

    Examples
    --------
    Straight through a costly cell (11·√2) where going round costs 2 + √2:

    >>> true = np.ones((3, 3)); true[1, 1] = 10.0
    >>> round(regret(np.array([[0, 0], [1, 1], [2, 2]]), true), 3)
    4.556
    """
    t = validate_cost(true_cost, "true_cost")
    arr = check_route(cells, t.shape)
    actual = route_cost_kernel(arr, t)
    best = plan_path(t, tuple(arr[0]), tuple(arr[-1]), corner_cutting=corner_cutting).cost
    if best == 0.0:
        return 1.0 if actual == 0.0 else math.inf
    return float(actual / best)


def offroad_fraction(cells: np.ndarray, true_labels_or_navigable: np.ndarray) -> float:
    """Share of the route's cells that lie on ground-truth non-navigable ground.

    Pass either a ground-truth label map (integer ids, judged with
    `skyroute.classes.navigable`) or a boolean `(H, W)` navigable mask.
    """
    m = np.asarray(true_labels_or_navigable)
    if m.ndim != 2:
        raise SkyrouteError(f"labels / navigable mask must be (H, W), got shape {m.shape}")
    if m.dtype == bool:
        nav = m
    elif np.issubdtype(m.dtype, np.integer):
        table = navigable()
        nav = table[check_labels(m, table.size)]
    else:
        raise SkyrouteError(f"expected integer labels or a bool mask, got dtype {m.dtype}")
    arr = check_route(cells, nav.shape)
    return float(np.count_nonzero(~nav[arr[:, 0], arr[:, 1]]) / len(arr))
