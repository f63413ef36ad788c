"""Every kernel of the planner compiled (or loaded from numba's cache) before the first real
request. Private: `planning.warmup` is the API."""

from __future__ import annotations

import numpy as np

from skyroute.planning._kernels import _finite_max, _scan_small
from skyroute.planning.replan import Replanner
from skyroute.planning.search import plan_path, plan_paths, route_cost_kernel


def warmup() -> None:
    """Compile (or load from numba's cache) every kernel on a 3×3 map: milliseconds once
    cached, so a benchmark or a server can pay the start-up before the first real request."""
    c = np.ones((3, 3))
    c[1, 1] = np.inf
    _finite_max(np.ones(5))
    _scan_small(np.ones(5))
    for method in ("dial", "heap"):
        for h in (False, True):
            plan_path(c, (0, 0), (2, 2), method=method, heuristic=h, corner_cutting=False)
    plan_path(c, (0, 0), (2, 2), method="bidial", heuristic=False)
    plan_paths(c, [(0, 0)], [(2, 2), (0, 2)])
    route_cost_kernel(np.array([[0, 0], [0, 1]]), c)
    rp = Replanner(c, (2, 2))
    rp.route((0, 0))
    rp.update(np.array([[0, 1]]), np.array([0.5]))
    rp.route((0, 1))
