"""skyroute.planning: risk cost maps, risk measures, exact optimal grid search, route metrics.

Pure numpy in and out (scikit-image style); the search kernels are compiled with numba,
which is imported on first use of a name below. The kernels themselves are private
(`_dial`, `_heap`, `_kernels`, `_dstar`): `plan_path`, `plan_paths` and `Replanner` are
the way in.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.lazy import lazy_exports

_EXPORTS = {
    "check_lambda": "costmap",
    "cost_map": "costmap",
    "expected_cost": "costmap",
    "label_costs": "costmap",
    "offroad_fraction": "metrics",
    "regret": "metrics",
    "route_cost": "metrics",
    "route_length": "metrics",
    "surprise": "metrics",
    "class_weights": "risk",
    "cvar_cost": "risk",
    "mc_uncertainty": "risk",
    "NoPathError": "search",
    "Path": "search",
    "Replanner": "replan",
    "nearest_free": "search",
    "plan_path": "search",
    "plan_paths": "search",
    "warmup": "_warmup",
    "workspace_bytes_per_cell": "search",
}
__all__ = [
    "NoPathError",
    "Path",
    "Replanner",
    "check_lambda",
    "class_weights",
    "cost_map",
    "cvar_cost",
    "expected_cost",
    "label_costs",
    "mc_uncertainty",
    "nearest_free",
    "offroad_fraction",
    "plan_path",
    "plan_paths",
    "regret",
    "route_cost",
    "route_length",
    "surprise",
    "warmup",
    "workspace_bytes_per_cell",
]
__getattr__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skyroute.planning._warmup import warmup
    from skyroute.planning.costmap import check_lambda, cost_map, expected_cost, label_costs
    from skyroute.planning.metrics import (
        offroad_fraction,
        regret,
        route_cost,
        route_length,
        surprise,
    )
    from skyroute.planning.replan import Replanner
    from skyroute.planning.risk import class_weights, cvar_cost, mc_uncertainty
    from skyroute.planning.search import (
        NoPathError,
        Path,
        nearest_free,
        plan_path,
        plan_paths,
        workspace_bytes_per_cell,
    )
