"""skyroute.planning: risk cost maps, risk measures, exact optimal grid search, route metrics.

A risk measure is an object (`RiskMeasure`: a name and `cost_map(prediction, lam,
class_costs)`) registered by name (`register_risk`, `RISKS`, `risk_measure`), as OMPL keeps
its optimization objectives; the built-in ones are `MeanVar` (the paper's Eq. 1),
`Expected` and `CVaR`.

Pure numpy in and out (scikit-image style); the search kernels are compiled with numba,
which is imported on first use of a name below. The kernels themselves are private
(`_dial`, `_heap`, `_kernels`, `_dstar`): `plan_path`, `plan_paths` and `Replanner` are
the way in.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.lazy import lazy_exports

_EXPORTS = {
    "check_cell": "cells",
    "check_cells": "cells",
    "check_class_costs": "costmap",
    "CVAR_ALPHA": "risk",
    "CVaR": "measures",
    "Expected": "measures",
    "MeanVar": "measures",
    "RISKS": "measures",
    "RiskMeasure": "measures",
    "check_risk": "measures",
    "register_risk": "measures",
    "risk_measure": "measures",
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
    "CVAR_ALPHA",
    "CVaR",
    "Expected",
    "MeanVar",
    "NoPathError",
    "Path",
    "RISKS",
    "Replanner",
    "RiskMeasure",
    "check_cell",
    "check_cells",
    "check_class_costs",
    "check_lambda",
    "check_risk",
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
    "register_risk",
    "regret",
    "risk_measure",
    "route_cost",
    "route_length",
    "surprise",
    "warmup",
    "workspace_bytes_per_cell",
]
__getattr__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skyroute.planning._warmup import warmup
    from skyroute.planning.cells import check_cell, check_cells
    from skyroute.planning.costmap import (
        check_class_costs,
        check_lambda,
        cost_map,
        expected_cost,
        label_costs,
    )
    from skyroute.planning.measures import (
        RISKS,
        CVaR,
        Expected,
        MeanVar,
        RiskMeasure,
        check_risk,
        register_risk,
        risk_measure,
    )
    from skyroute.planning.metrics import (
        offroad_fraction,
        regret,
        route_cost,
        route_length,
        surprise,
    )
    from skyroute.planning.replan import Replanner
    from skyroute.planning.risk import CVAR_ALPHA, class_weights, cvar_cost, mc_uncertainty
    from skyroute.planning.search import (
        NoPathError,
        Path,
        nearest_free,
        plan_path,
        plan_paths,
        workspace_bytes_per_cell,
    )
