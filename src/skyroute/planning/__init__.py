"""skyroute.planning: risk cost maps, risk measures, exact optimal grid search, route metrics.

Pure numpy in and out (scikit-image style); the search kernels are compiled with numba.
"""

from skyroute.planning.costmap import cost_map, label_costs
from skyroute.planning.metrics import (
    offroad_fraction,
    regret,
    route_cost,
    route_length,
    surprise,
)
from skyroute.planning.risk import class_weights, cvar_cost, mc_uncertainty
from skyroute.planning.search import (
    NoPathError,
    Path,
    nearest_free,
    plan_path,
    plan_paths,
    warmup,
    workspace_bytes_per_cell,
)

__all__ = [
    "NoPathError",
    "Path",
    "class_weights",
    "cost_map",
    "cvar_cost",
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
