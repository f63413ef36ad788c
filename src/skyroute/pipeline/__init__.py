"""From one drone photo to a risk-aware route: the only place that knows the order.

Three perception modes give the same `Prediction` of the ground (DESIGN.md):

    amodal:  segment the ground under everything (one network, MC samples)
    inpaint: segment ─► auto mask ─► inpaint ─► segment (MC, n samples)   (the paper)
    raw:     segment the photo as it is (MC, n samples)                   (its baseline)

and the default, auto, runs amodal on a photo like the synthetic city and raw on one the
out-of-domain check flags (`auto_choice`). Then the cost map under a risk measure
(`skyroute.planning.RISKS`: Eq. 1 `C(label) + λ·U`, the expected class cost
`Σ p_k C_k + λ·U`, or CVaR over the samples) and the exact optimal grid search.

`perceive` runs the networks once; `route_on` plans on its result for any start, goal
and λ; `plan_route` is both in one call and `plan_routes` plans many pairs and λ values on
one perception (one multi-goal search per source and λ).

The parts, one job each:

    models      the networks: `Models`, `load_models`, loading on demand
    checks      the API's entry checks and `resolve_perception`
    modes/      the perception modes, one module each, behind `register_perception`
    domain      the out-of-domain check (the in-memory and the tiled path alike)
    perceiving  `perceive` and its `PerceptionResult`
    routing     cost map, end cells, search: `route_on`, `plan_route`, `plan_routes`

A new perception mode is one module in `modes/` and one `register_perception`; a new risk
measure one class and one `skyroute.planning.register_risk`. Networks, OpenCV and numba
are imported inside the functions that run them, so that importing this package (and
`skyroute --help`) stays fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.pipeline.checks import (
    DEFAULT_INPAINTER,
    DEFAULT_PERCEPTION,
    MASKERS,
    resolve_perception,
)
from skyroute.pipeline.domain import domain_check
from skyroute.pipeline.models import Models, load_models, pconv_weights
from skyroute.pipeline.modes import registry as _registry
from skyroute.pipeline.modes.auto import AUTO_RAW_FACTOR, auto_choice, chosen_by_text
from skyroute.pipeline.modes.registry import get_mode, perception_needs, register_perception
from skyroute.pipeline.modes.stage import MASK_SAMPLES, ModeResult, Stage, mask_pass
from skyroute.pipeline.perceiving import (
    PerceptionPredictor,
    PerceptionResult,
    perceive,
    resegment,
)
from skyroute.pipeline.routing import (
    DEFAULT_LAMBDA,
    DEFAULT_RISK,
    RouteResult,
    cell_text,
    plan_route,
    plan_routes,
    risk_cost,
    route_on,
    snap_cell,
)

__all__ = [
    "AUTO_RAW_FACTOR",
    "DEFAULT_INPAINTER",
    "DEFAULT_LAMBDA",
    "DEFAULT_PERCEPTION",
    "DEFAULT_RISK",
    "MASKERS",
    "MASK_SAMPLES",
    "PERCEPTIONS",
    "ModeResult",
    "Models",
    "PerceptionPredictor",
    "PerceptionResult",
    "RouteResult",
    "Stage",
    "auto_choice",
    "cell_text",
    "chosen_by_text",
    "domain_check",
    "get_mode",
    "load_models",
    "mask_pass",
    "pconv_weights",
    "perceive",
    "perception_needs",
    "plan_route",
    "plan_routes",
    "register_perception",
    "resegment",
    "resolve_perception",
    "risk_cost",
    "route_on",
    "snap_cell",
]

if TYPE_CHECKING:
    from skyroute.pipeline.modes.registry import PERCEPTIONS


def __getattr__(name: str) -> object:
    """`PERCEPTIONS`, read from the registry at each use (a mode registered later is in it)."""
    if name == "PERCEPTIONS":
        return _registry.PERCEPTIONS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
